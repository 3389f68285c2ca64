/* The project's FMI 2.0 co-simulation binary: every fmi2 function of a co-simulation FMU,
 * hosting the FMU's pythonfmu slave class (resources/<module>.py) in CPython.
 *
 * Python is found at run time, never linked: when the host process already runs an
 * interpreter (its symbols are visible through RTLD_DEFAULT, as in FMPy, statically linked or
 * not) that interpreter and its GIL are used, whatever its version from 3.10 on. Otherwise the
 * first of $FSR_FMU_PYTHON, the interpreter recorded at build time (resources/fsr_fmi2.txt)
 * and python3 on PATH that passes its checks is started: each is first run as
 * `python -I fmi2_host.py`, which says its version, libpython, home and site-packages and
 * whether numpy imports; its libpython is then opened, checked to be that version, and
 * started through PyConfig (isolated, no signal handlers, its home), once per process and
 * never finalized. A Python that cannot start makes fmi2Instantiate return NULL with a
 * message; nothing here ends or signals the host. Every call into Python holds the GIL
 * through PyGILState_Ensure/Release, from whatever thread the host calls.
 *
 * The FMI 2.0 co-simulation state machine is enforced here: a call not allowed in the
 * instance's state, an unknown value reference, a variable set when FMI does not allow it, a
 * communication point that is not the FMU's time, or a Python exception returns fmi2Error
 * with a logged message and leaves the instance in the error state (only fmi2Reset,
 * fmi2Terminate, fmi2FreeInstance and the getters are then accepted). fmi2Fatal is returned
 * only when fmi2Reset cannot create the slave again.
 *
 * Real variables are read and written in the slave's float64 buffer (indexed by value
 * reference) without calling Python; the Python side is fmi2_host.py, packed beside it.
 */
#define _GNU_SOURCE /* dladdr, pipe2 */
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <float.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <spawn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>
#include <wchar.h>

#include "fmi2Functions.h"

#define EXPORT __attribute__((visibility("default")))
#define CONFIG_FILE "fsr_fmi2.txt"
#define MESSAGE_SIZE 2048
/* a communication point within this fraction of the step (plus rounding of t) is the FMU's time */
#define TIME_TOLERANCE 1e-6

extern char **environ;

/* ------------------------------------------------------------------ the Python C API, by pointer */
/* Only functions of the stable ABI that no version from 3.10 on deprecates, plus those
 * needed to start an interpreter (PyConfig); each path resolves what it calls. */
typedef struct _object PyObject;
typedef ssize_t Py_ssize_t;
typedef int PyGILState_STATE;
typedef struct {
    void *buf;
    PyObject *obj;
    Py_ssize_t len;
    Py_ssize_t itemsize;
    int readonly;
    int ndim;
    char *format;
    Py_ssize_t *shape;
    Py_ssize_t *strides;
    Py_ssize_t *suboffsets;
    void *internal;
} Py_buffer;
#define PyBUF_WRITABLE 0x0001
#define PyBUF_ND 0x0008
#define PyBUF_READ 0x100
#define PyBUF_WRITE 0x200
/* PyStatus: the same layout from 3.8 to 3.13 */
typedef struct {
    int type;
    const char *func;
    const char *err_msg;
    int exitcode;
} PyStatus;

static struct {
    int (*IsInitialized)(void);
    const char *(*GetVersion)(void);
    PyGILState_STATE (*GILEnsure)(void);
    void (*GILRelease)(PyGILState_STATE);
    void (*IncRef)(PyObject *);
    void (*DecRef)(PyObject *);
    PyObject *(*ImportModule)(const char *);
    PyObject *(*GetAttrString)(PyObject *, const char *);
    PyObject *(*Call)(PyObject *, ...);
    PyObject *(*FromDouble)(double);
    PyObject *(*FromLong)(long);
    long (*AsLong)(PyObject *);
    PyObject *(*FromString)(const char *);
    const char *(*AsUTF8AndSize)(PyObject *, Py_ssize_t *);
    Py_ssize_t (*ListSize)(PyObject *);
    PyObject *(*ListItem)(PyObject *, Py_ssize_t);
    int (*ListAppend)(PyObject *, PyObject *);
    int (*Contains)(PyObject *, PyObject *);
    PyObject *(*TupleItem)(PyObject *, Py_ssize_t);
    char *(*BytesAsString)(PyObject *);
    Py_ssize_t (*BytesSize)(PyObject *);
    PyObject *(*MemoryView)(char *, Py_ssize_t, int);
    void (*ErrClear)(void);
    int (*GetBuffer)(PyObject *, Py_buffer *, int);
    void (*ReleaseBuffer)(Py_buffer *);
    int (*IsTrue)(PyObject *);
    PyObject *(*Str)(PyObject *);
    PyObject *None;
    /* the pending exception: PyErr_GetRaisedException from 3.12, where PyErr_Fetch is deprecated */
    PyObject *(*GetRaisedException)(void);
    void (*ErrFetch)(PyObject **, PyObject **, PyObject **);
    void (*ErrNormalize)(PyObject **, PyObject **, PyObject **);
    /* starting an interpreter (a host without Python) */
    void (*ConfigInitIsolated)(void *);
    PyStatus (*ConfigSetBytesString)(void *, void *, const char *);
    void (*ConfigClear)(void *);
    PyStatus (*InitializeFromConfig)(const void *);
    int (*StatusException)(PyStatus);
    void *(*SaveThread)(void);
} py;

