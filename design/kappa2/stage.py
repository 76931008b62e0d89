"""Stage "kappa2" (issue 6): terminal ingredients of the MPC kappa2 (Sec. 5.3) and their certificates.

Pipeline (every step checks itself; DesignError otherwise):

  1. Cylinder partition (5.49-5.55; design/cylinder.py): U_bar = M.U minus the nominal input set
     (thesis_literal: M^-1.U, READINGS K2.1), X_t,2 = {|e5| <= delta u3_max / k_w} (per-step gain,
     READINGS K2.2), U_fblin = disk of radius (e5_max + 2 omega0) e5_max r, U_linear = U_bar (-)
     U_fblin, and the max-volume cylinder in U_linear by IPOPT, cross-checked by a golden-section
     sweep over u3_max (agreement 1e-6).
  2. eMPC input set: the regular `polygon_sides`-gon inscribed in the disk of radius r_eMPC
     (READINGS K2.3). The square makes (5.42) separable: one 2-state mpQP (position, velocity of
     one axis) is solved once and used for both axes ("axes": "separable"); other side counts (or
     weights that couple the axes) give the coupled 4-state mpQP, whose partition grows very fast
     with the horizon. B is 4x2 (READINGS K2.3 / thesis-readings (5.40)). Terminal set: maximal
     output-admissible set of the LQR law, terminal cost: DARE (design/output_admissible.py).
  3. X_t,1 = feasible set of the eMPC as one H-polytope in (e1..e4) (separable: the product of the
     axis polygon in (e1, e3) and (e2, e4)), X_term = X_t,1 x X_t,2 (5.57), published as
     terminal_set {"kind": "polytope_interval"}.
  4. Terminal cost (5.48) re-derived (READINGS K2.4-K2.6; design/kappa2/cost.py): x'P_bar x with
     P_bar certified per region, exactly, to bound the eMPC cost AND to decrease along the eMPC
     closed loop by at least the MPC's own stage cost; the e5 terms summed in closed form. Where
     no quadratic can decrease (READINGS K2.7) the terminal cost is c J + T(e5) instead, J the
     closed-loop cost of the eMPC law ("kind": "empc_closed_loop_cost"), its decrease, the path bound
     T_max and the invariance certified exactly (design/kappa2/closed_loop_cost.py); the NMPC then
     needs the law table online (design/empc/closed_loop.py).
  5. Certificate (READINGS K2.8; design/kappa2/certificate.py): >= 100 000 samples of X_term, all
     alpha, terminal controller (5.43) on the Euler model (5.10), decrease of the published cost.

Under `interpretation: thesis_literal` the whole stage runs with M^-1.U; the certificate is then
expected to fail (the physical input F leaves U), which is recorded, not raised: that reading only
exists to show where Sec. 6.1's "5 m" and "+-0.129 rad" come from (READINGS K2.9).
"""
from __future__ import annotations

import warnings
import weakref
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import linprog

from design.kappa2 import cylinder as cyl
from design.artifacts import provenance
from design.errors import DesignError
from design.kappa2.certificate import (DEFAULT_SAMPLES, DEFAULT_SEED, CertifiedTerminal, Locator,
                                       kappa2_certificate)
from design.geometry.polygons import regular_polygon
from design.geometry.quadratic_min import region_geometry
from design.kappa2.cost import q_tilde
from design.kappa2.normalized_table import empc_table
from design.kappa2.regions import RegionSet
from design.kappa2.terminal_cost import (AX1, AX2, EmpcDesign, e1_to_e4_and_e5_terms, p_bar, p_bar_record,
                                         published_terminal_cost)
from design.orbit.artifact import orbit_from_json
from design.orbit.stage import orbit_inputs
from design.terminal.ingredients import warn_if_tiny

AGREE_TOL = 1e-6


# --------------------------------------------------------------------------------------------
# upstream data
# --------------------------------------------------------------------------------------------
def upstream_inputs(orbit):
    """M, omega0, radius, delta, A_U, b_U, interpretation from virtual_fault.json."""
    return dict(orbit_inputs(orbit, "kappa2"), interpretation=orbit_from_json(orbit).interpretation)


