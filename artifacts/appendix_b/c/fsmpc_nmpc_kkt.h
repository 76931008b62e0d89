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
#define fsmpc_nmpc_ip_solve FSMPC_NMPC_NAME(fsmpc_nmpc_ip_solve)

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
    size_t A, B, H, G, HT, GT, GS, GA, GTV, JT, GF, C;
    /* Riccati factors */
    size_t P, p, K, kf;
    /* value regions of the two axes (integers stored as reals; only with a value term) */
    size_t RG;
    size_t total;
} fsmpc_nmpc_layout;

/** Fill the layout; 0 if the sizes in d are outside the runtime's limits. */
int fsmpc_nmpc_layout_of(const fsmpc_nmpc_data *d, fsmpc_nmpc_layout *l);

/**
 * Solve the Newton system for the stage matrices H, G, HT, GT, the dynamics A, B, defects C
 * (all in w at the offsets of l), with reg added to the diagonal of every Hessian block:
 * writes DX, DU, DS and YN. Returns 0 if a pivot of the factorisation is not positive (the
 * reduced Hessian is not positive definite).
 */
int fsmpc_nmpc_riccati(const fsmpc_nmpc_layout *l, fsmpc_real *w, fsmpc_real reg);

/** Interior-point iterations from the initial point ``guess`` (fsmpc_nmpc_ip.c); returns the
 *  fsmpc_nmpc_solver_status and adds the iterations to info. */
int fsmpc_nmpc_ip_solve(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w, const fsmpc_real e[6],
                        const fsmpc_real *acc, int guess, fsmpc_nmpc_info *info);

#endif /* FSMPC_NMPC_KKT_H */
