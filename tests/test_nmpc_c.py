"""Issue 12: the NMPC (5.12) in the C runtime (templates/runtime/fsmpc_nmpc*.c) against casadi +
IPOPT (design/nmpc.py): derivatives, agreement on feasible states, fallback chain, bad data."""
import ctypes
import functools
import os
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import linprog

from conftest import ROOT
from design.case import load_case
from design.sim.nmpc import SUCCESS
from design.codegen.nmpc_table import nmpc_table, work_len
from design.sim.nmpc_c import CNMPC, CRuntime
from design.orbit.orbit_model import euler_step, rot3
from design.sim.controllers import build_controller
from design.orbit.artifact import read_orbit

# FSMPC_NMPC_BAD_DATA: the runtime's FSMPC_CORRUPT_TABLE (6) where fsmpc_types.h defines it, else 16
_TYPES = ROOT / "templates" / "runtime" / "fsmpc_types.h"
BAD_DATA = 6 if _TYPES.exists() and "FSMPC_CORRUPT_TABLE" in _TYPES.read_text() else 16
N_STATES = 40           # per case for kappa2 (the 5 % bound below allows 2 other optima), twice that for kappa1
# the design artifacts the NMPCs are built from (an override runs these tests on a scratch design,
# e.g. before the committed artifacts are regenerated)
ARTIFACTS = Path(os.environ.get("FSMPC_NMPC_TEST_ARTIFACTS", ROOT / "artifacts"))


@functools.cache
def _nmpc(case_name, kind):
    """The Python NMPC of a committed design, built once per session (appendix_b_long's kappa2 with
    its 28 541-region value partition takes ~12 CPU s); the tests only read it."""
    case = load_case(ROOT / "design" / "cases" / f"{case_name}.yaml")
    folder = ARTIFACTS / case.name
    ctrl, _ = build_controller(kind, case, read_orbit(folder, case), folder)
    return ctrl.nmpc


# appendix_b_long's kappa2 NMPC (closed-loop terminal cost on the 28 541-region law table):
# end-to-end on the whole committed case, run by `make test` (pytest.ini)
LONG = pytest.mark.integration


@pytest.fixture(scope="module", params=[("appendix_b", "k1"), ("appendix_b", "k2"),
                                        pytest.param(("appendix_b_long", "k2"), marks=LONG)],
                ids=lambda p: f"{p[0]}-{p[1]}")
def pair(request):
    py = _nmpc(*request.param)
    return request.param, py, CNMPC(py.d)


def _input_bound(d):
    """max |F_i| over U, per component (the scale of the input error)."""
    out = []
    for i in range(3):
        c = np.zeros(3)
        c[i] = -1.0
        hi = -linprog(c, A_ub=d.U_A, b_ub=d.U_b, bounds=[(None, None)] * 3).fun
        lo = linprog(-c, A_ub=d.U_A, b_ub=d.U_b, bounds=[(None, None)] * 3).fun
        out.append(max(abs(hi), abs(lo)))
    return np.array(out)


def _accs(rng, N, delta, circle):
    """chi'' of a circle of radius 2 m and period 30 s from a random phase, or zero (point)."""
    if not circle:
        return np.zeros((N, 2))
    w, phase = 2 * np.pi / 30.0, rng.uniform(0, 2 * np.pi)
    t = phase / w + delta * np.arange(N)
    return -2.0 * w * w * np.stack([np.cos(w * t), np.sin(w * t)], axis=1)


def _sample(rng, kind, omega0):
    scale = np.array([0.4, 0.4, 0.1, 0.1]) if kind == "k1" else np.array([4.0, 4.0, 0.3, 0.3])
    e = np.empty(6)
    e[:4] = scale * rng.uniform(-1, 1, 4) * rng.uniform(0, 1) ** 0.5
    e[4] = rng.uniform(-0.1, 0.1) if kind == "k1" else rng.uniform(-omega0, 0.3)
    e[5] = rng.uniform(-np.pi, np.pi)
    return e


def _ipopt(py, e, accs):
    p = py._params(e, accs)
    res, status, it, dt, p = py._solve(py.solver, py._guess_fb(e, accs), p)
    return (py._solution(res, p, status, it, dt) if status in SUCCESS else None)


