/* The FMI 2.0 co-simulation frame of the foreign-style test FMUs (C2Gain, C2GainNoDeps,
 * C2Integrator, C2Ramp): our own minimal declarations of the FMI 2.0 types, one instance
 * type with Real variables only, the state machine, and every FMI 2.0 CS function.
 *
 * A model file defines N_REALS, includes this file, then defines
 *   static const RealVar REALS[N_REALS]       name, kind and start value, in value-reference order
 *   static void model_outputs(Instance *m)    outputs from the current values (called before a get)
 *   static void model_start(Instance *m)      at fmi2ExitInitializationMode
 *   static void model_step(Instance *m, double h)   one step of h from m->time
 * Compiled with -DMODEL_IDENTIFIER=<name> -DMODEL_GUID="\"{...}\"".
 *
 * A refused call (wrong state, unknown value reference, an output or a fixed parameter set, a
 * communication point that is not the FMU's time) returns fmi2Error after logging what and
 * where (category "logStatusError", always, whatever the debug logging); it leaves the instance
 * as it was, so a test can go on with it. */
#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifndef MODEL_IDENTIFIER
#error "MODEL_IDENTIFIER must be defined"
#endif
#ifndef MODEL_GUID
#error "MODEL_GUID must be defined"
#endif
#define FRAME_TEXT2(x) #x
#define FRAME_TEXT(x) FRAME_TEXT2(x)
#define MODEL_NAME FRAME_TEXT(MODEL_IDENTIFIER)

/* ---- FMI 2.0 types (our own declarations) ---- */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;
typedef struct {
    void (*logger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;
#define fmi2True 1
#define fmi2False 0

/* ---- the instance ---- */
typedef enum { VAR_INPUT, VAR_OUTPUT, VAR_FIXED, VAR_TUNABLE } VarKind;
typedef struct {
    const char *name;
    VarKind kind;
    double start;
} RealVar;

enum {
    S_INSTANTIATED = 1, S_INIT = 2, S_STEP_COMPLETE = 4, S_STEP_FAILED = 8,
    S_STEP_CANCELED = 16, S_TERMINATED = 32, S_ERROR = 64, S_FATAL = 128
};
#define S_ANY_BUT_FATAL (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_STEP_CANCELED \
                         | S_TERMINATED | S_ERROR)
#define S_READABLE (S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_STEP_CANCELED | S_TERMINATED | S_ERROR)
#define S_WRITABLE (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE)
#define S_STEPPED (S_STEP_COMPLETE | S_STEP_FAILED | S_STEP_CANCELED)

typedef struct {
    char *name;
    fmi2CallbackFunctions cb;
    int state;
    int logging_on;
    double time;
    double r[N_REALS];
} Instance;

static const RealVar REALS[N_REALS];
static void model_outputs(Instance *m);
static void model_start(Instance *m);
static void model_step(Instance *m, double h);

static const char *state_name(int state)
{
    switch (state) {
    case S_INSTANTIATED: return "instantiated";
    case S_INIT: return "initializationMode";
    case S_STEP_COMPLETE: return "stepComplete";
    case S_STEP_FAILED: return "stepFailed";
    case S_STEP_CANCELED: return "stepCanceled";
    case S_TERMINATED: return "terminated";
    case S_ERROR: return "error";
    default: return "fatal";
    }
}

#define STATUS fmi2Status
#define STATUS_OK fmi2OK
#define STATUS_ERROR fmi2Error
#define LOGGER_ENVIRONMENT(m) ((m)->cb.componentEnvironment)
#include "instance_log.h"

static void restart(Instance *m)
{
    for (int i = 0; i < N_REALS; i++)
        m->r[i] = REALS[i].start;
    m->time = 0.0;
    m->state = S_INSTANTIATED;
}

/* ---- inquiry, logging, creation ---- */
const char *fmi2GetTypesPlatform(void) { return "default"; }
const char *fmi2GetVersion(void) { return "2.0"; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    Instance *m = c;
    if (!allowed(m, "fmi2SetDebugLogging", S_ANY_BUT_FATAL))
        return fmi2Error;
    for (size_t i = 0; i < nCategories; i++) {
        if (categories == NULL || categories[i] == NULL
            || (strcmp(categories[i], "logStatusError") && strcmp(categories[i], "logCalls")))
            return fail(m, "fmi2SetDebugLogging: unknown log category '%s' (" MODEL_NAME
                        " has logStatusError and logCalls)",
                        categories && categories[i] ? categories[i] : "(null)");
    }
    m->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Instance probe;
    Instance *m;
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL)
        return NULL;
    memset(&probe, 0, sizeof probe);
    probe.cb = *functions;
    probe.name = (char *)(instanceName ? instanceName : MODEL_NAME);
    if (instanceName == NULL || instanceName[0] == '\0') {
        fail(&probe, "fmi2Instantiate: " MODEL_NAME " needs a non-empty instance name");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        fail(&probe, "fmi2Instantiate: " MODEL_NAME " is a co-simulation FMU only (fmuType %d asked)",
             (int)fmuType);
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        fail(&probe, "fmi2Instantiate: GUID '%s' does not match " MODEL_NAME "'s %s",
             fmuGUID ? fmuGUID : "(null)", MODEL_GUID);
        return NULL;
    }
    m = functions->allocateMemory ? functions->allocateMemory(1, sizeof *m) : calloc(1, sizeof *m);
    if (m == NULL) {
        fail(&probe, "fmi2Instantiate: out of memory");
        return NULL;
    }
    m->cb = *functions;
    m->name = m->cb.allocateMemory ? m->cb.allocateMemory(strlen(instanceName) + 1, 1)
                                   : calloc(strlen(instanceName) + 1, 1);
    if (m->name == NULL) {
        if (m->cb.freeMemory) m->cb.freeMemory(m); else free(m);
        fail(&probe, "fmi2Instantiate: out of memory");
        return NULL;
    }
    strcpy(m->name, instanceName);
    m->logging_on = loggingOn ? 1 : 0;
    restart(m);
    say(m, fmi2OK, "logCalls", "fmi2Instantiate: " MODEL_NAME " instance created");
    return m;
}

