/* The one Cholesky factorisation of both compiled kernels (kernel.c: the plant's mass matrix;
 * lqr_kernel.c: the Lyapunov certificate). Included by each, so that each library stays one
 * translation unit. */
#ifndef FSR_CHOLESKY_H
#define FSR_CHOLESKY_H

#include <math.h>

/* Factor the leading n x n block of the symmetric A (row-major, leading dimension lda) in
 * place as A = U^T U from its upper triangle (the strict lower triangle is not read): U in
 * the upper triangle. 1, or 0 when A is not positive definite (a pivot not > 0, NaN
 * included). */
static int cholesky_factor(int n, double *A, int lda)
{
    for (int j = 0; j < n; ++j) {
        double d = A[j * lda + j];
        for (int p = 0; p < j; ++p)
            d -= A[p * lda + j] * A[p * lda + j];
        if (!(d > 0.0))
            return 0;
        d = sqrt(d);
        A[j * lda + j] = d;
        for (int k = j + 1; k < n; ++k) {
            double s = A[j * lda + k];
            for (int p = 0; p < j; ++p)
                s -= A[p * lda + j] * A[p * lda + k];
            A[j * lda + k] = s / d;
        }
    }
    return 1;
}

/* b <- U^-1 U^-T b: the solution of A x = b from cholesky_factor's U (n x n, leading
 * dimension lda). */
static void cholesky_solve_factored(int n, const double *U, int lda, double *b)
{
    for (int i = 0; i < n; ++i) {          /* U^T y = b */
        double s = b[i];
        for (int k = 0; k < i; ++k)
            s -= U[k * lda + i] * b[k];
        b[i] = s / U[i * lda + i];
    }
    for (int i = n - 1; i >= 0; --i) {     /* U x = y */
        double s = b[i];
        for (int k = i + 1; k < n; ++k)
            s -= U[i * lda + k] * b[k];
        b[i] = s / U[i * lda + i];
    }
}

#endif
