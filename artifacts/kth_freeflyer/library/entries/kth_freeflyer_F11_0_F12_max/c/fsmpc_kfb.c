/*
 * fsmpc_kfb.c: orbit-centre model (eq. 4.9-4.10, 4.21), kappa_fb with truncation (5.2, Def. 10),
 * frame transforms (eq. 3.4, 4.3) and the kappa_fb entry point.
 *
 * Part of the hand-written fsmpc runtime (templates/runtime/ of the toolchain), copied verbatim
 * into every generated case package; do not edit a copy. C99, no allocation, no mutable state.
 */
#include "fsmpc_rt_util.h"

/* alpha to (-pi, pi]; |alpha| <= FSMPC_ALPHA_MAX (READINGS C1) */
fsmpc_status fsmpc_rt_wrap_angle(fsmpc_real alpha, fsmpc_real *wrapped)
{
    fsmpc_real r;
    if (wrapped == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    if (!isfinite(alpha) || FSMPC_FABS(alpha) > FSMPC_ALPHA_MAX) {
        return FSMPC_NONFINITE_INPUT;
    }
    /* fmod is exact; the result differs from the true remainder modulo 2 pi only by
     * (alpha / 2 pi) times the rounding of FSMPC_TWO_PI, less than one ulp of alpha */
    r = FSMPC_FMOD(alpha, FSMPC_TWO_PI);
    if (r > FSMPC_PI) {
        r -= FSMPC_TWO_PI;
    } else if (r <= -FSMPC_PI) {
        r += FSMPC_TWO_PI;
    }
    *wrapped = r;
    return FSMPC_OK;
}

fsmpc_status fsmpc_rt_centre_state(const fsmpc_scenario *s, const fsmpc_real x[6], fsmpc_real c[6])
{
    fsmpc_real out[6];
    fsmpc_real alpha, sa, ca;
    if (s == NULL || x == NULL || c == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    if (!fsmpc_rt_finite(x, 6)) {
        return FSMPC_NONFINITE_INPUT;
    }
    alpha = x[2] + s->frame_angle;
    sa = FSMPC_SIN(alpha);                   /* of alpha as given: the most accurate */
    ca = FSMPC_COS(alpha);
    out[0] = x[0] - s->radius * sa;          /* eq. (4.9-4.10) */
    out[1] = x[1] + s->radius * ca;
    out[2] = x[3] - x[5] * s->radius * ca;
    out[3] = x[4] - x[5] * s->radius * sa;
    out[4] = x[5];
    if (fsmpc_rt_wrap_angle(alpha, &out[5]) != FSMPC_OK || !fsmpc_rt_finite(out, 6)) {
        return FSMPC_NONFINITE_INPUT;
    }
    fsmpc_rt_copy(c, out, 6);
    return FSMPC_OK;
}

fsmpc_status fsmpc_rt_error_state(const fsmpc_scenario *s, const fsmpc_real c[6], const fsmpc_real ref[4],
                                  fsmpc_real e[6])
{
    static const fsmpc_real zero[4] = {0, 0, 0, 0};
    const fsmpc_real *r = (ref != NULL) ? ref : zero;
    fsmpc_real out[6];
    if (s == NULL || c == NULL || e == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    if (!fsmpc_rt_finite(c, 6) || !fsmpc_rt_finite(r, 4)) {
        return FSMPC_NONFINITE_INPUT;
    }
    out[0] = c[0] - r[0];                    /* eq. (4.21) */
    out[1] = c[1] - r[1];
    out[2] = c[2] - r[2];
    out[3] = c[3] - r[3];
    out[4] = c[4] - s->omega0;
    if (fsmpc_rt_wrap_angle(c[5], &out[5]) != FSMPC_OK || !fsmpc_rt_finite(out, 6)) {
        return FSMPC_NONFINITE_INPUT;
    }
    fsmpc_rt_copy(e, out, 6);
    return FSMPC_OK;
}

fsmpc_status fsmpc_rt_truncate(const fsmpc_scenario *s, const fsmpc_real F[3], fsmpc_real F_trunc[3],
                               fsmpc_real *gamma)
{
    fsmpc_real out[3], g;
    int32_t j;
    if (s == NULL || F == NULL || F_trunc == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    if (!fsmpc_rt_finite(F, 3)) {
        return FSMPC_NONFINITE_INPUT;
    }
    g = fsmpc_rt_truncation_factor(s->U_A, s->U_b, s->u_rows, 3, F);     /* Def. 10 */
    if (!(g > (fsmpc_real)0)) {
        return FSMPC_NONFINITE_INPUT;
    }
    for (j = 0; j < 3; ++j) {
        out[j] = g * F[j];
    }
    fsmpc_rt_copy(F_trunc, out, 3);
    if (gamma != NULL) {
        *gamma = g;
    }
    return FSMPC_OK;
}

fsmpc_status fsmpc_rt_kappa_fb(const fsmpc_scenario *s, const fsmpc_real e[6], const fsmpc_real chi_ddot[2],
                               fsmpc_real F[3], fsmpc_real u[3], fsmpc_real *gamma)
{
    static const fsmpc_real zero[2] = {0, 0};
    const fsmpc_real *a = (chi_ddot != NULL) ? chi_ddot : zero;
    fsmpc_real uu[3], Fr[3], Ft[3], g;
    fsmpc_status st;
    int32_t i;
    if (s == NULL || e == NULL || F == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    if (!fsmpc_rt_finite(e, 6) || !fsmpc_rt_finite(a, 2)) {
        return FSMPC_NONFINITE_INPUT;
    }
    fsmpc_rt_kfb_force(s->omega0, s->radius, s->K, s->M_inv, e, a, uu, Fr);     /* eq. (5.2), (4.19) */
    st = fsmpc_rt_truncate(s, Fr, Ft, &g);
    if (st != FSMPC_OK) {
        return st;
    }
    for (i = 0; i < 3; ++i) {
        uu[i] = g * uu[i];
    }
    if (!fsmpc_rt_finite(uu, 3)) {
        return FSMPC_NONFINITE_INPUT;
    }
    fsmpc_rt_copy(F, Ft, 3);
    if (u != NULL) {
        fsmpc_rt_copy(u, uu, 3);
    }
    if (gamma != NULL) {
        *gamma = g;
    }
    return FSMPC_OK;
}

fsmpc_status fsmpc_rt_local_to_body(const fsmpc_scenario *s, const fsmpc_real F_local[3], fsmpc_real F_body[3])
{
    fsmpc_real sum[3], out[3];
    int32_t i, j;
    if (s == NULL || F_local == NULL || F_body == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    if (!fsmpc_rt_finite(F_local, 3)) {
        return FSMPC_NONFINITE_INPUT;
    }
    for (j = 0; j < 3; ++j) {
        sum[j] = F_local[j] + s->F_virt_local[j];
    }
    for (i = 0; i < 3; ++i) {                /* T' (F_local + F_virt_local), eq. (4.3) */
        out[i] = (fsmpc_real)0;
        for (j = 0; j < 3; ++j) {
            out[i] += s->T[j * 3 + i] * sum[j];
        }
    }
    if (!fsmpc_rt_finite(out, 3)) {
        return FSMPC_NONFINITE_INPUT;
    }
    fsmpc_rt_copy(F_body, out, 3);
    return FSMPC_OK;
}

fsmpc_status fsmpc_rt_thrust_resultant(const fsmpc_scenario *s, const fsmpc_real *thrust, fsmpc_real F_body[3])
{
    fsmpc_real out[3];
    int32_t i, j, n;
    if (s == NULL || thrust == NULL || F_body == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    n = s->n_thrusters;
    if (n < 1 || n > FSMPC_MAX_THRUSTERS) {
        return FSMPC_CORRUPT_TABLE;
    }
    if (!fsmpc_rt_finite(thrust, n)) {
        return FSMPC_NONFINITE_INPUT;
    }
    for (i = 0; i < 3; ++i) {                /* D f, eq. (3.4) */
        out[i] = (fsmpc_real)0;
        for (j = 0; j < n; ++j) {
            out[i] += s->D[i * n + j] * thrust[j];
        }
    }
    if (!fsmpc_rt_finite(out, 3)) {
        return FSMPC_NONFINITE_INPUT;
    }
    fsmpc_rt_copy(F_body, out, 3);
    return FSMPC_OK;
}

fsmpc_status fsmpc_rt_evaluate_kfb(const fsmpc_scenario *s, const fsmpc_real x[6], const fsmpc_real ref[6],
                                   fsmpc_real e[6], fsmpc_real F_local[3], fsmpc_real *gamma,
                                   fsmpc_real F_body[3], fsmpc_real *thrust)
{
    fsmpc_real c[6], ee[6], Fl[3], g, Fb[3], th[FSMPC_MAX_THRUSTERS];
    fsmpc_status st;
    if (s == NULL || x == NULL || e == NULL || F_local == NULL || gamma == NULL || F_body == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    if (ref != NULL && !fsmpc_rt_finite(ref, 6)) {
        return FSMPC_NONFINITE_INPUT;
    }
    st = fsmpc_rt_centre_state(s, x, c);
    if (st == FSMPC_OK) {
        st = fsmpc_rt_error_state(s, c, ref, ee);
    }
    if (st == FSMPC_OK) {
        st = fsmpc_rt_kappa_fb(s, ee, (ref != NULL) ? ref + 4 : NULL, Fl, NULL, &g);
    }
    if (st == FSMPC_OK) {
        st = fsmpc_rt_local_to_body(s, Fl, Fb);
    }
    if (st == FSMPC_OK && thrust != NULL) {
        st = fsmpc_rt_allocate(s, Fb, th);
    }
    if (st != FSMPC_OK) {
        return st;
    }
    fsmpc_rt_copy(e, ee, 6);
    fsmpc_rt_copy(F_local, Fl, 3);
    *gamma = g;
    fsmpc_rt_copy(F_body, Fb, 3);
    if (thrust != NULL) {
        fsmpc_rt_copy(thrust, th, s->n_thrusters);
    }
    return FSMPC_OK;
}