typedef struct { const char *name; void *slot; } Symbol;
#define SYMBOL(field, name) {name, &py.field}
static const Symbol RUNNING[] = {
    SYMBOL(IsInitialized, "Py_IsInitialized"), SYMBOL(GetVersion, "Py_GetVersion"),
    SYMBOL(GILEnsure, "PyGILState_Ensure"), SYMBOL(GILRelease, "PyGILState_Release"),
    SYMBOL(IncRef, "Py_IncRef"), SYMBOL(DecRef, "Py_DecRef"), SYMBOL(ImportModule, "PyImport_ImportModule"),
    SYMBOL(GetAttrString, "PyObject_GetAttrString"), SYMBOL(Call, "PyObject_CallFunctionObjArgs"),
    SYMBOL(FromDouble, "PyFloat_FromDouble"), SYMBOL(FromLong, "PyLong_FromLong"),
    SYMBOL(AsLong, "PyLong_AsLong"), SYMBOL(FromString, "PyUnicode_FromString"),
    SYMBOL(AsUTF8AndSize, "PyUnicode_AsUTF8AndSize"), SYMBOL(ListSize, "PyList_Size"),
    SYMBOL(ListItem, "PyList_GetItem"), SYMBOL(ListAppend, "PyList_Append"),
    SYMBOL(Contains, "PySequence_Contains"), SYMBOL(TupleItem, "PyTuple_GetItem"),
    SYMBOL(BytesAsString, "PyBytes_AsString"), SYMBOL(BytesSize, "PyBytes_Size"),
    SYMBOL(MemoryView, "PyMemoryView_FromMemory"), SYMBOL(ErrClear, "PyErr_Clear"),
    SYMBOL(GetBuffer, "PyObject_GetBuffer"), SYMBOL(ReleaseBuffer, "PyBuffer_Release"),
    SYMBOL(IsTrue, "PyObject_IsTrue"), SYMBOL(Str, "PyObject_Str"), SYMBOL(None, "_Py_NoneStruct"),
};
static const Symbol RAISED[] = {SYMBOL(GetRaisedException, "PyErr_GetRaisedException")};
static const Symbol FETCHED[] = {SYMBOL(ErrFetch, "PyErr_Fetch"), SYMBOL(ErrNormalize, "PyErr_NormalizeException")};
static const Symbol STARTING[] = {
    SYMBOL(ConfigInitIsolated, "PyConfig_InitIsolatedConfig"), SYMBOL(ConfigSetBytesString, "PyConfig_SetBytesString"),
    SYMBOL(ConfigClear, "PyConfig_Clear"), SYMBOL(InitializeFromConfig, "Py_InitializeFromConfig"),
    SYMBOL(StatusException, "PyStatus_Exception"), SYMBOL(SaveThread, "PyEval_SaveThread"),
};
#undef SYMBOL
#define COUNT(array) (sizeof array / sizeof *array)

/* PyConfig is not in the stable ABI: where it keeps `home` in each version (LP64), checked
 * against every installed version's headers by tests/interop/test_any_python.py */
static const struct { int minor; size_t home; } PYCONFIG_HOME[] = {{10, 256}, {11, 280}, {12, 288}, {13, 296}};
#define PYCONFIG_SIZE 1024 /* more than sizeof(PyConfig) of any of them (448 in 3.13) */
_Static_assert(sizeof(void *) == 8 && sizeof(wchar_t) == 4, "the PyConfig layouts above are those of LP64 Linux");

/* What every copy of this binary in the process shares (each FMU has a copy, with statics of
 * its own): the lock around finding and starting Python, and why starting it failed, if it
 * did. Each copy publishes its own (itself made RTLD_GLOBAL), then takes the first one
 * published: the global scope only grows at its end, so every copy takes the same. */
typedef struct {
    pthread_mutex_t lock;
    char failure[MESSAGE_SIZE];
} Shared;
static Shared own_shared = {PTHREAD_MUTEX_INITIALIZER, ""};
static Shared *shared = &own_shared;
static pthread_once_t shared_found = PTHREAD_ONCE_INIT;
static int python_ready = 0; /* this copy's `py` is resolved and the interpreter runs */

EXPORT Shared *fsr_fmi2_shared_1(void) { return &own_shared; }

static void find_shared(void)
{
    Dl_info self;
    if (dladdr((void *)find_shared, &self) && self.dli_fname)
        dlopen(self.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_GLOBAL);
    Shared *(*first)(void) = (Shared * (*)(void)) dlsym(RTLD_DEFAULT, "fsr_fmi2_shared_1");
    shared = first ? first() : &own_shared;
}

/* ------------------------------------------------------------------ instance */
typedef enum { INSTANTIATED, INITIALIZATION_MODE, STEP_COMPLETE, STEP_FAILED, TERMINATED, ERROR, FATAL } State;
static const char *const STATE_NAMES[] = {"instantiated", "initializationMode", "stepComplete",
                                          "stepFailed", "terminated", "error", "fatal"};
#define IN(state) (1u << (state))
#define ANY_LIVE (IN(INSTANTIATED) | IN(INITIALIZATION_MODE) | IN(STEP_COMPLETE) | IN(STEP_FAILED) | IN(TERMINATED) | IN(ERROR))
#define READABLE (IN(INITIALIZATION_MODE) | IN(STEP_COMPLETE) | IN(STEP_FAILED) | IN(TERMINATED) | IN(ERROR))
#define WRITABLE (IN(INSTANTIATED) | IN(INITIALIZATION_MODE) | IN(STEP_COMPLETE))

/* the variable table fmi2_host.table gives: one byte per value reference */
enum { TYPE_MASK = 0x0f, REAL = 1, INTEGER = 2, BOOLEAN = 3, STRING = 4,
       SET_BEFORE_STEPS = 0x10, SET_DURING_STEPS = 0x20, READ_BY_PYTHON = 0x40 };
static const char *const TYPE_NAMES[] = {"", "Real", "Integer", "Boolean", "String"};

typedef struct {
    char *name;
    char *resources; /* the folder */
    char *guid, *module, *slave_class, *host_module, *python; /* python: the build's interpreter */
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment environment;
    int logging_on, visible;
    State state;
    double time;
    PyObject *host, *slave, *do_step, *queue, *names;
    Py_buffer reals;
    int has_reals;
    unsigned char *table;
    size_t n_vars;
} Instance;

/* ------------------------------------------------------------------ logging */
/* one message to the host's logger, in `category` (NULL: the one of its status) */
static void emit(const Instance *fmu, fmi2Status status, const char *category, const char *text)
{
    static const char *const CATEGORIES[] = {"logAll", "logStatusWarning", "logStatusDiscard",
                                             "logStatusError", "logStatusFatal"};
    char escaped[2 * MESSAGE_SIZE];
    size_t n = 0;
    if (!fmu->logger || (status == fmi2OK && !fmu->logging_on))
        return;
    for (const char *c = text; *c && n < sizeof escaped - 2; ++c) {
        if (*c == '#')
            escaped[n++] = '#'; /* FMI reads #...# as a variable reference */
        escaped[n++] = *c;
    }
    escaped[n] = '\0';
    if (!category || !*category)
        category = CATEGORIES[status <= fmi2Fatal ? status : 0];
    fmu->logger(fmu->environment, fmu->name, status, category, "%s", escaped);
}

static void log_message(const Instance *fmu, fmi2Status status, const char *format, ...)
{
    char text[MESSAGE_SIZE];
    va_list arguments;
    va_start(arguments, format);
    vsnprintf(text, sizeof text, format, arguments);
    va_end(arguments);
    emit(fmu, status, NULL, text);
}

