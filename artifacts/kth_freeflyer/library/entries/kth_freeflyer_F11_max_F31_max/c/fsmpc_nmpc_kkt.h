/**
 * @file fsmpc_nmpc_kkt.h
 * @brief Internal to the fsmpc NMPC runtime: the work-array layout and the Riccati solution of
 *        the interior-point Newton system of (5.12) (READINGS N2).
 */
#ifndef FSMPC_NMPC_KKT_H
#define FSMPC_NMPC_KKT_H

#include "fsmpc_nmpc_model.h"

#define fsmpc_nmpc_layout_of FSMPC_NMPC_NAME(fsmpc_nmpc_layout_of)
#define fsmpc_nmpc_riccati FSMPC_NMPC_NAME(fsmpc_nmpc_riccati)
#define fsmpc_nmpc_jac_tmul FSMPC_NMPC_NAME(fsmpc_nmpc_jac_tmul)
#define fsmpc_nmpc_ip_solve FSMPC_NMPC_NAME(fsmpc_nmpc_ip_solve)
#define fsmpc_nmpc_kfb_truncated FSMPC_NMPC_NAME(fsmpc_nmpc_kfb_truncated)
#define fsmpc_nmpc_eval FSMPC_NMPC_NAME(fsmpc_nmpc_eval)
#define fsmpc_nmpc_merit FSMPC_NMPC_NAME(fsmpc_nmpc_merit)
#define fsmpc_nmpc_residuals FSMPC_NMPC_NAME(fsmpc_nmpc_residuals)
#define fsmpc_nmpc_dual_scale FSMPC_NMPC_NAME(fsmpc_nmpc_dual_scale)
#define fsmpc_nmpc_newton FSMPC_NMPC_NAME(fsmpc_nmpc_newton)
#define fsmpc_nmpc_slack_directions FSMPC_NMPC_NAME(fsmpc_nmpc_slack_directions)
#define fsmpc_nmpc_dir_derivative FSMPC_NMPC_NAME(fsmpc_nmpc_dir_derivative)

/* internal outcome of a solve (never in info->solver): value data of a region read are corrupted */
#define FSMPC_NMPC_CORRUPT 4

/* initial points of fsmpc_nmpc_ip_solve */
#define FSMPC_NMPC_GUESS_WARM 0         /* the plan in the work array, shifted by one stage */
#define FSMPC_NMPC_GUESS_KAPPA_FB 1     /* rollout of kappa_fb (5.2) on (5.10) */
#define FSMPC_NMPC_GUESS_NOMINAL 2      /* rollout of the nominal input alone (ub = 0) */
#define FSMPC_NMPC_GUESS_RESUME 3       /* the iterate in the work array, unshifted (region re-solve) */

/** Offsets (in reals) of the arrays in the work array; N stages, m = u_rows, mt terminal rows. */
typedef struct {
    int N, m, mt, has_s;            /* has_s: the a1 |e5| term is present (variable s) */
    /* plan (kept between steps) */
    size_t X, U, S, Y, LS, TS, LT, TT, plan_end;
    /* first inputs F of the last successful plan; backup of X..TT during a solve */
    size_t FP, BK;
    /* trial point of the line search */
    size_t X2, U2, S2, TS2, TT2;
    /* Newton direction; YN = new dynamics multipliers */
    size_t DX, DU, DS, YN, DLS, DTS, DLT, DTT;
    /* linearisation at the current iterate */
    size_t J, H, G, HT, GT, GS, GA, GTV, JT, GF, C;     /* J: compact stage Jacobians (FSMPC_NMPC_NJ) */
    /* Riccati factors */
    size_t P, p, K, kf;
    /* closed-loop pieces of the two axes (FSMPC_EMPC_PIECE_LEN(2) reals each), then their path
     * lengths (integers stored as reals); only with a value term */
    size_t RG;
    size_t total;
} fsmpc_nmpc_layout;

/** Fill the layout; 0 if the sizes in d are outside the runtime's limits. */
int fsmpc_nmpc_layout_of(const fsmpc_nmpc_data *d, fsmpc_nmpc_layout *l);

