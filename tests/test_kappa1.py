"""Issue 4: kappa1 terminal ingredients (Sec. 5.2) and their sampled certificate."""

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from design.kappa1 import stage as k1  # noqa: E402
from design.kappa1 import terminal_ellipsoid as te  # noqa: E402
from design.terminal import ingredients as terminal  # noqa: E402
from design.artifacts import dumps  # noqa: E402
from design.case import load_case  # noqa: E402
from design.terminal.certificate import margin_report, Margin, require_nonnegative, sample_ellipsoid  # noqa: E402
from design.errors import DesignError  # noqa: E402
from design.orbit.stage import orbit_stage  # noqa: E402
from design.report.terminal_sets import plot_terminal_sets, set_slice  # noqa: E402

CASE = ROOT / "design" / "cases" / "appendix_b.yaml"


def _orbit(case):
    return json.loads(dumps(orbit_stage(case)))          # as read back from virtual_fault.json


def _c3_case(tmp_path_factory):
    """C3 on the KTH robot: F11 = F21 = f_max (stuck open), F12 = 0 (stuck closed)."""
    text = CASE.read_text()
    text = text.replace("name: appendix_b", "name: c3_f11_f21")
    text = text.replace("robot: ../robots/kth_freeflyer.yaml",
                        f"robot: {(ROOT / 'design' / 'robots' / 'kth_freeflyer.yaml').as_posix()}")
    text = text.replace("  F31: 1.75\n  F41: 1.75\n", "  F11: 1.75\n  F21: 1.75\n  F12: 0.0\n")
    assert "\n  F11: 1.75" in text and "\n  F31:" not in text
    path = tmp_path_factory.mktemp("c3") / "c3_f11_f21.yaml"
    path.write_text(text)
    return load_case(path)


@pytest.fixture(scope="module")
def appb():
    case = load_case(CASE)
    orbit = _orbit(case)
    out = k1.kappa1_stage(case, {"orbit": orbit})
    return case, orbit, out["kappa1.json"]


@pytest.fixture(scope="module")
def c3(tmp_path_factory):
    case = _c3_case(tmp_path_factory)
    orbit = _orbit(case)
    assert orbit["fault_case"] == "C3"
    # Appendix B's tuning on the C3 fault: the set is tiny beside the 5 m box, and the stage says so
    with pytest.warns(UserWarning, match="kappa1: the terminal set reaches only .* change tuning.kappa1.Q_lin"):
        return case, orbit, k1.kappa1_stage(case, {"orbit": orbit})["kappa1.json"]


# ------------------------------------------------------------------ independent references
def _riccati_by_iteration(A, B, Q, R, n=20000):
    P = Q.copy()
    for _ in range(n):
        G = R + B.T @ P @ B
        P_new = Q + A.T @ P @ A - A.T @ P @ B @ np.linalg.solve(G, B.T @ P @ A)
        if np.abs(P_new - P).max() < 1e-13 * np.abs(P).max():
            P = P_new
            break
        P = P_new
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A), P


def _independent_beta(orbit, K, P, n_alpha=20000):
    """beta from scratch: c1 by an LP in u-space, c3 on a fine alpha grid (no
    refinement), generalised eigenvalue of (C~, P)."""
    from scipy.linalg import eigh
    from scipy.optimize import linprog
    M = np.array(orbit["M"])
    A, b = np.array(orbit["sets"]["U"]["A"]), np.array(orbit["sets"]["U"]["b"])
    G = A @ np.linalg.inv(M)
    res = linprog([-1.0], A_ub=np.linalg.norm(G, axis=1)[:, None], b_ub=b, bounds=[(0, None)], method="highs")
    c1 = float(res.x[0])
    w0, r = orbit["virtual_fault"]["omega0"], orbit["virtual_fault"]["radius"]
    c3 = 0.0
    for a in np.linspace(0, 2 * np.pi, n_alpha, endpoint=False):
        Kt = -K.copy()
        Kt[:, 4] += 2 * w0 * r * np.array([-np.sin(a), np.cos(a), 0.0])
        c3 = max(c3, np.linalg.svd(Kt, compute_uv=False)[0])
    C = c3**2 * np.eye(5)
    C[4, 4] += 2 * c1 * r
    return c1, c3, c1**2 / eigh(C, P, eigvals_only=True).max()


