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

/* R(a) v, R'(a) v, R''(a) v for R of (4.16) (rotation about the third axis) */
static void rot_v(fsmpc_real c, fsmpc_real s, const fsmpc_real v[3], fsmpc_real y[3])
{
    y[0] = c * v[0] - s * v[1];
    y[1] = s * v[0] + c * v[1];
    y[2] = v[2];
}

static void rot1_v(fsmpc_real c, fsmpc_real s, const fsmpc_real v[3], fsmpc_real y[3])
{
    y[0] = -s * v[0] - c * v[1];
    y[1] = c * v[0] - s * v[1];
    y[2] = 0;
}

static void rot2_v(fsmpc_real c, fsmpc_real s, const fsmpc_real v[3], fsmpc_real y[3])
{
    y[0] = -c * v[0] + s * v[1];
    y[1] = -s * v[0] - c * v[1];
    y[2] = 0;
}

/* y = M x (3x3 row-major) */
static void mv3(const fsmpc_real M[9], const fsmpc_real x[3], fsmpc_real y[3])
{
    int i;
    for (i = 0; i < 3; ++i) {
        y[i] = M[3 * i] * x[0] + M[3 * i + 1] * x[1] + M[3 * i + 2] * x[2];
    }
}

void fsmpc_nmpc_point_eval(const fsmpc_nmpc_data *d, fsmpc_real a, const fsmpc_real ub[3],
                           const fsmpc_real acc[2], int deriv, fsmpc_nmpc_point *p)
{
    const fsmpc_real c = FSMPC_COS(a), s = FSMPC_SIN(a);
    fsmpc_real MF[3], MF1[3], MF2[3], t[3];
    int i, j;
    p->c = c;
    p->s = s;
    p->deriv = deriv;
    p->ut[0] = d->mass * acc[0];
    p->ut[1] = d->mass * acc[1];
    p->ut[2] = 0;
    p->F[0] = ub[0] + (c * p->ut[0] + s * p->ut[1]);      /* F = ub + R^T u_tilde (5.11) */
    p->F[1] = ub[1] + (-s * p->ut[0] + c * p->ut[1]);
    p->F[2] = ub[2];
    mv3(d->M, p->F, MF);
    rot_v(c, s, MF, p->w);                                /* w = R M F (4.18) */
    if (!deriv) {
        return;
    }
    p->F_a[0] = -s * p->ut[0] + c * p->ut[1];             /* R'^T u_tilde */
    p->F_a[1] = -c * p->ut[0] - s * p->ut[1];
    p->F_a[2] = 0;
    p->F_aa[0] = -c * p->ut[0] - s * p->ut[1];            /* R''^T u_tilde */
    p->F_aa[1] = s * p->ut[0] - c * p->ut[1];
    p->F_aa[2] = 0;
    for (j = 0; j < 3; ++j) {                             /* columns of R M and R' M */
        const fsmpc_real col[3] = {d->M[j], d->M[3 + j], d->M[6 + j]};
        fsmpc_real r0[3], r1[3];
        rot_v(c, s, col, r0);
        rot1_v(c, s, col, r1);
        for (i = 0; i < 3; ++i) {
            p->RM[3 * i + j] = r0[i];
            p->R1M[3 * i + j] = r1[i];
        }
    }
    mv3(d->M, p->F_a, MF1);
    mv3(d->M, p->F_aa, MF2);
    rot1_v(c, s, MF, p->w_a);
    rot_v(c, s, MF1, t);
    for (i = 0; i < 3; ++i) {
        p->w_a[i] += t[i];                                /* R' M F + R M F_a */
    }
    rot2_v(c, s, MF, p->w_aa);
    rot1_v(c, s, MF1, t);
    for (i = 0; i < 3; ++i) {
        p->w_aa[i] += 2 * t[i];
    }
    rot_v(c, s, MF2, t);
    for (i = 0; i < 3; ++i) {
        p->w_aa[i] += t[i];                               /* R'' M F + 2 R' M F_a + R M F_aa */
    }
}

