/* Fmi1Stair: the Stair model (stair_model.h) as an FMI 1.0 co-simulation (stand-alone) FMU,
 * its functions exported as <MODEL_IDENTIFIER>_fmiXxx. A step that reaches stop_at returns
 * fmiDiscard; fmiGetBooleanStatus(fmiTerminated) then says whether the FMU ends the run. FMI 1.0
 * declares no fmiTerminated status kind: this FMU answers kind 3, the value FMI 2.0 gives
 * fmi2Terminated (what a master asks, as the FMI 2.0 call); fmiGetRealStatus(fmiLastSuccessfulTime)
 * gives stop_at. Only the functions a master calls are implemented; the builder adds the others as
 * stubs that return fmiError. Compiled with -DMODEL_IDENTIFIER=<name> -DMODEL_GUID="\"{...}\"". */
#define N_VARS 14
#include "stair_model.h"

#define JOIN3(a, b) a##_##b
#define JOIN2(a, b) JOIN3(a, b)
#define FMI(name) JOIN2(MODEL_IDENTIFIER, name)

typedef unsigned int fmiValueReference;
typedef enum { fmiOK, fmiWarning, fmiDiscard, fmiError, fmiFatal, fmiPending } fmiStatus;
enum { fmiLastSuccessfulTime = 2, fmiTerminated = 3 };
typedef struct {
    void *logger, *allocateMemory, *freeMemory, *stepFinished;
} fmiCallbackFunctions;

static const Var VARS[N_VARS] = {
    {"height", "Real", 1.0}, {"stop_at", "Real", 1e300}, {"terminates", "Boolean", 1.0},
    {"r_in", "Real", 0.0}, {"n_in", "Integer", 0.0}, {"b_in", "Boolean", 0.0}, {"e_in", "Enumeration", 1.0},
    {"clock", "Real", 0.0}, {"count", "Integer", 0.0}, {"level", "Real", 0.0}, {"odd", "Boolean", 0.0},
    {"mode", "Enumeration", 1.0}, {"echo", "Real", 0.0}, {"twice", "Integer", 0.0}};

const char *FMI(fmiGetVersion)(void) { return "1.0"; }
const char *FMI(fmiGetTypesPlatform)(void) { return "standard32"; }

void *FMI(fmiInstantiateSlave)(const char *name, const char *guid, const char *location, const char *mimeType,
                               double timeout, char visible, char interactive, fmiCallbackFunctions functions,
                               char loggingOn)
{
    (void)name, (void)location, (void)mimeType, (void)timeout, (void)visible, (void)interactive,
        (void)functions, (void)loggingOn;
    return guid != NULL && strcmp(guid, MODEL_GUID) == 0 ? stair_new(0.0) : NULL;
}
void FMI(fmiFreeSlaveInstance)(void *c) { free(c); }
int FMI(fmiSetDebugLogging)(void *c, char on) { (void)c, (void)on; return fmiOK; }
int FMI(fmiInitializeSlave)(void *c, double start, char stopDefined, double stop)
{
    Stair *s = c;
    (void)stopDefined, (void)stop;
    s->time = start;
    stair_outputs(s);
    return fmiOK;
}
int FMI(fmiTerminateSlave)(void *c) { (void)c; return fmiOK; }

#define ACCESS(name, ctype, types, get)                                                            \
    int FMI(name)(void *c, const fmiValueReference vr[], size_t nvr, ctype value[])                \
    {                                                                                              \
        Stair *s = c;                                                                              \
        if (!stair_refs(vr, nvr, types))                                                           \
            return fmiError;                                                                       \
        for (size_t i = 0; i < nvr; i++) {                                                         \
            if (get) value[i] = (ctype)s->v[vr[i]]; else s->v[vr[i]] = (double)value[i];           \
        }                                                                                          \
        return fmiOK;                                                                              \
    }
ACCESS(fmiGetReal, double, "Real", 1)
ACCESS(fmiSetReal, double, "Real", 0)
ACCESS(fmiGetInteger, int, "Integer Enumeration", 1)
ACCESS(fmiSetInteger, int, "Integer Enumeration", 0)
ACCESS(fmiGetBoolean, char, "Boolean", 1)
ACCESS(fmiSetBoolean, char, "Boolean", 0)

int FMI(fmiDoStep)(void *c, double t, double h, char newStep)
{
    (void)newStep;
    switch (stair_step(c, t, h)) {
    case STEP_DONE: return fmiOK;
    case STEP_REFUSED: return fmiError;
    default: return fmiDiscard;
    }
}
int FMI(fmiGetBooleanStatus)(void *c, int kind, char *value)
{
    Stair *s = c;
    if (kind != fmiTerminated)
        return fmiDiscard;
    *value = (char)(s->ended && s->v[V_TERMINATES] != 0.0);
    return fmiOK;
}
int FMI(fmiGetRealStatus)(void *c, int kind, double *value)
{
    if (kind != fmiLastSuccessfulTime)
        return fmiDiscard;
    *value = ((Stair *)c)->time;
    return fmiOK;
}
