/**
 * @file fsmpc_nmpc_eval.c
 * @brief The iterate of the NMPC (5.12)'s interior-point method: its objective, defects and
 *        constraints, derivatives, merit terms, KKT residuals, the condensed Newton system and the
 *        slack and multiplier directions (READINGS N2, N4). The iterations are in fsmpc_nmpc_ip.c.
 *
 * Each stage evaluates one trigonometric point (fsmpc_nmpc_point: sin and cos of alpha once), with
 * the derivatives only at the iterate (full != 0), not at line-search trial points, which need
 * the merit terms only.
 */
#include "fsmpc_nmpc_kkt.h"

static fsmpc_real nmpc_max(fsmpc_real a, fsmpc_real b) { return a > b ? a : b; }
static fsmpc_real nmpc_min(fsmpc_real a, fsmpc_real b) { return a < b ? a : b; }

/* stage k at (X, U): cost (gradient into GF), defect C, constraints GS; with full also the
 * compact Jacobian J, dg/dalpha GA and the Hessian of the Lagrangian H (multipliers Y, LS) */
static fsmpc_real eval_stage(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w, size_t X,
                             size_t U, const fsmpc_real *acc, int full, size_t k)
{
    const size_t m = (size_t)l->m;
    const fsmpc_real *x = w + X + 6 * k;
    fsmpc_real z[9], xn[6], f;
    fsmpc_nmpc_point p;
    int i;
    for (i = 0; i < 6; ++i) {
        z[i] = x[i];
    }
    for (i = 0; i < 3; ++i) {
        z[6 + i] = w[U + 3 * k + (size_t)i];
    }
    fsmpc_nmpc_point_eval(d, z[5], z + 6, acc, full != 0, &p);
    f = fsmpc_nmpc_stage_cost(d, z, full ? w + l->GF + 9 * k : NULL);
    fsmpc_nmpc_point_step(d, z, &p, acc, xn);
    for (i = 0; i < 6; ++i) {
        w[l->C + 6 * k + (size_t)i] = x[6 + i] - xn[i];                    /* c_k = e_{k+1} - Phi */
    }
    fsmpc_nmpc_point_constraints(d, &p, w + l->GS + m * k, full ? w + l->GA + m * k : NULL);
    if (full) {
        fsmpc_real *H = w + l->H + 81 * k;
        fsmpc_nmpc_point_jacobian(d, z, &p, w + l->J + FSMPC_NMPC_NJ * k);
        for (i = 0; i < 81; ++i) {
            H[i] = 0;
        }
        fsmpc_nmpc_point_hessian(d, z, &p, w + l->Y + 6 * k, w + l->LS + m * k, H);
    }
    return f;
}

void fsmpc_nmpc_eval(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w, size_t X, size_t U,
                     size_t S, const fsmpc_real *acc, int full, fsmpc_real *f_out)
{
    const size_t N = (size_t)l->N;
    fsmpc_real f = 0;
    size_t k;
    for (k = 0; k < N; ++k) {
        f += eval_stage(d, l, w, X, U, acc + 2 * k, full, k);
    }
    f += fsmpc_nmpc_terminal_cost(d, w + l->RG, w + X + 6 * N, full ? w + l->GF + 9 * N : NULL, NULL);
    f += d->e5_abs * w[S];
    if (full) {
        w[l->GF + 9 * N + 6] = d->e5_abs;
    }
    fsmpc_nmpc_terminal_constraints(d, w + X + 6 * N, w[S], w + l->GTV, full ? w + l->JT : NULL, full == 2);
    *f_out = f;
}

void fsmpc_nmpc_merit(const fsmpc_nmpc_layout *l, const fsmpc_real *w, size_t TS, size_t TT, fsmpc_nmpc_values *v)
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

