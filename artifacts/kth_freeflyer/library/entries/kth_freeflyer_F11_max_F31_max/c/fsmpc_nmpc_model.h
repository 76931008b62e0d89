/**
 * @file fsmpc_nmpc_model.h
 * @brief Internal to the fsmpc NMPC runtime: the Euler model (5.10) with the nominal input (5.11),
 *        the constraints and costs of (5.12), with first and second derivatives (READINGS N3).
 *
 * Stage variables z = (e1, e2, e3, e4, e5, alpha, ub1, ub2, ub3) (9); terminal variables
 * (e1..e5, alpha, s) (7). Matrices are row-major.
 */
#ifndef FSMPC_NMPC_MODEL_H
#define FSMPC_NMPC_MODEL_H

#include "fsmpc_nmpc.h"
#include "fsmpc_rt_util.h"

#define FSMPC_NMPC_NZ 9                 /**< stage variables */
#define FSMPC_NMPC_NT 7                 /**< terminal variables (e, s) */

#if FSMPC_REAL_IS_FLOAT
#define FSMPC_NMPC_SQRT sqrtf
#define FSMPC_NMPC_LOG logf
#else
#define FSMPC_NMPC_SQRT sqrt
#define FSMPC_NMPC_LOG log
#endif

#define FSMPC_NMPC_NJ 17                /**< reals of a stage's compact Jacobian (fsmpc_nmpc_point) */

#define fsmpc_nmpc_point_eval FSMPC_NMPC_NAME(fsmpc_nmpc_point_eval)
#define fsmpc_nmpc_point_step FSMPC_NMPC_NAME(fsmpc_nmpc_point_step)
#define fsmpc_nmpc_point_jacobian FSMPC_NMPC_NAME(fsmpc_nmpc_point_jacobian)
#define fsmpc_nmpc_point_constraints FSMPC_NMPC_NAME(fsmpc_nmpc_point_constraints)
#define fsmpc_nmpc_point_hessian FSMPC_NMPC_NAME(fsmpc_nmpc_point_hessian)
#define fsmpc_nmpc_model_step FSMPC_NMPC_NAME(fsmpc_nmpc_model_step)
#define fsmpc_nmpc_model_input FSMPC_NMPC_NAME(fsmpc_nmpc_model_input)
#define fsmpc_nmpc_stage_cost FSMPC_NMPC_NAME(fsmpc_nmpc_stage_cost)
#define fsmpc_nmpc_stage_hessian FSMPC_NMPC_NAME(fsmpc_nmpc_stage_hessian)
#define fsmpc_nmpc_terminal_cost FSMPC_NMPC_NAME(fsmpc_nmpc_terminal_cost)
#define fsmpc_nmpc_terminal_rows FSMPC_NMPC_NAME(fsmpc_nmpc_terminal_rows)
#define fsmpc_nmpc_value_pieces FSMPC_NMPC_NAME(fsmpc_nmpc_value_pieces)
#define fsmpc_nmpc_value_pieces_ok FSMPC_NMPC_NAME(fsmpc_nmpc_value_pieces_ok)
#define fsmpc_nmpc_terminal_constraints FSMPC_NMPC_NAME(fsmpc_nmpc_terminal_constraints)
#define fsmpc_nmpc_terminal_hessian FSMPC_NMPC_NAME(fsmpc_nmpc_terminal_hessian)

/**
 * One trigonometric point of a stage (x, ub, acc): sin and cos of alpha are evaluated once, the
 * full input F (5.11) and w = R(alpha) M F (4.18); with derivatives (deriv != 0) also the alpha
 * derivatives the Jacobian and the Hessian need. A line-search trial needs values only.
 */
typedef struct {
    fsmpc_real c, s;                /* cos alpha, sin alpha */
    fsmpc_real ut[3], F[3], w[3];   /* u_tilde = m (chi1'', chi2'', 0), F = ub + R^T u_tilde, w = R M F */
    int deriv;                      /* 1: the fields below are valid */
    fsmpc_real RM[9], R1M[9];       /* R M = dw/dub, R' M = d2w/dalpha dub */
    fsmpc_real F_a[3], F_aa[3];     /* dF/dalpha = R'^T u_tilde, d2F/dalpha2 = R''^T u_tilde */
    fsmpc_real w_a[3], w_aa[3];     /* dw/dalpha, d2w/dalpha2 */
} fsmpc_nmpc_point;

/** The point of (alpha, ub, acc), with derivatives if deriv != 0. */
void fsmpc_nmpc_point_eval(const fsmpc_nmpc_data *d, fsmpc_real alpha, const fsmpc_real ub[3],
                           const fsmpc_real acc[2], int deriv, fsmpc_nmpc_point *p);

/** Next state Phi(x, ub) of (5.10) at the point p of (x[5], ub). */
void fsmpc_nmpc_point_step(const fsmpc_nmpc_data *d, const fsmpc_real x[6], const fsmpc_nmpc_point *p,
                           const fsmpc_real acc[2], fsmpc_real xn[6]);

