/*
 * fsmpc_alloc_qp.c: the allocation QP (A.1) for any thruster layout,
 *
 *     min 1/2 |f|^2  s.t.  D f = F_body - F_fault,  0 <= f_i <= ub_i,
 *
 * (ub_i = f_max of a working thruster, 0 for a stuck one: its stuck force is in F_fault), solved
 * exactly by the dual active-set method of Goldfarb and Idnani ("A numerically stable dual method
 * for solving strictly convex quadratic programs", Math. Programming 27, 1983), specialised to
 * bound constraints: the active bounds fix variables, so every projection reduces to the 3 x 3
 * matrix M = D_F D_F' of the free thrusters F (Cholesky, refactored at every change). READINGS A2.
 *
 * Part of the hand-written fsmpc runtime (templates/runtime/ of the toolchain), copied verbatim
 * into every generated case package; do not edit a copy. C99, no allocation, no mutable state;
 * work memory: a few arrays of FSMPC_MAX_THRUSTERS reals on the stack.
 *
 * Method. Start from the minimiser with the equalities only (all thrusters free). While a free
 * thruster violates a bound p, step along the primal direction z (the change of f that moves f_p
 * towards its bound keeping D f fixed and the active bounds fixed) and the dual direction r (the
 * change of the active bounds' multipliers); a full step makes p active, a partial step drops the
 * active bound whose multiplier reaches 0 and continues with p. A violated bound p whose normal
 * is a combination of the active normals (z = 0) and no droppable bound proves the demand
 * infeasible (no f within the bounds realises it).
 *
 * Termination (Goldfarb-Idnani, Theorem 3): every full step strictly increases 1/2 |f|^2 and ends
 * at the minimiser for its active set, so no active set is repeated at a full step; between two
 * full steps at most n - 3 bounds are dropped. With n thrusters there are at most 3^n active sets
 * (each thruster free, at 0 or at ub), so the method stops after at most (n - 2) 3^n steps. That
 * bound is finite but not a useful cap; the runtime caps the steps at FSMPC_QP_MAX_STEPS
 * (default 8 FSMPC_MAX_THRUSTERS = 160; tests/test_allocator_qp.py checks that a build capped at
 * n + 3 steps solves every tested demand of the tested layouts) and returns FSMPC_ITERATION_LIMIT
 * beyond, never a wrong allocation. The result is then re-solved exactly on the final active set and its KKT conditions
 * are checked (f within the bounds, D f = demand, the bounds' multipliers >= 0, within the
 * scenario's tolerance); a failed check, or free thrusters whose M becomes numerically singular,
 * also gives FSMPC_ITERATION_LIMIT (the result could not be certified). After every full step
 * the active set's minimiser and multipliers are recomputed exactly (no drift of the updates).
 */
#include "fsmpc_rt_util.h"

#define FSMPC_QP_FREE 0
#define FSMPC_QP_LOWER 1       /* f_i = 0 active */
#define FSMPC_QP_UPPER 2       /* f_i = ub_i active */
#define FSMPC_QP_FIXED 3       /* ub_i = 0: stuck or failed, f_i = 0 always */

/* Cholesky factor L (lower, row-major 3 x 3) of M = sum over free i of d_i d_i'; 0 if M is not
 * positive definite (the free thrusters span fewer than 3 dimensions). */
static int fsmpc_qp_factor(const fsmpc_real *D, int32_t n, const int32_t *state, fsmpc_real L[9])
{
    fsmpc_real M[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0}, scale = (fsmpc_real)0;
    int32_t i, j, k;
    for (k = 0; k < n; ++k) {
        if (state[k] == FSMPC_QP_FREE) {
            for (i = 0; i < 3; ++i) {
                for (j = 0; j < 3; ++j) {
                    M[i * 3 + j] += D[i * n + k] * D[j * n + k];
                }
            }
        }
    }
    for (i = 0; i < 3; ++i) {
        scale = (M[i * 4] > scale) ? M[i * 4] : scale;
    }
    return fsmpc_rt_chol3(M, (fsmpc_real)1e3 * FSMPC_EPS * scale, L);
}

static fsmpc_real fsmpc_qp_dcol(const fsmpc_real *D, int32_t n, int32_t k, const fsmpc_real v[3])
{
    return D[k] * v[0] + D[n + k] * v[1] + D[2 * n + k] * v[2];
}

/* the exact minimiser for the active set in state: f_F = D_F' lam with M lam = rhs - D_U ub_U */
static int fsmpc_qp_exact(const fsmpc_real *D, int32_t n, const fsmpc_real *ub, const int32_t *state,
                          const fsmpc_real rhs[3], fsmpc_real *f, fsmpc_real lam[3])
{
    fsmpc_real L[9], b[3];
    int32_t i, k;
    if (!fsmpc_qp_factor(D, n, state, L)) {
        return 0;
    }
    for (i = 0; i < 3; ++i) {
        b[i] = rhs[i];
        for (k = 0; k < n; ++k) {
            if (state[k] == FSMPC_QP_UPPER) {
                b[i] -= D[i * n + k] * ub[k];
            }
        }
    }
    fsmpc_rt_chol3_solve(L, b, lam);
    for (k = 0; k < n; ++k) {
        f[k] = (state[k] == FSMPC_QP_FREE) ? fsmpc_qp_dcol(D, n, k, lam)
                                           : ((state[k] == FSMPC_QP_UPPER) ? ub[k] : (fsmpc_real)0);
    }
    return 1;
}

