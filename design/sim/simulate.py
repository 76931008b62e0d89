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

import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from design.artifacts import StagingDir, write_atomic, write_json
from design.case import load_case
from design.errors import InputError
from design.orbit.orbit_model import centre_state, error_state, robot_state, rot3
from design.progress import Progress
from design.orbit.artifact import Orbit, read_orbit
from design.sim.controllers import build_controller
from design.sim.log import log_csv
from design.sim.metrics import closed_loop_metrics
from design.sim.nmpc import InfeasibleStart
from design.sim.plant import Plant
from design.sim.references import CIRCLE_PERIOD, disk_radius_U, make_reference

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_ARTIFACTS = ROOT / "artifacts"
EXIT_INFEASIBLE = 3
CONTROLLERS = ("kfb", "k1", "k2")
RUNTIMES = ("python", "c")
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


@dataclass(frozen=True)
class Experiment:
    """One closed-loop run to simulate: ``controller`` kfb, k1 or k2; ``task`` "point", "circle" or a
    CSV path; ``start`` c = (c1, c2, c3, c4, omega, alpha) (4.17); ``seconds`` of simulated time;
    the noise ``seed``; the circle's period; the NMPC's state box X (five positive bounds, or None);
    ``runtime`` "python" or "c" (the generated C NMPC)."""
    controller: str
    task: str
    start: tuple
    seconds: float
    seed: int = 0
    circle_period: float = CIRCLE_PERIOD
    state_box: tuple = None
    runtime: str = "python"


@dataclass(frozen=True)
class _Run:
    """What the sampling loop needs: the case, its orbit artifact, the reference and the controller."""
    case: object
    orbit: Orbit
    ref: object
    ctrl: object
    controller: str
    omega0: float
    radius: float
    frame_angle: float
    steps: int


def _checked(case, controller, seconds, start, runtime="python", state_box=None):
    if not hasattr(case, "tuning"):
        case = load_case(case)
    if controller not in CONTROLLERS:
        raise InputError("--controller", "-", f"must be one of {', '.join(CONTROLLERS)}, got {controller!r}")
    if runtime not in RUNTIMES:
        raise InputError("--runtime", "-", f"must be one of {', '.join(RUNTIMES)}, got {runtime!r}")
    if runtime == "c" and state_box is not None:
        raise InputError("--state-box", "-", "the C NMPC runtime has no state constraint X: use --runtime python")
    if not (isinstance(seconds, (int, float)) and seconds > 0 and math.isfinite(seconds)):
        raise InputError("--seconds", "-", f"must be a positive number, got {seconds!r}")
    start = tuple(float(v) for v in start)
    if len(start) != 6:
        raise InputError("--start", "-", "expected six numbers c1,c2,c3,c4,omega,alpha")
    return case, start


def _reference_feasibility(case, orbit, ref, task):
    """m |chi''| must fit in U's zero-torque force disk (Sec. 2.3.2, (a2); READINGS S.1)."""
    mass = case.robot.mass
    rho = disk_radius_U(orbit.U_A, orbit.U_b)
    a_ref = ref.max_acceleration()
    if mass * a_ref >= rho:
        raise InputError(getattr(ref, "path", task), "-",
                         f"the reference is not dynamically feasible: its peak acceleration "
                         f"{a_ref:.4g} m/s^2 needs m|chi''| = {mass * a_ref:.4g} N, but U holds a disk of "
                         f"only {rho:.4g} N at zero torque (Sec. 2.3.2, (a2))")
    return {"peak_acceleration": a_ref, "nominal_force": mass * a_ref,
            "disk_radius_U": rho, "used_fraction": mass * a_ref / rho}


def _meta(run, start, seed, feasibility, terminal, runtime="python"):
    t, ref, controller = run.case.tuning, run.ref, run.controller
    design_acc = terminal.design_acceleration if terminal is not None else None
    meta = {"case": run.case.name, "controller": controller, "runtime": runtime, "task": ref.name,
            "reference": ref.describe(),
            "start": list(start), "seconds": round(run.steps * t.delta, 9), "seed": seed, "delta": t.delta,
            "delta_env": t.delta_env, "noise_position": t.noise_position,
            "noise_orientation": t.noise_orientation, "horizon": run.ctrl.horizon if controller != "kfb" else None,
            "omega0": run.omega0, "radius": run.radius,
            "reference_feasibility": feasibility,
            "terminal_ingredients_designed_for_acceleration": design_acc,
            "provenance": run.orbit.provenance}
    if controller != "kfb":
        meta["terminal_artifact"] = {"file": terminal.file, "sha256": terminal.sha256}
        # READINGS S.10: kappa1/kappa2 are designed for a trajectory acceleration (0 for point)
        meta["terminal_guarantee_covers_reference"] = (None if design_acc is None
                                                      else bool(feasibility["peak_acceleration"] <= design_acc + 1e-12))
    return meta


