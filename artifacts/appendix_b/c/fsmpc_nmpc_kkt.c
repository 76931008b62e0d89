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
    FSMPC_NMPC_TAKE(A, 36 * N); FSMPC_NMPC_TAKE(B, 18 * N); FSMPC_NMPC_TAKE(H, 81 * N);
    FSMPC_NMPC_TAKE(G, 9 * N); FSMPC_NMPC_TAKE(HT, 49); FSMPC_NMPC_TAKE(GT, 7);
    FSMPC_NMPC_TAKE(GS, m * N); FSMPC_NMPC_TAKE(GA, m * N); FSMPC_NMPC_TAKE(GTV, mt);
    FSMPC_NMPC_TAKE(JT, 7 * mt); FSMPC_NMPC_TAKE(GF, 9 * N + 7); FSMPC_NMPC_TAKE(C, 6 * N);
    FSMPC_NMPC_TAKE(P, 36 * (N + 1)); FSMPC_NMPC_TAKE(p, 6 * (N + 1));
    FSMPC_NMPC_TAKE(K, 18 * N); FSMPC_NMPC_TAKE(kf, 3 * N);
    FSMPC_NMPC_TAKE(RG, d->value_empc != NULL ? 2 : 0);
#undef FSMPC_NMPC_TAKE
    l->total = o;
    return 1;
}

/* 3x3 Cholesky L L' = R (lower, row-major); 0 if a pivot is not positive and finite */
static int chol3(const fsmpc_real R[9], fsmpc_real L[9])
{
    int i, j, k;
    for (i = 0; i < 9; ++i) {
        L[i] = 0;
    }
    for (j = 0; j < 3; ++j) {
        fsmpc_real v = R[3 * j + j];
        for (k = 0; k < j; ++k) {
            v -= L[3 * j + k] * L[3 * j + k];
        }
        if (!(v > 0) || !isfinite(v)) {
            return 0;
        }
        L[3 * j + j] = FSMPC_NMPC_SQRT(v);
        for (i = j + 1; i < 3; ++i) {
            fsmpc_real t = R[3 * i + j];
            for (k = 0; k < j; ++k) {
                t -= L[3 * i + k] * L[3 * j + k];
            }
            L[3 * i + j] = t / L[3 * j + j];
        }
    }
    return 1;
}

/* x = -R^-1 b for L L' = R (b and x of length 3) */
static void chol3_neg_solve(const fsmpc_real L[9], const fsmpc_real b[3], fsmpc_real x[3])
{
    fsmpc_real t[3];
    int i, k;
    for (i = 0; i < 3; ++i) {
        t[i] = b[i];
        for (k = 0; k < i; ++k) {
            t[i] -= L[3 * i + k] * t[k];
        }
        t[i] /= L[3 * i + i];
    }
    for (i = 2; i >= 0; --i) {
        x[i] = t[i];
        for (k = i + 1; k < 3; ++k) {
            x[i] -= L[3 * k + i] * x[k];
        }
        x[i] /= L[3 * i + i];
    }
    for (i = 0; i < 3; ++i) {
        x[i] = -x[i];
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

/* one backward step at stage k: K_k, kf_k, and (k > 0) P_k, p_k */
static int riccati_stage(const fsmpc_nmpc_layout *l, fsmpc_real *w, fsmpc_real reg, size_t k)
{
    const fsmpc_real *A = w + l->A + 36 * k, *B = w + l->B + 18 * k, *H = w + l->H + 81 * k;
    const fsmpc_real *G = w + l->G + 9 * k, *c = w + l->C + 6 * k;
    const fsmpc_real *Pn = w + l->P + 36 * (k + 1), *pn = w + l->p + 6 * (k + 1);
    fsmpc_real *K = w + l->K + 18 * k, *kf = w + l->kf + 3 * k;
    fsmpc_real PA[36], PB[18], R[9], L[9], S[18], pb[6], r[3], col[3], out[3];
    int i, j, q;
    for (i = 0; i < 6; ++i) {
        pb[i] = pn[i];
        for (j = 0; j < 6; ++j) {
            fsmpc_real a = 0, b = 0;
            for (q = 0; q < 6; ++q) {
                a += Pn[6 * i + q] * A[6 * q + j];
            }
            PA[6 * i + j] = a;
            pb[i] -= Pn[6 * i + j] * c[j];
            if (j < 3) {
                for (q = 0; q < 6; ++q) {
                    b += Pn[6 * i + q] * B[3 * q + j];
                }
                PB[3 * i + j] = b;
            }
        }
    }
    for (i = 0; i < 3; ++i) {
        r[i] = G[6 + i];
        for (q = 0; q < 6; ++q) {
            r[i] += B[3 * q + i] * pb[q];
        }
        for (j = 0; j < 6; ++j) {
            fsmpc_real v = H[9 * (6 + i) + j];
            for (q = 0; q < 6; ++q) {
                v += B[3 * q + i] * PA[6 * q + j];
            }
            S[6 * i + j] = v;
            if (j < 3) {
                v = H[9 * (6 + i) + 6 + j] + (i == j ? reg : 0);
                for (q = 0; q < 6; ++q) {
                    v += B[3 * q + i] * PB[3 * q + j];
                }
                R[3 * i + j] = v;
            }
        }
    }
    if (!chol3(R, L)) {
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
        fsmpc_real *P = w + l->P + 36 * k, *p = w + l->p + 6 * k;
        for (i = 0; i < 6; ++i) {
            p[i] = G[i];
            for (q = 0; q < 6; ++q) {
                p[i] += A[6 * q + i] * pb[q];
            }
            for (q = 0; q < 3; ++q) {
                p[i] += S[6 * q + i] * kf[q];
            }
            for (j = 0; j < 6; ++j) {
                fsmpc_real v = H[9 * i + j] + (i == j ? reg : 0);
                for (q = 0; q < 6; ++q) {
                    v += A[6 * q + i] * PA[6 * q + j];
                }
                for (q = 0; q < 3; ++q) {
                    v += S[6 * q + i] * K[6 * q + j];
                }
                P[6 * i + j] = v;
            }
        }
        for (i = 0; i < 6; ++i) {                       /* keep P symmetric */
            for (j = 0; j < i; ++j) {
                fsmpc_real v = (P[6 * i + j] + P[6 * j + i]) / 2;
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
        const fsmpc_real *A = w + l->A + 36 * k, *B = w + l->B + 18 * k, *c = w + l->C + 6 * k;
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
        for (i = 0; i < 6; ++i) {
            dxn[i] = -c[i];
            for (q = 0; q < 6; ++q) {
                dxn[i] += A[6 * i + q] * dx[q];
            }
            for (q = 0; q < 3; ++q) {
                dxn[i] += B[3 * i + q] * du[q];
            }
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
