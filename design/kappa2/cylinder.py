"""Cylinder partition of the input set for kappa2's terminal controller (Sec. 5.3.3, eq. 5.49-5.55).

All sets live in the "half-compensated" input space u_check = M F (eq. 4.15), local frame, units
m/s^2, m/s^2, rad/s^2 (READINGS M1, K2.1):

  U_bar      = M.U  (-)  U_nom                  input set left for the error dynamics
                                                 (thesis_literal: M^-1.U, as printed in Sec. 5.3.3)
  X_t,2      = {|e5| <= e5_max},  e5_max = delta u3_max / k_w       (per-step gain, READINGS K2.2)
  U_fblin    = {(v1, v2, 0) : ||v|| <= rho(u3_max)},  rho = (e5_max + 2 omega0) e5_max r   (5.53)
  U_linear   = U_bar (-) U_fblin                                       (5.54)
  cylinder   = {||(u1, u2)|| <= r_eMPC} x {|u3| <= u3_max}  inside U_linear, max volume (5.55)

(5.53): f(e5) = (2 omega0 + e5) e5 r, so |f(e5)| <= (|e5| + 2 omega0)|e5| r <= (e5_max + 2 omega0)
e5_max r on X_t,2 (omega0 > 0; equality at e5 = e5_max), i.e. the bound is tight.

The Pontryagin difference with a disk of radius rho shrinks facet i of {a_i u <= b_i} by
rho ||a_i[0:2]||, and a cylinder lies in a halfspace iff its support value
||a_i[0:2]|| r_eMPC + |a_i3| u3_max <= b_i - rho ||a_i[0:2]||. The nominal trajectory input set
U_nom (Sec. 5.3.3: zero for point stabilisation) is given as a disk in (u1, u2) (a nominal input that
rotates with alpha sweeps a disk) and/or a list of points; it shrinks b_i by its support value.

Problem (5.55) is convex in (r_eMPC, u3_max): rho is a convex quadratic of u3_max, so every
constraint is convex, and the objective 2 log r + log 2u is concave. It is solved with casadi +
IPOPT as the thesis states and cross-checked by a second method: for fixed u3_max the best radius
is r(u) = min_i (b_i - |a_i3| u)/||a_i12|| - rho(u), a concave function, so phi(u) = 2 log r(u) +
log 2u is concave on its domain and a golden-section search over u3_max finds its maximum.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations

import casadi as ca
import numpy as np

from design.errors import DesignError

ZERO_ROW = 1e-12


@dataclass(frozen=True)
class InputGeometry:
    """Data of (5.55): U_bar = {A u <= b} in u_check space and the e5-loop constants."""
    A: np.ndarray          # rows of U_bar (not normalised)
    b: np.ndarray          # after subtracting the nominal input set
    omega0: float
    radius: float
    delta: float
    k_w: float

    def e5_max(self, u3_max):
        """X_t,2 bound: delta u3 = -k_w e5, so |u3| <= u3_max iff |e5| <= delta u3_max / k_w
        (READINGS K2.2; eq. (5.52) drops delta)."""
        return self.delta * u3_max / self.k_w

    def rho(self, u3_max):
        """Radius of U_fblin (5.53)."""
        e5 = self.e5_max(u3_max)
        return (e5 + 2.0 * self.omega0) * e5 * self.radius

    @property
    def n12(self):
        return np.linalg.norm(self.A[:, :2], axis=1)

    @property
    def a3(self):
        return np.abs(self.A[:, 2])


def input_set_ucheck(U_A, U_b, M, interpretation="adopted", nominal_radius=0.0, nominal_points=None):
    """U_bar in u_check space as (A, b).

    adopted (READINGS M1): U_bar = M.U = {u : A M^-1 u <= b}; thesis_literal: M^-1.U = {A M u <= b}.
    The nominal input set (Sec. 5.3.3) is subtracted (Pontryagin difference): a disk of radius
    `nominal_radius` in (u1, u2) and/or the convex hull of `nominal_points` (u_check space).
    """
    U_A, U_b, M = (np.asarray(v, float) for v in (U_A, U_b, M))
    if interpretation == "adopted":
        A = U_A @ np.linalg.inv(M)
    elif interpretation == "thesis_literal":
        A = U_A @ M
    else:
        raise ValueError(f"unknown interpretation {interpretation!r}")
    b = U_b.copy()
    if nominal_radius:
        b = b - float(nominal_radius) * np.linalg.norm(A[:, :2], axis=1)
    if nominal_points is not None and len(nominal_points):
        P = np.atleast_2d(np.asarray(nominal_points, float))
        b = b - np.max(A @ P.T, axis=1)
    if np.any(b <= 0):
        raise DesignError("the nominal input set leaves no interior in U_bar (0 not in its interior)")
    return A, b


def radius_for(geom, u3_max):
    """Closed-form inner problem: the largest r_eMPC for a given u3_max (may be <= 0)."""
    n12, a3 = geom.n12, geom.a3
    plane = n12 > ZERO_ROW
    if np.any(a3[~plane] * u3_max > geom.b[~plane]):
        return -np.inf
    return float(np.min((geom.b[plane] - a3[plane] * u3_max) / n12[plane]) - geom.rho(u3_max))


def _u_upper(geom):
    """Sup of u3_max with a positive radius (the domain of the 1-D objective)."""
    n12, a3 = geom.n12, geom.a3
    plane = n12 > ZERO_ROW
    hi = np.inf
    if np.any(~plane):
        hi = float(np.min(geom.b[~plane] / np.maximum(a3[~plane], ZERO_ROW)))
    # r(u) is concave with r(0) > 0: bracket its root
    up = 1.0
    while radius_for(geom, min(up, hi)) > 0 and up < hi:
        up *= 2.0
        if up > 1e9:
            raise DesignError("cylinder problem unbounded")
    lo, top = 0.0, min(up, hi)
    if radius_for(geom, top) > 0:
        return top
    for _ in range(200):
        mid = 0.5 * (lo + top)
        if radius_for(geom, mid) > 0:
            lo = mid
        else:
            top = mid
    return top


def log_volume(r, u):
    return 2.0 * math.log(r) + math.log(2.0 * u)


def solve_sweep(geom, tol=1e-14):
    """Second method: golden-section search of the concave phi(u) = 2 log r(u) + log 2u."""
    hi = _u_upper(geom)
    phi = lambda u: log_volume(radius_for(geom, u), u) if 0 < u < hi and radius_for(geom, u) > 0 else -np.inf
    g = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = 0.0, hi
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = phi(c), phi(d)
    it = 0
    while b - a > tol * max(1.0, hi) and it < 500:
        it += 1
        if fc >= fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = phi(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = phi(d)
    u = 0.5 * (a + b)
    r = radius_for(geom, u)
    return {"u3_max": u, "r_empc": r, "log_volume": log_volume(r, u), "method": "golden section",
            "active_rows": _active_rows(geom, r, u)}


def _active_rows(geom, r, u, tol=1e-7):
    slack = geom.b - geom.n12 * (r + geom.rho(u)) - geom.a3 * u
    return [int(i) for i in np.flatnonzero(slack <= tol * max(1.0, float(np.max(geom.b))))]


def solve_ipopt(geom, start=None):
    """(5.55) with casadi + IPOPT (the thesis' method)."""
    x = ca.SX.sym("x", 2)            # (r_eMPC, u3_max)
    r, u = x[0], x[1]
    e5 = geom.delta * u / geom.k_w
    rho = (e5 + 2.0 * geom.omega0) * e5 * geom.radius
    g = ca.DM(geom.n12) * (r + rho) + ca.DM(geom.a3) * u - ca.DM(geom.b)
    nlp = {"x": x, "f": -(2.0 * ca.log(r) + ca.log(2.0 * u)), "g": g}
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-13,
            "ipopt.acceptable_tol": 1e-11, "ipopt.sb": "yes", "ipopt.max_iter": 500}
    solver = ca.nlpsol("cylinder", "ipopt", nlp, opts)
    if start is None:
        u0 = 0.25 * _u_upper(geom)
        start = [0.5 * radius_for(geom, u0), u0]
    sol = solver(x0=start, lbx=[1e-12, 1e-12], ubx=[np.inf, np.inf], lbg=-np.inf, ubg=0.0)
    stats = solver.stats()
    if not stats["success"]:
        raise DesignError(f"cylinder (5.55): IPOPT failed ({stats['return_status']})")
    rr, uu = (float(v) for v in np.asarray(sol["x"]).ravel())
    return {"u3_max": uu, "r_empc": rr, "log_volume": log_volume(rr, uu),
            "status": stats["return_status"], "active_rows": _active_rows(geom, rr, uu)}


