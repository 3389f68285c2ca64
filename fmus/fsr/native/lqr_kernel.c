/* Compiled kernel of the vibration controller (Secs. V-VI): one sample of fsr.vibration.
 *
 * The same computation as fsr.vibration.VibrationController.step with the numpy path's
 * algorithms, step for step:
 *   the design blocks of Eqs. (21)-(22) from the fitted trigonometric polynomials of
 *   fsr.vibration_model (the terms are that model's own, passed in fsr_lqr_model),
 *   the design model (Eq. 51, 64 or 62-63), A and B of Eq. (54) (LU with partial pivoting),
 *   the zero-order-hold pair of Eq. (53) from the exponential of [[A, B], [0, 0]] T
 *   (scaling and squaring with a diagonal Pade approximant, on the 20 nonzero rows),
 *   Eq. (57) by Newton's method (Hewer, residual form, Stein equations by doubling) from the
 *   cubic extrapolation of the last Newton solutions, accepted on the relative residual and
 *   a Lyapunov certificate of Schur stability, the gain of Eq. (56), Q_ee = -Kgain x,
 *   Q_er of Eq. (50) or (59) and the actuator moments (Eqs. 16, A7-A8).
 * The inputs of a sample: w1, w2, w1d, w2d (5 each), q (16), qd (16), qdd_r (6), u_r (6),
 * [M2, M3], as fsr.lqr_native.INPUTS (the order in which the LQR FMU declares them).
 * When no warm start reaches the tolerance the step returns FSR_LQR_NEEDS_REFERENCE; the
 * caller solves Eq. (57) with scipy (the reference), hands the solution to
 * fsr_lqr_reference and calls fsr_lqr_output.
 *
 * Matrices are row-major (numpy's C order).
 */
#include <math.h>
#include <string.h>

#include "cholesky.h"

#define NR 6            /* rigid coordinates */
#define NE 10           /* elastic coordinates */
#define NX 20           /* LQR state [xi, xi'] */
#define NA 30           /* columns of [Ahat Bhat] */
#define N_TRIG 21       /* [1, cos (10), sin (10)] */
#define N_MONOMIALS 21  /* [1, w (4), w_k w_l (10), qdd_r (6)] */
#define N_FEATURES (N_TRIG * N_MONOMIALS)
#define MAX_HISTORY 4
#define MAX_ENTRIES 2048  /* design-block entries */

#ifndef FSR_LQR_DIGEST
#define FSR_LQR_DIGEST "unknown"
#endif

enum { FSR_LQR_OK = 0, FSR_LQR_NEEDS_REFERENCE = 1, FSR_LQR_SINGULAR = 2, FSR_LQR_NOT_FINITE = 3 };

/* offsets of the design blocks in the flat vector of entries (fsr.vibration_model) */
enum { F_M_R, F_M_RE, F_M_E, F_C_RE, F_C_E, F_CQD_R, F_CQD_ER, F_K_C, F_K_CE, F_K_M, F_K_ME, N_FIELDS };

typedef struct {
    /* the design model's terms: entry[t] += coefficient[t] feature[feature[t]] */
    const int *term_feature;
    const int *term_entry;
    const double *term_coefficient;
    int n_terms;
    int n_entries;
    int field[N_FIELDS];
    double stiffness[NE * NE];            /* K of Eq. (14), the elastic block */
    double Q[NX * NX];                    /* Eq. (55), (72) */
    double R[NE * NE];
    double sensor_inverse[2][25];         /* Phi_st,i^-1, Eq. (11) */
    double actuator_inverse[NE * NE];     /* blockdiag(G_1^-1, G_2^-1), Eq. (A7) */
    double joint_load[NE * 2];            /* G_i^-1 Phi_i'(L_i) */
    double tolerance;                     /* relative residual of Eq. (57) */
    double truncation_share;              /* of the tolerance, left to a Stein doubling */
    int newton_steps;
    int doubling_steps;
    int extrapolation_points;
    int design_model, compensation, state_source;
} fsr_lqr_model;

typedef struct {
    /* warm start: the last solution, and (t, Khat) of the last Newton (or reference) solutions */
    double last[NX * NX];
    int has_last;
    int n_history;
    double history_time[MAX_HISTORY];
    double history[MAX_HISTORY][NX * NX];
    /* the solution in use */
    double Khat[NX * NX];
    double gain[NE * NX];
    double closed[NX * NX];
    double residual;
    int steps;
    int used_reference;
    /* this sample's design point */
    double blocks[MAX_ENTRIES];
    double AB[NX * NA];                   /* [Ahat Bhat] */
    double x[NX];
} fsr_lqr_state;

