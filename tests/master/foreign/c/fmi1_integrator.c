/* Fmi1Integrator: an FMI 1.0 co-simulation (stand-alone) FMU, with our own minimal declarations
 * of the FMI 1.0 types. Functions are exported as <MODEL_IDENTIFIER>_fmiXxx (the FMI 1.0 rule).
 *
 * Variables: u 0 (Real input, start 0), x 1 (Real output), k 2 (Real parameter, start 1),
 * x0 3 (Real parameter, start 0), steps 4 (Integer output, discrete).
 * At fmiInitializeSlave x = x0, steps = 0 and the time is tStart; fmiDoStep(t, h):
 * x += k*u*h (exact for an input held over the step), steps += 1.
 *
 * A refused call (before fmiInitializeSlave, a communication point that is not the FMU's time,
 * a parameter or output set after initialisation, an unknown value reference) returns fmiError
 * after logging what and where (category "logStatusError", always); the instance stays as it was.
 * Compiled with -DMODEL_IDENTIFIER=Fmi1Integrator -DMODEL_GUID="\"{...}\"". */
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
#define TEXT2(x) #x
#define TEXT(x) TEXT2(x)
#define MODEL_NAME TEXT(MODEL_IDENTIFIER)
#define JOIN3(a, b) a##_##b
#define JOIN2(a, b) JOIN3(a, b)
#define FMI(name) JOIN2(MODEL_IDENTIFIER, name)

/* ---- FMI 1.0 types (our own declarations) ---- */
typedef void *fmiComponent;
typedef unsigned int fmiValueReference;
typedef double fmiReal;
typedef int fmiInteger;
typedef char fmiBoolean;
typedef const char *fmiString;
typedef enum { fmiOK, fmiWarning, fmiDiscard, fmiError, fmiFatal, fmiPending } fmiStatus;
typedef enum { fmiDoStepStatus, fmiPendingStatus, fmiLastSuccessfulTime } fmiStatusKind;
typedef struct {
    void (*logger)(fmiComponent, fmiString, fmiStatus, fmiString, fmiString, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmiComponent, fmiStatus);
} fmiCallbackFunctions;
#define fmiTrue ((fmiBoolean)1)
#define fmiFalse ((fmiBoolean)0)

/* ---- the instance ---- */
enum { U, X, K, X0, N_REALS };
enum { STEPS, N_INTEGERS };
static const char *const REAL_NAMES[N_REALS] = {"u", "x", "k", "x0"};
static const double REAL_STARTS[N_REALS] = {0.0, 0.0, 1.0, 0.0};
enum { S_INSTANTIATED = 1, S_INITIALIZED = 2, S_TERMINATED = 4 };

typedef struct {
    char *name;
    fmiCallbackFunctions cb;
    int state;
    int logging_on;
    double time;
    double r[N_REALS];
    int steps;
} Instance;

static const char *state_name(int state)
{
    return state == S_INSTANTIATED ? "instantiated" : state == S_INITIALIZED ? "initialized" : "terminated";
}

#define STATUS fmiStatus
#define STATUS_OK fmiOK
#define STATUS_ERROR fmiError
#define LOGGER_ENVIRONMENT(m) ((fmiComponent)(m))
#include "instance_log.h"

static void restart(Instance *m)
{
    memcpy(m->r, REAL_STARTS, sizeof m->r);
    m->steps = 0;
    m->time = 0.0;
    m->state = S_INSTANTIATED;
}

static fmiStatus check_refs(const Instance *m, const char *function, const fmiValueReference vr[], size_t nvr,
                            const void *value, int n_known, const char *type)
{
    if (nvr > 0 && (vr == NULL || value == NULL))
        return fail(m, "%s: NULL value reference or value array for %u values", function, (unsigned)nvr);
    for (size_t i = 0; i < nvr; i++)
        if (vr[i] >= (fmiValueReference)n_known)
            return fail(m, "%s: " MODEL_NAME " has no %s variable with value reference %u", function, type, vr[i]);
    return fmiOK;
}

