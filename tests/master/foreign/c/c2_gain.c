/* C2Gain and C2GainNoDeps (the same source, another MODEL_IDENTIFIER): y = k*u + b at all
 * times, computed whenever y is read (direct feedthrough).
 * Value references: u 0 (input), y 1 (output), k 2 and b 3 (fixed parameters). */
#define N_REALS 4
#include "fmi2_frame.h"

enum { U, Y, K, B };

static const RealVar REALS[N_REALS] = {
    {"u", VAR_INPUT, 0.0}, {"y", VAR_OUTPUT, 0.0}, {"k", VAR_FIXED, 2.0}, {"b", VAR_FIXED, 0.0}};

static void model_outputs(Instance *m) { m->r[Y] = m->r[K] * m->r[U] + m->r[B]; }
static void model_start(Instance *m) { model_outputs(m); }
static void model_step(Instance *m, double h)
{
    (void)h;
    model_outputs(m);
}
