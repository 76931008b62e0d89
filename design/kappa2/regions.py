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
        """All edges (p0, p1, region) of the 2-D regions, from the facet lines."""
        if getattr(self, "_edges", None) is not None:
            return self._edges
        P0, P1, reg = [], [], []
        for i, (A, b) in enumerate(zip(self.A, self.b)):
            for k in range(len(b)):
                a = A[k]
                p = a * b[k] / (a @ a)
                d = np.array([-a[1], a[0]])
                others = np.delete(np.arange(len(b)), k)
                num = b[others] - A[others] @ p
                den = A[others] @ d
                lo, hi = -np.inf, np.inf
                pos, neg = den > 1e-14, den < -1e-14
                if np.any(pos):
                    hi = np.min(num[pos] / den[pos])
                if np.any(neg):
                    lo = np.max(num[neg] / den[neg])
                par = ~(pos | neg)
                if np.any(num[par] < -tol) or not (hi - lo > tol) or not np.isfinite(lo + hi):
                    continue
                P0.append(p + lo * d)
                P1.append(p + hi * d)
                reg.append(i)
        self._edges = (np.array(P0), np.array(P1), np.array(reg, dtype=int))
        return self._edges

    def contains(self, i, x, tol=1e-9):
        return bool(np.all(self.A[i] @ x <= self.b[i] + tol))
