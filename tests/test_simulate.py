"""Issue 7: plant, NMPC, closed-loop simulation, CLI (short seeded runs, < 90 s)."""
import argparse
import csv
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from conftest import APPENDIX_B, ROOT
from design.artifacts import read_json, write_json
from design.case import load_case
from design.errors import InputError
from design.orbit.artifact import read_orbit
from design.orbit.orbit_model import plant_rhs
from design.orbit.stage import orbit_stage
from design.sim.plant import Plant, rk4_step
from design.sim.cli import register
from design.sim.references import CircleReference, SplineReference, disk_radius_U
from design.sim.simulate import Experiment, simulate


@pytest.fixture(scope="module")
def case():
    return load_case(APPENDIX_B)


def _made_up_terminal(case, vf):
    """Terminal ingredients of the right form (design/terminal.py), not the designed ones:
    the DARE of the Euler-linearised (5.1) with kappa1's weights, a small ellipsoid for
    kappa1 and a box x interval for kappa2."""
    from scipy.linalg import solve_discrete_are
    d = case.tuning.delta
    A = np.eye(5)
    A[0, 2] = A[1, 3] = d
    B = np.zeros((5, 3))
    B[2, 0] = B[3, 1] = B[4, 2] = d
    P = solve_discrete_are(A, B, case.tuning.k1_Q_e, case.tuning.k1_Q_u)
    beta = 0.08 ** 2 / np.linalg.inv(P)[0, 0]
    k1 = {"stage": "kappa1", "terminal_cost": {"W": P, "e5_abs": 0.0, "e5_poly": [0.0, 0.0, 0.0]},
          "terminal_set": {"kind": "ellipsoid", "P": P, "beta": beta}, "max_accel": 0.0,
          "provenance": vf["provenance"]}
    Ab = np.vstack([np.eye(4), -np.eye(4)])
    k2 = {"stage": "kappa2", "terminal_cost": {"W": P, "e5_abs": 0.5, "e5_poly": [1.0, 0.1, 0.01]},
          "terminal_set": {"kind": "polytope_interval", "A": Ab, "b": [1.5, 1.5, 0.3, 0.3] * 2,
                           "e5_max": 0.05}, "weights": {"k_w": 0.1}, "provenance": vf["provenance"]}
    return k1, k2


@pytest.fixture(scope="module")
def arts(case, tmp_path_factory):
    """A private artifact directory: the orbit stage and made-up kappa1/kappa2 files."""
    root = tmp_path_factory.mktemp("artifacts")
    write_json(root / case.name / "virtual_fault.json", orbit_stage(case))
    vf = read_json(root / case.name / "virtual_fault.json")
    k1, k2 = _made_up_terminal(case, vf)
    write_json(root / case.name / "kappa1.json", k1)
    write_json(root / case.name / "kappa2.json", k2)
    return root


def _log(out):
    with open(out / "log.csv") as fh:
        return list(csv.DictReader(fh))


def _err(row):
    return math.sqrt(sum(float(row[f"e{i}"]) ** 2 for i in range(1, 5)))


# ------------------------------------------------------------------ plant
def test_rk4_matches_solve_ivp_free_flight(case):
    m, J = case.robot.mass, case.robot.inertia
    F = np.array([0.7, -0.4, 0.05])                    # constant body-frame resultant
    x = np.array([0.3, -0.2, 0.4, 0.05, -0.1, 0.6])
    ref = solve_ivp(lambda t, y: plant_rhs(y, F, m, J), (0.0, 3.0), x, method="DOP853",
                    rtol=1e-12, atol=1e-12).y[:, -1]
    for _ in range(300):
        x = rk4_step(x, F, m, J, 0.01)
    assert np.abs(x - ref).max() < 1e-9