def polish_optimum(geom, u_guess, tol=1e-6):
    """The maximiser of phi(u) = 2 log r(u) + log 2u in closed form near ``u_guess`` (READINGS L3).

    On a piece where row i is the minimum, r(u) = c0 - c1 u - c2 u^2 with c0 = b_i/n_i,
    c1 = a3_i/n_i + 2 omega0 r delta/k_w, c2 = r (delta/k_w)^2, and phi'(u) = 0 is
    -5 c2 u^2 - 3 c1 u + c0 = 0; at a kink of rows i, j the maximiser is where the two lines
    meet, u = (b_i/n_i - b_j/n_j) / (a3_i/n_i - a3_j/n_j). The candidates of the rows active near
    u_guess are evaluated exactly and the best is returned, so that the answer is a function of the
    set of rows, not of their order or of the search's last steps (congruent scenarios agree to
    rounding). Returns None when no candidate is near u_guess."""
    plane = geom.n12 > ZERO_ROW
    n, b, a3 = geom.n12[plane], geom.b[plane], geom.a3[plane]
    lines = (b - a3 * u_guess) / n
    rows = np.flatnonzero(lines <= lines.min() + tol * max(1.0, abs(lines.min())))
    k = geom.delta / geom.k_w
    c2 = geom.radius * k * k
    cands = []
    for i in rows:
        c0, c1 = b[i] / n[i], a3[i] / n[i] + 2.0 * geom.omega0 * geom.radius * k
        cands.append((-3.0 * c1 + math.sqrt(9.0 * c1 * c1 + 20.0 * c2 * c0)) / (10.0 * c2) if c2 > 0
                     else c0 / (3.0 * c1))
    for i, j in combinations(rows, 2):
        den = a3[i] / n[i] - a3[j] / n[j]
        if abs(den) > 1e-300:
            cands.append((b[i] / n[i] - b[j] / n[j]) / den)
    best = None
    for u in cands:
        r = radius_for(geom, u)
        if u > 0 and r > 0 and abs(u - u_guess) <= tol * max(1.0, u_guess):
            v = log_volume(r, u)
            if best is None or v > best[0] or (v == best[0] and u < best[1]):
                best = (v, u, r)
    return best


