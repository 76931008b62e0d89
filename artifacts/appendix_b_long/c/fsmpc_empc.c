/*
 * fsmpc_empc.c: explicit MPC of kappa2's terminal controller by its law table (issue 14): point
 * location by an exact binary tree over the partition's facet planes whose leaves are labels
 * (an affine law of u0 or "outside"), the law u0 = F x + g, and mu(e1..e4) (5.42-5.43). The
 * closed-loop cost of the law is in fsmpc_empc_path.c.
 *
 * Part of the hand-written fsmpc runtime (templates/runtime/ of the toolchain), copied verbatim
 * into every generated case package; do not edit a copy. C99, no allocation, no mutable state.
 *
 * Every table index is range-checked before it is used, and the tree walk is bounded by the
 * stored max depth: corrupted tables give FSMPC_CORRUPT_TABLE, never a hang or an out-of-bounds
 * read. All table access of the tree is in fsmpc_rt_empc_label(). The Python reference of the walk
 * is design/empc/law_tree.py walk() (same arithmetic order).
 */
#include "fsmpc_rt_util.h"

/* The sizes the runtime's local buffers rely on. Every table index and count is checked where it
 * is used; the pointers of the const description are trusted like the description itself (the
 * node and plane tables exist when there are nodes). */
static inline int fsmpc_rt_empc_sizes_ok(const fsmpc_empc *m)
{
    return (uint32_t)(m->nx - 1) < (uint32_t)FSMPC_EMPC_MAX_NX && (uint32_t)(m->nu - 1) < (uint32_t)FSMPC_EMPC_MAX_NU &&
           (m->n_nodes <= 0 || (m->nodes != NULL && m->planes != NULL)) && isfinite(m->scale) &&
           m->scale > (fsmpc_real)0;
}

