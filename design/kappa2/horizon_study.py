"""The eMPC horizon N_hat that makes kappa2's NMPC feasible from Sec. 6.2's start (READINGS K2.10).

Two tools:

controllable_sets_2d   (design/kappa2/controllable_sets.py) The feasible set of the one-axis eMPC (5.42) for EVERY horizon 0..N_max, by the
    backward recursion S_0 = X_t (the LQR output-admissible set), S_k = X ∩ Pre(S_{k-1}),
    Pre(S) = A^-1 (S (+) (-B U)) (A is invertible). This is exactly the mpQP's feasible set (state
    constraints on x_0..x_{N-1}, input constraints, terminal set) without computing the partition,
    so it costs milliseconds per horizon and also cross-checks the partition's X_t,1.

smallest_horizon       The smallest N_hat for which the NMPC (5.12) with horizon N (kappa2's, 20) and
    the terminal set X_term(N_hat) = X_t,1(N_hat) x X_t,2 is feasible from e0. X_t,1(N_hat) grows
    with N_hat (the terminal set is control invariant, so S_{k-1} ⊆ S_k), hence feasibility is
    monotone and a bisection finds the threshold. Feasibility is decided by the NMPC's own phase-1
    problem (design/nmpc.py: min sigma with the terminal constraint relaxed by sigma, from the
    kappa_fb and the zero-input rollouts, IPOPT), and every "feasible" answer is verified by rolling
    the phase-1 inputs out on orbit_model.euler_step (F in U at every step, e_N in X_term).
    An "infeasible" answer is IPOPT's local judgement (reported with its sigma).

A necessary condition (the quick filter of the issue) is evaluated too: X_t,1 must contain a state
that some input sequence reaches from e0 in N steps. The naive filter "X_t,1 contains (5, 0.1) per
axis" can never hold with the ±5 position box: the eMPC's state constraint on x_1 fails
(5 + delta 0.1 > 5), so the NMPC must first move inwards during its N steps.
"""
from __future__ import annotations

import numpy as np

from design.errors import DesignError
from design.orbit.artifact import orbit_from_json
from design.geometry.polygons import polygon_hrep
from design.kappa2.controllable_sets import controllable_sets_2d


# --------------------------------------------------------------------------------------------
# NMPC feasibility from a start
# --------------------------------------------------------------------------------------------
def nmpc_feasibility(orbit_json, tuning, terminal_set, e0, horizon=None):
    """(feasible, sigma, verified) for the kappa2 NMPC (5.12) from e0 (6 entries), point stabilisation,
    no state box. `terminal_set` in the generic form; the cost is irrelevant for feasibility."""
    from design.orbit.kappa_fb import FeedbackGains
    from design.sim.nmpc import NMPC, NMPCData, SIGMA_TOL
    from design.orbit.orbit_model import euler_step
    from design.terminal.ingredients import terminal_set_constraints
    o = orbit_from_json(orbit_json)
    M, om, r, UA, Ub = o.M, o.omega0, o.radius, o.U_A, o.U_b
    N = int(horizon or tuning.k2_horizon)
    tc = {"W": np.zeros((5, 5)), "e5_abs": 0.0, "e5_poly": [0.0, 0.0, 0.0]}
    nd = NMPCData(horizon=N, Q_e=tuning.k2_Q_e, Q_u=tuning.k2_Q_u, delta=o.delta,
                  mass=o.mass, omega0=om, radius=r, M=M, U_A=UA, U_b=Ub,
                  terminal_cost=tc, terminal_set=terminal_set, gains=FeedbackGains(*o.gains))
    mpc = NMPC(nd)
    accs = np.zeros((N, 2))
    sigma, status, w = mpc.phase1(np.asarray(e0, float), accs)
    feasible = bool(w is not None and sigma <= SIGMA_TOL)
    verified = None
    if feasible:
        Ubar = w[6 * (N + 1):6 * (N + 1) + 3 * N].reshape(N, 3)     # F = u_bar (no nominal input)
        e = np.asarray(e0, float).copy()
        worst_u = np.inf
        for k in range(N):
            worst_u = min(worst_u, float(np.min(Ub - UA @ Ubar[k])))
            e = euler_step(e, Ubar[k], om, r, M, o.delta)
        worst_t = float(-np.max(terminal_set_constraints(terminal_set, e)))
        verified = {"input_margin": worst_u, "terminal_margin": worst_t, "e_N": e.tolist(), "F": Ubar.tolist(),
                    "ok": bool(worst_u >= -1e-7 and worst_t >= -1e-7)}
    return feasible, float(sigma) if np.isfinite(sigma) else None, verified