def _ipopt_at_c_point(py, c, e, accs):
    """IPOPT warm-started at the C solution with the C multipliers (READINGS N6): its cost, and
    its number of iterations (a KKT point of (5.12) is accepted in a few)."""
    a = c.rt.plan_arrays()
    x0 = np.concatenate([a["e"].ravel(), a["ub"].ravel(), a["s"] if py.has_abs else []])
    lam = [np.zeros(6)]
    for k in range(py.d.horizon):
        lam += [a["y"][k], a["lam"][k]]
    lam_T = a["lam_T"]
    if py.has_abs:                  # C rows e5 - s <= 0, -e5 - s <= 0; casadi: s -+ e5 >= 0
        lam += [-lam_T[-2:]]
        lam_T = lam_T[:-2]
    lam += [lam_T]
    res, status, it, _, _ = py._solve(py.solver_warm, x0, py._params(e, accs),
                                   (np.zeros(len(x0)), np.concatenate(lam)))
    return float(res["f"]), status, it


def test_agreement_with_ipopt(pair):
    """On N_STATES states where IPOPT solves (5.12) from the kappa_fb rollout (random e, alpha;
    every second one with a circle's chi''): first input within 1e-5 of the input bound and cost
    within 1e-6 relative. (5.12) is nonconvex (rotation by alpha, a3 e5^3): where the two local
    solvers reach different local optima, IPOPT warm-started at the C point must accept it as
    a solution at the same cost (READINGS N6); at most 5 % of the states may differ so."""
    (name, kind), py, c = pair
    rng = np.random.default_rng(12)
    bound = _input_bound(py.d)
    n_states = 2 * N_STATES if kind == "k1" else N_STATES
    n, tried, other_optimum = 0, 0, []
    while n < n_states and tried < 6 * n_states:
        tried += 1
        e = _sample(rng, kind, py.d.omega0)
        accs = _accs(rng, py.d.horizon, py.d.delta, circle=tried % 2 == 0)
        ref = _ipopt(py, e, accs)
        if ref is None:
            continue
        n += 1
        st, F, info, _ = c.rt.call("fsmpc_nmpc_solve", e, accs, 1)
        assert st == 0 and info.solver == 0, (e, accs[0], info.solver, info.iterations, info.region_solves)
        c.region_solves_seen = getattr(c, "region_solves_seen", 0) + info.region_solves
        dF = np.max(np.abs(F - ref.F[0]) / bound)
        dJ = abs(info.cost - ref.cost) / max(abs(ref.cost), 1e-12)
        if dF <= 1e-5 and dJ <= 1e-6:
            continue
        cost, status, it = _ipopt_at_c_point(py, c, e, accs)
        assert status in SUCCESS and abs(cost - info.cost) <= 1e-6 * abs(info.cost), \
            (name, kind, e.tolist(), dF, dJ, info.cost, ref.cost, cost, status)
        other_optimum.append((info.cost - ref.cost) / ref.cost)
    assert n == n_states, f"only {n} feasible states in {tried} samples"
    assert len(other_optimum) <= 0.05 * n_states, other_optimum
    if c.rt.table["value"]:             # the region-consistent solve did change regions (READINGS N9)
        assert c.region_solves_seen > 0


def test_model_derivatives_against_casadi(pair):
    """Phi, A, B and the stage Hessian of the Lagrangian (hand-derived in C) against casadi."""
    (_, kind), py, c = pair
    d, R = py.d, c.rt.real
    rng = np.random.default_rng(3)
    x, u, a = ca.SX.sym("x", 6), ca.SX.sym("u", 3), ca.SX.sym("a", 2)
    y, lam = ca.SX.sym("y", 6), ca.SX.sym("lam", len(d.U_b))
    F = u + ca.mtimes(rot3(x[5]).T, d.mass * ca.vertcat(a[0], a[1], 0))
    phi = euler_step(x, F, d.omega0, d.radius, d.M, d.delta, (a[0], a[1]))
    z = ca.vertcat(x, u)
    Qe, Qu = (np.asarray(Q, float) if np.ndim(Q) == 2 else np.diag(Q) for Q in (d.Q_e, d.Q_u))
    L = ca.mtimes([x[:5].T, Qe, x[:5]]) + ca.mtimes([u.T, Qu, u]) - ca.dot(y, phi) + \
        ca.dot(lam, ca.mtimes(ca.DM(d.U_A), F) - ca.DM(d.U_b))
    fun = ca.Function("f", [x, u, a, y, lam], [phi, ca.jacobian(phi, z), ca.hessian(L, z)[0]])
    ptr = lambda v: v.ctypes.data_as(ctypes.POINTER(R))
    for _ in range(20):
        xv, uv, av = rng.normal(size=6), rng.normal(size=3), rng.normal(size=2) * 0.1
        yv, lv = rng.normal(size=6), rng.uniform(0, 2, len(d.U_b))
        xn, A, B, H = np.zeros(6), np.zeros(36), np.zeros(18), np.zeros(81)
        c.rt.fn("fsmpc_nmpc_model_step")(ctypes.byref(c.rt.data), ptr(xv), ptr(uv), ptr(av), ptr(xn), ptr(A), ptr(B))
        zv = np.concatenate([xv, uv])
        c.rt.fn("fsmpc_nmpc_stage_hessian")(ctypes.byref(c.rt.data), ptr(zv), ptr(av), ptr(yv), ptr(lv), ptr(H))
        p_ref, J_ref, H_ref = (np.asarray(v) for v in fun(xv, uv, av, yv, lv))
        np.testing.assert_allclose(xn, p_ref.ravel(), atol=1e-13)
        np.testing.assert_allclose(np.hstack([A.reshape(6, 6), B.reshape(6, 3)]), J_ref, atol=1e-13)
        np.testing.assert_allclose(H.reshape(9, 9), H_ref, atol=1e-12)