const char *fsr_lqr_digest(void) { return FSR_LQR_DIGEST; }
/* the layouts the Python side mirrors (fsr.native.lqr._Model, _State), checked when it loads */
int fsr_lqr_model_size(void) { return (int)sizeof(fsr_lqr_model); }
int fsr_lqr_state_size(void) { return (int)sizeof(fsr_lqr_state); }

/* ------------------------------------------------------------------------- dense algebra */
/* The products, where nearly all the time goes: C = A B with B and C of a fixed row length
 * (20 or 30), four rows of C at a time held in local rows (registers), in versions for
 * AVX-512, for AVX2 with FMA and for baseline x86-64, chosen when the library is loaded. */
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define PRODUCT __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#else
#define PRODUCT
#endif

/* C (m x n) = A (m x k, lda) B (k x n), n <= NA a constant once inlined */
static inline __attribute__((always_inline)) void product_rows(const int n, int m, int k,
                                                               const double *restrict A, int lda,
                                                               const double *restrict B, double *restrict C)
{
    int i = 0;
    for (; i + 4 <= m; i += 4) {
        double c0[NA] = {0}, c1[NA] = {0}, c2[NA] = {0}, c3[NA] = {0};
        for (int p = 0; p < k; ++p) {
            const double a0 = A[i * lda + p], a1 = A[(i + 1) * lda + p];
            const double a2 = A[(i + 2) * lda + p], a3 = A[(i + 3) * lda + p];
            const double *restrict b = B + p * n;
            for (int j = 0; j < n; ++j) {
                c0[j] += a0 * b[j];
                c1[j] += a1 * b[j];
                c2[j] += a2 * b[j];
                c3[j] += a3 * b[j];
            }
        }
        for (int j = 0; j < n; ++j) {
            C[i * n + j] = c0[j];
            C[(i + 1) * n + j] = c1[j];
            C[(i + 2) * n + j] = c2[j];
            C[(i + 3) * n + j] = c3[j];
        }
    }
    for (; i < m; ++i) {
        double c0[NA] = {0};
        for (int p = 0; p < k; ++p) {
            const double a0 = A[i * lda + p];
            const double *restrict b = B + p * n;
            for (int j = 0; j < n; ++j)
                c0[j] += a0 * b[j];
        }
        for (int j = 0; j < n; ++j)
            C[i * n + j] = c0[j];
    }
}

/* C (m x 20) = A (m x k, lda) B (k x 20) */
PRODUCT static void product20(int m, int k, const double *restrict A, int lda,
                              const double *restrict B, double *restrict C)
{
    product_rows(NX, m, k, A, lda, B, C);
}

/* C (m x 30) = A (m x k, lda) B (k x 30) */
PRODUCT static void product30(int m, int k, const double *restrict A, int lda,
                              const double *restrict B, double *restrict C)
{
    product_rows(NA, m, k, A, lda, B, C);
}

/* At (m x k) = A^T for A (k x m, lda) */
static void transpose(int m, int k, const double *restrict A, int lda, double *restrict At)
{
    for (int p = 0; p < k; ++p)
        for (int i = 0; i < m; ++i)
            At[i * k + p] = A[p * lda + i];
}

/* C (20 x 20) = A^T B for A, B (20 x 20) */
static void product20_tn(const double *A, const double *B, double *C)
{
    double At[NX * NX];
    transpose(NX, NX, A, NX, At);
    product20(NX, NX, At, NX, B, C);
}

static double sum_squares(int n, const double *a)
{
    double s = 0.0;
    for (int i = 0; i < n; ++i)
        s += a[i] * a[i];
    return s;
}

/* Solve A X = B in place (A n x n overwritten by its LU factors, B n x nrhs, ldb), partial
 * pivoting; 0, or 1 when A is singular. Inlined, so that each use has constant sizes. */
static inline __attribute__((always_inline)) int lu_solve(const int n, double *A, const int nrhs,
                                                          double *B, const int ldb)
{
    for (int j = 0; j < n; ++j) {
        int pivot = j;
        for (int i = j + 1; i < n; ++i)
            if (fabs(A[i * n + j]) > fabs(A[pivot * n + j]))
                pivot = i;
        if (A[pivot * n + j] == 0.0 || !isfinite(A[pivot * n + j]))
            return 1;
        if (pivot != j) {
            for (int k = 0; k < n; ++k) {
                double t = A[j * n + k]; A[j * n + k] = A[pivot * n + k]; A[pivot * n + k] = t;
            }
            for (int k = 0; k < nrhs; ++k) {
                double t = B[j * ldb + k]; B[j * ldb + k] = B[pivot * ldb + k]; B[pivot * ldb + k] = t;
            }
        }
        const double inverse = 1.0 / A[j * n + j];
        for (int i = j + 1; i < n; ++i) {
            const double l = A[i * n + j] * inverse;
            A[i * n + j] = l;
            for (int k = j + 1; k < n; ++k)
                A[i * n + k] -= l * A[j * n + k];
            for (int k = 0; k < nrhs; ++k)
                B[i * ldb + k] -= l * B[j * ldb + k];
        }
    }
    for (int i = n - 1; i >= 0; --i) {
        double *restrict row = B + i * ldb;
        for (int p = i + 1; p < n; ++p) {
            const double a = A[i * n + p];
            const double *restrict solved = B + p * ldb;
            for (int k = 0; k < nrhs; ++k)
                row[k] -= a * solved[k];
        }
        const double inverse = 1.0 / A[i * n + i];
        for (int k = 0; k < nrhs; ++k)
            row[k] *= inverse;
    }
    return 0;
}

