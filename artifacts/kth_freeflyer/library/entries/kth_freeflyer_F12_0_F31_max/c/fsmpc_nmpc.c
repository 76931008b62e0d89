/**
 * @file fsmpc_nmpc.c
 * @brief The NMPC (5.12) runtime's entry points: data checks, kappa_fb, one solve, one step with the
 *        fallback chain, the plan (READINGS N1, N7). The iterations are in fsmpc_nmpc_ip.c.
 */
#include "fsmpc_nmpc_kkt.h"

static int finite_all(const fsmpc_real *v, size_t n)
{
    return fsmpc_rt_finite(v, (int32_t)n);             /* n <= 4 FSMPC_NMPC_MAX_ROWS */
}

/* the value term (READINGS N9): the closed-loop cost of a separable one-axis law table, a finite
 * positive scale, a bound on the piece solves; without it scale 0 and one solve. The path data
 * are checked where they are used (fsmpc_rt_empc_path_cost), not here. */
static int value_ok(const fsmpc_nmpc_data *d)
{
    const fsmpc_empc_path *p = d->value_path;
    if (p == NULL) {
        return d->value_scale == 0 && d->max_region_solves == 1;
    }
    return p->table != NULL && p->table->separable == 1 && p->table->nx == 2 && p->table->nu == 1 &&
           p->P != NULL && isfinite(d->value_scale) && d->value_scale > 0 && d->max_region_solves >= 1 &&
           d->max_region_solves <= FSMPC_NMPC_REGION_SOLVE_LIMIT;
}

static int data_ok(const fsmpc_nmpc_data *d, fsmpc_nmpc_layout *l)
{
    const fsmpc_real sc[] = {d->delta, d->mass, d->omega0, d->radius, d->e5_abs, d->beta, d->e5_max,
                             d->tol, d->mu_warm};
    if (d->version != FSMPC_NMPC_VERSION || !fsmpc_nmpc_layout_of(d, l) || d->U_A == NULL ||
        d->U_b == NULL || d->max_iter < 1 || d->max_iter > FSMPC_NMPC_ITER_LIMIT ||
        d->max_iter_cold < 1 || d->max_iter_cold > FSMPC_NMPC_ITER_LIMIT) {
        return 0;
    }
    if (!finite_all(sc, sizeof sc / sizeof sc[0]) || !(d->delta > 0) || !(d->tol > 0) || !(d->mu_warm > 0) ||
        !finite_all(d->M, 9) || !finite_all(d->M_inv, 9) || !finite_all(d->Q_e, 25) ||
        !finite_all(d->Q_u, 9) || !finite_all(d->kfb, 3) || !finite_all(d->W, 25) ||
        !finite_all(d->e5_poly, 3) || !finite_all(d->U_A, 3 * (size_t)d->u_rows) ||
        !finite_all(d->U_b, (size_t)d->u_rows)) {
        return 0;
    }
    if (!value_ok(d)) {
        return 0;
    }
    if (d->terminal_kind == FSMPC_NMPC_ELLIPSOID) {
        return d->beta > 0 && finite_all(d->P, 25);
    }
    return d->terminal_kind == FSMPC_NMPC_POLYTOPE_INTERVAL && d->terminal_rows > 0 && d->T_A != NULL &&
           d->T_b != NULL && finite_all(d->T_A, 4 * (size_t)d->terminal_rows) &&
           finite_all(d->T_b, (size_t)d->terminal_rows) && d->e5_max > 0;
}

size_t fsmpc_nmpc_work_len(const fsmpc_nmpc_data *d)
{
    fsmpc_nmpc_layout l;
    if (d == NULL || !data_ok(d, &l)) {
        return 0;
    }
    return l.total;
}

void fsmpc_nmpc_reset(fsmpc_nmpc_memory *mem)
{
    if (mem != NULL) {
        mem->has_plan = 0;
        mem->plan_age = 0;
    }
}