def _value_case():
    """appendix_b_long's kappa2, whose terminal cost is the closed-loop eMPC cost (design/empc/closed_loop.py)."""
    py = _nmpc("appendix_b_long", "k2")
    assert py.d.terminal_cost.get("kind") == "empc_closed_loop_cost", \
        f"{ARTIFACTS}/appendix_b_long/kappa2.json: terminal cost is not empc_closed_loop_cost (stale artifacts?)"
    return py


def _axis_states(py, n, seed):
    """n states of one axis of X_t,1 (uniform in its bounding box, rejected outside), plus a few vertices."""
    from design.geometry.polygons import polygon_vertices
    ax = py.d.terminal_set
    A4, b4 = np.asarray(ax["A"], float), np.asarray(ax["b"], float)
    rows = np.all(A4[:, [1, 3]] == 0, axis=1)           # the rows of axis (e1, e3)
    A, b = A4[rows][:, [0, 2]], b4[rows]
    V = polygon_vertices(A, b)
    rng = np.random.default_rng(seed)
    X = rng.uniform(V.min(axis=0), V.max(axis=0), size=(4 * n, 2))
    X = X[np.all(X @ A.T <= b, axis=1)][:n - 8]
    return np.vstack([X, V[:8] * (1 - 1e-12)])


def _path_fn(rt):
    R = rt.real
    f = rt.fn("fsmpc_rt_empc_path_cost")
    P = lambda arr: arr.ctypes.data_as(ctypes.POINTER(R))

    def call(x, path=None):
        x = np.ascontiguousarray(x, dtype=float)
        J, piece, steps = np.zeros(1), np.zeros(6), ctypes.c_int32(-1)
        st = f(ctypes.byref(path or rt._path), P(x), P(J), P(piece), ctypes.byref(steps))
        return st, J[0], piece, steps.value
    return call


def test_path_cost_c_against_python():
    """fsmpc_rt_empc_path_cost (templates/runtime/fsmpc_empc_path.c) equals the Python reference
    (design/empc/closed_loop.py) at 1 200 states of X_t,1: J and its piece to 1e-12 relative, the same
    path length; outside the feasible set OUTSIDE_PARTITION, non-finite input NONFINITE_INPUT, a
    path longer than the stored T_max CORRUPT_TABLE."""
    py = _value_case()
    c = CNMPC(py.d)
    cost = py.d.terminal_value.cost
    X = _axis_states(py, 1200, 11)
    J, T, (H, f, c0), status = cost.evaluate(X)
    assert np.all(status == 0)
    call = _path_fn(c.rt)
    iu = np.triu_indices(2)
    for x, Jp, Tp, Hp, fp, cp in zip(X, J, T, H, f, c0):
        st, Jc, piece, steps = call(x)
        assert st == 0 and steps == Tp
        assert abs(Jc - Jp) <= 1e-12 * max(1.0, Jp)
        ref = np.concatenate([Hp[iu], fp, [cp]])
        assert np.max(np.abs(piece - ref)) <= 1e-12 * max(1.0, np.abs(ref).max())
        assert abs(piece[:3] @ [x[0] ** 2, 2 * x[0] * x[1], x[1] ** 2] + piece[3:5] @ x + piece[5] - Jc) \
            <= 1e-11 * max(1.0, Jc)
    assert call([7.0, 0.0])[0] == 1 and call([np.nan, 0.0])[0] == 3
    worst = int(np.argmax(T))
    saved = c.rt._path.T_max
    c.rt._path.T_max = int(T[worst])
    assert call(X[worst])[0] == 0
    c.rt._path.T_max = int(T[worst]) - 1
    assert call(X[worst])[0] == 6                       # FSMPC_CORRUPT_TABLE
    c.rt._path.T_max = saved