/* lu_solve for the ZOH (20 x 20, 30 right-hand sides), the gain (10 x 10, 20) and Eq. (54)
 * (10 x 10, 30) */
PRODUCT static int solve_zoh(double *A, double *B) { return lu_solve(NX, A, NA, B, NA); }
PRODUCT static int solve_gain(double *A, double *B) { return lu_solve(NE, A, NX, B, NX); }
PRODUCT static int solve_state_space(double *A, double *B) { return lu_solve(NE, A, NA, B, NA); }

/* 1 when the symmetric A (n x n; its upper triangle is read, A is overwritten) is positive
 * definite: Cholesky A = U^T U (cholesky.h). */
static int positive_definite(int n, double *A) { return cholesky_factor(n, A, n); }

/* ------------------------------------------------------------------------- design model */
/* The blocks at q_r, qd_r and the acceleration acc of K_M, K_M^e (fsr.vibration_model). */
static void design_blocks(const fsr_lqr_model *m, const double *q_r, const double *qd_r,
                          const double *acc, double *flat)
{
    static const int pairs[6][2] = {{0, 1}, {0, 2}, {0, 3}, {1, 2}, {1, 3}, {2, 3}};
    double phi[N_TRIG], p[N_MONOMIALS], feature[N_FEATURES];
    const double *th = q_r + 2, *w = qd_r + 2;
    double arguments[10];
    for (int i = 0; i < 4; ++i)
        arguments[i] = th[i];
    for (int k = 0; k < 6; ++k)
        arguments[4 + k] = th[pairs[k][0]] - th[pairs[k][1]];
    phi[0] = 1.0;
    for (int k = 0; k < 10; ++k) {
        phi[1 + k] = cos(arguments[k]);
        phi[11 + k] = sin(arguments[k]);
    }
    p[0] = 1.0;
    for (int k = 0; k < 4; ++k)
        p[1 + k] = w[k];
    int n = 5;
    for (int k = 0; k < 4; ++k)
        for (int l = k; l < 4; ++l)
            p[n++] = w[k] * w[l];
    for (int k = 0; k < NR; ++k)
        p[15 + k] = acc[k];
    for (int k = 0; k < N_MONOMIALS; ++k)
        for (int l = 0; l < N_TRIG; ++l)
            feature[k * N_TRIG + l] = p[k] * phi[l];
    memset(flat, 0, sizeof(double) * m->n_entries);
    for (int t = 0; t < m->n_terms; ++t)
        flat[m->term_entry[t]] += feature[m->term_feature[t]] * m->term_coefficient[t];
}

/* (M, C, K_d) of the design model (fsr.vibration.design_matrices); 1 if M_r is singular. */
static int design_matrices(const fsr_lqr_model *m, const double *b, double *M, double *C, double *K)
{
    const double *M_r = b + m->field[F_M_R], *M_re = b + m->field[F_M_RE], *M_e = b + m->field[F_M_E];
    const double *C_re = b + m->field[F_C_RE], *C_e = b + m->field[F_C_E];
    const double *K_C = b + m->field[F_K_C], *K_M = b + m->field[F_K_M];
    const double *K_Ce = b + m->field[F_K_CE], *K_Me = b + m->field[F_K_ME];
    for (int i = 0; i < NE * NE; ++i) {
        M[i] = M_e[i];
        C[i] = C_e[i];
        K[i] = m->stiffness[i] + K_M[i] + K_C[i];
    }
    if (m->design_model == 0)
        return 0;
    /* coupling^T = M_r^-1 [M_re, C_re, K_Me + K_Ce] (6 x 30), Eq. (63) */
    double Mr[NR * NR], rhs[NR * 3 * NE];
    memcpy(Mr, M_r, sizeof Mr);
    for (int i = 0; i < NR; ++i)
        for (int j = 0; j < NE; ++j) {
            rhs[i * 3 * NE + j] = M_re[i * NE + j];
            rhs[i * 3 * NE + NE + j] = C_re[i * NE + j];
            rhs[i * 3 * NE + 2 * NE + j] = K_Me[i * NE + j] + K_Ce[i * NE + j];
        }
    if (lu_solve(NR, Mr, m->design_model == 2 ? 3 * NE : NE, rhs, 3 * NE))
        return 1;
    /* X* = X - M_re^T (M_r^-1 Y) (M_r symmetric) */
    for (int i = 0; i < NE; ++i)
        for (int j = 0; j < NE; ++j) {
            double sm = 0.0, sc = 0.0, sk = 0.0;
            for (int p = 0; p < NR; ++p) {
                const double c = M_re[p * NE + i];
                sm += c * rhs[p * 3 * NE + j];
                if (m->design_model == 2) {
                    sc += c * rhs[p * 3 * NE + NE + j];
                    sk += c * rhs[p * 3 * NE + 2 * NE + j];
                }
            }
            M[i * NE + j] -= sm;
            C[i * NE + j] -= sc;
            K[i * NE + j] -= sk;
        }
    return 0;
}