def test_plant_chain_allocates_with_stuck_thrusters(case, arts):
    p = Plant.from_artifacts(case, read_orbit(arts / case.name, case), np.zeros(6), seed=1)
    rng = np.random.default_rng(0)
    A, b = p.U.A, p.U.b
    for _ in range(200):                               # random points of U (rejection)
        F = rng.uniform([-3.5, -1.75, -0.75], [3.5, 1.75, 0.75])
        if np.max(A @ F - b) > 0:
            continue
        rec = p.apply(F)
        assert not rec.violation
        F_body = p.frame_rotation.T @ (F + p.F_virt_local)
        assert np.allclose(rec.F_body, F_body, atol=1e-9)               # D F_ij = F_body (3.3)
        for i, f in case.faults.items():
            assert rec.thrusters[i] == f                                 # stuck at their force
        assert np.all(rec.thrusters >= -1e-12) and np.all(rec.thrusters <= case.robot.f_max + 1e-12)
    rec = p.apply(np.array([5.0, 0.0, 0.0]))          # outside U: a violation, truncated
    assert rec.violation and np.max(A @ rec.F_applied - b) <= 1e-12


def test_noise_is_seeded_and_bounded(case, arts):
    vf = read_orbit(arts / case.name, case)
    x0 = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    runs = []
    for seed in (3, 3, 4):
        p = Plant.from_artifacts(case, vf, x0, seed)
        free = Plant.from_artifacts(case, vf, x0, seed)
        free.noise_position = free.noise_orientation = 0.0
        for _ in range(5):
            p.step(np.zeros(3))
            free.step(np.zeros(3))
        runs.append(p.x - free.x)
    assert np.array_equal(runs[0], runs[1]) and not np.array_equal(runs[0], runs[2])
    # 50 env steps of at most delta_env * 0.25 each (x1, y1, alpha) plus their effect on
    # the integrated trajectory: the drift from noise is bounded by the sum of the kicks
    assert np.all(np.abs(runs[0][:3]) <= 50 * 0.01 * 0.25 + 1e-12)


# ------------------------------------------------------------------ references
def test_circle_reference_derivatives_and_feasibility(case, arts):
    ref = CircleReference()
    assert ref.rate == pytest.approx(2 * math.pi / 30)
    h = 1e-5
    for t in (0.0, 3.7, 21.0):
        chi, v, a = ref(t)
        assert np.allclose((ref(t + h)[0] - ref(t - h)[0]) / (2 * h), v, atol=1e-8)
        assert np.allclose((ref(t + h)[1] - ref(t - h)[1]) / (2 * h), a, atol=1e-8)
        assert np.linalg.norm(chi - np.array([-2.0, 0.0])) == pytest.approx(2.0)
    orbit = read_orbit(arts / case.name, case)
    rho = disk_radius_U(orbit.U_A, orbit.U_b)
    assert rho == pytest.approx(1.75)
    assert case.robot.mass * ref.max_acceleration() < rho            # dynamically feasible


def test_spline_reference_from_csv(tmp_path):
    ts = np.linspace(0.0, 20.0, 81)
    xs, ys = 1.0 - np.cos(np.pi * ts / 20.0), 0.5 * (1.0 - np.cos(np.pi * ts / 20.0))
    f = tmp_path / "traj.csv"
    f.write_text("time,x,y\n" + "".join(f"{float(t)!r},{float(x)!r},{float(y)!r}\n" for t, x, y in zip(ts, xs, ys)))
    ref = SplineReference(f)
    chi, v, a = ref(7.3)
    w = np.pi / 20.0
    assert np.allclose(chi, [1 - np.cos(w * 7.3), 0.5 * (1 - np.cos(w * 7.3))], atol=1e-6)
    assert np.allclose(v, [w * np.sin(w * 7.3), 0.5 * w * np.sin(w * 7.3)], atol=1e-5)
    assert np.allclose(a, [w * w * np.cos(w * 7.3), 0.5 * w * w * np.cos(w * 7.3)], atol=1e-4)
    assert np.allclose(ref(25.0)[0], [2.0, 1.0]) and not ref(25.0)[1].any()   # rests at the end
    bad = tmp_path / "bad.csv"
    bad.write_text("time,x,y\n0,0,0\n0,1,1\n")
    with pytest.raises(InputError, match="strictly increasing"):
        SplineReference(bad)