@LONG
def test_value_terminal_cost_against_python():
    """The C terminal cost with the closed-loop cost term: the pieces at e_N (fsmpc_nmpc_value_pieces)
    equal Python's (ClosedLoopTerminal.regions) to 1e-12, the value equals l_N of the design
    (T(e5) + c sum J), the gradient central differences, the Hessian the pieces' 2H scaled, on 120 points
    (each Python piece lookup is a closed-loop path through the 28 541-region table, ~0.09 CPU s)."""
    py = _value_case()
    c = CNMPC(py.d)
    rt, R = c.rt, c.rt.real
    v, tc = py.d.terminal_value, py.d.terminal_cost
    scale, W, a = float(tc["empc_cost_scale"]), np.asarray(tc["W"], float), tc["e5_poly"]
    pieces_fn, cost = rt.fn("fsmpc_nmpc_value_pieces"), rt.fn("fsmpc_nmpc_terminal_cost")
    cost.restype = R
    iu = np.triu_indices(2)

    def l_py(e, pieces):                # l_N without a1 |e5| on the fixed pieces
        out = float(e[:5] @ W @ e[:5]) + a[0] * e[4] ** 2 + a[1] * e[4] ** 3 + a[2] * e[4] ** 4
        for pc, b in zip(pieces, v.blocks):
            y, H = e[list(b)], np.reshape(pc[:4], (2, 2))
            out += scale * (y @ H @ y + np.dot(pc[4:6], y) + pc[6])
        return out

    X1, X2 = _axis_states(py, 120, 9), _axis_states(py, 120, 10)
    rng = np.random.default_rng(9)
    P = lambda arr: arr.ctypes.data_as(ctypes.POINTER(R))
    for k in range(120):
        e = np.array([X1[k, 0], X2[k, 0], X1[k, 1], X2[k, 1], *rng.uniform(-0.07, 0.07, 2)])
        pieces = v.regions(e)
        reg = np.zeros(14)
        x = np.ascontiguousarray(e, dtype=float)
        assert pieces_fn(ctypes.byref(rt.data), P(x), P(reg)) == 0
        for j, pc in enumerate(pieces):
            ref = np.concatenate([np.reshape(pc[:4], (2, 2))[iu], pc[4:]])
            assert np.max(np.abs(reg[6 * j:6 * j + 6] - ref)) <= 1e-12 * max(1.0, np.abs(ref).max())
        g, H = np.zeros(6), np.zeros(36)
        val = cost(ctypes.byref(rt.data), P(reg), P(x), P(g), P(H))
        ref = l_py(e, pieces)
        assert abs(val - ref) <= 1e-11 * max(1.0, abs(ref))
        h = 1e-6
        fd = [(l_py(e + h * np.eye(6)[i], pieces) - l_py(e - h * np.eye(6)[i], pieces)) / (2 * h) for i in range(6)]
        np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-6 * max(1.0, np.abs(fd).max()))
        Href = np.zeros((6, 6))
        Href[:5, :5] = 2 * W
        Href[4, 4] += 2 * a[0] + 6 * a[1] * e[4] + 12 * a[2] * e[4] ** 2
        for pc, b in zip(pieces, v.blocks):
            Href[np.ix_(b, b)] += 2 * scale * np.reshape(pc[:4], (2, 2))
        np.testing.assert_allclose(H.reshape(6, 6), Href, rtol=1e-11, atol=1e-11 * np.abs(Href).max())


