/**
 * @file fsmpc_runtime.h
 * @brief The fixed fsmpc flight runtime: every online algorithm, over a const scenario
 *        description generated per fault scenario.
 *
 * Part of the hand-written fsmpc runtime (templates/runtime/ of the toolchain), copied verbatim
 * into every generated case package; do not edit a copy. The generated fsmpc_<case>.c holds only
 * const tables, one const fsmpc_scenario that points into them, and thin forwarding wrappers.
 *
 * Conventions (design/orbit/orbit_model.py of the toolchain):
 *  - robot state x = (x1, y1, alpha_body, x2, y2, omega) of eq. (3.2), world frame: m, m, rad, m/s, m/s, rad/s;
 *  - local frame = body frame rotated by the scenario's frame_angle so that F_virt points along
 *    local +y (Sec. 4.4); alpha = alpha_body + frame_angle;
 *  - centre state c = (c1, c2, c3, c4, omega, alpha) (eq. 4.9-4.10, 4.17): m, m, m/s, m/s, rad/s, rad;
 *  - error state e = (c1 - chi1, c2 - chi2, c3 - chi1', c4 - chi2', omega - omega0, alpha) (eq. 4.21);
 *  - forces F = (Fx, Fy, T): N, N, N m.
 *  - matrices are stored row-major in flat arrays.
 *
 * Every function is pure and re-entrant: no global or static mutable state, no allocation, every
 * loop bounded by a size of the scenario, outputs owned by the caller (they may alias the inputs;
 * they are written only when the function returns FSMPC_OK, unless documented otherwise).
 *
 * Extending: new parts are added as new members at the end of fsmpc_scenario (a pointer to the
 * part's own const struct, NULL when absent); generated code uses designated initialisers, so
 * older generated scenarios stay valid C with the new members NULL / 0.
 */
#ifndef FSMPC_RUNTIME_H
#define FSMPC_RUNTIME_H

#include "fsmpc_types.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Version of the runtime's data layout; generated scenarios record it. */
#define FSMPC_RUNTIME_VERSION 5
/** Largest number of thrusters the runtime accepts (n_thrusters of a scenario). */
#define FSMPC_MAX_THRUSTERS 20
/** Largest eMPC state and input length. */
#define FSMPC_EMPC_MAX_NX 4
#define FSMPC_EMPC_MAX_NU 2
/** Hard bound on a closed-loop path's stored T_max (fsmpc_rt_empc_path_cost; the loop never runs longer). */
#define FSMPC_EMPC_PATH_LIMIT 65536

/** Explicit allocator for four opposing thruster pairs (Appendix A, A.5-A.9). */
typedef struct {
    const int32_t *pair_pos;      /**< [4] thruster of pair i firing in +direction */
    const int32_t *pair_neg;      /**< [4] thruster of pair i firing in -direction */
    const fsmpc_real *V_pinv;     /**< [4 x 3] V^+, per (N, N, N m) -> N */
    const fsmpc_real *null;       /**< [4] unit vector spanning null(V) */
    const int32_t *null_active;   /**< [4] 0 where |null_i| <= 1e-12 */
    const fsmpc_real *p_lo;       /**< [4] F_i- (A.4), N */
    const fsmpc_real *p_hi;       /**< [4] F_i+, N */
    const fsmpc_real *F_fault;    /**< [3] resultant of the stuck thrusters, body frame */
    const fsmpc_real *stuck;      /**< [n_thrusters] stuck force of every thruster (0 if working), N */
    fsmpc_real tol;               /**< feasibility tolerance, relative to max(1, |p0|) */
} fsmpc_pair_allocator;

/** The allocation QP (A.1) for any layout (fsmpc_alloc_qp.c). */
typedef struct {
    const fsmpc_real *ub;         /**< [n_thrusters] upper bound of f_i: f_max, 0 for a stuck thruster, N */
    const fsmpc_real *stuck;      /**< [n_thrusters] stuck force of every thruster (0 if working), N */
    const fsmpc_real *F_fault;    /**< [3] resultant of the stuck thrusters, body frame */
    fsmpc_real tol;               /**< feasibility / KKT tolerance, relative to max(1, |demand|, max ub) */
} fsmpc_qp_allocator;

/** Cap on the active-set steps of the allocation QP (fsmpc_alloc_qp.c states the proven bound);
 *  a build may lower it (the tests do, to measure the steps needed). */
#ifndef FSMPC_QP_MAX_STEPS
#define FSMPC_QP_MAX_STEPS (8 * FSMPC_MAX_THRUSTERS)
#endif