/* largest |gradient of the Lagrangian| over the variables of stage k (e_0 is fixed) */
static fsmpc_real grad_lagrangian_stage(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, const fsmpc_real *w,
                                        size_t k)
{
    const size_t m = (size_t)l->m;
    const fsmpc_real *y = w + l->Y + 6 * k, *gf = w + l->GF + 9 * k, *lam = w + l->LS + m * k;
    const fsmpc_real *ga = w + l->GA + m * k;
    fsmpc_real r[9], ay[6], by[3], worst = 0;
    size_t i;
    int j;
    fsmpc_nmpc_jac_tmul(w + l->J + FSMPC_NMPC_NJ * k, y, ay, by);
    for (j = 0; j < 6; ++j) {
        r[j] = gf[j] - ay[j] + (k > 0 ? w[l->Y + 6 * (k - 1) + (size_t)j] : 0);
    }
    for (j = 0; j < 3; ++j) {
        r[6 + j] = gf[6 + j] - by[j];
    }
    for (i = 0; i < m; ++i) {                          /* rows (0..0, dg/dalpha, A_U) */
        const fsmpc_real *au = d->U_A + 3 * i;
        r[5] += ga[i] * lam[i];
        for (j = 0; j < 3; ++j) {
            r[6 + j] += au[j] * lam[i];
        }
    }
    for (j = (k == 0 ? 6 : 0); j < 9; ++j) {
        worst = nmpc_max(worst, FSMPC_FABS(r[j]));
    }
    return worst;
}

void fsmpc_nmpc_residuals(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, const fsmpc_real *w,
                          fsmpc_nmpc_kkt *r)
{
    const size_t N = (size_t)l->N, ms = (size_t)l->m * N, mt = (size_t)l->mt;
    fsmpc_real rt[7];
    size_t k, i;
    int j;
    r->stat = 0;
    r->eq = 0;
    r->ineq = 0;
    r->comp = 0;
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
    for (i = 0; i < ms; ++i) {
        r->ineq = nmpc_max(r->ineq, FSMPC_FABS(w[l->GS + i] + w[l->TS + i]));
        r->comp = nmpc_max(r->comp, w[l->LS + i] * w[l->TS + i]);
    }
    for (i = 0; i < mt; ++i) {
        r->ineq = nmpc_max(r->ineq, FSMPC_FABS(w[l->GTV + i] + w[l->TT + i]));
        r->comp = nmpc_max(r->comp, w[l->LT + i] * w[l->TT + i]);
    }
}

fsmpc_real fsmpc_nmpc_dual_scale(const fsmpc_nmpc_layout *l, const fsmpc_real *w)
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

/* the terminal block: Hessian of l_N and of lam' g_T, condensed rows of the terminal constraints */
static void newton_terminal(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w, fsmpc_real mu)
{
    const size_t N = (size_t)l->N, mt = (size_t)l->mt;
    fsmpc_real h36[36], *HT = w + l->HT, *GT = w + l->GT;
    size_t i;
    int a, b;
    fsmpc_nmpc_terminal_cost(d, w + l->RG, w + l->X + 6 * N, NULL, h36);
    for (a = 0; a < 49; ++a) {
        HT[a] = (a / 7 < 6 && a % 7 < 6) ? h36[6 * (a / 7) + a % 7] : 0;
    }
    fsmpc_nmpc_terminal_hessian(d, w + l->LT, HT);
    for (a = 0; a < 7; ++a) {
        GT[a] = w[l->GF + 9 * N + (size_t)a];
    }
    for (i = 0; i < mt; ++i) {                          /* + J' diag(lam / t) J, the nonzeros of J only */
        const fsmpc_real t = w[l->TT + i], lam = w[l->LT + i], *J = w + l->JT + 7 * i;
        const fsmpc_real sig = lam / t, coef = sig * (w[l->GTV + i] + t) + mu / t;
        int nz[7], n = 0, p, q;
        for (a = 0; a < 7; ++a) {
            if (J[a] != 0) {                            /* polytope rows touch e1..e4 only */
                nz[n++] = a;
            }
        }
        for (p = 0; p < n; ++p) {
            const fsmpc_real sja = sig * J[nz[p]];
            GT[nz[p]] += J[nz[p]] * coef;
            for (q = 0; q <= p; ++q) {                  /* lower triangle (nz ascending), mirrored below */
                HT[7 * nz[p] + nz[q]] += sja * J[nz[q]];
            }
        }
    }
    for (a = 0; a < 7; ++a) {
        for (b = 0; b < a; ++b) {
            HT[7 * b + a] = HT[7 * a + b];
        }
    }
}

