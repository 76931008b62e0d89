"""The eMPC partition as arrays for the terminal-cost program and its certificate (Sec. 5.3.4)."""
from dataclasses import dataclass

import numpy as np


@dataclass
class RegionSet:
    """The eMPC partition as arrays: region i is {A[i] x <= b[i]}, u0 = F[i] x + g[i],
    V = x'H[i]x + f[i]'x + c[i]."""
    A: list
    b: list
    F: np.ndarray        # (R, m, n)
    g: np.ndarray        # (R, m)
    H: np.ndarray        # (R, n, n)
    f: np.ndarray        # (R, n)
    c: np.ndarray        # (R,)

    @classmethod
    def from_regions(cls, regions):
        """From CriticalRegion objects or their to_json() dicts."""
        get = (lambda r, k: r[k]) if isinstance(regions[0], dict) else (lambda r, k: getattr(r, k))
        A = [np.atleast_2d(np.asarray(get(r, "A"), float)) for r in regions]
        b = [np.asarray(get(r, "b"), float).ravel() for r in regions]
        F = np.array([np.atleast_2d(np.asarray(get(r, "F"), float)) for r in regions])
        g = np.array([np.asarray(get(r, "g"), float).ravel() for r in regions])
        H = np.array([np.asarray(get(r, "H"), float) for r in regions])
        f = np.array([np.asarray(get(r, "f"), float).ravel() for r in regions])
        c = np.array([float(get(r, "c")) for r in regions])
        return cls(A, b, F, g, H, f, c)

    @property
    def n(self):
        return self.H.shape[1]

    def __len__(self):
        return len(self.b)

    def value(self, i, x):
        return float(x @ self.H[i] @ x + self.f[i] @ x + self.c[i])

    # 2-D geometry: edges of every region (vectorised checks) -----------------------------
    def edges_2d(self, tol=1e-10):
        """All edges (p0, p1, region) of the 2-D regions, from the facet lines, in region order and
        facet order within a region. Vectorised over the regions with the same number of facets;
        the dot products are stacked matmuls (the BLAS kernels of a @ a and A @ p per region, so
        the edges are those of the per-facet loop bit for bit)."""
        if getattr(self, "_edges", None) is not None:
            return self._edges
        m_of = np.array([len(b) for b in self.b])
        found = []
        for m in np.unique(m_of):
            ids = np.flatnonzero(m_of == m)
            A, b = np.array([self.A[i] for i in ids]), np.array([self.b[i] for i in ids])
            found += [(ids[ok], k, p0, p1) for k, (ok, p0, p1) in
                      ((k, _facet_edges(A, b, k, tol)) for k in range(m))]
        reg = np.concatenate([f[0] for f in found]) if found else np.zeros(0, dtype=int)
        if not len(reg):
            self._edges = (np.array([]), np.array([]), np.array([], dtype=int))
            return self._edges
        order = np.lexsort((np.concatenate([np.full(len(f[0]), f[1]) for f in found]), reg))
        self._edges = (np.vstack([f[2] for f in found])[order], np.vstack([f[3] for f in found])[order],
                       reg[order].astype(int))
        return self._edges

    def contains(self, i, x, tol=1e-9):
        return bool(np.all(self.A[i] @ x <= self.b[i] + tol))


def _facet_edges(A, b, k, tol):
    """Edge on facet k of the regions {A[r] x <= b[r]} (R, m, 2): (which regions have one, p0, p1).
    The facet line is p + t d, p = a b_k / (a'a), d = a rotated; the other rows bound t."""
    a = A[:, k]
    aa = (a[:, None, :] @ a[:, :, None])[:, 0, 0]
    p = a * b[:, k, None] / aa[:, None]
    d = np.column_stack([-a[:, 1], a[:, 0]])
    o = np.delete(np.arange(A.shape[1]), k)
    Ao = A[:, o]
    num = b[:, o] - (Ao @ p[:, :, None])[:, :, 0]
    den = (Ao @ d[:, :, None])[:, :, 0]
    pos, neg = den > 1e-14, den < -1e-14
    with np.errstate(divide="ignore", invalid="ignore"):
        q = num / den
    hi = np.where(pos, q, np.inf).min(axis=1, initial=np.inf)
    lo = np.where(neg, q, -np.inf).max(axis=1, initial=-np.inf)
    bad = np.any(~(pos | neg) & (num < -tol), axis=1) | ~(hi - lo > tol) | ~np.isfinite(lo + hi)
    ok = ~bad
    return ok, p[ok] + lo[ok, None] * d[ok], p[ok] + hi[ok, None] * d[ok]