void fsmpc_nmpc_model_input(const fsmpc_nmpc_data *d, fsmpc_real alpha, const fsmpc_real ub[3],
                            const fsmpc_real acc[2], fsmpc_real F[3])
{
    fsmpc_nmpc_point p;
    fsmpc_nmpc_point_eval(d, alpha, ub, acc, 0, &p);
    F[0] = p.F[0]; F[1] = p.F[1]; F[2] = p.F[2];
}

void fsmpc_nmpc_point_step(const fsmpc_nmpc_data *d, const fsmpc_real x[6], const fsmpc_nmpc_point *p,
                           const fsmpc_real acc[2], fsmpc_real xn[6])
{
    const fsmpc_real dt = d->delta, e5 = x[4];
    const fsmpc_real f = (2 * d->omega0 + e5) * e5 * d->radius;                 /* (4.22) */
    xn[0] = x[0] + dt * x[2];
    xn[1] = x[1] + dt * x[3];
    xn[2] = x[2] + dt * (p->s * f - acc[0] + p->w[0]);
    xn[3] = x[3] + dt * (-p->c * f - acc[1] + p->w[1]);
    xn[4] = x[4] + dt * p->w[2];
    xn[5] = x[5] + dt * (d->omega0 + e5);
}

void fsmpc_nmpc_point_jacobian(const fsmpc_nmpc_data *d, const fsmpc_real x[6], const fsmpc_nmpc_point *p,
                               fsmpc_real J[FSMPC_NMPC_NJ])
{
    const fsmpc_real dt = d->delta, r = d->radius, w0 = d->omega0, e5 = x[4];
    const fsmpc_real f = (2 * w0 + e5) * e5 * r, f1 = (2 * w0 + 2 * e5) * r;
    const fsmpc_real c = p->c, s = p->s;
    int i;
    J[0] = dt;                                      /* (0,2) */
    J[1] = dt;                                      /* (1,3) */
    J[2] = dt * s * f1;                             /* (2,4) */
    J[3] = dt * (c * f + p->w_a[0]);                /* (2,5) */
    J[4] = -dt * c * f1;                            /* (3,4) */
    J[5] = dt * (s * f + p->w_a[1]);                /* (3,5) */
    J[6] = dt * p->w_a[2];                          /* (4,5) */
    J[7] = dt;                                      /* (5,4) */
    for (i = 0; i < 9; ++i) {
        J[8 + i] = dt * p->RM[i];                   /* rows 2..4 of B */
    }
}

/* (row, column) of the entries J[0..7] of A - I */
static const int nmpc_a_entry[8][2] = {{0, 2}, {1, 3}, {2, 4}, {2, 5}, {3, 4}, {3, 5}, {4, 5}, {5, 4}};

void fsmpc_nmpc_model_step(const fsmpc_nmpc_data *d, const fsmpc_real x[6], const fsmpc_real ub[3],
                           const fsmpc_real acc[2], fsmpc_real xn[6], fsmpc_real *A, fsmpc_real *B)
{
    fsmpc_nmpc_point p;
    fsmpc_real J[FSMPC_NMPC_NJ];
    int i, j;
    fsmpc_nmpc_point_eval(d, x[5], ub, acc, A != NULL || B != NULL, &p);
    fsmpc_nmpc_point_step(d, x, &p, acc, xn);
    if (A == NULL && B == NULL) {
        return;
    }
    fsmpc_nmpc_point_jacobian(d, x, &p, J);
    if (A != NULL) {
        for (i = 0; i < 36; ++i) {
            A[i] = (i % 7 == 0) ? (fsmpc_real)1 : (fsmpc_real)0;
        }
        for (i = 0; i < 8; ++i) {
            A[6 * nmpc_a_entry[i][0] + nmpc_a_entry[i][1]] = J[i];
        }
    }
    if (B != NULL) {
        for (i = 0; i < 18; ++i) {
            B[i] = 0;
        }
        for (i = 0; i < 3; ++i) {
            for (j = 0; j < 3; ++j) {
                B[(2 + i) * 3 + j] = J[8 + 3 * i + j];
            }
        }
    }
}

