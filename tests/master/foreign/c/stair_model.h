/* The Stair model of the foreign test FMUs that end the run and exchange every scalar type
 * (Fmi1Stair, C2Stair, F3Stair; one C file per FMI version includes this). Each variable is
 * held as a double (every value the tests use is exact in one); the version's getters and
 * setters convert to its C types and check the variable's type.
 *
 * doStep(t, h): echo = r_in + n_in + 10 b_in + 100 e_in and twice = 2 n_in from the inputs at t
 * (held over the step), count += 1, clock = the FMU's time at the end of the step. A step that
 * reaches stop_at (s) ends there: clock = stop_at, and the FMU asks to end the run (ENDED) or,
 * with terminates = false, says it could not go on (DISCARDED). A step after that is refused.
 * Outputs from count: level = height count, odd = count mod 2, mode = 1 + count mod 3, and in
 * FMI 3.0 count in every integer width (u64 = 2^40 + count) and half = count / 2 (Float32).
 *
 * A model file defines N_VARS and VARS (name, type, start; in value-reference order, the first
 * V_TWICE + 1 in the order of the enum below) before including this file. */
#include <math.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>

enum { V_HEIGHT, V_STOP_AT, V_TERMINATES, V_R_IN, V_N_IN, V_B_IN, V_E_IN, V_CLOCK, V_COUNT, V_LEVEL,
       V_ODD, V_MODE, V_ECHO, V_TWICE };
typedef enum { STEP_DONE, STEP_ENDED, STEP_DISCARDED, STEP_REFUSED } StepResult;

typedef struct {
    const char *name;
    const char *type; /* the FMI type name; Enumeration for an enumeration */
    double start;
} Var;

typedef struct {
    double v[N_VARS];
    double time;
    int ended;
} Stair;

static const Var VARS[N_VARS];

static void stair_outputs(Stair *s)
{
    double count = s->v[V_COUNT];
    s->v[V_CLOCK] = s->time;
    s->v[V_LEVEL] = s->v[V_HEIGHT] * count;
    s->v[V_ODD] = fmod(count, 2.0);
    s->v[V_MODE] = 1.0 + fmod(count, 3.0);
    for (int i = V_TWICE + 1; i < N_VARS; i++) /* FMI 3.0: count in other types */
        s->v[i] = strcmp(VARS[i].name, "u64") == 0 ? ldexp(1.0, 40) + count
                  : strcmp(VARS[i].name, "half") == 0 ? count / 2.0 : count;
}

static Stair *stair_new(double start_time)
{
    Stair *s = calloc(1, sizeof *s);
    if (s == NULL)
        return NULL;
    for (int i = 0; i < N_VARS; i++)
        s->v[i] = VARS[i].start;
    s->time = start_time;
    stair_outputs(s);
    return s;
}

static StepResult stair_step(Stair *s, double t, double h)
{
    double end = t + h;
    if (s->ended || fabs(t - s->time) > 1e-9 * (1.0 + fabs(t)))
        return STEP_REFUSED;
    s->v[V_ECHO] = s->v[V_R_IN] + s->v[V_N_IN] + 10.0 * s->v[V_B_IN] + 100.0 * s->v[V_E_IN];
    s->v[V_TWICE] = 2.0 * s->v[V_N_IN];
    s->v[V_COUNT] += 1.0;
    if (end >= s->v[V_STOP_AT] - 1e-9 * (1.0 + fabs(end))) {
        s->ended = 1;
        end = fmin(end, s->v[V_STOP_AT]);
    }
    s->time = end;
    stair_outputs(s);
    if (!s->ended)
        return STEP_DONE;
    return s->v[V_TERMINATES] != 0.0 ? STEP_ENDED : STEP_DISCARDED;
}

/* 1 when every value reference names a variable of one of the types (a space-separated list). */
static int stair_refs(const unsigned int vr[], size_t nvr, const char *types)
{
    for (size_t i = 0; i < nvr; i++) {
        const char *found;
        size_t length;
        if (vr[i] >= N_VARS)
            return 0;
        found = strstr(types, VARS[vr[i]].type);
        length = strlen(VARS[vr[i]].type);
        if (found == NULL || (found != types && found[-1] != ' ') || (found[length] != ' ' && found[length] != '\0'))
            return 0;
    }
    return 1;
}
