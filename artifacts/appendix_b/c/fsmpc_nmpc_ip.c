/**
 * @file fsmpc_nmpc_ip.c
 * @brief Primal-dual interior-point iterations of the NMPC (5.12) (READINGS N2, N4, N5).
 *
 * Inequalities g(w) <= 0 get slacks t > 0: g + t = 0, multipliers lam >= 0, lam t = mu. Each
 * iteration linearises (5.12) at the iterate (exact Hessian of the Lagrangian, model file),
 * solves the Newton system by the Riccati recursion (kkt file; the Hessian is regularised by
 * reg I until the reduced Hessian is positive definite), keeps t and lam positive by the
 * fraction-to-boundary rule and backtracks with IPOPT's filter acceptance tests (see line_search).
 * mu follows IPOPT's monotone rule (barrier_update). Converged when the KKT residuals are below tol.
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

/* ------------------------------------------------------------------ evaluation */
typedef struct {
    fsmpc_real f, c1, g1, logt;     /* objective, |c|_1, |g + t|_1, sum log t */
} nmpc_values;

/* f, defects C, g (GS, GTV) at (X, U, S); with full != 0 also A, B, GA, JT and GF */
static void eval_point(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w, size_t X,
                       size_t U, size_t S, const fsmpc_real *acc, int full, fsmpc_real *f_out)
{
    const size_t N = (size_t)l->N, m = (size_t)l->m;
    fsmpc_real f = 0, z[9], xn[6];
    size_t k;
    int i;
    for (k = 0; k < N; ++k) {
        for (i = 0; i < 6; ++i) {
            z[i] = w[X + 6 * k + (size_t)i];
        }
        for (i = 0; i < 3; ++i) {
            z[6 + i] = w[U + 3 * k + (size_t)i];
        }
        f += fsmpc_nmpc_stage_cost(d, z, full ? w + l->GF + 9 * k : NULL);
        fsmpc_nmpc_model_step(d, z, z + 6, acc + 2 * k, xn, full ? w + l->A + 36 * k : NULL,
                              full ? w + l->B + 18 * k : NULL);
        for (i = 0; i < 6; ++i) {
            w[l->C + 6 * k + (size_t)i] = w[X + 6 * (k + 1) + (size_t)i] - xn[i];   /* c_k = e_{k+1} - Phi */
        }
        fsmpc_nmpc_stage_constraints(d, z, acc + 2 * k, w + l->GS + m * k, full ? w + l->GA + m * k : NULL);
    }
    f += fsmpc_nmpc_terminal_cost(d, w + l->RG, w + X + 6 * N, full ? w + l->GF + 9 * N : NULL, NULL);
    f += d->e5_abs * w[S];
    if (full) {
        w[l->GF + 9 * N + 6] = d->e5_abs;
    }
    fsmpc_nmpc_terminal_constraints(d, w + X + 6 * N, w[S], w + l->GTV, full ? w + l->JT : NULL);
    *f_out = f;
}

static void merit_parts(const fsmpc_nmpc_layout *l, const fsmpc_real *w, size_t TS, size_t TT, nmpc_values *v)
{
    const size_t ms = (size_t)l->m * (size_t)l->N, mt = (size_t)l->mt, nc = 6 * (size_t)l->N;
    size_t i;
    v->c1 = 0;
    v->g1 = 0;
    v->logt = 0;
    for (i = 0; i < nc; ++i) {
        v->c1 += FSMPC_FABS(w[l->C + i]);
    }
    for (i = 0; i < ms; ++i) {
        v->g1 += FSMPC_FABS(w[l->GS + i] + w[TS + i]);
        v->logt += FSMPC_NMPC_LOG(w[TS + i]);
    }
    for (i = 0; i < mt; ++i) {
        v->g1 += FSMPC_FABS(w[l->GTV + i] + w[TT + i]);
        v->logt += FSMPC_NMPC_LOG(w[TT + i]);
    }
}