/** Explicit MPC law table (issue 14; point location: fsmpc_empc.c, builder design/empc/).
 *  Tree: node k = nodes[3k .. 3k + 2] = (p, left, right) tests s = h_p . x - d_p of its plane p
 *  (planes[p (nx + 1) ..] = d_p, h_p); s <= 0 goes to left, else right; a child >= 0 is a node, a
 *  child < 0 is label -child - 1.
 *  Label l names law label_law[l] (-1: outside the feasible set). States outside [box_lo, box_hi]
 *  are outside.
 *  Scale (READINGS S13.1): a table stored normalized (a = 1) serves the scaled problem
 *  u = a k(x/a) with scale = a: planes h_p . x <= a d_p, box a [box_lo, box_hi], laws
 *  u0 = F_l x + a g_l (scale 1: the table as stored). scale must be finite and > 0, else
 *  FSMPC_CORRUPT_TABLE. */
typedef struct {
    int32_t nx;                   /**< state length (2: one axis, separable; 4: coupled e1..e4) */
    int32_t nu;                   /**< input length (1 or 2) */
    int32_t separable;            /**< 1: the one-axis table is used for (e1, e3) and (e2, e4) */
    int32_t n_laws;               /**< merged affine laws of u0 */
    const fsmpc_real *law_F;      /**< [n_laws x nu x nx] u0 = F_l x + g_l */
    const fsmpc_real *law_g;      /**< [n_laws x nu] */
    int32_t n_labels;
    const int32_t *label_law;     /**< [n_labels] law of the label, -1: outside */
    int32_t u_rows;               /**< rows of the input set {u : u_A u <= u_b} (0: none) */
    const fsmpc_real *u_A;        /**< [u_rows x nu] */
    const fsmpc_real *u_b;        /**< [u_rows], > 0 */
    const fsmpc_real *box_lo;     /**< [nx] root box of the tree */
    const fsmpc_real *box_hi;     /**< [nx] */
    int32_t n_planes;
    const fsmpc_real *planes;     /**< [n_planes x (nx + 1)] (d, h) of unit rows h, each plane stored once */
    int32_t n_nodes;              /**< internal nodes (0: the root is a label) */
    int32_t max_depth;            /**< internal nodes on the longest root-to-leaf path */
    int32_t root;                 /**< 0, or -label - 1 when n_nodes = 0 */
    const int32_t *nodes;         /**< [n_nodes x 3] (plane, left, right) */
    fsmpc_real scale;             /**< a of u = a k(x/a) (1: the table as stored; see above) */
} fsmpc_empc;

/** Closed-loop cost of the eMPC law (issues 11, 14; fsmpc_rt_empc_path_cost):
 *  J(x) = sum_{k < T(x)} (x_k'Q x_k + u_k'R u_k) + x_T'P x_T, x_{k+1} = A x_k + B u_k, u_k = the
 *  table's u0 at x_k, T(x) = first k with xf_A x_k <= xf_b (X_f), certified T(x) <= T_max. */
typedef struct {
    const fsmpc_empc *table;      /**< the law table of u0 */
    int32_t T_max;                /**< certified bound on T(x) over the feasible set, 1 .. FSMPC_EMPC_PATH_LIMIT */
    const fsmpc_real *A;          /**< [nx x nx] */
    const fsmpc_real *B;          /**< [nx x nu] */
    const fsmpc_real *Q;          /**< [nx x nx] */
    const fsmpc_real *R;          /**< [nu x nu] */
    const fsmpc_real *P;          /**< [nx x nx] DARE matrix of the mpQP's terminal cost */
    int32_t xf_rows;              /**< rows of X_f (>= 1) */
    const fsmpc_real *xf_A;       /**< [xf_rows x nx] */
    const fsmpc_real *xf_b;       /**< [xf_rows] */
} fsmpc_empc_path;

/** Reals of a closed-loop piece (H upper triangle row by row, f, c) for state length nx. */
#define FSMPC_EMPC_PIECE_LEN(nx) ((nx) * ((nx) + 1) / 2 + (nx) + 1)

/** Terminal cost l_N(e) = e'We + a1 |e5| + a2 e5^2 + a3 e5^3 + a4 e5^4 (5.23, 5.48). */
typedef struct {
    const fsmpc_real *W;          /**< [5 x 5] */
    const fsmpc_real *a;          /**< [4] a1..a4 */
} fsmpc_terminal_cost;