/* arguments and sizes of a point location (finiteness of x: fsmpc_rt_empc_find) */
static inline fsmpc_status fsmpc_rt_empc_check(const fsmpc_empc *m, const fsmpc_real *x, const void *out)
{
    if (m == NULL || x == NULL || out == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    if (!fsmpc_rt_empc_sizes_ok(m)) {
        return FSMPC_CORRUPT_TABLE;
    }
    return FSMPC_OK;
}

/* One level in 2-D: the child of node ref (< n_nodes), or INT32_MIN for a plane index out of
 * range (then the walk ends and the final check reports the table corrupt). */
/* (the plane test of a table of scale a is h . x - a d: the scaled table, READINGS S13.1) */
static inline int32_t fsmpc_rt_empc_child2(const fsmpc_empc *m, int32_t ref, fsmpc_real x0, fsmpc_real x1)
{
    const int32_t *nd = &m->nodes[3 * ref];
    const uint32_t p = (uint32_t)nd[0];
    const fsmpc_real *pl = &m->planes[3 * p];
    fsmpc_real s;
    if (p >= (uint32_t)m->n_planes) {
        return INT32_MIN;
    }
    s = -(m->scale * pl[0]);
    s += pl[1] * x0;
    s += pl[2] * x1;
    return (s <= (fsmpc_real)0) ? nd[1] : nd[2];
}

static inline int32_t fsmpc_rt_empc_label(const fsmpc_empc *m, const fsmpc_real *x)
{
    const uint32_t n_nodes = (uint32_t)m->n_nodes;
    const fsmpc_real a = m->scale;             /* root box a [box_lo, box_hi] */
    int32_t ref = m->root, depth, j;
    if (m->nx == 2) {                          /* unrolled (by 2): the separable partition */
        const fsmpc_real x0 = x[0], x1 = x[1];
        if (!(x0 >= a * m->box_lo[0] && x0 <= a * m->box_hi[0] && x1 >= a * m->box_lo[1] && x1 <= a * m->box_hi[1])) {
            return -1;
        }
        for (depth = m->max_depth; depth > 0 && (uint32_t)ref < n_nodes; depth -= 2) {
            ref = fsmpc_rt_empc_child2(m, ref, x0, x1);
            if ((uint32_t)ref >= n_nodes) {
                break;
            }
            ref = fsmpc_rt_empc_child2(m, ref, x0, x1);   /* (odd max_depth: one level more is allowed) */
        }
    } else {
        for (j = 0; j < m->nx; ++j) {
            if (!(x[j] >= a * m->box_lo[j] && x[j] <= a * m->box_hi[j])) {
                return -1;
            }
        }
        for (depth = m->max_depth; depth > 0 && (uint32_t)ref < n_nodes; --depth) {
            const int32_t *nd = &m->nodes[3 * ref];
            const uint32_t p = (uint32_t)nd[0];
            const fsmpc_real *pl;
            fsmpc_real s;
            if (p >= (uint32_t)m->n_planes) {
                return -2;
            }
            pl = &m->planes[p * (uint32_t)(m->nx + 1)];
            s = -(a * pl[0]);
            for (j = 0; j < m->nx; ++j) {
                s += pl[j + 1] * x[j];
            }
            ref = (s <= (fsmpc_real)0) ? nd[1] : nd[2];
        }
    }
    if (ref >= 0 || ref < -m->n_labels) {      /* beyond the depth bound, a corrupt index, or no such label */
        return -2;
    }
    return -ref - 1;
}

/* law (>= 0, or -1 outside) of label l; 0 ok, -1 corrupt */
static inline int fsmpc_rt_empc_label_data(const fsmpc_empc *m, int32_t l, int32_t *law)
{
    *law = -1;
    if (l < 0) {
        return 0;                              /* outside the box */
    }
    if (m->label_law == NULL) {
        return -1;
    }
    *law = m->label_law[l];
    return (*law < -1 || *law >= m->n_laws) ? -1 : 0;
}

fsmpc_status fsmpc_rt_empc_locate(const fsmpc_empc *m, const fsmpc_real *x, int32_t *law)
{
    int32_t l;
    const fsmpc_status st = fsmpc_rt_empc_check(m, x, law);
    if (st != FSMPC_OK) {
        return st;
    }
    l = fsmpc_rt_empc_label(m, x);
    if (l == -1 && !fsmpc_rt_finite(x, m->nx)) {   /* a state inside the root box is finite */
        return FSMPC_NONFINITE_INPUT;
    }
    if (l < -1 || fsmpc_rt_empc_label_data(m, l, law) != 0) {
        return FSMPC_CORRUPT_TABLE;
    }
    return FSMPC_OK;
}

fsmpc_status fsmpc_rt_empc_evaluate(const fsmpc_empc *m, const fsmpc_real *x, fsmpc_real *u, int32_t *law)
{
    fsmpc_real uu[FSMPC_EMPC_MAX_NU], g;
    int32_t r, i, nx, nu;
    fsmpc_status st;
    if (m == NULL || x == NULL || u == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    st = fsmpc_rt_empc_locate(m, x, &r);
    if (st != FSMPC_OK) {
        return st;
    }
    if (law != NULL) {
        *law = r;
    }
    if (r < 0) {
        return FSMPC_OUTSIDE_PARTITION;
    }
    nx = m->nx;
    nu = m->nu;
    if (nx == 2 && nu == 1) {                  /* the separable partition, unrolled: u0 = F x + a g */
        fsmpc_real v = m->law_F[2 * r] * x[0];
        v += m->law_F[2 * r + 1] * x[1];
        v += m->scale * m->law_g[r];
        g = fsmpc_rt_truncation_factor1(m->u_A, m->u_b, m->u_rows, v);   /* Def. 10, as below */
        v *= g;
        if (!isfinite(v) || !(g > (fsmpc_real)0)) {
            return FSMPC_NONFINITE_INPUT;
        }
        u[0] = v;
        return FSMPC_OK;
    }
    for (i = 0; i < nu; ++i) {
        const fsmpc_real *F = &m->law_F[(r * nu + i) * nx];
        int32_t j;
        uu[i] = m->scale * m->law_g[r * nu + i];
        for (j = 0; j < nx; ++j) {
            uu[i] += F[j] * x[j];
        }
    }
    /* within the tree's boundary tolerance, or by rounding, F x + g may leave the input set:
     * truncate into it (Def. 10) so that u0 satisfies the input constraints */
    g = fsmpc_rt_truncation_factor(m->u_A, m->u_b, m->u_rows, nu, uu);
    for (i = 0; i < nu; ++i) {
        uu[i] *= g;
    }
    if (!fsmpc_rt_finite(uu, nu) || !(g > (fsmpc_real)0)) {
        return FSMPC_NONFINITE_INPUT;
    }
    fsmpc_rt_copy(u, uu, nu);
    return FSMPC_OK;
}

fsmpc_status fsmpc_rt_empc_mu(const fsmpc_empc *m, const fsmpc_real e[4], fsmpc_real mu[2])
{
    fsmpc_real x1[2], x2[2], m1[FSMPC_EMPC_MAX_NU], m2[FSMPC_EMPC_MAX_NU];
    fsmpc_status st;
    if (m == NULL || e == NULL || mu == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    if (!fsmpc_rt_finite(e, 4)) {
        return FSMPC_NONFINITE_INPUT;
    }
    if (m->separable) {
        if (m->nx != 2 || m->nu != 1) {
            return FSMPC_CORRUPT_TABLE;
        }
        x1[0] = e[0];                          /* axis 1: (e1, e3) */
        x1[1] = e[2];
        x2[0] = e[1];                          /* axis 2: (e2, e4) */
        x2[1] = e[3];
        st = fsmpc_rt_empc_evaluate(m, x1, m1, NULL);
        if (st == FSMPC_OK) {
            st = fsmpc_rt_empc_evaluate(m, x2, m2, NULL);
        }
        if (st != FSMPC_OK) {
            return st;
        }
        mu[0] = m1[0];
        mu[1] = m2[0];
    } else {
        if (m->nx != 4 || m->nu != 2) {
            return FSMPC_CORRUPT_TABLE;
        }
        st = fsmpc_rt_empc_evaluate(m, e, m1, NULL);
        if (st != FSMPC_OK) {
            return st;
        }
        mu[0] = m1[0];
        mu[1] = m1[1];
    }
    return FSMPC_OK;
}

