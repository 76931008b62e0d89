"""Exact minimum of a quadratic q(x) = x'Sx + s'x + s0 over bounded polytopes, one quadratic per
region of a partition (vectorised over regions).

The minimiser lies in the relative interior of some face, where it is a stationary point of the
quadratic on the face's affine hull with a positive semidefinite reduced Hessian; if that Hessian is
singular the same value is attained on a lower-dimensional face. So the minimum over the polytope is
the smallest of q at the vertices and at the stationary points, inside the polytope, of the affine
hulls (spanned by independent subsets of the facets tight at some vertex) on which the reduced
Hessian is positive definite. That is a proof (up to floating-point rounding in evaluating q), not
sampling.

A region set ``rs`` is anything with ``n``, ``len``, per-region ``A``/``b`` lists, ``contains(i, x)``
and, in 2-D, ``edges_2d()`` (design/kappa2/regions.py).
"""
import itertools

import numpy as np


def _offer_min(best, arg, vals, pts, regs):
    """Per-region running minimum: for each region in ``regs`` keep the smallest of
    ``vals`` (and its point) if it beats ``best`` (updated in place with ``arg``)."""
    order = np.lexsort((vals, regs))
    regs_s, vals_s, pts_s = regs[order], vals[order], pts[order]
    first = np.ones(len(regs_s), bool)
    first[1:] = regs_s[1:] != regs_s[:-1]
    r, v, p = regs_s[first], vals_s[first], pts_s[first]
    better = v < best[r]
    best[r[better]] = v[better]
    arg[r[better]] = p[better]


def qval(S, s, s0, X):
    """q at points X (k, n), each with its own (S, s, s0) rows."""
    return np.einsum("ki,kij,kj->k", X, S, X) + np.einsum("ki,ki->k", s, X) + s0


def min_over_regions_2d(rs, S, s, s0):
    """Exact min over each 2-D region of q_i (arrays over regions). Returns (values, argmins)."""
    P0, P1, reg = rs.edges_2d()
    R = len(rs)
    best = np.full(R, np.inf)
    arg = np.zeros((R, 2))

    def offer(vals, pts, regs):
        _offer_min(best, arg, vals, pts, regs)

    Sr, sr, s0r = S[reg], s[reg], s0[reg]
    q0 = qval(Sr, sr, s0r, P0)
    q1 = qval(Sr, sr, s0r, P1)
    offer(q0, P0, reg)
    offer(q1, P1, reg)
    D = P1 - P0
    c2 = np.einsum("ki,kij,kj->k", D, Sr, D)
    c1 = np.einsum("ki,ki->k", 2.0 * np.einsum("kij,kj->ki", Sr, P0) + sr, D)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(c2 > 0, -c1 / (2.0 * c2), -1.0)
    inner = (t > 0) & (t < 1)
    if np.any(inner):
        pts = P0[inner] + t[inner, None] * D[inner]
        offer(qval(Sr[inner], sr[inner], s0r[inner], pts), pts, reg[inner])
    # interior stationary points where S is positive definite
    det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0]
    pd = (S[:, 0, 0] > 0) & (det > 0)
    i = np.flatnonzero(pd)
    if i.size:
        x = -0.5 * np.linalg.solve(S[i], s[i][:, :, None])[:, :, 0]
        inside = _inside(rs, i, x)
        i, x = i[inside], x[inside]
        xr = x[:, None, :]
        v = ((xr @ S[i]) @ x[:, :, None])[:, 0, 0] + (s[i][:, None, :] @ x[:, :, None])[:, 0, 0] + s0[i]
        better = v < best[i]
        best[i[better]], arg[i[better]] = v[better], x[better]
    return best, arg


def _inside(rs, i, x):
    """A_r x_r <= b_r for the regions i of rs (per-region lists A, b), one stacked product per facet
    count (the BLAS kernel of A_r @ x_r: the same test as rs.contains(r, x_r, tol=0.0))."""
    m_of = np.array([len(rs.b[r]) for r in i])
    ok = np.zeros(len(i), dtype=bool)
    for m in np.unique(m_of):
        g = np.flatnonzero(m_of == m)
        A = np.array([rs.A[r] for r in i[g]])
        b = np.array([rs.b[r] for r in i[g]])
        ok[g] = np.all((A @ x[g][:, :, None])[:, :, 0] <= b, axis=1)
    return ok


def min_quadratic_on_polytope(S, s, s0, A, b, vertices=None, vertex_rows=None, tol=1e-9):
    """Exact min of q(x) = x'Sx + s'x + s0 over the bounded polytope {A x <= b} (any dimension),
    by the face argument in the module docstring. Returns (value, argmin)."""
    from design.geometry.polyhedra import minimal_polytope
    A, b = np.atleast_2d(np.asarray(A, float)), np.asarray(b, float)
    if vertices is None:
        poly = minimal_polytope(A, b, radius_tol=0.0)
        if poly is None:
            raise ValueError("empty or lower-dimensional polytope")
        A, b, vertices, vertex_rows = poly.A, poly.b, poly.vertices, poly.vertex_rows
    n = A.shape[1]
    vals = np.einsum("ki,ij,kj->k", vertices, S, vertices) + vertices @ s + s0
    k = int(np.argmin(vals))
    best, arg = float(vals[k]), vertices[k].copy()
    faces = {()}
    for rows in vertex_rows:
        rows = tuple(sorted(rows))
        for size in range(1, n):
            for sub in itertools.combinations(rows, size):
                faces.add(sub)
    scale = max(1.0, float(np.max(np.abs(b))))
    for E in faces:
        if E:
            AE, bE = A[list(E)], b[list(E)]
            if np.linalg.matrix_rank(AE, tol=1e-10) < len(E):
                continue
            x0 = np.linalg.lstsq(AE, bE, rcond=None)[0]
            Z = np.linalg.svd(AE)[2][len(E):].T
        else:
            x0, Z = np.zeros(n), np.eye(n)
        Sr = Z.T @ S @ Z
        w = np.linalg.eigvalsh(0.5 * (Sr + Sr.T))
        if w.min() <= 1e-13 * max(1.0, abs(w).max()):
            continue
        z = -0.5 * np.linalg.solve(Sr, Z.T @ (2.0 * S @ x0 + s))
        x = x0 + Z @ z
        if np.all(A @ x <= b + tol * scale):
            v = float(x @ S @ x + s @ x + s0)
            if v < best:
                best, arg = v, x
    return best, arg


