/*
 * fsmpc_alloc.c: control allocation (Appendix A): the minimum-energy thruster forces realising a
 * demanded resultant F_body (body frame, stuck thrusters included).
 *
 * Part of the hand-written fsmpc runtime (templates/runtime/ of the toolchain), copied verbatim
 * into every generated case package; do not edit a copy. C99, no allocation, no mutable state.
 */
#include "fsmpc_rt_util.h"

/* Explicit solution for four opposing pairs (A.5-A.9): p0 = V^+ (F_body - F_fault), p = p0 + c n
 * with c = 0 clipped to the interval C of (A.8). */
static fsmpc_status fsmpc_rt_allocate_pairs(const fsmpc_pair_allocator *a, int32_t n, const fsmpc_real F_body[3],
                                            fsmpc_real *thrust)
{
    fsmpc_real d[3], p0[4], out[FSMPC_MAX_THRUSTERS];
    fsmpc_real scale = (fsmpc_real)1, tol, c_lo = (fsmpc_real)0, c_hi = (fsmpc_real)0, cc;
    int has_lo = 0, has_hi = 0;
    int32_t i, j;
    for (i = 0; i < 4; ++i) {
        if (a->pair_pos[i] < 0 || a->pair_pos[i] >= n || a->pair_neg[i] < 0 || a->pair_neg[i] >= n) {
            return FSMPC_CORRUPT_TABLE;
        }
    }
    for (j = 0; j < 3; ++j) {
        d[j] = F_body[j] - a->F_fault[j];
    }
    for (i = 0; i < 4; ++i) {
        p0[i] = a->V_pinv[i * 3 + 0] * d[0] + a->V_pinv[i * 3 + 1] * d[1] + a->V_pinv[i * 3 + 2] * d[2];
    }
    if (!fsmpc_rt_finite(p0, 4)) {
        return FSMPC_NONFINITE_INPUT;
    }
    for (i = 0; i < 4; ++i) {
        if (FSMPC_FABS(p0[i]) > scale) {
            scale = FSMPC_FABS(p0[i]);
        }
    }
    tol = a->tol * scale;
    for (i = 0; i < 4; ++i) {                  /* the interval C of (A.8) for c */
        if (a->null_active[i]) {
            fsmpc_real lo = (a->p_lo[i] - p0[i]) / a->null[i];
            fsmpc_real hi = (a->p_hi[i] - p0[i]) / a->null[i];
            if (lo > hi) {
                const fsmpc_real t = lo;
                lo = hi;
                hi = t;
            }
            if (!has_lo || lo > c_lo) {
                c_lo = lo;
                has_lo = 1;
            }
            if (!has_hi || hi < c_hi) {
                c_hi = hi;
                has_hi = 1;
            }
        } else if (!(a->p_lo[i] - tol <= p0[i] && p0[i] <= a->p_hi[i] + tol)) {
            return FSMPC_INFEASIBLE_DEMAND;
        }
    }
    if (has_lo && has_hi && c_lo > c_hi + tol) {
        return FSMPC_INFEASIBLE_DEMAND;
    }
    cc = (fsmpc_real)0;                        /* (A.9): the unconstrained optimum is c = 0 */
    if (has_lo && c_lo > cc) {
        cc = c_lo;
    }
    if (has_hi && cc > c_hi) {
        cc = c_hi;
    }
    fsmpc_rt_copy(out, a->stuck, n);
    for (i = 0; i < 4; ++i) {
        fsmpc_real pi = p0[i] + cc * a->null[i];
        if (pi < a->p_lo[i]) {
            pi = a->p_lo[i];
        }
        if (pi > a->p_hi[i]) {
            pi = a->p_hi[i];
        }
        if (pi > (fsmpc_real)0) {
            out[a->pair_pos[i]] += pi;
        } else {
            out[a->pair_neg[i]] += -pi;
        }
    }
    fsmpc_rt_copy(thrust, out, n);
    return FSMPC_OK;
}

fsmpc_status fsmpc_rt_allocate(const fsmpc_scenario *s, const fsmpc_real F_body[3], fsmpc_real *thrust)
{
    if (s == NULL || F_body == NULL || thrust == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    if (s->n_thrusters < 1 || s->n_thrusters > FSMPC_MAX_THRUSTERS) {
        return FSMPC_CORRUPT_TABLE;
    }
    if (!fsmpc_rt_finite(F_body, 3)) {
        return FSMPC_NONFINITE_INPUT;
    }
    if (s->pairs != NULL) {
        return fsmpc_rt_allocate_pairs(s->pairs, s->n_thrusters, F_body, thrust);
    }
    return fsmpc_rt_allocate_qp(s, F_body, thrust);
}