/* ------------------------------------------------------------------ KKT residuals */
typedef struct {
    fsmpc_real stat, eq, ineq, comp, comp_avg, comp_min;
} nmpc_kkt;

static void stage_jacobian_row(const fsmpc_nmpc_data *d, const fsmpc_real *w, const fsmpc_nmpc_layout *l,
                               size_t k, size_t i, fsmpc_real row[9])
{
    int j;
    for (j = 0; j < 9; ++j) {
        row[j] = 0;
    }
    row[5] = w[l->GA + (size_t)l->m * k + i];
    for (j = 0; j < 3; ++j) {
        row[6 + j] = d->U_A[3 * i + (size_t)j];
    }
}

static fsmpc_real grad_lagrangian_stage(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, const fsmpc_real *w,
                                        size_t k)
{
    const size_t m = (size_t)l->m;
    const fsmpc_real *A = w + l->A + 36 * k, *B = w + l->B + 18 * k, *y = w + l->Y + 6 * k;
    fsmpc_real r[9], row[9], worst = 0;
    size_t i;
    int j, q;
    for (j = 0; j < 9; ++j) {
        r[j] = w[l->GF + 9 * k + (size_t)j];
    }
    for (j = 0; j < 6; ++j) {
        for (q = 0; q < 6; ++q) {
            r[j] -= A[6 * q + j] * y[q];
        }
        if (k > 0) {
            r[j] += w[l->Y + 6 * (k - 1) + (size_t)j];
        }
    }
    for (j = 0; j < 3; ++j) {
        for (q = 0; q < 6; ++q) {
            r[6 + j] -= B[3 * q + j] * y[q];
        }
    }
    for (i = 0; i < m; ++i) {
        stage_jacobian_row(d, w, l, k, i, row);
        for (j = 0; j < 9; ++j) {
            r[j] += row[j] * w[l->LS + m * k + i];
        }
    }
    for (j = (k == 0 ? 6 : 0); j < 9; ++j) {           /* e_0 is fixed */
        worst = nmpc_max(worst, FSMPC_FABS(r[j]));
    }
    return worst;
}

static void kkt_residuals(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, const fsmpc_real *w, nmpc_kkt *r)
{
    const size_t N = (size_t)l->N, ms = (size_t)l->m * N, mt = (size_t)l->mt;
    fsmpc_real rt[7], sum = 0;
    size_t k, i;
    int j;
    r->stat = 0;
    r->eq = 0;
    r->ineq = 0;
    r->comp = 0;
    r->comp_min = -1;
    for (k = 0; k < N; ++k) {
        r->stat = nmpc_max(r->stat, grad_lagrangian_stage(d, l, w, k));
    }
    for (j = 0; j < 7; ++j) {
        rt[j] = w[l->GF + 9 * N + (size_t)j] + (j < 6 ? w[l->Y + 6 * (N - 1) + (size_t)j] : 0);
    }
    for (i = 0; i < mt; ++i) {
        for (j = 0; j < 7; ++j) {
            rt[j] += w[l->JT + 7 * i + (size_t)j] * w[l->LT + i];
        }
    }
    for (j = 0; j < (l->has_s ? 7 : 6); ++j) {
        r->stat = nmpc_max(r->stat, FSMPC_FABS(rt[j]));
    }
    for (i = 0; i < 6 * N; ++i) {
        r->eq = nmpc_max(r->eq, FSMPC_FABS(w[l->C + i]));
    }
    for (i = 0; i < ms + mt; ++i) {
        const fsmpc_real g = i < ms ? w[l->GS + i] : w[l->GTV + i - ms];
        const fsmpc_real t = i < ms ? w[l->TS + i] : w[l->TT + i - ms];
        const fsmpc_real lt = (i < ms ? w[l->LS + i] : w[l->LT + i - ms]) * t;
        r->ineq = nmpc_max(r->ineq, FSMPC_FABS(g + t));
        r->comp = nmpc_max(r->comp, lt);
        r->comp_min = r->comp_min < 0 ? lt : nmpc_min(r->comp_min, lt);
        sum += lt;
    }
    r->comp_avg = sum / (fsmpc_real)(ms + mt);
}

