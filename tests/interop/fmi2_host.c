/* A plain C host for FMI 2.0 co-simulation binaries, driven by a script of calls on its command
 * line; it links nothing but libc and libdl (no Python), and dlopens the binary as it is.
 *
 * usage: fmi2_host BINARY RESOURCE_URI GUID CALL...
 *
 * Each CALL prints one line "CALL -> STATUS" (OK, Warning, Discard, Error, Fatal, Pending; or
 * "instance"/"null" for instantiate); what the FMU logs goes to stderr. Lists are
 * comma-separated; VRS value references, VALUES numbers (nan and inf allowed) or strings.
 *   instantiate                 a new instance (co-simulation, logging on), the current one
 *   use:I                       the I-th instance instantiated (0-based) becomes current
 *   setup:T0  enter  exit  terminate  reset  free  cancel  debug:0|1
 *   platform  version           fmi2GetTypesPlatform, fmi2GetVersion (print what they return)
 *   step:T:H                    fmi2DoStep(T, H)
 *   run:N:T0:H:VRS              N steps from t_k = T0 + k H to t_k+1 (as FMPy steps), each
 *                               followed by a line "row t v..." of the Reals VRS (%.17g);
 *                               stops at the first status not OK
 *   threads:N:STEPS:H:VRS       N threads at once, each with its own instance from instantiate
 *                               to free (STEPS steps of H), then a line "row i v..." of each
 *                               thread's Reals VRS (at most 64); the worst status of all
 *   fmu|BINARY|RESOURCE_URI|GUID  (one argument) loads another FMU, current from now on
 *   together:STEPS:H            one thread for each FMU loaded (the first included), each
 *                               instantiating at the same instant (logging on), then as
 *                               threads (no VRS)
 *   case:NAME                   the calls after it are a new case: prints "case:NAME -> begin"
 *                               on stdout and "case:NAME" on stderr; instances count from 0
 *   getreal:VRS  setreal:VRS:VALUES  getinteger:VRS  setinteger:VRS:VALUES
 *   getboolean:VRS  setboolean:VRS:VALUES  getstring:VRS  setstring:VRS:VALUES
 *   status  realstatus  integerstatus  booleanstatus  stringstatus
 *   getstate  setstate  freestate  serializedsize  serialize  deserialize
 *   directional  inputderivatives  outputderivatives
 * Values read are printed on a line "values v...". The exit code is 0 unless the binary or
 * one of its functions cannot be loaded (2) or the script is wrong (3).
 */
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define MAX_VALUES 4096
#define MAX_INSTANCES 256

#define MAX_FMUS 8

/* the FMUs loaded: the binary, its resource URI and GUID; the last one is current */
static struct { void *binary; const char *resources, *guid; } fmus[MAX_FMUS];
static size_t n_fmus = 0;

static void *symbol(void *binary, const char *name)
{
    void *address = dlsym(binary, name);
    if (!address) {
        fprintf(stderr, "fmi2_host: %s: %s\n", name, dlerror());
        exit(2);
    }
    return address;
}
#define F(name) ((name##TYPE *)symbol(fmus[n_fmus - 1].binary, #name))
#define FW(name) ((name##TYPE *)symbol(w->binary, #name))

/* load the FMU whose binary is at `path`; false when it cannot be loaded */
static int load(const char *path, const char *resources, const char *guid)
{
    void *binary = n_fmus < MAX_FMUS ? dlopen(path, RTLD_NOW | RTLD_LOCAL) : NULL;
    if (!binary) {
        fprintf(stderr, "fmi2_host: %s: %s\n", path, n_fmus < MAX_FMUS ? dlerror() : "too many FMUs");
        return 0;
    }
    fmus[n_fmus].binary = binary;
    fmus[n_fmus].resources = resources;
    fmus[n_fmus++].guid = guid;
    return 1;
}

static void logger(fmi2ComponentEnvironment environment, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)environment;
    char text[8192];
    va_list arguments;
    va_start(arguments, message);
    vsnprintf(text, sizeof text, message, arguments);
    va_end(arguments);
    fprintf(stderr, "[%s] %d %s: %s\n", instance, status, category, text);
}

static const char *const STATUS[] = {"OK", "Warning", "Discard", "Error", "Fatal", "Pending"};