/* fmi2Error (the instance goes to the error state) with a message naming the call */
static fmi2Status fail(Instance *fmu, const char *call, const char *format, ...)
{
    char text[MESSAGE_SIZE];
    int n = snprintf(text, sizeof text, "%s: ", call);
    va_list arguments;
    va_start(arguments, format);
    vsnprintf(text + n, sizeof text - n, format, arguments);
    va_end(arguments);
    emit(fmu, fmi2Error, NULL, text);
    if (fmu->state != FATAL)
        fmu->state = ERROR;
    return fmi2Error;
}

static int allowed(Instance *fmu, const char *call, unsigned states)
{
    if (states & IN(fmu->state))
        return 1;
    fail(fmu, call, "not allowed in state %s", STATE_NAMES[fmu->state]);
    return 0;
}

/* ------------------------------------------------------------------ Python helpers (GIL held) */
/* the pending Python exception as one line, through fmi2_host.describe */
static void describe_exception(Instance *fmu, char *text, size_t size)
{
    PyObject *type = NULL, *value = NULL, *traceback = NULL, *line = NULL, *describe;
    if (py.GetRaisedException) {
        value = py.GetRaisedException();
    } else {
        py.ErrFetch(&type, &value, &traceback);
        py.ErrNormalize(&type, &value, &traceback);
    }
    describe = fmu->host ? py.GetAttrString(fmu->host, "describe") : NULL;
    if (describe && value)
        line = py.Call(describe, value, traceback ? traceback : py.None, NULL);
    else if (value) /* fmi2_host itself could not be imported */
        line = py.Str(value);
    const char *utf8 = line ? py.AsUTF8AndSize(line, NULL) : NULL;
    snprintf(text, size, "%s", utf8 ? utf8 : "a Python exception that could not be described");
    py.ErrClear();
    for (PyObject **object = (PyObject *[]){type, value, traceback, line, describe}, **end = object + 5; object < end; ++object)
        if (*object)
            py.DecRef(*object);
}

static fmi2Status python_failure(Instance *fmu, const char *call)
{
    char text[MESSAGE_SIZE];
    describe_exception(fmu, text, sizeof text);
    return fail(fmu, call, "%s", text);
}

/* forward what the slave logged (pythonfmu's log queue), in its categories, to the host's logger */
static fmi2Status drain_log(Instance *fmu, const char *call)
{
    if (!fmu->queue || py.ListSize(fmu->queue) <= 0)
        return fmi2OK;
    PyObject *drain = py.GetAttrString(fmu->host, "drain");
    PyObject *messages = drain ? py.Call(drain, fmu->queue, NULL) : NULL;
    if (drain)
        py.DecRef(drain);
    if (!messages)
        return python_failure(fmu, call);
    for (Py_ssize_t i = 0, n = py.ListSize(messages); i < n; ++i) {
        PyObject *entry = py.ListItem(messages, i);
        long status = py.AsLong(py.TupleItem(entry, 0));
        const char *category = py.AsUTF8AndSize(py.TupleItem(entry, 1), NULL), *text = py.AsUTF8AndSize(py.TupleItem(entry, 2), NULL);
        emit(fmu, status >= fmi2OK && status <= fmi2Fatal ? (fmi2Status)status : fmi2Error, category, text ? text : "");
    }
    py.DecRef(messages);
    return fmi2OK;
}

/* the variable name of a value reference, for messages */
static void variable_name(Instance *fmu, fmi2ValueReference vr, char *name, size_t size)
{
    const char *text = NULL;
    name[0] = '\0';
    if (!fmu->names || vr >= fmu->n_vars)
        return;
    PyGILState_STATE gil = py.GILEnsure();
    text = py.AsUTF8AndSize(py.TupleItem(fmu->names, vr), NULL);
    snprintf(name, size, " (%s)", text ? text : "?");
    if (!text)
        py.ErrClear();
    py.GILRelease(gil);
}

/* every vr names a variable of `type`, settable now when `setting`; *python: some need Python */
static int check_references(Instance *fmu, const char *call, const fmi2ValueReference vr[], size_t nvr,
                            const void *values, int type, int setting, int *python)
{
    char name[256];
    if (nvr > 0 && (!vr || !values)) {
        fail(fmu, call, "%zu value references but a NULL array", nvr);
        return 0;
    }
    *python = type != REAL || !fmu->has_reals;
    for (size_t i = 0; i < nvr; ++i) {
        unsigned flags = vr[i] < fmu->n_vars ? fmu->table[vr[i]] : 0;
        if ((flags & TYPE_MASK) != (unsigned)type) {
            variable_name(fmu, vr[i], name, sizeof name);
            fail(fmu, call, "value reference %u%s is not a%s %s variable of this FMU", vr[i], name,
                 type == INTEGER ? "n" : "", TYPE_NAMES[type]);
            return 0;
        }
        if (setting) {
            int during = fmu->state == STEP_COMPLETE;
            if (!(flags & (during ? SET_DURING_STEPS : SET_BEFORE_STEPS))) {
                variable_name(fmu, vr[i], name, sizeof name);
                fail(fmu, call, "value reference %u%s cannot be set in state %s (%s)", vr[i], name,
                     STATE_NAMES[fmu->state], during ? "only inputs and tunable parameters can" : "only parameters and inputs can");
                return 0;
            }
        } else if (flags & READ_BY_PYTHON) {
            *python = 1;
        }
    }
    return 1;
}

/* values of `type` through fmi2_host.get_values / set_values (the slave's pythonfmu methods) */
static fmi2Status exchange(Instance *fmu, const char *call, const char *function, int type,
                           const fmi2ValueReference vr[], size_t nvr, void *values, size_t value_size)
{
    fmi2Status status = fmi2OK;
    PyGILState_STATE gil = py.GILEnsure();
    PyObject *method = py.GetAttrString(fmu->host, function);
    PyObject *kind = py.FromLong(type);
    PyObject *references = py.MemoryView((char *)vr, (Py_ssize_t)(nvr * sizeof *vr), PyBUF_READ);
    PyObject *view = py.MemoryView(values, (Py_ssize_t)(nvr * value_size), strcmp(function, "get_values") ? PyBUF_READ : PyBUF_WRITE);
    PyObject *result = method && kind && references && view ? py.Call(method, fmu->slave, kind, references, view, NULL) : NULL;
    if (!result)
        status = python_failure(fmu, call);
    for (PyObject **object = (PyObject *[]){method, kind, references, view, result}, **end = object + 5; object < end; ++object)
        if (*object)
            py.DecRef(*object);
    if (status == fmi2OK)
        status = drain_log(fmu, call);
    py.GILRelease(gil);
    return status;
}