def _progress(progress, msg):
    if progress is not None:
        progress(msg)


# --- eMPC problem (5.40)-(5.42) --------------------------------------------------------------
def separable(Q, R, box, Q_e4, sides):
    """True when the 4-state eMPC (5.42) is two copies of one 2-state problem."""
    Q, R, box, Q_e4 = (np.asarray(v, float) for v in (Q, R, box, Q_e4))

    def blocks_ok(W):
        return (np.allclose(W[np.ix_(AX1, AX2)], 0.0, atol=0.0) and
                np.allclose(W[np.ix_(AX1, AX1)], W[np.ix_(AX2, AX2)], rtol=0.0, atol=0.0))
    return (sides == 4 and blocks_ok(Q) and blocks_ok(Q_e4) and R[0, 1] == 0.0 and R[1, 0] == 0.0
            and R[0, 0] == R[1, 1] and box[0] == box[1] and box[2] == box[3])


def empc_problem(delta, Q, R, box, sides, r_empc, horizon, axes):
    """The mpQP of (5.42) in the project convention (design/mpqp.py) and its LQR data."""
    from design.mpqp.explorer import MPQPProblem
    from design.mpqp.output_admissible import lqr_output_admissible_set, lqr_terminal
    Q, R, box = (np.asarray(v, float) for v in (Q, R, box))
    Ap, bp, Vp = regular_polygon(sides, r_empc)
    if axes == "separable":
        A = np.array([[1.0, delta], [0.0, 1.0]])
        B = np.array([[0.0], [delta]])
        Qa, Ra = Q[np.ix_(AX1, AX1)], R[:1, :1]
        Hx = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
        hx = np.array([box[0], box[0], box[2], box[2]])
        Hu, hu = np.array([[1.0], [-1.0]]), np.array([bp[0], bp[0]])     # |mu_i| <= r / sqrt 2
    else:
        A = np.eye(4)
        A[0, 2] = A[1, 3] = delta
        B = np.zeros((4, 2))
        B[2, 0] = B[3, 1] = delta                                    # 4x2 (READINGS K2.3)
        Qa, Ra = Q, R
        Hx = np.vstack([np.eye(4), -np.eye(4)])
        hx = np.concatenate([box, box])
        Hu, hu = Ap, bp
    P, K = lqr_terminal(A, B, Qa, Ra)
    Ht, ht = lqr_output_admissible_set(A, B, K, (Hx, hx), (Hu, hu))
    prob = MPQPProblem(A, B, Qa, Ra, P, horizon, (Hx, hx), (Hu, hu), (Ht, ht))
    return prob, {"polygon": {"sides": sides, "A": Ap, "b": bp, "vertices": Vp, "radius": r_empc},
                  "lqr_K": K, "lqr_P": P}


def product_polytope(Aa, ba):
    """X_t,1 in (e1..e4) from the axis polygon in (position, velocity)."""
    Aa, ba = np.asarray(Aa, float), np.asarray(ba, float)
    k = len(ba)
    A = np.zeros((2 * k, 4))
    A[:k, 0], A[:k, 2] = Aa[:, 0], Aa[:, 1]
    A[k:, 1], A[k:, 3] = Aa[:, 0], Aa[:, 1]
    return A, np.concatenate([ba, ba])


