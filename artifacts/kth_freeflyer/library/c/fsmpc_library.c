/**
 * @file fsmpc_library.c
 * @brief Fault-library dispatch runtime (fixed, hand-written; see fsmpc_library.h).
 */
#include "fsmpc_library.h"

#include <math.h>
#include <stddef.h>

static int fsmpc_lib_finite(const fsmpc_real *v, uint32_t n)
{
    uint32_t i;
    for (i = 0u; i < n; ++i) {
        if (!isfinite(v[i])) {
            return 0;
        }
    }
    return 1;
}

static int fsmpc_lib_sane(const fsmpc_lib *lib)
{
    return lib->n_thrusters >= 1u && lib->n_thrusters <= FSMPC_LIB_MAX_THRUSTERS && lib->f_max != NULL &&
           lib->entries != NULL && lib->elements != NULL && lib->rows != NULL && lib->n_rows >= 1u;
}

static int fsmpc_lib_element_ok(const fsmpc_lib *lib, const fsmpc_lib_element *g)
{
    uint32_t i;
    uint32_t seen = 0u;
    if (g->det != 1 && g->det != -1) {
        return 0;
    }
    for (i = 0u; i < lib->n_thrusters; ++i) {
        if (g->perm[i] >= lib->n_thrusters) {
            return 0;
        }
        seen |= (uint32_t)1u << g->perm[i];
    }
    return seen == (lib->n_thrusters == 32u ? 0xFFFFFFFFu : (((uint32_t)1u << lib->n_thrusters) - 1u));
}

static uint32_t fsmpc_lib_popcount(uint32_t v)
{
    uint32_t n = 0u;
    while (v != 0u && n < 32u) {             /* one iteration per set bit, at most 32 */
        v &= v - 1u;
        ++n;
    }
    return n;
}

/* Binary search of the rows sorted by (mask, at_max); at most 33 halvings. */
static int32_t fsmpc_lib_find(const fsmpc_lib *lib, uint32_t mask, uint32_t at_max)
{
    uint32_t lo = 0u;
    uint32_t hi = lib->n_rows;
    uint32_t step;
    for (step = 0u; step < 34u && lo < hi; ++step) {
        uint32_t mid = lo + (hi - lo) / 2u;
        const fsmpc_lib_row *r = &lib->rows[mid];
        if (r->mask == mask && r->at_max == at_max) {
            return (int32_t)mid;
        }
        if (r->mask < mask || (r->mask == mask && r->at_max < at_max)) {
            lo = mid + 1u;
        } else {
            hi = mid;
        }
    }
    return -1;
}

fsmpc_lib_status fsmpc_lib_dispatch(const fsmpc_lib *lib, uint32_t failed_mask, const fsmpc_real *stuck,
                                    fsmpc_lib_handle *out)
{
    uint32_t i;
    uint32_t at_max = 0u;
    int32_t row;
    const fsmpc_lib_row *r;
    if (lib == NULL || stuck == NULL || out == NULL) {
        return FSMPC_LIB_NULL_ARGUMENT;
    }
    if (!fsmpc_lib_sane(lib)) {
        return FSMPC_LIB_CORRUPT_TABLE;
    }
    if (lib->n_thrusters < 32u && (failed_mask >> lib->n_thrusters) != 0u) {
        return FSMPC_LIB_NOT_IN_LIBRARY;
    }
    if (fsmpc_lib_popcount(failed_mask) > lib->max_failures) {
        return FSMPC_LIB_NOT_IN_LIBRARY;
    }
    for (i = 0u; i < lib->n_thrusters; ++i) {
        fsmpc_real f, fm, tol;
        if (((failed_mask >> i) & 1u) == 0u) {
            continue;
        }
        f = stuck[i];
        fm = lib->f_max[i];
        if (!isfinite(f)) {
            return FSMPC_LIB_NONFINITE_INPUT;
        }
        tol = (fsmpc_real)FSMPC_LIB_STUCK_TOL * fm;
        if (FSMPC_FABS(f) <= tol) {
            continue;
        }
        if (FSMPC_FABS(f - fm) <= tol) {
            at_max |= (uint32_t)1u << i;
            continue;
        }
        return FSMPC_LIB_NOT_IN_LIBRARY;
    }
    row = fsmpc_lib_find(lib, failed_mask, at_max);
    if (row < 0) {
        return FSMPC_LIB_NOT_IN_LIBRARY;
    }
    r = &lib->rows[row];
    if (r->entry >= lib->n_entries || r->element >= lib->n_elements ||
        !fsmpc_lib_element_ok(lib, &lib->elements[r->element])) {
        return FSMPC_LIB_CORRUPT_TABLE;
    }
    if (lib->entries[r->entry].kind < FSMPC_LIB_MICRO_ORBIT || lib->entries[r->entry].kind > FSMPC_LIB_UNCONTROLLABLE) {
        return FSMPC_LIB_CORRUPT_TABLE;
    }
    out->lib = lib;
    out->entry = &lib->entries[r->entry];
    out->element = &lib->elements[r->element];
    out->entry_index = r->entry;
    out->element_index = r->element;
    out->kind = out->entry->kind;
    return FSMPC_LIB_OK;
}

