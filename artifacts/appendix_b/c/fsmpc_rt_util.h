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
static inline fsmpc_real fsmpc_rt_truncation_factor(const fsmpc_real *A, const fsmpc_real *b, int32_t rows,
                                                    int32_t n, const fsmpc_real *v)
{
    fsmpc_real gamma = (fsmpc_real)1;
    int32_t i, j;
    for (i = 0; i < rows; ++i) {
        fsmpc_real av = (fsmpc_real)0, aabs = (fsmpc_real)0, den;
        for (j = 0; j < n; ++j) {
            const fsmpc_real t = A[i * n + j] * v[j];
            av += t;
            aabs += FSMPC_FABS(t);
        }
        den = av + (fsmpc_real)8 * FSMPC_EPS * aabs;
        if (den > (fsmpc_real)0) {
            const fsmpc_real q = b[i] * ((fsmpc_real)1 - (fsmpc_real)4 * FSMPC_EPS) / den;
            if (!(q >= gamma)) {                  /* also catches q = NaN (inf / inf) */
                gamma = (q > (fsmpc_real)0) ? q : (fsmpc_real)0;
            }
        }
    }
    return gamma;
}

#endif /* FSMPC_RT_UTIL_H */
