"""The feasible set of the one-axis eMPC (5.42) for every horizon 0..N_max by the backward recursion
S_0 = X_t (the LQR output-admissible set), S_k = X ∩ Pre(S_{k-1}), Pre(S) = A^-1 (S (+) (-B U))
(A is invertible): exactly the mpQP's feasible set (state constraints on x_0..x_{N-1}, input
constraints, terminal set) without computing the partition (READINGS K2.10)."""
import numpy as np
from scipy.spatial import ConvexHull

from design.errors import DesignError
from design.geometry.polygons import clip_halfplane, simplify_polygon


def controllable_sets_2d(A, B, u_bounds, Hx, hx, terminal_vertices, N_max):
    """Vertex lists of S_0..S_{N_max} (ccw), S_N = feasible set of the N-step one-axis eMPC."""
    A, B = np.asarray(A, float), np.asarray(B, float).reshape(2, -1)
    Ai = np.linalg.inv(A)
    U = np.array([[u] for u in u_bounds], float)                 # vertices of the input interval
    V = np.asarray(terminal_vertices, float)
    sets = [V]
    for _ in range(N_max):
        pts = np.vstack([(V - (B @ u)[None]) @ Ai.T for u in U])
        hull = ConvexHull(pts)
        W = pts[hull.vertices]                                   # ccw in 2-D
        for a, b in zip(np.asarray(Hx, float), np.asarray(hx, float)):
            W = clip_halfplane(W, a, b)
            if len(W) < 3:
                raise DesignError("controllable set became empty")
        V = simplify_polygon(W)
        sets.append(V)
    return sets
