/**
 * @file fsmpc_nmpc_model.c
 * @brief Model, constraints and costs of the NMPC (5.12) with exact first and second derivatives
 *        (hand-derived, READINGS N3; checked against casadi in tests/test_nmpc_c.py).
 *
 * Euler model (5.10), e = (e1..e5, alpha):
 *   e+ = e + delta (e3, e4, sin(a) f(e5) - chi1'' + w1, -cos(a) f(e5) - chi2'' + w2, w3, omega0 + e5)
 * with w = R(a) M F (4.18), F = ub + R(a)^T u_tilde, u_tilde = m (chi1'', chi2'', 0) (5.11) and
 * f(e5) = (2 omega0 + e5) e5 r (4.22).
 */
#include "fsmpc_nmpc_model.h"

/* R(a) of (4.16) and its first two derivatives, 3x3 row-major */
static void nmpc_rot(fsmpc_real a, fsmpc_real R[9], fsmpc_real R1[9], fsmpc_real R2[9])
{
    const fsmpc_real c = FSMPC_COS(a), s = FSMPC_SIN(a);
    int i;
    for (i = 0; i < 9; ++i) {
        R[i] = 0; R1[i] = 0; R2[i] = 0;
    }
    R[0] = c;  R[1] = -s; R[3] = s;  R[4] = c; R[8] = 1;
    R1[0] = -s; R1[1] = -c; R1[3] = c; R1[4] = -s;
    R2[0] = -c; R2[1] = s; R2[3] = -s; R2[4] = -c;
}

/* y = A x (3x3) and y = A^T x */
static void mv3(const fsmpc_real A[9], const fsmpc_real x[3], fsmpc_real y[3])
{
    int i;
    for (i = 0; i < 3; ++i) {
        y[i] = A[3 * i] * x[0] + A[3 * i + 1] * x[1] + A[3 * i + 2] * x[2];
    }
}

static void mtv3(const fsmpc_real A[9], const fsmpc_real x[3], fsmpc_real y[3])
{
    int i;
    for (i = 0; i < 3; ++i) {
        y[i] = A[i] * x[0] + A[3 + i] * x[1] + A[6 + i] * x[2];
    }
}

/* C = A B (3x3) */
static void mm3(const fsmpc_real A[9], const fsmpc_real B[9], fsmpc_real C[9])
{
    int i, j;
    for (i = 0; i < 3; ++i) {
        for (j = 0; j < 3; ++j) {
            C[3 * i + j] = A[3 * i] * B[j] + A[3 * i + 1] * B[3 + j] + A[3 * i + 2] * B[6 + j];
        }
    }
}

/* Everything the model needs at one (alpha, ub, acc): w = R M F and its alpha derivatives. */
typedef struct {
    fsmpc_real R[9], R1[9], R2[9], RM[9], R1M[9];
    fsmpc_real F[3], w[3], w_a[3], w_aa[3];
    fsmpc_real ut[3], Rt_ut1[3];      /* u_tilde; dF/dalpha = R1^T u_tilde */
} nmpc_point;

static void nmpc_point_eval(const fsmpc_nmpc_data *d, fsmpc_real a, const fsmpc_real ub[3],
                            const fsmpc_real acc[2], nmpc_point *p)
{
    fsmpc_real t[3], MF[3], MF1[3], MF2[3], F2[3];
    int i;
    nmpc_rot(a, p->R, p->R1, p->R2);
    p->ut[0] = d->mass * acc[0];
    p->ut[1] = d->mass * acc[1];
    p->ut[2] = 0;
    mtv3(p->R, p->ut, t);                               /* R^T u_tilde (5.11) */
    mtv3(p->R1, p->ut, p->Rt_ut1);                      /* dF/dalpha */
    mtv3(p->R2, p->ut, F2);                             /* d2F/dalpha2 */
    for (i = 0; i < 3; ++i) {
        p->F[i] = ub[i] + t[i];
    }
    mm3(p->R, d->M, p->RM);
    mm3(p->R1, d->M, p->R1M);
    mv3(p->RM, p->F, p->w);                             /* w = R M F (4.18) */
    mv3(d->M, p->F, MF);
    mv3(d->M, p->Rt_ut1, MF1);
    mv3(d->M, F2, MF2);
    mv3(p->R1, MF, t);
    mv3(p->R, MF1, p->w_a);
    for (i = 0; i < 3; ++i) {
        p->w_a[i] += t[i];                              /* R1 M F + R M F_a */
    }
    mv3(p->R2, MF, p->w_aa);
    mv3(p->R1, MF1, t);
    for (i = 0; i < 3; ++i) {
        p->w_aa[i] += 2 * t[i];
    }
    mv3(p->R, MF2, t);
    for (i = 0; i < 3; ++i) {
        p->w_aa[i] += t[i];                             /* R2 M F + 2 R1 M F_a + R M F_aa */
    }
}