def _lN_by_simulation(d, orbit, e, steps=4000):
    """sum_k e_k'Q_e e_k + 2||Q~_u|| (||K e_k||^2 + f(e5_k)^2) along the linear closed loop:
    the right-hand side of (5.23) before the sums are closed."""
    A_K, K = np.array(d["A_K"]), np.array(d["K"])
    Q_e = np.diag([5, 5, 0.2, 0.2, 100.0])
    w0, r = orbit["virtual_fault"]["omega0"], orbit["virtual_fault"]["radius"]
    total, x = 0.0, np.array(e[:5], float)
    for _ in range(steps):
        f = (2 * w0 + x[4]) * x[4] * r
        total += x @ Q_e @ x + 2 * d["Q_u_tilde_norm"] * (np.sum((K @ x) ** 2) + f**2)
        x = A_K @ x
    return total


# ------------------------------------------------------------------------------ tests
def test_appendix_b_K_P_against_independent_riccati(appb):
    _, orbit, d = appb
    A, B = k1.linearised_system(orbit["delta"])
    K_ref, P_ref = _riccati_by_iteration(A, B, np.eye(5), 10 * np.eye(3))
    assert np.allclose(d["K"], K_ref, rtol=0, atol=1e-9)
    assert np.allclose(d["P"], P_ref, rtol=1e-9, atol=1e-9)
    # scalar e5 loop in closed form: p = (q d^2 + sqrt(q^2 d^4 + 4 d^2 q r)) / (2 d^2)
    dl, q, r = orbit["delta"], 1.0, 10.0
    p = (q * dl**2 + np.sqrt(q**2 * dl**4 + 4 * dl**2 * q * r)) / (2 * dl**2)
    assert d["P"][4][4] == pytest.approx(p, rel=1e-12)
    assert d["K_omega"] == pytest.approx(dl * p * dl / (r + p * dl**2), rel=1e-12)
    # not the continuous-time formula R^-1 B'P (READINGS K1.2)
    assert abs(d["K"][2][4] - np.linalg.solve(10 * np.eye(3), B.T @ np.array(d["P"]))[2, 4]) > 1e-3


def test_appendix_b_beta_independent_and_closed_form(appb):
    _, orbit, d = appb
    c1, c3, beta = _independent_beta(orbit, np.array(d["K"]), np.array(d["P"]))
    assert d["c1"] == pytest.approx(c1, rel=1e-9)
    assert d["c2"] == orbit["virtual_fault"]["radius"]
    assert d["c3"] == pytest.approx(c3, rel=1e-8)
    assert d["beta"] == pytest.approx(beta, rel=1e-6)
    assert d["beta"] == pytest.approx(d["beta_closed_form"], rel=1e-6)
    assert d["beta"] <= d["beta_closed_form"] and d["lambda"] > 0
    assert d["beta"] == pytest.approx(d["lambda"] * d["c1"] ** 2, rel=1e-6)
    Pi = np.linalg.inv(d["P"])
    assert d["e5_max"] == pytest.approx(np.sqrt(d["beta"] * Pi[4, 4]), rel=1e-12)
    assert d["e1_max"] == pytest.approx(np.sqrt(d["beta"] * Pi[0, 0]), rel=1e-12)


@pytest.mark.parametrize("c1", [0.5, 0.0058, 1e-4])
def test_sdp_beta_matches_the_closed_form_for_small_input_balls(c1):
    """The S-procedure SDP (5.36) against its closed form c1^2 / lambda_max(C P^-1) when beta is
    tiny beside ||P||: a layout with a small input ball (c1 = 0.0058, beta ~ 4e-4, ||P|| ~ 1e2: a
    random robot of the new-user trial) gave 6e-6 relative error unscaled, over the 1e-6 the design
    requires (READINGS K1.10)."""
    rng = np.random.default_rng(17)
    Qm = np.linalg.qr(rng.normal(size=(5, 5)))[0]
    P = Qm @ np.diag([13.7, 13.7, 32.1, 103.8, 103.8]) @ Qm.T
    C = te.c_tilde(c1, 0.5, 1.046)
    b, lam, res = te.beta_sdp(P, C, c1)
    cf = te.beta_closed_form(P, C, c1)
    assert abs(b - cf) <= 1e-7 * cf and lam > 0 and res <= te.SDP_TOL
    assert lam == pytest.approx(cf / c1**2, rel=1e-7)        # lossless S-procedure: beta = lambda c1^2


