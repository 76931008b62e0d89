/**
 * @file fsmpc_rt_util.h
 * @brief Internal helpers of the fsmpc runtime (static inline; not part of the API).
 *
 * Part of the hand-written fsmpc runtime (templates/runtime/ of the toolchain), copied verbatim
 * into every generated case package; do not edit a copy.
 */
#ifndef FSMPC_RT_UTIL_H
#define FSMPC_RT_UTIL_H

#include <stddef.h>
#include "fsmpc_runtime.h"

/** 1 if v[0..n-1] are all finite. */
static inline int fsmpc_rt_finite(const fsmpc_real *v, int32_t n)
{
    int32_t i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(v[i])) {
            return 0;
        }
    }
    return 1;
}

static inline void fsmpc_rt_copy(fsmpc_real *dst, const fsmpc_real *src, int32_t n)
{
    int32_t i;
    for (i = 0; i < n; ++i) {
        dst[i] = src[i];
    }
}

/**
 * Truncation factor (Def. 10) of v against {y : A y <= b} (rows x n, b > 0): the largest gamma in
 * (0, 1] such that A (gamma v) <= b holds for the rounded product fl(gamma v) in exact
 * arithmetic. The bound of each row is reduced by the rounding error of its dot product and of
 * the scaling (|A_i||v| times 8 unit roundoffs), so the promise holds in float and double.
 * Returns 0 when a product overflows (the caller reports FSMPC_NONFINITE_INPUT). READINGS C2.
 */
static inline fsmpc_real fsmpc_rt_truncation_row(fsmpc_real gamma, fsmpc_real b, fsmpc_real av, fsmpc_real aabs)
{
    const fsmpc_real den = av + (fsmpc_real)8 * FSMPC_EPS * aabs;   /* row A_i v = av, |A_i||v| = aabs */
    if (den > (fsmpc_real)0) {
        const fsmpc_real q = b * ((fsmpc_real)1 - (fsmpc_real)4 * FSMPC_EPS) / den;
        if (!(q >= gamma)) {                      /* also catches q = NaN (inf / inf) */
            gamma = (q > (fsmpc_real)0) ? q : (fsmpc_real)0;
        }
    }
    return gamma;
}

static inline fsmpc_real fsmpc_rt_truncation_factor(const fsmpc_real *A, const fsmpc_real *b, int32_t rows,
                                                    int32_t n, const fsmpc_real *v)
{
    fsmpc_real gamma = (fsmpc_real)1;
    int32_t i, j;
    for (i = 0; i < rows; ++i) {
        fsmpc_real av = (fsmpc_real)0, aabs = (fsmpc_real)0;
        for (j = 0; j < n; ++j) {
            const fsmpc_real t = A[i * n + j] * v[j];
            av += t;
            aabs += FSMPC_FABS(t);
        }
        gamma = fsmpc_rt_truncation_row(gamma, b[i], av, aabs);
    }
    return gamma;
}

/* The same factor for a scalar v (n = 1), without the inner loop: 0 + t = t and 0 + |t| = |t|
 * exactly, so the result equals fsmpc_rt_truncation_factor(A, b, rows, 1, &v) bit for bit. */
static inline fsmpc_real fsmpc_rt_truncation_factor1(const fsmpc_real *A, const fsmpc_real *b, int32_t rows,
                                                     fsmpc_real v)
{
    fsmpc_real gamma = (fsmpc_real)1;
    int32_t i;
    for (i = 0; i < rows; ++i) {
        const fsmpc_real t = A[i] * v;
        gamma = fsmpc_rt_truncation_row(gamma, b[i], t, FSMPC_FABS(t));
    }
    return gamma;
}

/**
 * Cholesky factor L L' = M of a symmetric 3x3 M (row-major; L lower, its upper part zeroed);
 * 0 if a pivot is not finite and > min_pivot (M not numerically positive definite).
 */
static inline int fsmpc_rt_chol3(const fsmpc_real M[9], fsmpc_real min_pivot, fsmpc_real L[9])
{
    int32_t i, j, k;
    for (i = 0; i < 9; ++i) {
        L[i] = (fsmpc_real)0;
    }
    for (j = 0; j < 3; ++j) {
        fsmpc_real v = M[3 * j + j];
        for (k = 0; k < j; ++k) {
            v -= L[3 * j + k] * L[3 * j + k];
        }
        if (!(v > min_pivot) || !isfinite(v)) {
            return 0;
        }
        L[3 * j + j] = (fsmpc_real)sqrt((double)v);     /* correctly rounded in float and double */
        for (i = j + 1; i < 3; ++i) {
            fsmpc_real t = M[3 * i + j];
            for (k = 0; k < j; ++k) {
                t -= L[3 * i + k] * L[3 * j + k];
            }
            L[3 * i + j] = t / L[3 * j + j];
        }
    }
    return 1;
}

/** x = M^-1 b for the factor L L' = M of fsmpc_rt_chol3 (forward, then backward substitution). */
static inline void fsmpc_rt_chol3_solve(const fsmpc_real L[9], const fsmpc_real b[3], fsmpc_real x[3])
{
    fsmpc_real t[3];
    int32_t i, k;
    for (i = 0; i < 3; ++i) {
        t[i] = b[i];
        for (k = 0; k < i; ++k) {
            t[i] -= L[3 * i + k] * t[k];
        }
        t[i] /= L[3 * i + i];
    }
    for (i = 2; i >= 0; --i) {
        x[i] = t[i];
        for (k = i + 1; k < 3; ++k) {
            x[i] -= L[3 * k + i] * x[k];
        }
        x[i] /= L[3 * i + i];
    }
}

/**
 * kappa_fb (5.2) before the truncation: u = (-sin(alpha) f(e5), cos(alpha) f(e5), 0) + (chi'', 0)
 * - K e with f(e5) = (2 omega0 + e5) e5 r (4.22) and K (3x5 row-major, (5.3)), and the force
 * F = M^-1 R(alpha)^-1 u (4.19). The callers truncate F into U (Def. 10).
 */
static inline void fsmpc_rt_kfb_force(fsmpc_real omega0, fsmpc_real radius, const fsmpc_real K[15],
                                      const fsmpc_real M_inv[9], const fsmpc_real e[6],
                                      const fsmpc_real chi_ddot[2], fsmpc_real u[3], fsmpc_real F[3])
{
    const fsmpc_real sa = FSMPC_SIN(e[5]), ca = FSMPC_COS(e[5]);
    const fsmpc_real f = ((fsmpc_real)2 * omega0 + e[4]) * e[4] * radius;
    fsmpc_real v[3];
    int32_t i, j;
    u[0] = -sa * f + chi_ddot[0];
    u[1] = ca * f + chi_ddot[1];
    u[2] = (fsmpc_real)0;
    for (i = 0; i < 3; ++i) {
        fsmpc_real ke = (fsmpc_real)0;
        for (j = 0; j < 5; ++j) {
            ke += K[i * 5 + j] * e[j];
        }
        u[i] -= ke;
    }
    v[0] = ca * u[0] + sa * u[1];                       /* R(alpha)^-1 u */
    v[1] = -sa * u[0] + ca * u[1];
    v[2] = u[2];
    for (i = 0; i < 3; ++i) {
        F[i] = M_inv[i * 3 + 0] * v[0] + M_inv[i * 3 + 1] * v[1] + M_inv[i * 3 + 2] * v[2];
    }
}

#endif /* FSMPC_RT_UTIL_H */
