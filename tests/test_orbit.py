"""Issue 3: U sets, virtual fault, micro-orbit, orbit-centre model, kappa_fb, allocator."""
import json
from itertools import product

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial import ConvexHull

from conftest import APPENDIX_B, KTH, run_cli, run_main
from design.orbit.allocator import allocate_qp, pair_allocator
from design.case import load_case
from design.orbit.input_sets import u_res
from design.orbit.kappa_fb import kappa_fb, lqr_gains, truncate
from design.orbit.orbit_model import centre_state, error_rhs, euler_step, robot_state, rot3
from design.scenarios.robot import load_robot
from design.orbit.virtual_fault import micro_orbit


@pytest.fixture(scope="module")
def case():
    return load_case(APPENDIX_B)


def _vrep_hull(robot, faults):
    """Independent U_res: all 2^k vertices of the box image, convex hull by qhull."""
    working = [i for i in range(robot.n) if i not in faults]
    stuck = np.zeros(robot.n)
    for i, f in faults.items():
        stuck[i] = f
    pts = np.array([robot.D[:, working] @ (np.array(b) * robot.f_max[working]) for b in
                    product([0, 1], repeat=len(working))]) + robot.D @ stuck
    return ConvexHull(pts)


def _independent_ball(robot, faults):
    hull = _vrep_hull(robot, faults)
    A, b = hull.equations[:, :3], -hull.equations[:, 3]
    norms = np.linalg.norm(A, axis=1)
    res = linprog([0, 0, -1], A_ub=np.hstack([A[:, :2], norms[:, None]]), b_ub=b,
                  bounds=[(None, None)] * 3, method="highs")
    assert res.status == 0
    return -res.fun, res.x[:2]


def test_appendix_b_fault_and_virtual_fault(case):
    r, mo = case.robot, micro_orbit(case.robot, case.faults, case.tuning.radius)
    # F31 = F41 = 1.75 N: columns (0, 1, d) and (0, 1, -d)
    assert np.allclose(mo.F_fault, [0.0, 2 * 1.75, 0.0], atol=1e-15)
    xi, centre = _independent_ball(r, case.faults)
    assert mo.ball_radius == pytest.approx(xi, rel=1e-9)
    assert mo.F_virt[2] == 0.0
    # by the layout's mirror symmetry about the y axis the centre lies on it
    assert mo.F_virt[0] == pytest.approx(0.0, abs=1e-12) and mo.F_virt[1] > 0
    local = mo.frame_rotation @ mo.F_virt
    assert local[0] == pytest.approx(0.0, abs=1e-12) and local[1] == pytest.approx(np.hypot(*mo.F_virt[:2]))
    omega0 = np.sqrt(np.hypot(*mo.F_virt[:2]) / (r.mass * 0.5))
    assert mo.omega0 == pytest.approx(omega0, rel=1e-14)
    assert np.allclose(mo.F_comp + mo.F_virt, mo.F_fault)
    # M (4.15)
    m, J, rad = r.mass, r.inertia, 0.5
    assert np.allclose(mo.M, [[1 / m, 0, -rad / J], [0, 1 / m, 0], [0, 0, 1 / J]])
    # U = U_res - F_virt contains 0 in its interior with margin = ball radius
    assert mo.U.margin(np.zeros(3)) == pytest.approx(mo.ball_radius, rel=1e-9)


def test_c3_case_and_rotated_frame():
    r = load_robot(KTH)
    ix = r.index
    faults = {ix("F11"): 1.75, ix("F21"): 1.75, ix("F12"): 0.0}
    mo = micro_orbit(r, faults, 0.5)
    assert mo.fault_case == "C3"
    xi, _ = _independent_ball(r, faults)
    assert mo.ball_radius == pytest.approx(xi, rel=1e-9)
    local = mo.frame_rotation @ mo.F_virt
    assert local[0] == pytest.approx(0.0, abs=1e-12) and local[1] > 0
    # U in the local frame is the body-frame set rotated: membership agrees
    rng = np.random.default_rng(0)
    Ub = mo.U_res.shifted(mo.F_virt)
    for x in rng.uniform(-4, 4, (300, 3)):
        assert Ub.contains(x) == mo.U.contains(mo.frame_rotation @ x)


