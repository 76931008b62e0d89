/*
 * fsmpc_empc_path.c: the closed-loop cost of the explicit MPC law (issues 11, 14), kappa2's terminal
 * cost where no quadratic certifies (5.58):
 *     J(x) = sum_{k < T(x)} (x_k'Q x_k + u_k'R u_k) + x_T'P x_T,  x_{k+1} = A x_k + B u_k,
 * u_k the law table's u0 at x_k (fsmpc_rt_empc_locate), T(x) the first k with x_k in X_f. Along the
 * path's law sequence x_k = M_k x + m_k, so J there is the quadratic piece x'Hx + f'x + c that the
 * NMPC freezes during a solve. The loop is bounded by the certified T_max (<= FSMPC_EMPC_PATH_LIMIT);
 * a longer path means corrupted data (FSMPC_CORRUPT_TABLE). Python reference:
 * design/empc/closed_loop.py.
 *
 * Part of the hand-written fsmpc runtime (templates/runtime/ of the toolchain), copied verbatim
 * into every generated case package; do not edit a copy. C99, no allocation, no mutable state.
 */
#include "fsmpc_rt_util.h"

/* 1 - BOUNDARY_SHRINK of design/empc/closed_loop.py: a state outside the feasible set by at most
 * 1e-7 relative takes the law of this multiple of it (inside; the law is continuous) */
#define FSMPC_EMPC_BOUNDARY_SHRINK ((fsmpc_real)(1.0 - 1e-7))

static int fsmpc_rt_empc_path_ok(const fsmpc_empc_path *p)
{
    return p->table != NULL && (uint32_t)(p->table->nx - 1) < (uint32_t)FSMPC_EMPC_MAX_NX &&
           (uint32_t)(p->table->nu - 1) < (uint32_t)FSMPC_EMPC_MAX_NU && p->T_max >= 1 &&
           p->T_max <= FSMPC_EMPC_PATH_LIMIT && p->A != NULL && p->B != NULL && p->Q != NULL && p->R != NULL &&
           p->P != NULL && p->xf_rows >= 1 && p->xf_A != NULL && p->xf_b != NULL;
}

static int fsmpc_rt_empc_in_xf(const fsmpc_empc_path *p, int32_t nx, const fsmpc_real *x)
{
    int32_t r, j;
    for (r = 0; r < p->xf_rows; ++r) {
        fsmpc_real s = (fsmpc_real)0;
        for (j = 0; j < nx; ++j) {
            s += p->xf_A[r * nx + j] * x[j];
        }
        if (!(s <= p->xf_b[r])) {
            return 0;
        }
    }
    return 1;
}

/* v'W v + 2 a'W b accumulated as H += G'W G, f += 2 G'W g, c += g'W g for y = G x + g
 * (G: k x nx, g: k, W: k x k); H full nx x nx */
static void fsmpc_rt_empc_add_form(int32_t nx, int32_t k, const fsmpc_real *W, const fsmpc_real *G,
                                   const fsmpc_real *g, fsmpc_real *H, fsmpc_real *f, fsmpc_real *c)
{
    fsmpc_real WG[FSMPC_EMPC_MAX_NX * FSMPC_EMPC_MAX_NX], Wg[FSMPC_EMPC_MAX_NX];
    int32_t a, b, i;
    for (a = 0; a < k; ++a) {
        Wg[a] = (fsmpc_real)0;
        for (b = 0; b < k; ++b) {
            Wg[a] += W[a * k + b] * g[b];
        }
        for (i = 0; i < nx; ++i) {
            WG[a * nx + i] = (fsmpc_real)0;
            for (b = 0; b < k; ++b) {
                WG[a * nx + i] += W[a * k + b] * G[b * nx + i];
            }
        }
    }
    for (a = 0; a < k; ++a) {
        for (i = 0; i < nx; ++i) {
            for (b = 0; b < nx; ++b) {
                H[i * nx + b] += G[a * nx + i] * WG[a * nx + b];
            }
            f[i] += (fsmpc_real)2 * G[a * nx + i] * Wg[a];
        }
        *c += g[a] * Wg[a];
    }
}

/* x'Wx for W nx x nx */
static fsmpc_real fsmpc_rt_empc_form(int32_t n, const fsmpc_real *W, const fsmpc_real *x)
{
    fsmpc_real v = (fsmpc_real)0;
    int32_t i, j;
    for (i = 0; i < n; ++i) {
        for (j = 0; j < n; ++j) {
            v += x[i] * W[i * n + j] * x[j];
        }
    }
    return v;
}

