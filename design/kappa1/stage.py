"""Stage "kappa1" (issue 4): terminal ingredients of the MPC kappa1 (Sec. 5.2) and a
sampled certificate of them.

Pipeline of the design (every step checks its own residual, DesignError otherwise):

  1. Linearised feedback-linearised system A = I + delta A_c, B = delta B_c
     (eq. 5.15 with the missing I and delta; READINGS K1.1), discrete LQR with the
     "linear controller" weights Q_lin, R_lin: K = (R + B'PB)^-1 B'PA, P the Riccati
     solution (READINGS K1.2); A_K = A - BK; P_Q, P_K solve A_K' X A_K - X + Q = 0
     for Q = Q_e (the MPC's state weight) resp. K'K.
  2. Terminal cost l_N (5.23), corrected algebra (READINGS K1.3): e5 loop
     e5[k+1] = (1 - K_w) e5[k], K_w = delta K[2,4] (the loop must decouple),
     f^2 = (2 w0 r)^2 e5^2 + 4 w0 r^2 e5^3 + r^2 e5^4 (signed cubic), published in the
     generic form of design/terminal.py.
  3. c1 = radius of the largest ball about 0 in M.U minus the trajectory's maximal
     acceleration (READINGS K1.4; (5.28) prints M.U itself, so the interpretation
     option of READINGS M1 does not enter kappa1), c2 = r,
     c3 = max_alpha ||K~(alpha)||_2 (5.32) on a grid with local refinement, not
     assumed alpha-independent (READINGS K1.5); C~ = c3^2 I + 2 c1 c2 E55 (5.34;
     READINGS K1.6). Proof that e'C~e <= c1^2 implies c2 e5^2 + c3 ||e|| <= c1:
     c3^2 ||e||^2 <= c1^2 - 2 c1 c2 e5^2 <= (c1 - c2 e5^2)^2, and the first inequality
     gives c2 e5^2 <= c1 / 2, so c1 - c2 e5^2 > 0 and the square root may be taken.
  4. beta from the S-procedure SDP (5.36) (cvxpy + Clarabel, lambda > 0), checked
     against the closed form c1^2 / lambda_max(C~ P^-1) (READINGS K1.7). Steps 3-4:
     design/kappa1/terminal_ellipsoid.py.
  5. Certificate (beyond the thesis; READINGS K1.8): >= 100 000 samples of
     X_term = {e'Pe <= beta} x [0, 2 pi): the terminal law (5.13) on the Euler model
     (5.10) must give (a) F in U, (b) e+ in X_term, (c) the decrease (5.39); also the
     two links of the derivation, (5.31) ||M F|| <= c1 and (5.34) e'C~e <= c1^2.
     Sec. 6.1's "e5 within +-0.006" is not reproduced (READINGS K1.9).

The terminal cost and set are published only in the generic form of
``design/terminal.py`` (which also evaluates them, numpy and casadi).
"""

from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.linalg import solve_discrete_are, solve_discrete_lyapunov

from design.kappa1.eigen import canonical_eigenvectors
from design.kappa1.terminal_ellipsoid import (SDP_AGREE, beta_closed_form, beta_sdp, c3_bound, c_tilde,
                                              input_ball_radius, sym)
from design.terminal import certificate as cert
from design.terminal import ingredients as terminal
from design.artifacts import provenance
from design.errors import DesignError
from design.orbit.orbit_model import A_FL, B_FL, euler_step, f_e5, rot3
from design.orbit.stage import orbit_inputs

RES_TOL = 1e-9          # relative residual of Riccati / Lyapunov equations, decoupling
CERT_TOL = 1e-10        # relative margins below -CERT_TOL are violations (rounding)
DEFAULT_SAMPLES = 100_000
DEFAULT_SEED = 20240401
CERT_ALPHA_GRID = 64    # orientations crossed with special / extra boundary directions
CERT_GRID_DIRECTIONS = 400

