/**
 * @file fsmpc_nmpc_kkt.c
 * @brief Work-array layout and the Riccati recursion for the Newton system of the NMPC (READINGS N2).
 *
 * With the inequalities condensed (H <- H + J' diag(lam/t) J), the Newton step solves the equality
 * constrained QP  min sum_k 1/2 dz_k' H_k dz_k + G_k' dz_k + 1/2 dzN' HT dzN + GT' dzN
 * s.t. dx_{k+1} = A_k dx_k + B_k du_k - c_k, dx_0 = 0 (e_0 is the measurement). The backward
 * recursion is the block LDL' factorisation of the reduced Hessian: every Rbar_k must be positive
 * definite (Cholesky), otherwise the caller regularises. New multipliers of the dynamics:
 * y_k = -(P_{k+1} dx_{k+1} + p_{k+1}).
 */
#include "fsmpc_nmpc_kkt.h"

int fsmpc_nmpc_layout_of(const fsmpc_nmpc_data *d, fsmpc_nmpc_layout *l)
{
    size_t N, m, mt, o = 0;
    if (d->horizon < 1 || d->horizon > FSMPC_NMPC_MAX_HORIZON || d->u_rows < 1 ||
        d->u_rows > FSMPC_NMPC_MAX_ROWS || d->terminal_rows < 0 || d->terminal_rows > FSMPC_NMPC_MAX_ROWS) {
        return 0;
    }
    l->N = d->horizon;
    l->m = d->u_rows;
    l->mt = fsmpc_nmpc_terminal_rows(d);
    l->has_s = d->e5_abs != 0;
    N = (size_t)l->N;
    m = (size_t)l->m;
    mt = (size_t)l->mt;
#define FSMPC_NMPC_TAKE(field, n) do { l->field = o; o += (n); } while (0)
    FSMPC_NMPC_TAKE(X, 6 * (N + 1)); FSMPC_NMPC_TAKE(U, 3 * N); FSMPC_NMPC_TAKE(S, 1);
    FSMPC_NMPC_TAKE(Y, 6 * N); FSMPC_NMPC_TAKE(LS, m * N); FSMPC_NMPC_TAKE(TS, m * N);
    FSMPC_NMPC_TAKE(LT, mt); FSMPC_NMPC_TAKE(TT, mt);
    l->plan_end = o;
    FSMPC_NMPC_TAKE(FP, 3 * N); FSMPC_NMPC_TAKE(BK, l->plan_end);
    FSMPC_NMPC_TAKE(X2, 6 * (N + 1)); FSMPC_NMPC_TAKE(U2, 3 * N); FSMPC_NMPC_TAKE(S2, 1);
    FSMPC_NMPC_TAKE(TS2, m * N); FSMPC_NMPC_TAKE(TT2, mt);
    FSMPC_NMPC_TAKE(DX, 6 * (N + 1)); FSMPC_NMPC_TAKE(DU, 3 * N); FSMPC_NMPC_TAKE(DS, 1);
    FSMPC_NMPC_TAKE(YN, 6 * N); FSMPC_NMPC_TAKE(DLS, m * N); FSMPC_NMPC_TAKE(DTS, m * N);
    FSMPC_NMPC_TAKE(DLT, mt); FSMPC_NMPC_TAKE(DTT, mt);
    FSMPC_NMPC_TAKE(J, FSMPC_NMPC_NJ * N); FSMPC_NMPC_TAKE(H, 81 * N);
    FSMPC_NMPC_TAKE(G, 9 * N); FSMPC_NMPC_TAKE(HT, 49); FSMPC_NMPC_TAKE(GT, 7);
    FSMPC_NMPC_TAKE(GS, m * N); FSMPC_NMPC_TAKE(GA, m * N); FSMPC_NMPC_TAKE(GTV, mt);
    FSMPC_NMPC_TAKE(JT, 7 * mt); FSMPC_NMPC_TAKE(GF, 9 * N + 7); FSMPC_NMPC_TAKE(C, 6 * N);
    FSMPC_NMPC_TAKE(P, 36 * (N + 1)); FSMPC_NMPC_TAKE(p, 6 * (N + 1));
    FSMPC_NMPC_TAKE(K, 18 * N); FSMPC_NMPC_TAKE(kf, 3 * N);
    FSMPC_NMPC_TAKE(RG, d->value_path != NULL ? 2 * FSMPC_EMPC_PIECE_LEN(2) + 2 : 0);
#undef FSMPC_NMPC_TAKE
    l->total = o;
    return 1;
}

/* x = -R^-1 b for L L' = R */
static void chol3_neg_solve(const fsmpc_real L[9], const fsmpc_real b[3], fsmpc_real x[3])
{
    int i;
    fsmpc_rt_chol3_solve(L, b, x);
    for (i = 0; i < 3; ++i) {
        x[i] = -x[i];
    }
}

