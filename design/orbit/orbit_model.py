"""Orbit-centre model (Sec. 4.4, eq. 4.7-4.22) and its Euler discretisation (5.10).

Conventions, in one place:
  * Local frame: the body frame rotated by ``frame_angle`` so that F_virt points
    along local +y (Sec. 4.4). All forces F = (F_x, F_y, T) below are in that frame
    and exclude F_virt: the thrusters' resultant is F + F_virt, F in U (eq. 4.3).
  * alpha is the orientation of the *local* frame in the world frame:
    alpha = alpha_body + frame_angle.
  * Robot state x = (x1, y1, alpha_body, x2, y2, omega) as in eq. (3.2).
  * Centre state c = (c1, c2, c3, c4, omega, alpha) as ordered in eq. (4.17).
  * Error state e = (e1, e2, e3, e4, e5, alpha) = (c1 - chi1, c2 - chi2,
    c3 - chi1', c4 - chi2', omega - omega0, alpha) (eq. 4.21); the controllers use
    e1..e5 and alpha enters only through rotations.
  * u = R(alpha) M F (eq. 4.18) with R = blkdiag(rot(alpha), 1) of eq. (4.16).

Every function works on numpy arrays and on casadi symbols (SX/MX).
"""

import casadi as ca
import numpy as np


# The feedback-linearised error system (5.1): e1' = e3, e2' = e4, (e3, e4, e5)' = u (continuous time).
A_FL = np.zeros((5, 5))
A_FL[0, 2] = A_FL[1, 3] = 1.0
B_FL = np.zeros((5, 3))
B_FL[2, 0] = B_FL[3, 1] = B_FL[4, 2] = 1.0

def _is_sym(*xs):
    return any(isinstance(x, (ca.SX, ca.MX, ca.DM)) for x in xs)


def _ops(*xs):
    if _is_sym(*xs):
        return ca.sin, ca.cos, lambda items: ca.vertcat(*items)
    return np.sin, np.cos, lambda items: np.array(items, dtype=float)


def f_e5(e5, omega0, radius):
    """f(e5) = (2 omega0 + e5) e5 r, eq. (4.22)."""
    return (2.0 * omega0 + e5) * e5 * radius


def rot3(alpha):
    """R of eq. (4.16) (world <- local for the first two components)."""
    sin, cos, vec = _ops(alpha)
    c, s = cos(alpha), sin(alpha)
    if _is_sym(alpha):
        return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def centre_state(x, radius, frame_angle):
    """Robot state (3.2) -> centre state c (eq. 4.9-4.10)."""
    sin, cos, vec = _ops(x)
    alpha = x[2] + frame_angle
    return vec([x[0] - radius * sin(alpha), x[1] + radius * cos(alpha),
                x[3] - x[5] * radius * cos(alpha), x[4] - x[5] * radius * sin(alpha),
                x[5], alpha])


def robot_state(c, radius, frame_angle):
    """Inverse of ``centre_state``."""
    sin, cos, vec = _ops(c)
    alpha = c[5]
    return vec([c[0] + radius * sin(alpha), c[1] - radius * cos(alpha), alpha - frame_angle,
                c[2] + c[4] * radius * cos(alpha), c[3] + c[4] * radius * sin(alpha), c[4]])


def error_state(c, omega0, chi=(0.0, 0.0), chi_dot=(0.0, 0.0)):
    """Centre state -> error state e (eq. 4.21)."""
    _, _, vec = _ops(c)
    return vec([c[0] - chi[0], c[1] - chi[1], c[2] - chi_dot[0], c[3] - chi_dot[1], c[4] - omega0, c[5]])


def error_rhs(e, u, omega0, radius, chi_ddot=(0.0, 0.0)):
    """Continuous error dynamics (4.21) with input u = R M F."""
    sin, cos, vec = _ops(e, u)
    f = f_e5(e[4], omega0, radius)
    return vec([e[2], e[3], sin(e[5]) * f - chi_ddot[0] + u[0], -cos(e[5]) * f - chi_ddot[1] + u[1],
                u[2], omega0 + e[4]])


def euler_step(e, F, omega0, radius, M, delta, chi_ddot=(0.0, 0.0)):
    """Phi(e, F) of eq. (5.10): e + delta * (drift + [0; R(alpha) M; 0] F), with the
    zero blocks of the input matrix (READINGS E1)."""
    if _is_sym(e, F):
        u = rot3(e[5]) @ (ca.DM(M) @ F)
    else:
        u = rot3(e[5]) @ (np.asarray(M) @ np.asarray(F, float))
    return e + delta * error_rhs(e, u, omega0, radius, chi_ddot)


def plant_rhs(x, F_total_body, mass, inertia):
    """Full robot dynamics (3.2): x = (x1, y1, alpha, x2, y2, omega), F in the body frame
    (including the stuck thrusters)."""
    sin, cos, vec = _ops(x, F_total_body)
    a = x[2]
    fx = cos(a) * F_total_body[0] - sin(a) * F_total_body[1]
    fy = sin(a) * F_total_body[0] + cos(a) * F_total_body[1]
    return vec([x[3], x[4], x[5], fx / mass, fy / mass, F_total_body[2] / inertia])