def test_c_tilde_implies_ball_condition():
    """e'C~e <= c1^2  =>  c2 e5^2 + c3 ||e|| <= c1 (READINGS K1.6), on random boundary
    points of {e'C~e = c1^2}, and the converse direction fails for C~ = c3^2 I alone."""
    rng = np.random.default_rng(0)
    for c1, c2, c3 in [(0.12, 0.5, 1.04), (2.0, 3.0, 0.1), (0.03, 0.5, 1.13)]:
        C = te.c_tilde(c1, c2, c3)
        E = sample_ellipsoid(C, c1**2, 20000, rng, boundary_fraction=0.5)
        lhs = c2 * E[:, 4] ** 2 + c3 * np.linalg.norm(E, axis=1)
        assert lhs.max() <= c1 * (1 + 1e-12)
        E0 = sample_ellipsoid(c3**2 * np.eye(5), c1**2, 20000, rng, boundary_fraction=1.0)
        assert (c2 * E0[:, 4] ** 2 + c3 * np.linalg.norm(E0, axis=1)).max() > c1


def test_appendix_b_certificate(appb):
    _, _, d = appb
    c = d["certificate"]
    assert c["samples"] >= 100_000
    assert all(v == 0 for v in c["violations"].values())
    for key in ("worst_input_margin", "worst_invariance_margin", "worst_decrease_margin",
                "worst_ball_margin", "worst_bound_margin"):
        assert c[key] >= -k1.CERT_TOL, key
    assert c["worst_bound_margin"] < 1e-6          # the S-procedure bound is tight somewhere
    assert d["summary"]["kappa1"]["certificate"]["samples"] == c["samples"]


def _cert(d, orbit, case, **over):
    t = case.tuning
    law = dict(K=np.array(d["K"]), P=np.array(d["P"]), beta=d["beta"], tc=d["terminal_cost"], c1=d["c1"],
               C=np.array(d["C_tilde"]))
    opts = dict(n_samples=20_000, seed=7)
    law.update({k: v for k, v in over.items() if k in law})
    opts.update({k: v for k, v in over.items() if k not in law})
    return k1.kappa1_certificate(k1.TerminalLaw(**law), k1.upstream_inputs(orbit),
                                 k1.StageCost(t.k1_Q_e, t.k1_Q_u), **opts)


def test_tampered_beta_doubled_fails(appb):
    case, orbit, d = appb
    _cert(d, orbit, case)                                                   # untampered passes
    with pytest.raises(DesignError, match="bound"):
        _cert(d, orbit, case, beta=2 * d["beta"])
    # the true input constraint has slack (the thesis' bound is conservative); 10 beta breaks it
    c = _cert(d, orbit, case, beta=10 * d["beta"], raise_on_violation=False)
    assert c["violations"]["input"] > 0 and c["worst_input_margin"] < 0


@pytest.mark.parametrize("tamper", ["lyapunov_no_transpose", "K_omega_without_delta", "no_factor_2",
                                    "norm_of_Q_u_not_Q_u_tilde"])
def test_tampered_terminal_cost_fails_decrease(appb, tamper):
    from scipy.linalg import solve_discrete_lyapunov
    case, orbit, d = appb
    A_K, K = np.array(d["A_K"]), np.array(d["K"])
    w0, r = orbit["virtual_fault"]["omega0"], orbit["virtual_fault"]["radius"]
    P_Q, P_K, qn, K_w = np.array(d["P_Q"]), np.array(d["P_K"]), d["Q_u_tilde_norm"], d["K_omega"]
    if tamper == "lyapunov_no_transpose":
        P_Q, P_K = solve_discrete_lyapunov(A_K, case.tuning.k1_Q_e), solve_discrete_lyapunov(A_K, K.T @ K)
    elif tamper == "K_omega_without_delta":
        K_w = K[2, 4]
    elif tamper == "no_factor_2":
        qn = qn / 2
    else:
        qn = float(np.linalg.norm(case.tuning.k1_Q_u, 2))
    tc = k1.terminal_cost_form(P_Q, P_K, qn, w0, r, K_w)
    with pytest.raises(DesignError, match="decrease"):
        _cert(d, orbit, case, tc=tc)