/* a method of the slave with up to three arguments (new references, consumed); fmi2OK or fmi2Error */
static fmi2Status call_slave(Instance *fmu, const char *call, const char *method, PyObject *a, PyObject *b, PyObject *c)
{
    PyObject *function = py.GetAttrString(fmu->slave, method);
    PyObject *result = function ? py.Call(function, a, b, c, NULL) : NULL;
    fmi2Status status = result ? fmi2OK : python_failure(fmu, call);
    for (PyObject **object = (PyObject *[]){function, result, a, b, c}, **end = object + 5; object < end; ++object)
        if (*object)
            py.DecRef(*object);
    if (status == fmi2OK)
        status = drain_log(fmu, call);
    return status;
}

static void release_slave(Instance *fmu)
{
    if (fmu->has_reals)
        py.ReleaseBuffer(&fmu->reals);
    fmu->has_reals = 0;
    for (PyObject **object = (PyObject *[]){fmu->slave, fmu->do_step, fmu->queue, fmu->names}, **end = object + 4; object < end; ++object)
        if (*object)
            py.DecRef(*object);
    fmu->slave = fmu->do_step = fmu->queue = fmu->names = NULL;
    free(fmu->table);
    fmu->table = NULL;
    fmu->n_vars = 0;
}

/* a new slave from fmi2_host.instantiate -> (slave, table, real buffer or None, log queue, names) */
static int create_slave(Instance *fmu, const char *call)
{
    PyObject *instantiate = py.GetAttrString(fmu->host, "instantiate");
    PyObject *arguments[5] = {py.FromString(fmu->module), py.FromString(fmu->slave_class),
                              py.FromString(fmu->name), py.FromString(fmu->resources), py.FromLong(fmu->visible)};
    PyObject *made = instantiate ? py.Call(instantiate, arguments[0], arguments[1], arguments[2], arguments[3], arguments[4], NULL) : NULL;
    for (int i = 0; i < 5; ++i)
        if (arguments[i])
            py.DecRef(arguments[i]);
    if (instantiate)
        py.DecRef(instantiate);
    if (!made) {
        python_failure(fmu, call);
        return 0;
    }
    PyObject *table = py.TupleItem(made, 1), *buffer = py.TupleItem(made, 2);
    fmu->slave = py.TupleItem(made, 0);
    fmu->queue = py.TupleItem(made, 3);
    fmu->names = py.TupleItem(made, 4);
    py.IncRef(fmu->slave);
    py.IncRef(fmu->queue);
    py.IncRef(fmu->names);
    fmu->do_step = py.GetAttrString(fmu->slave, "do_step");
    Py_ssize_t n = py.BytesSize(table);
    fmu->table = malloc(n > 0 ? (size_t)n : 1);
    int ok = fmu->table && fmu->do_step;
    if (fmu->table) {
        memcpy(fmu->table, py.BytesAsString(table), (size_t)n);
        fmu->n_vars = (size_t)n;
    }
    if (ok && buffer != py.None) {
        ok = py.GetBuffer(buffer, &fmu->reals, PyBUF_WRITABLE | PyBUF_ND) == 0;
        fmu->has_reals = ok;
    }
    py.DecRef(made);
    if (!ok) {
        python_failure(fmu, call);
        release_slave(fmu);
    }
    return ok;
}

/* ------------------------------------------------------------------ finding Python */
/* every symbol of `table` from `library` into `py`; else false, naming the missing one */
static int resolve(void *library, const Symbol *table, size_t n, char *why, size_t size)
{
    for (size_t i = 0; i < n; ++i) {
        void *address = dlsym(library, table[i].name);
        if (!address) {
            snprintf(why, size, "its Python has no %s", table[i].name);
            return 0;
        }
        memcpy(table[i].slot, &address, sizeof address);
    }
    return 1;
}

/* what every path calls: the running interpreter's functions and one way to fetch an exception */
static int resolve_running(void *library, char *why, size_t size)
{
    py.GetRaisedException = NULL;
    return resolve(library, RUNNING, COUNT(RUNNING), why, size)
           && (resolve(library, RAISED, COUNT(RAISED), why, size) || resolve(library, FETCHED, COUNT(FETCHED), why, size));
}

/* the minor version of a "3.x..." version string at least 3.10, else 0 */
static int minor_version(const char *version)
{
    int major = 0, minor = 0;
    return sscanf(version, "%d.%d", &major, &minor) == 2 && major == 3 && minor >= 10 ? minor : 0;
}

/* a Python to try in a host without one: where it came from, and what its probe said */
typedef struct {
    char origin[64], executable[PATH_MAX];
    char version[32], libpython[PATH_MAX], home[2 * PATH_MAX], site[8192], problem[512];
} Candidate;

/* `python` on PATH, in `found`; false if no folder of PATH has it */
static int on_path(const char *python, char *found, size_t size)
{
    const char *path = getenv("PATH");
    for (const char *folder = path; folder && *folder;) {
        size_t n = strcspn(folder, ":");
        snprintf(found, size, "%.*s/%s", (int)n, folder, python);
        if (n > 0 && access(found, X_OK) == 0)
            return 1;
        folder += n + (folder[n] == ':');
    }
    return 0;
}

/* run `executable -I script` (fmi2_host.py's probe); its output (stdout and stderr) in out */
static void run_probe(const char *executable, const char *script, char *out, size_t size)
{
    int ends[2];
    pid_t child;
    char *arguments[] = {(char *)executable, "-I", (char *)script, NULL};
    posix_spawn_file_actions_t actions;
    out[0] = '\0';
    if (pipe2(ends, O_CLOEXEC) != 0)
        return;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, ends[1], STDOUT_FILENO);
    posix_spawn_file_actions_adddup2(&actions, ends[1], STDERR_FILENO);
    int failed = posix_spawn(&child, executable, &actions, NULL, arguments, environ);
    posix_spawn_file_actions_destroy(&actions);
    close(ends[1]);
    size_t n = 0;
    char rest[4096];
    for (ssize_t got = 1; !failed && got != 0;) { /* read to the end, so that the child never blocks */
        got = n + 1 < size ? read(ends[0], out + n, size - 1 - n) : read(ends[0], rest, sizeof rest);
        if (got < 0 && errno != EINTR)
            break;
        if (got > 0 && n + 1 < size)
            n += (size_t)got;
    }
    out[n] = '\0';
    close(ends[0]);
    /* the answer is judged by its last line (done=1), not by the exit status: a host that
     * ignores SIGCHLD leaves no status to wait for */
    while (!failed && waitpid(child, NULL, 0) < 0 && errno == EINTR)
        ;
}

