"""kappa2 where no quadratic terminal cost decreases (READINGS K2.7, "Issue 11/14 (closed-loop terminal
cost)"): the closed-loop eMPC cost as the terminal cost, its exact certificate, its value by direct
simulation, and the NMPC's use of it; the committed long-horizon cases' horizon studies. The rest of
kappa2: tests/test_kappa2.py."""
import numpy as np
import pytest

from conftest import ROOT, cylinder_geometry, kappa2_orbit_data
from design.kappa2 import cylinder as cyl
from design.kappa2.stage import Kappa2Tuning, design_kappa2
from design.geometry.polygons import polygon_hrep, polygon_vertices
from design.kappa2.controllable_sets import controllable_sets_2d


# ------------------------------------------------------------------------------ no quadratic exists
@pytest.fixture(scope="module")
def coarse(appendix_b_orbit, appendix_b_tuning):
    """A coarse sampling time (delta = 1 s, N_hat = 10): no quadratic Lyapunov function exists along
    the eMPC loop (READINGS K2.7), so the closed-loop eMPC cost is the terminal cost."""
    up = dict(kappa2_orbit_data(appendix_b_orbit), delta=1.0)
    tu = Kappa2Tuning.from_case(appendix_b_tuning, empc_horizon=10, polygon_sides=4)
    with pytest.warns(UserWarning, match="no quadratic terminal cost"):
        d, part = design_kappa2(up, tu, n_samples=20000)
    return d, part, up


def _closed_loop(d, part):
    from design.empc.closed_loop import closed_loop_terminal
    from design.kappa2.stage import law_table_of
    return closed_loop_terminal(d["terminal_cost"], law_table_of(part))


def test_closed_loop_cost_used_and_certified_when_no_quadratic_decreases(coarse):
    d, _, _ = coarse
    pb, c, tc = d["P_bar"], d["certificate"], d["terminal_cost"]
    assert not pb["decrease_certified"] and pb["quadratic_lyapunov_margin_bound"] <= 0
    assert not pb["used_online"] and "terminal_cost_alternative" not in d
    assert tc["kind"] == "empc_closed_loop_cost" and tc["decrease_certified"]
    assert np.allclose(np.asarray(tc["W"])[:4], 0.0)
    assert tc["empc_cost_scale"] == pytest.approx(14.5 ** 2 * 0.1 / 10 * (1 + 1e-6), rel=1e-12)
    vc = d["terminal_cost_certificate"]
    assert vc["decrease"]["min_eig_outside_X_f"] >= 0 and vc["decrease"]["min_eig_in_X_f"] >= 0
    assert vc["invariance"]["min_relative_slack"] >= 0 and min(vc["terminal_set_margins"].values()) >= -1e-12
    path = vc["path"]
    assert 0 < path["sigma"] < 1 and path["T_max"] == tc["T_max"] >= 1
    floor = (path["eps_R"] + path["delta"]) / path["sigma"] + path["delta_V"]
    assert (1 - path["sigma"]) ** path["T_max"] * path["V_max"] + floor <= path["gamma_f"]
    assert (1 - path["sigma"]) ** (path["T_max"] - 1) * path["V_max"] + floor > path["gamma_f"]
    assert c["passed"] and set(c["must_hold"]) == {"input", "invariance", "located", "decrease",
                                                   "closed_loop_identity", "path_length"}
    assert all(c["violations"][k] == 0 for k in c["must_hold"])


def test_closed_loop_certificate_rejects_a_smaller_scale(coarse):
    """(5.58) from the identity needs the scale c: half of it makes D_out indefinite (the check can fail)."""
    from design.kappa2.closed_loop_cost import dare_residual, decrease_matrices
    d, part, _ = coarse
    prob, K = part.problem, np.asarray(d["empc"]["lqr_K"])
    lam, Qs = d["P_bar"]["lambda_q"], np.asarray(d["P_bar"]["Q_s"])
    c = d["terminal_cost"]["empc_cost_scale"]
    assert min(decrease_matrices(prob, K, dare_residual(prob, K), Qs, lam, c, 1e-6)) >= 0
    assert min(decrease_matrices(prob, K, dare_residual(prob, K), Qs, lam, 0.5 * c, 1e-6)) < -1e-3