@LONG
def test_region_solve_bound_and_bad_value_data():
    """A piece-consistent solve is bounded by max_region_solves (1 solve: MAX_ITER whenever the
    pieces change, reported in info); inconsistent path data are refused as corrupted."""
    py = _value_case()
    t = nmpc_table(py.d)
    tv = py.d.terminal_value
    e, accs = np.array([2.0, -1.5, 0.1, 0.05, 0.02, 0.4]), np.zeros((py.d.horizon, 2))
    rt = CRuntime(t, closed_loop=tv)
    st, F, info, _ = rt.call("fsmpc_nmpc_solve", e, accs, 1)
    assert st == 0 and info.solver == 0 and info.region_solves >= 1
    eN = rt.plan()[0][-1]
    T = tv.cost.evaluate(np.array([eN[[0, 2]], eN[[1, 3]]]))[1]
    assert tuple(info.path_steps) == tuple(int(x) for x in T)
    rt = CRuntime(t, closed_loop=tv)   # fresh: pieces unset
    rt.data.max_region_solves = 1
    st, F, info, _ = rt.call("fsmpc_nmpc_solve", e, accs, 1)
    assert st == 0 and info.solver == 1 and info.region_solves == 0
    for field, value in (("max_region_solves", 0), ("max_region_solves", 65), ("value_scale", -1.0),
                         ("value_scale", float("inf"))):
        rt = CRuntime(t, closed_loop=tv)
        setattr(rt.data, field, value)
        assert rt.call("fsmpc_nmpc_step", e, accs)[0] == BAD_DATA, field
    # corrupted path data are found where the path is computed: refused, nothing applied, plan kept
    for field, value in (("T_max", 1), ("T_max", 0), ("xf_rows", 0)):
        rt = CRuntime(t, closed_loop=tv)
        assert rt.call("fsmpc_nmpc_step", e, accs)[0] == 0
        plan = rt.plan_arrays()
        setattr(rt._path, field, value)
        st, F, info, _ = rt.call("fsmpc_nmpc_step", e, accs)
        assert st == BAD_DATA and info.source == 3 and not F.any(), field
        assert rt.mem.has_plan == 1 and all(np.array_equal(v, rt.plan_arrays()[k]) for k, v in plan.items())


def test_work_len_and_bad_data(pair):
    (_, _), py, c = pair
    t = nmpc_table(py.d)
    tv = py.d.terminal_value
    def make_rt(t):
        return CRuntime(t, closed_loop=tv)
    assert c.rt.n_work == work_len(t)
    e, accs = np.zeros(6), np.zeros((py.d.horizon, 2))
    e_bad = e.copy()
    e_bad[2] = np.nan
    assert c.rt.call("fsmpc_nmpc_step", e_bad, accs)[0] == 3                   # FSMPC_NONFINITE_INPUT
    for field, value in (("horizon", 0), ("version", 99), ("tol", float("nan")), ("max_iter", 100000)):
        rt = make_rt(t)
        setattr(rt.data, field, value)
        st, F, info, _ = rt.call("fsmpc_nmpc_step", e, accs)
        assert st == BAD_DATA and info.source == 3 and not F.any(), field
    rt = make_rt(t)
    rt.n_work -= 1
    assert rt.call("fsmpc_nmpc_step", e, accs)[0] == BAD_DATA


def test_fallback_chain():
    """A solve that cannot converge (iteration bound 1) applies the plan's next inputs, then
    kappa_fb (5.2) truncated into U, and says so in info.source."""
    py = _nmpc("appendix_b", "k1")
    t = nmpc_table(py.d)
    rt = CRuntime(t)
    e = np.array([0.1, 0.05, 0.02, -0.02, 0.1, 0.3])
    accs = np.zeros((py.d.horizon, 2))
    st, F0, info, _ = rt.call("fsmpc_nmpc_step", e, accs)
    assert st == 0 and info.source == 0
    _, F_plan = rt.plan()
    np.testing.assert_allclose(F0, F_plan[0], atol=1e-15)
    rt.data.max_iter = rt.data.max_iter_cold = 1
    for k in range(1, py.d.horizon + 2):
        st, F, info, _ = rt.call("fsmpc_nmpc_step", e, accs)
        assert st == 0 and info.solver == 1
        if k < py.d.horizon:
            assert info.source == 1
            np.testing.assert_allclose(F, F_plan[k], atol=1e-15)
        else:
            assert info.source == 2
            from design.orbit.kappa_fb import kappa_fb
            ref, _, _ = kappa_fb(e, py.d.gains, py.d.omega0, py.d.radius, py.d.M, py.U, chi_ddot=(0, 0))
            np.testing.assert_allclose(F, ref, atol=1e-12)
            assert np.all(py.U.A @ F <= py.U.b + 1e-12)
