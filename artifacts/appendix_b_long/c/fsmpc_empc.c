/*
 * fsmpc_empc.c: explicit MPC of kappa2's terminal controller: point location by a binary search
 * tree over region hyperplanes (Tondel, Johansen & Bemporad 2003), the affine law and cost of the
 * region, and mu(e1..e4) (5.42-5.43).
 *
 * Part of the hand-written fsmpc runtime (templates/runtime/ of the toolchain), copied verbatim
 * into every generated case package; do not edit a copy. C99, no allocation, no mutable state.
 *
 * Every table index is range-checked before it is used, and the tree walk is bounded by the
 * stored max depth: corrupted tables give FSMPC_CORRUPT_TABLE, never a hang or an out-of-bounds
 * read. All table access of the tree layout is in fsmpc_rt_tree_leaf() and
 * fsmpc_rt_leaf_search().
 */
#include "fsmpc_rt_util.h"

/* the sizes the runtime's local buffers rely on (every table index is checked where it is used) */
static int fsmpc_rt_empc_sizes_ok(const fsmpc_empc *m)
{
    return (uint32_t)(m->nx - 1) < (uint32_t)FSMPC_EMPC_MAX_NX && (uint32_t)(m->nu - 1) < (uint32_t)FSMPC_EMPC_MAX_NU;
}