/* The Jacobian structure of (5.10) (fsmpc_nmpc_point_jacobian): A = I + the entries a[0..7] at
 * (0,2) (1,3) (2,4) (2,5) (3,4) (3,5) (4,5) (5,4); B = 0 but rows 2..4, b (3x3). */

/* y = A' v for v, y with strides sv, sy (a row of P A is A' applied to a row of P) */
static void at_v(const fsmpc_real *a, const fsmpc_real *v, size_t sv, fsmpc_real *y, size_t sy)
{
    y[0] = v[0];
    y[sy] = v[sv];
    y[2 * sy] = v[2 * sv] + a[0] * v[0];
    y[3 * sy] = v[3 * sv] + a[1] * v[sv];
    y[4 * sy] = v[4 * sv] + a[2] * v[2 * sv] + a[4] * v[3 * sv] + a[7] * v[5 * sv];
    y[5 * sy] = v[5 * sv] + a[3] * v[2 * sv] + a[5] * v[3 * sv] + a[6] * v[4 * sv];
}

/* y = A v - c (the forward pass) */
static void a_v(const fsmpc_real *a, const fsmpc_real v[6], fsmpc_real y[6])
{
    y[0] = v[0] + a[0] * v[2];
    y[1] = v[1] + a[1] * v[3];
    y[2] = v[2] + a[2] * v[4] + a[3] * v[5];
    y[3] = v[3] + a[4] * v[4] + a[5] * v[5];
    y[4] = v[4] + a[6] * v[5];
    y[5] = v[5] + a[7] * v[4];
}

void fsmpc_nmpc_jac_tmul(const fsmpc_real *J, const fsmpc_real y[6], fsmpc_real rx[6], fsmpc_real ru[3])
{
    const fsmpc_real *b = J + 8;
    int i;
    at_v(J, y, 1, rx, 1);
    for (i = 0; i < 3; ++i) {
        ru[i] = b[i] * y[2] + b[3 + i] * y[3] + b[6 + i] * y[4];
    }
}

/* terminal stage: eliminate s (if present) from (HT, GT) into P_N, p_N */
static int riccati_terminal(const fsmpc_nmpc_layout *l, fsmpc_real *w, fsmpc_real reg, int has_s)
{
    const fsmpc_real *HT = w + l->HT, *GT = w + l->GT;
    fsmpc_real *P = w + l->P + 36 * (size_t)l->N, *p = w + l->p + 6 * (size_t)l->N;
    fsmpc_real hss = HT[48] + reg;
    int i, j;
    if (has_s && (!(hss > 0) || !isfinite(hss))) {
        return 0;
    }
    for (i = 0; i < 6; ++i) {
        for (j = 0; j < 6; ++j) {
            P[6 * i + j] = HT[7 * i + j] + (i == j ? reg : 0);
            if (has_s) {
                P[6 * i + j] -= HT[7 * i + 6] * HT[42 + j] / hss;
            }
        }
        p[i] = GT[i] - (has_s ? HT[7 * i + 6] * GT[6] / hss : 0);
    }
    return 1;
}