def test_polytopes_match_vertex_hull(case):
    r = case.robot
    hull = _vrep_hull(r, case.faults)
    P = u_res(r, case.faults)
    assert len(P.b) == len(hull.equations) or len(P.b) <= len(hull.equations)
    rng = np.random.default_rng(2)
    for x in rng.uniform(-5, 5, (2000, 3)):
        inside = np.all(hull.equations[:, :3] @ x + hull.equations[:, 3] <= 1e-12)
        assert P.contains(x) == inside
    # no redundant rows: each facet touches the polytope in a 2-D face (has >= 3 vertices)
    V = hull.points[hull.vertices]
    for a, b in zip(P.A, P.b):
        assert np.sum(np.abs(V @ a - b) < 1e-9) >= 3


def test_orbit_model_conventions():
    rng = np.random.default_rng(4)
    for _ in range(50):
        x = rng.normal(size=6)
        c = centre_state(x, 0.5, 0.3)
        assert np.allclose(robot_state(c, 0.5, 0.3), x)
    e = rng.normal(size=6)
    F = rng.normal(size=3)
    M = np.diag([0.1, 0.1, 2.0])
    es, Fs = ca.SX.sym("e", 6), ca.SX.sym("F", 3)
    f = ca.Function("f", [es, Fs], [euler_step(es, Fs, 0.5, 0.5, M, 0.1)])
    assert np.allclose(np.array(f(e, F)).ravel(), euler_step(e, F, 0.5, 0.5, M, 0.1))
    u = rot3(e[5]) @ M @ F
    assert np.allclose(euler_step(e, F, 0.5, 0.5, M, 0.1), e + 0.1 * error_rhs(e, u, 0.5, 0.5))


def test_orbit_centre_dynamics_against_plant(case):
    """The centre model (4.17) equals the full plant (3.2) expressed in c (finite differences)."""
    from design.orbit.orbit_model import plant_rhs
    mo = micro_orbit(case.robot, case.faults, case.tuning.radius)
    r, m, J = mo.radius, case.robot.mass, case.robot.inertia
    rng = np.random.default_rng(5)
    for _ in range(20):
        x = rng.normal(size=6)
        F = rng.normal(size=3)                    # local frame, excluding F_virt
        Fb = mo.frame_rotation.T @ (F + mo.frame_rotation @ mo.F_virt)
        h = 1e-6
        c0 = centre_state(x, r, mo.frame_angle)
        c1 = centre_state(x + h * plant_rhs(x, Fb, m, J), r, mo.frame_angle)
        e = c0.copy()
        e[4] -= mo.omega0
        u = rot3(c0[5]) @ mo.M @ F
        de = error_rhs(e, u, mo.omega0, r)
        assert np.allclose((c1 - c0) / h, de, atol=1e-4)


def test_kappa_fb_converges_from_fig_6_2(case):
    t = case.tuning
    mo = micro_orbit(case.robot, case.faults, t.radius)
    g = lqr_gains(t.kfb_Q, t.kfb_R)
    e = np.array([5.0, 5.0, 0.1, 0.0, 0.0 - mo.omega0, 0.0])     # c = (5, 5, 0.1, 0, 0, 0)
    norms = []
    for _ in range(1200):                                            # 120 s at delta = 0.1
        F, u, gamma = kappa_fb(e, g, mo.omega0, mo.radius, mo.M, mo.U)
        assert mo.U.margin(F) >= -1e-12 and 0 < gamma <= 1
        e = euler_step(e, F, mo.omega0, mo.radius, mo.M, t.delta)
        norms.append(np.linalg.norm(e[:5]))
    assert norms[-1] < 1e-6
    assert norms[-1] < 1e-3 * norms[0]


def test_kappa_fb_gains_lqr():
    g = lqr_gains(np.eye(5), 10 * np.eye(3))
    # per axis double integrator: k1 = sqrt(q/r), k2 = sqrt(q/r + 2 k1); k3 = sqrt(q/r)
    assert g.k1 == pytest.approx(np.sqrt(0.1), rel=1e-12)
    assert g.k2 == pytest.approx(np.sqrt(0.1 + 2 * np.sqrt(0.1)), rel=1e-12)
    assert g.k3 == pytest.approx(np.sqrt(0.1), rel=1e-12)