/* ------------------------------------------------------------------------- zero-order hold */
/* An augmented matrix [[Y_F, Y_G], [0, c I]] (30 x 30) is stored as its 20 nonzero rows Y
 * (20 x 30) and the scalar c of its lower right block. */
static void augmented_product(const double *Y, const double *Z, double d, double *out)
{
    /* [[Y_F, Y_G], [0, c]] [[Z_F, Z_G], [0, d]] = [[Y_F Z_F, Y_F Z_G + d Y_G], [0, c d]] */
    product30(NX, NX, Y, NA, Z, out);
    if (d != 0.0)
        for (int i = 0; i < NX; ++i)
            for (int j = NX; j < NA; ++j)
                out[i * NA + j] += d * Y[i * NA + j];
}

/* The same product for Y = X, the balanced [[A, B], [0, 0]] T, whose first 10 rows are
 * [0, h I, 0] (h = w T): those rows of the product are h times rows 10..19 of Z, only the
 * other 10 rows take a product. */
static void x_product(const double *X, double h, const double *Z, double d, double *out)
{
    for (int i = 0; i < NE; ++i)
        for (int j = 0; j < NA; ++j)
            out[i * NA + j] = h * Z[(NE + i) * NA + j];
    product30(NE, NX, X + NE * NA, NA, Z, out + NE * NA);
    if (d != 0.0)
        for (int i = NE; i < NX; ++i)
            for (int j = NX; j < NA; ++j)
                out[i * NA + j] += d * X[i * NA + j];
}

/* Coefficients c_0..c_m of the diagonal Pade approximant of degree m to e^x (numerator). */
static void pade_coefficients(int m, double *c)
{
    c[0] = 1.0;
    for (int j = 0; j < m; ++j)
        c[j + 1] = c[j] * (double)(m - j) / ((double)(2 * m - j) * (double)(j + 1));
}

/* the degrees of the Pade approximants tried, and the largest 1-norm of X for which each
 * meets double precision (Higham 2005, SIAM J. Matrix Anal. Appl. 26(4), Table 2.3) */
static const int degrees[5] = {3, 5, 7, 9, 13};
static const double pade_theta[5] = {1.495585217958292e-2, 2.539398330063230e-1,
                                     9.504178996162932e-1, 2.097847961257068e0,
                                     5.371920351148152e0};

static double exact_power_of_two(double value)
{
    return (value > 0.0 && isfinite(value)) ? ldexp(1.0, (int)lround(log2(value))) : 1.0;
}

/* [Ahat Bhat] of Eq. (53) (20 x 30) from A = [[0, I], [-Kt, -Ct]] and B = [[0], [Minv]]
 * (Kt = M^-1 K_d, Ct = M^-1 C, Minv each 10 x 10): the 20 nonzero rows of e^X,
 * X = [[A, B], [0, 0]] T. X is first balanced by the exact similarity D^-1 X D,
 * D = diag(I, w I, d I) with powers of two w ~ sqrt(||Kt||_inf) (so that xi and xi'/w are
 * alike) and d ~ w / ||Minv||_1; then e^X = D e^(D^-1 X D) D^-1. The exponential: the
 * diagonal Pade approximant of the smallest degree m in (3, 5, 7, 9, 13) whose bound
 * theta_m holds for the 1-norm, else degree 13 with s squarings (Higham 2005). */
