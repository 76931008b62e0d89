"""Step 4 of stage "kappa2" (design/kappa2/stage.py): the terminal cost (5.48), re-derived.

x'P_bar x on e1..e4 with P_bar certified per region, exactly, to bound the eMPC cost and, when some
quadratic can, to decrease along the eMPC closed loop by the MPC's own stage cost (READINGS
K2.4-K2.6; design/kappa2/cost.py); the e5 terms in closed form (K2.5). Where no quadratic can
decrease (K2.7) the published cost is c J + T(e5), J the closed-loop eMPC cost
(design/kappa2/closed_loop_cost.py).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from design.kappa2.cost import NoQuadratic, design_P_bar, e5_terms, lyapunov_margin_bound

AX1, AX2 = [0, 2], [1, 3]


@dataclass(frozen=True)
class EmpcDesign:
    """Steps 2-3 of design_kappa2, what the terminal cost is designed on."""
    axes: str            # "separable" (one 2-state mpQP for both axes) or "coupled" (one 4-state mpQP)
    prob: object         # the eMPC mpQP (5.42) (design.mpqp.problem.MPQP)
    lq: dict             # the LQR gain, the input polygon and the table record (stage.empc_problem)
    rs: object           # the partition's regions (design.kappa2.regions.RegionSet)
    geo: object          # their vertex geometry (design.geometry.quadratic_min.region_geometry)
    axis_poly: tuple     # X_t,1 as (A, b): per axis when separable, in (e1..e4) otherwise

    @property
    def blocks(self):
        """The eMPC blocks of e1..e4: (e1, e3), (e2, e4) when separable."""
        return [AX1, AX2] if self.axes == "separable" else [[0, 1, 2, 3]]


@dataclass(frozen=True)
class PBarDesign:
    """Step 4a's outcome: P_bar's record (design_P_bar), whether it certifies the decrease, why
    not, and the best relative decrease any quadratic can reach (lyapunov_margin_bound)."""
    record: dict
    decrease_certified: bool
    why: str | None
    theta: float


def p_bar(empc, Qs, lam, horizon, eps, progress):
    """Step 4a: P_bar bounding l_eMPC and, when some quadratic can, decreasing (READINGS K2.4, K2.7)."""
    rs, prob, geo = empc.rs, empc.prob, empc.geo
    rep = None if progress is None else (
        lambda it, h: progress(f"kappa2: P_bar iteration {it}: trace {h['trace']:.6g}, {h['new_cuts']} new cuts"))
    theta, _ = lyapunov_margin_bound(rs, prob.A, prob.B, Qs, lam, geo)
    if theta > 0:
        try:
            pb = design_P_bar(rs, prob.A, prob.B, Qs, lam, eps=eps, progress=rep, geometry=geo)
            return PBarDesign(pb, True, None, theta)
        except NoQuadratic as exc:
            why = str(exc)
    else:
        why = (f"best relative decrease of any quadratic (trace 1) at the region vertices is {theta:.3g} "
               f"<= 0")
    # READINGS K2.7: no quadratic decreases along the eMPC closed loop on X_t,1; the terminal
    # cost is then the closed-loop eMPC cost (certified exactly in design/kappa2/closed_loop_cost.py);
    # the bound-only P_bar is still published (the quadratic upper bound of l_eMPC, not used).
    warnings.warn(f"kappa2: no quadratic terminal cost can satisfy the decrease (5.58) on X_t,1 "
                  f"(N_hat = {horizon}; {why}): using the closed-loop eMPC cost", stacklevel=3)
    pb = design_P_bar(rs, prob.A, prob.B, Qs, lam, eps=eps, conditions=("bound",), progress=rep, geometry=geo)
    return PBarDesign(pb, False, why, theta)


def e1_to_e4_and_e5_terms(P_ax, axes, Qt, Q_e, orbit, tu, r_e):
    """Step 4b: P_bar on e1..e4 and the e5 terms of the terminal cost (5.48) (READINGS K2.5).
    Returns (P4, the e5 record, its coefficients (a1, a2, a3, a4))."""
    if axes == "separable":
        P4 = np.zeros((4, 4))
        P4[np.ix_(AX1, AX1)] = P_ax
        P4[np.ix_(AX2, AX2)] = P_ax
    else:
        P4 = P_ax
    e5t = e5_terms(Qt, float(Q_e[4, 4]), orbit["omega0"], orbit["radius"], orbit["delta"], tu.k_w, mu_max=r_e)
    a1, a2, a3, a4 = e5t["coefficients"]
    return P4, e5t, (a1, a2, a3, a4)


def p_bar_record(pbar, P4, axes, lam, Qs, eps):
    """kappa2.json's "P_bar" (without "used_online")."""
    pb = pbar.record
    return {"matrix": P4, "axis_block": pb["P_bar"] if axes == "separable" else None,
            "trace": float(np.trace(P4)), "eigenvalues": np.linalg.eigvalsh(P4),
            "lambda_q": lam, "Q_s": Qs, "eps": eps, "certificate": pb["certificate"],
            "certified": ("on every region, exactly (face enumeration): "
                          + " and ".join({"bound": f"x'P_bar x - V_i(x) >= {eps / 2:g} V_i(x)",
                                          "decrease": f"x'P_bar x - y'P_bar y - x'Q_s x - lambda_q |mu|^2 "
                                                      f">= {eps / 2:g} (x'Q_s x + lambda_q |mu|^2)"}[k]
                                         for k in pb["certificate"])),
            "conditions_binding": pb["binding"], "decrease_certified": pbar.decrease_certified,
            "decrease_not_certifiable": pbar.why,
            "quadratic_lyapunov_margin_bound": pbar.theta,
            "quadratic_lyapunov_margin_bound_meaning": (
                "max over P >= 0, trace 1, of min over region vertices of (x'Px - y'Py) / stage; "
                "<= 0 proves no quadratic terminal cost can satisfy (5.58) on X_t,1")}


def published_terminal_cost(quadratic_ok, P4, coef, empc, Qs, lam, eps):
    """The published terminal cost (design/terminal.py form) and, when no quadratic certifies the
    decrease, the exactly certified closed-loop cost of the eMPC law instead (READINGS K2.7, "Issue 11/14
    (closed-loop terminal cost)"). Returns (terminal_cost, alternative or None, its certificate or None)."""
    from design.kappa2.closed_loop_cost import closed_loop_terminal_cost, value_scale
    a1, a2, a3, a4 = coef
    if quadratic_ok:
        W = np.zeros((5, 5))
        W[:4, :4], W[4, 4] = P4, a2
        tc = {"kind": "quadratic", "W": W, "e5_abs": a1, "e5_poly": [0.0, a3, a4], "decrease_certified": True,
              "certified": "P_bar: bound and decrease on every region, exactly (READINGS K2.4-K2.6)"}
        scale, scale_from = value_scale(empc.prob.Q, empc.prob.R, Qs, lam)
        alt = {"kind": "scaled_empc_value", "scale": scale, "e5_abs": a1, "e5_poly": [a2, a3, a4],
               "partition": "empc_partition.json", "axes": empc.axes, "scale_from": scale_from,
               "l_N": "scale * V_eMPC(e1..e4) + e5_abs |e5| + e5_poly . (e5^2, e5^3, e5^4)"
                      + (" with V_eMPC = V(e1, e3) + V(e2, e4)" if empc.axes == "separable" else "")}
        return tc, alt, None
    tc, vc = closed_loop_terminal_cost(empc, Qs, lam, eps, coef)
    return tc, None, vc
