"""The controllers of a closed-loop run: kappa_fb (5.2) with truncation, and the NMPC (5.12) with
kappa1's or kappa2's terminal ingredients read from the case's stage JSON."""
import time
from pathlib import Path

import numpy as np

from design.artifacts import read_json, sha256_file
from design.errors import InputError
from design.orbit.kappa_fb import FeedbackGains, kappa_fb
from design.sim.nmpc import NMPC, NMPCData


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
        from design.kappa2.value_cost import EmpcValue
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