static void zero_order_hold(const double *Kt, const double *Ct,
                            const double *Minv, double T, double *AB)
{
    double row_max = 0.0, column_max = 0.0;
    for (int i = 0; i < NE; ++i) {
        double s = 0.0, c = 0.0;
        for (int j = 0; j < NE; ++j) {
            s += fabs(Kt[i * NE + j]);
            c += fabs(Minv[j * NE + i]);
        }
        row_max = fmax(row_max, s);
        column_max = fmax(column_max, c);
    }
    const double w = exact_power_of_two(sqrt(row_max));
    const double d = column_max > 0.0 ? exact_power_of_two(w / column_max) : 1.0;
    double powers[5][NX * NA];    /* X, X^2, X^4, X^6, X^8 */
    double *X = powers[0];
    memset(X, 0, sizeof(double) * NX * NA);
    for (int i = 0; i < NE; ++i) {
        X[i * NA + NE + i] = T * w;
        for (int j = 0; j < NE; ++j) {
            X[(NE + i) * NA + j] = -T * Kt[i * NE + j] / w;
            X[(NE + i) * NA + NE + j] = -T * Ct[i * NE + j];
            X[(NE + i) * NA + NX + j] = T * Minv[i * NE + j] * (d / w);
        }
    }
    double norm = 0.0;
    for (int j = 0; j < NA; ++j) {
        double s = 0.0;
        for (int i = 0; i < NX; ++i)
            s += fabs(X[i * NA + j]);
        norm = fmax(norm, s);
    }
    int choice = 4, squarings = 0;
    for (int k = 0; k < 5; ++k)
        if (norm <= pade_theta[k]) {
            choice = k;
            break;
        }
    if (norm > pade_theta[4]) {
        squarings = (int)ceil(log2(norm / pade_theta[4]));
        const double scale = ldexp(1.0, -squarings);
        for (int i = 0; i < NX * NA; ++i)
            X[i] *= scale;
    }
    const int degree = degrees[choice];
    double b[14];
    pade_coefficients(degree, b);
    double U[NX * NA], V[NX * NA], inner[NX * NA];
    const double h = X[NE];   /* w T, scaled */
    x_product(X, h, X, 0.0, powers[1]);
    const int n_even = degree == 13 ? 3 : degree / 2;   /* X^2 .. X^(2 n_even) */
    for (int k = 2; k <= n_even; ++k)
        augmented_product(powers[k - 1], powers[1], 0.0, powers[k]);
    /* U = X sum_j b_(2j+1) X^2j, V = sum_j b_2j X^2j; degree 13: Higham's splitting through X^6 */
    double u_scalar, v_scalar;
    if (degree == 13) {
        double high[NX * NA];
        for (int i = 0; i < NX * NA; ++i)
            high[i] = b[13] * powers[3][i] + b[11] * powers[2][i] + b[9] * powers[1][i];
        augmented_product(powers[3], high, 0.0, inner);
        for (int i = 0; i < NX * NA; ++i)
            inner[i] += b[7] * powers[3][i] + b[5] * powers[2][i] + b[3] * powers[1][i];
        u_scalar = b[1];
        for (int i = 0; i < NX * NA; ++i)
            high[i] = b[12] * powers[3][i] + b[10] * powers[2][i] + b[8] * powers[1][i];
        augmented_product(powers[3], high, 0.0, V);
        for (int i = 0; i < NX * NA; ++i)
            V[i] += b[6] * powers[3][i] + b[4] * powers[2][i] + b[2] * powers[1][i];
        v_scalar = b[0];
    } else {
        for (int i = 0; i < NX * NA; ++i) {
            double su = 0.0, sv = 0.0;
            for (int k = n_even; k >= 1; --k) {
                su += b[2 * k + 1] * powers[k][i];
                sv += b[2 * k] * powers[k][i];
            }
            inner[i] = su;
            V[i] = sv;
        }
        u_scalar = b[1];
        v_scalar = b[0];
    }
    for (int i = 0; i < NX; ++i) {
        inner[i * NA + i] += u_scalar;
        V[i * NA + i] += v_scalar;
    }
    x_product(X, h, inner, u_scalar, U);
    /* (V - U) E = V + U: P [E_F E_G] = [V_F + U_F, 2 U_G], P = V_F - U_F */
    double P[NX * NX];
    for (int i = 0; i < NX; ++i) {
        for (int j = 0; j < NX; ++j) {
            P[i * NX + j] = V[i * NA + j] - U[i * NA + j];
            AB[i * NA + j] = V[i * NA + j] + U[i * NA + j];
        }
        for (int j = NX; j < NA; ++j)
            AB[i * NA + j] = 2.0 * U[i * NA + j];
    }
    solve_zoh(P, AB);   /* P is nonsingular for ||X||_1 <= theta_m (Higham 2005) */
    for (int k = 0; k < squarings; ++k) {
        augmented_product(AB, AB, 1.0, inner);
        memcpy(AB, inner, sizeof(double) * NX * NA);
    }
    for (int i = 0; i < NX; ++i) {
        const double di = i < NE ? 1.0 : w;
        for (int j = 0; j < NX; ++j)
            AB[i * NA + j] *= di / (j < NE ? 1.0 : w);
        for (int j = NX; j < NA; ++j)
            AB[i * NA + j] *= di / d;
    }
}