/* one thread of "threads": its own instance from instantiate to free, then the Reals vr */
typedef struct {
    void *binary;
    const char *guid, *resources;
    pthread_barrier_t *start; /* NULL, or every worker instantiates when all are ready */
    long steps;
    double h;
    size_t n;
    const fmi2ValueReference *vr;
    fmi2Real values[64];
    int status;
    char name[32];
} Worker;

static void *work(void *argument)
{
    Worker *w = argument;
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    if (w->start)
        pthread_barrier_wait(w->start);
    fmi2Component c = FW(fmi2Instantiate)(w->name, fmi2CoSimulation, w->guid, w->resources, &callbacks, fmi2False, w->start != NULL);
    w->status = c ? fmi2OK : fmi2Fatal;
    if (c && w->status == fmi2OK)
        w->status = FW(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    if (c && w->status == fmi2OK)
        w->status = FW(fmi2EnterInitializationMode)(c);
    if (c && w->status == fmi2OK)
        w->status = FW(fmi2ExitInitializationMode)(c);
    for (long k = 0; c && k < w->steps && w->status == fmi2OK; ++k)
        w->status = FW(fmi2DoStep)(c, k * w->h, w->h, fmi2True);
    if (c && w->status == fmi2OK)
        w->status = FW(fmi2GetReal)(c, w->vr, w->n, w->values);
    if (c && w->status == fmi2OK)
        w->status = FW(fmi2Terminate)(c);
    if (c)
        FW(fmi2FreeInstance)(c);
    return NULL;
}

static size_t split(char *text, char **items)
{
    size_t n = 0;
    for (char *item = strtok(text, ","); item && n < MAX_VALUES; item = strtok(NULL, ","))
        items[n++] = item;
    return n;
}

static size_t references(char *text, fmi2ValueReference *vr)
{
    static char *items[MAX_VALUES];
    size_t n = text ? split(text, items) : 0;
    for (size_t i = 0; i < n; ++i)
        vr[i] = (fmi2ValueReference)strtoul(items[i], NULL, 10);
    return n;
}

int main(int argc, char **argv)
{
    static fmi2ValueReference vr[MAX_VALUES];
    static fmi2Real reals[MAX_VALUES];
    static fmi2Integer ints[MAX_VALUES];
    static fmi2String strings[MAX_VALUES];
    static char *items[MAX_VALUES];
    fmi2Component instances[MAX_INSTANCES];
    size_t n_instances = 0;
    fmi2Component c = NULL;
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2FMUstate state = NULL;
    fmi2Byte bytes[16];
    if (argc < 4) {
        fprintf(stderr, "usage: fmi2_host BINARY RESOURCE_URI GUID CALL...\n");
        return 3;
    }
    if (!load(argv[1], argv[2], argv[3]))
        return 2;
    for (int a = 4; a < argc; ++a) {
        char call[4096];
        snprintf(call, sizeof call, "%s", argv[a]);
        if (!strncmp(call, "fmu|", 4)) {
            char *path = strtok(call + 4, "|"), *resources = strtok(NULL, "|"), *guid = strtok(NULL, "|");
            if (!path || !resources || !guid || !load(path, strdup(resources), strdup(guid)))
                return 2;
            continue;
        }
        char *name = strtok(call, ":"), *first = strtok(NULL, ":"), *second = strtok(NULL, ":");
        char *third = strtok(NULL, ":"), *fourth = strtok(NULL, ":");
        int status = -1;
        size_t n;
        if (!strcmp(name, "instantiate")) {
            char instance[32];
            snprintf(instance, sizeof instance, "i%zu", n_instances);
            c = F(fmi2Instantiate)(instance, fmi2CoSimulation, fmus[n_fmus - 1].guid, fmus[n_fmus - 1].resources,
                                   &callbacks, fmi2False, fmi2True);
            if (n_instances < MAX_INSTANCES)
                instances[n_instances++] = c;
            printf("%s -> %s\n", argv[a], c ? "instance" : "null");
            continue;
        } else if (!strcmp(name, "platform") || !strcmp(name, "version")) {
            printf("%s -> %s\n", argv[a], name[0] == 'p' ? F(fmi2GetTypesPlatform)() : F(fmi2GetVersion)());
            continue;
        } else if (!strcmp(name, "case")) {
            n_instances = 0;
            c = NULL;
            printf("%s -> begin\n", argv[a]);
            fflush(stdout);
            fprintf(stderr, "%s\n", argv[a]);
            continue;
        } else if (!strcmp(name, "threads") || !strcmp(name, "together")) {
            static Worker workers[16];
            pthread_t threads[16];
            pthread_barrier_t start;
            int together = name[1] == 'o';
            size_t count = together ? n_fmus : strtoul(first, NULL, 10);
            count = count > 16 ? 16 : count;
            n = together ? 0 : references(fourth, vr);
            pthread_barrier_init(&start, NULL, (unsigned)count);
            for (size_t i = 0; i < count; ++i) {
                size_t f = together ? i : n_fmus - 1;
                workers[i] = (Worker){fmus[f].binary, fmus[f].guid, fmus[f].resources, together ? &start : NULL,
                                      strtol(together ? first : second, NULL, 10), strtod(together ? second : third, NULL),
                                      n > 64 ? 64 : n, vr};
                snprintf(workers[i].name, sizeof workers[i].name, "t%zu", i);
                pthread_create(&threads[i], NULL, work, &workers[i]);
            }
            status = fmi2OK;
            for (size_t i = 0; i < count; ++i) {
                pthread_join(threads[i], NULL);
                printf("row %zu", i);
                for (size_t j = 0; j < workers[i].n; ++j)
                    printf(" %.17g", workers[i].values[j]);
                printf("\n");
                if (workers[i].status > status)
                    status = workers[i].status;
            }
            pthread_barrier_destroy(&start);
        } else if (!strcmp(name, "use")) {
            size_t i = strtoul(first, NULL, 10);
            c = i < n_instances ? instances[i] : NULL;
            printf("%s -> %s\n", argv[a], c ? "instance" : "null");
            continue;
        } else if (!strcmp(name, "free")) {
            F(fmi2FreeInstance)(c);
            for (size_t i = 0; i < n_instances; ++i)
                if (instances[i] == c)
                    instances[i] = NULL;
            c = NULL;
            printf("%s -> done\n", argv[a]);
            continue;
        } else if (!strcmp(name, "setup")) {
            status = F(fmi2SetupExperiment)(c, fmi2False, 0.0, first ? strtod(first, NULL) : 0.0, fmi2False, 0.0);
        } else if (!strcmp(name, "enter")) {
            status = F(fmi2EnterInitializationMode)(c);
        } else if (!strcmp(name, "exit")) {
            status = F(fmi2ExitInitializationMode)(c);
        } else if (!strcmp(name, "terminate")) {
            status = F(fmi2Terminate)(c);
        } else if (!strcmp(name, "reset")) {
            status = F(fmi2Reset)(c);
        } else if (!strcmp(name, "cancel")) {
            status = F(fmi2CancelStep)(c);
        } else if (!strcmp(name, "debug")) {
            status = F(fmi2SetDebugLogging)(c, first && atoi(first), 0, NULL);
        } else if (!strcmp(name, "step")) {
            status = F(fmi2DoStep)(c, strtod(first, NULL), strtod(second, NULL), fmi2True);
        } else if (!strcmp(name, "run")) {
            long steps = strtol(first, NULL, 10);
            double t0 = strtod(second, NULL), h = strtod(third, NULL);
            n = references(fourth, vr);
            status = fmi2OK;
            for (long k = 0; k < steps && status == fmi2OK; ++k) {
                double t = t0 + k * h, next = t0 + (k + 1) * h;
                status = F(fmi2DoStep)(c, t, next - t, fmi2True);
                if (status == fmi2OK)
                    status = F(fmi2GetReal)(c, vr, n, reals);
                if (status == fmi2OK) {
                    printf("row %.17g", next);
                    for (size_t i = 0; i < n; ++i)
                        printf(" %.17g", reals[i]);
                    printf("\n");
                }
            }
        } else if (!strcmp(name, "getreal") || !strcmp(name, "getinteger") || !strcmp(name, "getboolean")
                   || !strcmp(name, "getstring")) {
            n = references(first, vr);
            if (name[3] == 'r')
                status = F(fmi2GetReal)(c, vr, n, reals);
            else if (name[3] == 'i')
                status = F(fmi2GetInteger)(c, vr, n, ints);
            else if (name[3] == 'b')
                status = F(fmi2GetBoolean)(c, vr, n, ints);
            else
                status = F(fmi2GetString)(c, vr, n, strings);
            if (status <= fmi2Warning) {
                printf("values");
                for (size_t i = 0; i < n; ++i)
                    name[3] == 'r' ? printf(" %.17g", reals[i]) : name[3] == 's' ? printf(" %s", strings[i]) : printf(" %d", ints[i]);
                printf("\n");
            }
        } else if (!strcmp(name, "setreal") || !strcmp(name, "setinteger") || !strcmp(name, "setboolean")
                   || !strcmp(name, "setstring")) {
            n = references(first, vr);
            size_t m = second ? split(second, items) : 0;
            if (m != n) {
                fprintf(stderr, "fmi2_host: %s: %zu references, %zu values\n", argv[a], n, m);
                return 3;
            }
            for (size_t i = 0; i < n; ++i) {
                reals[i] = strtod(items[i], NULL);
                ints[i] = atoi(items[i]);
                strings[i] = items[i];
            }
            if (name[3] == 'r')
                status = F(fmi2SetReal)(c, vr, n, reals);
            else if (name[3] == 'i')
                status = F(fmi2SetInteger)(c, vr, n, ints);
            else if (name[3] == 'b')
                status = F(fmi2SetBoolean)(c, vr, n, ints);
            else
                status = F(fmi2SetString)(c, vr, n, strings);
        } else if (!strcmp(name, "status")) {
            fmi2Status value;
            status = F(fmi2GetStatus)(c, fmi2DoStepStatus, &value);
        } else if (!strcmp(name, "realstatus")) {
            status = F(fmi2GetRealStatus)(c, fmi2LastSuccessfulTime, reals);
        } else if (!strcmp(name, "integerstatus")) {
            status = F(fmi2GetIntegerStatus)(c, fmi2DoStepStatus, ints);
        } else if (!strcmp(name, "booleanstatus")) {
            status = F(fmi2GetBooleanStatus)(c, fmi2Terminated, ints);
        } else if (!strcmp(name, "stringstatus")) {
            status = F(fmi2GetStringStatus)(c, fmi2PendingStatus, strings);
        } else if (!strcmp(name, "getstate")) {
            status = F(fmi2GetFMUstate)(c, &state);
        } else if (!strcmp(name, "setstate")) {
            status = F(fmi2SetFMUstate)(c, state);
        } else if (!strcmp(name, "freestate")) {
            status = F(fmi2FreeFMUstate)(c, &state);
        } else if (!strcmp(name, "serializedsize")) {
            size_t size;
            status = F(fmi2SerializedFMUstateSize)(c, state, &size);
        } else if (!strcmp(name, "serialize")) {
            status = F(fmi2SerializeFMUstate)(c, state, bytes, sizeof bytes);
        } else if (!strcmp(name, "deserialize")) {
            status = F(fmi2DeSerializeFMUstate)(c, bytes, sizeof bytes, &state);
        } else if (!strcmp(name, "directional")) {
            fmi2ValueReference known = 0, unknown = 0;
            fmi2Real dv = 1.0, out;
            status = F(fmi2GetDirectionalDerivative)(c, &unknown, 1, &known, 1, &dv, &out);
        } else if (!strcmp(name, "inputderivatives")) {
            fmi2Integer order = 1;
            fmi2Real value = 0.0;
            status = F(fmi2SetRealInputDerivatives)(c, vr, 1, &order, &value);
        } else if (!strcmp(name, "outputderivatives")) {
            fmi2Integer order = 1;
            fmi2Real value;
            status = F(fmi2GetRealOutputDerivatives)(c, vr, 1, &order, &value);
        } else {
            fprintf(stderr, "fmi2_host: unknown call %s\n", argv[a]);
            return 3;
        }
        printf("%s -> %s\n", argv[a], status >= 0 && status <= 5 ? STATUS[status] : "?");
        fflush(stdout);
    }
    return 0;
}
