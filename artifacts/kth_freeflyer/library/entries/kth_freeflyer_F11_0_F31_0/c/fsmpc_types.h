/**
 * @file fsmpc_types.h
 * @brief Types shared by the fixed fsmpc runtime and every generated case package.
 *
 * Part of the hand-written fsmpc runtime (templates/runtime/ of the toolchain), copied verbatim
 * into every generated case package; do not edit a copy.
 *
 * Precision: fsmpc_real is double unless FSMPC_REAL_IS_FLOAT is defined to 1 (a case header
 * defines it to the precision its tables were generated for and refuses a mismatch). Compile the
 * runtime sources with the same -DFSMPC_REAL_IS_FLOAT as the case: the runtime's link names carry
 * the precision (fsmpc_runtime.h), so a mismatch fails to link.
 *
 * Builds with -ffast-math / -ffinite-math-only are refused: they remove the NaN/inf checks on
 * which the FSMPC_NONFINITE_INPUT status (and the flight software's fault handling) relies.
 */
#ifndef FSMPC_TYPES_H
#define FSMPC_TYPES_H

#include <stdint.h>
#include <math.h>

#if defined(__FAST_MATH__)
#error "fsmpc: do not compile with -ffast-math: it removes the NaN/inf input checks"
#endif
#if defined(__FINITE_MATH_ONLY__) && __FINITE_MATH_ONLY__
#error "fsmpc: do not compile with -ffinite-math-only: it removes the NaN/inf input checks"
#endif

/** Version of this interface; case headers check it. */
#define FSMPC_TYPES_VERSION 2

#ifndef FSMPC_REAL_IS_FLOAT
#define FSMPC_REAL_IS_FLOAT 0
#endif

#if FSMPC_REAL_IS_FLOAT
/** Scalar type of the runtime and the generated tables (single precision build). */
typedef float fsmpc_real;
#define FSMPC_SIN sinf
#define FSMPC_COS cosf
#define FSMPC_FABS fabsf
#define FSMPC_FMOD fmodf
/** Unit roundoff of fsmpc_real (2^-24). */
#define FSMPC_EPS 5.9604644775390625e-8f
/** pi and 2 pi rounded to fsmpc_real. */
#define FSMPC_PI 3.14159265358979323846f
#define FSMPC_TWO_PI 6.28318530717958647692f
/** Largest accepted |alpha| (rad): 2^20; beyond, one ulp of alpha exceeds 0.1 rad. */
#define FSMPC_ALPHA_MAX 1048576.0f
#else
/** Scalar type of the runtime and the generated tables (double precision build). */
typedef double fsmpc_real;
#define FSMPC_SIN sin
#define FSMPC_COS cos
#define FSMPC_FABS fabs
#define FSMPC_FMOD fmod
/** Unit roundoff of fsmpc_real (2^-53). */
#define FSMPC_EPS 1.1102230246251565e-16
/** pi and 2 pi rounded to fsmpc_real. */
#define FSMPC_PI 3.14159265358979323846
#define FSMPC_TWO_PI 6.28318530717958647692
/** Largest accepted |alpha| (rad): 2^40; beyond, one ulp of alpha exceeds 1e-4 rad. */
#define FSMPC_ALPHA_MAX 1099511627776.0
#endif

/**
 * Status returned by every runtime and case function: a fixed-width integer (its size does not
 * depend on the ABI's enum size). FSMPC_OK means "all outputs written"; every other value is an
 * error after which no output has been written (unless a function documents otherwise).
 * Results such as "inside / outside a set" are returned through output arguments, not here.
 */
typedef int32_t fsmpc_status;

#define FSMPC_OK ((fsmpc_status)0)                   /**< success; all outputs written */
#define FSMPC_OUTSIDE_PARTITION ((fsmpc_status)1)    /**< state outside the explicit MPC partition: no law there */
/* 2 is retired (was FSMPC_OUTSIDE_TERMINAL_SET; terminal set membership is now a result) */
#define FSMPC_NONFINITE_INPUT ((fsmpc_status)3)      /**< NaN/inf input, |alpha| > FSMPC_ALPHA_MAX, or a finite input so large that a result overflows */
#define FSMPC_INFEASIBLE_DEMAND ((fsmpc_status)4)    /**< demanded resultant cannot be realised by the thrusters */
#define FSMPC_NULL_ARGUMENT ((fsmpc_status)5)        /**< a required pointer argument is NULL */
#define FSMPC_CORRUPT_TABLE ((fsmpc_status)6)        /**< a table index or size is out of range (corrupted memory or data) */
#define FSMPC_ITERATION_LIMIT ((fsmpc_status)7)      /**< an iterative method exceeded its step cap or could not certify its result */

#endif /* FSMPC_TYPES_H */