def axis_feasible_set(prob, rs, tol=1e-9):
    """X_t,1 of one axis: the N-step controllable set by backward recursion (design/kappa2_long.py),
    cross-checked against the partition: every region vertex lies in it and every one of its
    vertices lies in the convex hull of the region vertices (so it equals the union of the regions)."""
    from scipy.spatial import ConvexHull
    from design.geometry.polygons import polygon_vertices
    from design.geometry.polygons import polygon_hrep
    from design.kappa2.controllable_sets import controllable_sets_2d
    Hx, hx = prob.state_constraints
    hu = prob.input_constraints[1]
    V = controllable_sets_2d(prob.A, prob.B, (-hu[1], hu[0]), Hx, hx, polygon_vertices(*prob.terminal_set),
                             prob.N)[prob.N]
    A, b = polygon_hrep(V)
    P0, P1, _ = rs.edges_2d()
    pts = np.vstack([P0, P1])
    scale = max(1.0, float(np.abs(b).max()))
    out = float(np.max(pts @ A.T - b))
    hull = ConvexHull(pts)
    Ah, bh = polygon_hrep(pts[hull.vertices])
    missing = float(np.max(V @ Ah.T - bh))
    if out > tol * scale or missing > tol * scale:
        raise DesignError(f"kappa2: X_t,1 by backward recursion and the partition's union disagree "
                          f"(region vertices outside by {out:.3g}, set vertices outside the regions by "
                          f"{missing:.3g})")
    return A, b, {"method": "backward recursion S_k = X ∩ A^-1 (S_(k-1) (+) (-B U)), S_0 = X_t "
                            "(design/kappa2_long.py), checked against the partition's region vertices",
                  "region_vertices_outside": out, "set_vertices_outside_regions": missing}


def e1_reach(A4, b4):
    """Largest e1 with (e1, 0, 0, 0) in X_t,1."""
    res = linprog([-1.0], A_ub=A4[:, :1], b_ub=b4, bounds=[(None, None)], method="highs")
    if res.status != 0:
        raise DesignError(f"e1_reach LP: {res.message}")
    return float(-res.fun)


# --------------------------------------------------------------------------------------------
# the design
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Kappa2Tuning:
    """The case's kappa2 tuning (Appendix B): the NMPC weights, k_w, the eMPC (5.42) and the reading."""
    interpretation: str              # adopted (M.U) | thesis_literal (M^-1.U), READINGS M1
    k_w: float                       # per-step e5 gain (READINGS K2.2)
    Q_e: np.ndarray                  # (5, 5) NMPC state weight
    Q_u: np.ndarray                  # (3, 3) NMPC input weight
    empc_Q: np.ndarray               # (4, 4) eMPC weights and state box (|e1|, |e2|, |e3|, |e4|)
    empc_R: np.ndarray
    empc_box: tuple
    empc_horizon: int                # N_hat
    polygon_sides: int               # the eMPC input set: a regular polygon in the cylinder's disk
    nominal_radius: float = 0.0      # nominal input disk removed from U_bar (0: point stabilisation)

    @classmethod
    def from_case(cls, t, **changes):
        return replace(cls(t.interpretation, t.k_w, t.k2_Q_e, t.k2_Q_u, t.empc_Q, t.empc_R, t.empc_state_box,
                           t.empc_horizon, t.polygon_sides), **changes)


def _cylinder(orbit, tu, progress):
    """Step 1: U_bar and the max-volume cylinder (5.49-5.55)."""
    Abar, bbar = cyl.input_set_ucheck(orbit["A_U"], orbit["b_U"], orbit["M"], tu.interpretation,
                                      tu.nominal_radius)
    geom = cyl.InputGeometry(Abar, bbar, orbit["omega0"], orbit["radius"], orbit["delta"], tu.k_w)
    cy = cyl.max_volume_cylinder(geom, AGREE_TOL)
    _progress(progress, f"kappa2: cylinder u3_max = {cy['u3_max']:.6g} rad/s^2, r_eMPC = {cy['r_empc']:.6g}, "
                        f"e5_max = {cy['e5_max']:.6g} rad/s")
    return Abar, bbar, cy


