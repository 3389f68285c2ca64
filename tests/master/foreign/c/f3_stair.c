/* F3Stair: the Stair model (stair_model.h) as an FMI 3.0 co-simulation FMU, with count in every
 * integer width and as a Float32. A step that reaches stop_at returns fmi3OK with
 * terminateSimulation = true and lastSuccessfulTime = stop_at or, with terminates = false,
 * fmi3Discard. Only the functions a co-simulation master calls are implemented; the builder adds
 * the others as stubs that return fmi3Error. Compiled with -DMODEL_IDENTIFIER=<name>
 * -DMODEL_GUID="\"{...}\"" (the instantiation token). */
#include <stdbool.h>
#include <stdint.h>
#define N_VARS 22
#include "stair_model.h"

typedef unsigned int fmi3ValueReference;
typedef enum { fmi3OK, fmi3Warning, fmi3Discard, fmi3Error, fmi3Fatal } fmi3Status;

static const Var VARS[N_VARS] = {
    {"height", "Float64", 1.0}, {"stop_at", "Float64", 1e300}, {"terminates", "Boolean", 1.0},
    {"r_in", "Float64", 0.0}, {"n_in", "Int32", 0.0}, {"b_in", "Boolean", 0.0}, {"e_in", "Enumeration", 1.0},
    {"clock", "Float64", 0.0}, {"count", "Int32", 0.0}, {"level", "Float64", 0.0}, {"odd", "Boolean", 0.0},
    {"mode", "Enumeration", 1.0}, {"echo", "Float64", 0.0}, {"twice", "Int32", 0.0},
    {"c8", "Int8", 0.0}, {"u8", "UInt8", 0.0}, {"c16", "Int16", 0.0}, {"u16", "UInt16", 0.0},
    {"u32", "UInt32", 0.0}, {"c64", "Int64", 0.0}, {"u64", "UInt64", 0.0}, {"half", "Float32", 0.0}};

const char *fmi3GetVersion(void) { return "3.0"; }

void *fmi3InstantiateCoSimulation(const char *name, const char *token, const char *resources, bool visible,
                                  bool loggingOn, bool eventModeUsed, bool earlyReturnAllowed,
                                  const fmi3ValueReference required[], size_t nRequired, void *environment,
                                  void *logMessage, void *intermediateUpdate)
{
    (void)name, (void)resources, (void)visible, (void)loggingOn, (void)eventModeUsed,
        (void)earlyReturnAllowed, (void)required, (void)nRequired, (void)environment, (void)logMessage,
        (void)intermediateUpdate;
    return token != NULL && strcmp(token, MODEL_GUID) == 0 ? stair_new(0.0) : NULL;
}
void fmi3FreeInstance(void *c) { free(c); }
int fmi3EnterInitializationMode(void *c, bool toleranceDefined, double tolerance, double start,
                                bool stopDefined, double stop)
{
    Stair *s = c;
    (void)toleranceDefined, (void)tolerance, (void)stopDefined, (void)stop;
    s->time = start;
    stair_outputs(s);
    return fmi3OK;
}
int fmi3ExitInitializationMode(void *c) { stair_outputs(c); return fmi3OK; }
int fmi3Terminate(void *c) { (void)c; return fmi3OK; }

#define ACCESS(name, ctype, types, get)                                                            \
    int name(void *c, const fmi3ValueReference vr[], size_t nvr, ctype value[], size_t nValues)   \
    {                                                                                              \
        Stair *s = c;                                                                              \
        if (nValues != nvr || !stair_refs(vr, nvr, types))                                         \
            return fmi3Error;                                                                      \
        for (size_t i = 0; i < nvr; i++) {                                                         \
            if (get) value[i] = (ctype)s->v[vr[i]]; else s->v[vr[i]] = (double)value[i];           \
        }                                                                                          \
        return fmi3OK;                                                                             \
    }
#define ACCESS_BOTH(suffix, ctype, types) \
    ACCESS(fmi3Get##suffix, ctype, types, 1) ACCESS(fmi3Set##suffix, ctype, types, 0)
ACCESS_BOTH(Float64, double, "Float64")
ACCESS_BOTH(Float32, float, "Float32")
ACCESS_BOTH(Int8, int8_t, "Int8")
ACCESS_BOTH(UInt8, uint8_t, "UInt8")
ACCESS_BOTH(Int16, int16_t, "Int16")
ACCESS_BOTH(UInt16, uint16_t, "UInt16")
ACCESS_BOTH(Int32, int32_t, "Int32")
ACCESS_BOTH(UInt32, uint32_t, "UInt32")
ACCESS_BOTH(Int64, int64_t, "Int64 Enumeration")
ACCESS_BOTH(UInt64, uint64_t, "UInt64")
ACCESS_BOTH(Boolean, bool, "Boolean")

int fmi3DoStep(void *c, double t, double h, bool noSetFMUStatePriorToCurrentPoint, bool *eventHandlingNeeded,
               bool *terminateSimulation, bool *earlyReturn, double *lastSuccessfulTime)
{
    StepResult result = stair_step(c, t, h);
    (void)noSetFMUStatePriorToCurrentPoint;
    *eventHandlingNeeded = *earlyReturn = false;
    *terminateSimulation = result == STEP_ENDED;
    *lastSuccessfulTime = ((Stair *)c)->time;
    return result == STEP_DONE || result == STEP_ENDED ? fmi3OK : result == STEP_REFUSED ? fmi3Error : fmi3Discard;
}
