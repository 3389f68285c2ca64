/* C2Integrator: x' = k*u, exact for an input held over the step (x += k*u*h); x = x0 at
 * fmi2ExitInitializationMode (and read as x0 in initialization mode). No feedthrough.
 * Value references: u 0 (input), x 1 (output), k 2 (tunable parameter), x0 3 (fixed parameter). */
#define N_REALS 4
#include "fmi2_frame.h"

enum { U, X, K, X0 };

static const RealVar REALS[N_REALS] = {
    {"u", VAR_INPUT, 0.0}, {"x", VAR_OUTPUT, 0.0}, {"k", VAR_TUNABLE, 1.0}, {"x0", VAR_FIXED, 0.0}};

static void model_outputs(Instance *m)
{
    if (m->state == S_INIT)
        m->r[X] = m->r[X0];
}
static void model_start(Instance *m) { m->r[X] = m->r[X0]; }
static void model_step(Instance *m, double h) { m->r[X] += m->r[K] * m->r[U] * h; }