def min_over_regions(rs, S, s, s0, geometry=None):
    """Exact min over every region (2-D: vectorised edges; otherwise the vectorised face table)."""
    if rs.n == 2:
        return min_over_regions_2d(rs, S, s, s0)
    if geometry is None:
        geometry = region_geometry(rs)
    table = getattr(rs, "_faces", None)
    if table is None:
        table = FaceTable(rs, geometry)
        rs._faces = table
    return table.minimise(S, s, s0)


class FaceTable:
    """All faces of all regions (n > 2) for the exact minimisation, precomputed once: per face a point
    x0 of its affine hull and an orthonormal basis Z of the hull's directions (the empty face set is
    the interior, Z = I; vertices are kept as points). The face argument of min_quadratic_on_polytope,
    vectorised over faces of equal dimension."""

    def __init__(self, rs, geometry, tol=1e-9):
        n = rs.n
        self.n, self.R = n, len(rs)
        rows = max(len(b) for b in rs.b)
        self.Ap = np.zeros((self.R, rows, n))
        self.bp = np.ones((self.R, rows))
        V, VR = [], []
        groups = {d: ([], [], []) for d in range(1, n + 1)}
        for i, poly in enumerate(geometry):
            A, b = poly.A, poly.b
            self.Ap[i, :len(b)], self.bp[i, :len(b)] = A, b
            V.append(poly.vertices)
            VR.append(np.full(len(poly.vertices), i))
            faces = {()}
            for vr in poly.vertex_rows:
                vr = tuple(sorted(vr))
                for size in range(1, n):
                    faces.update(itertools.combinations(vr, size))
            for E in faces:
                if E:
                    AE, bE = A[list(E)], b[list(E)]
                    u, sv, vt = np.linalg.svd(AE)
                    if sv.min() < 1e-10 * max(1.0, sv.max()):
                        continue
                    x0 = vt[:len(E)].T @ ((u.T @ bE) / sv)
                    Z = vt[len(E):].T
                else:
                    x0, Z = np.zeros(n), np.eye(n)
                g = groups[Z.shape[1]]
                g[0].append(x0)
                g[1].append(Z)
                g[2].append(i)
        self.V, self.VR = np.vstack(V), np.concatenate(VR)
        self.groups = {d: (np.array(g[0]), np.array(g[1]), np.array(g[2], dtype=int))
                       for d, g in groups.items() if g[0]}
        self.tol = tol * max(1.0, float(np.abs(self.bp).max()))

    def minimise(self, S, s, s0):
        best = np.full(self.R, np.inf)
        arg = np.zeros((self.R, self.n))

        def offer(vals, pts, regs):
            _offer_min(best, arg, vals, pts, regs)

        offer(qval(S[self.VR], s[self.VR], s0[self.VR], self.V), self.V, self.VR)
        for d, (X0, Z, reg) in self.groups.items():
            Sr = np.einsum("fia,fij,fjb->fab", Z, S[reg], Z)
            w = np.linalg.eigvalsh(0.5 * (Sr + Sr.transpose(0, 2, 1)))
            pd = w[:, 0] > 1e-13 * np.maximum(1.0, np.abs(w).max(axis=1))
            if not np.any(pd):
                continue
            Z, X0, reg, Sr = Z[pd], X0[pd], reg[pd], Sr[pd]
            rhs = -0.5 * np.einsum("fia,fi->fa", Z, 2.0 * np.einsum("fij,fj->fi", S[reg], X0) + s[reg])
            z = np.linalg.solve(Sr, rhs[..., None])[..., 0]
            X = X0 + np.einsum("fia,fa->fi", Z, z)
            ok = np.max(np.einsum("frn,fn->fr", self.Ap[reg], X) - self.bp[reg], axis=1) <= self.tol
            if np.any(ok):
                offer(qval(S[reg[ok]], s[reg[ok]], s0[reg[ok]], X[ok]), X[ok], reg[ok])
        return best, arg


def region_vertices(rs, geometry=None):
    """All vertices (points, region index) of the regions (initial cuts)."""
    if rs.n == 2:
        P0, P1, reg = rs.edges_2d()          # edges run counter-clockwise: P0 covers every vertex
        return P0, reg
    pts, reg = [], []
    for i, poly in enumerate(geometry):
        pts.append(poly.vertices)
        reg.append(np.full(len(poly.vertices), i))
        pts.append(poly.center[None])
        reg.append([i])
    return np.vstack(pts), np.concatenate(reg).astype(int)


def region_geometry(rs):
    """Vertices and vertex-facet incidences of every region (n > 2; None for 2-D, which is vectorised)."""
    if rs.n == 2:
        return None
    from design.geometry.polyhedra import minimal_polytope
    return [minimal_polytope(A, b, radius_tol=0.0) for A, b in zip(rs.A, rs.b)]
