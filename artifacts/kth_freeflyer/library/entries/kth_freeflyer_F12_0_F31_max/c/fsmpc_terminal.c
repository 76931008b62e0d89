/*
 * fsmpc_terminal.c: terminal ingredients of kappa1 (cost 5.23, ellipsoid 5.37) and kappa2
 * (cost 5.48, polytope-interval 5.57).
 *
 * Part of the hand-written fsmpc runtime (templates/runtime/ of the toolchain), copied verbatim
 * into every generated case package; do not edit a copy. C99, no allocation, no mutable state.
 */
#include "fsmpc_rt_util.h"

/* e'Qe for a 5 x 5 matrix Q */
static fsmpc_real fsmpc_rt_quad5(const fsmpc_real *Q, const fsmpc_real e[5])
{
    fsmpc_real v = (fsmpc_real)0;
    int32_t i, j;
    for (j = 0; j < 5; ++j) {
        fsmpc_real qe = (fsmpc_real)0;
        for (i = 0; i < 5; ++i) {
            qe += e[i] * Q[i * 5 + j];
        }
        v += qe * e[j];
    }
    return v;
}

fsmpc_status fsmpc_rt_terminal_cost(const fsmpc_terminal_cost *t, const fsmpc_real e[5], fsmpc_real *cost)
{
    fsmpc_real v, e5;
    if (t == NULL || e == NULL || cost == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    if (!fsmpc_rt_finite(e, 5)) {
        return FSMPC_NONFINITE_INPUT;
    }
    e5 = e[4];                                 /* l_N(e), eq. (5.23) / (5.48) */
    v = fsmpc_rt_quad5(t->W, e) + t->a[0] * FSMPC_FABS(e5) + t->a[1] * (e5 * e5)
        + t->a[2] * (e5 * e5 * e5) + t->a[3] * (e5 * e5 * e5 * e5);
    if (!isfinite(v)) {
        return FSMPC_NONFINITE_INPUT;
    }
    *cost = v;
    return FSMPC_OK;
}

fsmpc_status fsmpc_rt_kappa2_terminal_cost(const fsmpc_kappa2_terminal *t, const fsmpc_empc_path *p,
                                           const fsmpc_real e[5], fsmpc_real *cost)
{
    fsmpc_real v, J1, J2;
    fsmpc_status st;
    if (t == NULL || e == NULL || cost == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    st = fsmpc_rt_terminal_cost(&t->cost, e, &v);
    if (st != FSMPC_OK) {
        return st;
    }
    if (!(t->empc_cost_scale >= (fsmpc_real)0) || !isfinite(t->empc_cost_scale)) {
        return FSMPC_CORRUPT_TABLE;
    }
    if (t->empc_cost_scale > (fsmpc_real)0) {     /* l_N = c (J(e1, e3) + J(e2, e4)) + (5.48) */
        const fsmpc_real x1[2] = {e[0], e[2]}, x2[2] = {e[1], e[3]};
        if (p == NULL || p->table == NULL || p->table->separable != 1 || p->table->nx != 2) {
            return FSMPC_CORRUPT_TABLE;
        }
        st = fsmpc_rt_empc_path_cost(p, x1, &J1, NULL, NULL);
        if (st == FSMPC_OK) {
            st = fsmpc_rt_empc_path_cost(p, x2, &J2, NULL, NULL);
        }
        if (st != FSMPC_OK) {
            return st;
        }
        v += t->empc_cost_scale * (J1 + J2);
        if (!isfinite(v)) {
            return FSMPC_NONFINITE_INPUT;
        }
    }
    *cost = v;
    return FSMPC_OK;
}

fsmpc_status fsmpc_rt_kappa1_in_terminal_set(const fsmpc_kappa1_terminal *t, const fsmpc_real e[5],
                                             int32_t *inside, fsmpc_real *margin)
{
    fsmpc_real g;
    if (t == NULL || e == NULL || inside == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    if (!fsmpc_rt_finite(e, 5)) {
        return FSMPC_NONFINITE_INPUT;
    }
    g = fsmpc_rt_quad5(t->P, e) - t->beta;     /* e'Pe - beta, eq. (5.37) */
    if (!isfinite(g)) {
        return FSMPC_NONFINITE_INPUT;
    }
    *inside = (g <= (fsmpc_real)0) ? 1 : 0;
    if (margin != NULL) {
        *margin = g;
    }
    return FSMPC_OK;
}

fsmpc_status fsmpc_rt_kappa2_in_terminal_set(const fsmpc_kappa2_terminal *t, const fsmpc_real e[5],
                                             int32_t *inside, fsmpc_real *margin)
{
    fsmpc_real g;
    int32_t i, j;
    if (t == NULL || e == NULL || inside == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    if (!fsmpc_rt_finite(e, 5)) {
        return FSMPC_NONFINITE_INPUT;
    }
    g = FSMPC_FABS(e[4]) - t->e5_max;          /* |e5| - e5_max, then A (e1..e4) - b, eq. (5.57) */
    for (i = 0; i < t->rows; ++i) {
        fsmpc_real s = -t->b[i];
        for (j = 0; j < 4; ++j) {
            s += t->A[i * 4 + j] * e[j];
        }
        if (s > g) {
            g = s;
        }
    }
    if (!isfinite(g)) {
        return FSMPC_NONFINITE_INPUT;
    }
    *inside = (g <= (fsmpc_real)0) ? 1 : 0;
    if (margin != NULL) {
        *margin = g;
    }
    return FSMPC_OK;
}
