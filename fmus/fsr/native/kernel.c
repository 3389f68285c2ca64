/* Compiled kernel of the plant: Eq. (19) and its Runge-Kutta integration, for one configuration.
 *
 * The same computation as fsr.robot.Robot.acceleration and fsr.plant.PlantModel.step and
 * advance:
 * the scalar formulas (R3), (R4), (R6), (R7) are not written here but generated from
 * robot.py by fsr.native (traced, one C statement per Python operation, in the same order,
 * into "scalar_generated.h"), and every table (modal functionals, the mass-entry map of
 * (R5), M_0, the load map of (R8), and the Butcher tableau of the scheme, fsr.runge_kutta.DP8)
 * is the numpy model's own, passed in fsr_model. This file holds only the vector glue:
 * modal products, assembly of M (R5) and of the right-hand side (R8), a Cholesky solve, and
 * the loops of an explicit Runge-Kutta step over the tableau's stages.
 *
 * Compiled with -ffp-contract=off so that a*b + c rounds as in Python.
 */
#include <math.h>
#include <string.h>

#define N_Q 16
#define N_RIGID 6
#define N_ELASTIC 10
#define N_MODAL 14       /* u1 pb1 u2 pb2, Lam xi (10) */
#define N_RATES 4        /* ud1 pbd1 ud2 pbd2 */
#define N_MASS 27        /* c_k of (R5) */
#define N_VELOCITY 20    /* g of (R7) */
#define N_ROW (N_MASS + N_VELOCITY + N_Q + N_ELASTIC)  /* [c, g, F, xi + damping xi'] */
#define N_LOAD (N_ROW - N_MASS)                        /* (R8): [g, F, xi + damping xi'] */
#define N_PARAMETERS 15
#define N_STAGES 12      /* stages of the explicit scheme, fsr.runge_kutta.DP8 */

#include "cholesky.h"
#include "scalar_generated.h"

typedef struct {
    double parameters[N_PARAMETERS];   /* lengths, body masses, body moments, outboard masses, moments */
    double modal[N_Q * N_MODAL];       /* q @ modal, row-major (16, 14) */
    double rate_modal[N_Q * N_RATES];  /* qd @ rate_modal, row-major (16, 4) */
    double mass_constant[N_Q * N_Q];   /* M_0, flattened */
    double mass_scale[N_Q * N_Q];      /* P_k(j) of entry j */
    double load_map[N_LOAD * N_Q];     /* row-major (46, 16) */
    double stiffness[N_ELASTIC * N_ELASTIC];  /* the elastic block of K, Eqs. (14)-(15) */
    double tableau[N_STAGES * N_STAGES];  /* a_ij, row-major, strictly lower triangular */
    double weights[N_STAGES];          /* b_i */
    double error5[N_STAGES];           /* weights of the difference to the 5th-order result */
    double error3[N_STAGES];           /* ... to the 3rd-order result */
    int mass_coefficient[N_Q * N_Q];   /* k(j) of entry j */
    double damping;                    /* [s] */
    int rigid;                         /* 1: only the six rigid equations, xi'' = 0 */
} fsr_model;

enum { FSR_OK = 0, FSR_NOT_DEFINITE = 1, FSR_NOT_FINITE = 2 };

const char *fsr_kernel_digest(void) { return FSR_SCALAR_DIGEST; }

/* sizeof(fsr_model), which the loader compares with its own layout of the structure */
int fsr_model_size(void) { return (int)sizeof(fsr_model); }

static void row_times(const double *x, const double *A, int columns, double *out)
{
    for (int k = 0; k < columns; ++k)
        out[k] = 0.0;
    for (int j = 0; j < N_Q; ++j)
        for (int k = 0; k < columns; ++k)
            out[k] += x[j] * A[j * columns + k];
}