/* ---- inquiry, creation, logging ---- */
const char *FMI(fmiGetTypesPlatform)(void) { return "standard32"; }
const char *FMI(fmiGetVersion)(void) { return "1.0"; }

fmiComponent FMI(fmiInstantiateSlave)(fmiString instanceName, fmiString fmuGUID, fmiString fmuLocation,
                                      fmiString mimeType, fmiReal timeout, fmiBoolean visible,
                                      fmiBoolean interactive, fmiCallbackFunctions functions,
                                      fmiBoolean loggingOn)
{
    Instance probe, *m;
    (void)fmuLocation;
    (void)mimeType;
    (void)timeout;
    (void)visible;
    (void)interactive;
    memset(&probe, 0, sizeof probe);
    probe.cb = functions;
    probe.name = (char *)(instanceName ? instanceName : MODEL_NAME);
    if (instanceName == NULL || instanceName[0] == '\0') {
        fail(&probe, "fmiInstantiateSlave: " MODEL_NAME " needs a non-empty instance name");
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        fail(&probe, "fmiInstantiateSlave: GUID '%s' does not match " MODEL_NAME "'s %s",
             fmuGUID ? fmuGUID : "(null)", MODEL_GUID);
        return NULL;
    }
    m = functions.allocateMemory ? functions.allocateMemory(1, sizeof *m) : calloc(1, sizeof *m);
    if (m == NULL) {
        fail(&probe, "fmiInstantiateSlave: out of memory");
        return NULL;
    }
    m->cb = functions;
    m->name = functions.allocateMemory ? functions.allocateMemory(strlen(instanceName) + 1, 1)
                                       : calloc(strlen(instanceName) + 1, 1);
    if (m->name == NULL) {
        if (functions.freeMemory) functions.freeMemory(m); else free(m);
        fail(&probe, "fmiInstantiateSlave: out of memory");
        return NULL;
    }
    strcpy(m->name, instanceName);
    m->logging_on = loggingOn ? 1 : 0;
    restart(m);
    say(m, fmiOK, "logCalls", "fmiInstantiateSlave: " MODEL_NAME " instance created");
    return m;
}

void FMI(fmiFreeSlaveInstance)(fmiComponent c)
{
    Instance *m = c;
    void (*release)(void *);
    if (m == NULL)
        return;
    release = m->cb.freeMemory ? m->cb.freeMemory : free;
    release(m->name);
    release(m);
}

fmiStatus FMI(fmiSetDebugLogging)(fmiComponent c, fmiBoolean loggingOn)
{
    Instance *m = c;
    if (m == NULL)
        return fmiError;
    m->logging_on = loggingOn ? 1 : 0;
    return fmiOK;
}

fmiStatus FMI(fmiInitializeSlave)(fmiComponent c, fmiReal tStart, fmiBoolean StopTimeDefined, fmiReal tStop)
{
    Instance *m = c;
    (void)StopTimeDefined;
    (void)tStop;
    if (!allowed(m, "fmiInitializeSlave", S_INSTANTIATED))
        return fmiError;
    if (!isfinite(tStart))
        return fail(m, "fmiInitializeSlave: tStart %g is not finite", tStart);
    m->time = tStart;
    m->r[X] = m->r[X0];
    m->steps = 0;
    m->state = S_INITIALIZED;
    return fmiOK;
}

fmiStatus FMI(fmiTerminateSlave)(fmiComponent c)
{
    Instance *m = c;
    if (!allowed(m, "fmiTerminateSlave", S_INITIALIZED))
        return fmiError;
    m->state = S_TERMINATED;
    return fmiOK;
}