def _rel(residual, scale):
    return float(np.abs(residual).max() / max(1.0, float(np.abs(scale).max())))


# ------------------------------------------------------------------ 1. K, P, P_Q, P_K
def linearised_system(delta):
    """A = I + delta A_c, B = delta B_c: Euler discretisation of the feedback-
    linearised 5-state system (5.1) (READINGS K1.1; the thesis' (5.15) lacks I, delta)."""
    return np.eye(5) + delta * A_FL, delta * B_FL


def dlqr(A, B, Q, R):
    """Discrete LQR: P solves the DARE, K = (R + B'PB)^-1 B'PA (READINGS K1.2).
    Returns (K, P, relative DARE residual)."""
    P = sym(solve_discrete_are(A, B, Q, R))
    G = R + B.T @ P @ B
    K = np.linalg.solve(G, B.T @ P @ A)
    res = A.T @ P @ A - P - A.T @ P @ B @ np.linalg.solve(G, B.T @ P @ A) + Q
    r = _rel(res, P)
    if not r <= RES_TOL:
        raise DesignError(f"kappa1: DARE residual {r!r} above {RES_TOL}")
    if np.linalg.eigvalsh(P).min() <= 0:
        raise DesignError("kappa1: the Riccati solution P is not positive definite")
    return K, P, r


def dlyap(A_K, Q):
    """X with A_K' X A_K - X + Q = 0 (SciPy solves a X a^H - X + q = 0: pass A_K').
    Returns (X, relative residual)."""
    X = sym(solve_discrete_lyapunov(A_K.T, Q))
    r = _rel(A_K.T @ X @ A_K - X + Q, X)
    if not r <= RES_TOL:
        raise DesignError(f"kappa1: Lyapunov residual {r!r} above {RES_TOL}")
    return X, r


def e5_loop_factor(A_K, K, delta):
    """K_w of e5[k+1] = (1 - K_w) e5[k] (READINGS K1.3). The e5 loop must decouple
    from e1..e4 in the closed loop A_K, else (5.23)'s geometric sums do not hold."""
    scale = max(1.0, float(np.abs(A_K).max()))
    coupling = max(float(np.abs(A_K[4, :4]).max()), float(np.abs(A_K[:4, 4]).max()))
    if coupling > RES_TOL * scale:
        raise DesignError(f"kappa1: the e5 loop does not decouple in A_K (coupling {coupling!r}); "
                          "(5.23) needs e5[k+1] = (1 - K_w) e5[k]: use weights that do not couple e5")
    K_w = float(delta * K[2, 4])
    if abs((1.0 - A_K[4, 4]) - K_w) > RES_TOL * scale:
        raise DesignError("kappa1: K_w = delta K[2,4] disagrees with 1 - A_K[4,4]")
    if not 0.0 < K_w < 2.0:
        raise DesignError(f"kappa1: e5 loop not stable (K_w = {K_w!r}, need |1 - K_w| < 1)")
    return K_w, coupling / scale


# ----------------------------------------------------------------- 2. terminal cost
def q_u_tilde_norm(M, Q_u):
    """||Q~_u||_2 with Q~_u = M^-T Q_u M^-1 (5.22)."""
    Mi = np.linalg.inv(M)
    return float(np.linalg.norm(sym(Mi.T @ Q_u @ Mi), 2))


def terminal_cost_form(P_Q, P_K, qn, omega0, radius, K_w, e5_cubic="corrected"):
    """l_N of (5.23) in the generic form {"W", "e5_abs", "e5_poly"} of design/terminal.py.

    e5_cubic = "corrected" (READINGS K1.3): f^2 has the cubic term 4 w0 r^2 e5^3;
    "thesis_printed": the printed 4 w0 r e5^3 (for analysis only, not a design option).
    """
    q = 1.0 - K_w
    cubic = {"corrected": 4.0 * omega0 * radius**2, "thesis_printed": 4.0 * omega0 * radius}[e5_cubic]
    poly = [(2.0 * omega0 * radius) ** 2 / (1.0 - q**2), cubic / (1.0 - q**3), radius**2 / (1.0 - q**4)]
    return {"W": sym(P_Q + 2.0 * qn * P_K), "e5_abs": 0.0, "e5_poly": [2.0 * qn * a for a in poly]}