/* M (16x16, row-major) and rhs = G F - h - K (q + damping qd) (16) at (q, qd) under F. */
static void assemble(const fsr_model *m, const double *q, const double *qd, const double *F,
                     double *M, double *rhs)
{
    double cosines[4], sines[4], modal[N_MODAL], rates[N_RATES], row[N_ROW];
    for (int i = 0; i < 4; ++i) {
        cosines[i] = cos(q[2 + i]);
        sines[i] = sin(q[2 + i]);
    }
    row_times(q, m->modal, N_MODAL, modal);
    row_times(qd, m->rate_modal, N_RATES, rates);
    fsr_scalar_coefficients(m->parameters, cosines, sines, modal, q + N_RIGID, qd, rates, row);
    memcpy(row + N_MASS + N_VELOCITY, F, N_Q * sizeof(double));
    for (int i = 0; i < N_ELASTIC; ++i)
        row[N_MASS + N_VELOCITY + N_Q + i] = q[N_RIGID + i] + m->damping * qd[N_RIGID + i];
    for (int j = 0; j < N_Q * N_Q; ++j)
        M[j] = m->mass_constant[j] + row[m->mass_coefficient[j]] * m->mass_scale[j];
    for (int i = 0; i < N_Q; ++i)
        rhs[i] = 0.0;
    for (int k = 0; k < N_LOAD; ++k)
        for (int i = 0; i < N_Q; ++i)
            rhs[i] += row[N_MASS + k] * m->load_map[k * N_Q + i];
}

/* Solve A x = b in place (b <- x) for the leading n x n block of the symmetric positive
 * definite A (row-major, leading dimension N_Q; both triangles hold M), by Cholesky
 * (cholesky.h); A is overwritten. */
static int cholesky_solve(double *A, double *b, int n)
{
    if (!cholesky_factor(n, A, N_Q))
        return FSR_NOT_DEFINITE;
    cholesky_solve_factored(n, A, N_Q, b);
    return FSR_OK;
}

static int all_finite(const double *x, int n)
{
    for (int i = 0; i < n; ++i)
        if (!isfinite(x[i]))
            return 0;
    return 1;
}

/* qdd (16) at (q, qd) under F: Eq. (19), M qdd = G F - h - K (q + damping qd). */
int fsr_acceleration(const fsr_model *m, const double *q, const double *qd, const double *F, double *qdd)
{
    double M[N_Q * N_Q];
    if (!all_finite(q, N_Q) || !all_finite(qd, N_Q) || !all_finite(F, N_Q))
        return FSR_NOT_FINITE;
    assemble(m, q, qd, F, M, qdd);
    if (m->rigid) {
        for (int i = N_RIGID; i < N_Q; ++i)
            qdd[i] = 0.0;
        return cholesky_solve(M, qdd, N_RIGID);
    }
    return cholesky_solve(M, qdd, N_Q);
}

/* Inverse dynamics: the generalised force Q = M qdd + h + K (q + damping qd) (16) [N, N m]
 * that gives the acceleration qdd at (q, qd), Eq. (19) read from right to left. */
int fsr_inverse_dynamics(const fsr_model *m, const double *q, const double *qd, const double *qdd, double *Q)
{
    static const double no_load[N_Q];
    double M[N_Q * N_Q], rhs[N_Q];
    if (!all_finite(q, N_Q) || !all_finite(qd, N_Q) || !all_finite(qdd, N_Q))
        return FSR_NOT_FINITE;
    assemble(m, q, qd, no_load, M, rhs);
    for (int i = 0; i < N_Q; ++i) {
        double row = 0.0;
        for (int j = 0; j < N_Q; ++j)
            row += M[i * N_Q + j] * qdd[j];
        Q[i] = row - rhs[i];
    }
    return FSR_OK;
}

/* Mechanical energy T + V [J] at (q, qd): qd^T M qd / 2 + xi^T K xi / 2, Eqs. (13)-(14). */
double fsr_energy(const fsr_model *m, const double *q, const double *qd)
{
    static const double no_load[N_Q];
    double M[N_Q * N_Q], rhs[N_Q], kinetic = 0.0, potential = 0.0;
    assemble(m, q, qd, no_load, M, rhs);
    for (int i = 0; i < N_Q; ++i) {
        double row = 0.0;
        for (int j = 0; j < N_Q; ++j)
            row += M[i * N_Q + j] * qd[j];
        kinetic += qd[i] * row;
    }
    for (int i = 0; i < N_ELASTIC; ++i) {
        double row = 0.0;
        for (int j = 0; j < N_ELASTIC; ++j)
            row += m->stiffness[i * N_ELASTIC + j] * q[N_RIGID + j];
        potential += q[N_RIGID + i] * row;
    }
    return 0.5 * kinetic + 0.5 * potential;
}