/* ------------------------------------------------------------------------- Riccati, gain */
/* Res of Eq. (57) (20 x 20, symmetrised) and the gain (10 x 20) of Eq. (56) at Khat;
 * 1 when R + Bhat^T Khat Bhat is singular (fsr.vibration.riccati_residual). */
static int riccati_residual(const fsr_lqr_model *m, const double *AB, const double *K,
                            double *residual, double *gain)
{
    double KAB[NX * NA], W[NA * NA], S[NE * NE], ABt[NA * NX];
    product30(NX, NX, K, NX, AB, KAB);
    transpose(NA, NX, AB, NA, ABt);
    product30(NA, NX, ABt, NX, KAB, W);
    for (int i = 0; i < NE; ++i) {
        for (int j = 0; j < NE; ++j)
            S[i * NE + j] = m->R[i * NE + j] + W[(NX + i) * NA + NX + j];
        for (int j = 0; j < NX; ++j)
            gain[i * NX + j] = W[(NX + i) * NA + j];
    }
    if (solve_gain(S, gain))
        return 1;
    double full[NX * NX];
    for (int i = 0; i < NX; ++i)
        for (int j = 0; j < NX; ++j)
            full[i * NX + j] = W[i * NA + j] - K[i * NX + j] + m->Q[i * NX + j];
    for (int i = 0; i < NX; ++i)
        for (int p = 0; p < NE; ++p) {
            const double a = W[i * NA + NX + p];
            for (int j = 0; j < NX; ++j)
                full[i * NX + j] -= a * gain[p * NX + j];
        }
    for (int i = 0; i < NX; ++i)
        for (int j = 0; j < NX; ++j)
            residual[i * NX + j] = 0.5 * (full[i * NX + j] + full[j * NX + i]);
    return 0;
}

static void closed_loop(const double *AB, const double *gain, double *closed)
{
    for (int i = 0; i < NX; ++i)
        for (int j = 0; j < NX; ++j)
            closed[i * NX + j] = AB[i * NA + j];
    for (int i = 0; i < NX; ++i)
        for (int p = 0; p < NE; ++p) {
            const double b = AB[i * NA + NX + p];
            for (int j = 0; j < NX; ++j)
                closed[i * NX + j] -= b * gain[p * NX + j];
        }
}

/* X = Acl^T X Acl + W by doubling into X, stopped when ||Acl^N||_F^2 ||W||_F < enough
 * (fsr.vibration.solve_stein); 0, or 1 when the powers of Acl do not decay. */
static int solve_stein(const fsr_lqr_model *m, const double *Acl, const double *W, double enough,
                       double *X)
{
    double power[NX * NX], next[NX * NX], XP[NX * NX], update[NX * NX];
    memcpy(X, W, sizeof(double) * NX * NX);
    memcpy(power, Acl, sizeof power);
    const double floor = enough > 0.0 ? fmax(1e-18, enough / sqrt(sum_squares(NX * NX, W))) : 1e-18;
    for (int step = 0; step < m->doubling_steps; ++step) {
        product20(NX, NX, X, NX, power, XP);
        product20_tn(power, XP, update);
        for (int i = 0; i < NX * NX; ++i)
            X[i] += update[i];
        product20(NX, NX, power, NX, power, next);
        memcpy(power, next, sizeof power);
        const double size = sum_squares(NX * NX, power);
        if (size < floor) {
            product20(NX, NX, X, NX, power, XP);
            product20_tn(power, XP, update);
            for (int i = 0; i < NX * NX; ++i)
                X[i] += update[i];
            return 0;
        }
        if (!(size < 1e24))
            return 1;
    }
    return 1;
}

/* 1 only if closed (20 x 20) is proven Schur stable by Khat (fsr.vibration.lyapunov_certificate). */
static int lyapunov_certificate(const double *closed, const double *K)
{
    double work[NX * NX], KC[NX * NX], W[NX * NX];
    memcpy(work, K, sizeof work);
    if (!positive_definite(NX, work))
        return 0;
    product20(NX, NX, K, NX, closed, KC);
    product20_tn(closed, KC, W);
    for (int i = 0; i < NX * NX; ++i)
        W[i] = K[i] - W[i];
    const double allowance = 2.220446049250313e-16 * (21.0 * sum_squares(NX * NX, closed) + 1.0)
                             * sqrt(sum_squares(NX * NX, K));
    for (int i = 0; i < NX; ++i)
        W[i * NX + i] -= allowance;
    return positive_definite(NX, W);
}

/* Hewer's iteration from Khat (fsr.vibration.RiccatiSolver._newton) into the state's
 * solution; 1 if it reached the tolerance (with a certified Schur-stable loop if
 * stable_only), else 0. */