void fmi2FreeInstance(fmi2Component c)
{
    Instance *m = c;
    void (*release)(void *);
    if (m == NULL)
        return;
    release = m->cb.freeMemory ? m->cb.freeMemory : free;
    release(m->name);
    release(m);
}

/* ---- initialisation, termination, reset ---- */
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Instance *m = c;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (!allowed(m, "fmi2SetupExperiment", S_INSTANTIATED))
        return fmi2Error;
    if (!isfinite(startTime))
        return fail(m, "fmi2SetupExperiment: startTime %g is not finite", startTime);
    m->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    Instance *m = c;
    if (!allowed(m, "fmi2EnterInitializationMode", S_INSTANTIATED))
        return fmi2Error;
    m->state = S_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Instance *m = c;
    if (!allowed(m, "fmi2ExitInitializationMode", S_INIT))
        return fmi2Error;
    model_start(m);
    m->state = S_STEP_COMPLETE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    Instance *m = c;
    if (!allowed(m, "fmi2Terminate", S_STEPPED))
        return fmi2Error;
    m->state = S_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    Instance *m = c;
    if (!allowed(m, "fmi2Reset", S_ANY_BUT_FATAL))
        return fmi2Error;
    restart(m);
    return fmi2OK;
}

/* ---- values ---- */
static fmi2Status check_refs(const Instance *m, const char *function, const fmi2ValueReference vr[],
                             size_t nvr, const void *value, int n_known, const char *type)
{
    if (nvr > 0 && (vr == NULL || value == NULL))
        return fail(m, "%s: NULL value reference or value array for %u values", function, (unsigned)nvr);
    for (size_t i = 0; i < nvr; i++)
        if ((int)vr[i] >= n_known || (int)vr[i] < 0)
            return fail(m, "%s: " MODEL_NAME " has no %s variable with value reference %u", function,
                        type, vr[i]);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    Instance *m = c;
    if (!allowed(m, "fmi2GetReal", S_READABLE))
        return fmi2Error;
    if (check_refs(m, "fmi2GetReal", vr, nvr, value, N_REALS, "Real") != fmi2OK)
        return fmi2Error;
    model_outputs(m);
    for (size_t i = 0; i < nvr; i++)
        value[i] = m->r[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    Instance *m = c;
    if (!allowed(m, "fmi2SetReal", S_WRITABLE))
        return fmi2Error;
    if (check_refs(m, "fmi2SetReal", vr, nvr, value, N_REALS, "Real") != fmi2OK)
        return fmi2Error;
    for (size_t i = 0; i < nvr; i++) { /* all checked before any is set */
        const RealVar *v = &REALS[vr[i]];
        if (v->kind == VAR_OUTPUT)
            return fail(m, "fmi2SetReal: %s (value reference %u) is an output of " MODEL_NAME
                        ", it cannot be set", v->name, vr[i]);
        if (v->kind == VAR_FIXED && m->state == S_STEP_COMPLETE)
            return fail(m, "fmi2SetReal: %s (value reference %u) is a fixed parameter of " MODEL_NAME
                        ", it cannot be set after initialization", v->name, vr[i]);
    }
    for (size_t i = 0; i < nvr; i++)
        m->r[vr[i]] = value[i];
    return fmi2OK;
}

#define NO_VARIABLES(function, ctype, states, type, constness)                                   \
    fmi2Status function(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,              \
                        constness ctype value[])                                                \
    {                                                                                            \
        Instance *m = c;                                                                         \
        if (!allowed(m, #function, states))                                                      \
            return fmi2Error;                                                                    \
        return check_refs(m, #function, vr, nvr, value, 0, type);                                \
    }
NO_VARIABLES(fmi2GetInteger, fmi2Integer, S_READABLE, "Integer", )
NO_VARIABLES(fmi2GetBoolean, fmi2Boolean, S_READABLE, "Boolean", )
NO_VARIABLES(fmi2GetString, fmi2String, S_READABLE, "String", )
NO_VARIABLES(fmi2SetInteger, fmi2Integer, S_WRITABLE, "Integer", const)
NO_VARIABLES(fmi2SetBoolean, fmi2Boolean, S_WRITABLE, "Boolean", const)
NO_VARIABLES(fmi2SetString, fmi2String, S_WRITABLE, "String", const)

/* ---- what these FMUs do not support (capability flags false in the model description) ---- */
#define UNSUPPORTED(c, function, why)                                                            \
    do {                                                                                         \
        Instance *m_ = (c);                                                                      \
        if (!allowed(m_, function, S_ANY_BUT_FATAL))                                             \
            return fmi2Error;                                                                    \
        return fail(m_, function ": not supported by " MODEL_NAME " (" why ")");                 \
    } while (0)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    (void)state;
    UNSUPPORTED(c, "fmi2GetFMUstate", "canGetAndSetFMUstate is false");
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    (void)state;
    UNSUPPORTED(c, "fmi2SetFMUstate", "canGetAndSetFMUstate is false");
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    (void)state;
    UNSUPPORTED(c, "fmi2FreeFMUstate", "canGetAndSetFMUstate is false");
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    (void)state;
    (void)size;
    UNSUPPORTED(c, "fmi2SerializedFMUstateSize", "canSerializeFMUstate is false");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size)
{
    (void)state;
    (void)bytes;
    (void)size;
    UNSUPPORTED(c, "fmi2SerializeFMUstate", "canSerializeFMUstate is false");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state)
{
    (void)state;
    (void)bytes;
    (void)size;
    UNSUPPORTED(c, "fmi2DeSerializeFMUstate", "canSerializeFMUstate is false");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[], size_t nUnknown,
                                        const fmi2ValueReference vKnown[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown;
    (void)nUnknown;
    (void)vKnown;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    UNSUPPORTED(c, "fmi2GetDirectionalDerivative", "providesDirectionalDerivative is false");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    UNSUPPORTED(c, "fmi2SetRealInputDerivatives", "canInterpolateInputs is false");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    UNSUPPORTED(c, "fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder is 0");
}

/* ---- stepping ---- */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Instance *m = c;
    double t = currentCommunicationPoint, h = communicationStepSize;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!allowed(m, "fmi2DoStep", S_STEP_COMPLETE))
        return fmi2Error;
    if (check_step(m, "fmi2DoStep", t, h) != fmi2OK)
        return fmi2Error;
    model_step(m, h);
    m->time = t + h;
    say(m, fmi2OK, "logCalls", "fmi2DoStep: stepped from %s to %s", num(t).text, num(m->time).text);
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    Instance *m = c;
    if (!allowed(m, "fmi2CancelStep", S_ANY_BUT_FATAL))
        return fmi2Error;
    return fail(m, "fmi2CancelStep: " MODEL_NAME " has no asynchronous step to cancel");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    Instance *m = c;
    (void)value;
    if (!allowed(m, "fmi2GetStatus", S_STEPPED))
        return fmi2Error;
    return fail(m, "fmi2GetStatus: status kind %d not available (" MODEL_NAME " never returns fmi2Pending)",
                (int)s);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    Instance *m = c;
    if (!allowed(m, "fmi2GetRealStatus", S_STEPPED))
        return fmi2Error;
    if (s != fmi2LastSuccessfulTime || value == NULL)
        return fail(m, "fmi2GetRealStatus: status kind %d not available (fmi2LastSuccessfulTime is)", (int)s);
    *value = m->time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    Instance *m = c;
    (void)value;
    if (!allowed(m, "fmi2GetIntegerStatus", S_STEPPED))
        return fmi2Error;
    return fail(m, "fmi2GetIntegerStatus: status kind %d not available", (int)s);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    Instance *m = c;
    if (!allowed(m, "fmi2GetBooleanStatus", S_STEPPED))
        return fmi2Error;
    if (s != fmi2Terminated || value == NULL)
        return fail(m, "fmi2GetBooleanStatus: status kind %d not available (fmi2Terminated is)", (int)s);
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    Instance *m = c;
    (void)value;
    if (!allowed(m, "fmi2GetStringStatus", S_STEPPED))
        return fmi2Error;
    return fail(m, "fmi2GetStringStatus: status kind %d not available (" MODEL_NAME " never returns fmi2Pending)",
                (int)s);
}