fmiStatus FMI(fmiResetSlave)(fmiComponent c)
{
    Instance *m = c;
    if (!allowed(m, "fmiResetSlave", S_INSTANTIATED | S_INITIALIZED | S_TERMINATED))
        return fmiError;
    restart(m);
    return fmiOK;
}

/* ---- values ---- */
fmiStatus FMI(fmiGetReal)(fmiComponent c, const fmiValueReference vr[], size_t nvr, fmiReal value[])
{
    Instance *m = c;
    if (!allowed(m, "fmiGetReal", S_INSTANTIATED | S_INITIALIZED | S_TERMINATED))
        return fmiError;
    if (check_refs(m, "fmiGetReal", vr, nvr, value, N_REALS, "Real") != fmiOK)
        return fmiError;
    for (size_t i = 0; i < nvr; i++)
        value[i] = m->r[vr[i]];
    return fmiOK;
}

fmiStatus FMI(fmiSetReal)(fmiComponent c, const fmiValueReference vr[], size_t nvr, const fmiReal value[])
{
    Instance *m = c;
    if (!allowed(m, "fmiSetReal", S_INSTANTIATED | S_INITIALIZED))
        return fmiError;
    if (check_refs(m, "fmiSetReal", vr, nvr, value, N_REALS, "Real") != fmiOK)
        return fmiError;
    for (size_t i = 0; i < nvr; i++) { /* all checked before any is set */
        if (vr[i] == X)
            return fail(m, "fmiSetReal: x (value reference 1) is an output of " MODEL_NAME ", it cannot be set");
        if ((vr[i] == K || vr[i] == X0) && m->state != S_INSTANTIATED)
            return fail(m, "fmiSetReal: %s (value reference %u) is a parameter of " MODEL_NAME
                        ", it cannot be set after fmiInitializeSlave", REAL_NAMES[vr[i]], vr[i]);
    }
    for (size_t i = 0; i < nvr; i++)
        m->r[vr[i]] = value[i];
    return fmiOK;
}

fmiStatus FMI(fmiGetInteger)(fmiComponent c, const fmiValueReference vr[], size_t nvr, fmiInteger value[])
{
    Instance *m = c;
    if (!allowed(m, "fmiGetInteger", S_INSTANTIATED | S_INITIALIZED | S_TERMINATED))
        return fmiError;
    for (size_t i = 0; i < nvr; i++)
        if (vr == NULL || value == NULL || vr[i] != 4)
            return fail(m, "fmiGetInteger: " MODEL_NAME " has no Integer variable with value reference %u",
                        vr ? vr[i] : 0u);
    for (size_t i = 0; i < nvr; i++)
        value[i] = m->steps;
    return fmiOK;
}

fmiStatus FMI(fmiSetInteger)(fmiComponent c, const fmiValueReference vr[], size_t nvr, const fmiInteger value[])
{
    Instance *m = c;
    (void)value;
    if (!allowed(m, "fmiSetInteger", S_INSTANTIATED | S_INITIALIZED))
        return fmiError;
    for (size_t i = 0; i < nvr; i++) {
        if (vr != NULL && vr[i] == 4)
            return fail(m, "fmiSetInteger: steps (value reference 4) is an output of " MODEL_NAME
                        ", it cannot be set");
        return fail(m, "fmiSetInteger: " MODEL_NAME " has no Integer variable with value reference %u",
                    vr ? vr[i] : 0u);
    }
    return fmiOK;
}