# ----------------------------------------------------------- terminal law (5.13)
def terminal_control(e, K, omega0, radius, M):
    """F = M^-1 R(alpha)^-1 [R(alpha) f(e5) - K e], f = (0, f(e5), 0) (eq. 5.13).
    e = (e1..e5, alpha); numpy vector or casadi symbol."""
    if isinstance(e, (ca.SX, ca.MX)):
        f = ca.vertcat(0, f_e5(e[4], omega0, radius), 0)
        R = rot3(e[5])
        return ca.mtimes(ca.DM(np.linalg.inv(M)), ca.mtimes(R.T, ca.mtimes(R, f) - ca.mtimes(ca.DM(K), e[:5])))
    e = np.asarray(e, float)
    f = np.array([0.0, f_e5(e[4], omega0, radius), 0.0])
    R = rot3(e[5])
    return np.linalg.solve(M, R.T @ (R @ f - K @ e[:5]))


# --------------------------------------------------------------- 5. certificate
@dataclass(frozen=True)
class OrbitInputs:
    """The orbit stage's data kappa1 needs (design/orbit/stage.py orbit_inputs): U = {A_U F <= b_U}
    in the local frame (F_virt excluded), M, omega0, radius and the sampling time delta."""
    M: np.ndarray
    omega0: float
    radius: float
    delta: float
    A_U: np.ndarray
    b_U: np.ndarray

    @classmethod
    def of(cls, M, omega0, radius, delta, A_U, b_U):
        return cls(np.asarray(M, float), float(omega0), float(radius), float(delta),
                   np.asarray(A_U, float), np.asarray(b_U, float))


@dataclass(frozen=True)
class StageCost:
    """The MPC's stage cost e'Q_e e + F'Q_u F."""
    Q_e: np.ndarray
    Q_u: np.ndarray


@dataclass(frozen=True)
class TerminalLaw:
    """The terminal ingredients the certificate checks: the law (5.13) with gain K, X_term =
    {e'Pe <= beta}, the terminal cost tc (generic form of design/terminal/ingredients.py), the
    input ball radius c1 (5.31) and C~ of the bound (5.34)."""
    K: np.ndarray
    P: np.ndarray
    beta: float
    tc: dict
    c1: float
    C: np.ndarray


def _margin_function(law, orbit, cost):
    """casadi Function e (6) -> relative margins, each >= 0 when satisfied:
    input (one per row of U), ball, bound, invariance, decrease (see MARGIN_SCALES)."""
    K, P, beta, tc, c1, C = law.K, law.P, law.beta, law.tc, law.c1, law.C
    M, omega0, radius, delta, A_U, b_U = orbit.M, orbit.omega0, orbit.radius, orbit.delta, orbit.A_U, orbit.b_U
    Q_e, Q_u = cost.Q_e, cost.Q_u
    e = ca.SX.sym("e", 6)
    F = terminal_control(e, K, omega0, radius, M)
    e_next = euler_step(e, F, omega0, radius, M, delta)
    ts = {"kind": "ellipsoid", "P": P, "beta": beta}
    inp = (ca.DM(b_U) - ca.mtimes(ca.DM(A_U), F)) / ca.DM(b_U)
    ball = (c1 - ca.norm_2(ca.mtimes(ca.DM(M), F))) / c1
    bound = (c1**2 - ca.mtimes([e[:5].T, ca.DM(C), e[:5]])) / c1**2
    inv = -terminal.terminal_set_constraints(ts, e_next) / beta
    l0, l1 = terminal.terminal_cost(tc, e), terminal.terminal_cost(tc, e_next)
    stage = ca.mtimes([e[:5].T, ca.DM(Q_e), e[:5]]) + ca.mtimes([F.T, ca.DM(Q_u), F])
    dec = (l0 - l1 - stage) / ca.fmax(stage, 1e-300)
    return ca.Function("kappa1_margins", [e], [inp, ball, bound, inv, dec])