def test_terminal_cost_is_the_closed_infinite_sum(appb):
    """l_N in the generic form equals the simulated sum of (5.23) (corrected algebra),
    and the printed 4 w0 r e5^3 term does not (READINGS K1.3)."""
    case, orbit, d = appb
    rng = np.random.default_rng(3)
    w0, r = orbit["virtual_fault"]["omega0"], orbit["virtual_fault"]["radius"]
    printed = k1.terminal_cost_form(np.array(d["P_Q"]), np.array(d["P_K"]), d["Q_u_tilde_norm"], w0, r,
                                    d["K_omega"], e5_cubic="thesis_printed")
    for e in sample_ellipsoid(np.array(d["P"]), d["beta"], 5, rng):
        e = np.append(e, rng.uniform(0, 2 * np.pi))
        ref = _lN_by_simulation(d, orbit, e)
        assert terminal.terminal_cost(d["terminal_cost"], e) == pytest.approx(ref, rel=1e-9)
        if abs(e[4]) > 1e-3:
            assert terminal.terminal_cost(printed, e) != pytest.approx(ref, rel=1e-9)
    assert d["terminal_cost"]["e5_abs"] == 0.0


def test_printed_cubic_still_passes_certificate(appb):
    """Finding: with the thesis' printed e5^3 coefficient the sampled certificate still
    holds on Appendix B (the cubic term is O(e5^3) and |e5| <= e5_max there)."""
    case, orbit, d = appb
    w0, r = orbit["virtual_fault"]["omega0"], orbit["virtual_fault"]["radius"]
    tc = k1.terminal_cost_form(np.array(d["P_Q"]), np.array(d["P_K"]), d["Q_u_tilde_norm"], w0, r,
                               d["K_omega"], e5_cubic="thesis_printed")
    c = _cert(d, orbit, case, tc=tc)
    assert c["worst_decrease_margin"] > 0


def test_terminal_control_numpy_casadi_and_linearising(appb):
    import casadi as ca
    _, orbit, d = appb
    up = dataclasses.asdict(k1.upstream_inputs(orbit))
    K, M = np.array(d["K"]), up["M"]
    e_sym = ca.SX.sym("e", 6)
    fun = ca.Function("k", [e_sym], [k1.terminal_control(e_sym, K, up["omega0"], up["radius"], M)])
    from design.orbit.orbit_model import euler_step
    rng = np.random.default_rng(5)
    for _ in range(20):
        e = np.append(rng.normal(size=5) * 0.05, rng.uniform(0, 2 * np.pi))
        F = k1.terminal_control(e, K, up["omega0"], up["radius"], M)
        assert np.allclose(np.array(fun(e)).ravel(), F, rtol=0, atol=1e-13)
        e_next = euler_step(e, F, up["omega0"], up["radius"], M, up["delta"])
        assert np.allclose(e_next[:5], np.array(d["A_K"]) @ e[:5], rtol=0, atol=1e-14)


def test_c3_scenario(c3, appb):
    _, orbit, d = c3
    c1, c3v, beta = _independent_beta(orbit, np.array(d["K"]), np.array(d["P"]))
    assert d["c1"] == pytest.approx(c1, rel=1e-9)
    assert d["c3"] == pytest.approx(c3v, rel=1e-8)
    assert d["beta"] == pytest.approx(beta, rel=1e-6)
    assert d["beta"] == pytest.approx(d["beta_closed_form"], rel=1e-6)
    assert all(v == 0 for v in d["certificate"]["violations"].values())
    assert d["certificate"]["samples"] >= 100_000
    # same weights: same K and P; another input set and orbit: other c1, c3, beta
    assert np.allclose(d["K"], appb[2]["K"], rtol=0, atol=1e-15)
    assert d["c1"] < 0.5 * appb[2]["c1"] and d["beta"] < 0.1 * appb[2]["beta"]


def test_c3_alpha_dependent_gain_is_maximised():
    """c3 is not assumed alpha-independent: with unequal x/y gains it varies with alpha
    and c3_bound finds the maximum of the grid search (and the refinement is >= it)."""
    K = np.array([[0.3, 0, 0.85, 0, 0], [0, 1.2, 0, 0.4, 0.0], [0, 0, 0, 0, 0.31]])
    c3, a_star, spread = te.c3_bound(K, 0.49, 0.5)
    grid = np.linspace(0, 2 * np.pi, 200001)
    brute = max(np.linalg.norm(te.k_tilde(a, K, 0.49, 0.5), 2) for a in grid[::50])
    assert spread > 1e-3
    assert c3 >= brute - 1e-12
    assert c3 == pytest.approx(np.linalg.norm(te.k_tilde(a_star, K, 0.49, 0.5), 2), rel=1e-14)