def test_truncation_preserves_signs(case):
    mo = micro_orbit(case.robot, case.faults, case.tuning.radius)
    rng = np.random.default_rng(6)
    for F in rng.normal(scale=5, size=(500, 3)):
        Ft, gamma = truncate(F, mo.U)
        assert mo.U.margin(Ft) >= -1e-12
        assert np.all(np.sign(Ft) == np.sign(F))
        if mo.U.margin(F) >= 0:
            assert gamma == 1.0
        else:
            assert mo.U.margin(Ft) == pytest.approx(0.0, abs=1e-12)


SCENARIOS = {
    "appendix_b": {"F31": 1.75, "F41": 1.75},
    "stuck pair": {"F11": 1.75, "F12": 1.75, "F31": 0.6},
    "c3": {"F11": 1.75, "F21": 1.75, "F12": 0.0},
    "partial": {"F22": 0.9, "F42": 0.3},
}


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_allocator_explicit_vs_qp(name):
    r = load_robot(KTH)
    faults = {r.index(n): f for n, f in SCENARIOS[name].items()}
    pa = pair_allocator(r, faults)
    Ures = u_res(r, faults)
    rng = np.random.default_rng(7)
    # feasible demands: images of random thruster forces (so they are feasible by construction)
    ub = r.f_max.copy()
    for i in faults:
        ub[i] = 0
    stuck = np.zeros(r.n)
    for i, f in faults.items():
        stuck[i] = f
    worst, n = 0.0, 1000           # a 1000-demand sample already covers every active-set pattern here
    for x in rng.uniform(0, 1, (n, r.n)) * ub:
        F = r.D @ (x + stuck)
        a, b = allocate_qp(r, faults, F), pa.allocate(F)
        assert a.feasible and b.feasible
        for s in (a, b):
            assert np.all(s.forces >= -1e-12) and np.all(s.forces <= r.f_max + 1e-12)
            assert np.allclose(r.D @ s.forces, F, atol=1e-9)
            for i, f in faults.items():
                assert s.forces[i] == f
        worst = max(worst, float(np.abs(a.forces - b.forces).max()))
    assert worst <= 1e-9, worst
    # infeasible demands are reported, not clipped
    bad = 0
    for F in rng.uniform(-6, 6, (400, 3)):
        if not Ures.contains(F):
            assert not allocate_qp(r, faults, F).feasible and not pa.allocate(F).feasible
            bad += 1
    assert bad > 50


def test_allocator_literal_a7(case):
    """For the KTH layout the optimum is (A.7)-(A.9)'s c = (2 F_z - F_x + F_y) / 4 when inside C."""
    r = load_robot(KTH)
    pa = pair_allocator(r, {})
    d = 0.14
    rng = np.random.default_rng(8)
    for F in rng.uniform(-0.5, 0.5, (200, 3)) * [1, 1, 0.1]:
        Fz = 0.5 * (F[0] + F[1] + F[2] / d)
        c = (2 * Fz - F[0] + F[1]) / 4
        p = np.array([Fz - c, F[0] - Fz + c, c, F[1] - c])       # F1..F4 of (A.7)
        out = pa.allocate(F).forces
        net = np.array([out[i] - out[j] for i, j in pa.pairs])
        # A.6 writes the torque row as (d, -d, d, -d) over (F1, F3, F2, F4)-like ordering;
        # compare energies and the realised resultant instead of the ordering
        assert np.allclose(r.D @ out, F, atol=1e-12)
        assert np.sum(net**2) == pytest.approx(np.sum(p**2), rel=1e-9, abs=1e-15)


def test_run_artifacts_deterministic_and_summary(tmp_path):
    """Two runs, one a process of its own and one in this process (other hash seeds, other import
    order), write the same bytes."""
    a, b = tmp_path / "a", tmp_path / "b"
    for out, run in ((a, run_cli), (b, run_main)):
        r = run("run", APPENDIX_B, "--out", out, "--stage", "orbit")
        assert r.returncode == 0, r.stderr
        assert run("run", APPENDIX_B, "--out", out, "--stage", "summary").returncode == 0
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    s = json.loads((a / "appendix_b" / "summary.json").read_text())
    for key in ("case", "robot", "failed", "fault_case", "orientation_controllable", "canonical_scenario",
                "virtual_fault", "kappa_fb", "inputs_sha256", "tool_version"):
        assert key in s
    assert set(s["virtual_fault"]) >= {"F_virt", "norm", "ball_radius", "omega0", "radius", "frame_angle"}
    text = (a / "appendix_b" / "virtual_fault.json").read_text()
    assert str(tmp_path) not in text and "/work" not in text
