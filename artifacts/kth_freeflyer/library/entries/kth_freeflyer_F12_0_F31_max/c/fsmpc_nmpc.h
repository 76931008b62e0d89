/**
 * @file fsmpc_nmpc.h
 * @brief Fixed runtime of the fsmpc toolchain: the NMPC (5.12) of kappa1 and kappa2, solved online
 *        by a primal-dual interior-point method with a Riccati factorisation (READINGS N1-N9).
 *
 * Hand-written and reviewed once; the generated code of a case holds only a constant
 * fsmpc_nmpc_data (tables, no logic). The problem solved at every step is the one of
 * design/sim/nmpc.py:
 *
 *   min   sum_{k<N} e_k[0:5]' Q_e e_k[0:5] + ub_k' Q_u ub_k  +  l_N(e_N) + a1 s
 *   s.t.  e_0 = e (measured), e_{k+1} = Phi(e_k, F_k)      Euler model (5.10)
 *         F_k = ub_k + R(alpha_k)^T m (chi1''_k, chi2''_k, 0)   nominal input (5.11)
 *         A_U F_k <= b_U                                   F_k in U
 *         e_N in X_term,  s >= |e5_N|                      terminal set (5.37 / 5.57)
 *
 * with l_N(e) = e'We + a2 e5^2 + a3 e5^3 + a4 e5^4 (5.23 / 5.48; the a1 |e5| term is the
 * smooth reformulation a1 s), plus, if value_path != NULL (terminal cost "empc_closed_loop_cost",
 * READINGS N9), value_scale * (J(e1, e3) + J(e2, e4)) with J the closed-loop cost of the eMPC
 * law (fsmpc_empc_path.c), piecewise quadratic. That term is evaluated with the piece of each
 * axis (the quadratic of J along the law sequence of the terminal state's path) fixed during one
 * interior-point solve; after a converged solve the pieces at the terminal state are computed
 * (fsmpc_rt_empc_path_cost) and, if they changed, the problem is re-solved from the solution with
 * the new pieces ("piece-consistent solve"), at most max_region_solves
 * (<= FSMPC_NMPC_REGION_SOLVE_LIMIT) solves in all; a piece pair met twice ends the loop (the
 * terminal state is then on a common boundary of the pieces, where J is continuous). Every loop is bounded by the sizes in the data, which are
 * checked against the limits below; iterations are bounded by fsmpc_nmpc_data.max_iter
 * (<= FSMPC_NMPC_ITER_LIMIT). No allocation, no global state: the warm start lives in the
 * caller's fsmpc_nmpc_memory and work array.
 */
#ifndef FSMPC_NMPC_H
#define FSMPC_NMPC_H

#include <stddef.h>
#include "fsmpc_types.h"
#include "fsmpc_runtime.h"

#if defined(__FAST_MATH__)
#error "fsmpc_nmpc needs IEEE arithmetic (NaN/inf checks, round-off tests): do not compile with -ffast-math"
#endif