void fsmpc_nmpc_kfb_truncated(const fsmpc_nmpc_data *d, const fsmpc_real e[6], const fsmpc_real chi_ddot[2],
                                  fsmpc_real F[3])
{
    const fsmpc_real *k = d->kfb;
    const fsmpc_real K[15] = {k[0], 0, k[1], 0, 0, 0, k[0], 0, k[1], 0, 0, 0, 0, 0, k[2]};   /* (5.3) */
    fsmpc_real u[3], gamma;
    int i;
    fsmpc_rt_kfb_force(d->omega0, d->radius, K, d->M_inv, e, chi_ddot, u, F);           /* (5.2) */
    gamma = fsmpc_rt_truncation_factor(d->U_A, d->U_b, d->u_rows, 3, F);               /* Def. 10 */
    for (i = 0; i < 3; ++i) {
        F[i] *= gamma;
    }
}

fsmpc_status fsmpc_nmpc_kappa_fb(const fsmpc_nmpc_data *d, const fsmpc_real e[FSMPC_NMPC_NX],
                                 const fsmpc_real chi_ddot[2], fsmpc_real F[FSMPC_NMPC_NU])
{
    fsmpc_nmpc_layout l;
    fsmpc_real out[3];
    if (d == NULL || e == NULL || chi_ddot == NULL || F == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    if (!data_ok(d, &l)) {
        return FSMPC_NMPC_BAD_DATA;
    }
    if (!finite_all(e, 6) || !finite_all(chi_ddot, 2)) {
        return FSMPC_NONFINITE_INPUT;
    }
    fsmpc_nmpc_kfb_truncated(d, e, chi_ddot, out);
    if (!finite_all(out, 3)) {
        return FSMPC_NONFINITE_INPUT;
    }
    fsmpc_rt_copy(F, out, 3);
    return FSMPC_OK;
}

static int args_ok(const fsmpc_nmpc_data *d, const fsmpc_real *e, const fsmpc_real *acc,
                   const fsmpc_nmpc_memory *mem, const fsmpc_real *work, const fsmpc_nmpc_info *info)
{
    return d != NULL && e != NULL && acc != NULL && mem != NULL && work != NULL && info != NULL;
}

static void info_clear(fsmpc_nmpc_info *info)
{
    info->solver = FSMPC_NMPC_NOT_RUN;
    info->source = FSMPC_NMPC_FROM_NOTHING;
    info->iterations = 0;
    info->cold = 0;
    info->regularised = 0;
    info->cost = 0;
    info->kkt_stationarity = 0;
    info->kkt_equality = 0;
    info->kkt_inequality = 0;
    info->kkt_complementarity = 0;
    info->region_solves = 0;
    info->path_steps[0] = -1;
    info->path_steps[1] = -1;
}

static void store_plan_inputs(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w,
                              const fsmpc_real *acc)
{
    size_t k;
    for (k = 0; k < (size_t)l->N; ++k) {
        fsmpc_nmpc_model_input(d, w[l->X + 6 * k + 5], w + l->U + 3 * k, acc + 2 * k, w + l->FP + 3 * k);
    }
}

#define NMPC_PIECES (2 * FSMPC_EMPC_PIECE_LEN(2) + 2)  /* the value term's reals in the work array */

/* one solve from ``guess``; with a value term its pieces are first computed at the warm guess'
 * terminal state (a cold solve keeps the pieces of the last solve: zero before any) */
static int first_solve(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w, const fsmpc_real *e,
                       const fsmpc_real *acc, int guess, fsmpc_nmpc_info *info)
{
    if (d->value_path != NULL) {
        const int warm = guess == FSMPC_NMPC_GUESS_WARM;
        const size_t off = l->X + 6 * (size_t)l->N;     /* warm: the unshifted e_N */
        fsmpc_real *rg = w + l->RG;
        if (warm ? fsmpc_nmpc_value_pieces(d, w + off, rg) != 0 : !fsmpc_nmpc_value_pieces_ok(d, rg)) {
            return FSMPC_NMPC_CORRUPT;
        }
    }
    return fsmpc_nmpc_ip_solve(d, l, w, e, acc, guess, info);
}

static int same_pieces(const fsmpc_real *a, const fsmpc_real *b)
{
    int i;
    for (i = 0; i < NMPC_PIECES; ++i) {
        if (a[i] != b[i]) {
            return 0;
        }
    }
    return 1;
}

/* READINGS N9: re-solve from the solution with the pieces of its terminal state until they are
 * the pieces used, a piece pair repeats, or max_region_solves solves were made */
static int region_consistent(const fsmpc_nmpc_data *d, const fsmpc_nmpc_layout *l, fsmpc_real *w,
                             const fsmpc_real *e, const fsmpc_real *acc, fsmpc_nmpc_info *info)
{
    fsmpc_real seen[NMPC_PIECES * FSMPC_NMPC_REGION_SOLVE_LIMIT], nr[NMPC_PIECES], *rg = w + l->RG;
    int n = 0, k, st = FSMPC_NMPC_SOLVED, again = 1;
    while (again && st == FSMPC_NMPC_SOLVED) {
        fsmpc_rt_copy(seen + NMPC_PIECES * n, rg, NMPC_PIECES);
        ++n;
        if (fsmpc_nmpc_value_pieces(d, w + l->X + 6 * (size_t)l->N, nr) != 0) {
            return FSMPC_NMPC_CORRUPT;
        }
        again = !same_pieces(nr, rg);
        for (k = 0; k < n && again; ++k) {
            again = !same_pieces(seen + NMPC_PIECES * k, nr);
        }
        if (again && n >= d->max_region_solves) {
            return FSMPC_NMPC_MAX_ITER;                 /* pieces still changing: not piece-consistent */
        }
        if (again) {
            fsmpc_rt_copy(rg, nr, NMPC_PIECES);
            info->region_solves += 1;
            st = fsmpc_nmpc_ip_solve(d, l, w, e, acc, FSMPC_NMPC_GUESS_RESUME, info);
        }
    }
    info->path_steps[0] = (int)rg[NMPC_PIECES - 2];
    info->path_steps[1] = (int)rg[NMPC_PIECES - 1];
    return st;
}

fsmpc_status fsmpc_nmpc_solve(const fsmpc_nmpc_data *d, const fsmpc_real e[FSMPC_NMPC_NX],
                              const fsmpc_real *chi_ddot, int cold, fsmpc_nmpc_memory *mem,
                              fsmpc_real *work, size_t work_len, fsmpc_real F[FSMPC_NMPC_NU],
                              fsmpc_nmpc_info *info)
{
    fsmpc_nmpc_layout l;
    int st, guess, backed_up = 0;
    size_t i;
    if (info != NULL) {
        info_clear(info);
    }
    if (!args_ok(d, e, chi_ddot, mem, work, info)) {
        return FSMPC_NULL_ARGUMENT;
    }
    if (!data_ok(d, &l) || work_len < l.total) {
        return FSMPC_NMPC_BAD_DATA;
    }
    if (!finite_all(e, 6) || !finite_all(chi_ddot, 2 * (size_t)l.N)) {
        return FSMPC_NONFINITE_INPUT;
    }
    st = FSMPC_NMPC_MAX_ITER;
    if (cold && mem->has_plan) {                         /* a forced cold solve keeps the plan if it fails */
        fsmpc_rt_copy(work + l.BK, work, (int32_t)l.plan_end);
        backed_up = 1;
    }
    if (!cold && mem->has_plan) {
        st = first_solve(d, &l, work, e, chi_ddot, FSMPC_NMPC_GUESS_WARM, info);
        backed_up = st != FSMPC_NMPC_CORRUPT;           /* the warm start backed the shifted plan up in BK */
    }
    for (guess = FSMPC_NMPC_GUESS_KAPPA_FB; guess <= FSMPC_NMPC_GUESS_NOMINAL && st != FSMPC_NMPC_SOLVED &&
                                            st != FSMPC_NMPC_CORRUPT; ++guess) {
        info->cold = 1;                                  /* cold: the kappa_fb rollout, then ub = 0 */
        st = first_solve(d, &l, work, e, chi_ddot, guess, info);
    }
    if (st == FSMPC_NMPC_SOLVED && d->value_path != NULL) {
        st = region_consistent(d, &l, work, e, chi_ddot, info);
    }
    if (st == FSMPC_NMPC_CORRUPT) {                      /* law table or path data read: corrupted */
        if (backed_up) {
            fsmpc_rt_copy(work, work + l.BK, (int32_t)l.plan_end);
        }
        info->solver = FSMPC_NMPC_NOT_RUN;
        return FSMPC_NMPC_BAD_DATA;
    }
    info->solver = st;
    if (st == FSMPC_NMPC_SOLVED) {
        store_plan_inputs(d, &l, work, chi_ddot);
        mem->has_plan = 1;
        mem->plan_age = 0;
        if (F != NULL) {
            for (i = 0; i < 3; ++i) {
                F[i] = work[l.FP + i];
            }
        }
    } else if (backed_up) {                              /* keep the (shifted) plan for the next warm start */
        fsmpc_rt_copy(work, work + l.BK, (int32_t)l.plan_end);
    }
    return FSMPC_OK;
}

fsmpc_status fsmpc_nmpc_step(const fsmpc_nmpc_data *d, const fsmpc_real e[FSMPC_NMPC_NX],
                             const fsmpc_real *chi_ddot, fsmpc_nmpc_memory *mem, fsmpc_real *work,
                             size_t work_len, fsmpc_real F[FSMPC_NMPC_NU], fsmpc_nmpc_info *info)
{
    fsmpc_nmpc_layout l;
    const int had_plan = mem != NULL && mem->has_plan;
    fsmpc_status st;
    int i;
    if (F == NULL) {
        if (info != NULL) {
            info_clear(info);
        }
        return FSMPC_NULL_ARGUMENT;
    }
    st = fsmpc_nmpc_solve(d, e, chi_ddot, 0, mem, work, work_len, F, info);
    if (st != FSMPC_OK) {
        return st;
    }
    if (info->solver == FSMPC_NMPC_SOLVED) {
        info->source = FSMPC_NMPC_FROM_SOLUTION;
        return FSMPC_OK;
    }
    (void)fsmpc_nmpc_layout_of(d, &l);
    mem->plan_age += 1;                                  /* READINGS S.4: previous plan, then kappa_fb */
    if (had_plan && mem->plan_age < l.N) {
        for (i = 0; i < 3; ++i) {
            F[i] = work[l.FP + 3 * (size_t)mem->plan_age + (size_t)i];
        }
        info->source = FSMPC_NMPC_FROM_PLAN;
        return FSMPC_OK;
    }
    info->source = FSMPC_NMPC_FROM_KAPPA_FB;
    return fsmpc_nmpc_kappa_fb(d, e, chi_ddot, F);
}

fsmpc_status fsmpc_nmpc_plan(const fsmpc_nmpc_data *d, const fsmpc_nmpc_memory *mem,
                             const fsmpc_real *work, size_t work_len, fsmpc_real *e_plan,
                             fsmpc_real *F_plan)
{
    fsmpc_nmpc_layout l;
    size_t i;
    if (d == NULL || mem == NULL || work == NULL || e_plan == NULL || F_plan == NULL) {
        return FSMPC_NULL_ARGUMENT;
    }
    if (!data_ok(d, &l) || work_len < l.total || !mem->has_plan || mem->plan_age != 0) {
        return FSMPC_NMPC_BAD_DATA;
    }
    for (i = 0; i < 6 * ((size_t)l.N + 1); ++i) {
        e_plan[i] = work[l.X + i];
    }
    for (i = 0; i < 3 * (size_t)l.N; ++i) {
        F_plan[i] = work[l.FP + i];
    }
    return FSMPC_OK;
}
