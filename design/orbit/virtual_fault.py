"""Stage "virtual fault": the micro-orbit of Ch. 4.

F_virt is the centre of the largest Euclidean ball in U_res whose centre has zero
torque (eq. 4.4, mixed units N, N, N m as written; READINGS V1). The maximiser can
be non-unique (a segment of centres); we then take the centre needing the least
compensation ||F_fault - F_virt|| (READINGS V2), which is unique. Then
omega0 = sqrt(||F_virt|| / (m r)) (eq. 4.6), the frame rotation putting F_virt on
local +y (Sec. 4.4), F_comp = F_fault - F_virt (eq. 4.2), U = U_res - F_virt
(eq. 4.3) in that frame, and M (eq. 4.15).
"""

from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from scipy.optimize import linprog

from design.errors import DesignError, NotApplicable
from design.orbit.input_sets import Polytope, fault_force, torque_range, classify, u_rem, u_res

LP_REL_TOL = 1e-7


@dataclass(frozen=True)
class MicroOrbit:
    fault_case: str
    orientation_controllable: bool
    F_fault: np.ndarray
    F_virt: np.ndarray        # original body frame, torque 0
    ball_radius: float
    omega0: float
    radius: float
    frame_angle: float        # rad; local frame = body frame rotated by this angle
    frame_rotation: np.ndarray  # 3x3, F_local = frame_rotation @ F_body
    F_comp: np.ndarray        # original body frame
    U_rem: Polytope
    U_res: Polytope
    U: Polytope               # U = U_res - F_virt, in the local (rotated) frame
    M: np.ndarray


def frame_rotation(angle):
    """T with F_local = T F_body for a local frame rotated by ``angle`` (Sec. 4.4)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def input_map(mass, inertia, radius):
    """M of eq. (4.15): u_check = M F."""
    return np.array([[1.0 / mass, 0.0, -radius / inertia], [0.0, 1.0 / mass, 0.0], [0.0, 0.0, 1.0 / inertia]])


def _largest_ball(P):
    """Eq. (4.4) with cvxpy + Clarabel: max xi s.t. a_i.(Fx, Fy, 0) + xi ||a_i|| <= b_i."""
    F, xi = cp.Variable(2), cp.Variable()
    A2 = P.A[:, :2]
    cons = [A2 @ F + xi <= P.b]            # rows of A are unit vectors
    prob = cp.Problem(cp.Maximize(xi), cons)
    prob.solve(solver=cp.CLARABEL)
    if prob.status != cp.OPTIMAL:
        raise DesignError(f"virtual fault LP (4.4): solver status {prob.status}")
    # independent check of the optimal value with HiGHS
    res = linprog(c=[0, 0, -1], A_ub=np.hstack([A2, np.ones((len(P.b), 1))]), b_ub=P.b,
                  bounds=[(None, None)] * 3, method="highs")
    if res.status != 0:
        raise DesignError(f"virtual fault LP (4.4): HiGHS cross-check failed ({res.message})")
    scale = max(1.0, float(np.abs(P.b).max()))
    if abs(-res.fun - float(xi.value)) > LP_REL_TOL * scale:
        raise DesignError(f"virtual fault LP (4.4): Clarabel {float(xi.value)!r} and HiGHS {-res.fun!r} disagree")
    return -res.fun


def _optimal_centre(P, xi_star, F_fault):
    """The centre of eq. (4.4) from the rows that are tight at the optimum, by exact
    linear algebra (not the solver's last digits). If the tight rows leave a segment
    of optimal centres, take the point of the segment closest to F_fault: the least
    compensation ||F_comp|| (READINGS V2). Unique and reproducible."""
    A2 = P.A[:, :2]
    scale = max(1.0, float(np.abs(P.b).max()))
    res = linprog(c=[0, 0, -1], A_ub=np.hstack([A2, np.ones((len(P.b), 1))]), b_ub=P.b,
                  bounds=[(None, None)] * 3, method="highs")
    slack = P.b - A2 @ res.x[:2] - xi_star
    tight = slack <= LP_REL_TOL * scale
    T = np.hstack([A2[tight], np.ones((int(tight.sum()), 1))])
    sol, *_ = np.linalg.lstsq(T, P.b[tight], rcond=None)
    if np.linalg.matrix_rank(T, tol=1e-9) == 3:
        F = sol[:2]
    else:                               # a segment of optimal centres along v
        v = np.linalg.svd(T)[2][-1]
        v = v[:2] / np.linalg.norm(v[:2])
        F0 = sol[:2]
        t_opt = float(v @ (F_fault[:2] - F0))
        rows = ~tight
        av = A2[rows] @ v
        room = P.b[rows] - A2[rows] @ F0 - xi_star
        hi = np.min(room[av > 1e-12] / av[av > 1e-12], initial=np.inf)
        lo = np.max(room[av < -1e-12] / av[av < -1e-12], initial=-np.inf)
        F = F0 + min(max(t_opt, lo), hi) * v
    F_virt = np.array([F[0], F[1], 0.0])
    F_virt[np.abs(F_virt) < 1e-15 * scale] = 0.0
    radius = P.margin(F_virt)
    if abs(radius - xi_star) > LP_REL_TOL * scale:
        raise DesignError(f"virtual fault: ball radius {radius!r} at the centre differs from the optimum {xi_star!r}")
    return F_virt, radius


def micro_orbit(robot, faults, radius):
    """The micro-orbit of a scenario; raises NotApplicable for C1/C4 or no interior."""
    Ures = u_res(robot, faults)
    case, orient = classify(Ures, torque_range(robot, faults))
    if case in ("C1", "C4"):
        why = "0 is in the interior of U_res: compensate the fault instead" if case == "C1" else \
            "no (f_x, f_y, 0) in the interior of U_res: the torque is not controllable"
        raise NotApplicable(f"fault case {case}: micro-orbiting does not apply ({why})")
    if Ures.dim < 3:
        raise NotApplicable(f"U_res has dimension {Ures.dim} (no interior): micro-orbiting does not apply")
    if not orient:
        raise NotApplicable(f"fault case {case} without torque control (no (f_x, f_y, 0) in the interior of "
                            "U_res): micro-orbiting does not apply")
    F_fault = fault_force(robot, faults)
    xi = _largest_ball(Ures)
    if xi <= Ures.tol:
        raise NotApplicable("no ball with zero torque fits in U_res (U would have no interior): "
                            "micro-orbiting does not apply")
    F_virt, ball = _optimal_centre(Ures, xi, F_fault)
    norm = float(np.hypot(F_virt[0], F_virt[1]))
    if norm <= Ures.tol:
        raise NotApplicable("F_virt = 0: the fault can be compensated, micro-orbiting does not apply")
    omega0 = float(np.sqrt(norm / (robot.mass * radius)))                    # eq. (4.6)
    angle = float(np.arctan2(F_virt[1], F_virt[0]) - np.pi / 2)             # F_virt -> local +y
    angle = float(np.arctan2(np.sin(angle), np.cos(angle)))
    T = frame_rotation(angle)
    U = Ures.shifted(F_virt).transformed(T)                                # eq. (4.3), local frame
    return MicroOrbit(case, orient, F_fault, F_virt, float(ball), omega0, float(radius), angle, T,
                      F_fault - F_virt, u_rem(robot, faults), Ures, U,
                      input_map(robot.mass, robot.inertia, radius))
