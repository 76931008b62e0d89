/**
 * @file fsmpc_nmpc_ip.c
 * @brief Primal-dual interior-point iterations of the NMPC (5.12) (READINGS N2, N4, N5); the
 *        iterate's evaluation is in fsmpc_nmpc_eval.c.
 *
 * Inequalities g(w) <= 0 get slacks t > 0: g + t = 0, multipliers lam >= 0, lam t = mu. Each
 * iteration linearises (5.12) at the iterate (exact Hessian of the Lagrangian, model file),
 * solves the Newton system by the Riccati recursion (kkt file; the Hessian is regularised by
 * reg I until the reduced Hessian is positive definite), keeps t and lam positive by the
 * fraction-to-boundary rule and backtracks with IPOPT's filter acceptance tests (see line_search).
 * mu follows IPOPT's monotone rule (barrier_update). Converged when the KKT residuals are below tol.
 * The dual scaling is computed once per iteration; the merit terms of the accepted trial point
 * are those of the next iterate (same primal point and slacks) and are not recomputed.
 */
#include <float.h>
#ifdef FSMPC_NMPC_DEBUG
#include <stdio.h>
#endif
#include "fsmpc_nmpc_kkt.h"

#if FSMPC_REAL_IS_FLOAT
#define NMPC_EPS FLT_EPSILON
#else
#define NMPC_EPS DBL_EPSILON
#endif

#define NMPC_TAU_MIN ((fsmpc_real)0.99)     /* fraction to the boundary */
#define NMPC_ARMIJO ((fsmpc_real)1e-4)
#define NMPC_SLACK_COLD ((fsmpc_real)1e-2)  /* smallest initial slack of a cold start */
#define NMPC_SLACK_WARM ((fsmpc_real)1e-6)  /* smallest initial slack of a warm start */
#define NMPC_MU_COLD ((fsmpc_real)1)
#define NMPC_REG_FIRST ((fsmpc_real)1e-8)
#define NMPC_LOCAL ((fsmpc_real)1e-4)      /* KKT error below which full steps are taken */
#define NMPC_KAPPA_EPS ((fsmpc_real)10)
#define NMPC_KAPPA_MU ((fsmpc_real)0.2)
#define NMPC_GAMMA ((fsmpc_real)1e-5)       /* sufficient decrease of theta or phi */
#define NMPC_LAM_KAPPA ((fsmpc_real)1e10)   /* lam t stays within [mu / kappa, kappa mu] */


static fsmpc_real nmpc_max(fsmpc_real a, fsmpc_real b) { return a > b ? a : b; }
static fsmpc_real nmpc_min(fsmpc_real a, fsmpc_real b) { return a < b ? a : b; }

/* ------------------------------------------------------------------ line search and update */
static void trial_point(const fsmpc_nmpc_layout *l, fsmpc_real *w, fsmpc_real a)
{
    const size_t N = (size_t)l->N, ms = (size_t)l->m * N, mt = (size_t)l->mt;
    size_t i;
    for (i = 0; i < 6 * (N + 1); ++i) {
        w[l->X2 + i] = w[l->X + i] + a * w[l->DX + i];
    }
    for (i = 0; i < 3 * N; ++i) {
        w[l->U2 + i] = w[l->U + i] + a * w[l->DU + i];
    }
    w[l->S2] = w[l->S] + a * w[l->DS];
    for (i = 0; i < ms; ++i) {
        w[l->TS2 + i] = w[l->TS + i] + a * w[l->DTS + i];
    }
    for (i = 0; i < mt; ++i) {
        w[l->TT2 + i] = w[l->TT + i] + a * w[l->DTT + i];
    }
}

/* backtracking with IPOPT's acceptance tests against the current iterate (a filter of one entry,
 * theta = |c|_1 + |g + t|_1, phi = f - mu sum log t): Armijo on phi when the step is a descent
 * step for phi that dominates the infeasibility (switching condition), else a sufficient decrease
 * of theta or of phi, with theta <= theta_max. v: the merit terms of the iterate (objective f0);
 * on return the accepted trial point is in X2.., its merit terms in v. */