/**
 * Solve the Newton system for the stage matrices H, G, HT, GT, the compact Jacobians J of the
 * dynamics (A, B with the structure of (5.10)), defects C
 * (all in w at the offsets of l), with reg added to the diagonal of every Hessian block:
 * writes DX, DU, DS and YN. Returns 0 if a pivot of the factorisation is not positive (the
 * reduced Hessian is not positive definite).
 */
int fsmpc_nmpc_riccati(const fsmpc_nmpc_layout *l, fsmpc_real *w, fsmpc_real reg);

/** rx = A' y, ru = B' y for the compact Jacobian J of a stage. */
void fsmpc_nmpc_jac_tmul(const fsmpc_real *J, const fsmpc_real y[6], fsmpc_real rx[6], fsmpc_real ru[3]);

/** Interior-point iterations from the initial point ``guess`` (fsmpc_nmpc_ip.c); returns the
 *  fsmpc_nmpc_solver_status and adds the iterations to info. */
int fsmpc_nmpc_ip_solve(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w, const fsmpc_real e[6],
                        const fsmpc_real *acc, int guess, fsmpc_nmpc_info *info);

/* ------------------------------------------------ the iterate (fsmpc_nmpc_eval.c) */
/** Merit terms of an iterate: |c|_1, |g + t|_1, sum log t. */
typedef struct {
    fsmpc_real c1, g1, logt;
} fsmpc_nmpc_values;

/** KKT residuals: stationarity (unscaled), equality, inequality (g + t), complementarity (max lam t). */
typedef struct {
    fsmpc_real stat, eq, ineq, comp;
} fsmpc_nmpc_kkt;

/** Objective *f, defects C, constraints GS, GTV at (X, U, S) (offsets into w); with full != 0
 *  also the gradients GF, the compact Jacobians J, GA, the x-dependent rows of JT and the stage
 *  Hessians H of the Lagrangian at the multipliers Y, LS; full == 2 (first iterate of a solve)
 *  also writes the constant rows of JT. */
void fsmpc_nmpc_eval(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w, size_t X, size_t U,
                     size_t S, const fsmpc_real *acc, int full, fsmpc_real *f);

/** Merit terms with the defects and constraints in w and the slacks at TS, TT. */
void fsmpc_nmpc_merit(const fsmpc_nmpc_layout *l, const fsmpc_real *w, size_t TS, size_t TT, fsmpc_nmpc_values *v);

/** KKT residuals of the iterate (after a full fsmpc_nmpc_eval). */
void fsmpc_nmpc_residuals(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, const fsmpc_real *w,
                          fsmpc_nmpc_kkt *r);

/** Dual scaling of the stationarity test (IPOPT's s_d with s_max = 100). */
fsmpc_real fsmpc_nmpc_dual_scale(const fsmpc_nmpc_layout *l, const fsmpc_real *w);

/** The condensed Newton system (G, the condensed H, HT, GT) for barrier parameter mu. */
void fsmpc_nmpc_newton(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w, fsmpc_real mu);

/** Delta t, Delta lam of every row from the primal direction; *ap, *ad = the largest primal and
 *  dual steps of the fraction-to-boundary rule with tau. */
void fsmpc_nmpc_slack_directions(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w,
                                 fsmpc_real mu, fsmpc_real tau, fsmpc_real *ap, fsmpc_real *ad);

/** Directional derivative of the barrier objective f - mu sum log t along the direction. */
fsmpc_real fsmpc_nmpc_dir_derivative(const fsmpc_nmpc_layout *l, const fsmpc_real *w, fsmpc_real mu);

/** kappa_fb (5.2) truncated into U (Def. 10) on data already checked (fsmpc_nmpc_kappa_fb without
 *  the checks: the cold start's rollout calls it at every stage). */
void fsmpc_nmpc_kfb_truncated(const fsmpc_nmpc_data *d, const fsmpc_real e[6], const fsmpc_real chi_ddot[2],
                              fsmpc_real F[3]);

#endif /* FSMPC_NMPC_KKT_H */