/** kappa1's terminal ingredients: cost (5.23), ellipsoid {e : e'Pe <= beta} (5.37). */
typedef struct {
    fsmpc_terminal_cost cost;
    const fsmpc_real *P;          /**< [5 x 5] */
    fsmpc_real beta;
} fsmpc_kappa1_terminal;

/** kappa2's terminal ingredients: cost (5.48), polytope-interval
 *  {e : A (e1..e4) <= b, |e5| <= e5_max} (5.57). */
typedef struct {
    fsmpc_terminal_cost cost;
    int32_t rows;
    const fsmpc_real *A;          /**< [rows x 4] */
    const fsmpc_real *b;          /**< [rows] */
    fsmpc_real e5_max;            /**< rad/s */
    fsmpc_real empc_cost_scale;   /**< c of l_N = c (J(e1, e3) + J(e2, e4)) + (5.48), J the closed-loop eMPC cost; 0: none */
} fsmpc_kappa2_terminal;

/** One fault scenario: sizes, constants and pointers into its const tables. */
typedef struct {
    int32_t runtime_version;      /**< FSMPC_RUNTIME_VERSION the data was generated for */
    int32_t n_thrusters;          /**< 1 .. FSMPC_MAX_THRUSTERS */
    int32_t u_rows;               /**< rows of U = {F : U_A F <= U_b} */
    fsmpc_real radius;            /**< micro-orbit radius r, m */
    fsmpc_real omega0;            /**< orbit angular velocity (eq. 4.6), rad/s */
    fsmpc_real frame_angle;       /**< local frame = body frame rotated by this, rad */
    const fsmpc_real *M_inv;      /**< [3 x 3] M^-1 of eq. (4.15) */
    const fsmpc_real *K;          /**< [3 x 5] K of eq. (5.3) */
    const fsmpc_real *U_A;        /**< [u_rows x 3] U of eq. (4.3), local frame, without F_virt */
    const fsmpc_real *U_b;        /**< [u_rows], > 0 */
    const fsmpc_real *T;          /**< [3 x 3] frame rotation, F_local = T F_body */
    const fsmpc_real *F_virt_local; /**< [3] F_virt, local frame */
    const fsmpc_real *D;          /**< [3 x n_thrusters] D of eq. (3.4) */
    const fsmpc_pair_allocator *pairs;   /**< NULL: no four opposing pairs (then allocate uses qp) */
    const fsmpc_qp_allocator *qp;        /**< allocation QP (A.1); NULL: no allocator */
    const fsmpc_empc *empc;              /**< NULL: no eMPC partition */
    const fsmpc_kappa1_terminal *kappa1; /**< NULL: kappa1 not designed */
    const fsmpc_kappa2_terminal *kappa2; /**< NULL: kappa2 not designed */
} fsmpc_scenario;

/* The runtime's link names carry the precision (suffix _f or _d): a case compiled in one
 * precision cannot link against the runtime compiled in the other, and one program may link
 * both. Sources use the names without suffix. */