/* KKT conditions of the final active set within tol: bounds, D f = rhs, multipliers >= 0 */
static int fsmpc_qp_kkt(const fsmpc_real *D, int32_t n, const fsmpc_real *ub, const int32_t *state,
                        const fsmpc_real rhs[3], const fsmpc_real *f, const fsmpc_real lam[3], fsmpc_real tol)
{
    int32_t i, k;
    for (i = 0; i < 3; ++i) {
        fsmpc_real s = -rhs[i];
        for (k = 0; k < n; ++k) {
            s += D[i * n + k] * f[k];
        }
        if (!(FSMPC_FABS(s) <= tol)) {
            return 0;
        }
    }
    for (k = 0; k < n; ++k) {
        const fsmpc_real g = fsmpc_qp_dcol(D, n, k, lam);
        if ((state[k] == FSMPC_QP_FREE && !(f[k] >= -tol && f[k] <= ub[k] + tol))
            || (state[k] == FSMPC_QP_LOWER && !(g <= tol)) || (state[k] == FSMPC_QP_UPPER && !(g >= ub[k] - tol))) {
            return 0;
        }
    }
    return 1;
}

/* multipliers of the active bounds at the minimiser f_F = D_F' lam of the active set */
static void fsmpc_qp_multipliers(const fsmpc_real *D, int32_t n, const fsmpc_real *ub, const int32_t *state,
                                 const fsmpc_real lam[3], fsmpc_real *u)
{
    int32_t k;
    for (k = 0; k < n; ++k) {
        const fsmpc_real g = fsmpc_qp_dcol(D, n, k, lam);
        u[k] = (state[k] == FSMPC_QP_LOWER) ? -g : ((state[k] == FSMPC_QP_UPPER) ? g - ub[k] : (fsmpc_real)0);
        u[k] = (u[k] > (fsmpc_real)0) ? u[k] : (fsmpc_real)0;
    }
}

/* most violated bound of a free thruster (index, sigma = +1 lower / -1 upper), -1 if none */
static int32_t fsmpc_qp_violated(int32_t n, const fsmpc_real *ub, const int32_t *state, const fsmpc_real *f,
                                 fsmpc_real tol, fsmpc_real *sigma)
{
    fsmpc_real worst = tol;
    int32_t k, p = -1;
    for (k = 0; k < n; ++k) {
        if (state[k] == FSMPC_QP_FREE) {
            if (-f[k] > worst) {
                worst = -f[k];
                p = k;
                *sigma = (fsmpc_real)1;
            }
            if (f[k] - ub[k] > worst) {
                worst = f[k] - ub[k];
                p = k;
                *sigma = (fsmpc_real)-1;
            }
        }
    }
    return p;
}

/* One Goldfarb-Idnani step towards bound (p, sigma): 1 full step (p now active), 0 partial step
 * (a bound dropped), -1 infeasible, -2 singular (corrupt data). */
static int fsmpc_qp_step(const fsmpc_real *D, int32_t n, const fsmpc_real *ub, int32_t *state, fsmpc_real *f,
                         fsmpc_real *u, int32_t p, fsmpc_real sigma)
{
    fsmpc_real L[9], dp[3], w[3], zn, t1 = (fsmpc_real)-1, t2 = (fsmpc_real)-1, t, slack;
    int32_t k, drop = -1;
    if (!fsmpc_qp_factor(D, n, state, L)) {
        return -2;
    }
    dp[0] = D[p];
    dp[1] = D[n + p];
    dp[2] = D[2 * n + p];
    fsmpc_rt_chol3_solve(L, dp, w);                  /* w = M^-1 d_p */
    zn = (fsmpc_real)1 - fsmpc_qp_dcol(D, n, p, w);
    for (k = 0; k < n; ++k) {                  /* dual step: r_k = -sigma_k d_k' (sigma M^-1 d_p) */
        if (state[k] == FSMPC_QP_LOWER || state[k] == FSMPC_QP_UPPER) {
            const fsmpc_real sk = (state[k] == FSMPC_QP_LOWER) ? (fsmpc_real)1 : (fsmpc_real)-1;
            const fsmpc_real r = -sk * sigma * fsmpc_qp_dcol(D, n, k, w);
            if (r > (fsmpc_real)0 && (t1 < (fsmpc_real)0 || u[k] / r < t1)) {
                t1 = u[k] / r;
                drop = k;
            }
        }
    }
    slack = (sigma > (fsmpc_real)0) ? f[p] : ub[p] - f[p];
    if (zn > (fsmpc_real)1e3 * FSMPC_EPS) {
        t2 = -slack / zn;
    }
    if (t1 < (fsmpc_real)0 && t2 < (fsmpc_real)0) {
        return -1;                             /* z = 0 and nothing to drop: infeasible */
    }
    t = (t2 >= (fsmpc_real)0 && (t1 < (fsmpc_real)0 || t2 <= t1)) ? t2 : t1;
    for (k = 0; k < n; ++k) {
        if (state[k] == FSMPC_QP_FREE) {       /* primal step along z_k = sigma delta_kp - d_k' w sigma */
            f[k] += t * sigma * (((k == p) ? (fsmpc_real)1 : (fsmpc_real)0) - fsmpc_qp_dcol(D, n, k, w));
        } else if (state[k] == FSMPC_QP_LOWER || state[k] == FSMPC_QP_UPPER) {
            const fsmpc_real sk = (state[k] == FSMPC_QP_LOWER) ? (fsmpc_real)1 : (fsmpc_real)-1;
            u[k] -= t * (-sk * sigma * fsmpc_qp_dcol(D, n, k, w));
        }
    }
    u[p] += t;
    if (t == t2) {
        state[p] = (sigma > (fsmpc_real)0) ? FSMPC_QP_LOWER : FSMPC_QP_UPPER;
        f[p] = (sigma > (fsmpc_real)0) ? (fsmpc_real)0 : ub[p];
        return 1;
    }
    state[drop] = FSMPC_QP_FREE;
    u[drop] = (fsmpc_real)0;
    return 0;
}