/* one step of the path: u = F x + g of law r, J += l(x, u), piece += l along (M, m), x, M, m stepped */
static void fsmpc_rt_empc_path_step(const fsmpc_empc_path *p, int32_t r, fsmpc_real *x, fsmpc_real *M,
                                    fsmpc_real *m, fsmpc_real *H, fsmpc_real *f, fsmpc_real *c, fsmpc_real *J)
{
    const fsmpc_empc *t = p->table;
    const int32_t nx = t->nx, nu = t->nu;
    fsmpc_real u[FSMPC_EMPC_MAX_NU], Gu[FSMPC_EMPC_MAX_NU * FSMPC_EMPC_MAX_NX], gu[FSMPC_EMPC_MAX_NU];
    fsmpc_real y[FSMPC_EMPC_MAX_NX], Mn[FSMPC_EMPC_MAX_NX * FSMPC_EMPC_MAX_NX], mn[FSMPC_EMPC_MAX_NX];
    int32_t i, j, k;
    for (i = 0; i < nu; ++i) {
        const fsmpc_real *F = &t->law_F[(r * nu + i) * nx];
        u[i] = t->scale * t->law_g[r * nu + i];          /* u = F x + a g (READINGS S13.1) */
        gu[i] = t->scale * t->law_g[r * nu + i];
        for (j = 0; j < nx; ++j) {
            u[i] += F[j] * x[j];
            gu[i] += F[j] * m[j];
            Gu[i * nx + j] = (fsmpc_real)0;
            for (k = 0; k < nx; ++k) {
                Gu[i * nx + j] += F[k] * M[k * nx + j];
            }
        }
    }
    *J += fsmpc_rt_empc_form(nx, p->Q, x) + fsmpc_rt_empc_form(nu, p->R, u);
    if (H != NULL) {
        fsmpc_rt_empc_add_form(nx, nx, p->Q, M, m, H, f, c);
        fsmpc_rt_empc_add_form(nx, nu, p->R, Gu, gu, H, f, c);
    }
    for (i = 0; i < nx; ++i) {                 /* x+ = A x + B u, M+ = A M + B Gu, m+ = A m + B gu */
        y[i] = (fsmpc_real)0;
        mn[i] = (fsmpc_real)0;
        for (j = 0; j < nx; ++j) {
            y[i] += p->A[i * nx + j] * x[j];
            mn[i] += p->A[i * nx + j] * m[j];
            Mn[i * nx + j] = (fsmpc_real)0;
            for (k = 0; k < nx; ++k) {
                Mn[i * nx + j] += p->A[i * nx + k] * M[k * nx + j];
            }
            for (k = 0; k < nu; ++k) {
                Mn[i * nx + j] += p->B[i * nu + k] * Gu[k * nx + j];
            }
        }
        for (k = 0; k < nu; ++k) {
            y[i] += p->B[i * nu + k] * u[k];
            mn[i] += p->B[i * nu + k] * gu[k];
        }
    }
    fsmpc_rt_copy(x, y, nx);
    fsmpc_rt_copy(m, mn, nx);
    fsmpc_rt_copy(M, Mn, nx * nx);
}

