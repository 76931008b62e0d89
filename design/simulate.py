"""``pipeline.py simulate``: closed-loop simulation of kappa_fb, kappa1 and kappa2 (Ch. 6).

One run: the plant of ``design/plant.py`` (full dynamics 3.2, stuck thrusters, RK4 at
delta_env, Appendix B's noise) under one controller sampled at delta (zero-order hold),
tracking one task (reference chi(t) of the orbit centre):

  point    chi = 0 (point stabilisation, Sec. 6.2, Fig. 6.2-6.3)
  circle   radius 2 m through the origin, chi(t) = (2 cos(w t) - 2, 2 sin(w t)),
           w = 2 pi / 30 rad/s by default (READINGS S.1; Sec. 6.3, Fig. 6.4)
  FILE     a CSV file with a header and the columns time, x, y (s, m, m); a cubic
           spline with zero end velocities (rest to rest) gives chi, chi', chi''; the
           file's first time is the simulation's t = 0; after the last time the
           reference rests at the last point (READINGS S.3)

The reference must be dynamically feasible (Sec. 2.3.2, (a2); READINGS S.1): for every orientation
the nominal input m chi'' (5.11) must lie in U with zero torque, i.e.
m |chi''| < rho_U = radius of the largest disk {(F_x, F_y, 0)} in U. A reference that
violates this is bad input.

Starts are orbit-centre states c = (c1, c2, c3, c4, omega, alpha), eq. (4.17) (the 5th
entry is omega, not e5; READINGS S.9); the robot state follows from ``orbit_model.robot_state``.

Outputs (one folder): ``log.csv`` (one row per controller sample, floats as repr),
``path.png`` (Fig. 6.2/6.4 style), ``states.png`` (Fig. 6.3 style) and
``metrics.json``. Everything is deterministic for a seed except ``solve_time``
(wall clock, marked ``machine_dependent``). An NMPC start outside the feasible set
writes only ``metrics.json`` (``infeasible_start``: true, with the diagnosis) and
exits with status 3.
"""

import argparse
import csv
import io
import math
import os
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from .artifacts import StagingDir, read_json, sha256_file, write_json, write_text_atomic
from .case import load_case
from .errors import InputError
from .kappa_fb import FeedbackGains, kappa_fb
from .nmpc import NMPC, InfeasibleStart, NMPCData
from .orbit_model import centre_state, error_state, robot_state, rot3
from .plant import Plant, U_TOL

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_ARTIFACTS = ROOT / "artifacts"
CIRCLE_RADIUS = 2.0
CIRCLE_PERIOD = 30.0                 # s (READINGS S.1)
CONVERGED = 0.1                      # ||(e1..e4)|| threshold of time_to_converge
EXIT_INFEASIBLE = 3
CONTROLLERS = ("kfb", "k1", "k2")
THESIS_STARTS = {                    # Sec. 6.2 / 6.3, Fig. 6.2-6.4
    ("kfb", "point"): (5.0, 5.0, 0.1, 0.0, 0.0, 0.0),
    ("k2", "point"): (5.0, 5.0, 0.1, 0.0, 0.0, 0.0),
    ("k1", "point"): (0.5, 0.2, 0.1, -0.1, 0.5, 0.0),
    ("k2", "circle"): (5.0, 5.0, 0.2, 0.3, 0.5, 0.0),
    ("k1", "circle"): (0.2, 0.5, -0.1, 0.1, 0.5, 0.0),
    ("kfb", "circle"): (5.0, 5.0, 0.2, 0.3, 0.5, 0.0),
}
DEFAULT_START_OTHER = (5.0, 5.0, 0.1, 0.0, 0.0, 0.0)


class InfeasibleStartError(Exception):
    """Raised by ``simulate`` for an NMPC start outside its feasible set (exit 3)."""


class _FreshDir(StagingDir):
    """Like StagingDir, but the new folder replaces the old one entirely (a run's files
    never mix with an earlier run's)."""

    def __enter__(self):
        tmp = super().__enter__()
        for p in list(Path(tmp).iterdir()):
            shutil.rmtree(p) if p.is_dir() else os.unlink(p)
        return tmp