/* ------------------------------------------------------------------ Newton system */
static void build_newton(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w,
                         const fsmpc_real *acc, fsmpc_real mu)
{
    const size_t N = (size_t)l->N, m = (size_t)l->m, mt = (size_t)l->mt;
    fsmpc_real z[9], row[9], h36[36];
    size_t k, i;
    int a, b;
    for (k = 0; k < N; ++k) {
        fsmpc_real *H = w + l->H + 81 * k, *G = w + l->G + 9 * k;
        for (a = 0; a < 81; ++a) {
            H[a] = 0;
        }
        for (a = 0; a < 6; ++a) {
            z[a] = w[l->X + 6 * k + (size_t)a];
        }
        for (a = 0; a < 3; ++a) {
            z[6 + a] = w[l->U + 3 * k + (size_t)a];
        }
        fsmpc_nmpc_stage_hessian(d, z, acc + 2 * k, w + l->Y + 6 * k, w + l->LS + m * k, H);
        for (a = 0; a < 9; ++a) {
            G[a] = w[l->GF + 9 * k + (size_t)a];
        }
        for (i = 0; i < m; ++i) {
            const fsmpc_real t = w[l->TS + m * k + i], lam = w[l->LS + m * k + i];
            const fsmpc_real sig = lam / t, coef = sig * (w[l->GS + m * k + i] + t) + mu / t;
            stage_jacobian_row(d, w, l, k, i, row);
            for (a = 5; a < 9; ++a) {
                G[a] += row[a] * coef;
                for (b = 5; b < 9; ++b) {
                    H[9 * a + b] += sig * row[a] * row[b];
                }
            }
        }
    }
    fsmpc_nmpc_terminal_cost(d, w + l->RG, w + l->X + 6 * N, NULL, h36);
    for (a = 0; a < 49; ++a) {
        w[l->HT + (size_t)a] = (a / 7 < 6 && a % 7 < 6) ? h36[6 * (a / 7) + a % 7] : 0;
    }
    fsmpc_nmpc_terminal_hessian(d, w + l->LT, w + l->HT);
    for (a = 0; a < 7; ++a) {
        w[l->GT + (size_t)a] = w[l->GF + 9 * N + (size_t)a];
    }
    for (i = 0; i < mt; ++i) {
        const fsmpc_real t = w[l->TT + i], lam = w[l->LT + i], *J = w + l->JT + 7 * i;
        const fsmpc_real sig = lam / t, coef = sig * (w[l->GTV + i] + t) + mu / t;
        for (a = 0; a < 7; ++a) {
            if (J[a] == 0) {                            /* polytope rows touch e1..e4 only */
                continue;
            }
            w[l->GT + (size_t)a] += J[a] * coef;
            for (b = 0; b < 7; ++b) {
                w[l->HT + 7 * (size_t)a + (size_t)b] += sig * J[a] * J[b];
            }
        }
    }
}

/* Delta t, Delta lam of every row from the primal direction; returns the largest primal and dual
 * steps allowed by the fraction-to-boundary rule */