def _infeasible_start(run, exc, e, c, chi, chid, accs, meta, start, out_dir):
    """Write the phase-1 diagnosis (metrics.json only) and raise InfeasibleStartError."""
    nmpc, omega0 = run.ctrl.nmpc, run.omega0
    s_max = nmpc.feasible_extent(e, accs)
    c_s = [float(v) for v in (*(np.asarray(chi) + s_max * (c[:2] - chi)),
                              *(np.asarray(chid) + s_max * (c[2:4] - chid)),
                              omega0 + s_max * (c[4] - omega0), c[5])]
    extent = {"s_max": s_max, "start_at_s_max": c_s,
              "definition": "largest s in [0, 1] such that e = (s e1, .., s e5, alpha) of the "
                            "start is feasible (phase-1 sigma <= 1e-6; bisection to 2^-14)"}
    metrics = dict(meta, infeasible_start=True, message=str(exc), phase1=nmpc.phase1_result,
                   feasible_extent_along_start=extent)
    with _FreshDir(out_dir) as tmp:
        write_json(Path(tmp) / "metrics.json", metrics)
    raise InfeasibleStartError(
        f"{run.controller} from c = {start}: {exc}. Along the segment from the reference to this "
        f"start the NMPC is feasible up to s = {s_max:.4f} of the way, c = "
        f"({', '.join(f'{v:.4g}' for v in c_s)})") from None


def _closed_loop(run, plant, meta, start, out_dir, bar):
    """Sample the controller at delta, hold its force for one step of the plant; one row per sample."""
    case, ref, ctrl, delta = run.case, run.ref, run.ctrl, run.case.tuning.delta
    mass = case.robot.mass
    rows, log = [], {"iterations": [], "solve_time": [], "status": [], "impulse": 0.0}
    for k in range(run.steps + 1):
        tk = round(k * delta, 9)             # no 49.900000000000006 in the outputs
        c = centre_state(plant.x, run.radius, run.frame_angle)
        chi, chid, chidd = ref(tk)
        e = error_state(c, run.omega0, chi, chid)
        row = {"t": tk, "x": plant.x.copy(), "c": c, "e": e, "chi": chi, "chid": chid, "chidd": chidd}
        if k == run.steps:
            rows.append(row)
            break
        accs = np.array([ref(tk + j * delta)[2] for j in range(ctrl.horizon)])
        try:
            F, info = ctrl.control(k, e, accs)
        except InfeasibleStart as exc:
            _infeasible_start(run, exc, e, c, chi, chid, accs, meta, start, out_dir)
        u_nom = rot3(e[5]).T @ (mass * np.array([accs[0][0], accs[0][1], 0.0]))
        rec = plant.step(F)
        log["impulse"] += float(np.sum(np.delete(rec.thrusters, list(case.faults)))) * delta
        for key in ("iterations", "solve_time", "status"):
            log[key].append(info[key])
        row.update(F=rec.F_applied, F_cmd=rec.F_cmd, u_nom=u_nom, u_bar=rec.F_applied - u_nom,
                   F_body=rec.F_body, thr=rec.thrusters, excess=rec.excess, violation=rec.violation,
                   iterations=info["iterations"], status=info["status"])
        rows.append(row)
        bar.update(k + 1, f"|e1..e4| = {np.linalg.norm(e[:4]):.3f}")
    return rows, log


def simulate(case, artifacts_dir, experiment, out_dir, progress=True, plots=True):
    """Run one closed-loop simulation (an Experiment) and write log.csv, path.png, states.png and
    metrics.json into ``out_dir``. ``case`` is a Case or a path. ``plots=False`` leaves out the
    two PNGs (~1 CPU s of matplotlib a run), for callers that read only the log and the metrics
    (the closed-loop tests); the command line always writes them. Returns the metrics dict. Raises
    InfeasibleStartError (after writing metrics.json) if an NMPC start is outside its feasible set,
    InputError for bad input."""
    from design.sim import plots as sim_plots
    ex = experiment
    case, start = _checked(case, ex.controller, ex.seconds, ex.start, ex.runtime, ex.state_box)
    folder = Path(artifacts_dir) / case.name
    orbit = read_orbit(folder, case)
    ref = make_reference(ex.task, ex.circle_period)
    feasibility = _reference_feasibility(case, orbit, ref, ex.task)
    ctrl, terminal = build_controller(ex.controller, case, orbit, folder, ex.state_box, ex.runtime)
    run = _Run(case, orbit, ref, ctrl, ex.controller, orbit.omega0, orbit.radius, orbit.frame_angle,
               int(round(ex.seconds / case.tuning.delta)))
    plant = Plant.from_artifacts(case, orbit, robot_state(np.array(start), run.radius, run.frame_angle), ex.seed)
    out_dir = Path(out_dir)
    meta = _meta(run, start, ex.seed, feasibility, terminal, ex.runtime)
    bar = Progress(run.steps, f"simulate {case.name} {ex.controller} {ref.name}", progress)
    rows, log = _closed_loop(run, plant, meta, start, out_dir, bar)
    metrics = closed_loop_metrics(meta, rows, plant, ctrl, log, ex.controller == "kfb")
    with _FreshDir(out_dir) as tmp:
        tmp = Path(tmp)
        write_atomic(tmp / "log.csv", log_csv(rows, case.robot.names))
        if plots:
            sim_plots.plot_path(tmp / "path.png", rows, case.robot, case.faults, run.frame_angle, run.radius, ref, meta)
            sim_plots.plot_states(tmp / "states.png", rows, orbit, meta)
        write_json(tmp / "metrics.json", metrics)
    return metrics