/* probe the candidate at candidate->executable: false with candidate->problem saying why not */
static int probe(Candidate *candidate, const Instance *fmu)
{
    char output[16384], script[PATH_MAX], *last = "";
    int done = 0;
    if (access(candidate->executable, X_OK) != 0) {
        snprintf(candidate->problem, sizeof candidate->problem, "%s", strerror(errno));
        return 0;
    }
    snprintf(script, sizeof script, "%s/%s.py", fmu->resources, fmu->host_module);
    run_probe(candidate->executable, script, output, sizeof output);
    struct { const char *key; char *value; size_t size; } keys[] = {
        {"version=", candidate->version, sizeof candidate->version},
        {"libpython=", candidate->libpython, sizeof candidate->libpython},
        {"home=", candidate->home, sizeof candidate->home}, {"site=", candidate->site, sizeof candidate->site},
        {"problem=", candidate->problem, sizeof candidate->problem}};
    for (char *line = strtok(output, "\n"); line; line = strtok(NULL, "\n")) {
        done = strcmp(line, "done=1") == 0;
        last = line;
        for (size_t i = 0; i < COUNT(keys); ++i)
            if (strncmp(line, keys[i].key, strlen(keys[i].key)) == 0)
                snprintf(keys[i].value, keys[i].size, "%s", line + strlen(keys[i].key));
    }
    if (!done)
        snprintf(candidate->problem, sizeof candidate->problem, "it did not answer the probe (%.400s)",
                 *last ? last : "no output");
    return done && !candidate->problem[0];
}

/* where PyConfig of this candidate's version keeps `home`, or 0 */
static size_t home_offset(const char *version)
{
    int minor = minor_version(version);
    for (size_t i = 0; i < COUNT(PYCONFIG_HOME); ++i)
        if (PYCONFIG_HOME[i].minor == minor)
            return PYCONFIG_HOME[i].home;
    return 0;
}

/* the candidate's libpython loaded and resolved, of the version its python said; else NULL */
static void *load_libpython(Candidate *candidate)
{
    char *problem = candidate->problem;
    size_t size = sizeof candidate->problem;
    if (!home_offset(candidate->version)) {
        snprintf(problem, size, "Python %s: this FMU starts Python 3.10 to 3.13 (a host running Python "
                 "of a later version lends its own)", candidate->version);
        return NULL;
    }
    void *library = dlopen(candidate->libpython, RTLD_NOW | RTLD_LOCAL); /* global once it runs */
    if (!library) {
        snprintf(problem, size, "cannot load its libpython (%s)", dlerror());
        return NULL;
    }
    if (!resolve_running(library, problem, size) || !resolve(library, STARTING, COUNT(STARTING), problem, size)) {
        dlclose(library);
        return NULL;
    }
    const char *version = py.GetVersion();
    size_t n = strlen(candidate->version);
    if (strncmp(version, candidate->version, n) != 0 || version[n] != '.') {
        snprintf(problem, size, "its libpython %s is Python %.*s, not %s", candidate->libpython,
                 (int)strcspn(version, " "), version, candidate->version);
        dlclose(library);
        return NULL;
    }
    return library;
}

/* start the resolved libpython as an isolated interpreter with the candidate's home; no
 * signal handlers (they are the host's); false with the reason PyStatus gives */
static int initialize(Candidate *candidate)
{
    _Alignas(16) unsigned char config[PYCONFIG_SIZE];
    memset(config, 0, sizeof config);
    py.ConfigInitIsolated(config);
    PyStatus status = py.ConfigSetBytesString(config, config + home_offset(candidate->version), candidate->home);
    if (!py.StatusException(status))
        status = py.InitializeFromConfig(config);
    py.ConfigClear(config);
    if (py.StatusException(status)) {
        snprintf(candidate->problem, sizeof candidate->problem, "it could not start: %s%s%s",
                 status.func ? status.func : "", status.func ? ": " : "", status.err_msg ? status.err_msg : "no reason given");
        return 0;
    }
    py.SaveThread(); /* the GIL is taken per call from now on */
    return 1;
}

/* the next candidate of the order (FSR_FMU_PYTHON, the recorded interpreter, python3 on
 * PATH) into `candidate`; false when there is none left */
static int next_candidate(const Instance *fmu, int *index, Candidate *candidate)
{
    const char *named = getenv("FSR_FMU_PYTHON");
    memset(candidate, 0, sizeof *candidate);
    switch ((*index)++) {
    case 0:
        if (!named || !*named)
            return next_candidate(fmu, index, candidate);
        snprintf(candidate->origin, sizeof candidate->origin, "FSR_FMU_PYTHON");
        snprintf(candidate->executable, sizeof candidate->executable, "%s", named);
        return 1;
    case 1:
        snprintf(candidate->origin, sizeof candidate->origin, "the build's interpreter");
        snprintf(candidate->executable, sizeof candidate->executable, "%s", fmu->python);
        return 1;
    case 2:
        snprintf(candidate->origin, sizeof candidate->origin, "python3 on PATH");
        if (!on_path("python3", candidate->executable, sizeof candidate->executable)) {
            candidate->executable[0] = '\0';
            snprintf(candidate->problem, sizeof candidate->problem, "not found");
        }
        return 1;
    default:
        return 0;
    }
}

/* a host without Python: the first candidate that passes its checks, started; `report`: which
 * (and the candidates refused before it) or why none; `site`: its site-packages */
static int start_own_python(const Instance *fmu, char *report, size_t size, char *site, size_t site_size)
{
    Candidate candidate;
    char refused[MESSAGE_SIZE] = "";
    size_t n = 0;
    for (int index = 0; next_candidate(fmu, &index, &candidate);) {
        if (!candidate.problem[0] && probe(&candidate, fmu) && load_libpython(&candidate)) {
            if (!initialize(&candidate)) {
                snprintf(shared->failure, sizeof shared->failure, "%s %s: %s", candidate.origin,
                         candidate.executable, candidate.problem);
                snprintf(report, size, "%s", shared->failure);
                return 0;
            }
            dlopen(candidate.libpython, RTLD_NOW | RTLD_NOLOAD | RTLD_GLOBAL); /* for extension modules */
            snprintf(report, size, "started Python %s of %s %s (libpython %s, home %s)%s%s", candidate.version,
                     candidate.origin, candidate.executable, candidate.libpython, candidate.home,
                     n ? "; refused before it: " : "", refused);
            snprintf(site, site_size, "%s", candidate.site);
            return 1;
        }
        n += (size_t)snprintf(refused + n, sizeof refused - n, "%s%s%s%s: %s", n ? "; " : "", candidate.origin,
                              candidate.executable[0] ? " " : "", candidate.executable, candidate.problem);
        n = n < sizeof refused ? n : sizeof refused - 1;
    }
    snprintf(report, size, "no Python to start: %s", refused);
    return 0;
}