# ---------------------------------------------------------------------- references
class PointReference:
    name = "point"

    def __call__(self, t):
        z = np.zeros(2)
        return z, z.copy(), z.copy()

    def max_acceleration(self):
        return 0.0

    def describe(self):
        return {"kind": "point", "chi": [0.0, 0.0]}


@dataclass
class CircleReference:
    radius: float = CIRCLE_RADIUS
    period: float = CIRCLE_PERIOD
    name = "circle"

    @property
    def rate(self):
        return 2.0 * math.pi / self.period

    def __call__(self, t):
        w, R = self.rate, self.radius
        c, s = math.cos(w * t), math.sin(w * t)
        return (np.array([R * c - R, R * s]), np.array([-R * w * s, R * w * c]),
                np.array([-R * w * w * c, -R * w * w * s]))

    def max_acceleration(self):
        return self.radius * self.rate ** 2

    def describe(self):
        return {"kind": "circle", "radius": self.radius, "period": self.period, "rate": self.rate,
                "centre": [-self.radius, 0.0], "acceleration": self.max_acceleration(),
                "formula": "chi(t) = (r cos(w t) - r, r sin(w t))"}


class SplineReference:
    """chi from a CSV (time, x, y): cubic spline, zero end velocities (READINGS S.3)."""

    def __init__(self, path):
        self.path = Path(path)
        self.name = self.path.stem
        try:
            text = self.path.read_text(encoding="utf-8")
        except OSError as exc:
            raise InputError(self.path, "-", f"cannot read trajectory file ({exc.strerror})") from None
        rows = [r for r in csv.reader(io.StringIO(text)) if r and any(c.strip() for c in r)]
        if not rows:
            raise InputError(self.path, "-", "empty trajectory file (expected a header time,x,y and rows)")
        header = [c.strip().lower() for c in rows[0]]
        if header[:3] != ["time", "x", "y"]:
            raise InputError(self.path, "line 1", f"header must be time,x,y, got {','.join(rows[0])}")
        data = []
        for n, r in enumerate(rows[1:], 2):
            if len(r) < 3:
                raise InputError(self.path, f"line {n}", "expected three values time,x,y")
            try:
                vals = [float(v) for v in r[:3]]
            except ValueError:
                raise InputError(self.path, f"line {n}", f"not a number in {','.join(r)}") from None
            if not all(math.isfinite(v) for v in vals):
                raise InputError(self.path, f"line {n}", "values must be finite")
            data.append(vals)
        if len(data) < 2:
            raise InputError(self.path, "-", "need at least two points")
        data = np.array(data)
        if np.any(np.diff(data[:, 0]) <= 0):
            n = int(np.argmax(np.diff(data[:, 0]) <= 0)) + 3
            raise InputError(self.path, f"line {n}", "times must be strictly increasing")
        self.t0, self.t1 = float(data[0, 0]), float(data[-1, 0])
        self.points = data
        self.spline = CubicSpline(data[:, 0] - self.t0, data[:, 1:], bc_type="clamped", axis=0)
        self.d1, self.d2 = self.spline.derivative(1), self.spline.derivative(2)

    @property
    def duration(self):
        return self.t1 - self.t0

    def __call__(self, t):
        if t >= self.duration:
            return self.spline(self.duration), np.zeros(2), np.zeros(2)
        t = max(t, 0.0)
        return self.spline(t), self.d1(t), self.d2(t)

    def max_acceleration(self):
        # chi'' is piecewise linear: its norm is largest at a knot
        knots = self.spline.x
        return float(np.max(np.linalg.norm(self.d2(knots), axis=1)))

    def describe(self):
        return {"kind": "file", "file": self.path.name, "points": int(len(self.points)),
                "duration": self.duration, "spline": "cubic, clamped (zero end velocities)",
                "acceleration": self.max_acceleration()}


def make_reference(task, circle_period=CIRCLE_PERIOD):
    if task == "point":
        return PointReference()
    if task == "circle":
        if not circle_period > 0:
            raise InputError("--circle-period", "-", "must be positive")
        return CircleReference(period=circle_period)
    return SplineReference(task)