def test_coupled_e5_loop_rejected(appb):
    _, orbit, _ = appb
    Q = np.eye(5)
    Q[0, 4] = Q[4, 0] = 0.3                                # couples e1 and e5
    with pytest.raises(DesignError, match="decouple"):
        k1.design_kappa1(k1.upstream_inputs(orbit), k1.StageCost(np.eye(5), np.eye(3)), Q_lin=Q,
                         R_lin=10 * np.eye(3), certify=False)


def test_max_accel_shrinks_c1_and_can_be_infeasible(appb):
    _, orbit, d = appb
    up = k1.upstream_inputs(orbit)
    kw = dict(cost=k1.StageCost(np.eye(5), np.eye(3)), Q_lin=np.eye(5), R_lin=10 * np.eye(3), certify=False)
    d2 = k1.design_kappa1(up, max_accel=0.05, **kw)
    assert d2["c1"] == pytest.approx(d["c1"] - 0.05, rel=1e-12) and d2["beta"] < d["beta"]
    with pytest.raises(DesignError, match="c1"):
        k1.design_kappa1(up, max_accel=1.0, **kw)


def test_stage_json_keys_and_determinism(appb):
    case, orbit, d = appb
    for key in ("K", "P", "A", "B", "A_K", "P_Q", "P_K", "Q_u_tilde_norm", "K_omega", "c1", "c2", "c3",
                "C_tilde", "beta", "lambda", "beta_closed_form", "e5_max", "e1_max", "terminal_cost",
                "terminal_set", "certificate", "summary", "provenance"):
        assert key in d, key
    assert d["terminal_set"]["kind"] == "ellipsoid" and d["terminal_set"]["beta"] == d["beta"]
    assert set(d["terminal_cost"]) == {"W", "e5_abs", "e5_poly"}
    assert set(d["summary"]["kappa1"]) >= {"K", "P", "beta", "c1", "c2", "c3", "e5_max", "e1_max",
                                           "certificate"}
    assert d["provenance"]["inputs_sha256"] == case.inputs_sha256
    again = k1.kappa1_stage(case, {"orbit": json.loads(json.dumps(orbit))})["kappa1.json"]
    assert dumps(again) == dumps(d)
    # W = P_Q + 2||Q~_u|| P_K
    W = np.array(d["P_Q"]) + 2 * d["Q_u_tilde_norm"] * np.array(d["P_K"])
    assert np.allclose(d["terminal_cost"]["W"], W, rtol=1e-14, atol=0)
    # the generic set evaluates through design/terminal.py
    e = np.zeros(6)
    assert terminal.in_terminal_set(d["terminal_set"], e)


def test_margin_report_names_worst_sample():
    S = np.arange(12.0).reshape(4, 3)
    rep = margin_report([Margin("m", np.array([0.5, -0.2, 0.1, -1e-14]), "abs")], S, 1e-12)
    assert rep["m"]["violations"] == 1 and rep["m"]["worst_sample"] == [3.0, 4.0, 5.0]
    with pytest.raises(DesignError, match=r"\[3.0, 4.0, 5.0\]"):
        require_nonnegative(rep, "x")


def test_sample_ellipsoid_boundary_and_inside():
    rng = np.random.default_rng(1)
    P = np.array([[2.0, 0.3], [0.3, 1.0]])
    X = sample_ellipsoid(P, 0.7, 1000, rng, boundary_fraction=0.5)
    q = np.einsum("ij,jk,ik->i", X, P, X)
    assert np.allclose(q[:500], 0.7, rtol=1e-12) and q[500:].max() <= 0.7 * (1 + 1e-12)
    assert q[500:].min() < 0.1


def test_plot_terminal_sets_deterministic(appb, tmp_path):
    _, _, d = appb
    box = {"kind": "polytope_interval", "A": np.vstack([np.eye(4), -np.eye(4)]).tolist(),
           "b": [0.3, 0.3, 0.2, 0.2] * 2, "e5_max": 0.1}
    poly = set_slice(box)
    assert np.allclose(np.sort(np.unique(np.round(poly[:, 0], 12))), [-0.3, 0.3])
    ell = set_slice(d["terminal_set"])
    P = np.array(d["P"])[np.ix_((0, 2), (0, 2))]
    assert np.allclose(np.einsum("ij,jk,ik->i", ell, P, ell), d["beta"], rtol=1e-12)
    sets = [{"set": box, "label": "box"}, {"set": d["terminal_set"], "label": "kappa1", "color": "red"}]
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    plot_terminal_sets(a, sets)
    plot_terminal_sets(b, sets)
    assert a.read_bytes() == b.read_bytes() and a.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
