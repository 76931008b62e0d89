"""Convex polygons in the plane as ccw vertex arrays: half-plane clipping (Sutherland-Hodgman),
vertex simplification and the unit-norm H-representation."""
import numpy as np


def clip_halfplane(V, a, b):
    """Sutherland-Hodgman: the polygon V (ccw vertices) intersected with {a x <= b}."""
    out = []
    n = len(V)
    for i in range(n):
        P, Q = V[i], V[(i + 1) % n]
        fp, fq = a @ P - b, a @ Q - b
        if fp <= 0:
            out.append(P)
        if fp * fq < 0:
            t = fp / (fp - fq)
            out.append(P + t * (Q - P))
    return np.array(out)


def simplify_polygon(V, tol=1e-12):
    """Drop duplicate and collinear vertices of a ccw polygon."""
    scale = max(1.0, float(np.abs(V).max()))
    changed = True
    while changed and len(V) > 3:
        changed = False
        n = len(V)
        keep = np.ones(n, bool)
        for i in range(n):
            P, Q, R = V[i - 1], V[i], V[(i + 1) % n]
            cross = (Q[0] - P[0]) * (R[1] - Q[1]) - (Q[1] - P[1]) * (R[0] - Q[0])
            if abs(cross) <= tol * scale * scale or np.max(np.abs(Q - P)) <= tol * scale:
                keep[i] = False
                changed = True
                break
        V = V[keep]
    return V


def polygon_hrep(V):
    """Unit-norm H-representation (A, b) of the ccw polygon V (one row per edge)."""
    W = np.roll(V, -1, axis=0)
    D = W - V
    A = np.column_stack([D[:, 1], -D[:, 0]])
    A /= np.linalg.norm(A, axis=1)[:, None]
    b = np.einsum("ij,ij->i", A, V)
    return A, b
