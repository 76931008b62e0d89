"""Terminal-set plots (Fig. 6.1): slices e2 = e4 = e5 = 0 of the terminal sets in the
e1-e3 plane (position and velocity error along x).

``plot_terminal_sets(path, sets)`` draws any number of sets given in the generic form
of design/terminal.py, each as {"set": terminal_set, "label": str, "color": str
(optional)}; kappa1 is drawn red by convention (Fig. 6.1), kappa2 adds its set to the
list. Slices:
  ellipsoid          {e'Pe <= beta} at e2 = e4 = e5 = 0: the 2-D ellipse of the
                     principal 2x2 submatrix of P (closed form);
  polytope_interval  {A (e1..e4) <= b, |e5| <= m} at e2 = e4 = 0 (e5 = 0 lies in the
                     interval iff m >= 0): the polygon {A[:, (e1, e3)] x <= b} by
                     halfspace intersection around its Chebyshev centre.
PNGs are byte-deterministic: Agg backend, fixed size and dpi, no "Software" metadata.
"""

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.optimize import linprog  # noqa: E402
from scipy.spatial import HalfspaceIntersection  # noqa: E402

from design.artifacts import write_atomic  # noqa: E402

FIGSIZE = (6.4, 4.8)
DPI = 120
SLICE_AXES = (0, 2)          # e1, e3 (indices into e = (e1, .., e5))
DEFAULT_COLORS = ("tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple")


def ellipsoid_slice(P, beta, axes=SLICE_AXES, n=721):
    """Boundary of {x : x'P_s x <= beta} with P_s = P[axes, axes]; (n, 2), closed."""
    P = np.asarray(P, float)
    Ps = P[np.ix_(axes, axes)]
    L = np.linalg.cholesky(0.5 * (Ps + Ps.T))
    t = 2.0 * np.pi * np.arange(n) / (n - 1)
    circle = np.vstack([np.cos(t), np.sin(t)])
    return (np.sqrt(float(beta)) * np.linalg.solve(L.T, circle)).T     # x'P_s x = beta


def polygon_slice(A, b):
    """Vertices (k, 2), counter-clockwise and closed, of the bounded polygon {A x <= b};
    None if it has no interior. ValueError if it is unbounded."""
    A, b = np.asarray(A, float), np.asarray(b, float)
    norms = np.linalg.norm(A, axis=1)
    keep = norms > 1e-14
    if np.any(b[~keep] < 0):
        return None                                    # 0 <= b violated: empty
    A, b, norms = A[keep], b[keep], norms[keep]
    # Chebyshev centre: max r s.t. a_i.x + r ||a_i|| <= b_i
    res = linprog(c=[0.0, 0.0, -1.0], A_ub=np.column_stack([A, norms]), b_ub=b,
                  bounds=[(None, None), (None, None), (None, None)], method="highs")
    if res.status == 3:
        raise ValueError("polygon_slice: the slice is unbounded")
    if res.status != 0 or res.x[2] <= 1e-12 * max(1.0, float(np.abs(b).max())):
        return None
    centre = res.x[:2]
    hs = HalfspaceIntersection(np.column_stack([A, -b]), centre)
    V = hs.intersections
    ang = np.arctan2(V[:, 1] - centre[1], V[:, 0] - centre[0])
    V = V[np.argsort(ang, kind="stable")]
    return np.vstack([V, V[:1]])


def set_slice(ts, axes=SLICE_AXES):
    """The slice e_j = 0 (j not in axes, e5 = 0) of a generic terminal set, (k, 2) or None."""
    if ts["kind"] == "ellipsoid":
        return ellipsoid_slice(ts["P"], ts["beta"], axes)
    if ts["kind"] == "polytope_interval":
        if float(ts["e5_max"]) < 0 or max(axes) > 3:
            return None
        A = np.asarray(ts["A"], float)
        return polygon_slice(A[:, list(axes)], np.asarray(ts["b"], float))
    raise ValueError(f"unknown terminal set kind {ts['kind']!r}")


def render_terminal_sets(sets, title="Terminal sets, slice e2 = e4 = e5 = 0", xlim=None, ylim=None,
                         provenance=None):
    """PNG bytes with the e1-e3 slices of ``sets`` (list of {"set", "label", "color"?});
    ``provenance`` ({inputs_sha256, tool_version}) is stored as PNG text metadata."""
    fig, ax = plt.subplots(figsize=FIGSIZE, dpi=DPI)
    try:
        for i, item in enumerate(sets):
            color = item.get("color", DEFAULT_COLORS[i % len(DEFAULT_COLORS)])
            curve = set_slice(item["set"])
            label = item.get("label", f"set {i + 1}")
            if curve is None:
                ax.plot([], [], color=color, label=f"{label} (empty slice)")
                continue
            ax.fill(curve[:, 0], curve[:, 1], color=color, alpha=0.25, linewidth=0)
            ax.plot(curve[:, 0], curve[:, 1], color=color, linewidth=1.5, label=label)
        ax.set_xlabel(r"$e_1$ [m]")
        ax.set_ylabel(r"$e_3$ [m/s]")
        if title:
            ax.set_title(title)
        if xlim:
            ax.set_xlim(*xlim)
        if ylim:
            ax.set_ylim(*ylim)
        ax.grid(True, linewidth=0.5, alpha=0.5)
        ax.legend(loc="upper right")
        fig.tight_layout()
        meta = {"Software": None}
        if provenance:
            meta.update({"inputs_sha256": provenance["inputs_sha256"], "tool_version": provenance["tool_version"]})
        buf = io.BytesIO()
        fig.savefig(buf, format="png", metadata=meta)
        return buf.getvalue()
    finally:
        plt.close(fig)


def plot_terminal_sets(path, sets, **kwargs):
    """Write ``render_terminal_sets`` to ``path`` atomically; returns the path."""
    write_atomic(path, render_terminal_sets(sets, **kwargs))
    return Path(path)


def plots_stage(case, upstream, progress=None):
    """Stage "plots": Fig. 6.1 (kappa1 red, kappa2 cyan when present) from the JSON."""
    sets = [{"set": upstream["kappa1"]["terminal_set"], "label": r"$\kappa_1$", "color": "tab:red"}]
    if "kappa2" in upstream:
        sets.append({"set": upstream["kappa2"]["terminal_set"], "label": r"$\kappa_2$", "color": "tab:cyan"})
    title = f"{case.name}: terminal sets, slice e2 = e4 = e5 = 0"
    return {"terminal_sets.png": render_terminal_sets(sets, title=title,
                                                      provenance=upstream["kappa1"]["provenance"])}