#if FSMPC_REAL_IS_FLOAT
#define fsmpc_rt_wrap_angle             fsmpc_rt_wrap_angle_f
#define fsmpc_rt_centre_state           fsmpc_rt_centre_state_f
#define fsmpc_rt_error_state            fsmpc_rt_error_state_f
#define fsmpc_rt_truncate               fsmpc_rt_truncate_f
#define fsmpc_rt_kappa_fb               fsmpc_rt_kappa_fb_f
#define fsmpc_rt_local_to_body          fsmpc_rt_local_to_body_f
#define fsmpc_rt_thrust_resultant       fsmpc_rt_thrust_resultant_f
#define fsmpc_rt_evaluate_kfb           fsmpc_rt_evaluate_kfb_f
#define fsmpc_rt_allocate               fsmpc_rt_allocate_f
#define fsmpc_rt_allocate_qp            fsmpc_rt_allocate_qp_f
#define fsmpc_rt_empc_locate            fsmpc_rt_empc_locate_f
#define fsmpc_rt_empc_path_cost         fsmpc_rt_empc_path_cost_f
#define fsmpc_rt_empc_piece_value       fsmpc_rt_empc_piece_value_f
#define fsmpc_rt_empc_evaluate          fsmpc_rt_empc_evaluate_f
#define fsmpc_rt_empc_mu                fsmpc_rt_empc_mu_f
#define fsmpc_rt_terminal_cost          fsmpc_rt_terminal_cost_f
#define fsmpc_rt_kappa2_terminal_cost   fsmpc_rt_kappa2_terminal_cost_f
#define fsmpc_rt_kappa1_in_terminal_set fsmpc_rt_kappa1_in_terminal_set_f
#define fsmpc_rt_kappa2_in_terminal_set fsmpc_rt_kappa2_in_terminal_set_f
#else
#define fsmpc_rt_wrap_angle             fsmpc_rt_wrap_angle_d
#define fsmpc_rt_centre_state           fsmpc_rt_centre_state_d
#define fsmpc_rt_error_state            fsmpc_rt_error_state_d
#define fsmpc_rt_truncate               fsmpc_rt_truncate_d
#define fsmpc_rt_kappa_fb               fsmpc_rt_kappa_fb_d
#define fsmpc_rt_local_to_body          fsmpc_rt_local_to_body_d
#define fsmpc_rt_thrust_resultant       fsmpc_rt_thrust_resultant_d
#define fsmpc_rt_evaluate_kfb           fsmpc_rt_evaluate_kfb_d
#define fsmpc_rt_allocate               fsmpc_rt_allocate_d
#define fsmpc_rt_allocate_qp            fsmpc_rt_allocate_qp_d
#define fsmpc_rt_empc_locate            fsmpc_rt_empc_locate_d
#define fsmpc_rt_empc_path_cost         fsmpc_rt_empc_path_cost_d
#define fsmpc_rt_empc_piece_value       fsmpc_rt_empc_piece_value_d
#define fsmpc_rt_empc_evaluate          fsmpc_rt_empc_evaluate_d
#define fsmpc_rt_empc_mu                fsmpc_rt_empc_mu_d
#define fsmpc_rt_terminal_cost          fsmpc_rt_terminal_cost_d
#define fsmpc_rt_kappa2_terminal_cost   fsmpc_rt_kappa2_terminal_cost_d
#define fsmpc_rt_kappa1_in_terminal_set fsmpc_rt_kappa1_in_terminal_set_d
#define fsmpc_rt_kappa2_in_terminal_set fsmpc_rt_kappa2_in_terminal_set_d
#endif

/* --- orbit-centre model and kappa_fb (fsmpc_kfb.c) --------------------------------------------- */

/** alpha wrapped to (-FSMPC_PI, FSMPC_PI]; |alpha| <= FSMPC_ALPHA_MAX, else FSMPC_NONFINITE_INPUT. */
fsmpc_status fsmpc_rt_wrap_angle(fsmpc_real alpha, fsmpc_real *wrapped);

/** Centre state (eq. 4.9-4.10) of robot state x; c[5] = alpha wrapped to (-pi, pi]. */
fsmpc_status fsmpc_rt_centre_state(const fsmpc_scenario *s, const fsmpc_real x[6], fsmpc_real c[6]);

/** Error state (eq. 4.21); ref = (chi1, chi2, chi1', chi2') or NULL (origin at rest); e[5] wrapped. */
fsmpc_status fsmpc_rt_error_state(const fsmpc_scenario *s, const fsmpc_real c[6], const fsmpc_real ref[4],
                                  fsmpc_real e[6]);

/** Truncation (Def. 10) against U; F_trunc satisfies U_A F_trunc <= U_b in exact arithmetic. */
fsmpc_status fsmpc_rt_truncate(const fsmpc_scenario *s, const fsmpc_real F[3], fsmpc_real F_trunc[3],
                               fsmpc_real *gamma);

/** kappa_fb (5.2) with truncation; any finite alpha = e[5] is accepted. */
fsmpc_status fsmpc_rt_kappa_fb(const fsmpc_scenario *s, const fsmpc_real e[6], const fsmpc_real chi_ddot[2],
                               fsmpc_real F[3], fsmpc_real u[3], fsmpc_real *gamma);

/** F_body = T' (F_local + F_virt_local) (eq. 4.3). */
fsmpc_status fsmpc_rt_local_to_body(const fsmpc_scenario *s, const fsmpc_real F_local[3], fsmpc_real F_body[3]);

/** F_body = D thrust (eq. 3.4). */
fsmpc_status fsmpc_rt_thrust_resultant(const fsmpc_scenario *s, const fsmpc_real *thrust, fsmpc_real F_body[3]);

/** Chain centre_state, error_state, kappa_fb, local_to_body and (thrust != NULL) allocate. */
fsmpc_status fsmpc_rt_evaluate_kfb(const fsmpc_scenario *s, const fsmpc_real x[6], const fsmpc_real ref[6],
                                   fsmpc_real e[6], fsmpc_real F_local[3], fsmpc_real *gamma,
                                   fsmpc_real F_body[3], fsmpc_real *thrust);

/* --- allocation (fsmpc_alloc.c) ---------------------------------------------------------------- */