# ------------------------------------------------------------------ closed loop
def test_kfb_from_thesis_start(case, arts, tmp_path):
    out = tmp_path / "kfb"
    m = simulate(case, arts, Experiment("kfb", "point", (5, 5, 0.1, 0, 0, 0), 8.0, 0), out, progress=False)
    assert m["constraint_violations"] == 0
    rows = _log(out)
    e5 = np.array([abs(float(r["e5"])) for r in rows])
    assert e5[0] == pytest.approx(m["omega0"])             # omega = 0 at the start
    assert np.all(np.diff(e5) < 0)                          # |e5| decreases (proof of Thm. 4)
    for name in ("log.csv", "path.png", "states.png", "metrics.json"):
        assert (out / name).exists()
    for key in ("time_to_converge", "final_error", "max_distance_to_reference",
                "final_distance_to_reference", "constraint_violations", "solve_time", "iterations"):
        assert key in m
    assert m["solve_time"]["machine_dependent"] is True


def test_kfb_converges_near_origin_and_is_deterministic(case, arts, tmp_path):
    ex = Experiment("kfb", "point", (0.3, 0.2, 0, 0, 0.5, 0), 20.0, 7)
    a, b = (simulate(case, arts, ex, tmp_path / d, progress=False, plots=False)
            for d in "ab")                                # the plots: test_kfb_from_thesis_start
    assert (tmp_path / "a" / "log.csv").read_bytes() == (tmp_path / "b" / "log.csv").read_bytes()
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["log.csv", "metrics.json"]
    strip = lambda m: {k: v for k, v in m.items() if k != "solve_time"}  # noqa: E731
    assert strip(a) == strip(b)
    assert a["constraint_violations"] == 0
    assert a["final_error"] < 0.25 * math.hypot(0.3, 0.2)
    assert a["final_distance_to_reference"] == pytest.approx(0.5, abs=0.1)   # on the micro-orbit


def test_nmpc_kappa1_made_up_near_origin(case, arts, tmp_path):
    out = tmp_path / "k1"
    m = simulate(case, arts, Experiment("k1", "point", (0.1, 0.05, 0.0, 0.0, 0.49, 0.0), 6.0, 0), out, progress=False,
                 plots=False)
    rows = _log(out)
    assert m["constraint_violations"] == 0 and m["fallback_steps"] == 0
    assert _err(rows[-1]) < 0.5 * _err(rows[0])
    assert m["iterations"]["max"] >= 1 and m["horizon"] == case.tuning.k1_horizon
    assert all(r["status"] == "ok" for r in rows[:-1])


def test_nmpc_kappa2_made_up_tracks_circle(case, arts, tmp_path):
    out = tmp_path / "k2c"
    m = simulate(case, arts, Experiment("k2", "circle", (0.4, 0.3, 0.0, 0.3, 0.49, 0.0), 6.0, 0), out, progress=False,
                 plots=False)
    rows = _log(out)
    assert m["constraint_violations"] == 0
    assert _err(rows[-1]) < 0.5 * _err(rows[0])
    assert m["terminal_guarantee_covers_reference"] is False    # kappa2 is designed for point stabilisation


def test_real_kappa1(case, tmp_path):
    """The committed kappa1.json (missing or stale committed artifacts fail here: the typed readers
    check their provenance)."""
    m = simulate(case, ROOT / "artifacts", Experiment("k1", "point", (0.3, 0.1, 0.0, 0.0, 0.4913, 0.0), 6.0, 0),
                 tmp_path / "k1real", progress=False, plots=False)
    rows = _log(tmp_path / "k1real")
    errs = [_err(r) for r in rows[::10]]                  # once a second
    assert m["constraint_violations"] == 0 and m["fallback_steps"] == 0
    assert errs[-1] < errs[3] < errs[0] and errs[-1] < 0.25 * errs[0]    # decreasing trend


# ------------------------------------------------------------------ CLI
def _parser():
    p = argparse.ArgumentParser(prog="pipeline.py")
    sub = p.add_subparsers(dest="command", required=True)
    register(sub)
    return p


def test_infeasible_start_exits_3(case, arts, tmp_path, capsys):
    out = tmp_path / "inf"
    args = _parser().parse_args(["simulate", str(APPENDIX_B), "--controller", "k1", "--task", "point",
                                 "--start", "5,5,0.1,0,0,0", "--artifacts", str(arts), "--out", str(out),
                                 "--quiet"])
    assert args.func(args) == 3
    err = capsys.readouterr().err
    assert "infeasible start" in err and "outside the feasible set" in err
    m = read_json(out / "metrics.json")
    assert m["infeasible_start"] is True and m["phase1"]["sigma"] > 0
    assert 0.0 <= m["feasible_extent_along_start"]["s_max"] < 1.0
    assert not (out / "log.csv").exists()