def phase1_from(orbit_json, terminal_set, e0, F0, horizon):
    """Independent local check: min sigma s.t. F_k in U, g_T(e_N) <= sigma on the Euler model
    (single shooting, IPOPT), started from the input sequence F0 (e.g. the feasible plan of the next
    larger N_hat). Returns sigma (> 0: the terminal set is not reached from this start)."""
    import casadi as ca
    from design.orbit.orbit_model import euler_step
    from design.terminal.ingredients import terminal_set_constraints
    o = orbit_from_json(orbit_json)
    M, om, r, dl, UA, Ub = o.M, o.omega0, o.radius, o.delta, o.U_A, o.U_b
    N = int(horizon)
    Fs = ca.SX.sym("F", 3, N)
    sig = ca.SX.sym("sigma")
    e = ca.DM(np.asarray(e0, float))
    g = []
    for k in range(N):
        g.append(ca.mtimes(ca.DM(UA), Fs[:, k]) - ca.DM(Ub))
        e = euler_step(e, Fs[:, k], om, r, M, dl)
    gT = terminal_set_constraints(terminal_set, e)
    ts = terminal_set
    scale = ca.DM(np.concatenate([np.asarray(ts["b"], float), [ts["e5_max"]] * 2]))
    g.append(gT / scale - sig)
    nlp = {"x": ca.vertcat(ca.vec(Fs), sig), "f": sig, "g": ca.vertcat(*g)}
    solver = ca.nlpsol("k2_phase1", "ipopt", nlp, {"ipopt.print_level": 0, "print_time": False,
                                                   "ipopt.sb": "yes", "ipopt.tol": 1e-10,
                                                   "ipopt.max_iter": 1000})
    x0 = np.concatenate([np.asarray(F0, float).reshape(-1), [1.0]])     # vec(Fs) = rows of F0
    res = solver(x0=x0, lbg=-np.inf, ubg=0.0, lbx=np.r_[np.full(3 * N, -np.inf), 0.0], ubx=np.inf)
    return float(res["x"][-1]), solver.stats()["return_status"]


def smallest_horizon(orbit_json, tuning, e0, n_lo=1, n_hi=None, progress=None):
    """Smallest eMPC horizon N_hat with the kappa2 NMPC feasible from e0 (module docstring).

    Returns a dict with N_hat, the per-horizon verdicts tried, and the cylinder/X_t,1 data."""
    from design.kappa2 import cylinder as cyl
    from design.kappa2.stage import empc_problem, product_polytope, separable, upstream_inputs, e1_reach
    up = upstream_inputs(orbit_json)
    t = tuning
    Abar, bbar = cyl.input_set_ucheck(up["A_U"], up["b_U"], up["M"], up["interpretation"])
    geom = cyl.InputGeometry(Abar, bbar, up["omega0"], up["radius"], up["delta"], t.k_w)
    cy = cyl.max_volume_cylinder(geom)
    if not separable(t.empc_Q, t.empc_R, t.empc_state_box, t.k2_Q_e[:4, :4], t.polygon_sides):
        raise DesignError("smallest_horizon: only the separable (square) eMPC is supported")
    prob, _ = empc_problem(up["delta"], t.empc_Q, t.empc_R, t.empc_state_box, t.polygon_sides,
                           cy["r_empc"], 1, "separable")
    from design.geometry.polygons import polygon_vertices
    Vt = polygon_vertices(*prob.terminal_set)
    Hx, hx = prob.state_constraints
    hu = prob.input_constraints[1]
    cache = {}

    def sets_upto(n):
        if len(cache.get("sets", [])) <= n:
            cache["sets"] = controllable_sets_2d(prob.A, prob.B, (-hu[1], hu[0]), Hx, hx, Vt, n)
        return cache["sets"][n]

    tried = {}

    def feasible(n):
        if n in tried:
            return tried[n]["feasible"]
        Aa, ba = polygon_hrep(sets_upto(n))
        A4, b4 = product_polytope(Aa, ba)
        ts = {"kind": "polytope_interval", "A": A4, "b": b4, "e5_max": cy["e5_max"]}
        ok, sigma, ver = nmpc_feasibility(orbit_json, t, ts, e0)
        ok = ok and bool(ver and ver["ok"])
        tried[n] = {"feasible": ok, "sigma": sigma, "verified": ver, "e1_reach": e1_reach(A4, b4), "ts": ts}
        if progress is not None:
            progress(f"N_hat = {n}: {'feasible' if ok else 'infeasible'} (sigma {sigma}, e1_reach "
                     f"{tried[n]['e1_reach']:.4f})")
        return ok

    lo = n_lo
    hi = n_hi or max(2 * lo, 16)
    while not feasible(hi):
        lo, hi = hi, 2 * hi
        if hi > 4000:
            raise DesignError("smallest_horizon: not feasible up to N_hat = 4000")
    if feasible(lo):
        hi = lo
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if feasible(mid):
            hi = mid
        else:
            lo = mid
    # confirm monotonicity locally, and re-test N_hat - 1 from N_hat's feasible plan (single shooting)
    for n in (hi - 2, hi - 1, hi + 1):
        if n >= 1:
            feasible(n)
    check = None
    if hi - 1 >= 1 and tried[hi]["verified"]:
        F0 = np.asarray(tried[hi]["verified"]["F"], float)
        sig, st = phase1_from(orbit_json, tried[hi - 1]["ts"], e0, F0, t.k2_horizon)
        check = {"N_hat_minus_1_sigma_from_N_hat_plan": sig, "status": st}
        if progress is not None:
            progress(f"N_hat - 1 = {hi - 1} from the N_hat plan: sigma {sig:.3g} ({st})")
    for v in tried.values():
        v.pop("ts", None)
    return {"N_hat": hi, "e0": list(map(float, e0)), "cylinder": {k: cy[k] for k in ("u3_max", "r_empc", "e5_max")},
            "tried": {int(k): v for k, v in sorted(tried.items())}, "independent_check": check}


