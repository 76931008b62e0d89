"""The simulated robot (Ch. 6, Appendix B): full dynamics (3.2) with the stuck
thrusters, RK4 at delta_env, Appendix B's uniform noise, and the allocator between
the controller and the thrusters.

The chain from a controller output to the motion, one controller step (delta):

  1. The controller returns F = (F_x, F_y, T) in the *local* frame, excluding the
     virtual fault: F in U = U_res - F_virt (eq. 4.3). (kappa_fb: law (5.2) and
     truncation (Def. 10), F = M^-1 R^-1 u, eq. 4.19; kappa1/kappa2: the NMPC (5.12),
     F = u_bar + R^-1 u_tilde with the nominal input (5.11).)
  2. (READINGS S.5) A demand outside U by more than ``U_TOL`` (N) counts as a constraint violation;
     anything outside U (also below U_TOL: the NLP solver's constraint tolerance) is
     truncated into U along its ray (Def. 10) before it is allocated, so the
     thrusters never receive a command outside their bounds.
  3. (READINGS S.6) The thrusters' resultant in the body frame, *including* the stuck thrusters:
     F_body = T^T (F + F_virt,local), T = ``frame_rotation`` (F_local = T F_body,
     Sec. 4.4, READINGS V3). Since U = T (U_res - F_virt), F in U <=> F_body in U_res.
  4. Allocation (Appendix A): thruster forces F_ij with F_body = D F_ij (eq. 3.3),
     the stuck ones at their stuck force (so D F_ij = D F_ij,working + F_fault,
     eq. 3.2), working ones in [0, f_max] (eq. 3.5). The explicit pair allocator
     (A.5-A.9) for four opposing pairs, else the QP (A.1). An infeasible demand is a
     constraint violation (it cannot happen after step 2 up to round-off).
  5. The realised resultant D F_ij drives (3.2), held constant over delta and
     integrated by classical RK4 with step delta_env (delta / delta_env steps).
  6. After every RK4 step, Appendix B's noise (READINGS S.2): x1, y1 += delta_env U[-p, p] and
     alpha += delta_env U[-q, q], p = noise_position (m/s), q = noise_orientation
     (rad/s) (thesis Ch. 6 footnote 2: the bound over one second stays +-0.25).
     One seeded numpy Generator (PCG64) draws three uniforms per step in the order
     (x1, y1, alpha), so a run is reproducible bit for bit for a seed.
"""

from dataclasses import dataclass, field

import numpy as np

from design.geometry.halfspaces import HPolytope
from design.orbit.allocator import allocate_qp, pair_allocator
from design.orbit.kappa_fb import truncate
from design.orbit.orbit_model import plant_rhs

U_TOL = 1e-6          # N: demands outside U by more than this count as violations
BOUND_TOL = 1e-9      # N: thruster forces outside [0, f_max] by more than this count


def rk4_step(x, F_body, mass, inertia, h):
    """One classical Runge-Kutta step of (3.2) with the body-frame resultant held."""
    k1 = plant_rhs(x, F_body, mass, inertia)
    k2 = plant_rhs(x + 0.5 * h * k1, F_body, mass, inertia)
    k3 = plant_rhs(x + 0.5 * h * k2, F_body, mass, inertia)
    k4 = plant_rhs(x + h * k3, F_body, mass, inertia)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


@dataclass
class StepRecord:
    """What the plant did with one controller output."""
    F_cmd: np.ndarray          # the controller's F (local frame, excl. F_virt)
    F_applied: np.ndarray      # after truncation into U (local frame)
    F_body: np.ndarray         # realised resultant D F_ij, body frame, incl. F_fault
    thrusters: np.ndarray      # F_ij (N), all thrusters, stuck ones at their force
    excess: float              # max(A F_cmd - b) (N); <= 0 inside U
    violation: bool            # demand outside U beyond U_TOL, or allocation infeasible


@dataclass
class Plant:
    """Robot (3.2) with stuck thrusters, allocator and noise (Appendix B)."""
    robot: object
    faults: dict
    U: HPolytope
    frame_rotation: np.ndarray
    F_virt_local: np.ndarray
    delta: float
    delta_env: float
    noise_position: float
    noise_orientation: float
    rng: np.random.Generator
    x: np.ndarray
    t: float = 0.0
    violations: int = 0
    max_excess: float = -np.inf
    _pairs: object = field(default=None, repr=False)

    @classmethod
    def from_artifacts(cls, case, orbit, x0, seed):
        """Build from the case (robot, faults, Appendix B simulation tuning) and the
        orbit stage's artifact (design/orbit/artifact.py: U, frame, F_virt)."""
        t = case.tuning
        p = cls(robot=case.robot, faults=dict(case.faults), U=HPolytope.of(orbit.U_A, orbit.U_b),
                frame_rotation=orbit.frame_rotation, F_virt_local=orbit.F_virt_local,
                delta=t.delta, delta_env=t.delta_env, noise_position=t.noise_position,
                noise_orientation=t.noise_orientation, rng=np.random.default_rng(seed),
                x=np.asarray(x0, float).copy())
        p._pairs = pair_allocator(case.robot, case.faults)
        return p

    @property
    def substeps(self):
        return int(round(self.delta / self.delta_env))

    def allocate(self, F_body):
        if self._pairs is not None:
            return self._pairs.allocate(F_body)
        return allocate_qp(self.robot, self.faults, F_body)

    def bounds_ok(self, forces):
        ub = self.robot.f_max.copy()
        lo = np.zeros(self.robot.n)
        for i, f in self.faults.items():
            lo[i] = ub[i] = f
        return bool(np.all(forces >= lo - BOUND_TOL) and np.all(forces <= ub + BOUND_TOL))

    def apply(self, F_local):
        """Steps 2-4 of the module docstring: the thruster forces for a demand."""
        F_cmd = np.asarray(F_local, float)
        excess = self.U.excess(F_cmd)
        violation = excess > U_TOL
        F_app = truncate(F_cmd, self.U)[0] if excess > 0.0 else F_cmd
        F_body = self.frame_rotation.T @ (F_app + self.F_virt_local)
        alloc = self.allocate(F_body)
        forces = alloc.forces
        if not alloc.feasible or not self.bounds_ok(forces):
            violation = True
            forces = np.clip(forces, 0.0, self.robot.f_max)
            for i, f in self.faults.items():
                forces[i] = f
        return StepRecord(F_cmd, F_app, self.robot.D @ forces, forces, excess, bool(violation))

    def step(self, F_local):
        """Hold a controller output for one controller period delta."""
        rec = self.apply(F_local)
        self.violations += rec.violation
        self.max_excess = max(self.max_excess, rec.excess)
        m, J, h = self.robot.mass, self.robot.inertia, self.delta_env
        scale = np.array([self.noise_position, self.noise_position, self.noise_orientation]) * h
        x = self.x
        for _ in range(self.substeps):
            x = rk4_step(x, rec.F_body, m, J, h)
            x[:3] = x[:3] + scale * self.rng.uniform(-1.0, 1.0, size=3)
        self.x = x
        self.t += self.delta
        return rec