def _decade(x):
    """The power of ten at or above x (published IPOPT-vs-sweep agreement: its digits are IPOPT's
    rounding, which moves with the BLAS kernel, issue 14 item 5)."""
    return float(10.0 ** math.ceil(math.log10(x))) if x > 0 else 0.0


def max_volume_cylinder(geom, agree_tol=1e-6):
    """Both methods; raises DesignError when they disagree by more than agree_tol (relative)."""
    ip = solve_ipopt(geom)
    sw = solve_sweep(geom)
    # IPOPT's answer may sit a hair outside U_linear (constraint tolerance): use the sweep's radius
    # at IPOPT's u3_max as a feasibility check, the adopted numbers are the sweep's (exactly feasible).
    diff = {k: abs(ip[k] - sw[k]) / max(abs(sw[k]), 1e-300) for k in ("u3_max", "r_empc")}
    if max(diff.values()) > agree_tol:
        raise DesignError(f"cylinder (5.55): IPOPT {ip['u3_max']:.9g}, {ip['r_empc']:.9g} and the sweep "
                          f"{sw['u3_max']:.9g}, {sw['r_empc']:.9g} disagree")
    u, r = sw["u3_max"], sw["r_empc"]
    polished = polish_optimum(geom, u)
    if polished is not None and polished[0] >= sw["log_volume"] - 1e-12 * max(1.0, abs(sw["log_volume"])):
        u, r = polished[1], polished[2]           # closed form on the active rows (READINGS L3)
    # exact feasibility margin of the adopted cylinder
    slack = geom.b - geom.n12 * (r + geom.rho(u)) - geom.a3 * u
    return {"u3_max": u, "r_empc": r, "e5_max": geom.e5_max(u), "rho_fblin": geom.rho(u),
            "log_volume": log_volume(r, u), "min_slack": float(slack.min()),
            "ipopt": ip, "sweep": sw, "relative_difference": {k: _decade(v) for k, v in diff.items()},
            "adopted": "closed form on the sweep's active rows (READINGS L3), else the sweep; IPOPT and "
                       "the sweep agree within the tolerance"}