#ifdef __cplusplus
extern "C" {
#endif

#define FSMPC_NMPC_VERSION 2
/** Status of inconsistent data (sizes, version, non-finite table entries) or a too small work
 *  array: the data are treated as corrupted and nothing is written. */
#ifdef FSMPC_CORRUPT_TABLE
#define FSMPC_NMPC_BAD_DATA FSMPC_CORRUPT_TABLE
#else
#define FSMPC_NMPC_BAD_DATA ((fsmpc_status)16)
#endif

/* Link names carry the precision (suffix _f or _d, as the rest of the runtime): a case compiled
 * in one precision cannot link against the runtime compiled in the other. */
#if FSMPC_REAL_IS_FLOAT
#define FSMPC_NMPC_NAME(n) n##_f
#else
#define FSMPC_NMPC_NAME(n) n##_d
#endif
#define fsmpc_nmpc_work_len FSMPC_NMPC_NAME(fsmpc_nmpc_work_len)
#define fsmpc_nmpc_reset FSMPC_NMPC_NAME(fsmpc_nmpc_reset)
#define fsmpc_nmpc_solve FSMPC_NMPC_NAME(fsmpc_nmpc_solve)
#define fsmpc_nmpc_step FSMPC_NMPC_NAME(fsmpc_nmpc_step)
#define fsmpc_nmpc_plan FSMPC_NMPC_NAME(fsmpc_nmpc_plan)
#define fsmpc_nmpc_kappa_fb FSMPC_NMPC_NAME(fsmpc_nmpc_kappa_fb)
#define FSMPC_NMPC_NX 6                 /**< error state (e1..e5, alpha) */
#define FSMPC_NMPC_NU 3                 /**< decision input ub = F - R^T u_tilde (N, N, N m) */
#define FSMPC_NMPC_MAX_HORIZON 200      /**< largest horizon the runtime accepts */
#define FSMPC_NMPC_MAX_ROWS 4096        /**< largest number of rows of U or of the terminal polytope */
#define FSMPC_NMPC_ITER_LIMIT 1000      /**< hard bound on the interior-point iterations of one solve */
#define FSMPC_NMPC_LS_LIMIT 30          /**< hard bound on the backtracking steps of one iteration */
#define FSMPC_NMPC_REGION_SOLVE_LIMIT 64  /**< hard bound on the solves of one piece-consistent solve */
#define FSMPC_NMPC_REG_LIMIT 12         /**< hard bound on the regularisation increases of one iteration */

/** Terminal set kinds (design/terminal.py). */
#define FSMPC_NMPC_ELLIPSOID 0          /**< {e : e'Pe <= beta} over e1..e5 (5.37) */
#define FSMPC_NMPC_POLYTOPE_INTERVAL 1  /**< {e : A (e1..e4) <= b, |e5| <= e5_max} (5.57) */

/** Outcome of one interior-point solve (fsmpc_nmpc_info.solver). */
typedef enum {
    FSMPC_NMPC_SOLVED = 0,          /**< converged to the tolerances of the data */
    FSMPC_NMPC_MAX_ITER = 1,        /**< iteration bound reached */
    FSMPC_NMPC_NUMERICAL = 2,       /**< non-finite iterate or no usable factorisation */
    FSMPC_NMPC_NOT_RUN = 3          /**< no solve (bad argument) */
} fsmpc_nmpc_solver_status;

/** Where the applied force came from (fsmpc_nmpc_info.source): the fallback chain (READINGS S.4). */
typedef enum {
    FSMPC_NMPC_FROM_SOLUTION = 0,   /**< first input of the solution of this step */
    FSMPC_NMPC_FROM_PLAN = 1,       /**< solve failed: next input of the last successful plan */
    FSMPC_NMPC_FROM_KAPPA_FB = 2,   /**< solve failed and the plan is exhausted: kappa_fb (5.2) */
    FSMPC_NMPC_FROM_NOTHING = 3     /**< nothing written (bad argument) */
} fsmpc_nmpc_source;

/** Constant description of one NMPC (generated per case and controller; data only). */
typedef struct fsmpc_nmpc_data {
    int version;                    /**< FSMPC_NMPC_VERSION */
    int horizon;                    /**< N */
    int u_rows;                     /**< rows of U */
    int terminal_kind;              /**< FSMPC_NMPC_ELLIPSOID or FSMPC_NMPC_POLYTOPE_INTERVAL */
    int terminal_rows;              /**< rows of the terminal polytope over e1..e4 (0 for the ellipsoid) */
    int max_iter;                   /**< iteration bound of a warm-started solve */
    int max_iter_cold;              /**< iteration bound of a cold solve (first step, after a reset) */
    fsmpc_real delta, mass, omega0, radius;
    fsmpc_real M[9], M_inv[9];      /**< u = R(alpha) M F (4.18), row-major */
    fsmpc_real Q_e[25], Q_u[9];     /**< stage weights, row-major */
    fsmpc_real kfb[3];              /**< kappa_fb gains k1, k2, k3 (5.3) */
    const fsmpc_real *U_A;          /**< u_rows x 3, row-major */
    const fsmpc_real *U_b;          /**< u_rows */
    fsmpc_real W[25];               /**< terminal cost e'We over e1..e5 */
    fsmpc_real e5_abs;              /**< a1 of a1 |e5| */
    fsmpc_real e5_poly[3];          /**< a2, a3, a4 of a2 e5^2 + a3 e5^3 + a4 e5^4 */
    fsmpc_real P[25], beta;         /**< ellipsoid terminal set */
    const fsmpc_real *T_A;          /**< terminal_rows x 4, row-major (polytope) */
    const fsmpc_real *T_b;          /**< terminal_rows (polytope) */
    fsmpc_real e5_max;              /**< |e5| <= e5_max (polytope) */
    fsmpc_real tol;                 /**< KKT tolerance (stationarity, feasibility, complementarity) */
    fsmpc_real mu_warm;             /**< initial barrier parameter of a warm start */
    const fsmpc_empc_path *value_path; /**< closed-loop cost J of the separable one-axis law table (NULL: none) */
    fsmpc_real value_scale;         /**< c of c (J(e1, e3) + J(e2, e4)) (0 if value_path is NULL) */
    int max_region_solves;          /**< solves of one piece-consistent solve (1 if value_path is NULL) */
} fsmpc_nmpc_data;

/** Caller-owned memory between steps (zero it, or call fsmpc_nmpc_reset, before the first step). */
typedef struct {
    int has_plan;                   /**< 1: the work array holds the last successful solution */
    int plan_age;                   /**< steps since that solution */
} fsmpc_nmpc_memory;

/** Report of one step. */
typedef struct {
    int solver;                     /**< fsmpc_nmpc_solver_status of this step's solve */
    int source;                     /**< fsmpc_nmpc_source of the applied force */
    int iterations;                 /**< interior-point iterations of this step */
    int cold;                       /**< 1: solved from the kappa_fb rollout, 0: warm-started */
    int regularised;                /**< iterations that needed a Hessian regularisation */
    fsmpc_real cost;                /**< objective of the solution (valid if solver == SOLVED) */
    fsmpc_real kkt_stationarity, kkt_equality, kkt_inequality, kkt_complementarity;
    int region_solves;              /**< solves with a changed piece after the first (0 without value term) */
    int path_steps[2];              /**< path lengths T of the pieces of axes (e1, e3), (e2, e4) used by the
                                         solution (0: in X_f or outside, -1: no value term) */
} fsmpc_nmpc_info;

/** Reals the work array of an NMPC needs (0 if the data are inconsistent). */
size_t fsmpc_nmpc_work_len(const fsmpc_nmpc_data *d);

/** Forget the warm start (the next step solves cold). */
void fsmpc_nmpc_reset(fsmpc_nmpc_memory *mem);

/**
 * @brief Solve (5.12) once, warm-started from mem/work if they hold a plan (cold otherwise or
 *        if cold != 0). On FSMPC_NMPC_SOLVED the plan in work is replaced; otherwise it is kept.
 * @param[in]  e         error state (e1..e5, alpha) of eq. (4.21)
 * @param[in]  chi_ddot  2N values: (chi1'', chi2'') at t + k delta, k = 0..N-1, m/s^2
 * @param[out] F         first input F_0 (local frame, without F_virt) if solved (may be NULL)
 * @return FSMPC_OK (see info->solver), FSMPC_NONFINITE_INPUT, FSMPC_NULL_ARGUMENT or
 *         FSMPC_NMPC_BAD_DATA (inconsistent data or work_len too small)
 */
fsmpc_status fsmpc_nmpc_solve(const fsmpc_nmpc_data *d, const fsmpc_real e[FSMPC_NMPC_NX],
                              const fsmpc_real *chi_ddot, int cold, fsmpc_nmpc_memory *mem,
                              fsmpc_real *work, size_t work_len, fsmpc_real F[FSMPC_NMPC_NU],
                              fsmpc_nmpc_info *info);

/**
 * @brief One controller step with the fallback chain (READINGS S.4): the solution's first input;
 *        if the solve fails, the last plan's next input while the plan lasts, then kappa_fb (5.2)
 *        truncated into U (Def. 10). info->source says which; F is always in U.
 * @return as fsmpc_nmpc_solve; F is written whenever FSMPC_OK is returned
 */
fsmpc_status fsmpc_nmpc_step(const fsmpc_nmpc_data *d, const fsmpc_real e[FSMPC_NMPC_NX],
                             const fsmpc_real *chi_ddot, fsmpc_nmpc_memory *mem, fsmpc_real *work,
                             size_t work_len, fsmpc_real F[FSMPC_NMPC_NU], fsmpc_nmpc_info *info);

/**
 * @brief Copy the plan held in work: e_0..e_N ((N+1) x 6) and F_0..F_{N-1} (N x 3, full inputs).
 * @return FSMPC_OK, FSMPC_NULL_ARGUMENT, or FSMPC_NMPC_BAD_DATA if there is no plan
 */
fsmpc_status fsmpc_nmpc_plan(const fsmpc_nmpc_data *d, const fsmpc_nmpc_memory *mem,
                             const fsmpc_real *work, size_t work_len, fsmpc_real *e_plan,
                             fsmpc_real *F_plan);

/** kappa_fb (5.2) truncated into U (Def. 10), as the fallback and the cold-start rollout use it. */
fsmpc_status fsmpc_nmpc_kappa_fb(const fsmpc_nmpc_data *d, const fsmpc_real e[FSMPC_NMPC_NX],
                                 const fsmpc_real chi_ddot[2], fsmpc_real F[FSMPC_NMPC_NU]);

#ifdef __cplusplus
}
#endif

#endif /* FSMPC_NMPC_H */