static int newton(const fsr_lqr_model *m, fsr_lqr_state *s, const double *start, int stable_only)
{
    double K[NX * NX], residual[NX * NX], gain[NE * NX], closed[NX * NX], delta[NX * NX];
    memcpy(K, start, sizeof K);
    for (int step = 0; step <= m->newton_steps; ++step) {
        if (riccati_residual(m, s->AB, K, residual, gain))
            return 0;
        const double size = sqrt(sum_squares(NX * NX, residual) / sum_squares(NX * NX, K));
        closed_loop(s->AB, gain, closed);
        if (size < m->tolerance) {
            if (stable_only && !lyapunov_certificate(closed, K))
                return 0;
            memcpy(s->Khat, K, sizeof K);
            memcpy(s->gain, gain, sizeof gain);
            memcpy(s->closed, closed, sizeof closed);
            s->residual = size;
            s->steps = step;
            return 1;
        }
        if (step == m->newton_steps
            || solve_stein(m, closed, residual, m->truncation_share * m->tolerance * sqrt(sum_squares(NX * NX, K)), delta))
            return 0;
        for (int i = 0; i < NX; ++i)
            for (int j = 0; j < NX; ++j)
                delta[i * NX + j] += K[i * NX + j];
        for (int i = 0; i < NX; ++i)
            for (int j = 0; j < NX; ++j)
                K[i * NX + j] = 0.5 * (delta[i * NX + j] + delta[j * NX + i]);
    }
    return 0;
}

/* The polynomial through the history, at t (fsr.vibration.extrapolate). */
static void extrapolate(const fsr_lqr_state *s, double t, double *K)
{
    double weights[MAX_HISTORY];
    for (int i = 0; i < s->n_history; ++i) {
        weights[i] = 1.0;
        for (int j = 0; j < s->n_history; ++j)
            if (j != i)
                weights[i] *= (t - s->history_time[j]) / (s->history_time[i] - s->history_time[j]);
    }
    for (int k = 0; k < NX * NX; ++k) {
        double v = 0.0;
        for (int i = 0; i < s->n_history; ++i)
            v += weights[i] * s->history[i][k];
        K[k] = v;
    }
}

/* The solution's place in the warm start (fsr.vibration.RiccatiSolver._remember). */
static void remember(const fsr_lqr_model *m, fsr_lqr_state *s, double t)
{
    memcpy(s->last, s->Khat, sizeof s->last);
    s->has_last = 1;
    if (!(s->steps || s->used_reference))
        return;
    int kept = 0;
    for (int i = 0; i < s->n_history; ++i)
        if (s->history_time[i] != t) {
            if (kept != i) {
                s->history_time[kept] = s->history_time[i];
                memcpy(s->history[kept], s->history[i], sizeof s->history[i]);
            }
            ++kept;
        }
    const int drop = kept - (m->extrapolation_points - 1);
    if (drop > 0) {
        for (int i = 0; i + drop < kept; ++i) {
            s->history_time[i] = s->history_time[i + drop];
            memcpy(s->history[i], s->history[i + drop], sizeof s->history[i]);
        }
        kept -= drop;
    }
    s->history_time[kept] = t;
    memcpy(s->history[kept], s->Khat, sizeof s->history[kept]);
    s->n_history = kept + 1;
}

/* ------------------------------------------------------------------------- one sample */
/* The design point of the inputs (the blocks always; with update, [Ahat Bhat] too). */
static int design_point(const fsr_lqr_model *m, fsr_lqr_state *s, const double *in, double T, int update)
{
    const double *q = in + 20, *qd = in + 36, *qdd_r = in + 52, *u_r = in + 58;
    design_blocks(m, q, qd, m->compensation == 1 ? qdd_r : u_r, s->blocks);
    if (!update)
        return 0;
    double M[NE * NE], C[NE * NE], K[NE * NE], solved[NE * NA];
    if (design_matrices(m, s->blocks, M, C, K))
        return 1;
    for (int i = 0; i < NE; ++i)
        for (int j = 0; j < NE; ++j) {
            solved[i * NA + j] = K[i * NE + j];
            solved[i * NA + NE + j] = C[i * NE + j];
            solved[i * NA + NX + j] = i == j ? 1.0 : 0.0;
        }
    if (solve_state_space(M, solved))
        return 1;
    double Kt[NE * NE], Ct[NE * NE], Minv[NE * NE];
    for (int i = 0; i < NE; ++i)
        for (int j = 0; j < NE; ++j) {
            Kt[i * NE + j] = solved[i * NA + j];
            Ct[i * NE + j] = solved[i * NA + NE + j];
            Minv[i * NE + j] = solved[i * NA + NX + j];
        }
    zero_order_hold(Kt, Ct, Minv, T, s->AB);
    return 0;
}

