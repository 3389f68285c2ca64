/* Compiled kernel of the plant: Eq. (19) and its RK4 integration, for one configuration.
 *
 * The same computation as fsr.robot.Robot.acceleration and fsr.plant.PlantModel.advance:
 * the scalar formulas (R3), (R4), (R6), (R7) are not written here but generated from
 * robot.py by fsr.native (traced, one C statement per Python operation, in the same order,
 * into "scalar_generated.h"), and every table (modal functionals, the mass-entry map of
 * (R5), M_0, the load map of (R8)) is the numpy model's own, passed in fsr_model. This file
 * holds only the vector glue: modal products, assembly of M (R5) and of the right-hand
 * side (R8), a Cholesky solve, and the classical RK4 loop.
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

#include "scalar_generated.h"

typedef struct {
    double parameters[N_PARAMETERS];   /* lengths, body masses, body moments, outboard masses, moments */
    double modal[N_Q * N_MODAL];       /* q @ modal, row-major (16, 14) */
    double rate_modal[N_Q * N_RATES];  /* qd @ rate_modal, row-major (16, 4) */
    double mass_constant[N_Q * N_Q];   /* M_0, flattened */
    double mass_scale[N_Q * N_Q];      /* P_k(j) of entry j */
    double load_map[N_LOAD * N_Q];     /* row-major (46, 16) */
    double stiffness[N_ELASTIC * N_ELASTIC];  /* the elastic block of K, Eqs. (14)-(15) */
    int mass_coefficient[N_Q * N_Q];   /* k(j) of entry j */
    double damping;                    /* [s] */
    int rigid;                         /* 1: only the six rigid equations, xi'' = 0 */
} fsr_model;

enum { FSR_OK = 0, FSR_NOT_DEFINITE = 1, FSR_NOT_FINITE = 2 };

const char *fsr_kernel_digest(void) { return FSR_SCALAR_DIGEST; }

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
 * definite A (row-major, leading dimension N_Q), by Cholesky; A is overwritten. */
static int cholesky_solve(double *A, double *b, int n)
{
    for (int j = 0; j < n; ++j) {
        double d = A[j * N_Q + j];
        for (int k = 0; k < j; ++k)
            d -= A[j * N_Q + k] * A[j * N_Q + k];
        if (!(d > 0.0))
            return FSR_NOT_DEFINITE;
        d = sqrt(d);
        A[j * N_Q + j] = d;
        for (int i = j + 1; i < n; ++i) {
            double s = A[i * N_Q + j];
            for (int k = 0; k < j; ++k)
                s -= A[i * N_Q + k] * A[j * N_Q + k];
            A[i * N_Q + j] = s / d;
        }
    }
    for (int i = 0; i < n; ++i) {          /* L y = b */
        double s = b[i];
        for (int k = 0; k < i; ++k)
            s -= A[i * N_Q + k] * b[k];
        b[i] = s / A[i * N_Q + i];
    }
    for (int i = n - 1; i >= 0; --i) {     /* L^T x = y */
        double s = b[i];
        for (int k = i + 1; k < n; ++k)
            s -= A[k * N_Q + i] * b[k];
        b[i] = s / A[i * N_Q + i];
    }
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

/* n classical RK4 steps of h = T / n on x = (q, qd) with F held, in place. qdd_first: the
 * acceleration at the start under F when known, else NULL. Nodes 1/2, 1/2, 1; weights
 * 1/6 (1, 2, 2, 1), as fsr.plant.PlantModel.rk4_step. */
int fsr_advance(const fsr_model *m, double *q, double *qd, const double *F, double T, int n,
                const double *qdd_first)
{
    static const double nodes[3] = {0.5, 0.5, 1.0};
    static const double weights[4] = {1.0, 2.0, 2.0, 1.0};
    const double h = T / n;
    double slope_q[4][N_Q], slope_qd[4][N_Q], stage_q[N_Q], stage_qd[N_Q];
    for (int step = 0; step < n; ++step) {
        for (int s = 0; s < 4; ++s) {
            const double *sq = s == 0 ? q : stage_q, *sqd = s == 0 ? qd : stage_qd;
            memcpy(slope_q[s], sqd, sizeof(stage_qd));
            if (step == 0 && s == 0 && qdd_first)
                memcpy(slope_qd[s], qdd_first, sizeof(stage_qd));
            else {
                const int code = fsr_acceleration(m, sq, sqd, F, slope_qd[s]);
                if (code != FSR_OK)
                    return code;
            }
            if (s < 3) {
                const double a = nodes[s] * h;
                for (int i = 0; i < N_Q; ++i) {
                    stage_q[i] = q[i] + a * slope_q[s][i];
                    stage_qd[i] = qd[i] + a * slope_qd[s][i];
                }
            }
        }
        for (int i = 0; i < N_Q; ++i) {
            double dq = 0.0, dqd = 0.0;
            for (int s = 0; s < 4; ++s) {
                dq += weights[s] * slope_q[s][i];
                dqd += weights[s] * slope_qd[s][i];
            }
            q[i] += h / 6.0 * dq;
            qd[i] += h / 6.0 * dqd;
        }
    }
    return all_finite(q, N_Q) && all_finite(qd, N_Q) ? FSR_OK : FSR_NOT_FINITE;
}
