"""The controllers of a closed-loop run: kappa_fb (5.2) with truncation, and the NMPC (5.12) with
kappa1's or kappa2's terminal ingredients read from the case's stage JSON."""
import time
from dataclasses import replace
from pathlib import Path

from design.errors import InputError
from design.geometry.halfspaces import HPolytope
from design.orbit.kappa_fb import FeedbackGains, kappa_fb
from design.sim.nmpc import NMPC, nmpc_data
from design.terminal.artifact import read_terminal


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


def _closed_loop(folder, terminal, case):
    """The closed-loop eMPC cost of the terminal cost on the law table it names (design/empc/closed_loop.py;
    the law partition read by design/empc/artifact.py, provenance checked)."""
    from design.empc.artifact import load_empc_partition
    from design.empc.closed_loop import closed_loop_terminal
    path = Path(folder) / str(terminal.terminal_cost.get("law_table", "empc_partition.json"))
    if not path.exists():
        raise InputError(Path(folder) / terminal.file, "terminal_cost.law_table",
                         f"{path.name} (the eMPC law table) is missing")
    return closed_loop_terminal(terminal.terminal_cost, load_empc_partition(path, case).table,
                                where=str(Path(folder) / terminal.file))


def build_controller(kind, case, orbit, folder, state_box=None, runtime="python"):
    """(controller, terminal ingredients or None) for ``kind`` in kfb, k1, k2; ``orbit`` is the
    case's design/orbit/artifact.py Orbit, the terminal ingredients are read (and their provenance
    checked) from ``folder``. ``runtime`` "c" solves the NMPC with the compiled C runtime."""
    U = HPolytope.of(orbit.U_A, orbit.U_b)
    gains = FeedbackGains(*orbit.gains)
    if kind == "kfb":
        return FeedbackController(gains, orbit.omega0, orbit.radius, orbit.M, U, case.robot.mass), None
    terminal = read_terminal(folder, case, {"k1": "kappa1", "k2": "kappa2"}[kind])
    nd = nmpc_data(kind, case, orbit, terminal.terminal_cost, terminal.terminal_set, state_box)
    if terminal.terminal_cost.get("kind") == "empc_closed_loop_cost":   # l_N needs J on the law table
        nd = replace(nd, terminal_value=_closed_loop(folder, terminal, case))
    if runtime == "c":                       # the compiled C runtime (issue 12, READINGS N1)
        from design.sim.nmpc_c import CNMPC
        return NMPCController(kind, CNMPC(nd)), terminal
    return NMPCController(kind, NMPC(nd)), terminal
