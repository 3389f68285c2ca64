/* C2Ramp: no inputs, y = a + b*t at the FMU's own time t (setupExperiment's startTime, then
 * advanced by every step).
 * Value references: y 0 (output), a 1 and b 2 (fixed parameters). */
#define N_REALS 3
#include "fmi2_frame.h"

enum { Y, A, B };

static const RealVar REALS[N_REALS] = {{"y", VAR_OUTPUT, 0.0}, {"a", VAR_FIXED, 0.0}, {"b", VAR_FIXED, 1.0}};

static void model_outputs(Instance *m) { m->r[Y] = m->r[A] + m->r[B] * m->time; }
static void model_start(Instance *m) { model_outputs(m); }
static void model_step(Instance *m, double h)
{
    (void)h; /* y follows the time, set by fmi2DoStep after this */
    (void)m;
}
