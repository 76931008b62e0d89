"""Sampling certificates for terminal ingredients (shared by kappa1 and kappa2).

The thesis proves the terminal ingredients on paper; we additionally *check* them on
many states. A check is a function e -> vector of margins that must all be >= 0
(e.g. input margin, invariance margin, decrease margin), evaluated on samples of the
terminal set. This module holds the generic parts:

  sample_ellipsoid(P, beta, n, rng, boundary_fraction)   states in {x'Px <= beta}
  sample_box(lo, hi, n, rng)                              states in a box (e.g. to be
                                                          filtered by a polytope test)
  sample_alpha(n, rng), alpha_grid(k), with_alpha(X, alpha), cross_alpha(X, k)
  special_directions(P, beta, extra)                      axes and given directions,
                                                          scaled onto the boundary
  evaluate_columns(fun, X)                                a casadi Function of one
                                                          sample, mapped over all rows
  margin_report(margins, samples, tol)                    worst margins (+ sample)
  require_nonnegative(report, what)                       DesignError naming the
                                                          worst sample on a violation

Sampling is evidence, not proof: it catches wrong algebra, wrong transposes and
wrong units (a tampered beta fails), it cannot exclude a violation between samples.
Use ``numpy.random.default_rng(seed)`` with a fixed seed so artifacts are
byte-reproducible.
"""

from dataclasses import dataclass

import numpy as np

from design.errors import DesignError

TAU = 2.0 * np.pi


# ---------------------------------------------------------------------------- samples
def unit_sphere(n, dim, rng):
    """n points uniform on the unit sphere S^(dim-1), shape (n, dim)."""
    z = rng.standard_normal((n, dim))
    norm = np.linalg.norm(z, axis=1)
    norm[norm == 0.0] = 1.0
    return z / norm[:, None]


def sample_ellipsoid(P, beta, n, rng, boundary_fraction=0.5):
    """n states of the ellipsoid {x : x'Px <= beta}, shape (n, dim), boundary-heavy.

    The first round(boundary_fraction * n) samples lie on the boundary (x'Px = beta
    up to rounding), the others are uniform in volume (radius u^(1/dim)). With
    P = L L' (Cholesky) a point is x = sqrt(beta) rho L^-T z, z uniform on the unit
    sphere, so x'Px = beta rho^2.
    """
    P = np.asarray(P, float)
    dim = P.shape[0]
    if beta <= 0:
        raise ValueError(f"sample_ellipsoid: beta must be > 0, got {beta!r}")
    L = np.linalg.cholesky(P)
    n_b = int(round(boundary_fraction * n))
    rho = np.ones(n)
    rho[n_b:] = rng.random(n - n_b) ** (1.0 / dim)
    z = unit_sphere(n, dim, rng) * rho[:, None]
    # x = sqrt(beta) L^-T z  <=>  L' x = sqrt(beta) z
    return np.sqrt(beta) * np.linalg.solve(L.T, z.T).T


def special_directions(P, beta, extra=()):
    """Boundary points of {x'Px <= beta} along +-axes and +- the given directions."""
    P = np.asarray(P, float)
    dirs = [np.eye(P.shape[0])[i] for i in range(P.shape[0])] + [np.asarray(d, float) for d in extra]
    pts = []
    for d in dirs:
        q = float(d @ P @ d)
        if q > 0:
            pts += [d * np.sqrt(beta / q), -d * np.sqrt(beta / q)]
    return np.array(pts)


def sample_box(lo, hi, n, rng):
    """n points uniform in the box [lo, hi], shape (n, dim)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return lo + (hi - lo) * rng.random((n, len(lo)))


def sample_alpha(n, rng):
    """n orientations uniform on [0, 2 pi)."""
    return TAU * rng.random(n)


def alpha_grid(k):
    """k equally spaced orientations on [0, 2 pi) (0 included)."""
    return TAU * np.arange(k) / k


def with_alpha(X, alpha):
    """Append the orientation as last column: (n, d) + (n,) -> (n, d + 1)."""
    return np.column_stack([X, alpha])


def cross_alpha(X, k):
    """Every row of X with every orientation of alpha_grid(k): (n*k, d + 1)."""
    X = np.asarray(X, float)
    a = alpha_grid(k)
    return np.column_stack([np.repeat(X, k, axis=0), np.tile(a, len(X))])


# ------------------------------------------------------------------------- evaluation
def evaluate_columns(fun, X):
    """Evaluate a casadi Function of one sample (a column vector) on every row of X
    (n, d), serially (deterministic). Returns one (n, k_i) array per output."""
    X = np.asarray(X, float)
    n = X.shape[0]
    out = fun.map(n)(X.T)
    out = out if isinstance(out, (list, tuple)) else [out]
    return [np.asarray(o).T.reshape(n, -1) for o in out]


# -------------------------------------------------------------------------- reporting
@dataclass(frozen=True)
class Margin:
    """Margins of one condition on all samples (>= 0 means satisfied)."""
    name: str
    values: np.ndarray      # (n,) one margin per sample (the worst over the condition's rows)
    scale: str              # how the margin is made relative, for the report


TIE = 1e-6         # margin_report: the sample named is the first this close (relative) to the worst


def margin_report(margins, samples, tol):
    """{name: {"worst", "worst_sample", "violations", "scale"}} for each Margin.

    ``samples`` is (n, d): the states the margins were computed on. A violation is a
    margin below -tol (tol absorbs rounding of margins that are 0 in exact arithmetic).
    """
    report = {}
    for m in margins:
        v = np.asarray(m.values, float)
        if v.shape != (len(samples),):
            raise ValueError(f"margin {m.name}: {v.shape} values for {len(samples)} samples")
        bad = ~np.isfinite(v)
        if bad.any():
            i = int(np.argmax(bad))
        else:       # the first sample within TIE of the minimum: near-ties (symmetric states on
            lo = float(v.min())     # the boundary) must not let rounding pick the sample (issue 14 item 5)
            i = int(np.flatnonzero(v <= lo + TIE * max(1.0, abs(lo)))[0])
        report[m.name] = {"worst": float(v.min()) if not bad.any() else float("nan"),
                          "worst_sample": [float(x) for x in samples[i]],
                          "violations": int(np.count_nonzero(bad | (v < -tol))),
                          "scale": m.scale}
    return report


def require_nonnegative(report, what):
    """Raise DesignError naming the worst sample of the first violated condition."""
    for name, r in report.items():
        if r["violations"]:
            raise DesignError(
                f"{what}: certificate fails: {r['violations']} samples violate {name} "
                f"(worst margin {r['worst']!r}, {r['scale']}) at sample {r['worst_sample']}")