void fsmpc_nmpc_newton(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w, fsmpc_real mu)
{
    const size_t N = (size_t)l->N, m = (size_t)l->m;
    size_t k, i;
    int a, b;
    for (k = 0; k < N; ++k) {                          /* H holds the Lagrangian's Hessian (eval) */
        fsmpc_real *H = w + l->H + 81 * k, *G = w + l->G + 9 * k;
        for (a = 0; a < 9; ++a) {
            G[a] = w[l->GF + 9 * k + (size_t)a];
        }
        for (i = 0; i < m; ++i) {                      /* + J' diag(lam / t) J over (alpha, ub) */
            const fsmpc_real t = w[l->TS + m * k + i], lam = w[l->LS + m * k + i];
            const fsmpc_real sig = lam / t, coef = sig * (w[l->GS + m * k + i] + t) + mu / t;
            const fsmpc_real *au = d->U_A + 3 * i;
            const fsmpc_real row[4] = {w[l->GA + m * k + i], au[0], au[1], au[2]};
            for (a = 0; a < 4; ++a) {
                G[5 + a] += row[a] * coef;
                for (b = 0; b < 4; ++b) {
                    H[9 * (5 + a) + 5 + b] += sig * row[a] * row[b];
                }
            }
        }
    }
    newton_terminal(d, l, w, mu);
}

/* Delta t, Delta lam of one row with J d = jd; the fraction-to-boundary bounds *ap, *ad updated */
static void row_direction(fsmpc_real g, fsmpc_real t, fsmpc_real lam, fsmpc_real jd, fsmpc_real mu, fsmpc_real tau,
                          fsmpc_real *dt, fsmpc_real *dl, fsmpc_real *ap, fsmpc_real *ad)
{
    *dt = -(g + t) - jd;                                 /* linearised g + t = 0 */
    *dl = lam / t * (jd + g + t) - lam + mu / t;         /* linearised lam t = mu */
    if (*dt < 0) {
        *ap = nmpc_min(*ap, -tau * t / *dt);
    }
    if (*dl < 0) {
        *ad = nmpc_min(*ad, -tau * lam / *dl);
    }
}

void fsmpc_nmpc_slack_directions(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w,
                                 fsmpc_real mu, fsmpc_real tau, fsmpc_real *ap, fsmpc_real *ad)
{
    const size_t N = (size_t)l->N, m = (size_t)l->m, mt = (size_t)l->mt;
    const fsmpc_real *dxN = w + l->DX + 6 * N;
    size_t k, i;
    *ap = 1;
    *ad = 1;
    for (k = 0; k < N; ++k) {                            /* stage rows: (dg/dalpha, A_U) */
        const fsmpc_real *du = w + l->DU + 3 * k, da = w[l->DX + 6 * k + 5];
        for (i = 0; i < m; ++i) {
            const size_t r = m * k + i;
            const fsmpc_real *au = d->U_A + 3 * i;
            const fsmpc_real jd = w[l->GA + r] * da + au[0] * du[0] + au[1] * du[1] + au[2] * du[2];
            row_direction(w[l->GS + r], w[l->TS + r], w[l->LS + r], jd, mu, tau, w + l->DTS + r, w + l->DLS + r,
                          ap, ad);
        }
    }
    for (i = 0; i < mt; ++i) {                           /* terminal rows */
        const fsmpc_real *J = w + l->JT + 7 * i;
        const fsmpc_real jd = J[0] * dxN[0] + J[1] * dxN[1] + J[2] * dxN[2] + J[3] * dxN[3] + J[4] * dxN[4] +
                              J[5] * dxN[5] + J[6] * w[l->DS];
        row_direction(w[l->GTV + i], w[l->TT + i], w[l->LT + i], jd, mu, tau, w + l->DTT + i, w + l->DLT + i, ap, ad);
    }
}

fsmpc_real fsmpc_nmpc_dir_derivative(const fsmpc_nmpc_layout *l, const fsmpc_real *w, fsmpc_real mu)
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