def test_cli_bad_input_and_help(case, arts, tmp_path):
    p = _parser()
    args = p.parse_args(["simulate", str(APPENDIX_B), "--controller", "kfb", "--task", "point",
                         "--start", "1,2,3", "--artifacts", str(arts), "--out", str(tmp_path / "x")])
    with pytest.raises(InputError, match="six"):
        args.func(args)
    args = p.parse_args(["simulate", str(APPENDIX_B), "--controller", "kfb", "--task", "nope.csv",
                         "--artifacts", str(arts)])
    with pytest.raises(InputError, match="point, circle"):
        args.func(args)
    args = p.parse_args(["simulate", str(APPENDIX_B), "--controller", "k1", "--task", "point",
                         "--artifacts", str(tmp_path / "empty")])
    with pytest.raises(InputError, match="run"):
        args.func(args)
    text = p._subparsers._group_actions[0].choices["simulate"].format_help()
    for word in ("5th entry", "omega", "Exit status", "metrics.json", "RK4", "circle"):
        assert word in text


def test_nmpc_fallback_is_shifted_plan_then_kappa_fb(case, arts):
    """A later infeasible step (READINGS S.4): the previous plan's next input, counted (at kappa1
    horizon 6: every fallback step is an infeasible IPOPT solve; the chain does not depend on N)."""
    import dataclasses
    from design.sim.controllers import build_controller
    case = dataclasses.replace(case, tuning=dataclasses.replace(case.tuning, k1_horizon=6))
    ctrl, _ = build_controller("k1", case, read_orbit(arts / case.name, case), arts / case.name)
    mpc = ctrl.nmpc
    N = mpc.d.horizon
    accs = np.zeros((N, 2))
    sol = mpc.start(np.array([0.05, 0.02, 0.0, 0.0, 0.0, 0.0]), accs)
    far = np.array([5.0, 5.0, 0.0, 0.0, -0.49, 0.0])                  # outside the feasible set
    _, F, kind, _, _ = mpc.step(far, accs)
    assert kind == "shifted" and np.array_equal(F, sol.F[1]) and mpc.fallback_steps == 1
    for _ in range(N - 2):
        _, F, kind, _, _ = mpc.step(far, accs)
    assert kind == "shifted" and np.array_equal(F, sol.F[N - 1])
    _, F, kind, _, _ = mpc.step(far, accs)
    assert kind == "kappa_fb" and mpc.fallback_steps == N
    assert np.max(mpc.U.A @ F - mpc.U.b) <= 1e-12                      # still in U


def test_simulation_checks_terminal_provenance_and_schema(case, arts, tmp_path):
    import shutil
    from design.errors import InputError
    folder = tmp_path / "art" / case.name
    shutil.copytree(arts / case.name, folder)
    k1 = read_json(folder / "kappa1.json")
    write_json(folder / "kappa1.json", dict(k1, provenance=dict(k1["provenance"], inputs_sha256="0" * 64)))
    with pytest.raises(InputError, match="kappa1.json: provenance.inputs_sha256: made from other inputs"):
        simulate(case, tmp_path / "art", Experiment("k1", "point", (0.1, 0.05, 0, 0, 0.49, 0), 1.0, 0), tmp_path / "o")
    write_json(folder / "kappa1.json", dict(k1, provenance=dict(k1["provenance"], tool_version="0.0.1")))
    with pytest.raises(InputError, match="tool_version"):
        simulate(case, tmp_path / "art", Experiment("k1", "point", (0.1, 0.05, 0, 0, 0.49, 0), 1.0, 0), tmp_path / "o")
    write_json(folder / "kappa2.json", dict(read_json(folder / "kappa2.json"), stage="kappa1"))
    with pytest.raises(InputError, match="kappa2.json: stage"):
        simulate(case, tmp_path / "art", Experiment("k2", "point", (0.1, 0.05, 0, 0, 0.49, 0), 1.0, 0), tmp_path / "o")
    assert not (tmp_path / "o").exists()