def _empc(orbit, tu, Q_e, r_e, progress):
    """Step 2: the eMPC (5.42) as an mpQP and its explicit partition."""
    from design.mpqp.explorer import solve_mpqp
    axes = "separable" if separable(tu.empc_Q, tu.empc_R, tu.empc_box, Q_e[:4, :4], tu.polygon_sides) else "coupled"
    if axes == "coupled":
        warnings.warn(f"kappa2: coupled 4-state eMPC ({tu.polygon_sides} sides or coupled weights): its "
                      f"partition grows very fast with the horizon ({tu.empc_horizon})", stacklevel=3)
    prob, lq = empc_problem(orbit["delta"], tu.empc_Q, tu.empc_R, tu.empc_box, tu.polygon_sides, r_e,
                            tu.empc_horizon, axes)

    def solve(problem):
        return solve_mpqp(problem, progress=None if progress is None else (
            lambda nr, nq, t: progress(f"kappa2: eMPC partition {nr} regions, queue {nq}, {t:.0f} s "
                                       f"({nr / max(t, 1e-9):.0f} regions/s; the total is not known in advance)")))
    if axes == "separable":            # the normalized table where the state box is inactive (READINGS E1)
        prob, part, table = empc_table(prob, lq, solve, (tu.empc_box[0], tu.empc_box[2]))
    else:
        part, table = solve(prob), {"kind": "own", "scale": None, "box_inactive_proof": None}
    _progress(progress, f"kappa2: eMPC partition {len(part.regions)} regions ({axes}, {table['kind']} table)")
    return axes, prob, dict(lq, table=table), part


def _terminal_set_1(prob, part, rs, axes):
    """Step 3: X_t,1, the eMPC's feasible set (per axis and as the 4-D product when separable)."""
    from design.mpqp.explorer import feasible_set
    if axes == "separable":
        Af, bf, xcheck = axis_feasible_set(prob, rs)
        A4, b4 = product_polytope(Af, bf)
    else:
        Af, bf = feasible_set(part)
        A4, b4 = Af, bf
        xcheck = {"method": "design.mpqp.feasible_set (hull of the region vertices)"}
    return Af, bf, A4, b4, xcheck