/* the FMU's folder on sys.path and fmi2_host imported; `site`: the site-packages of the python
 * whose interpreter this call started (fmi2_host.prepare adds them), else NULL (GIL held) */
static int load_host(Instance *fmu, const char *site, const char *call)
{
    PyObject *sys = py.ImportModule("sys");
    PyObject *path = sys ? py.GetAttrString(sys, "path") : NULL;
    PyObject *folder = py.FromString(fmu->resources);
    int ok = path && folder && (py.Contains(path, folder) == 1 || py.ListAppend(path, folder) == 0);
    for (PyObject **object = (PyObject *[]){sys, path, folder}, **end = object + 3; object < end; ++object)
        if (*object)
            py.DecRef(*object);
    fmu->host = ok ? py.ImportModule(fmu->host_module) : NULL;
    if (fmu->host && site) {
        PyObject *prepare = py.GetAttrString(fmu->host, "prepare");
        PyObject *folders = py.FromString(site);
        PyObject *result = prepare && folders ? py.Call(prepare, folders, NULL) : NULL;
        ok = result != NULL;
        for (PyObject **object = (PyObject *[]){prepare, folders, result}, **end = object + 3; object < end; ++object)
            if (*object)
                py.DecRef(*object);
    }
    if (!fmu->host || !ok) {
        python_failure(fmu, call);
        return 0;
    }
    return 1;
}

/* Python resolved and running, the host's or one started here (which is logged); a Python
 * started here has the site-packages of its python on sys.path before the shared lock is
 * released (another FMU's thread may import at once), added through this FMU's fmi2_host,
 * then loaded: false with the reason in `why` (empty when logged already) */
static int start_python(Instance *fmu, char *why, size_t size)
{
    char site[8192];
    pthread_once(&shared_found, find_shared);
    pthread_mutex_lock(&shared->lock);
    int (*running)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    int ok = python_ready, started = 0;
    why[0] = '\0';
    if (!ok && running && running()) { /* the host's interpreter, or the one another FMU started */
        ok = resolve_running(RTLD_DEFAULT, why, size) && minor_version(py.GetVersion());
        if (ok)
            snprintf(why, size, "uses the process's Python %.*s", (int)strcspn(py.GetVersion(), " "), py.GetVersion());
        else if (!why[0])
            snprintf(why, size, "the Python of this process is %.12s: this FMU needs 3.10 or later", py.GetVersion());
    } else if (!ok && shared->failure[0]) {
        snprintf(why, size, "Python failed to start earlier in this process: %s", shared->failure);
    } else if (!ok) {
        ok = started = start_own_python(fmu, why, size, site, sizeof site);
    }
    python_ready = ok;
    if (ok && why[0]) /* which Python, when this call found it */
        log_message(fmu, fmi2OK, "fmi2Instantiate: %s", why);
    if (started) {
        PyGILState_STATE gil = py.GILEnsure();
        ok = load_host(fmu, site, "fmi2Instantiate");
        if (!ok && fmu->host)
            py.DecRef(fmu->host);
        fmu->host = ok ? fmu->host : NULL;
        py.GILRelease(gil);
    }
    pthread_mutex_unlock(&shared->lock);
    if (ok || started)
        why[0] = '\0';
    return ok;
}

/* ------------------------------------------------------------------ the FMU's configuration */
static char *copy(const char *text)
{
    return text ? strdup(text) : NULL;
}

/* the resources folder of a file URI (file:///a/b, file:/a/b, file://localhost/a/b) or a path */
static char *resources_folder(const char *location)
{
    const char *path = location;
    if (strncmp(path, "file://localhost/", 17) == 0)
        path += 16;
    else if (strncmp(path, "file://", 7) == 0)
        path += 7;
    else if (strncmp(path, "file:", 5) == 0)
        path += 5;
    char *folder = malloc(strlen(path) + 1), *out = folder;
    if (!folder)
        return NULL;
    for (; *path; ++path) {
        unsigned code;
        if (*path == '%' && sscanf(path + 1, "%2x", &code) == 1) {
            *out++ = (char)code;
            path += 2;
        } else {
            *out++ = *path;
        }
    }
    while (out > folder + 1 && out[-1] == '/')
        --out;
    *out = '\0';
    return folder;
}

/* read resources/fsr_fmi2.txt (key=value lines written by fsr_cosim.fmi_binary) */
static int read_configuration(Instance *fmu, char *why, size_t size)
{
    char file[4096], line[4096];
    snprintf(file, sizeof file, "%s/%s", fmu->resources, CONFIG_FILE);
    FILE *stream = fopen(file, "r");
    if (!stream) {
        snprintf(why, size, "cannot read %s", file);
        return 0;
    }
    struct { const char *key; char **field; } keys[] = {
        {"guid", &fmu->guid}, {"module", &fmu->module}, {"class", &fmu->slave_class},
        {"host", &fmu->host_module}, {"python", &fmu->python}};
    while (fgets(line, sizeof line, stream)) {
        line[strcspn(line, "\r\n")] = '\0';
        char *equals = strchr(line, '=');
        if (!equals)
            continue;
        *equals = '\0';
        for (size_t i = 0; i < sizeof keys / sizeof *keys; ++i)
            if (strcmp(line, keys[i].key) == 0 && !*keys[i].field)
                *keys[i].field = copy(equals + 1);
    }
    fclose(stream);
    for (size_t i = 0; i < sizeof keys / sizeof *keys; ++i)
        if (!*keys[i].field) {
            snprintf(why, size, "%s has no %s", file, keys[i].key);
            return 0;
        }
    return 1;
}

static void free_instance(Instance *fmu)
{
    char **fields[] = {&fmu->name, &fmu->resources, &fmu->guid, &fmu->module, &fmu->slave_class,
                       &fmu->host_module, &fmu->python};
    for (size_t i = 0; i < sizeof fields / sizeof *fields; ++i)
        free(*fields[i]);
    free(fmu);
}