/**
 * Compact Jacobian of (5.10) at x and the point p (with derivatives): A = dPhi/dx = I + the 8
 * entries (0,2) (1,3) (2,4) (2,5) (3,4) (3,5) (4,5) (5,4) in J[0..7]; B = dPhi/dub is zero but
 * in rows 2..4, J[8..16] = delta R M (3x3 row-major). The Riccati recursion uses this structure.
 */
void fsmpc_nmpc_point_jacobian(const fsmpc_nmpc_data *d, const fsmpc_real x[6], const fsmpc_nmpc_point *p,
                               fsmpc_real J[FSMPC_NMPC_NJ]);

/** Stage constraints g = A_U F - b_U (u_rows) and, unless NULL, dg/dalpha (needs p->deriv); dg/dub = A_U. */
void fsmpc_nmpc_point_constraints(const fsmpc_nmpc_data *d, const fsmpc_nmpc_point *p, fsmpc_real *g,
                                  fsmpc_real *g_alpha);

/** H += Hessian over z of  stage cost - y' Phi(z) + lam' g(z)  (9x9) at z = (x, ub) and its point p. */
void fsmpc_nmpc_point_hessian(const fsmpc_nmpc_data *d, const fsmpc_real x[6], const fsmpc_nmpc_point *p,
                              const fsmpc_real y[6], const fsmpc_real *lam, fsmpc_real H[81]);

/** Phi(x, ub) of (5.10); A = dPhi/dx (6x6) and B = dPhi/dub (6x3) dense unless NULL (the tests' view). */
void fsmpc_nmpc_model_step(const fsmpc_nmpc_data *d, const fsmpc_real x[6], const fsmpc_real ub[3],
                           const fsmpc_real acc[2], fsmpc_real xn[6], fsmpc_real *A, fsmpc_real *B);

/** Full input F = ub + R(alpha)^T m (acc, 0) of (5.11). */
void fsmpc_nmpc_model_input(const fsmpc_nmpc_data *d, fsmpc_real alpha, const fsmpc_real ub[3],
                            const fsmpc_real acc[2], fsmpc_real F[3]);

/** fsmpc_nmpc_point_hessian at z = (x, ub) (the tests' view). */
void fsmpc_nmpc_stage_hessian(const fsmpc_nmpc_data *d, const fsmpc_real z[9], const fsmpc_real acc[2],
                              const fsmpc_real y[6], const fsmpc_real *lam, fsmpc_real H[81]);

/** Stage cost and, unless NULL, its gradient (9). */
fsmpc_real fsmpc_nmpc_stage_cost(const fsmpc_nmpc_data *d, const fsmpc_real z[9], fsmpc_real *grad);

/** Terminal cost l_N(e) without the a1 |e5| term (one function, so that the terminal cost of a
 *  design can change): value, gradient (6) and Hessian (6x6) unless NULL. With a value term
 *  (d->value_path != NULL) ``region`` holds the two axes' closed-loop pieces (fsmpc_nmpc_value_pieces). */
fsmpc_real fsmpc_nmpc_terminal_cost(const fsmpc_nmpc_data *d, const fsmpc_real *region,
                                    const fsmpc_real x[6], fsmpc_real *grad,
                                    fsmpc_real *hess);

/** Rows of the terminal constraints g_T(x, s) <= 0 (terminal set, then s >= +-e5). */
int fsmpc_nmpc_terminal_rows(const fsmpc_nmpc_data *d);

/** Terminal constraint values (rows) and, unless NULL, the Jacobian rows (rows x 7): all of them
 *  if all != 0, else only those that depend on x (the ellipsoid's; the others are constant and
 *  kept from a call with all != 0). */
void fsmpc_nmpc_terminal_constraints(const fsmpc_nmpc_data *d, const fsmpc_real x[6], fsmpc_real s,
                                     fsmpc_real *g, fsmpc_real *J, int all);

/** H (7x7) += Hessian of lam' g_T (only the ellipsoid is curved). */
void fsmpc_nmpc_terminal_hessian(const fsmpc_nmpc_data *d, const fsmpc_real *lam, fsmpc_real H[49]);

/** Pieces of the value term at e_N: for each axis a the closed-loop piece of J at its state
 *  (FSMPC_EMPC_PIECE_LEN(2) reals at pieces + 6a; the LQR quadratic x'Px where the axis is outside
 *  the feasible set), then the two path lengths (pieces[12], pieces[13]). -1 if the law table or
 *  path data are corrupted (a path longer than T_max included) or x is non-finite, else 0. */
int fsmpc_nmpc_value_pieces(const fsmpc_nmpc_data *d, const fsmpc_real x[6], fsmpc_real *pieces);

/** 1 if the pieces (and path lengths) held for the value term are finite. */
int fsmpc_nmpc_value_pieces_ok(const fsmpc_nmpc_data *d, const fsmpc_real *pieces);

#endif /* FSMPC_NMPC_MODEL_H */