def design_kappa2(orbit, tu, n_samples=DEFAULT_SAMPLES, seed=DEFAULT_SEED, certify=True, progress=None,
                  P_eps=1e-6):
    """All kappa2 ingredients from the orbit data (M, omega0, radius, delta, A_U, b_U: orbit_inputs)
    and the tuning (Kappa2Tuning). Returns (ingredients dict, partition) with the mpQP partition."""
    Q_e, Q_u = np.asarray(tu.Q_e, float), np.asarray(tu.Q_u, float)
    orbit = dict(orbit, M=np.asarray(orbit["M"], float))
    if not np.allclose(Q_e[:4, 4], 0.0, atol=0.0):
        raise DesignError("kappa2: Q_e couples e1..e4 and e5; (5.46) requires a block-diagonal Q_e")
    Abar, bbar, cy = _cylinder(orbit, tu, progress)                                    # 1. cylinder
    axes, prob, lq, part = _empc(orbit, tu, Q_e, cy["r_empc"], progress)              # 2. eMPC
    rs = RegionSet.from_regions(part.regions)
    Af, bf, A4, b4, xcheck = _terminal_set_1(prob, part, rs, axes)                     # 3. X_t,1
    empc = EmpcDesign(axes, prob, lq, rs, region_geometry(rs), (Af, bf))
    Qt = q_tilde(orbit["M"], Q_u)                                                      # 4. terminal cost
    lam = float(np.linalg.eigvalsh(Qt[:2, :2]).max())
    qhat = float(np.linalg.eigvalsh(np.asarray(tu.empc_R, float)).min())
    Qs = Q_e[np.ix_(AX1, AX1)] if axes == "separable" else Q_e[:4, :4]
    pbar = p_bar(empc, Qs, lam, tu.empc_horizon, P_eps, progress)
    P4, e5t, coef = e1_to_e4_and_e5_terms(pbar.record["P_bar"], axes, Qt, Q_e, orbit, tu, cy["r_empc"])
    tc, tc_alt, value_cert = published_terminal_cost(pbar.decrease_certified, P4, coef, empc, Qs, lam, P_eps)
    ts = {"kind": "polytope_interval", "A": A4, "b": b4, "e5_max": cy["e5_max"]}
    out = {
        "input_set": {"space": "u_check = M F (local frame; m/s^2, m/s^2, rad/s^2)",
                      "U_bar": {"A": Abar, "b": bbar},
                      "definition": ("M.U" if tu.interpretation == "adopted" else "M^-1.U (thesis_literal)")
                      + (f" minus a nominal disk of radius {tu.nominal_radius}" if tu.nominal_radius else
                         " (point stabilisation: no nominal input)")},
        "cylinder": cy,
        "X_t2": {"e5_max": cy["e5_max"], "u3_max": cy["u3_max"],
                 "relation": "e5_max = delta u3_max / k_w (READINGS K2.2)"},
        "polygon": {**lq["polygon"], "half_side": float(lq["polygon"]["b"][0]) if tu.polygon_sides == 4 else None},
        "empc": {"axes": axes, "horizon": int(tu.empc_horizon), "regions": len(part.regions),
                 "A": prob.A, "B": prob.B, "Q": prob.Q, "R": prob.R, "P": prob.P,
                 "lqr_K": lq["lqr_K"], "terminal_set_rows": int(len(prob.terminal_set[1])), "table": lq["table"],
                 "qp_rows": part.stats.get("qp_rows"), "parameter_rows": part.stats.get("parameter_rows")},
        "X_t1": {"A": A4, "b": b4, "e1_reach": e1_reach(A4, b4), "cross_check": xcheck,
                 **({"axis": {"A": Af, "b": bf, "coordinates": "(position, velocity) of one axis"}}
                    if axes == "separable" else {})},
        "P_bar": dict(p_bar_record(pbar, P4, axes, lam, Qs, P_eps), used_online=value_cert is None),
        "assumption_thesis_Q_u": {
            "condition": "Q_hat_u - R^-T Q~_u R^-1 >= 0 for all alpha (Sec. 5.3.2), Q~_u = M^-T Q_u M^-1",
            "lambda_max_Q_tilde_u12": lam, "lambda_min_Q_hat_u": qhat, "holds": bool(qhat >= lam),
            "consequence": "l_eMPC >= the MPC's infinite-horizon cost only if it holds; P_bar is therefore "
                           "required to decrease by the MPC's own stage cost (READINGS K2.4)"},
        "e5_terms": e5t,
        "terminal_cost": tc,
        **({"terminal_cost_alternative": tc_alt} if tc_alt is not None else {}),
        **({"terminal_cost_certificate": value_cert} if value_cert is not None else {}),
        "terminal_set": ts,
    }
    if certify:
        closed_loop = None
        if value_cert is not None:          # the closed-loop cost on the law table (design/empc/closed_loop.py)
            from design.empc.closed_loop import closed_loop_terminal
            closed_loop = closed_loop_terminal(tc, law_table_of(part))
        terminal = CertifiedTerminal(tu.k_w, tc, ts, axes, Locator(rs, geometry=empc.geo), (Af, bf), tc_alt,
                                     closed_loop)
        out["certificate"] = _certify(orbit, tu, terminal, n_samples, seed, progress)
    return out, part


def _certify(orbit, tu, terminal, n_samples, seed, progress):
    """Step 5: the sampled certificate (READINGS K2.8) of the terminal ingredients ``terminal``."""
    _progress(progress, f"kappa2: certificate on {n_samples} samples")
    # what the design claims must hold (READINGS K2.8, K2.11) under the adopted reading: the decrease
    # of the published terminal cost; for a quadratic also its bound and the recorded alternative
    must = ("input", "invariance", "located", "decrease")
    must += (("bound", "decrease_alternative") if terminal.closed_loop is None
             else ("closed_loop_identity", "path_length"))
    c = kappa2_certificate(orbit, terminal, tu.Q_e, tu.Q_u, n_samples, seed,
                           raise_on=must if tu.interpretation == "adopted" else ())
    c["passed"] = not any(c["violations"].values())
    c["must_hold"] = list(must)
    return c


_LAW_TABLES = weakref.WeakKeyDictionary()


def law_table_of(part):
    """The law table (design/empc/laws.py) of ``part``, built once (certificate and JSON share it);
    of a scaled normalized partition, the a = 1 table with scale_a = a (READINGS S13.2)."""
    if part not in _LAW_TABLES:
        from design.empc.laws import law_table
        hat = part.normalized                # (a = 1 partition, a) or None
        _LAW_TABLES[part] = law_table(part.regions) if hat is None else dict(law_table(hat[0].regions), scale_a=hat[1])
    return _LAW_TABLES[part]