/* one backward step at stage k: K_k, kf_k, and (k > 0) P_k, p_k, with the structure of A_k, B_k */
static int riccati_stage(const fsmpc_nmpc_layout *l, fsmpc_real *w, fsmpc_real reg, size_t k)
{
    const fsmpc_real *a = w + l->J + FSMPC_NMPC_NJ * k, *b = a + 8, *H = w + l->H + 81 * k;
    const fsmpc_real *G = w + l->G + 9 * k, *c = w + l->C + 6 * k;
    const fsmpc_real *Pn = w + l->P + 36 * (k + 1), *pn = w + l->p + 6 * (k + 1);
    fsmpc_real *K = w + l->K + 18 * k, *kf = w + l->kf + 3 * k;
    fsmpc_real PA[36], PB[18], R[9], L[9], S[18], pb[6], r[3], col[3], out[3];
    int i, j, q;
    for (i = 0; i < 6; ++i) {
        pb[i] = pn[i];
        for (j = 0; j < 6; ++j) {
            pb[i] -= Pn[6 * i + j] * c[j];
        }
        at_v(a, Pn + 6 * i, 1, PA + 6 * i, 1);          /* row i of P A = A' (row i of P) */
        for (j = 0; j < 3; ++j) {                       /* P B = P[:, 2:5] b */
            PB[3 * i + j] = Pn[6 * i + 2] * b[j] + Pn[6 * i + 3] * b[3 + j] + Pn[6 * i + 4] * b[6 + j];
        }
    }
    for (i = 0; i < 3; ++i) {                           /* B' x = b' x[2:5] */
        r[i] = G[6 + i] + (b[i] * pb[2] + b[3 + i] * pb[3] + b[6 + i] * pb[4]);
        for (j = 0; j < 6; ++j) {
            S[6 * i + j] = H[9 * (6 + i) + j] +
                           (b[i] * PA[12 + j] + b[3 + i] * PA[18 + j] + b[6 + i] * PA[24 + j]);
        }
        for (j = 0; j < 3; ++j) {
            R[3 * i + j] = H[9 * (6 + i) + 6 + j] + (i == j ? reg : 0) +
                           (b[i] * PB[6 + j] + b[3 + i] * PB[9 + j] + b[6 + i] * PB[12 + j]);
        }
    }
    if (!fsmpc_rt_chol3(R, 0, L)) {
        return 0;
    }
    chol3_neg_solve(L, r, kf);
    for (j = 0; j < 6; ++j) {                           /* K = -R^-1 S, column by column */
        for (i = 0; i < 3; ++i) {
            col[i] = S[6 * i + j];
        }
        chol3_neg_solve(L, col, out);
        for (i = 0; i < 3; ++i) {
            K[6 * i + j] = out[i];
        }
    }
    if (k > 0) {
        fsmpc_real *P = w + l->P + 36 * k, *p = w + l->p + 6 * k, Apb[6], APA[36];
        at_v(a, pb, 1, Apb, 1);
        for (j = 0; j < 6; ++j) {                       /* A' (P A), column by column */
            at_v(a, PA + j, 6, APA + j, 6);
        }
        for (i = 0; i < 6; ++i) {
            p[i] = G[i] + Apb[i];
            for (q = 0; q < 3; ++q) {
                p[i] += S[6 * q + i] * kf[q];
            }
            for (j = 0; j <= i; ++j) {                  /* P symmetric: the lower half, mirrored */
                fsmpc_real v = H[9 * i + j] + (i == j ? reg : 0) + APA[6 * i + j];
                for (q = 0; q < 3; ++q) {
                    v += S[6 * q + i] * K[6 * q + j];
                }
                P[6 * i + j] = v;
                P[6 * j + i] = v;
            }
        }
    }
    return 1;
}

int fsmpc_nmpc_riccati(const fsmpc_nmpc_layout *l, fsmpc_real *w, fsmpc_real reg)
{
    const size_t N = (size_t)l->N;
    const int has_s = l->has_s;
    size_t k;
    int i, q;
    if (!riccati_terminal(l, w, reg, has_s)) {
        return 0;
    }
    for (k = N; k-- > 0;) {
        if (!riccati_stage(l, w, reg, k)) {
            return 0;
        }
    }
    for (i = 0; i < 6; ++i) {
        w[l->DX + (size_t)i] = 0;                       /* e_0 is the measurement */
    }
    for (k = 0; k < N; ++k) {
        const fsmpc_real *a = w + l->J + FSMPC_NMPC_NJ * k, *b = a + 8, *c = w + l->C + 6 * k;
        const fsmpc_real *K = w + l->K + 18 * k, *kf = w + l->kf + 3 * k;
        const fsmpc_real *Pn = w + l->P + 36 * (k + 1), *pn = w + l->p + 6 * (k + 1);
        const fsmpc_real *dx = w + l->DX + 6 * k;
        fsmpc_real *du = w + l->DU + 3 * k, *dxn = w + l->DX + 6 * (k + 1), *y = w + l->YN + 6 * k;
        for (i = 0; i < 3; ++i) {
            du[i] = kf[i];
            for (q = 0; q < 6; ++q) {
                du[i] += K[6 * i + q] * dx[q];
            }
        }
        a_v(a, dx, dxn);
        for (i = 0; i < 6; ++i) {
            dxn[i] -= c[i];
        }
        for (i = 0; i < 3; ++i) {
            dxn[2 + i] += b[3 * i] * du[0] + b[3 * i + 1] * du[1] + b[3 * i + 2] * du[2];
        }
        for (i = 0; i < 6; ++i) {
            y[i] = -pn[i];
            for (q = 0; q < 6; ++q) {
                y[i] -= Pn[6 * i + q] * dxn[q];
            }
        }
    }
    w[l->DS] = 0;
    if (has_s) {
        const fsmpc_real *HT = w + l->HT, *dxN = w + l->DX + 6 * N;
        fsmpc_real v = w[l->GT + 6];
        for (q = 0; q < 6; ++q) {
            v += HT[42 + q] * dxN[q];
        }
        w[l->DS] = -v / (HT[48] + reg);
    }
    return 1;
}