static void slack_directions(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w, fsmpc_real mu,
                             fsmpc_real tau, fsmpc_real *ap, fsmpc_real *ad)
{
    const size_t N = (size_t)l->N, m = (size_t)l->m, ms = m * N, mt = (size_t)l->mt;
    fsmpc_real row[9];
    size_t i;
    int j;
    *ap = 1;
    *ad = 1;
    for (i = 0; i < ms + mt; ++i) {
        const int st = i < ms;
        const size_t r = st ? i : i - ms, k = st ? i / m : N;
        const fsmpc_real g = st ? w[l->GS + r] : w[l->GTV + r];
        const fsmpc_real t = st ? w[l->TS + r] : w[l->TT + r];
        const fsmpc_real lam = st ? w[l->LS + r] : w[l->LT + r];
        fsmpc_real jd = 0, dt, dl;
        if (st) {
            stage_jacobian_row(d, w, l, k, i % m, row);
            for (j = 5; j < 9; ++j) {
                jd += row[j] * (j < 6 ? w[l->DX + 6 * k + (size_t)j] : w[l->DU + 3 * k + (size_t)j - 6]);
            }
        } else {
            for (j = 0; j < 6; ++j) {
                jd += w[l->JT + 7 * r + (size_t)j] * w[l->DX + 6 * N + (size_t)j];
            }
            jd += w[l->JT + 7 * r + 6] * w[l->DS];
        }
        dt = -(g + t) - jd;                                  /* linearised g + t = 0 */
        dl = lam / t * (jd + g + t) - lam + mu / t;          /* linearised lam t = mu */
        w[(st ? l->DTS : l->DTT) + r] = dt;
        w[(st ? l->DLS : l->DLT) + r] = dl;
        if (dt < 0) {
            *ap = nmpc_min(*ap, -tau * t / dt);
        }
        if (dl < 0) {
            *ad = nmpc_min(*ad, -tau * lam / dl);
        }
    }
}

/* ------------------------------------------------------------------ line search and update */
static fsmpc_real dir_derivative(const fsmpc_nmpc_layout *l, const fsmpc_real *w, fsmpc_real mu)
{
    const size_t N = (size_t)l->N, ms = (size_t)l->m * N, mt = (size_t)l->mt;
    fsmpc_real D = w[l->GF + 9 * N + 6] * w[l->DS];
    size_t k, i;
    int j;
    for (k = 0; k < N; ++k) {
        for (j = 0; j < 6; ++j) {
            D += w[l->GF + 9 * k + (size_t)j] * w[l->DX + 6 * k + (size_t)j];
        }
        for (j = 0; j < 3; ++j) {
            D += w[l->GF + 9 * k + 6 + (size_t)j] * w[l->DU + 3 * k + (size_t)j];
        }
    }
    for (j = 0; j < 6; ++j) {
        D += w[l->GF + 9 * N + (size_t)j] * w[l->DX + 6 * N + (size_t)j];
    }
    for (i = 0; i < ms; ++i) {
        D -= mu * w[l->DTS + i] / w[l->TS + i];
    }
    for (i = 0; i < mt; ++i) {
        D -= mu * w[l->DTT + i] / w[l->TT + i];
    }
    return D;
}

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
 * of theta or of phi, with theta <= theta_max. Leaves the accepted trial point in X2.. */