def disk_radius_U(A, b):
    """rho_U: largest disk {(F_x, F_y, 0) : |F| <= rho} inside U = {A F <= b}."""
    A, b = np.asarray(A, float), np.asarray(b, float)
    n = np.linalg.norm(A[:, :2], axis=1)
    keep = n > 1e-12
    if np.any(b[~keep] < 0):
        return 0.0
    return float(np.min(b[keep] / n[keep]))


# ---------------------------------------------------------------------- controllers
class FeedbackController:
    """kappa_fb (5.2) with truncation (Def. 10)."""
    kind = "kfb"

    def __init__(self, gains, omega0, radius, M, U, mass):
        self.gains, self.omega0, self.radius, self.M, self.U, self.mass = gains, omega0, radius, M, U, mass
        self.fallback_steps = 0
        self.horizon = 1

    def control(self, k, e, accs):
        t0 = time.perf_counter()
        F, _, _ = kappa_fb(e, self.gains, self.omega0, self.radius, self.M, self.U, chi_ddot=accs[0])
        dt = time.perf_counter() - t0
        return F, {"iterations": None, "solve_time": dt, "status": "law"}


class NMPCController:
    def __init__(self, kind, nmpc):
        self.kind, self.nmpc = kind, nmpc
        self.horizon = nmpc.d.horizon

    @property
    def fallback_steps(self):
        return self.nmpc.fallback_steps

    def control(self, k, e, accs):
        if k == 0:
            sol = self.nmpc.start(e, accs)
            return sol.F[0], {"iterations": sol.iterations, "solve_time": sol.solve_time, "status": "ok"}
        sol, F, kind, it, dt = self.nmpc.step(e, accs)
        return F, {"iterations": it, "solve_time": dt, "status": "ok" if kind is None else f"fallback_{kind}"}


class _Poly:
    def __init__(self, A, b):
        self.A, self.b = np.asarray(A, float), np.asarray(b, float)


def _find(d, key, depth=3):
    if isinstance(d, dict):
        if key in d:
            return d[key]
        if depth:
            for v in d.values():
                r = _find(v, key, depth - 1)
                if r is not None:
                    return r
    return None


def load_terminal(path):
    """terminal_cost and terminal_set (design/terminal.py form) from a stage JSON."""
    data = read_json(path)
    tc, ts = _find(data, "terminal_cost"), _find(data, "terminal_set")
    if tc is None or ts is None:
        raise InputError(path, "terminal_cost/terminal_set", "missing in the artifact")
    return data, tc, ts


def _design_acceleration(data):
    """The trajectory acceleration the terminal ingredients were designed for, if stated."""
    for key in ("max_accel", "nominal_radius", "trajectory_max_acceleration", "max_trajectory_acceleration",
                "trajectory_acceleration",
                "chi_ddot_max", "a_max"):
        v = _find(data, key)
        if isinstance(v, (int, float)):
            return float(v)
    definition = str(_get_path(data, "input_set", "definition") or "")
    if "no nominal input" in definition:          # kappa2.json states it in words (point stabilisation)
        return 0.0
    return None


