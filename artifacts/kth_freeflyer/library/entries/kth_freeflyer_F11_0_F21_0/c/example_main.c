/*
 * example_main.c: closed loop of kappa_fb on the plant model (3.2), then the terminal
 * ingredients and the eMPC of the case, through the runtime API (fsmpc_runtime.h) and the
 * case's scenario description (example_case.h names it).
 *
 * Part of the hand-written fsmpc runtime (templates/runtime/ of the toolchain), copied verbatim
 * into every generated case package; do not edit a copy. Not part of the flight code.
 *
 * The controller runs every EXAMPLE_DELTA s (zero-order hold); the plant is integrated by RK4
 * with EXAMPLE_SUBSTEPS steps per sample; the resultant applied to the plant is D f of the
 * allocated thruster forces f (stuck thrusters included). Prints the final error state. Then,
 * on the final error state e (near the origin, so inside the terminal sets) and on
 * e + (2, -1.5, 0.3, 0.2, 0.05, 0) (m, m, m/s, m/s, rad/s, rad; outside them), it evaluates
 * kappa1's and kappa2's terminal set membership and terminal cost and the eMPC control
 * mu(e1..e4), where the case has them, and prints every status and result. Exit status 0
 * unless a call returned an error on a finite input.
 */
#include <stdio.h>
#include "example_case.h"

#define EXAMPLE_SUBSTEPS 10
#ifndef EXAMPLE_STEPS
#define EXAMPLE_STEPS 1200                 /* samples of EXAMPLE_DELTA (-DEXAMPLE_STEPS=... for long runs) */
#endif

/* plant (3.2): x = (x1, y1, alpha, x2, y2, omega), F = body-frame resultant (N, N, N m) */
static void example_rhs(const fsmpc_real x[6], const fsmpc_real F[3], fsmpc_real dx[6])
{
    const fsmpc_real ca = FSMPC_COS(x[2]), sa = FSMPC_SIN(x[2]);
    dx[0] = x[3];
    dx[1] = x[4];
    dx[2] = x[5];
    dx[3] = (ca * F[0] - sa * F[1]) / EXAMPLE_MASS;
    dx[4] = (sa * F[0] + ca * F[1]) / EXAMPLE_MASS;
    dx[5] = F[2] / EXAMPLE_INERTIA;
}

static void example_rk4(fsmpc_real x[6], const fsmpc_real F[3], fsmpc_real h)
{
    fsmpc_real k1[6], k2[6], k3[6], k4[6], t[6];
    int i;
    example_rhs(x, F, k1);
    for (i = 0; i < 6; ++i) {
        t[i] = x[i] + (fsmpc_real)0.5 * h * k1[i];
    }
    example_rhs(t, F, k2);
    for (i = 0; i < 6; ++i) {
        t[i] = x[i] + (fsmpc_real)0.5 * h * k2[i];
    }
    example_rhs(t, F, k3);
    for (i = 0; i < 6; ++i) {
        t[i] = x[i] + h * k3[i];
    }
    example_rhs(t, F, k4);
    for (i = 0; i < 6; ++i) {
        x[i] += h / (fsmpc_real)6 * (k1[i] + (fsmpc_real)2 * k2[i] + (fsmpc_real)2 * k3[i] + k4[i]);
    }
}

static int example_report(const char *what, fsmpc_status st, int32_t inside, fsmpc_real value)
{
    if (st == FSMPC_OK) {
        printf("  %s: status 0, inside %d, value %.6e\n", what, (int)inside, (double)value);
    } else {
        printf("  %s: status %d%s\n", what, (int)st, (st == FSMPC_OUTSIDE_PARTITION) ? " (outside the partition)" : "");
    }
    return st != FSMPC_OK && st != FSMPC_OUTSIDE_PARTITION;
}

/* one controller's terminal set membership (its status st, inside, margin) and terminal cost at e;
 * the number of calls that returned an error */
static int example_ingredients(const char *set_what, const char *cost_what, fsmpc_status st, int32_t inside,
                               fsmpc_real margin, const fsmpc_terminal_cost *tc, const fsmpc_real e[6])
{
    fsmpc_real cost = 0;
    const int bad = example_report(set_what, st, inside, margin);
    st = fsmpc_rt_terminal_cost(tc, e, &cost);
    return bad + example_report(cost_what, st, -1, cost);
}