/* ------------------------------------------------------------------ fmi2 functions */
EXPORT const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
EXPORT const char *fmi2GetVersion(void) { return fmi2Version; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                     fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn)
{
    char why[MESSAGE_SIZE] = "";
    if (!instanceName || !functions)
        return NULL;
    Instance *fmu = calloc(1, sizeof *fmu);
    if (!fmu)
        return NULL;
    fmu->name = copy(instanceName);
    fmu->logger = functions->logger;
    fmu->environment = functions->componentEnvironment;
    fmu->logging_on = loggingOn;
    fmu->visible = visible;
    fmu->state = INSTANTIATED;
    if (!fmu->name)
        snprintf(why, sizeof why, "out of memory");
    else if (fmuType != fmi2CoSimulation)
        snprintf(why, sizeof why, "this FMU is for co-simulation only, not model exchange");
    else if (!fmuResourceLocation || !(fmu->resources = resources_folder(fmuResourceLocation)))
        snprintf(why, sizeof why, "no resource location");
    else if (read_configuration(fmu, why, sizeof why) && (!fmuGUID || strcmp(fmuGUID, fmu->guid) != 0))
        snprintf(why, sizeof why, "GUID %s is not this FMU's %s", fmuGUID ? fmuGUID : "(NULL)", fmu->guid);
    if (!why[0] && start_python(fmu, why, sizeof why)) {
        PyGILState_STATE gil = py.GILEnsure();
        int ok = (fmu->host || load_host(fmu, NULL, "fmi2Instantiate")) && create_slave(fmu, "fmi2Instantiate")
                 && drain_log(fmu, "fmi2Instantiate") == fmi2OK;
        if (!ok) {
            release_slave(fmu);
            if (fmu->host)
                py.DecRef(fmu->host);
        }
        py.GILRelease(gil);
        if (ok)
            return fmu;
        free_instance(fmu); /* the reason is logged */
        return NULL;
    }
    if (fmu->name && why[0])
        log_message(fmu, fmi2Error, "fmi2Instantiate: %s", why);
    free_instance(fmu);
    return NULL;
}

EXPORT void fmi2FreeInstance(fmi2Component c)
{
    Instance *fmu = c;
    if (!fmu)
        return;
    PyGILState_STATE gil = py.GILEnsure();
    release_slave(fmu);
    py.DecRef(fmu->host);
    py.GILRelease(gil);
    free_instance(fmu);
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories, const fmi2String categories[])
{
    Instance *fmu = c;
    (void)nCategories;
    (void)categories;
    if (!fmu || !allowed(fmu, "fmi2SetDebugLogging", ANY_LIVE))
        return fmi2Error;
    fmu->logging_on = loggingOn;
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                                      fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Instance *fmu = c;
    if (!fmu || !allowed(fmu, "fmi2SetupExperiment", IN(INSTANTIATED)))
        return fmi2Error;
    if (!isfinite(startTime))
        return fail(fmu, "fmi2SetupExperiment", "start time %g s is not finite", startTime);
    if (stopTimeDefined && !(stopTime >= startTime))
        return fail(fmu, "fmi2SetupExperiment", "stop time %g s is before the start time %g s", stopTime, startTime);
    fmu->time = startTime;
    PyGILState_STATE gil = py.GILEnsure();
    fmi2Status status = call_slave(fmu, "fmi2SetupExperiment", "setup_experiment", py.FromDouble(startTime),
                                   stopTimeDefined ? py.FromDouble(stopTime) : (py.IncRef(py.None), py.None),
                                   toleranceDefined ? py.FromDouble(tolerance) : (py.IncRef(py.None), py.None));
    py.GILRelease(gil);
    return status;
}

/* a transition through a slave method without arguments: from state `from` to `to` */
static fmi2Status transition(Instance *fmu, const char *call, const char *method, unsigned from, State to)
{
    if (!fmu || !allowed(fmu, call, from))
        return fmi2Error;
    PyGILState_STATE gil = py.GILEnsure();
    fmi2Status status = call_slave(fmu, call, method, NULL, NULL, NULL);
    py.GILRelease(gil);
    if (status == fmi2OK)
        fmu->state = to;
    return status;
}

EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    return transition(c, "fmi2EnterInitializationMode", "enter_initialization_mode", IN(INSTANTIATED), INITIALIZATION_MODE);
}

EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    return transition(c, "fmi2ExitInitializationMode", "exit_initialization_mode", IN(INITIALIZATION_MODE), STEP_COMPLETE);
}

EXPORT fmi2Status fmi2Terminate(fmi2Component c)
{
    return transition(c, "fmi2Terminate", "terminate", IN(STEP_COMPLETE) | IN(STEP_FAILED) | IN(ERROR), TERMINATED);
}

EXPORT fmi2Status fmi2Reset(fmi2Component c)
{
    Instance *fmu = c;
    if (!fmu || !allowed(fmu, "fmi2Reset", ANY_LIVE))
        return fmi2Error;
    PyGILState_STATE gil = py.GILEnsure();
    release_slave(fmu);
    int ok = create_slave(fmu, "fmi2Reset") && drain_log(fmu, "fmi2Reset") == fmi2OK;
    py.GILRelease(gil);
    fmu->time = 0.0;
    fmu->state = ok ? INSTANTIATED : FATAL;
    return ok ? fmi2OK : fmi2Fatal;
}

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    Instance *fmu = c;
    int python;
    if (!fmu || !allowed(fmu, "fmi2GetReal", READABLE) || !check_references(fmu, "fmi2GetReal", vr, nvr, value, REAL, 0, &python))
        return fmi2Error;
    if (python)
        return exchange(fmu, "fmi2GetReal", "get_values", REAL, vr, nvr, value, sizeof *value);
    const double *reals = fmu->reals.buf;
    for (size_t i = 0; i < nvr; ++i)
        value[i] = reals[vr[i]];
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    Instance *fmu = c;
    int python;
    if (!fmu || !allowed(fmu, "fmi2SetReal", WRITABLE) || !check_references(fmu, "fmi2SetReal", vr, nvr, value, REAL, 1, &python))
        return fmi2Error;
    if (python)
        return exchange(fmu, "fmi2SetReal", "set_values", REAL, vr, nvr, (void *)value, sizeof *value);
    double *reals = fmu->reals.buf;
    for (size_t i = 0; i < nvr; ++i)
        reals[vr[i]] = value[i];
    return fmi2OK;
}

/* Integer and Boolean (both int) through the slave's pythonfmu methods */
static fmi2Status get_ints(Instance *fmu, const char *call, int type, const fmi2ValueReference vr[], size_t nvr, int value[])
{
    int python;
    if (!fmu || !allowed(fmu, call, READABLE) || !check_references(fmu, call, vr, nvr, value, type, 0, &python))
        return fmi2Error;
    return nvr ? exchange(fmu, call, "get_values", type, vr, nvr, value, sizeof *value) : fmi2OK;
}