static fsmpc_real line_search(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w,
                              const fsmpc_real *acc, fsmpc_real mu, fsmpc_real theta_max, fsmpc_real f0,
                              fsmpc_real a_max, fsmpc_nmpc_values *v)
{
    const fsmpc_real phi0 = f0 - mu * v->logt, theta0 = v->c1 + v->g1;
    const fsmpc_real D = fsmpc_nmpc_dir_derivative(l, w, mu);
    fsmpc_real a = a_max, f;
    int it;
    for (it = 0; it < FSMPC_NMPC_LS_LIMIT; ++it) {
        fsmpc_real phi, theta;
        int ok;
        trial_point(l, w, a);
        fsmpc_nmpc_eval(d, l, w, l->X2, l->U2, l->S2, acc, 0, &f);
        fsmpc_nmpc_merit(l, w, l->TS2, l->TT2, v);
        phi = f - mu * v->logt;
        theta = v->c1 + v->g1;
        if (D < 0 && a * D * D > theta0) {              /* switching condition: f-type step */
            ok = phi <= phi0 + NMPC_ARMIJO * a * D || phi - phi0 <= 10 * NMPC_EPS * FSMPC_FABS(phi0);
        } else {
            ok = theta <= theta_max && (theta <= (1 - NMPC_GAMMA) * theta0 || phi <= phi0 - NMPC_GAMMA * theta0);
        }
        if (isfinite(phi) && isfinite(theta) && ok) {
            break;
        }
        if (it + 1 < FSMPC_NMPC_LS_LIMIT) {
            a /= 2;
        }
    }
    return a;
}

/* t <- t2, lam <- lam + ad dlam kept within [mu / (kappa t), kappa mu / t] (n rows) */
static void accept_rows(fsmpc_real *t, fsmpc_real *lam, const fsmpc_real *t2, const fsmpc_real *dl, size_t n,
                        fsmpc_real ad, fsmpc_real mu)
{
    size_t i;
    for (i = 0; i < n; ++i) {
        const fsmpc_real li = lam[i] + ad * dl[i];
        t[i] = t2[i];
        lam[i] = nmpc_max(nmpc_min(li, NMPC_LAM_KAPPA * mu / t[i]), mu / (NMPC_LAM_KAPPA * t[i]));
    }
}

static void accept(const fsmpc_nmpc_layout *l, fsmpc_real *w, fsmpc_real a, fsmpc_real ad, fsmpc_real mu)
{
    const size_t N = (size_t)l->N, ms = (size_t)l->m * N, mt = (size_t)l->mt;
    size_t i;
    for (i = 0; i < 6 * (N + 1); ++i) {
        w[l->X + i] = w[l->X2 + i];
    }
    for (i = 0; i < 3 * N; ++i) {
        w[l->U + i] = w[l->U2 + i];
    }
    w[l->S] = w[l->S2];
    for (i = 0; i < 6 * N; ++i) {
        w[l->Y + i] += a * (w[l->YN + i] - w[l->Y + i]);
    }
    accept_rows(w + l->TS, w + l->LS, w + l->TS2, w + l->DLS, ms, ad, mu);
    accept_rows(w + l->TT, w + l->LT, w + l->TT2, w + l->DLT, mt, ad, mu);
}

/* ------------------------------------------------------------------ initial points */
static void init_slacks(const fsmpc_nmpc_layout *l, fsmpc_real *w, fsmpc_real floor_t, fsmpc_real mu, int cold)
{
    const size_t ms = (size_t)l->m * (size_t)l->N, mt = (size_t)l->mt;
    size_t i;
    for (i = 0; i < ms + mt; ++i) {
        const int st = i < ms;
        const size_t r = st ? i : i - ms;
        const fsmpc_real g = w[(st ? l->GS : l->GTV) + r];
        fsmpc_real *t = w + (st ? l->TS : l->TT) + r, *lam = w + (st ? l->LS : l->LT) + r;
        *t = nmpc_max(-g, floor_t);
        *lam = cold ? mu / *t : nmpc_max(*lam, mu / (NMPC_LAM_KAPPA * *t));
    }
}

