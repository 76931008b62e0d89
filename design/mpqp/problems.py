"""The eMPC problems of Sec. 5.3 (eq. (5.40)-(5.42)) with Appendix B's weights, as MPQPProblems.

One axis: the separable double integrator x = (position, velocity), Euler step delta (Remark 29),
state box |x1| <= 5, |x2| <= 1.5, input box |u| <= u_max. Two axes: the 4-state system (5.40) with
B = [0 0; 0 0; delta 0; 0 delta] (errata, thesis-readings.md) and the input set a regular polygon
inscribed in the disk of radius r_eMPC (Sec. 5.3.3). Both use Q = I, R = 10 I (Appendix B, eMPC
costs), the DARE terminal cost and the maximal output-admissible set of the LQR law as terminal set.
"""
from __future__ import annotations

import numpy as np

from design.geometry import polygons

from design.mpqp.explorer import MPQPProblem
from design.mpqp.output_admissible import lqr_output_admissible_set, lqr_terminal

DELTA = 0.1
POSITION_BOUND = 5.0
VELOCITY_BOUND = 1.5


def box(bounds):
    """H-representation of {x : |x_i| <= bounds_i}."""
    bounds = np.asarray(bounds, float)
    n = len(bounds)
    return np.vstack([np.eye(n), -np.eye(n)]), np.concatenate([bounds, bounds])


def regular_polygon(sides, radius, phase=0.0):
    """H-representation of the regular polygon with vertices on the circle of `radius`
    (vertex k at angle phase + 2 pi k / sides; design/geometry/polygons.py)."""
    A, b, _ = polygons.regular_polygon(sides, radius, phase + np.pi / sides)     # normals between vertices
    return A, b


def lqr_empc_problem(A, B, N, state_constraints, input_constraints, Q, R, terminal_set=None):
    """eMPC problem with DARE terminal cost and the LQR maximal output-admissible terminal set
    (or the given `terminal_set` (H, h), e.g. a box for a small test problem)."""
    P, K = lqr_terminal(A, B, Q, R)
    terminal = lqr_output_admissible_set(A, B, K, state_constraints, input_constraints) \
        if terminal_set is None else terminal_set
    return MPQPProblem(A, B, Q, R, P, N, state_constraints, input_constraints, terminal)


def one_axis_problem(N, u_max=0.1, delta=DELTA):
    """Appendix B's separable one-axis eMPC (n = 2, m = 1)."""
    A = np.array([[1.0, delta], [0.0, 1.0]])
    B = np.array([[0.0], [delta]])
    return lqr_empc_problem(A, B, N, box([POSITION_BOUND, VELOCITY_BOUND]), box([u_max]),
                            np.eye(2), np.array([[10.0]]))


def two_axis_problem(N, r_empc=0.1, sides=6, delta=DELTA, terminal_set=None):
    """The coupled 4-state eMPC (5.40) with a regular `sides`-gon input set of circumradius
    r_empc (n = 4, m = 2); `terminal_set` (H, h) replaces the LQR output-admissible set."""
    A = np.eye(4)
    A[0, 2] = A[1, 3] = delta
    B = np.zeros((4, 2))
    B[2, 0] = B[3, 1] = delta
    states = box([POSITION_BOUND] * 2 + [VELOCITY_BOUND] * 2)
    return lqr_empc_problem(A, B, N, states, regular_polygon(sides, r_empc), np.eye(4),
                            10.0 * np.eye(2), terminal_set)