void fsmpc_nmpc_model_input(const fsmpc_nmpc_data *d, fsmpc_real alpha, const fsmpc_real ub[3],
                            const fsmpc_real acc[2], fsmpc_real F[3])
{
    nmpc_point p;
    nmpc_point_eval(d, alpha, ub, acc, &p);
    F[0] = p.F[0]; F[1] = p.F[1]; F[2] = p.F[2];
}

void fsmpc_nmpc_model_step(const fsmpc_nmpc_data *d, const fsmpc_real x[6], const fsmpc_real ub[3],
                           const fsmpc_real acc[2], fsmpc_real xn[6], fsmpc_real *A, fsmpc_real *B)
{
    const fsmpc_real dt = d->delta, r = d->radius, w0 = d->omega0, e5 = x[4], a = x[5];
    const fsmpc_real f = (2 * w0 + e5) * e5 * r, f1 = (2 * w0 + 2 * e5) * r;     /* (4.22) */
    const fsmpc_real c = FSMPC_COS(a), s = FSMPC_SIN(a);
    nmpc_point p;
    int i, j;
    nmpc_point_eval(d, a, ub, acc, &p);
    xn[0] = x[0] + dt * x[2];
    xn[1] = x[1] + dt * x[3];
    xn[2] = x[2] + dt * (s * f - acc[0] + p.w[0]);
    xn[3] = x[3] + dt * (-c * f - acc[1] + p.w[1]);
    xn[4] = x[4] + dt * p.w[2];
    xn[5] = x[5] + dt * (w0 + e5);
    if (A != NULL) {
        for (i = 0; i < 36; ++i) {
            A[i] = (i % 7 == 0) ? (fsmpc_real)1 : (fsmpc_real)0;
        }
        A[0 * 6 + 2] = dt;
        A[1 * 6 + 3] = dt;
        A[2 * 6 + 4] = dt * s * f1;
        A[2 * 6 + 5] = dt * (c * f + p.w_a[0]);
        A[3 * 6 + 4] = -dt * c * f1;
        A[3 * 6 + 5] = dt * (s * f + p.w_a[1]);
        A[4 * 6 + 5] = dt * p.w_a[2];
        A[5 * 6 + 4] = dt;
    }
    if (B != NULL) {
        for (i = 0; i < 18; ++i) {
            B[i] = 0;
        }
        for (i = 0; i < 3; ++i) {
            for (j = 0; j < 3; ++j) {
                B[(2 + i) * 3 + j] = dt * p.RM[3 * i + j];
            }
        }
    }
}

void fsmpc_nmpc_stage_constraints(const fsmpc_nmpc_data *d, const fsmpc_real z[9], const fsmpc_real acc[2],
                                  fsmpc_real *g, fsmpc_real *g_alpha)
{
    nmpc_point p;
    int i;
    nmpc_point_eval(d, z[5], z + 6, acc, &p);
    for (i = 0; i < d->u_rows; ++i) {
        const fsmpc_real *a = d->U_A + 3 * i;
        g[i] = a[0] * p.F[0] + a[1] * p.F[1] + a[2] * p.F[2] - d->U_b[i];
        if (g_alpha != NULL) {
            g_alpha[i] = a[0] * p.Rt_ut1[0] + a[1] * p.Rt_ut1[1] + a[2] * p.Rt_ut1[2];
        }
    }
}

/* v' Q v over n entries (Q row-major n x n) and, unless NULL, grad = 2 Q v (Q symmetric) */
static fsmpc_real quad(const fsmpc_real *Q, const fsmpc_real *v, int n, fsmpc_real *grad)
{
    fsmpc_real sum = 0;
    int i, j;
    for (i = 0; i < n; ++i) {
        fsmpc_real qi = 0;
        for (j = 0; j < n; ++j) {
            qi += Q[n * i + j] * v[j];
        }
        sum += v[i] * qi;
        if (grad != NULL) {
            grad[i] = 2 * qi;
        }
    }
    return sum;
}

fsmpc_real fsmpc_nmpc_stage_cost(const fsmpc_nmpc_data *d, const fsmpc_real z[9], fsmpc_real *grad)
{
    fsmpc_real v = quad(d->Q_e, z, 5, grad) + quad(d->Q_u, z + 6, 3, grad == NULL ? NULL : grad + 6);
    if (grad != NULL) {
        grad[5] = 0;
    }
    return v;
}