def test_closed_loop_cost_by_direct_simulation(coarse):
    """Independent of the law table: J by simulating the partition's own region laws (linear scan)
    until X_f, at states of X_t,1; the table's J, its piece at x, the identity J(x) - J(x+) = l(x, u)
    and T <= T_max (also the sigma contraction of the certificate along the path)."""
    from design.mpqp.explorer import locate
    d, part, _ = coarse
    prob = part.problem
    cl = _closed_loop(d, part).cost
    Ht, ht = prob.terminal_set
    A, b = np.asarray(d["X_t1"]["axis"]["A"]), np.asarray(d["X_t1"]["axis"]["b"])
    rng = np.random.default_rng(3)
    X = rng.uniform([-5, -1.5], [5, 1.5], size=(3000, 2))
    X = X[np.all(X @ A.T <= b, axis=1)][:120]
    J, T, (H, f, c0), status = cl.evaluate(X)
    assert len(X) >= 100 and np.all(status == 0) and T.max() <= d["terminal_cost"]["T_max"] and T.max() > 0
    for x, Jt, Tt in zip(X, J, T):
        y, ref, k, margins = x.copy(), 0.0, 0, []
        while not np.all(Ht @ y <= ht):
            margins.append(float(np.max(Ht @ y - ht)))
            i = locate(part, y)
            assert i >= 0
            u = part.regions[i].u0(y)
            ref += y @ prob.Q @ y + u @ prob.R @ u
            y, k = prob.A @ y + prob.B @ u, k + 1
            assert k <= d["terminal_cost"]["T_max"]
        ref += y @ prob.P @ y
        # the table's merged law (13 digits) may enter X_f one step earlier where the path passes
        # within rounding of its boundary (then J differs by x'Res x only): T equal, or one less
        # with that state on the boundary
        assert Tt == k or (Tt == k - 1 and 0 < margins[-1] <= 1e-9 * max(1.0, float(np.abs(ht).max())))
        assert Jt == pytest.approx(ref, rel=1e-9)
    np.testing.assert_allclose(np.einsum("ki,kij,kj->k", X, H, X) + np.einsum("ki,ki->k", X, f) + c0, J, rtol=1e-11)
    assert np.all(np.linalg.eigvalsh(H) >= -1e-9 * np.abs(H).max())      # every piece is convex
    from design.empc.laws import table_evaluate
    u = table_evaluate(cl.table, X)[1]
    J1 = cl.cost(X @ prob.A.T + u @ prob.B.T)
    ell = np.einsum("ki,ij,kj->k", X, prob.Q, X) + np.einsum("ki,ij,kj->k", u, prob.R, u)
    np.testing.assert_allclose(J - J1, ell, rtol=1e-9, atol=1e-12 * J.max())


def test_closed_loop_cost_same_in_any_batch(coarse):
    """The certificate's batch (>= GRID_BATCH states: the StartGrid walk, no pieces, compact arrays)
    gives J, T and status bit for bit as small batches with pieces (the plain walk), and
    ClosedLoopTerminal.values as value per state."""
    from design.empc.closed_loop import GRID_BATCH
    from design.kappa2.certificate import sample_polytope
    d, part, _ = coarse
    term = _closed_loop(d, part)
    cl = term.cost
    A, b = np.asarray(d["X_t1"]["axis"]["A"]), np.asarray(d["X_t1"]["axis"]["b"])
    rng = np.random.default_rng(5)
    X = np.vstack([sample_polytope(A, b, GRID_BATCH, rng), rng.uniform([-6, -2], [6, 2], size=(200, 2))])
    J, T, pc, status = cl.evaluate(X, pieces=False)
    assert pc is None and len(X) >= GRID_BATCH and np.any(status == 1) and np.any(status == 0)
    parts = [cl.evaluate(X[k:k + 500]) for k in range(0, len(X), 500)]
    assert cl._grid is not None
    assert np.array_equal(J, np.concatenate([p[0] for p in parts]), equal_nan=True)
    assert np.array_equal(T, np.concatenate([p[1] for p in parts]))
    assert np.array_equal(status, np.concatenate([p[3] for p in parts]))
    E = np.column_stack([X[:40, 0], X[40:80, 0], X[:40, 1], X[40:80, 1]])
    ok = np.all(status[:80].reshape(2, 40) == 0, axis=0)
    assert np.allclose(term.values(E[ok]), [term.value(e) for e in E[ok]], rtol=1e-14, atol=0)