/** Allocation of F_body to the thrusters, explicit (pairs) if the scenario has it, else the QP:
 *  FSMPC_INFEASIBLE_DEMAND if not realisable. */
fsmpc_status fsmpc_rt_allocate(const fsmpc_scenario *s, const fsmpc_real F_body[3], fsmpc_real *thrust);

/** The allocation QP (A.1) by the dual active-set method (fsmpc_alloc_qp.c): FSMPC_OK,
 *  FSMPC_INFEASIBLE_DEMAND, FSMPC_NONFINITE_INPUT, FSMPC_NULL_ARGUMENT, FSMPC_CORRUPT_TABLE or
 *  FSMPC_ITERATION_LIMIT. */
fsmpc_status fsmpc_rt_allocate_qp(const fsmpc_scenario *s, const fsmpc_real F_body[3], fsmpc_real *thrust);

/* --- explicit MPC (fsmpc_empc.c) --------------------------------------------------------------- */

/** Law index of x (-1: outside the feasible set). Status: OK, NONFINITE_INPUT, NULL_ARGUMENT,
 *  CORRUPT_TABLE. */
fsmpc_status fsmpc_rt_empc_locate(const fsmpc_empc *m, const fsmpc_real *x, int32_t *law);

/** Closed-loop cost J(x) (cost, may be NULL), path length T(x) (steps, may be NULL) and the piece
 *  (may be NULL; FSMPC_EMPC_PIECE_LEN(nx) reals): the quadratic x'Hx + f'x + c of J along the path's
 *  law sequence. Status: OK; OUTSIDE_PARTITION if the path leaves the feasible set (x outside it);
 *  NONFINITE_INPUT; NULL_ARGUMENT; CORRUPT_TABLE for inconsistent data or a path longer than T_max
 *  (impossible for an intact table: T_max is certified). */
fsmpc_status fsmpc_rt_empc_path_cost(const fsmpc_empc_path *p, const fsmpc_real *x, fsmpc_real *cost,
                                     fsmpc_real *piece, int32_t *steps);

/** V = x'H x + f'x + c of a piece (FSMPC_EMPC_PIECE_LEN(nx) reals) at x, and (if not NULL) grad [nx] =
 *  2 H x + f and hess [nx x nx] = 2 H; NONFINITE_INPUT for a non-finite piece, x or result. */
fsmpc_status fsmpc_rt_empc_piece_value(int32_t nx, const fsmpc_real *piece, const fsmpc_real *x, fsmpc_real *value,
                                       fsmpc_real *grad, fsmpc_real *hess);

/** u0 = F_l x + g_l of the law l of x, truncated into the input set; law (if not NULL) = l.
 *  OUTSIDE_PARTITION outside the feasible set (law = -1 written). The table stores no value
 *  function: the closed-loop cost of the law is fsmpc_rt_empc_path_cost. */
fsmpc_status fsmpc_rt_empc_evaluate(const fsmpc_empc *m, const fsmpc_real *x, fsmpc_real *u, int32_t *law);

/** mu(e1..e4) of kappa2's terminal controller (5.42-5.43). */
fsmpc_status fsmpc_rt_empc_mu(const fsmpc_empc *m, const fsmpc_real e[4], fsmpc_real mu[2]);

/* --- terminal ingredients (fsmpc_terminal.c) --------------------------------------------------- */

fsmpc_status fsmpc_rt_terminal_cost(const fsmpc_terminal_cost *t, const fsmpc_real e[5], fsmpc_real *cost);
/** kappa2's l_N: (5.48) plus, where empc_cost_scale > 0, the certified closed-loop eMPC cost
 *  c (J(e1, e3) + J(e2, e4)), which needs the path data p of the separable table (OUTSIDE_PARTITION
 *  outside X_t,1; CORRUPT_TABLE when p is missing). */
fsmpc_status fsmpc_rt_kappa2_terminal_cost(const fsmpc_kappa2_terminal *t, const fsmpc_empc_path *p,
                                           const fsmpc_real e[5], fsmpc_real *cost);
fsmpc_status fsmpc_rt_kappa1_in_terminal_set(const fsmpc_kappa1_terminal *t, const fsmpc_real e[5],
                                             int32_t *inside, fsmpc_real *margin);
fsmpc_status fsmpc_rt_kappa2_in_terminal_set(const fsmpc_kappa2_terminal *t, const fsmpc_real e[5],
                                             int32_t *inside, fsmpc_real *margin);

#ifdef __cplusplus
}
#endif

#endif /* FSMPC_RUNTIME_H */