/* arguments and sizes of a point location */
static fsmpc_status fsmpc_rt_empc_check(const fsmpc_empc *m, const fsmpc_real *x, const int32_t *region)
{
    if (m == NULL || x == NULL || region == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    if (!fsmpc_rt_empc_sizes_ok(m)) {
        return FSMPC_CORRUPT_TABLE;
    }
    if (m->nx == 2 ? !(isfinite(x[0]) && isfinite(x[1])) : !fsmpc_rt_finite(x, m->nx)) {
        return FSMPC_NONFINITE_INPUT;
    }
    return FSMPC_OK;
}

/* h . x - d for one row of length nx */
static fsmpc_real fsmpc_rt_affine(const fsmpc_real *h, fsmpc_real d, const fsmpc_real *x, int32_t nx)
{
    fsmpc_real s = -d;
    int32_t j;
    for (j = 0; j < nx; ++j) {
        s += h[j] * x[j];
    }
    return s;
}

/* 1: x in region r (within tol), 0: not, -1: corrupt row table */
static int fsmpc_rt_in_region(const fsmpc_empc *m, int32_t r, const fsmpc_real *x)
{
    int32_t k, k0, k1;
    if (r < 0 || r >= m->n_regions) {
        return -1;
    }
    k0 = m->row_start[r];
    k1 = m->row_start[r + 1];
    if (k0 < 0 || k1 < k0 || k1 > m->n_rows) {
        return -1;
    }
    if (m->nx == 2) {                          /* unrolled: the separable partition */
        const fsmpc_real *A = m->A, *b = m->b, tol = m->tol, x0 = x[0], x1 = x[1];
        for (k = k0; k < k1; ++k) {
            fsmpc_real t = -b[k];
            t += A[2 * k] * x0;
            t += A[2 * k + 1] * x1;
            if (!(t <= tol)) {
                return 0;
            }
        }
        return 1;
    }
    for (k = k0; k < k1; ++k) {
        if (!(fsmpc_rt_affine(&m->A[k * m->nx], m->b[k], x, m->nx) <= m->tol)) {
            return 0;
        }
    }
    return 1;
}

/* One tree level in 2-D: the child of node ref (h . x - d <= 0: left), arithmetic as
 * design/codegen/bst.py's tree_locate. ref must be a node index in range. */
static inline int32_t fsmpc_rt_child2(const fsmpc_empc *m, int32_t ref, fsmpc_real x0, fsmpc_real x1)
{
    fsmpc_real s = -m->node_d[ref];
    s += m->node_h[2 * ref] * x0;
    s += m->node_h[2 * ref + 1] * x1;
    return (s <= (fsmpc_real)0) ? m->node_left[ref] : m->node_right[ref];
}

/* Leaf of x, -1 on a corrupt tree. The hot loop of point location. Every index is checked by one
 * unsigned comparison before use (a node index in range, else a leaf (negative) or corrupt); the
 * walk is bounded by max_depth rounded up to a multiple of 4 (the 2-D loop is unrolled by 4, so
 * the depth counter costs one decrement per four levels). A valid tree reaches its leaf within
 * max_depth levels; a node index left after the bound means a cycle (corrupt). */
static int32_t fsmpc_rt_tree_leaf(const fsmpc_empc *m, const fsmpc_real *x)
{
    const uint32_t n_nodes = (uint32_t)m->n_nodes;
    int32_t ref = m->root, depth;
    if (m->nx == 2) {
        const fsmpc_real x0 = x[0], x1 = x[1];
        for (depth = m->max_depth; depth > 0 && (uint32_t)ref < n_nodes; depth -= 4) {
            ref = fsmpc_rt_child2(m, ref, x0, x1);
            if ((uint32_t)ref >= n_nodes) {
                break;
            }
            ref = fsmpc_rt_child2(m, ref, x0, x1);
            if ((uint32_t)ref >= n_nodes) {
                break;
            }
            ref = fsmpc_rt_child2(m, ref, x0, x1);
            if ((uint32_t)ref >= n_nodes) {
                break;
            }
            ref = fsmpc_rt_child2(m, ref, x0, x1);
        }
    } else {
        for (depth = m->max_depth; depth > 0 && (uint32_t)ref < n_nodes; --depth) {
            ref = (fsmpc_rt_affine(&m->node_h[ref * m->nx], m->node_d[ref], x, m->nx) <= (fsmpc_real)0)
                      ? m->node_left[ref] : m->node_right[ref];
        }
    }
    if (ref >= 0 || ref < -m->n_leaves) {      /* beyond the depth bound, a corrupt index, or no such leaf */
        return -1;
    }
    return -ref - 1;
}

/* First candidate region of leaf l containing x: region index, -1 if none, -2 corrupt. */
static int32_t fsmpc_rt_leaf_search(const fsmpc_empc *m, int32_t leaf, const fsmpc_real *x)
{
    int32_t k, k0 = m->leaf_start[leaf], k1 = m->leaf_start[leaf + 1];
    if (k0 < 0 || k1 < k0 || k1 > m->n_leaf_regions) {
        return -2;
    }
    for (k = k0; k < k1; ++k) {
        const int in = fsmpc_rt_in_region(m, m->leaf_regions[k], x);
        if (in < 0) {
            return -2;
        }
        if (in) {
            return m->leaf_regions[k];
        }
    }
    return -1;
}

fsmpc_status fsmpc_rt_empc_locate(const fsmpc_empc *m, const fsmpc_real *x, int32_t *region)
{
    int32_t leaf, r;
    const fsmpc_status st = fsmpc_rt_empc_check(m, x, region);
    if (st != FSMPC_OK) {
        return st;
    }
    leaf = fsmpc_rt_tree_leaf(m, x);
    if (leaf < 0) {
        return FSMPC_CORRUPT_TABLE;
    }
    r = fsmpc_rt_leaf_search(m, leaf, x);
    if (r < -1) {
        return FSMPC_CORRUPT_TABLE;
    }
    *region = r;
    return FSMPC_OK;
}

#ifdef FSMPC_ENABLE_TEST_API
fsmpc_status fsmpc_rt_empc_locate_linear(const fsmpc_empc *m, const fsmpc_real *x, int32_t *region)
{
    int32_t r;
    const fsmpc_status st = fsmpc_rt_empc_check(m, x, region);
    if (st != FSMPC_OK) {
        return st;
    }
    for (r = 0; r < m->n_regions; ++r) {
        const int in = fsmpc_rt_in_region(m, r, x);
        if (in < 0) {
            return FSMPC_CORRUPT_TABLE;
        }
        if (in) {
            *region = r;
            return FSMPC_OK;
        }
    }
    *region = -1;
    return FSMPC_OK;
}
#endif

fsmpc_status fsmpc_rt_empc_evaluate(const fsmpc_empc *m, const fsmpc_real *x, fsmpc_real *u, fsmpc_real *cost,
                                    int32_t *region)
{
    fsmpc_real uu[FSMPC_EMPC_MAX_NU], quad, lin, hx, g;
    int32_t r, i, j, nx, nu;
    fsmpc_status st;
    if (m == NULL || x == NULL || u == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    st = fsmpc_rt_empc_locate(m, x, &r);
    if (st != FSMPC_OK) {
        return st;
    }
    if (region != NULL) {
        *region = r;
    }
    if (r < 0) {
        return FSMPC_OUTSIDE_PARTITION;
    }
    nx = m->nx;
    nu = m->nu;
    if (nx == 2 && nu == 1) {                  /* u0 = F x + g (unrolled: the separable partition) */
        uu[0] = m->F[2 * r] * x[0];
        uu[0] += m->F[2 * r + 1] * x[1];
        uu[0] += m->g[r];
    } else {
        for (i = 0; i < nu; ++i) {
            uu[i] = fsmpc_rt_affine(&m->F[(r * nu + i) * nx], -m->g[r * nu + i], x, nx);
        }
    }
    /* within the membership tolerance, or by rounding, F x + g may leave the input set:
     * truncate into it (Def. 10) so that u0 satisfies the input constraints */
    g = fsmpc_rt_truncation_factor(m->u_A, m->u_b, m->u_rows, nu, uu);
    for (i = 0; i < nu; ++i) {
        uu[i] *= g;
    }
    if (nx == 2) {                             /* V = x'Hx + f'x + c, unrolled (same rounding as below) */
        const fsmpc_real *H = &m->H[r * 4], *f = &m->f[r * 2];
        quad = (x[0] * H[0] + x[1] * H[2]) * x[0];
        lin = f[0] * x[0];
        quad += (x[0] * H[1] + x[1] * H[3]) * x[1];
        lin += f[1] * x[1];
    } else {
        quad = (fsmpc_real)0;
        lin = (fsmpc_real)0;
        for (j = 0; j < nx; ++j) {
            hx = (fsmpc_real)0;
            for (i = 0; i < nx; ++i) {
                hx += x[i] * m->H[(r * nx + i) * nx + j];
            }
            quad += hx * x[j];
            lin += m->f[r * nx + j] * x[j];
        }
    }
    quad += lin + m->c[r];
    if (!fsmpc_rt_finite(uu, nu) || !isfinite(quad) || !(g > (fsmpc_real)0)) {
        return FSMPC_NONFINITE_INPUT;
    }
    fsmpc_rt_copy(u, uu, nu);
    if (cost != NULL) {
        *cost = quad;
    }
    return FSMPC_OK;
}

fsmpc_status fsmpc_rt_empc_mu(const fsmpc_empc *m, const fsmpc_real e[4], fsmpc_real mu[2], fsmpc_real *cost)
{
    fsmpc_real x1[2], x2[2], m1[FSMPC_EMPC_MAX_NU], m2[FSMPC_EMPC_MAX_NU], v1, v2;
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
        st = fsmpc_rt_empc_evaluate(m, x1, m1, &v1, NULL);
        if (st == FSMPC_OK) {
            st = fsmpc_rt_empc_evaluate(m, x2, m2, &v2, NULL);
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
        st = fsmpc_rt_empc_evaluate(m, e, m1, &v1, NULL);
        if (st != FSMPC_OK) {
            return st;
        }
        v2 = (fsmpc_real)0;
        mu[0] = m1[0];
        mu[1] = m1[1];
    }
    if (cost != NULL) {
        *cost = v1 + v2;
    }
    return FSMPC_OK;
}