def _get_path(d, *keys):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def build_controller(kind, case, vf, folder, state_box=None):
    t = case.tuning
    U = _Poly(vf["sets"]["U"]["A"], vf["sets"]["U"]["b"])
    M = np.asarray(vf["M"], float)
    omega0, radius = float(vf["virtual_fault"]["omega0"]), float(vf["virtual_fault"]["radius"])
    g = vf["kappa_fb"]
    gains = FeedbackGains(float(g["k1"]), float(g["k2"]), float(g["k3"]))
    if kind == "kfb":
        return FeedbackController(gains, omega0, radius, M, U, case.robot.mass), None
    fname = {"k1": "kappa1.json", "k2": "kappa2.json"}[kind]
    path = Path(folder) / fname
    if not path.exists():
        raise InputError(case.path, f"--controller {kind}",
                         f"needs {path.parent.name}/{fname} (the terminal ingredients): run "
                         f"`pipeline.py run {case.source}` first")
    data, tc, ts = load_terminal(path)
    data = dict(data, _file={"file": fname, "sha256": sha256_file(path)})
    value = None
    if tc.get("kind") == "scaled_empc_value":      # l_N needs the eMPC value (READINGS K2.11)
        from .kappa2_value import EmpcValue
        ppath = path.parent / str(tc.get("partition", "empc_partition.json"))
        if not ppath.exists():
            raise InputError(path, "terminal_cost.partition", f"{ppath.name} (the eMPC value function) is missing")
        value = EmpcValue(read_json(ppath), where=str(ppath))
    if kind == "k1":
        horizon, Q_e, Q_u = t.k1_horizon, t.k1_Q_e, t.k1_Q_u
    else:
        horizon, Q_e, Q_u = t.k2_horizon, t.k2_Q_e, t.k2_Q_u
    nd = NMPCData(horizon=horizon, Q_e=Q_e, Q_u=Q_u, delta=t.delta, mass=case.robot.mass, omega0=omega0,
                  radius=radius, M=M, U_A=U.A, U_b=U.b, terminal_cost=tc, terminal_set=ts, gains=gains,
                  state_box=None if state_box is None else np.asarray(state_box, float), terminal_value=value)
    return NMPCController(kind, NMPC(nd)), data