static fsmpc_real line_search(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w,
                              const fsmpc_real *acc, fsmpc_real mu, fsmpc_real theta_max, fsmpc_real f0,
                              fsmpc_real a_max)
{
    nmpc_values v0, v;
    fsmpc_real phi0, theta0, D, a = a_max, f;
    int it;
    merit_parts(l, w, l->TS, l->TT, &v0);
    phi0 = f0 - mu * v0.logt;
    theta0 = v0.c1 + v0.g1;
    D = dir_derivative(l, w, mu);
    for (it = 0; it < FSMPC_NMPC_LS_LIMIT; ++it) {
        fsmpc_real phi, theta;
        int ok;
        trial_point(l, w, a);
        eval_point(d, l, w, l->X2, l->U2, l->S2, acc, 0, &f);
        merit_parts(l, w, l->TS2, l->TT2, &v);
        phi = f - mu * v.logt;
        theta = v.c1 + v.g1;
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
    for (i = 0; i < ms + mt; ++i) {
        const int st = i < ms;
        const size_t r = st ? i : i - ms;
        fsmpc_real *t = w + (st ? l->TS : l->TT) + r, *lam = w + (st ? l->LS : l->LT) + r;
        *t = w[(st ? l->TS2 : l->TT2) + r];
        *lam += ad * w[(st ? l->DLS : l->DLT) + r];
        *lam = nmpc_max(nmpc_min(*lam, NMPC_LAM_KAPPA * mu / *t), mu / (NMPC_LAM_KAPPA * *t));
    }
}

/* dual scaling of the stationarity test (IPOPT's s_d with s_max = 100) */
static fsmpc_real dual_scale(const fsmpc_nmpc_layout *l, const fsmpc_real *w)
{
    const size_t N = (size_t)l->N, ms = (size_t)l->m * N, mt = (size_t)l->mt;
    fsmpc_real sum = 0;
    size_t i;
    for (i = 0; i < 6 * N; ++i) {
        sum += FSMPC_FABS(w[l->Y + i]);
    }
    for (i = 0; i < ms; ++i) {
        sum += w[l->LS + i];
    }
    for (i = 0; i < mt; ++i) {
        sum += w[l->LT + i];
    }
    return nmpc_max(1, sum / (fsmpc_real)(6 * N + ms + mt) / 100);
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
            (void)fsmpc_nmpc_kappa_fb(d, x, acc + 2 * k, F);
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
    eval_point(d, l, w, l->X, l->U, l->S, acc, 0, &f);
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
    eval_point(d, l, w, l->X, l->U, l->S, acc, 0, &f);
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
 * current mu is solved to 10 mu; mu <- max(tol / 10, min(0.2 mu, mu^1.5)) */
static fsmpc_real barrier_update(const fsmpc_nmpc_layout *l, const fsmpc_real *w, const nmpc_kkt *r,
                                 fsmpc_real mu, fsmpc_real tol)
{
    const fsmpc_real e = nmpc_max(r->stat / dual_scale(l, w), nmpc_max(r->eq, r->ineq));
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

static int ip_loop(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w, const fsmpc_real *acc,
                   int max_iter, fsmpc_real mu, fsmpc_nmpc_info *info)
{
    fsmpc_real theta_max = -1, f = 0;
    nmpc_kkt r;
    int it;
    for (it = 0; it <= max_iter; ++it) {
        fsmpc_real tau, ap, ad, a;
        eval_point(d, l, w, l->X, l->U, l->S, acc, 1, &f);
        kkt_residuals(d, l, w, &r);
        info->cost = f;
        info->kkt_stationarity = r.stat;
        info->kkt_equality = r.eq;
        info->kkt_inequality = r.ineq;
        info->kkt_complementarity = r.comp;
        if (!isfinite(f) || !isfinite(r.stat) || !isfinite(r.comp)) {
            return FSMPC_NMPC_NUMERICAL;
        }
        if (r.stat <= d->tol * dual_scale(l, w) && r.eq <= d->tol && r.ineq <= d->tol && r.comp <= d->tol) {
            return FSMPC_NMPC_SOLVED;
        }
        if (it == max_iter) {
            break;
        }
        ++info->iterations;
        mu = barrier_update(l, w, &r, mu, d->tol);
        build_newton(d, l, w, acc, mu);
        if (!factorise(l, w, &info->regularised)) {
            return FSMPC_NMPC_NUMERICAL;
        }
        tau = nmpc_max(NMPC_TAU_MIN, 1 - mu);
        slack_directions(d, l, w, mu, tau, &ap, &ad);
        if (theta_max < 0) {
            nmpc_values v;
            merit_parts(l, w, l->TS, l->TT, &v);
            theta_max = (fsmpc_real)1e4 * nmpc_max(1, v.c1 + v.g1);
        }
        if (nmpc_max(r.stat / dual_scale(l, w), nmpc_max(r.eq, r.ineq)) <= NMPC_LOCAL) {
            trial_point(l, w, ap);                      /* local phase: Newton steps, no line search */
            a = ap;
        } else {
            a = line_search(d, l, w, acc, mu, theta_max, f, ap);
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