void fsmpc_nmpc_point_constraints(const fsmpc_nmpc_data *d, const fsmpc_nmpc_point *p, fsmpc_real *g,
                                  fsmpc_real *g_alpha)
{
    int i;
    for (i = 0; i < d->u_rows; ++i) {
        const fsmpc_real *a = d->U_A + 3 * i;
        g[i] = a[0] * p->F[0] + a[1] * p->F[1] + a[2] * p->F[2] - d->U_b[i];
        if (g_alpha != NULL) {
            g_alpha[i] = a[0] * p->F_a[0] + a[1] * p->F_a[1];     /* F_a[2] = 0 */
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

void fsmpc_nmpc_point_hessian(const fsmpc_nmpc_data *d, const fsmpc_real x[6], const fsmpc_nmpc_point *p,
                              const fsmpc_real y[6], const fsmpc_real *lam, fsmpc_real H[81])
{
    const fsmpc_real dt = d->delta, r = d->radius, w0 = d->omega0, e5 = x[4];
    const fsmpc_real f = (2 * w0 + e5) * e5 * r, f1 = (2 * w0 + 2 * e5) * r, f2 = 2 * r;
    const fsmpc_real c = p->c, s = p->s;
    fsmpc_real haa = 0, hae = 0, hee = 0;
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
    /* - y' Phi: rows 3 and 4 of the drift, and w = R M F in rows 3..5 */
    hee -= dt * (y[2] * s * f2 - y[3] * c * f2);
    hae -= dt * (y[2] * c * f1 + y[3] * s * f1);
    haa -= dt * (y[2] * (-s * f + p->w_aa[0]) + y[3] * (c * f + p->w_aa[1]) + y[4] * p->w_aa[2]);
    for (j = 0; j < 3; ++j) {                           /* d2 w / dalpha dub = R' M */
        fsmpc_real h = -dt * (y[2] * p->R1M[j] + y[3] * p->R1M[3 + j] + y[4] * p->R1M[6 + j]);
        H[9 * 5 + 6 + j] += h;
        H[9 * (6 + j) + 5] += h;
    }
    /* + lam' g: d2 g_i / dalpha2 = a_i' R''^T u_tilde */
    for (i = 0; i < d->u_rows; ++i) {
        const fsmpc_real *ai = d->U_A + 3 * i;
        haa += lam[i] * (ai[0] * p->F_aa[0] + ai[1] * p->F_aa[1]);
    }
    H[9 * 4 + 4] += hee;
    H[9 * 4 + 5] += hae;
    H[9 * 5 + 4] += hae;
    H[9 * 5 + 5] += haa;
}

void fsmpc_nmpc_stage_hessian(const fsmpc_nmpc_data *d, const fsmpc_real z[9], const fsmpc_real acc[2],
                              const fsmpc_real y[6], const fsmpc_real *lam, fsmpc_real H[81])
{
    fsmpc_nmpc_point p;
    fsmpc_nmpc_point_eval(d, z[5], z + 6, acc, 1, &p);
    fsmpc_nmpc_point_hessian(d, z, &p, y, lam, H);
}

/* the two axes (e1, e3), (e2, e4) of the separable value term (the closed-loop eMPC cost) */
static const int nmpc_axis[2][2] = {{0, 2}, {1, 3}};

#define NMPC_PIECE FSMPC_EMPC_PIECE_LEN(2)      /* reals of one axis' closed-loop piece */

/* value_scale (J_1(e1, e3) + J_2(e2, e4)) on the fixed pieces (fsmpc_rt_empc_piece_value; finite,
 * checked by the caller); gradient and Hessian added if not NULL */
static fsmpc_real value_term(const fsmpc_nmpc_data *d, const fsmpc_real *pieces, const fsmpc_real x[6],
                             fsmpc_real *grad, fsmpc_real *hess)
{
    const fsmpc_real c = d->value_scale;
    fsmpc_real v = 0;
    int a, i, j;
    for (a = 0; a < 2; ++a) {
        const fsmpc_real y[2] = {x[nmpc_axis[a][0]], x[nmpc_axis[a][1]]};
        fsmpc_real va = 0, ga[2] = {0, 0}, ha[4] = {0, 0, 0, 0};
        (void)fsmpc_rt_empc_piece_value(2, pieces + NMPC_PIECE * a, y, &va, ga, ha);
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

int fsmpc_nmpc_value_pieces_ok(const fsmpc_nmpc_data *d, const fsmpc_real *pieces)
{
    (void)d;
    return fsmpc_rt_finite(pieces, 2 * NMPC_PIECE + 2);
}

int fsmpc_nmpc_value_pieces(const fsmpc_nmpc_data *d, const fsmpc_real x[6], fsmpc_real *pieces)
{
    const fsmpc_real *P = d->value_path->P;
    int a;
    for (a = 0; a < 2; ++a) {
        const fsmpc_real y[2] = {x[nmpc_axis[a][0]], x[nmpc_axis[a][1]]};
        fsmpc_real *pc = pieces + NMPC_PIECE * a;
        int32_t steps = 0;
        const fsmpc_status st = fsmpc_rt_empc_path_cost(d->value_path, y, NULL, pc, &steps);
        if (st == FSMPC_OUTSIDE_PARTITION) {            /* outside X_t,1: the LQR quadratic x'Px */
            pc[0] = P[0];
            pc[1] = (fsmpc_real)0.5 * (P[1] + P[2]);
            pc[2] = P[3];
            pc[3] = pc[4] = pc[5] = 0;
        } else if (st != FSMPC_OK) {
            return -1;
        }
        pieces[2 * NMPC_PIECE + a] = (fsmpc_real)steps;
    }
    return fsmpc_nmpc_value_pieces_ok(d, pieces) ? 0 : -1;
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
    if (d->value_path != NULL) {                        /* closed-loop eMPC cost, READINGS N9 */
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
                                     fsmpc_real *g, fsmpc_real *J, int all)
{
    const int rows = fsmpc_nmpc_terminal_rows(d);
    int i, k, n = 0;
    if (J != NULL && all) {
        for (i = 0; i < 7 * rows; ++i) {
            J[i] = 0;
        }
    }
    if (d->terminal_kind == FSMPC_NMPC_ELLIPSOID) {     /* e'Pe / beta - 1 <= 0 (5.37, scaled) */
        fsmpc_real gr[5];
        g[0] = quad(d->P, x, 5, gr) / d->beta - 1;
        if (J != NULL) {                                /* the only row that depends on x */
            for (i = 0; i < 5; ++i) {
                J[i] = gr[i] / d->beta;
            }
        }
        n = 1;
    } else {                                            /* A (e1..e4) <= b, |e5| <= e5_max (5.57) */
        for (k = 0; k < d->terminal_rows; ++k) {
            const fsmpc_real *a = d->T_A + 4 * k;
            g[k] = a[0] * x[0] + a[1] * x[1] + a[2] * x[2] + a[3] * x[3] - d->T_b[k];
            if (J != NULL && all) {
                for (i = 0; i < 4; ++i) {
                    J[7 * k + i] = a[i];
                }
            }
        }
        n = d->terminal_rows;
        g[n] = x[4] - d->e5_max;
        g[n + 1] = -x[4] - d->e5_max;
        if (J != NULL && all) {
            J[7 * n + 4] = 1;
            J[7 * (n + 1) + 4] = -1;
        }
        n += 2;
    }
    if (d->e5_abs != 0) {                               /* s >= e5, s >= -e5 */
        g[n] = x[4] - s;
        g[n + 1] = -x[4] - s;
        if (J != NULL && all) {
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