static fmi2Status set_ints(Instance *fmu, const char *call, int type, const fmi2ValueReference vr[], size_t nvr, const int value[])
{
    int python;
    if (!fmu || !allowed(fmu, call, WRITABLE) || !check_references(fmu, call, vr, nvr, value, type, 1, &python))
        return fmi2Error;
    return nvr ? exchange(fmu, call, "set_values", type, vr, nvr, (void *)value, sizeof *value) : fmi2OK;
}

EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    return get_ints(c, "fmi2GetInteger", INTEGER, vr, nvr, value);
}

EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    return set_ints(c, "fmi2SetInteger", INTEGER, vr, nvr, value);
}

EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    return get_ints(c, "fmi2GetBoolean", BOOLEAN, vr, nvr, value);
}

EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    return set_ints(c, "fmi2SetBoolean", BOOLEAN, vr, nvr, value);
}

/* String variables are refused at instantiation (fmi2_host.instantiate): only the checks remain */
EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    Instance *fmu = c;
    int python;
    if (!fmu || !allowed(fmu, "fmi2GetString", READABLE) || !check_references(fmu, "fmi2GetString", vr, nvr, value, STRING, 0, &python))
        return fmi2Error;
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    Instance *fmu = c;
    int python;
    if (!fmu || !allowed(fmu, "fmi2SetString", WRITABLE) || !check_references(fmu, "fmi2SetString", vr, nvr, value, STRING, 1, &python))
        return fmi2Error;
    return fmi2OK;
}

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                             fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Instance *fmu = c;
    const double t = currentCommunicationPoint, h = communicationStepSize;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!fmu || !allowed(fmu, "fmi2DoStep", IN(STEP_COMPLETE)))
        return fmi2Error;
    if (!(isfinite(h) && h > 0.0))
        return fail(fmu, "fmi2DoStep", "step size %g s at t = %.17g s: must be finite and > 0", h, t);
    /* hosts keep time as t0 + k h, as a running sum or in integer ns: they agree to rounding */
    double slack = TIME_TOLERANCE * h + 8.0 * DBL_EPSILON * fmax(fabs(t), fabs(fmu->time));
    if (!(fabs(t - fmu->time) <= slack))
        return fail(fmu, "fmi2DoStep", "communication point %.17g s is not the FMU's time %.17g s", t, fmu->time);
    PyGILState_STATE gil = py.GILEnsure();
    PyObject *start = py.FromDouble(t), *step = py.FromDouble(h);
    PyObject *result = start && step ? py.Call(fmu->do_step, start, step, NULL) : NULL;
    int done = result ? py.IsTrue(result) : -1;
    fmi2Status status = done < 0 ? python_failure(fmu, "fmi2DoStep") : fmi2OK;
    for (PyObject **object = (PyObject *[]){start, step, result}, **end = object + 3; object < end; ++object)
        if (*object)
            py.DecRef(*object);
    if (status == fmi2OK)
        status = drain_log(fmu, "fmi2DoStep");
    py.GILRelease(gil);
    if (status != fmi2OK)
        return status;
    if (!done) { /* the slave said why in its log */
        fmu->state = STEP_FAILED;
        return fmi2Discard;
    }
    fmu->time = t + h;
    return fmi2OK;
}

EXPORT fmi2Status fmi2CancelStep(fmi2Component c)
{
    Instance *fmu = c;
    return fmu ? fail(fmu, "fmi2CancelStep", "not allowed in state %s (steps are never asynchronous)", STATE_NAMES[fmu->state]) : fmi2Error;
}

#define STATUS_STATES (IN(STEP_COMPLETE) | IN(STEP_FAILED) | IN(TERMINATED))

static fmi2Status no_status(Instance *fmu, const char *call)
{
    log_message(fmu, fmi2Discard, "%s: no such status (steps are never asynchronous)", call);
    return fmi2Discard;
}

EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    Instance *fmu = c;
    (void)s;
    (void)value;
    if (!fmu || !allowed(fmu, "fmi2GetStatus", STATUS_STATES))
        return fmi2Error;
    return no_status(fmu, "fmi2GetStatus");
}

EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    Instance *fmu = c;
    if (!fmu || !allowed(fmu, "fmi2GetRealStatus", STATUS_STATES))
        return fmi2Error;
    if (s != fmi2LastSuccessfulTime || !value)
        return no_status(fmu, "fmi2GetRealStatus");
    *value = fmu->time;
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    Instance *fmu = c;
    (void)s;
    (void)value;
    if (!fmu || !allowed(fmu, "fmi2GetIntegerStatus", STATUS_STATES))
        return fmi2Error;
    return no_status(fmu, "fmi2GetIntegerStatus");
}

EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    Instance *fmu = c;
    if (!fmu || !allowed(fmu, "fmi2GetBooleanStatus", STATUS_STATES))
        return fmi2Error;
    if (s != fmi2Terminated || !value)
        return no_status(fmu, "fmi2GetBooleanStatus");
    *value = fmi2False; /* the slave never asks to end the simulation */
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    Instance *fmu = c;
    (void)s;
    (void)value;
    if (!fmu || !allowed(fmu, "fmi2GetStringStatus", STATUS_STATES))
        return fmi2Error;
    return no_status(fmu, "fmi2GetStringStatus");
}

/* capabilities the model description declares false */
static fmi2Status unsupported(fmi2Component c, const char *call, const char *capability)
{
    Instance *fmu = c;
    return fmu ? fail(fmu, call, "not supported (%s is false in the model description)", capability) : fmi2Error;
}

EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    (void)FMUstate;
    return unsupported(c, "fmi2GetFMUstate", "canGetAndSetFMUstate");
}

EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    (void)FMUstate;
    return unsupported(c, "fmi2SetFMUstate", "canGetAndSetFMUstate");
}

EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    (void)FMUstate;
    return unsupported(c, "fmi2FreeFMUstate", "canGetAndSetFMUstate");
}

EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    (void)FMUstate;
    (void)size;
    return unsupported(c, "fmi2SerializedFMUstateSize", "canSerializeFMUstate");
}

EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)
{
    (void)FMUstate;
    (void)serializedState;
    (void)size;
    return unsupported(c, "fmi2SerializeFMUstate", "canSerializeFMUstate");
}

EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size, fmi2FMUstate *FMUstate)
{
    (void)serializedState;
    (void)size;
    (void)FMUstate;
    return unsupported(c, "fmi2DeSerializeFMUstate", "canSerializeFMUstate");
}

EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                               const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                               const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    return unsupported(c, "fmi2GetDirectionalDerivative", "providesDirectionalDerivative");
}

EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                              const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives", "canInterpolateInputs");
}

EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                               const fmi2Integer order[], fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder > 0");
}