fsmpc_status fsmpc_rt_empc_path_cost(const fsmpc_empc_path *p, const fsmpc_real *x0, fsmpc_real *cost,
                                     fsmpc_real *piece, int32_t *steps)
{
    fsmpc_real x[FSMPC_EMPC_MAX_NX], M[FSMPC_EMPC_MAX_NX * FSMPC_EMPC_MAX_NX], m[FSMPC_EMPC_MAX_NX];
    fsmpc_real H[FSMPC_EMPC_MAX_NX * FSMPC_EMPC_MAX_NX], f[FSMPC_EMPC_MAX_NX], c = (fsmpc_real)0, J = (fsmpc_real)0;
    fsmpc_real *Hp = (piece != NULL) ? H : NULL;
    int32_t nx, k, i, j, n = 0, done = 0;
    if (p == NULL || x0 == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    if (!fsmpc_rt_empc_path_ok(p)) {
        return FSMPC_CORRUPT_TABLE;
    }
    nx = p->table->nx;
    if (!fsmpc_rt_finite(x0, nx)) {
        return FSMPC_NONFINITE_INPUT;
    }
    for (i = 0; i < nx; ++i) {
        x[i] = x0[i];
        m[i] = (fsmpc_real)0;
        f[i] = (fsmpc_real)0;
        for (j = 0; j < nx; ++j) {
            M[i * nx + j] = (fsmpc_real)(i == j);
            H[i * nx + j] = (fsmpc_real)0;
        }
    }
    for (k = 0; k <= p->T_max && !done; ++k) { /* bounded by the certified T_max */
        int32_t r;
        fsmpc_status st;
        done = fsmpc_rt_empc_in_xf(p, nx, x);
        if (done) {
            break;
        }
        if (k == p->T_max) {
            return FSMPC_CORRUPT_TABLE;        /* longer than certified: the data are not the design's */
        }
        st = fsmpc_rt_empc_locate(p->table, x, &r);
        if (st == FSMPC_OK && r < 0) {         /* on the boundary up to eps / a solver tolerance: */
            fsmpc_real xs[FSMPC_EMPC_MAX_NX];   /* the law just inside (closed_loop.py BOUNDARY_SHRINK) */
            for (i = 0; i < nx; ++i) {
                xs[i] = FSMPC_EMPC_BOUNDARY_SHRINK * x[i];
            }
            st = fsmpc_rt_empc_locate(p->table, xs, &r);
        }
        if (st != FSMPC_OK) {
            return st;
        }
        if (r < 0) {
            return FSMPC_OUTSIDE_PARTITION;
        }
        fsmpc_rt_empc_path_step(p, r, x, M, m, Hp, f, &c, &J);
        ++n;
    }
    J += fsmpc_rt_empc_form(nx, p->P, x);      /* x_T'P x_T, x_T = M x0 + m */
    if (!isfinite(J)) {
        return FSMPC_NONFINITE_INPUT;
    }
    if (piece != NULL) {
        fsmpc_rt_empc_add_form(nx, nx, p->P, M, m, H, f, &c);
        k = 0;
        for (i = 0; i < nx; ++i) {             /* H symmetrised, upper triangle row by row */
            for (j = i; j < nx; ++j) {
                piece[k++] = (fsmpc_real)0.5 * (H[i * nx + j] + H[j * nx + i]);
            }
        }
        for (i = 0; i < nx; ++i) {
            piece[k++] = f[i];
        }
        piece[k] = c;
    }
    if (cost != NULL) {
        *cost = J;
    }
    if (steps != NULL) {
        *steps = n;
    }
    return FSMPC_OK;
}

fsmpc_status fsmpc_rt_empc_piece_value(int32_t nx, const fsmpc_real *piece, const fsmpc_real *x, fsmpc_real *value,
                                       fsmpc_real *grad, fsmpc_real *hess)
{
    fsmpc_real v, hx[FSMPC_EMPC_MAX_NX], hm[FSMPC_EMPC_MAX_NX * FSMPC_EMPC_MAX_NX];
    const fsmpc_real *f;
    int32_t i, j, k = 0;
    if (piece == NULL || x == NULL || value == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    if ((uint32_t)(nx - 1) >= (uint32_t)FSMPC_EMPC_MAX_NX) {
        return FSMPC_CORRUPT_TABLE;
    }
    if (!fsmpc_rt_finite(x, nx) || !fsmpc_rt_finite(piece, FSMPC_EMPC_PIECE_LEN(nx))) {
        return FSMPC_NONFINITE_INPUT;
    }
    for (i = 0; i < nx; ++i) {                 /* symmetric H from its upper triangle (row by row) */
        for (j = i; j < nx; ++j) {
            hm[i * nx + j] = piece[k];
            hm[j * nx + i] = piece[k];
            ++k;
        }
    }
    f = piece + k;
    v = piece[k + nx];
    for (i = 0; i < nx; ++i) {
        hx[i] = (fsmpc_real)0;
        for (j = 0; j < nx; ++j) {
            hx[i] += hm[i * nx + j] * x[j];
        }
        v += (hx[i] + f[i]) * x[i];
    }
    if (!isfinite(v) || !fsmpc_rt_finite(hx, nx)) {
        return FSMPC_NONFINITE_INPUT;
    }
    for (i = 0; i < nx; ++i) {                 /* dV/dx = 2 H x + f, d2V/dx2 = 2 H */
        if (grad != NULL) {
            grad[i] = (fsmpc_real)2 * hx[i] + f[i];
        }
        for (j = 0; j < nx && hess != NULL; ++j) {
            hess[i * nx + j] = (fsmpc_real)2 * hm[i * nx + j];
        }
    }
    *value = v;
    return FSMPC_OK;
}
