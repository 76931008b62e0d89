"""Convex polygons in the plane as ccw vertex arrays: regular polygons, half-plane clipping
(Sutherland-Hodgman), vertex enumeration of {A x <= b}, vertex simplification and the unit-norm
H-representation."""
import math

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


def regular_polygon(sides, radius, phase=0.0):
    """Regular polygon inscribed in the disk of `radius` (vertices on the circle) as (A, b, V).

    Facet normals at angles phase + 2 pi k / sides (k = 0 along +u1 for phase 0), vertices at
    phase + pi/sides + 2 pi k/sides; for 4 sides and phase 0 the axis-aligned square of half-side
    radius / sqrt(2)."""
    k = np.arange(sides)
    th = phase + 2.0 * np.pi * k / sides
    A = np.column_stack([np.cos(th), np.sin(th)])
    A[np.abs(A) < 1e-15] = 0.0
    b = np.full(sides, radius * math.cos(math.pi / sides))
    phi = np.pi / sides + th
    V = radius * np.column_stack([np.cos(phi), np.sin(phi)])
    return A, b, V


def polygon_vertices(A, b, tol=1e-10):
    """Vertices of the bounded 2-D polygon {A x <= b}, counter-clockwise."""
    A, b = np.atleast_2d(np.asarray(A, float)), np.asarray(b, float)
    pts = []
    for i in range(len(b)):
        for j in range(i + 1, len(b)):
            M = A[[i, j]]
            if abs(np.linalg.det(M)) < 1e-14:
                continue
            x = np.linalg.solve(M, b[[i, j]])
            if np.all(A @ x <= b + tol * max(1.0, np.abs(b).max())):
                pts.append(x)
    P = np.array(pts)
    c = P.mean(axis=0)
    P = P[np.argsort(np.arctan2(P[:, 1] - c[1], P[:, 0] - c[0]))]
    keep = np.ones(len(P), bool)
    for k in range(1, len(P)):
        if np.max(np.abs(P[k] - P[k - 1])) < 1e-12:
            keep[k] = False
    return P[keep]