fsmpc_status fsmpc_rt_allocate_qp(const fsmpc_scenario *s, const fsmpc_real F_body[3], fsmpc_real *thrust)
{
    const fsmpc_qp_allocator *q;
    fsmpc_real rhs[3], f[FSMPC_MAX_THRUSTERS], u[FSMPC_MAX_THRUSTERS], lam[3], scale = (fsmpc_real)1, tol, sigma = 1;
    int32_t state[FSMPC_MAX_THRUSTERS], n, k, step, p = -1, res = 1;
    if (s == NULL || F_body == NULL || thrust == NULL || s->qp == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    q = s->qp;
    n = s->n_thrusters;
    if (n < 3 || n > FSMPC_MAX_THRUSTERS) {
        return FSMPC_CORRUPT_TABLE;
    }
    if (!fsmpc_rt_finite(F_body, 3)) {
        return FSMPC_NONFINITE_INPUT;
    }
    for (k = 0; k < 3; ++k) {
        rhs[k] = F_body[k] - q->F_fault[k];
        scale = (FSMPC_FABS(rhs[k]) > scale) ? FSMPC_FABS(rhs[k]) : scale;
    }
    for (k = 0; k < n; ++k) {
        if (!(q->ub[k] >= (fsmpc_real)0) || !isfinite(q->ub[k])) {
            return FSMPC_CORRUPT_TABLE;
        }
        state[k] = (q->ub[k] > (fsmpc_real)0) ? FSMPC_QP_FREE : FSMPC_QP_FIXED;
        u[k] = (fsmpc_real)0;
        scale = (q->ub[k] > scale) ? q->ub[k] : scale;
    }
    tol = q->tol * scale;
    if (!isfinite(scale) || !fsmpc_qp_exact(s->D, n, q->ub, state, rhs, f, lam)) {
        return isfinite(scale) ? FSMPC_CORRUPT_TABLE : FSMPC_NONFINITE_INPUT;
    }
    for (step = 0; step < FSMPC_QP_MAX_STEPS; ++step) {
        if (res != 0) {                        /* after a full step: the next violated bound */
            p = fsmpc_qp_violated(n, q->ub, state, f, tol, &sigma);
            if (p < 0) {
                break;
            }
        }
        res = fsmpc_qp_step(s->D, n, q->ub, state, f, u, p, sigma);
        if (res == -1) {
            return FSMPC_INFEASIBLE_DEMAND;
        }
        if (res == 1 && !fsmpc_qp_exact(s->D, n, q->ub, state, rhs, f, lam)) {
            res = -2;                          /* by rounding, the active normals became dependent */
        }
        if (res == -2) {
            return FSMPC_ITERATION_LIMIT;
        }
        if (res == 1) {                        /* re-solved exactly above: fresh multipliers */
            fsmpc_qp_multipliers(s->D, n, q->ub, state, lam, u);
        }
    }
    if (step == FSMPC_QP_MAX_STEPS || !fsmpc_qp_exact(s->D, n, q->ub, state, rhs, f, lam)
        || !fsmpc_qp_kkt(s->D, n, q->ub, state, rhs, f, lam, tol)) {
        return FSMPC_ITERATION_LIMIT;
    }
    for (k = 0; k < n; ++k) {                  /* clip rounding, add the stuck forces */
        f[k] = (f[k] < (fsmpc_real)0) ? (fsmpc_real)0 : ((f[k] > q->ub[k]) ? q->ub[k] : f[k]);
        f[k] += q->stuck[k];
    }
    fsmpc_rt_copy(thrust, f, n);
    return FSMPC_OK;
}