/* terminal ingredients and eMPC on e and on e + offset; 0 unless a call returned an error */
static int example_terminal(const fsmpc_scenario *s, const fsmpc_real e[6])
{
    static const fsmpc_real offset[6] = {(fsmpc_real)2, (fsmpc_real)-1.5, (fsmpc_real)0.3, (fsmpc_real)0.2,
                                         (fsmpc_real)0.05, (fsmpc_real)0};
    fsmpc_real ee[6], margin, mu[2];
    int32_t inside;
    fsmpc_status st;
    int k, i, bad = 0;
    for (k = 0; k < 2; ++k) {
        for (i = 0; i < 6; ++i) {
            ee[i] = (k == 0) ? e[i] : e[i] + offset[i];
        }
        printf("%s error state:\n", (k == 0) ? "final" : "final + offset");
        if (s->kappa1 != NULL) {
            inside = -1;
            st = fsmpc_rt_kappa1_in_terminal_set(s->kappa1, ee, &inside, &margin);
            bad += example_ingredients("kappa1 terminal set (margin)", "kappa1 terminal cost", st, inside, margin,
                                       &s->kappa1->cost, ee);
        }
        if (s->kappa2 != NULL) {
            inside = -1;
            st = fsmpc_rt_kappa2_in_terminal_set(s->kappa2, ee, &inside, &margin);
            bad += example_ingredients("kappa2 terminal set (margin)", "kappa2 terminal cost", st, inside, margin,
                                       &s->kappa2->cost, ee);
        }
        if (s->empc != NULL) {
            st = fsmpc_rt_empc_mu(s->empc, ee, mu);
            bad += example_report("eMPC mu1", st, -1, mu[0]);
            if (st == FSMPC_OK) {
                printf("  eMPC mu2 %.6e m/s^2\n", (double)mu[1]);
            }
        }
    }
    return bad != 0;
}

int main(void)
{
    const fsmpc_scenario *s = EXAMPLE_SCENARIO;
    /* start 1 m / -0.5 m away from the orbit centre's target, at rest, rotated by 0.3 rad */
    fsmpc_real x[6] = {(fsmpc_real)1, (fsmpc_real)-0.5, (fsmpc_real)0.3, (fsmpc_real)0, (fsmpc_real)0, (fsmpc_real)0};
    const fsmpc_real h = EXAMPLE_DELTA / (fsmpc_real)EXAMPLE_SUBSTEPS;
    fsmpc_real e[6], F_local[3], gamma, F_body[3], thrust[FSMPC_MAX_THRUSTERS], F[3], c[6], norm2 = 0;
    fsmpc_status st;
    int k, j, i;

    for (k = 0; k < EXAMPLE_STEPS; ++k) {
        st = fsmpc_rt_evaluate_kfb(s, x, NULL, e, F_local, &gamma, F_body, thrust);
        if (st == FSMPC_OK) {
            st = fsmpc_rt_thrust_resultant(s, thrust, F);
        }
        if (st != FSMPC_OK) {
            printf("%s: step %d: status %d\n", EXAMPLE_CASE_NAME, k, (int)st);
            return 1;
        }
        for (j = 0; j < EXAMPLE_SUBSTEPS; ++j) {
            example_rk4(x, F, h);
        }
    }
    if (fsmpc_rt_centre_state(s, x, c) != FSMPC_OK || fsmpc_rt_error_state(s, c, NULL, e) != FSMPC_OK) {
        printf("%s: final state is not finite\n", EXAMPLE_CASE_NAME);
        return 1;
    }
    for (i = 0; i < 5; ++i) {
        norm2 += e[i] * e[i];
    }
    printf("%s (%s): after %d steps of %g s\n", EXAMPLE_CASE_NAME, FSMPC_REAL_IS_FLOAT ? "float" : "double",
           EXAMPLE_STEPS, (double)EXAMPLE_DELTA);
    printf("final error e1..e5 = %.6e %.6e %.6e %.6e %.6e\n", (double)e[0], (double)e[1], (double)e[2],
           (double)e[3], (double)e[4]);
    printf("final |e1..e5|^2 = %.6e\n", (double)norm2);
    printf("final alpha = %.9e rad (wrapped to (-pi, pi]), body angle x[2] = %.9e rad\n", (double)e[5], (double)x[2]);
    return example_terminal(s, e);
}