def smallest_horizon_for_reach(orbit_json, tuning, reach, n_max=4000, progress=None):
    """Smallest eMPC horizon N_hat with e1_reach(X_t,1(N_hat)) >= reach (issue 11: the "5 m" set
    of Sec. 6.1 under the M.U reading). X_t,1(N_hat) is nested in N_hat (the terminal set is
    control invariant), so e1_reach is monotone: doubling, then bisection, on the exact sets of
    controllable_sets_2d. Returns {"N_hat", "reach", "tried": {N_hat: e1_reach}}."""
    from design.kappa2 import cylinder as cyl
    from design.kappa2.certificate import polygon_vertices
    from design.kappa2.stage import empc_problem, separable, upstream_inputs
    up = upstream_inputs(orbit_json)
    t = tuning
    if not separable(t.empc_Q, t.empc_R, t.empc_state_box, t.k2_Q_e[:4, :4], t.polygon_sides):
        raise DesignError("smallest_horizon_for_reach: only the separable (square) eMPC is supported")
    Abar, bbar = cyl.input_set_ucheck(up["A_U"], up["b_U"], up["M"], up["interpretation"])
    cy = cyl.max_volume_cylinder(cyl.InputGeometry(Abar, bbar, up["omega0"], up["radius"], up["delta"], t.k_w))
    prob, _ = empc_problem(up["delta"], t.empc_Q, t.empc_R, t.empc_state_box, t.polygon_sides,
                           cy["r_empc"], 1, "separable")
    hu = prob.input_constraints[1]
    tried, sets = {}, []

    def reach_of(n):
        nonlocal sets
        if n not in tried:
            if len(sets) <= n:
                sets = controllable_sets_2d(prob.A, prob.B, (-hu[1], hu[0]), *prob.state_constraints,
                                            polygon_vertices(*prob.terminal_set), max(n, 2 * len(sets)))
            tried[n] = axis_reach(sets[n])
            if progress is not None:
                progress(f"N_hat = {n}: e1_reach {tried[n]:.6f} m")
        return tried[n]

    lo, hi = 0, 1
    while reach_of(hi) < reach:
        lo, hi = hi, 2 * hi
        if hi > n_max:
            raise DesignError(f"smallest_horizon_for_reach: e1_reach < {reach} up to N_hat = {n_max}")
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if reach_of(mid) >= reach else (mid, hi)
    return {"N_hat": hi, "reach": float(reach), "e1_reach": tried[hi],
            "tried": {int(k): float(v) for k, v in sorted(tried.items())}}


def axis_reach(V):
    """Largest position p with (p, 0) in the convex polygon with vertices V (velocity 0)."""
    best = -np.inf
    n = len(V)
    for i in range(n):
        P, Q = V[i], V[(i + 1) % n]
        if P[1] == 0.0:
            best = max(best, float(P[0]))
        if (P[1] < 0.0) != (Q[1] < 0.0) and P[1] != Q[1]:
            best = max(best, float(P[0] + (Q[0] - P[0]) * (-P[1]) / (Q[1] - P[1])))
    return best
