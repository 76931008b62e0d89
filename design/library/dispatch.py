"""Dispatch of a detected fault onto the fault library, Python reference (issue 13;
READINGS L2, L3). The C package (design/codegen/library.py) is tested against this module.

``dispatch(library, failed)`` classifies the stuck forces (0 or f_max, within
``STUCK_TOL`` relative to f_max), finds the scenario's row of the dispatch table and
returns its entry and the group element g = (perm, Q, det Q) that maps the scenario onto
the entry's representative. ``Isometry`` applies g to the robot's own state on the way in
and to the representative's thruster commands on the way out:

  thrusters   f_own[i] = f_rep[perm[i]]                  (D[:, perm[i]] = L D[:, i])
  state       (p, v) -> W (p, v),  alpha -> det Q * alpha + psi,  omega -> det Q * omega
              with W = I for rotations, W = diag(1, -1) for reflections and R(psi) = W Q^T,
              so that W R(alpha) = R(alpha') Q: the representative's body force Q F maps back
              onto the robot's own (READINGS L2). The reference point (the origin) is fixed.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from design.orbit.allocator import allocate_qp, pair_allocator
from design.case import load_case
from design.orbit.artifact import read_orbit
from design.terminal.artifact import read_terminal
from design.library.tables import load_entry_partition
from design.empc.laws import table_mu
from design.kappa2.certificate import terminal_control_batch
from design.orbit.kappa_fb import FeedbackGains, kappa_fb
from design.orbit.orbit_model import centre_state, error_state

STUCK_TOL = 1e-9           # relative to f_max: |f - 0| or |f - f_max| <= STUCK_TOL * f_max


@dataclass(frozen=True)
class Isometry:
    perm: tuple
    Q: np.ndarray
    det: int

    @classmethod
    def from_json(cls, g):
        return cls(tuple(int(p) for p in g["perm"]), np.asarray(g["Q"], float), int(g["det"]))

    @property
    def W(self):
        return np.eye(2) if self.det > 0 else np.diag([1.0, -1.0])

    @property
    def psi(self):
        R = self.W @ self.Q.T
        return float(np.arctan2(R[1, 0], R[0, 0]))

    def state_in(self, x):
        """Robot state (x1, y1, alpha, x2, y2, omega), eq. (3.2), into the representative's."""
        x = np.asarray(x, float)
        W = self.W
        p, v = W @ x[[0, 1]], W @ x[[3, 4]]
        return np.array([p[0], p[1], self.det * x[2] + self.psi, v[0], v[1], self.det * x[5]])

    def forces_out(self, f_rep):
        """The representative's thruster forces as the robot's own."""
        f_rep = np.asarray(f_rep, float)
        return np.array([f_rep[j] for j in self.perm])

    def body_force_out(self, F_rep):
        """A body force (F_x, F_y, T) of the representative as the robot's own: L^-1 F."""
        F_rep = np.asarray(F_rep, float)
        return np.concatenate([self.Q.T @ F_rep[:2], [self.det * F_rep[2]]])


@dataclass(frozen=True)
class Dispatch:
    status: str            # "ok" | "not_in_library"
    entry: dict = None
    element: int = -1
    isometry: Isometry = None
    reason: str = ""


def classify_stuck(robot, failed, tol=STUCK_TOL):
    """{index: force} snapped to exactly 0 or f_max, or None with a reason."""
    out = {}
    for i, f in failed.items():
        fm = robot.thrusters[i].f_max
        if not np.isfinite(f):
            return None, f"{robot.thrusters[i].name}: stuck force {f!r} is not finite"
        if abs(f) <= tol * fm:
            out[i] = 0.0
        elif abs(f - fm) <= tol * fm:
            out[i] = fm
        else:
            return None, f"{robot.thrusters[i].name}: stuck force {f!r} N is neither 0 nor f_max = {fm!r} N"
    return out, ""


def dispatch(library, robot, failed, tol=STUCK_TOL):
    """Entry and group element of a detected fault {thruster index: stuck force}."""
    snapped, why = classify_stuck(robot, failed, tol)
    if snapped is None:
        return Dispatch("not_in_library", reason=why)
    key = {robot.thrusters[i].name: f for i, f in sorted(snapped.items())}
    for row in library["dispatch"]:
        if row["failed"] == key:
            g = library["group"][row["element"]]
            return Dispatch("ok", library["entries"][row["class"]], row["element"], Isometry.from_json(g))
    return Dispatch("not_in_library", reason=f"{len(key)} failed thrusters: the library holds at most "
                                             f"{library['max_failures']}")


class EntryController:
    """kappa_fb and the eMPC terminal controller (5.43) of one design folder, robot state in,
    all thruster forces out (point stabilisation at the origin)."""

    def __init__(self, folder, robot, case=None):
        """``folder`` holds the design of ``case``; by default a library entry, library/entries/<name>,
        whose case file is library/cases/<name>.yaml."""
        folder = Path(folder)
        if case is None:
            case = load_case(folder.parent.parent / "cases" / f"{folder.name}.yaml")
        orbit = read_orbit(folder, case)                 # the typed readers check schema and provenance
        k2 = read_terminal(folder, case, "kappa2")
        part = load_entry_partition(folder / "empc_partition.json")
        self.robot = robot
        self.faults = {robot.index(n): f for n, f in orbit.failed.items()}
        self.omega0, self.radius, self.frame_angle = orbit.omega0, orbit.radius, orbit.frame_angle
        self.T, self.F_virt_local = orbit.frame_rotation, orbit.F_virt_local
        self.M, self.delta = orbit.M, orbit.delta
        self.U = type("U", (), {"A": orbit.U_A, "b": orbit.U_b})()
        self.gains = FeedbackGains(*orbit.gains)
        self.k_w = k2.k_w
        self.axes, self.table = part.axes, part.table
        self._pairs = pair_allocator(robot, self.faults)

    def error(self, x):
        return error_state(centre_state(np.asarray(x, float), self.radius, self.frame_angle), self.omega0)

    def thrusters(self, F_local):
        """F (local frame, excluding F_virt) -> all thruster forces (S.6, Appendix A)."""
        F_body = self.T.T @ (np.asarray(F_local, float) + self.F_virt_local)
        alloc = self._pairs.allocate(F_body) if self._pairs else allocate_qp(self.robot, self.faults, F_body)
        return alloc.forces if alloc.feasible else np.full(self.robot.n, np.nan)

    def kappa_fb(self, x):
        F, _, _ = kappa_fb(self.error(x), self.gains, self.omega0, self.radius, self.M, self.U)
        return self.thrusters(F)

    def empc_terminal(self, x):
        """(5.43) with the eMPC law; NaN outside the eMPC partition."""
        E = self.error(x)[None, :]
        mu, found = table_mu(self.table, self.axes, E)
        if not found[0]:
            return np.full(self.robot.n, np.nan)
        F = terminal_control_batch(E, mu, self.M, self.omega0, self.radius, self.delta, self.k_w)[0]
        return self.thrusters(F)


class DispatchedController:
    """The library's controller for the robot's own fault: isometry in, entry, isometry out."""

    def __init__(self, entry_controller, isometry):
        self.entry, self.iso = entry_controller, isometry

    def kappa_fb(self, x):
        return self.iso.forces_out(self.entry.kappa_fb(self.iso.state_in(x)))

    def empc_terminal(self, x):
        return self.iso.forces_out(self.entry.empc_terminal(self.iso.state_in(x)))
