/* C2Stair: the Stair model (stair_model.h) as an FMI 2.0 co-simulation FMU. A step that reaches
 * stop_at returns fmi2Discard; fmi2GetBooleanStatus(fmi2Terminated) then says whether the FMU ends
 * the run (terminates) and fmi2GetRealStatus(fmi2LastSuccessfulTime) gives stop_at. Only the
 * functions a co-simulation master calls are implemented; the builder adds the others as stubs
 * that return fmi2Error. Compiled with -DMODEL_IDENTIFIER=<name> -DMODEL_GUID="\"{...}\"". */
#define N_VARS 14
#include "stair_model.h"

typedef unsigned int fmi2ValueReference;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
enum { fmi2LastSuccessfulTime = 2, fmi2Terminated = 3 };

static const Var VARS[N_VARS] = {
    {"height", "Real", 1.0}, {"stop_at", "Real", 1e300}, {"terminates", "Boolean", 1.0},
    {"r_in", "Real", 0.0}, {"n_in", "Integer", 0.0}, {"b_in", "Boolean", 0.0}, {"e_in", "Enumeration", 1.0},
    {"clock", "Real", 0.0}, {"count", "Integer", 0.0}, {"level", "Real", 0.0}, {"odd", "Boolean", 0.0},
    {"mode", "Enumeration", 1.0}, {"echo", "Real", 0.0}, {"twice", "Integer", 0.0}};

const char *fmi2GetVersion(void) { return "2.0"; }
const char *fmi2GetTypesPlatform(void) { return "default"; }

void *fmi2Instantiate(const char *name, int type, const char *guid, const char *resources,
                      const void *functions, int visible, int loggingOn)
{
    (void)name, (void)resources, (void)functions, (void)visible, (void)loggingOn;
    return type == 1 && guid != NULL && strcmp(guid, MODEL_GUID) == 0 ? stair_new(0.0) : NULL;
}
void fmi2FreeInstance(void *c) { free(c); }
int fmi2SetDebugLogging(void *c, int on, size_t n, const char *const categories[])
{
    (void)c, (void)on, (void)n, (void)categories;
    return fmi2OK;
}
int fmi2SetupExperiment(void *c, int toleranceDefined, double tolerance, double start, int stopDefined, double stop)
{
    Stair *s = c;
    (void)toleranceDefined, (void)tolerance, (void)stopDefined, (void)stop;
    s->time = start;
    stair_outputs(s);
    return fmi2OK;
}
int fmi2EnterInitializationMode(void *c) { (void)c; return fmi2OK; }
int fmi2ExitInitializationMode(void *c) { stair_outputs(c); return fmi2OK; }
int fmi2Terminate(void *c) { (void)c; return fmi2OK; }

#define ACCESS(name, ctype, types, get)                                                            \
    int name(void *c, const fmi2ValueReference vr[], size_t nvr, ctype value[])                    \
    {                                                                                              \
        Stair *s = c;                                                                              \
        if (!stair_refs(vr, nvr, types))                                                           \
            return fmi2Error;                                                                      \
        for (size_t i = 0; i < nvr; i++) {                                                         \
            if (get) value[i] = (ctype)s->v[vr[i]]; else s->v[vr[i]] = (double)value[i];           \
        }                                                                                          \
        return fmi2OK;                                                                             \
    }
ACCESS(fmi2GetReal, double, "Real", 1)
ACCESS(fmi2SetReal, double, "Real", 0)
ACCESS(fmi2GetInteger, int, "Integer Enumeration", 1)
ACCESS(fmi2SetInteger, int, "Integer Enumeration", 0)
ACCESS(fmi2GetBoolean, int, "Boolean", 1)
ACCESS(fmi2SetBoolean, int, "Boolean", 0)

int fmi2DoStep(void *c, double t, double h, int noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    switch (stair_step(c, t, h)) {
    case STEP_DONE: return fmi2OK;
    case STEP_REFUSED: return fmi2Error;
    default: return fmi2Discard;
    }
}
int fmi2GetBooleanStatus(void *c, int kind, int *value)
{
    Stair *s = c;
    if (kind != fmi2Terminated)
        return fmi2Discard;
    *value = s->ended && s->v[V_TERMINATES] != 0.0;
    return fmi2OK;
}
int fmi2GetRealStatus(void *c, int kind, double *value)
{
    if (kind != fmi2LastSuccessfulTime)
        return fmi2Discard;
    *value = ((Stair *)c)->time;
    return fmi2OK;
}