def kappa2_stage(case, upstream, progress=None, n_samples=DEFAULT_SAMPLES, seed=DEFAULT_SEED):
    """Stage "kappa2": {"kappa2.json", "empc_partition.json"} from upstream {"orbit": virtual_fault.json}.

    `progress(message)` (optional) receives one-line progress messages (the mpQP's regions, queue
    length and elapsed time, the P_bar iterations, the certificate)."""
    t = case.tuning
    up = upstream_inputs(upstream["orbit"])
    if up["interpretation"] != t.interpretation:
        raise DesignError(f"kappa2: virtual_fault.json was made with interpretation {up['interpretation']!r}, "
                          f"the case says {t.interpretation!r}: rerun the orbit stage")
    orbit = {k: v for k, v in up.items() if k != "interpretation"}
    d, part = design_kappa2(orbit, Kappa2Tuning.from_case(t), n_samples=n_samples, seed=seed, progress=progress)
    warn_if_tiny("kappa2", d["X_t1"]["e1_reach"], t.empc_state_box[0],
                 "tuning.kappa2.empc.horizon (X_t,1 grows with it), tuning.kappa2.k_w or tuning.kappa2.empc.R")
    c = d["certificate"]
    summary = {
        "k_w": t.k_w, "u3_max": d["cylinder"]["u3_max"], "r_empc": d["cylinder"]["r_empc"],
        "polygon_sides": t.polygon_sides, "e5_max": d["X_t2"]["e5_max"],
        "empc": {"horizon": t.empc_horizon, "regions": d["empc"]["regions"], "e1_reach": d["X_t1"]["e1_reach"],
                 "axes": d["empc"]["axes"], "table": d["empc"]["table"]["kind"],
                 "box_ratio": (d["empc"]["table"]["box_inactive_proof"] or {}).get("ratio")},
        "P_bar": d["P_bar"]["matrix"],
        "certificate": {k: c[k] for k in ("samples", "seed", "worst_input_margin", "worst_invariance_margin",
                                          "worst_decrease_margin", "worst_bound_margin",
                                          "worst_decrease_alternative_margin", "worst_closed_loop_identity_margin",
                                          "worst_path_length_margin", "passed") if k in c},
        "decrease_certified": d["terminal_cost"]["decrease_certified"],
        "terminal_cost_kind": d["terminal_cost"]["kind"],
        **({"terminal_cost_T_max": d["terminal_cost"]["T_max"]} if "T_max" in d["terminal_cost"] else {}),
        "interpretation": t.interpretation,
    }
    prov = provenance(case.inputs_sha256)
    kappa2 = {"stage": "kappa2", "case": case.name, "interpretation": t.interpretation,
              "weights": {"Q_e": t.k2_Q_e, "Q_u": t.k2_Q_u, "k_w": t.k_w, "horizon": t.k2_horizon,
                          "empc": {"horizon": t.empc_horizon, "Q": t.empc_Q, "R": t.empc_R,
                                   "state_box": t.empc_state_box, "polygon_sides": t.polygon_sides}},
              **d,
              "readings": "READINGS K2.1-K2.12, 'Issue 11/14 (closed-loop terminal cost)'",
              "summary": {"kappa2": summary},
              "provenance": prov}
    return {"kappa2.json": kappa2, "empc_partition.json": _law_partition(d, part, prov, progress)}


def _law_partition(d, part, prov, progress):
    """empc_partition.json: the law partition (design/empc/artifact.py) with law_table_of(part)."""
    from design.empc.artifact import partition_json
    _progress(progress, f"kappa2: law table of {len(part.regions)} regions")
    rec = d["empc"]["table"]                 # key: the normalized problem's, with a scaled table (S13.2)
    table, kind = law_table_of(part), {k: rec[k] for k in ("kind", "scale", "key") if k in rec}
    return partition_json(d["empc"]["axes"], kind, part.problem.to_json(), table, prov)