void fsmpc_nmpc_stage_hessian(const fsmpc_nmpc_data *d, const fsmpc_real z[9], const fsmpc_real acc[2],
                              const fsmpc_real y[6], const fsmpc_real *lam, fsmpc_real H[81])
{
    const fsmpc_real dt = d->delta, r = d->radius, w0 = d->omega0, e5 = z[4], a = z[5];
    const fsmpc_real f = (2 * w0 + e5) * e5 * r, f1 = (2 * w0 + 2 * e5) * r, f2 = 2 * r;
    const fsmpc_real c = FSMPC_COS(a), s = FSMPC_SIN(a);
    fsmpc_real haa = 0, hae = 0, hee = 0, ut2[3];
    nmpc_point p;
    int i, j;
    for (i = 0; i < 5; ++i) {                           /* cost: 2 Q_e, 2 Q_u */
        for (j = 0; j < 5; ++j) {
            H[9 * i + j] += 2 * d->Q_e[5 * i + j];
        }
    }
    for (i = 0; i < 3; ++i) {
        for (j = 0; j < 3; ++j) {
            H[9 * (6 + i) + 6 + j] += 2 * d->Q_u[3 * i + j];
        }
    }
    nmpc_point_eval(d, a, z + 6, acc, &p);
    /* - y' Phi: rows 3 and 4 of the drift, and w = R M F in rows 3..5 */
    hee -= dt * (y[2] * s * f2 - y[3] * c * f2);
    hae -= dt * (y[2] * c * f1 + y[3] * s * f1);
    haa -= dt * (y[2] * (-s * f + p.w_aa[0]) + y[3] * (c * f + p.w_aa[1]) + y[4] * p.w_aa[2]);
    for (j = 0; j < 3; ++j) {                           /* d2 w / dalpha dub = R1 M */
        fsmpc_real h = -dt * (y[2] * p.R1M[j] + y[3] * p.R1M[3 + j] + y[4] * p.R1M[6 + j]);
        H[9 * 5 + 6 + j] += h;
        H[9 * (6 + j) + 5] += h;
    }
    /* + lam' g: d2 g_i / dalpha2 = a_i' R2^T u_tilde */
    mtv3(p.R2, p.ut, ut2);
    for (i = 0; i < d->u_rows; ++i) {
        const fsmpc_real *ai = d->U_A + 3 * i;
        haa += lam[i] * (ai[0] * ut2[0] + ai[1] * ut2[1] + ai[2] * ut2[2]);
    }
    H[9 * 4 + 4] += hee;
    H[9 * 4 + 5] += hae;
    H[9 * 5 + 4] += hae;
    H[9 * 5 + 5] += haa;
}

/* the two axes (e1, e3), (e2, e4) of the separable value term (READINGS K2.11) */
static const int nmpc_axis[2][2] = {{0, 2}, {1, 3}};

/* value_scale (V_r1(e1, e3) + V_r2(e2, e4)), V_r the value piece r of the eMPC law table
 * (fsmpc_rt_empc_value) on the fixed pieces (region[a] holds an integer, checked by the caller);
 * gradient and Hessian added if not NULL */
static fsmpc_real value_term(const fsmpc_nmpc_data *d, const fsmpc_real *region, const fsmpc_real x[6],
                             fsmpc_real *grad, fsmpc_real *hess)
{
    const fsmpc_real c = d->value_scale;
    fsmpc_real v = 0;
    int a, i, j;
    for (a = 0; a < 2; ++a) {
        const fsmpc_real y[2] = {x[nmpc_axis[a][0]], x[nmpc_axis[a][1]]};
        fsmpc_real va = 0, ga[2] = {0, 0}, ha[4] = {0, 0, 0, 0};
        (void)fsmpc_rt_empc_value(d->value_empc, (int32_t)region[a], y, &va, ga, ha);
        v += va;
        for (i = 0; i < 2; ++i) {
            const int p = nmpc_axis[a][i];
            if (grad != NULL) {
                grad[p] += c * ga[i];
            }
            for (j = 0; j < 2 && hess != NULL; ++j) {
                hess[6 * p + nmpc_axis[a][j]] += c * ha[2 * i + j];
            }
        }
    }
    return c * v;
}