/* tau, Q_er, Q_ee (10 each, into out) from the gain in use and this sample's blocks. */
int fsr_lqr_output(const fsr_lqr_model *m, fsr_lqr_state *s, const double *in, double *out)
{
    const double *w = in;   /* w1, w2, w1d, w2d (5 each) */
    const double *q = in + 20, *qd = in + 36, *qdd_r = in + 52, *u_r = in + 58, *M_joint = in + 64;
    double *tau = out, *Q_er = out + NE, *Q_ee = out + 2 * NE, Q_e[NE];
    if (m->state_source == 1) {
        for (int i = 0; i < NE; ++i) {
            s->x[i] = q[NR + i];
            s->x[NE + i] = qd[NR + i];
        }
    } else {
        for (int block = 0; block < 4; ++block) {   /* xi1, xi2, xi1', xi2' */
            const double *S = m->sensor_inverse[block % 2];
            for (int i = 0; i < 5; ++i) {
                double v = 0.0;
                for (int j = 0; j < 5; ++j)
                    v += S[i * 5 + j] * w[block * 5 + j];
                s->x[block * 5 + i] = v;
            }
        }
    }
    const double *M_re = s->blocks + m->field[F_M_RE], *Cqd_er = s->blocks + m->field[F_CQD_ER];
    const double *acc = m->compensation == 1 ? qdd_r : u_r;
    for (int i = 0; i < NE; ++i) {
        double v = 0.0;
        for (int j = 0; j < NX; ++j)
            v += s->gain[i * NX + j] * s->x[j];
        Q_ee[i] = -v;
        double d = 0.0;
        if (m->compensation != 0) {
            for (int p = 0; p < NR; ++p)
                d += M_re[p * NE + i] * acc[p];
            d += Cqd_er[i];
        }
        Q_er[i] = d;
        Q_e[i] = d + Q_ee[i];
    }
    int finite = 1;
    for (int i = 0; i < NE; ++i) {
        double v = m->joint_load[i * 2] * M_joint[0] + m->joint_load[i * 2 + 1] * M_joint[1];
        for (int j = 0; j < NE; ++j)
            v += m->actuator_inverse[i * NE + j] * Q_e[j];
        tau[i] = v;
        finite &= isfinite(v) != 0;
    }
    return finite ? FSR_LQR_OK : FSR_LQR_NOT_FINITE;
}

/* One sample at t with period T: the design point, the gain when update is set (Eqs. 53-57),
 * the outputs. FSR_LQR_NEEDS_REFERENCE: no warm start reached the tolerance with a certified
 * loop; the caller then solves Eq. (57) itself (see fsr_lqr_reference). */
int fsr_lqr_step(const fsr_lqr_model *m, fsr_lqr_state *s, const double *in, double t, double T,
                 int update, double *out)
{
    if (design_point(m, s, in, T, update))
        return FSR_LQR_SINGULAR;
    if (update) {
        double start[NX * NX];
        int accepted = 0;
        s->used_reference = 0;
        if (s->n_history >= 2) {
            extrapolate(s, t, start);
            accepted = newton(m, s, start, 1);
        }
        if (!accepted && s->has_last)
            accepted = newton(m, s, s->last, 1);
        if (!accepted)
            return FSR_LQR_NEEDS_REFERENCE;
        remember(m, s, t);
    }
    return fsr_lqr_output(m, s, in, out);
}

/* The reference solution Khat of this sample's Eq. (57) (scipy's), sharpened by Newton when
 * it misses the tolerance and Newton reaches it (fsr.vibration.RiccatiSolver._scipy); 0, or
 * FSR_LQR_SINGULAR. The caller then calls fsr_lqr_output. */
int fsr_lqr_reference(const fsr_lqr_model *m, fsr_lqr_state *s, const double *Khat, double t)
{
    double residual[NX * NX];
    if (riccati_residual(m, s->AB, Khat, residual, s->gain))
        return FSR_LQR_SINGULAR;
    const double size = sqrt(sum_squares(NX * NX, residual) / sum_squares(NX * NX, Khat));
    if (!isfinite(size))
        return FSR_LQR_NOT_FINITE;
    if (!(size >= m->tolerance && newton(m, s, Khat, 0))) {
        memcpy(s->Khat, Khat, sizeof s->Khat);
        closed_loop(s->AB, s->gain, s->closed);
        s->residual = size;
        s->steps = 0;
    }
    s->used_reference = 1;
    remember(m, s, t);
    return FSR_LQR_OK;
}

/* The exponential part alone, for tests: [Ahat Bhat] (20 x 30) of A, B (Eq. 54) with
 * A = [[0, I], [-Kt, -Ct]], B = [[0], [Minv]]. */
void fsr_lqr_zero_order_hold(const double *Kt, const double *Ct, const double *Minv, double T,
                             double *AB)
{
    zero_order_hold(Kt, Ct, Minv, T, AB);
}