#define NO_VARIABLES(function, ctype, states, type, constness)                                      \
    fmiStatus FMI(function)(fmiComponent c, const fmiValueReference vr[], size_t nvr, constness ctype value[]) \
    {                                                                                               \
        Instance *m = c;                                                                            \
        if (!allowed(m, #function, states))                                                         \
            return fmiError;                                                                        \
        return check_refs(m, #function, vr, nvr, value, 0, type);                                   \
    }
NO_VARIABLES(fmiGetBoolean, fmiBoolean, S_INSTANTIATED | S_INITIALIZED | S_TERMINATED, "Boolean", )
NO_VARIABLES(fmiGetString, fmiString, S_INSTANTIATED | S_INITIALIZED | S_TERMINATED, "String", )
NO_VARIABLES(fmiSetBoolean, fmiBoolean, S_INSTANTIATED | S_INITIALIZED, "Boolean", const)
NO_VARIABLES(fmiSetString, fmiString, S_INSTANTIATED | S_INITIALIZED, "String", const)

/* ---- what this FMU does not support (its capabilities say so) ---- */
fmiStatus FMI(fmiSetRealInputDerivatives)(fmiComponent c, const fmiValueReference vr[], size_t nvr,
                                          const fmiInteger order[], const fmiReal value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return c ? fail(c, "fmiSetRealInputDerivatives: not supported by " MODEL_NAME " (canInterpolateInputs is false)")
             : fmiError;
}

fmiStatus FMI(fmiGetRealOutputDerivatives)(fmiComponent c, const fmiValueReference vr[], size_t nvr,
                                           const fmiInteger order[], fmiReal value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return c ? fail(c, "fmiGetRealOutputDerivatives: not supported by " MODEL_NAME " (maxOutputDerivativeOrder is 0)")
             : fmiError;
}

/* ---- stepping ---- */
fmiStatus FMI(fmiDoStep)(fmiComponent c, fmiReal currentCommunicationPoint, fmiReal communicationStepSize,
                         fmiBoolean newStep)
{
    Instance *m = c;
    double t = currentCommunicationPoint, h = communicationStepSize;
    (void)newStep;
    if (!allowed(m, "fmiDoStep", S_INITIALIZED))
        return fmiError;
    if (check_step(m, "fmiDoStep", t, h) != fmiOK)
        return fmiError;
    m->r[X] += m->r[K] * m->r[U] * h;
    m->steps += 1;
    m->time = t + h;
    say(m, fmiOK, "logCalls", "fmiDoStep: stepped from %s to %s", num(t).text, num(m->time).text);
    return fmiOK;
}

fmiStatus FMI(fmiCancelStep)(fmiComponent c)
{
    return c ? fail(c, "fmiCancelStep: " MODEL_NAME " has no asynchronous step to cancel") : fmiError;
}

fmiStatus FMI(fmiGetStatus)(fmiComponent c, const fmiStatusKind s, fmiStatus *value)
{
    (void)value;
    return c ? fail(c, "fmiGetStatus: status kind %d not available (" MODEL_NAME " never returns fmiPending)", (int)s)
             : fmiError;
}

fmiStatus FMI(fmiGetRealStatus)(fmiComponent c, const fmiStatusKind s, fmiReal *value)
{
    Instance *m = c;
    if (!allowed(m, "fmiGetRealStatus", S_INITIALIZED | S_TERMINATED))
        return fmiError;
    if (s != fmiLastSuccessfulTime || value == NULL)
        return fail(m, "fmiGetRealStatus: status kind %d not available (fmiLastSuccessfulTime is)", (int)s);
    *value = m->time;
    return fmiOK;
}

fmiStatus FMI(fmiGetIntegerStatus)(fmiComponent c, const fmiStatusKind s, fmiInteger *value)
{
    (void)value;
    return c ? fail(c, "fmiGetIntegerStatus: status kind %d not available", (int)s) : fmiError;
}

fmiStatus FMI(fmiGetBooleanStatus)(fmiComponent c, const fmiStatusKind s, fmiBoolean *value)
{
    (void)value;
    return c ? fail(c, "fmiGetBooleanStatus: status kind %d not available", (int)s) : fmiError;
}

fmiStatus FMI(fmiGetStringStatus)(fmiComponent c, const fmiStatusKind s, fmiString *value)
{
    (void)value;
    return c ? fail(c, "fmiGetStringStatus: status kind %d not available", (int)s) : fmiError;
}