# condition -> how its margin is made relative (all dimensionless; >= 0 is satisfied)
MARGIN_SCALES = {
    "input": "(a) min_i (b_i - a_i.F) / b_i over the rows of U (1 at F = 0, 0 on a facet)",
    "ball": "(5.31) (c1 - ||M F||) / c1: the compensating input lies in the ball of radius c1",
    "bound": "(5.34) (c1^2 - e'C~e) / c1^2: the sufficient condition the S-procedure certifies",
    "invariance": "(b) (beta - e+'P e+) / beta",
    "decrease": "(c) -(l_N(e+) - l_N(e) + e'Q_e e + F'Q_u F) / (e'Q_e e + F'Q_u F)",
}


def certificate_samples(P, beta, n_samples, seed, extra_directions=()):
    """States (n, 6) for the certificate: n_samples random states of X_term (half on the
    boundary, half uniform in volume) with alpha uniform on [0, 2 pi); plus boundary
    points along +-axes and +-``extra_directions`` and CERT_GRID_DIRECTIONS random
    boundary directions, each crossed with CERT_ALPHA_GRID orientations."""
    rng = np.random.default_rng(seed)
    X = cert.sample_ellipsoid(P, beta, n_samples, rng, boundary_fraction=0.5)
    rand = cert.with_alpha(X, cert.sample_alpha(n_samples, rng))
    special = cert.special_directions(P, beta, extra_directions)
    bnd = cert.sample_ellipsoid(P, beta, CERT_GRID_DIRECTIONS, rng, boundary_fraction=1.0)
    grid = cert.cross_alpha(np.vstack([special, bnd]), CERT_ALPHA_GRID)
    return np.vstack([rand, grid])


def extreme_directions(P, C):
    """Generalised eigenvectors of (C, P): the directions where e'Ce is extremal on
    the ellipsoid {e'Pe = const} (the tangent points of the S-procedure bound)."""
    Li = np.linalg.inv(np.linalg.cholesky(P))
    _, V = canonical_eigenvectors(sym(Li @ C @ Li.T))     # kernel-independent (issue 14 item 5)
    return list((Li.T @ V).T)


def kappa1_certificate(law, orbit, cost, n_samples=DEFAULT_SAMPLES, seed=DEFAULT_SEED, raise_on_violation=True):
    """Check the terminal law (5.13) on the Euler model (5.10) on samples of
    X_term = {e'Pe <= beta} (READINGS K1.8): (a) F in U, (b) e+ in X_term, (c) the
    decrease (5.39), and the two links of the thesis' derivation, (5.31) ||M F|| <= c1
    and (5.34) e'C~e <= c1^2. Returns the certificate dict; raises DesignError naming
    the worst sample on a violation (unless raise_on_violation is False)."""
    S = certificate_samples(law.P, law.beta, n_samples, seed, extreme_directions(law.P, law.C))
    fun = _margin_function(law, orbit, cost)
    inp, ball, bound, inv, dec = cert.evaluate_columns(fun, S)
    values = {"input": inp.min(axis=1), "ball": ball[:, 0], "bound": bound[:, 0],
              "invariance": inv[:, 0], "decrease": dec[:, 0]}
    # the casadi evaluation must agree with the numpy one (orbit_model, terminal.py)
    _spot_check(S, values, law, orbit, cost)
    report = cert.margin_report([cert.Margin(k, v, MARGIN_SCALES[k]) for k, v in values.items()],
                                S, CERT_TOL)
    if raise_on_violation:
        cert.require_nonnegative(report, "kappa1")
    return {"samples": int(len(S)), "seed": int(seed),
            **{f"worst_{k}_margin": r["worst"] for k, r in report.items()},
            "violations": {k: r["violations"] for k, r in report.items()},
            "worst_samples": {k: r["worst_sample"] for k, r in report.items()},
            "scales": MARGIN_SCALES, "tolerance": CERT_TOL,
            "sampling": f"{n_samples} random states of X_term (half on the boundary, half uniform in "
                        f"volume), alpha uniform on [0, 2 pi); boundary points along +-axes, +-the "
                        f"generalised eigenvectors of (C~, P) and {CERT_GRID_DIRECTIONS} random "
                        f"directions, each with {CERT_ALPHA_GRID} orientations in [0, 2 pi)"}