/* cold start from a rollout on (5.10) of kappa_fb (use_fb != 0) or of the nominal input alone (ub = 0) */
static void init_cold(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w,
                      const fsmpc_real e[6], const fsmpc_real *acc, int use_fb)
{
    const size_t N = (size_t)l->N;
    fsmpc_real F[3], ut[3], f;
    size_t k;
    int i;
    for (i = 0; i < 6; ++i) {
        w[l->X + (size_t)i] = e[i];
    }
    for (k = 0; k < N; ++k) {                            /* kappa_fb rollout on (5.10) */
        fsmpc_real *x = w + l->X + 6 * k, *u = w + l->U + 3 * k, zero[3] = {0, 0, 0};
        fsmpc_nmpc_model_input(d, x[5], zero, acc + 2 * k, ut);
        if (use_fb) {
            fsmpc_nmpc_kfb_truncated(d, x, acc + 2 * k, F);
        }
        for (i = 0; i < 3; ++i) {
            u[i] = use_fb ? F[i] - ut[i] : 0;
        }
        fsmpc_nmpc_model_step(d, x, u, acc + 2 * k, x + 6, NULL, NULL);
    }
    w[l->S] = l->has_s ? FSMPC_FABS(w[l->X + 6 * N + 4]) + (fsmpc_real)1e-3 : 0;
    for (k = 0; k < 6 * N; ++k) {
        w[l->Y + k] = 0;
    }
    fsmpc_nmpc_eval(d, l, w, l->X, l->U, l->S, acc, 0, &f);
    init_slacks(l, w, NMPC_SLACK_COLD, NMPC_MU_COLD, 1);
}

/* shift the plan by one stage (last stage repeated), e_0 = e */
static void init_warm(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w,
                      const fsmpc_real e[6], const fsmpc_real *acc, int shift)
{
    const size_t N = (size_t)l->N, m = (size_t)l->m;
    fsmpc_real f;
    size_t k, i;
    for (k = 0; k < N && shift; ++k) {
        for (i = 0; i < 6; ++i) {
            w[l->X + 6 * k + i] = w[l->X + 6 * (k + 1) + i];
        }
        if (k + 1 < N) {
            for (i = 0; i < 3; ++i) {
                w[l->U + 3 * k + i] = w[l->U + 3 * (k + 1) + i];
            }
            for (i = 0; i < 6; ++i) {
                w[l->Y + 6 * k + i] = w[l->Y + 6 * (k + 1) + i];
            }
            for (i = 0; i < m; ++i) {
                w[l->LS + m * k + i] = w[l->LS + m * (k + 1) + i];
                w[l->TS + m * k + i] = w[l->TS + m * (k + 1) + i];
            }
        }
    }
    for (i = 0; i < l->plan_end; ++i) {
        w[l->BK + i] = w[i];
    }
    for (i = 0; i < 6; ++i) {
        w[l->X + i] = e[i];
    }
    fsmpc_nmpc_eval(d, l, w, l->X, l->U, l->S, acc, 0, &f);
    init_slacks(l, w, NMPC_SLACK_WARM, d->mu_warm, 0);
}

/* ------------------------------------------------------------------ the interior-point loop */
/* largest |lam t - mu| */
static fsmpc_real barrier_complementarity(const fsmpc_nmpc_layout *l, const fsmpc_real *w, fsmpc_real mu)
{
    const size_t ms = (size_t)l->m * (size_t)l->N, mt = (size_t)l->mt;
    fsmpc_real v = 0;
    size_t i;
    for (i = 0; i < ms; ++i) {
        v = nmpc_max(v, FSMPC_FABS(w[l->LS + i] * w[l->TS + i] - mu));
    }
    for (i = 0; i < mt; ++i) {
        v = nmpc_max(v, FSMPC_FABS(w[l->LT + i] * w[l->TT + i] - mu));
    }
    return v;
}

/* monotone barrier rule (Fiacco-McCormick, as IPOPT): decrease mu while the barrier problem of the
 * current mu is solved to 10 mu (e: the scaled KKT error without complementarity);
 * mu <- max(tol / 10, min(0.2 mu, mu^1.5)) */
static fsmpc_real barrier_update(const fsmpc_nmpc_layout *l, const fsmpc_real *w, fsmpc_real e, fsmpc_real mu,
                                 fsmpc_real tol)
{
    int j;
    for (j = 0; j < 40 && mu > tol / 10; ++j) {
        if (nmpc_max(e, barrier_complementarity(l, w, mu)) > NMPC_KAPPA_EPS * mu) {
            break;
        }
        mu = nmpc_max(tol / 10, nmpc_min(NMPC_KAPPA_MU * mu, mu * FSMPC_NMPC_SQRT(mu)));
    }
    return mu;
}

