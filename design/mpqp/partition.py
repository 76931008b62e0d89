"""The mpQP problem (2.18)/(5.42) in the project convention, its critical regions and partition
(Sec. 2.4, eq. (2.18)-(2.22)); design/mpqp/explorer.py computes the partition.

Problem. Parameter x = x_0. Minimise
    sum_{k<N} (x_k' Q x_k + u_k' R u_k) + x_N' P x_N
subject to x_{k+1} = A x_k + B u_k, H_x x_k <= h_x (k = 0..N-1), H_u u_k <= h_u (k = 0..N-1) and
H_t x_N <= h_t. On each critical region {x : A_r x <= b_r}: u_0 = F x + g, V(x) = x'Hx + f'x + c.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from design.geometry.polyhedra import bounding_box, hull_hrep, minimal_polytope, normalize_rows
from design.mpqp.kkt import CondensedQP  # noqa: F401 (type of Partition.qp)


def _array(v):
    return np.atleast_2d(np.asarray(v, dtype=float))


def _pair(v):
    H, h = v
    return _array(H), np.asarray(h, dtype=float).ravel()


@dataclass(frozen=True, eq=False)
class MPQPProblem:
    """The eMPC problem (2.18)/(5.42) in the project convention (see module docstring)."""

    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray
    N: int
    state_constraints: tuple
    input_constraints: tuple
    terminal_set: tuple

    def __post_init__(self):
        for name in ("A", "B", "Q", "R", "P"):
            object.__setattr__(self, name, _array(getattr(self, name)))
        for name in ("state_constraints", "input_constraints", "terminal_set"):
            object.__setattr__(self, name, _pair(getattr(self, name)))
        object.__setattr__(self, "N", int(self.N))

    @property
    def n(self):
        return self.A.shape[0]

    @property
    def m(self):
        return self.B.shape[1]

    def to_json(self):
        """JSON-ready dict in the project's artifact format (lists of Python floats)."""
        def poly(p):
            return {"A": p[0].tolist(), "b": p[1].tolist()}
        return {"A": self.A.tolist(), "B": self.B.tolist(), "Q": self.Q.tolist(),
                "R": self.R.tolist(), "P": self.P.tolist(), "horizon": self.N,
                "state_constraints": poly(self.state_constraints),
                "input_constraints": poly(self.input_constraints),
                "terminal_set": poly(self.terminal_set)}

    @classmethod
    def from_json(cls, d):
        def poly(p):
            return (p["A"], p["b"])
        return cls(d["A"], d["B"], d["Q"], d["R"], d["P"], d["horizon"],
                   poly(d["state_constraints"]), poly(d["input_constraints"]),
                   poly(d["terminal_set"]))


@dataclass(frozen=True, eq=False)
class CriticalRegion:
    """{x : A x <= b} (unit-norm, non-redundant rows) with u_0 = F x + g and V = x'Hx + f'x + c.

    `active_set` lists the active constraints in the uncompressed row order of
    design.mpqp.kkt.raw_constraints.
    """

    A: np.ndarray
    b: np.ndarray
    F: np.ndarray
    g: np.ndarray
    H: np.ndarray
    f: np.ndarray
    c: float
    active_set: tuple

    def u0(self, x):
        return self.F @ x + self.g

    def value(self, x):
        return float(x @ self.H @ x + self.f @ x + self.c)

    def to_json(self):
        return {"A": self.A.tolist(), "b": self.b.tolist(), "F": self.F.tolist(),
                "g": self.g.tolist(), "H": self.H.tolist(), "f": self.f.tolist(),
                "c": float(self.c), "active": [int(i) for i in self.active_set]}


@dataclass(frozen=True, eq=False)
class Partition:
    """Critical regions (sorted by active set), the condensed QP and solver statistics.

    `terminal`, when the solver provides it: (Phi, phi) with the predicted terminal state
    x_N = Phi[i] x + phi[i] on region i (the optimal sequence is affine there), for the
    value-cost certificate (design/kappa2/value_cost.py); None for a partition read from JSON.
    """

    problem: MPQPProblem
    qp: CondensedQP
    regions: tuple
    stats: dict
    terminal: tuple = None
    _stack: tuple = field(init=False, repr=False)

    def __post_init__(self):
        A = np.vstack([r.A for r in self.regions])
        b = np.concatenate([r.b for r in self.regions])
        starts = np.cumsum([0] + [len(r.b) for r in self.regions[:-1]])
        object.__setattr__(self, "_stack", (A, b, starts))

    def margins(self, x):
        """max_i (A_r x - b_r)_i for every region r (<= 0 means x is in r)."""
        A, b, starts = self._stack
        return np.maximum.reduceat(A @ x - b, starts)

    def to_json(self):
        return {"problem": self.problem.to_json(),
                "regions": [r.to_json() for r in self.regions],
                "stats": {k: (float(v) if isinstance(v, float) else v)
                          for k, v in self.stats.items()}}


def locate(partition, x, tol=1e-9):
    """Index of the region containing x (the deepest one, within tol), or -1."""
    margins = partition.margins(np.asarray(x, float))
    best = int(np.argmin(margins))
    return best if margins[best] <= tol else -1


def feasible_set(partition):
    """Feasible set of the mpQP (the union of the regions, which is convex) as one non-redundant
    H-polytope (A, b): the convex hull of all region vertices (X_t,1 of eq. (5.56))."""
    qp = partition.qp
    lo, hi = bounding_box(*normalize_rows(qp.par_A, qp.par_b)[:2])
    outer = (lo - 1e-3 * (hi - lo) - 1e-9, hi + 1e-3 * (hi - lo) + 1e-9)
    polys = (minimal_polytope(r.A, r.b, radius_tol=0.0, box=outer) for r in partition.regions)
    pts = np.vstack([p.vertices for p in polys if p is not None])
    if pts.shape[1] == 1:
        return np.array([[-1.0], [1.0]]), np.array([-pts.min(), pts.max()])
    return hull_hrep(pts)