def test_nmpc_uses_closed_loop_cost_piece_consistently(coarse, appendix_b_orbit, appendix_b_tuning):
    """The NMPC with the closed-loop eMPC cost: the terminal state's piece is the one used, and the
    reported cost is the stage cost plus the true l_N."""
    from design.orbit.kappa_fb import FeedbackGains
    from design.sim.nmpc import NMPC, NMPCData
    from design.terminal.ingredients import terminal_cost
    d, part, up = coarse
    g = appendix_b_orbit["kappa_fb"]
    value = _closed_loop(d, part)
    t = appendix_b_tuning
    nd = NMPCData(horizon=4, Q_e=t.k2_Q_e, Q_u=t.k2_Q_u, delta=1.0, mass=float(appendix_b_orbit["robot"]["mass"]),
                  omega0=up["omega0"], radius=up["radius"], M=np.asarray(up["M"]), U_A=np.asarray(up["A_U"]),
                  U_b=np.asarray(up["b_U"]), terminal_cost=d["terminal_cost"], terminal_set=d["terminal_set"],
                  gains=FeedbackGains(float(g["k1"]), float(g["k2"]), float(g["k3"])), terminal_value=value)
    nmpc = NMPC(nd)
    e0 = np.array([1.0, -0.8, 0.05, 0.02, 0.01, 0.3])
    sol = nmpc.start(e0, np.zeros((4, 2)))
    eN = sol.e[-1]
    Qe, Qu = np.asarray(t.k2_Q_e), np.asarray(t.k2_Q_u)
    stage = sum(x[:5] @ Qe @ x[:5] + u @ Qu @ u for x, u in zip(sol.e[:-1], sol.u_bar))
    lN = terminal_cost(d["terminal_cost"], eN) + d["terminal_cost"]["empc_cost_scale"] * value.value(eN)
    assert sol.cost == pytest.approx(stage + lN, rel=1e-9, abs=1e-9)


# ------------------------------------------------------------------------------ appendix_b_5m
@pytest.mark.integration        # the committed appendix_b_5m case's horizon study (end to end) (pytest.ini)
def test_appendix_b_5m_horizon_is_the_bisection_result(appendix_b_orbit):
    """The case's N_hat is what the horizon study finds (not hand-picked): smallest N_hat with
    e1_reach >= 4.9 m; e1_reach at N_hat - 1 is below 4.9."""
    from design.case import load_case
    from design.kappa2.horizon_study import smallest_horizon_for_reach
    t = load_case(ROOT / "design" / "cases" / "appendix_b_5m.yaml").tuning
    res = smallest_horizon_for_reach(appendix_b_orbit, t, 4.9)
    assert res["N_hat"] == t.empc_horizon
    assert res["tried"][t.empc_horizon] >= 4.9 > res["tried"][t.empc_horizon - 1]


# ------------------------------------------------------------------------------ appendix_b_long
@pytest.mark.integration        # the committed appendix_b_long case's horizon threshold (end to end) (pytest.ini)
def test_appendix_b_long_horizon_threshold(appendix_b_orbit, appendix_b_tuning):
    """N_hat = 89 (design/cases/appendix_b_long.yaml) is feasible for the NMPC from c = (5, 5, 0.1, 0,
    0, 0), verified by an Euler rollout; N_hat = 88 is not (IPOPT phase 1)."""
    from design.case import load_case
    from design.kappa2.stage import empc_problem, product_polytope
    from design.kappa2.horizon_study import nmpc_feasibility
    long = load_case(ROOT / "design" / "cases" / "appendix_b_long.yaml").tuning
    assert long.empc_horizon == 89
    g = cylinder_geometry(appendix_b_orbit, "adopted")
    cy = cyl.max_volume_cylinder(g)
    prob, _ = empc_problem(g.delta, appendix_b_tuning.empc_Q, appendix_b_tuning.empc_R, appendix_b_tuning.empc_state_box, 4, cy["r_empc"], 1,
                           "separable")
    hu = prob.input_constraints[1]
    sets = controllable_sets_2d(prob.A, prob.B, (-hu[1], hu[0]), *prob.state_constraints,
                                polygon_vertices(*prob.terminal_set), 89)
    e0 = [5.0, 5.0, 0.1, 0.0, -appendix_b_orbit["virtual_fault"]["omega0"], 0.0]
    verdict = {}
    for n in (88, 89):
        A4, b4 = product_polytope(*polygon_hrep(sets[n]))
        ts = {"kind": "polytope_interval", "A": A4, "b": b4, "e5_max": cy["e5_max"]}
        ok, sigma, ver = nmpc_feasibility(appendix_b_orbit, appendix_b_tuning, ts, e0)
        verdict[n] = ok and ver["ok"] if ok else False
    assert verdict == {88: False, 89: True}