fsmpc_lib_status fsmpc_lib_state_in(const fsmpc_lib_handle *h, const fsmpc_real x[FSMPC_LIB_NX],
                                    fsmpc_real x_rep[FSMPC_LIB_NX])
{
    fsmpc_real d, y1, y2;
    if (h == NULL || h->element == NULL || x == NULL || x_rep == NULL) {
        return FSMPC_LIB_NULL_ARGUMENT;
    }
    if (!fsmpc_lib_finite(x, FSMPC_LIB_NX)) {
        return FSMPC_LIB_NONFINITE_INPUT;
    }
    d = (fsmpc_real)h->element->det;
    y1 = d * x[1];                           /* W = I or diag(1, -1): the y components times det */
    y2 = d * x[4];
    x_rep[0] = x[0];
    x_rep[1] = y1;
    x_rep[2] = d * x[2] + h->element->psi;
    x_rep[3] = x[3];
    x_rep[4] = y2;
    x_rep[5] = d * x[5];
    return FSMPC_LIB_OK;
}

/* Error state of the representative for the robot's own state (and the output checked). */
static fsmpc_lib_status fsmpc_lib_error(const fsmpc_lib_handle *h, const fsmpc_real x[FSMPC_LIB_NX],
                                        const fsmpc_real *thrust, fsmpc_real e[FSMPC_LIB_NX])
{
    fsmpc_real xr[FSMPC_LIB_NX], c[FSMPC_LIB_NX];
    fsmpc_lib_status st;
    if (h == NULL || h->entry == NULL || h->lib == NULL || x == NULL || thrust == NULL) {
        return FSMPC_LIB_NULL_ARGUMENT;
    }
    if (h->kind != FSMPC_LIB_MICRO_ORBIT) {
        return FSMPC_LIB_NOT_MICRO_ORBIT;
    }
    if (h->entry->scenario == NULL || h->entry->scenario->n_thrusters != (int32_t)h->lib->n_thrusters) {
        return FSMPC_LIB_CORRUPT_TABLE;
    }
    st = fsmpc_lib_state_in(h, x, xr);
    if (st != FSMPC_LIB_OK) {
        return st;
    }
    st = fsmpc_rt_centre_state(h->entry->scenario, xr, c);
    if (st != FSMPC_LIB_OK) {
        return st;
    }
    return fsmpc_rt_error_state(h->entry->scenario, c, NULL, e);
}

/* F_local of the representative -> the robot's own thruster forces. */
static fsmpc_lib_status fsmpc_lib_thrust_out(const fsmpc_lib_handle *h, const fsmpc_real F_local[3],
                                             fsmpc_real *thrust)
{
    fsmpc_real F_body[3], rep[FSMPC_LIB_MAX_THRUSTERS];
    const fsmpc_scenario *s = h->entry->scenario;
    fsmpc_lib_status st;
    uint32_t i;
    if (s->pairs == NULL && s->qp == NULL) {
        return FSMPC_LIB_NOT_AVAILABLE;
    }
    st = fsmpc_rt_local_to_body(s, F_local, F_body);
    if (st != FSMPC_LIB_OK) {
        return st;
    }
    st = fsmpc_rt_allocate(s, F_body, rep);
    if (st != FSMPC_LIB_OK) {
        return st;
    }
    for (i = 0u; i < h->lib->n_thrusters; ++i) {
        thrust[i] = rep[h->element->perm[i]];
    }
    return FSMPC_LIB_OK;
}

fsmpc_lib_status fsmpc_lib_kappa_fb(const fsmpc_lib_handle *h, const fsmpc_real x[FSMPC_LIB_NX],
                                    fsmpc_real *thrust)
{
    fsmpc_real e[FSMPC_LIB_NX], F[3];
    fsmpc_lib_status st = fsmpc_lib_error(h, x, thrust, e);
    if (st != FSMPC_LIB_OK) {
        return st;
    }
    st = fsmpc_rt_kappa_fb(h->entry->scenario, e, NULL, F, NULL, NULL);
    if (st != FSMPC_LIB_OK) {
        return st;
    }
    return fsmpc_lib_thrust_out(h, F, thrust);
}

fsmpc_lib_status fsmpc_lib_empc_terminal(const fsmpc_lib_handle *h, const fsmpc_real x[FSMPC_LIB_NX],
                                         fsmpc_real *thrust)
{
    fsmpc_real e[FSMPC_LIB_NX], mu[2], uc[3], F[3];
    fsmpc_real ca, sa, e5;
    const fsmpc_lib_entry *en;
    const fsmpc_scenario *s;
    uint32_t i;
    fsmpc_lib_status st = fsmpc_lib_error(h, x, thrust, e);
    if (st != FSMPC_LIB_OK) {
        return st;
    }
    en = h->entry;
    s = en->scenario;
    if (s->empc == NULL || s->M_inv == NULL) {
        return FSMPC_LIB_NOT_AVAILABLE;
    }
    st = fsmpc_rt_empc_mu(s->empc, e, mu);
    if (st != FSMPC_LIB_OK) {
        return st;
    }
    ca = FSMPC_COS(e[5]);
    sa = FSMPC_SIN(e[5]);
    e5 = e[4];
    /* (5.43): u = R(a)^-1 (mu, 0) + (0, f(e5), -k_w e5 / delta), f(e5) = (2 omega0 + e5) e5 r */
    uc[0] = ca * mu[0] + sa * mu[1];
    uc[1] = -sa * mu[0] + ca * mu[1] + ((fsmpc_real)2 * s->omega0 + e5) * e5 * s->radius;
    uc[2] = -en->k_w * e5 / en->delta;
    for (i = 0u; i < 3u; ++i) {              /* F = M^-1 u, M of eq. (4.15) */
        F[i] = s->M_inv[3u * i] * uc[0] + s->M_inv[3u * i + 1u] * uc[1] + s->M_inv[3u * i + 2u] * uc[2];
    }
    if (!fsmpc_lib_finite(F, 3u)) {
        return FSMPC_LIB_NONFINITE_INPUT;
    }
    return fsmpc_lib_thrust_out(h, F, thrust);
}