def _spot_check(S, values, law, orbit, cost, n=64):
    """Recompute (a)-(c) on n samples with numpy, orbit_model.euler_step and
    terminal.terminal_cost; DesignError if the vectorised casadi margins differ."""
    K, P, beta, tc = law.K, law.P, law.beta, law.tc
    M, omega0, radius, delta, A_U, b_U = orbit.M, orbit.omega0, orbit.radius, orbit.delta, orbit.A_U, orbit.b_U
    Q_e, Q_u = cost.Q_e, cost.Q_u
    for i in np.linspace(0, len(S) - 1, n).astype(int):
        e = S[i]
        F = terminal_control(e, K, omega0, radius, M)
        e1 = euler_step(e, F, omega0, radius, M, delta)
        l0, l1 = terminal.terminal_cost(tc, e), terminal.terminal_cost(tc, e1)
        stage = e[:5] @ Q_e @ e[:5] + F @ Q_u @ F
        ref = {"input": np.min((b_U - A_U @ F) / b_U), "invariance": (beta - e1[:5] @ P @ e1[:5]) / beta,
               "decrease": (l0 - l1 - stage) / max(stage, 1e-300)}
        for k, v in ref.items():
            if abs(v - values[k][i]) > 1e-9:
                raise DesignError(f"kappa1: casadi and numpy {k} margins disagree at sample {list(e)}: "
                                  f"{values[k][i]!r} vs {v!r}")