static int factorise(const fsmpc_nmpc_layout *l, fsmpc_real *w, int *regularised)
{
    fsmpc_real reg = 0;
    int r;
    for (r = 0; r < FSMPC_NMPC_REG_LIMIT; ++r) {
        if (fsmpc_nmpc_riccati(l, w, reg)) {
            *regularised += r > 0;
            return 1;
        }
        reg = r == 0 ? NMPC_REG_FIRST : 10 * reg;
    }
    return 0;
}

/* the kkt residuals into info; 1 if they are finite */
static int report(const fsmpc_nmpc_kkt *r, fsmpc_real f, fsmpc_nmpc_info *info)
{
    info->cost = f;
    info->kkt_stationarity = r->stat;
    info->kkt_equality = r->eq;
    info->kkt_inequality = r->ineq;
    info->kkt_complementarity = r->comp;
    return isfinite(f) && isfinite(r->stat) && isfinite(r->comp);
}

static int ip_loop(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w, const fsmpc_real *acc,
                   int max_iter, fsmpc_real mu, fsmpc_nmpc_info *info)
{
    fsmpc_real theta_max = -1, f = 0;
    fsmpc_nmpc_values v;                                /* merit terms of the iterate, if have_v */
    fsmpc_nmpc_kkt r;
    int it, have_v = 0;
    for (it = 0; it <= max_iter; ++it) {
        fsmpc_real tau, ap, ad, a, sd, err;
        fsmpc_nmpc_eval(d, l, w, l->X, l->U, l->S, acc, it == 0 ? 2 : 1, &f);
        fsmpc_nmpc_residuals(d, l, w, &r);
        if (!report(&r, f, info)) {
            return FSMPC_NMPC_NUMERICAL;
        }
        sd = fsmpc_nmpc_dual_scale(l, w);               /* once per iteration: y, lam fixed until accept */
        if (r.stat <= d->tol * sd && r.eq <= d->tol && r.ineq <= d->tol && r.comp <= d->tol) {
            return FSMPC_NMPC_SOLVED;
        }
        if (it == max_iter) {
            break;
        }
        ++info->iterations;
        err = nmpc_max(r.stat / sd, nmpc_max(r.eq, r.ineq));
        mu = barrier_update(l, w, err, mu, d->tol);
        fsmpc_nmpc_newton(d, l, w, mu);
        if (!factorise(l, w, &info->regularised)) {
            return FSMPC_NMPC_NUMERICAL;
        }
        tau = nmpc_max(NMPC_TAU_MIN, 1 - mu);
        fsmpc_nmpc_slack_directions(d, l, w, mu, tau, &ap, &ad);
        if (!have_v) {
            fsmpc_nmpc_merit(l, w, l->TS, l->TT, &v);
        }
        if (theta_max < 0) {
            theta_max = (fsmpc_real)1e4 * nmpc_max(1, v.c1 + v.g1);
        }
        if (err <= NMPC_LOCAL) {
            trial_point(l, w, ap);                      /* local phase: Newton steps, no line search */
            a = ap;
            have_v = 0;
        } else {
            a = line_search(d, l, w, acc, mu, theta_max, f, ap, &v);
            have_v = 1;                                 /* the trial's terms: those of the next iterate */
        }
        accept(l, w, a, ad, mu);
#ifdef FSMPC_NMPC_DEBUG
        fprintf(stderr, "it %d mu %.3g ap %.3g a %.3g ad %.3g stat %.3g eq %.3g ineq %.3g comp %.3g\n", it, (double)mu,
                (double)ap, (double)a, (double)ad, (double)r.stat, (double)r.eq, (double)r.ineq, (double)r.comp);
#endif
    }
    return FSMPC_NMPC_MAX_ITER;
}


int fsmpc_nmpc_ip_solve(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w, const fsmpc_real e[6],
                        const fsmpc_real *acc, int guess, fsmpc_nmpc_info *info)
{
    if (guess == FSMPC_NMPC_GUESS_WARM || guess == FSMPC_NMPC_GUESS_RESUME) {
        init_warm(d, l, w, e, acc, guess == FSMPC_NMPC_GUESS_WARM);
        return ip_loop(d, l, w, acc, d->max_iter, d->mu_warm, info);
    }
    init_cold(d, l, w, e, acc, guess == FSMPC_NMPC_GUESS_KAPPA_FB);
    return ip_loop(d, l, w, acc, d->max_iter_cold, NMPC_MU_COLD, info);
}