/* out = x + h sum_i w_i k_i (16) over the stages, as h * (w @ k) in fsr.plant. */
static void combine(const double *x, const double *w, const double k[N_STAGES][N_Q], int stages,
                    double h, double *out)
{
    for (int i = 0; i < N_Q; ++i) {
        double sum = 0.0;
        for (int j = 0; j < stages; ++j)
            sum += w[j] * k[j][i];
        out[i] = x[i] + h * sum;
    }
}

/* One step of length h of the explicit Runge-Kutta scheme of m->tableau on x = (q, qd),
 * fsr.plant.PlantModel.step: stage i at x + h sum_j a_ij k_j, k_i = (qd, qdd) there, k_1 at
 * x with qdd_start; (q_new, qd_new) = x + h sum_i b_i k_i (q_new, qd_new may be q, qd).
 * e5, e3 (16 + 16, the q part then the qd part) when not NULL: h sum_i E_i k_i. */
static int rk_step(const fsr_model *m, const double *q, const double *qd, const double *F, double h,
                   const double *qdd_start, double *q_new, double *qd_new, double *e5, double *e3)
{
    static const double zero[N_Q];
    double kq[N_STAGES][N_Q], kqd[N_STAGES][N_Q], stage_q[N_Q], stage_qd[N_Q];
    memcpy(kq[0], qd, sizeof(stage_qd));
    memcpy(kqd[0], qdd_start, sizeof(stage_qd));
    for (int s = 1; s < N_STAGES; ++s) {
        const double *a = m->tableau + s * N_STAGES;
        combine(q, a, kq, s, h, stage_q);
        combine(qd, a, kqd, s, h, stage_qd);
        memcpy(kq[s], stage_qd, sizeof(stage_qd));
        const int code = fsr_acceleration(m, stage_q, stage_qd, F, kqd[s]);
        if (code != FSR_OK)
            return code;
    }
    if (e5) {
        combine(zero, m->error5, kq, N_STAGES, h, e5);
        combine(zero, m->error5, kqd, N_STAGES, h, e5 + N_Q);
        combine(zero, m->error3, kq, N_STAGES, h, e3);
        combine(zero, m->error3, kqd, N_STAGES, h, e3 + N_Q);
    }
    combine(q, m->weights, kq, N_STAGES, h, q_new);
    combine(qd, m->weights, kqd, N_STAGES, h, qd_new);
    return FSR_OK;
}

/* n steps of h = T / n on x = (q, qd) with F held, in place, as fsr.plant.PlantModel.advance
 * without step-size control. qdd_first: the acceleration at the start under F when known,
 * else NULL. */
int fsr_advance(const fsr_model *m, double *q, double *qd, const double *F, double T, int n,
                const double *qdd_first)
{
    const double h = T / n;
    double qdd[N_Q];
    for (int step = 0; step < n; ++step) {
        if (step == 0 && qdd_first)
            memcpy(qdd, qdd_first, sizeof(qdd));
        else {
            const int code = fsr_acceleration(m, q, qd, F, qdd);
            if (code != FSR_OK)
                return code;
        }
        const int code = rk_step(m, q, qd, F, h, qdd, q, qd, NULL, NULL);
        if (code != FSR_OK)
            return code;
    }
    return all_finite(q, N_Q) && all_finite(qd, N_Q) ? FSR_OK : FSR_NOT_FINITE;
}

/* One step of length h from (q, qd), whose acceleration under F is qdd, to (q_new, qd_new),
 * with the differences e5, e3 (32 each) to the embedded results, for the step-size control
 * of fsr.plant. */
int fsr_estimated_step(const fsr_model *m, const double *q, const double *qd, const double *F, double h,
                       const double *qdd, double *q_new, double *qd_new, double *e5, double *e3)
{
    const int code = rk_step(m, q, qd, F, h, qdd, q_new, qd_new, e5, e3);
    if (code != FSR_OK)
        return code;
    return all_finite(q_new, N_Q) && all_finite(qd_new, N_Q) ? FSR_OK : FSR_NOT_FINITE;
}