# ------------------------------------------------------------------- the design
def design_kappa1(orbit, cost, Q_lin, R_lin, max_accel=0.0, n_samples=DEFAULT_SAMPLES, seed=DEFAULT_SEED,
                  e5_cubic="corrected", certify=True):
    """All kappa1 terminal ingredients (a dict of plain numbers and arrays).

    orbit: the orbit stage's data (OrbitInputs); cost: the MPC's stage cost (StageCost);
    Q_lin, R_lin: the linear controller's weights (K, P). max_accel: the trajectory's maximal acceleration,
    subtracted from c1 (5.33); the certificate checks point stabilisation (chi'' = 0).
    e5_cubic: "corrected" (default) or "thesis_printed" (analysis only, READINGS K1.3).
    The interpretation option (READINGS M1) does not enter: (5.28) prints M.U itself
    (READINGS K1.4)."""
    M, omega0, radius, delta = orbit.M, orbit.omega0, orbit.radius, orbit.delta
    A, B = linearised_system(delta)
    K, P, res_dare = dlqr(A, B, Q_lin, R_lin)
    A_K = A - B @ K
    if np.abs(np.linalg.eigvals(A_K)).max() >= 1.0:
        raise DesignError("kappa1: A_K is not Schur stable")
    P_Q, res_q = dlyap(A_K, cost.Q_e)
    P_K, res_k = dlyap(A_K, K.T @ K)
    K_w, coupling = e5_loop_factor(A_K, K, delta)
    qn = q_u_tilde_norm(M, cost.Q_u)
    tc = terminal_cost_form(P_Q, P_K, qn, omega0, radius, K_w, e5_cubic)
    ball = input_ball_radius(orbit.A_U, orbit.b_U, M)
    c1 = ball - float(max_accel)
    if not c1 > 0:
        raise DesignError(f"kappa1: c1 = {c1!r} <= 0: the trajectory's acceleration {max_accel!r} "
                          f"exceeds the input ball radius {ball!r} (5.33)")
    c2 = float(radius)
    c3, alpha_c3, spread = c3_bound(K, omega0, radius)
    C = c_tilde(c1, c2, c3)
    b_sdp, lam, res_sdp = beta_sdp(P, C, c1)
    b_cf = beta_closed_form(P, C, c1)
    if abs(b_sdp - b_cf) > SDP_AGREE * b_cf:
        raise DesignError(f"kappa1: SDP beta {b_sdp!r} and closed-form beta {b_cf!r} disagree")
    # READINGS K1.7, L3: the closed form (an eigenvalue, exact to rounding) once the SDP agrees, so
    # that congruent scenarios publish the same beta (the SDP's last digits follow its iterates)
    beta = b_cf
    Pi = np.linalg.inv(P)
    out = {"A": A, "B": B, "K": K, "P": P, "A_K": A_K, "P_Q": P_Q, "P_K": P_K,
           "Q_u_tilde_norm": qn, "K_omega": K_w, "e5_cubic": e5_cubic,
           "input_ball_radius": ball, "max_accel": float(max_accel),
           "c1": c1, "c2": c2, "c3": c3, "c3_alpha": alpha_c3, "c3_alpha_spread": spread,
           "C_tilde": C, "beta": beta, "beta_sdp": b_sdp, "lambda": lam, "beta_closed_form": b_cf,
           "e5_max": float(np.sqrt(beta * Pi[4, 4])), "e1_max": float(np.sqrt(beta * Pi[0, 0])),
           "terminal_cost": tc, "terminal_set": {"kind": "ellipsoid", "P": P, "beta": beta},
           "residuals": {"dare": res_dare, "lyapunov_P_Q": res_q, "lyapunov_P_K": res_k,
                         "e5_coupling": coupling, "sdp": res_sdp,
                         "beta_sdp_vs_closed_form": abs(b_sdp - b_cf) / b_cf}}
    if certify:
        out["certificate"] = kappa1_certificate(TerminalLaw(K, P, beta, tc, c1, C), orbit, cost, n_samples, seed)
    return out


def upstream_inputs(orbit):
    """OrbitInputs (M, omega0, radius, delta, A_U, b_U) from virtual_fault.json (not live objects)."""
    return OrbitInputs.of(**orbit_inputs(orbit, "kappa1"))


def kappa1_stage(case, upstream, progress=None, n_samples=DEFAULT_SAMPLES, seed=DEFAULT_SEED):
    """Stage "kappa1": {"kappa1.json": {...}} from upstream {"orbit": virtual_fault.json}."""
    t = case.tuning
    d = design_kappa1(upstream_inputs(upstream["orbit"]), StageCost(t.k1_Q_e, t.k1_Q_u),
                      Q_lin=t.k1_Q_lin, R_lin=t.k1_R_lin, n_samples=n_samples, seed=seed)
    terminal.warn_if_tiny("kappa1", d["e1_max"], t.empc_state_box[0],
                          "tuning.kappa1.Q_lin / R_lin (the linear controller's K and P) or tuning.radius")
    summary = {k: d[k] for k in ("K", "P", "beta", "c1", "c2", "c3", "e5_max", "e1_max")}
    summary["certificate"] = {k: d["certificate"][k] for k in (
        "samples", "worst_input_margin", "worst_invariance_margin", "worst_decrease_margin", "seed")}
    return {"kappa1.json": {
        "stage": "kappa1", "case": case.name,
        **d,
        "weights": {"Q_e": t.k1_Q_e, "Q_u": t.k1_Q_u, "Q_lin": t.k1_Q_lin, "R_lin": t.k1_R_lin,
                    "horizon": t.k1_horizon},
        "interpretation": t.interpretation,
        "readings": "READINGS K1.1-K1.9; kappa1 does not depend on the interpretation option (K1.4)",
        "summary": {"kappa1": summary},
        "provenance": provenance(case.inputs_sha256)}}