# ---------------------------------------------------------------------- progress
class Progress:
    """A one-line progress bar on stderr (no dependency)."""

    def __init__(self, total, label, enabled=True, width=30):
        self.total, self.label, self.enabled, self.width = total, label, enabled, width
        self.last = -1
        self.t0 = time.perf_counter()

    def update(self, k, extra=""):
        if not self.enabled:
            return
        pct = int(100 * k / max(self.total, 1))
        tty = sys.stderr.isatty()
        step = 1 if tty else 10                 # a log file gets a line every 10 %
        if (pct // step == self.last // step and self.last >= 0) and k != self.total:
            return
        self.last = pct
        fill = int(self.width * k / max(self.total, 1))
        bar = "#" * fill + "-" * (self.width - fill)
        el = time.perf_counter() - self.t0
        sys.stderr.write(f"{chr(13) if tty else ''}{self.label} [{bar}] {pct:3d}% {el:6.1f} s {extra:<24}"
                         + ("" if tty else "\n"))
        if k == self.total and tty:
            sys.stderr.write("\n")
        sys.stderr.flush()


# ---------------------------------------------------------------------- simulation
def _num(v):
    v = float(v)
    if v == 0.0:
        return "0.0"
    return repr(v)


def _stats(values, pcts=True):
    v = np.asarray([x for x in values if x is not None], float)
    if not len(v):
        return None
    out = {"median": float(np.median(v)), "max": float(np.max(v))}
    if pcts:
        out["p95"] = float(np.percentile(v, 95))
        out["mean"] = float(np.mean(v))
    return out


def _check_artifacts(case, folder):
    vf_path = Path(folder) / "virtual_fault.json"
    if not vf_path.exists():
        raise InputError(case.path, "-", f"needs {Path(folder).name}/virtual_fault.json: run "
                         f"`pipeline.py run {case.source}` first")
    vf = read_json(vf_path)
    if vf["provenance"]["inputs_sha256"] != case.inputs_sha256:
        raise InputError(case.path, "-", f"{Path(folder).name}/virtual_fault.json was made from other "
                         f"inputs (case or robot file changed): rerun `pipeline.py run {case.source}`")
    return vf


def parse_start(text):
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise InputError("--start", "-", f"expected six numbers c1,c2,c3,c4,omega,alpha, got {text!r}") from None
    if len(vals) != 6 or not all(math.isfinite(v) for v in vals):
        raise InputError("--start", "-", f"expected six finite numbers c1,c2,c3,c4,omega,alpha, got {text!r}")
    return tuple(vals)


def default_start(controller, task):
    return THESIS_STARTS.get((controller, task if task in ("point", "circle") else "file"), DEFAULT_START_OTHER)


def simulate(case, artifacts_dir, controller, task, start, seconds, seed, out_dir, progress=True,
             circle_period=CIRCLE_PERIOD, state_box=None):
    """Run one closed-loop simulation and write log.csv, path.png, states.png and
    metrics.json into ``out_dir``. ``case`` is a Case or a path; ``task`` is "point",
    "circle" or a CSV path; ``start`` is c = (c1, c2, c3, c4, omega, alpha).
    Returns the metrics dict. Raises InfeasibleStartError (after writing metrics.json)
    if an NMPC start is outside its feasible set, InputError for bad input."""
    from . import sim_plots
    if not hasattr(case, "tuning"):
        case = load_case(case)
    if controller not in CONTROLLERS:
        raise InputError("--controller", "-", f"must be one of {', '.join(CONTROLLERS)}, got {controller!r}")
    if not (isinstance(seconds, (int, float)) and seconds > 0 and math.isfinite(seconds)):
        raise InputError("--seconds", "-", f"must be a positive number, got {seconds!r}")
    start = tuple(float(v) for v in start)
    if len(start) != 6:
        raise InputError("--start", "-", "expected six numbers c1,c2,c3,c4,omega,alpha")
    folder = Path(artifacts_dir) / case.name
    vf = _check_artifacts(case, folder)
    ref = make_reference(task, circle_period)
    t = case.tuning
    mass = case.robot.mass
    rho = disk_radius_U(vf["sets"]["U"]["A"], vf["sets"]["U"]["b"])
    a_ref = ref.max_acceleration()
    if mass * a_ref >= rho:
        raise InputError(getattr(ref, "path", task), "-",
                         f"the reference is not dynamically feasible: its peak acceleration "
                         f"{a_ref:.4g} m/s^2 needs m|chi''| = {mass * a_ref:.4g} N, but U holds a disk of "
                         f"only {rho:.4g} N at zero torque (Sec. 2.3.2, (a2))")
    ctrl, tdata = build_controller(controller, case, vf, folder, state_box)
    omega0 = float(vf["virtual_fault"]["omega0"])
    radius = float(vf["virtual_fault"]["radius"])
    fa = float(vf["virtual_fault"]["frame_angle"])
    delta = t.delta
    K = int(round(seconds / delta))
    x0 = robot_state(np.array(start), radius, fa)
    plant = Plant.from_artifacts(case, vf, x0, seed)
    out_dir = Path(out_dir)
    names = case.robot.names
    design_acc = _design_acceleration(tdata) if tdata is not None else None
    meta = {"case": case.name, "controller": controller, "task": ref.name, "reference": ref.describe(),
            "start": list(start), "seconds": round(K * delta, 9), "seed": seed, "delta": delta,
            "delta_env": t.delta_env, "noise_position": t.noise_position,
            "noise_orientation": t.noise_orientation, "horizon": ctrl.horizon if controller != "kfb" else None,
            "omega0": omega0, "radius": radius,
            "reference_feasibility": {"peak_acceleration": a_ref, "nominal_force": mass * a_ref,
                                      "disk_radius_U": rho, "used_fraction": mass * a_ref / rho},
            "terminal_ingredients_designed_for_acceleration": design_acc,
            "provenance": vf["provenance"]}
    if controller != "kfb":
        meta["terminal_artifact"] = tdata["_file"]
        # READINGS S.10: kappa1/kappa2 are designed for a trajectory acceleration (0 for point)
        meta["terminal_guarantee_covers_reference"] = (None if design_acc is None
                                                      else bool(a_ref <= design_acc + 1e-12))
    bar = Progress(K, f"simulate {case.name} {controller} {ref.name}", progress)
    rows, its, times, statuses = [], [], [], []
    impulse = 0.0
    for k in range(K + 1):
        tk = round(k * delta, 9)             # no 49.900000000000006 in the outputs
        c = centre_state(plant.x, radius, fa)
        chi, chid, chidd = ref(tk)
        e = error_state(c, omega0, chi, chid)
        row = {"t": tk, "x": plant.x.copy(), "c": c, "e": e, "chi": chi, "chid": chid, "chidd": chidd}
        if k == K:
            rows.append(row)
            break
        accs = np.array([ref(tk + j * delta)[2] for j in range(ctrl.horizon)])
        try:
            F, info = ctrl.control(k, e, accs)
        except InfeasibleStart as exc:
            s_max = ctrl.nmpc.feasible_extent(e, accs)
            c_s = [float(v) for v in (*(np.asarray(chi) + s_max * (c[:2] - chi)),
                                      *(np.asarray(chid) + s_max * (c[2:4] - chid)),
                                      omega0 + s_max * (c[4] - omega0), c[5])]
            extent = {"s_max": s_max, "start_at_s_max": c_s,
                      "definition": "largest s in [0, 1] such that e = (s e1, .., s e5, alpha) of the "
                                    "start is feasible (phase-1 sigma <= 1e-6; bisection to 2^-14)"}
            metrics = dict(meta, infeasible_start=True, message=str(exc), phase1=ctrl.nmpc.phase1_result,
                           feasible_extent_along_start=extent)
            with _FreshDir(out_dir) as tmp:
                write_json(Path(tmp) / "metrics.json", metrics)
            raise InfeasibleStartError(
                f"{controller} from c = {start}: {exc}. Along the segment from the reference to this "
                f"start the NMPC is feasible up to s = {s_max:.4f} of the way, c = "
                f"({', '.join(f'{v:.4g}' for v in c_s)})") from None
        u_nom = rot3(e[5]).T @ (mass * np.array([accs[0][0], accs[0][1], 0.0]))
        rec = plant.step(F)
        impulse += float(np.sum(np.delete(rec.thrusters, list(case.faults)))) * delta
        its.append(info["iterations"])
        times.append(info["solve_time"])
        statuses.append(info["status"])
        row.update(F=rec.F_applied, F_cmd=rec.F_cmd, u_nom=u_nom, u_bar=rec.F_applied - u_nom,
                   F_body=rec.F_body, thr=rec.thrusters, excess=rec.excess, violation=rec.violation,
                   iterations=info["iterations"], status=info["status"])
        rows.append(row)
        bar.update(k + 1, f"|e1..e4| = {np.linalg.norm(e[:4]):.3f}")
    # ---------------------------------------------------------------- metrics
    tt = np.array([r["t"] for r in rows])
    en = np.array([np.linalg.norm(r["e"][:4]) for r in rows])
    dist = np.array([np.hypot(r["x"][0] - r["chi"][0], r["x"][1] - r["chi"][1]) for r in rows])
    above = np.flatnonzero(en >= CONVERGED)
    if not len(above):
        ttc, kc = 0.0, 0
    elif above[-1] == len(en) - 1:
        ttc, kc = None, None
    else:
        kc = int(above[-1]) + 1
        ttc = float(tt[kc])
    half = len(en) // 2
    metrics = dict(meta)
    metrics.update({
        "infeasible_start": False,
        "time_to_converge": ttc,
        "final_error": float(en[-1]),
        "final_error_state": [float(v) for v in rows[-1]["e"][:5]],
        "max_distance_to_reference": float(dist.max()),
        "final_distance_to_reference": float(dist[-1]),
        "distance_to_reference_after_convergence": None if kc is None else
        {"min": float(dist[kc:].min()), "max": float(dist[kc:].max())},
        "max_error_second_half": float(en[half:].max()),
        "max_abs_e5_after_convergence": None if kc is None else
        float(max(abs(r["e"][4]) for r in rows[kc:])),
        "constraint_violations": int(plant.violations),
        "max_input_excess": float(plant.max_excess),
        "input_tolerance": U_TOL,
        "fallback_steps": int(ctrl.fallback_steps),
        **({"terminal_region_resolves": int(ctrl.nmpc.region_resolves)}
           if getattr(getattr(ctrl, "nmpc", None), "d", None) is not None
           and ctrl.nmpc.d.terminal_value is not None else {}),
        "controller_steps": K,
        "iterations": None if controller == "kfb" else
        {"median": float(np.median(its)), "max": int(np.max(its))},
        "solve_time": dict(_stats(times), machine_dependent=True, unit="s"),
        "impulse_working_thrusters": impulse,
        "definitions": {
            "time_to_converge": f"first sample time after which ||(e1..e4)|| < {CONVERGED} at every "
                                f"later controller sample (null if it never stays)",
            "distance_to_reference": "|robot position (x1, y1) - chi(t)| (approaches r on the orbit)",
            "constraint_violations": f"controller steps whose demand left U by more than {U_TOL} N or "
                                     "could not be allocated within the thruster bounds",
            "solve_time": "wall-clock seconds per controller evaluation; machine-dependent",
            "impulse_working_thrusters": "sum over working thrusters of F_ij * delta (N s)",
        },
    })
    with _FreshDir(out_dir) as tmp:
        tmp = Path(tmp)
        write_text_atomic(tmp / "log.csv", _csv(rows, names))
        sim_plots.plot_path(tmp / "path.png", rows, case.robot, case.faults, fa, radius, ref, meta)
        sim_plots.plot_states(tmp / "states.png", rows, vf, meta)
        write_json(tmp / "metrics.json", metrics)
    return metrics


CSV_COLS = (["t", "x1", "y1", "alpha_body", "x2", "y2", "omega", "c1", "c2", "c3", "c4", "alpha",
             "e1", "e2", "e3", "e4", "e5", "chi1", "chi2", "chi1_dot", "chi2_dot", "chi1_ddot", "chi2_ddot",
             "F_x", "F_y", "T", "Fbar_x", "Fbar_y", "Tbar", "Fnom_x", "Fnom_y", "Tnom",
             "Fbody_x", "Fbody_y", "Tbody"])


def _csv(rows, names):
    head = CSV_COLS + [f"thr_{n}" for n in names] + ["excess", "violation", "iterations", "status"]
    out = [",".join(head)]
    for r in rows:
        vals = [r["t"], *r["x"], *r["c"][:4], r["c"][5], *r["e"][:5], *r["chi"], *r["chid"], *r["chidd"]]
        cells = [_num(v) for v in vals]
        if "F" in r:
            cells += [_num(v) for v in (*r["F"], *r["u_bar"], *r["u_nom"], *r["F_body"], *r["thr"], r["excess"])]
            cells += ["1" if r["violation"] else "0", "" if r["iterations"] is None else str(r["iterations"]),
                      r["status"]]
        else:
            cells += [""] * (len(head) - len(cells))
        out.append(",".join(cells))
    return "\n".join(out) + "\n"


# ---------------------------------------------------------------------- CLI
HELP = """\
Closed-loop simulation of one controller on one task (thesis Ch. 6, Appendix B).

The plant is the full robot dynamics (3.2) with the case's stuck thrusters,
integrated by RK4 at delta_env (tuning.simulation.delta_env, 0.01 s), with
Appendix B's uniform noise on position and orientation (delta_env * U[-0.25, 0.25]
per step, seeded); the controller runs at delta (0.1 s) and acts through the
allocator (Appendix A), thruster bounds enforced at every step.

Controllers:
  kfb   feedback-linearising law (5.2) with truncation (Def. 10)
  k1    NMPC (5.12) with kappa1's terminal ingredients (artifacts/<case>/kappa1.json)
  k2    NMPC (5.12) with kappa2's terminal ingredients (artifacts/<case>/kappa2.json)
  The NMPCs use the case's horizon and weights, the Euler model (5.10), F in U at
  every step and the nominal input (5.11); IPOPT via casadi, built once per run.

Tasks:
  point    stabilise the orbit centre at the origin
  circle   track a circle of radius 2 m through the origin (centre (-2, 0)), angular
           rate 2 pi / --circle-period (default 30 s: 0.209 rad/s, 0.088 m/s^2)
  FILE     a CSV file "time,x,y" (header, then rows; s, m); cubic spline with zero
           end velocities; must be dynamically feasible (m |chi''| inside U)

Start (--start c1,c2,c3,c4,omega,alpha): the orbit-centre state of eq. (4.17); the
fifth entry is omega (rad/s), NOT e5 = omega - omega0. Defaults are the thesis'
starts: kfb and k2 point (5,5,0.1,0,0,0); k1 point (0.5,0.2,0.1,-0.1,0.5,0);
k2 circle (5,5,0.2,0.3,0.5,0); k1 circle (0.2,0.5,-0.1,0.1,0.5,0).

Writes OUT (default artifacts/<case>/sim/<controller>_<task>/): log.csv, path.png
(Fig. 6.2/6.4), states.png (Fig. 6.3), metrics.json (time_to_converge, final_error,
distances to the reference, constraint_violations, solve_time (machine-dependent),
iterations, fallback_steps, ...). Deterministic for a seed except solve_time.

Exit status: 0 ok; 2 bad input (or missing/stale artifacts: run `pipeline.py run
CASE` first); 3 the NMPC has no solution at the start (start outside its feasible
set; reported with the phase-1 diagnosis in OUT/metrics.json, never run with a
relaxed constraint).
"""


def cmd_simulate(args):
    case = load_case(args.case)
    task = args.task
    if task not in ("point", "circle") and not Path(task).exists():
        raise InputError(task, "--task", "expected point, circle or an existing CSV file")
    start = parse_start(args.start) if args.start else default_start(args.controller, task)
    tname = task if task in ("point", "circle") else Path(task).stem
    seconds = args.seconds
    if seconds is None:
        seconds = 60.0
        if task not in ("point", "circle"):
            seconds = math.ceil(SplineReference(task).duration + 10.0)
    out = Path(args.out) if args.out else Path(args.artifacts) / case.name / "sim" / f"{args.controller}_{tname}"
    box = None
    if args.state_box:
        try:
            box = [float(v) for v in args.state_box.split(",")]
        except ValueError:
            box = []
        if len(box) != 5 or not all(v > 0 and math.isfinite(v) for v in box):
            raise InputError("--state-box", "-", "expected five positive numbers e1,e2,e3,e4,e5")
    try:
        m = simulate(case, args.artifacts, args.controller, task, start, seconds, args.seed, out,
                     progress=not args.quiet, circle_period=args.circle_period, state_box=box)
    except InfeasibleStartError as exc:
        print(f"error: infeasible start: {exc}", file=sys.stderr)
        print(f"(diagnosis written to {out / 'metrics.json'})", file=sys.stderr)
        return EXIT_INFEASIBLE
    ttc = m["time_to_converge"]
    print(f"{case.name} {args.controller} {tname}: wrote {out}; time_to_converge "
          f"{'never' if ttc is None else f'{ttc:.1f} s'}, final error {m['final_error']:.4f}, "
          f"violations {m['constraint_violations']}, fallback steps {m['fallback_steps']}", file=sys.stderr)
    return 0


def register(subparsers):
    """Add the ``simulate`` subcommand (call with the object from add_subparsers())."""
    p = subparsers.add_parser("simulate", help="closed-loop simulation of kfb, k1 or k2 (Ch. 6)",
                              description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("case", help="case YAML (its artifacts must exist: pipeline.py run CASE)")
    p.add_argument("--controller", required=True, choices=CONTROLLERS, help="kfb, k1 or k2")
    p.add_argument("--task", required=True, metavar="point|circle|FILE",
                   help="point stabilisation, the 2 m circle, or a CSV trajectory file (time,x,y)")
    p.add_argument("--start", metavar="c1,c2,c3,c4,w,alpha",
                   help="orbit-centre start (eq. 4.17; 5th entry omega); default: the thesis' start")
    p.add_argument("--seconds", type=float, help="simulated time in s (default 60; FILE: its duration + 10)")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    p.add_argument("--out", help="output folder (default artifacts/<case>/sim/<controller>_<task>)")
    p.add_argument("--artifacts", default=str(DEFAULT_ARTIFACTS),
                   help="design artifact directory to read (default artifacts/)")
    p.add_argument("--circle-period", type=float, default=CIRCLE_PERIOD,
                   help=f"period of the circle task in s (default {CIRCLE_PERIOD:g})")
    p.add_argument("--state-box", metavar="e1,e2,e3,e4,e5",
                   help="optional state constraint X of (5.12): |e_i| <= value (NMPC only)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_simulate)
    return p