int fsmpc_nmpc_value_regions(const fsmpc_nmpc_data *d, const fsmpc_real x[6], fsmpc_real region[2])
{
    int a;
    for (a = 0; a < 2; ++a) {
        const fsmpc_real y[2] = {x[nmpc_axis[a][0]], x[nmpc_axis[a][1]]};
        int32_t r = -1;
        if (fsmpc_rt_empc_piece(d->value_empc, y, &r) != FSMPC_OK) {
            return -1;
        }
        if (r >= 0) {                                   /* outside: the region of the last solve is kept */
            region[a] = (fsmpc_real)r;
        }
    }
    return 0;
}

fsmpc_real fsmpc_nmpc_terminal_cost(const fsmpc_nmpc_data *d, const fsmpc_real *region, const fsmpc_real x[6],
                                    fsmpc_real *grad, fsmpc_real *hess)
{
    const fsmpc_real e5 = x[4], a2 = d->e5_poly[0], a3 = d->e5_poly[1], a4 = d->e5_poly[2];
    fsmpc_real v = quad(d->W, x, 5, grad) + a2 * e5 * e5 + a3 * e5 * e5 * e5 + a4 * e5 * e5 * e5 * e5;
    int i, j;
    if (grad != NULL) {                                 /* (5.23) / (5.48) */
        grad[4] += 2 * a2 * e5 + 3 * a3 * e5 * e5 + 4 * a4 * e5 * e5 * e5;
        grad[5] = 0;
    }
    if (hess != NULL) {
        for (i = 0; i < 36; ++i) {
            hess[i] = 0;
        }
        for (i = 0; i < 5; ++i) {
            for (j = 0; j < 5; ++j) {
                hess[6 * i + j] = 2 * d->W[5 * i + j];
            }
        }
        hess[6 * 4 + 4] += 2 * a2 + 6 * a3 * e5 + 12 * a4 * e5 * e5;
    }
    if (d->value_empc != NULL) {                        /* READINGS K2.11, N9 */
        v += value_term(d, region, x, grad, hess);
    }
    return v;
}

int fsmpc_nmpc_terminal_rows(const fsmpc_nmpc_data *d)
{
    int n = d->terminal_kind == FSMPC_NMPC_ELLIPSOID ? 1 : d->terminal_rows + 2;
    return n + (d->e5_abs != 0 ? 2 : 0);
}

void fsmpc_nmpc_terminal_constraints(const fsmpc_nmpc_data *d, const fsmpc_real x[6], fsmpc_real s,
                                     fsmpc_real *g, fsmpc_real *J)
{
    const int rows = fsmpc_nmpc_terminal_rows(d);
    int i, k, n = 0;
    if (J != NULL) {
        for (i = 0; i < 7 * rows; ++i) {
            J[i] = 0;
        }
    }
    if (d->terminal_kind == FSMPC_NMPC_ELLIPSOID) {     /* e'Pe / beta - 1 <= 0 (5.37, scaled) */
        fsmpc_real gr[5];
        g[0] = quad(d->P, x, 5, gr) / d->beta - 1;
        if (J != NULL) {
            for (i = 0; i < 5; ++i) {
                J[i] = gr[i] / d->beta;
            }
        }
        n = 1;
    } else {                                            /* A (e1..e4) <= b, |e5| <= e5_max (5.57) */
        for (k = 0; k < d->terminal_rows; ++k) {
            const fsmpc_real *a = d->T_A + 4 * k;
            g[k] = a[0] * x[0] + a[1] * x[1] + a[2] * x[2] + a[3] * x[3] - d->T_b[k];
            if (J != NULL) {
                for (i = 0; i < 4; ++i) {
                    J[7 * k + i] = a[i];
                }
            }
        }
        n = d->terminal_rows;
        g[n] = x[4] - d->e5_max;
        g[n + 1] = -x[4] - d->e5_max;
        if (J != NULL) {
            J[7 * n + 4] = 1;
            J[7 * (n + 1) + 4] = -1;
        }
        n += 2;
    }
    if (d->e5_abs != 0) {                               /* s >= e5, s >= -e5 */
        g[n] = x[4] - s;
        g[n + 1] = -x[4] - s;
        if (J != NULL) {
            J[7 * n + 4] = 1;
            J[7 * n + 6] = -1;
            J[7 * (n + 1) + 4] = -1;
            J[7 * (n + 1) + 6] = -1;
        }
    }
}

void fsmpc_nmpc_terminal_hessian(const fsmpc_nmpc_data *d, const fsmpc_real *lam, fsmpc_real H[49])
{
    int i, j;
    if (d->terminal_kind != FSMPC_NMPC_ELLIPSOID) {
        return;
    }
    for (i = 0; i < 5; ++i) {
        for (j = 0; j < 5; ++j) {
            H[7 * i + j] += lam[0] * 2 * d->P[5 * i + j] / d->beta;
        }
    }
}
