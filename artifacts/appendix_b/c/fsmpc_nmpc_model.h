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

#define FSMPC_NMPC_NZ 9                 /**< stage variables */
#define FSMPC_NMPC_NT 7                 /**< terminal variables (e, s) */

#if FSMPC_REAL_IS_FLOAT
#define FSMPC_NMPC_SQRT sqrtf
#define FSMPC_NMPC_LOG logf
#else
#define FSMPC_NMPC_SQRT sqrt
#define FSMPC_NMPC_LOG log
#endif

#define fsmpc_nmpc_model_step FSMPC_NMPC_NAME(fsmpc_nmpc_model_step)
#define fsmpc_nmpc_model_input FSMPC_NMPC_NAME(fsmpc_nmpc_model_input)
#define fsmpc_nmpc_stage_constraints FSMPC_NMPC_NAME(fsmpc_nmpc_stage_constraints)
#define fsmpc_nmpc_stage_cost FSMPC_NMPC_NAME(fsmpc_nmpc_stage_cost)
#define fsmpc_nmpc_stage_hessian FSMPC_NMPC_NAME(fsmpc_nmpc_stage_hessian)
#define fsmpc_nmpc_terminal_cost FSMPC_NMPC_NAME(fsmpc_nmpc_terminal_cost)
#define fsmpc_nmpc_terminal_rows FSMPC_NMPC_NAME(fsmpc_nmpc_terminal_rows)
#define fsmpc_nmpc_value_regions FSMPC_NMPC_NAME(fsmpc_nmpc_value_regions)
#define fsmpc_nmpc_terminal_constraints FSMPC_NMPC_NAME(fsmpc_nmpc_terminal_constraints)
#define fsmpc_nmpc_terminal_hessian FSMPC_NMPC_NAME(fsmpc_nmpc_terminal_hessian)

/** Next state Phi(x, ub) of (5.10); A = dPhi/dx (6x6) and B = dPhi/dub (6x3) unless NULL. */
void fsmpc_nmpc_model_step(const fsmpc_nmpc_data *d, const fsmpc_real x[6], const fsmpc_real ub[3],
                           const fsmpc_real acc[2], fsmpc_real xn[6], fsmpc_real *A, fsmpc_real *B);

/** Full input F = ub + R(alpha)^T m (acc, 0) of (5.11). */
void fsmpc_nmpc_model_input(const fsmpc_nmpc_data *d, fsmpc_real alpha, const fsmpc_real ub[3],
                            const fsmpc_real acc[2], fsmpc_real F[3]);

/** Stage constraints g = A_U F - b_U (u_rows) and dg/dalpha (u_rows); dg/dub = A_U. */
void fsmpc_nmpc_stage_constraints(const fsmpc_nmpc_data *d, const fsmpc_real z[9], const fsmpc_real acc[2],
                                  fsmpc_real *g, fsmpc_real *g_alpha);

/** Stage cost and, unless NULL, its gradient (9). */
fsmpc_real fsmpc_nmpc_stage_cost(const fsmpc_nmpc_data *d, const fsmpc_real z[9], fsmpc_real *grad);

/** H += Hessian over z of  stage cost - y' Phi(z) + lam' g(z)  (9x9). */
void fsmpc_nmpc_stage_hessian(const fsmpc_nmpc_data *d, const fsmpc_real z[9], const fsmpc_real acc[2],
                              const fsmpc_real y[6], const fsmpc_real *lam, fsmpc_real H[81]);

/** Terminal cost l_N(e) without the a1 |e5| term (one function, so that the terminal cost of a
 *  design can change): value, gradient (6) and Hessian (6x6) unless NULL. With a value term
 *  (d->value_empc != NULL) ``region`` holds the two axes' region indices (as reals). */
fsmpc_real fsmpc_nmpc_terminal_cost(const fsmpc_nmpc_data *d, const fsmpc_real *region,
                                    const fsmpc_real x[6], fsmpc_real *grad,
                                    fsmpc_real *hess);

/** Rows of the terminal constraints g_T(x, s) <= 0 (terminal set, then s >= +-e5). */
int fsmpc_nmpc_terminal_rows(const fsmpc_nmpc_data *d);

/** Terminal constraint values (rows) and Jacobian rows (rows x 7) unless NULL. */
void fsmpc_nmpc_terminal_constraints(const fsmpc_nmpc_data *d, const fsmpc_real x[6], fsmpc_real s,
                                     fsmpc_real *g, fsmpc_real *J);

/** H (7x7) += Hessian of lam' g_T (only the ellipsoid is curved). */
void fsmpc_nmpc_terminal_hessian(const fsmpc_nmpc_data *d, const fsmpc_real *lam, fsmpc_real H[49]);

/** Regions of the value term at e_N: region[a] = region of axis a containing it (kept if the
 *  axis is outside the partition); -1 if the partition is corrupted or x non-finite, else 0. */
int fsmpc_nmpc_value_regions(const fsmpc_nmpc_data *d, const fsmpc_real x[6], fsmpc_real region[2]);

#endif /* FSMPC_NMPC_MODEL_H */
