"""kappa1 and kappa2 as online NMPC (5.12) in casadi, solved by IPOPT.

Problem (one solver, built once per run; the start and the reference are parameters):

  min   sum_{k=0}^{N-1} e_k' Q_e e_k + u_bar_k' Q_u u_bar_k  +  l_N(e_N)
  s.t.  e_0 = e(t)                                  (measured error state, 6 entries)
        e_{k+1} = Phi(e_k, F_k)                     Euler model (5.10) = orbit_model.euler_step
        F_k = u_bar_k + R(alpha_k)^-1 u_tilde_k     nominal input (5.11), Remark 24
        A_U F_k <= b_U                              F_k in U (H-rep of virtual_fault.json)
        e_k[0:5] in X  (optional box)               k = 0..N-1
        e_N in X_term                               terminal set from kappa{1,2}.json

with e = (e1..e5, alpha) (alpha is the predicted orientation that rotates the nominal
input, Remark 24; READINGS S.8), u_tilde_k = m (chi1''(t+k delta), chi2''(t+k delta), 0) in global
coordinates and R^-1 = R(alpha_k)^T (eq. 4.16). Multiple shooting: the e_k and u_bar_k
are all decision variables, the model enters as equality constraints.

Terminal ingredients come from the design artifacts through ``design/terminal.py``
(ellipsoid for kappa1, polytope x interval for kappa2). Two exact reformulations make
the NLP smooth and well scaled (the optimum is unchanged):
  * a1 |e5_N| of (5.48) becomes a1 s with s >= e5_N, s >= -e5_N;
  * the ellipsoid e'Pe <= beta is imposed as e'Pe / beta - 1 <= 0.

Solver: IPOPT through ``casadi.nlpsol`` on an SX graph, MUMPS, options ``IPOPT_OPTIONS``:
tol, constr_viol_tol and acceptable_constr_viol_tol 1e-8 (an "acceptable" solution
must still be feasible), max_iter 500, bound_relax_factor 0 (bounds are never
relaxed), no output. Warm start: from the second step on, the previous solution
shifted by one step (last stage repeated, e_0 replaced by the measurement) is the
primal initial guess, and the previous multipliers are passed as well (IPOPT's
warm_start_init_point with small bound pushes and mu_init 1e-4, ``IPOPT_WARM``); if
the warm-started solve fails, it is repeated cold from the same primal guess.

Start (``NMPC.start``, READINGS S.7): the initial guess is a rollout of kappa_fb (5.2, truncated into
U) on the Euler model; if IPOPT does not solve the problem, a phase-1 problem (same
constraints, terminal set relaxed by sigma >= 0, minimise sigma; from the kappa_fb and
the u_bar = 0 rollouts, the smaller local optimum counts) measures how far the
terminal set is out of reach. sigma > SIGMA_TOL (relative to the terminal set's scale)
means the start is outside the feasible set (up to IPOPT being a local method): raised
as ``InfeasibleStart``, never run with a relaxed constraint. If sigma ~ 0 the main
problem is re-solved from the phase-1 point; failing that is a ``DesignError``.
``feasible_extent`` bisects the segment from the reference to an infeasible start
with the same phase-1 test (reported with the infeasible start).

Later steps (``NMPC.step``, READINGS S.4): if IPOPT fails (the noise can push the state out of the
feasible set), the fallback is the previous plan shifted by one step: its next input
F_{1|t-1}, which lies in U. When the plan is exhausted the fallback is kappa_fb.
Every fallback step is counted (``fallback_steps``).
"""

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from design.errors import DesignError
from design.geometry.halfspaces import HPolytope
from design.orbit.kappa_fb import FeedbackGains, kappa_fb
from design.orbit.orbit_model import euler_step, rot3
from design.terminal.ingredients import terminal_cost, terminal_set_constraints

IPOPT_OPTIONS = {
    "ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
    "ipopt.tol": 1e-8, "ipopt.constr_viol_tol": 1e-8, "ipopt.max_iter": 500,
    "ipopt.bound_relax_factor": 0.0, "ipopt.linear_solver": "mumps",
    "ipopt.acceptable_constr_viol_tol": 1e-8,   # an "acceptable" solution must still be feasible
}
IPOPT_WARM = {"ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-6,
              "ipopt.warm_start_mult_bound_push": 1e-6, "ipopt.mu_init": 1e-4}
SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
SIGMA_TOL = 1e-6


class InfeasibleStart(Exception):
    """The NMPC (5.12) has no solution at the start state (exit status 3)."""


@dataclass
class Solution:
    F: np.ndarray            # N x 3 full inputs F_k (local frame, excl. F_virt)
    u_bar: np.ndarray        # N x 3
    u_nom: np.ndarray        # N x 3 R(alpha_k)^-1 u_tilde_k
    e: np.ndarray            # (N+1) x 6 predicted errors
    cost: float
    iterations: int
    solve_time: float        # s, wall clock (machine-dependent)
    status: str


@dataclass(frozen=True)
class NMPCData:
    """Everything the NMPC needs, read from the artifacts and the case."""
    horizon: int
    Q_e: np.ndarray
    Q_u: np.ndarray
    delta: float
    mass: float
    omega0: float
    radius: float
    M: np.ndarray
    U_A: np.ndarray
    U_b: np.ndarray
    terminal_cost: dict
    terminal_set: dict
    gains: FeedbackGains          # kappa_fb, for the initial guess and the last fallback
    state_box: np.ndarray = None  # (5,) bounds |e_i| <= box_i on e1..e5, or None
    terminal_value: object = None  # design.empc.closed_loop.ClosedLoopTerminal when l_N has the closed-loop eMPC cost


def nmpc_data(kind, case, orbit, terminal_cost, terminal_set, state_box=None, terminal_value=None):
    """NMPCData of kappa1 (kind "k1") or kappa2 ("k2") from the case, the orbit stage
    (design/orbit/artifact.py Orbit) and the terminal ingredients (design/terminal/ingredients.py form)."""
    t = case.tuning
    if kind == "k1":
        horizon, Q_e, Q_u = t.k1_horizon, t.k1_Q_e, t.k1_Q_u
    else:
        horizon, Q_e, Q_u = t.k2_horizon, t.k2_Q_e, t.k2_Q_u
    return NMPCData(horizon=horizon, Q_e=Q_e, Q_u=Q_u, delta=t.delta, mass=case.robot.mass, omega0=orbit.omega0,
                    radius=orbit.radius, M=np.asarray(orbit.M, float), U_A=np.asarray(orbit.U_A, float),
                    U_b=np.asarray(orbit.U_b, float), terminal_cost=terminal_cost, terminal_set=terminal_set,
                    gains=FeedbackGains(*orbit.gains),
                    state_box=None if state_box is None else np.asarray(state_box, float),
                    terminal_value=terminal_value)


class NMPC:
    """One NMPC (5.12); ``start`` once, then ``step`` per controller sample."""

    def __init__(self, data, ipopt_options=None):
        self.d = data
        self.opts = dict(IPOPT_OPTIONS, **(ipopt_options or {}))
        self.U = HPolytope.of(data.U_A, data.U_b)
        self._build()
        self.prev = None          # last Solution used (for the shift)
        self.prev_raw = None      # (x, lam_x, lam_g) of the last successful solve
        self.plan_age = 0
        self.fallback_steps = 0
        self.region_resolves = 0  # extra solves for the closed-loop cost's piece (design/empc/closed_loop.py)
        self.phase1_result = None

    # ------------------------------------------------------------------ building
    def _build(self):
        d = self.d
        N, nU = d.horizon, len(d.U_b)
        e = [ca.SX.sym(f"e{k}", 6) for k in range(N + 1)]
        ub = [ca.SX.sym(f"u{k}", 3) for k in range(N)]
        tc = d.terminal_cost
        self.has_abs = float(tc["e5_abs"]) != 0.0
        s = ca.SX.sym("s", 1 if self.has_abs else 0)
        e0 = ca.SX.sym("e0", 6)
        acc = ca.SX.sym("acc", 2 * N)           # chi'' at t + k delta, k = 0..N-1
        Qe, Qu = ca.DM(d.Q_e), ca.DM(d.Q_u)
        A_U, b_U = ca.DM(self.U.A), ca.DM(self.U.b)
        cost, g, lbg, ubg = 0, [e[0] - e0], [0.0] * 6, [0.0] * 6
        F_sym = []
        for k in range(N):
            a = acc[2 * k:2 * k + 2]
            u_tilde = d.mass * ca.vertcat(a[0], a[1], 0)
            u_nom = ca.mtimes(rot3(e[k][5]).T, u_tilde)        # R(alpha_k)^-1 u_tilde (5.11)
            F = ub[k] + u_nom
            F_sym.append(ca.vertcat(F, u_nom))
            nxt = euler_step(e[k], F, d.omega0, d.radius, d.M, d.delta, (a[0], a[1]))
            g += [e[k + 1] - nxt]
            lbg += [0.0] * 6
            ubg += [0.0] * 6
            g += [ca.mtimes(A_U, F) - b_U]
            lbg += [-np.inf] * nU
            ubg += [0.0] * nU
            x5 = e[k][:5]
            cost += ca.mtimes([x5.T, Qe, x5]) + ca.mtimes([ub[k].T, Qu, ub[k]])
        eN = e[N]
        tc_smooth = dict(tc, e5_abs=0.0)
        cost += terminal_cost(tc_smooth, eN)
        vq = ca.SX.sym("vq", self._value_params())
        cost += self._value_term(eN, vq)
        if self.has_abs:
            cost += float(tc["e5_abs"]) * s
            g += [s - eN[4], s + eN[4]]
            lbg += [0.0, 0.0]
            ubg += [np.inf, np.inf]
        gT = self._terminal_g(eN)
        self.n_g_main = sum(int(x.numel()) for x in g)
        w = ca.vertcat(*e, *ub, s)
        p = ca.vertcat(e0, acc, vq)
        self.nw_e, self.nw_u = 6 * (N + 1), 3 * N
        self.lbx, self.ubx = self._bounds(s.numel())
        self.g_main = (ca.vertcat(*g), lbg, ubg)
        self.gT = gT
        nlp = {"x": w, "p": p, "f": cost, "g": ca.vertcat(*g, gT)}
        self.lbg = np.array(lbg + [-np.inf] * gT.numel())
        self.ubg = np.array(ubg + [0.0] * gT.numel())
        self.solver = ca.nlpsol("nmpc", "ipopt", nlp, self.opts)
        self.solver_warm = ca.nlpsol("nmpc_warm", "ipopt", nlp, dict(self.opts, **IPOPT_WARM))
        self._unpack = ca.Function("unpack", [w, p], [ca.horzcat(*e).T, ca.horzcat(*ub).T,
                                                      ca.horzcat(*F_sym).T, cost])
        self._sym = (w, p, cost, g, lbg, ubg, gT, s)

    def _terminal_g(self, eN):
        ts = self.d.terminal_set
        g = terminal_set_constraints(ts, eN)
        if ts["kind"] == "ellipsoid":
            g = (g + float(ts["beta"])) / float(ts["beta"]) - 1.0
        return g

    def _bounds(self, ns):
        N = self.d.horizon
        lbx = np.full(self.nw_e + self.nw_u + ns, -np.inf)
        ubx = np.full_like(lbx, np.inf)
        if self.d.state_box is not None:
            box = np.asarray(self.d.state_box, float)
            for k in range(N):                     # e_k in X, k = 0..N-1 (5.12)
                lbx[6 * k:6 * k + 5] = -box
                ubx[6 * k:6 * k + 5] = box
        if ns:
            lbx[-1] = 0.0
        return lbx, ubx

    def _phase1_solver(self):
        """min sigma s.t. everything of (5.12) but g_T(e_N) <= sigma, sigma >= 0."""
        if getattr(self, "solver_p1", None) is None:   # built on first use only
            w, p, cost, g, lbg, ubg, gT, s = self._sym
            sig = ca.SX.sym("sigma")
            nlp = {"x": ca.vertcat(w, sig), "p": p, "f": sig + 1e-8 * cost,
                   "g": ca.vertcat(*g, gT - sig)}
            self.solver_p1 = ca.nlpsol("nmpc_phase1", "ipopt", nlp, self.opts)
        return self.solver_p1

    # ------------------------------------------------------------------ solving
    def _value_params(self):
        v = self.d.terminal_value
        if self.d.terminal_cost.get("kind") != "empc_closed_loop_cost":
            return 0
        if v is None:
            raise DesignError("NMPC: the terminal cost needs the eMPC closed-loop cost (terminal_value)")
        return sum(len(b) ** 2 + len(b) + 1 for b in v.blocks)

    def _value_term(self, eN, vq):
        """scale * sum_b (x_b'H_b x_b + f_b'x_b + c_b), (H_b, f_b, c_b) = parameters vq: the
        closed-loop cost's piece of the path through the terminal state (design/empc/closed_loop.py)."""
        if not vq.numel():
            return 0
        out, k = 0, 0
        for blk in self.d.terminal_value.blocks:
            n = len(blk)
            x = ca.vertcat(*[eN[i] for i in blk])
            H = ca.reshape(vq[k:k + n * n], n, n).T
            f = vq[k + n * n:k + n * n + n]
            out += ca.mtimes([x.T, H, x]) + ca.mtimes(f.T, x) + vq[k + n * n + n]
            k += n * n + n + 1
        return float(self.d.terminal_cost["empc_cost_scale"]) * out

    def _params(self, e0, accs, regions=None):
        v = self.d.terminal_value if self._value_params() else None
        vq = [] if v is None else v.quadratics(regions or v.regions(np.zeros(4)))
        return np.concatenate([np.asarray(e0, float), np.asarray(accs, float).reshape(-1), vq])

    def _solve(self, solver, x0, p, lam=None):
        """IPOPT on (5.12); with the closed-loop eMPC cost, repeated (warm) until the terminal
        state's path piece is the one used (a piece met twice ends the loop: the state is then on a
        common boundary of the pieces, where J is continuous). Returns (res, status,
        iterations, seconds, p)."""
        v = self.d.terminal_value if self._value_params() else None
        n0 = 6 + 2 * self.d.horizon
        regions = None if v is None else v.regions(np.asarray(x0)[6 * self.d.horizon:][:4])
        seen, total_it, total_dt = set(), 0, 0.0
        while True:
            if v is not None:
                p = np.concatenate([p[:n0], v.quadratics(regions)])
            args = dict(x0=x0, p=p, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
            if lam is not None:
                args.update(lam_x0=lam[0], lam_g0=lam[1])
            t0 = time.perf_counter()
            res = solver(**args)
            total_dt += time.perf_counter() - t0
            st = solver.stats()
            status = st["return_status"]
            total_it += int(st.get("iter_count", 0))
            if v is None or status not in SUCCESS:
                return res, status, total_it, total_dt, p
            seen.add(regions)
            x0 = np.asarray(res["x"]).reshape(-1)
            new = v.regions(x0[6 * self.d.horizon:][:4])
            self.region_resolves += new != regions
            if new == regions or new in seen:
                return res, status, total_it, total_dt, p
            regions, lam = new, (np.asarray(res["lam_x"]).reshape(-1), np.asarray(res["lam_g"]).reshape(-1))
            solver = self.solver_warm

    def _solution(self, res, p, status, iters, dt):
        E, Ub, FN, cost = self._unpack(res["x"], p)
        FN = np.asarray(FN)
        return Solution(FN[:, :3], np.asarray(Ub), FN[:, 3:], np.asarray(E), float(cost), iters, dt, status)

    def _guess_fb(self, e0, accs):
        """Initial guess: kappa_fb (5.2) with truncation, rolled out on (5.10)."""
        d = self.d
        N = d.horizon
        e = np.asarray(e0, float).copy()
        E, Ub = [e.copy()], []
        for k in range(N):
            a = accs[k]
            F, _, _ = kappa_fb(e, d.gains, d.omega0, d.radius, d.M, self.U, chi_ddot=a)
            u_nom = rot3(e[5]).T @ (d.mass * np.array([a[0], a[1], 0.0]))
            Ub.append(F - u_nom)
            e = euler_step(e, F, d.omega0, d.radius, d.M, d.delta, a)
            E.append(e.copy())
        return self._pack(np.array(E), np.array(Ub))

    def _pack(self, E, Ub):
        parts = [np.asarray(E, float).reshape(-1), np.asarray(Ub, float).reshape(-1)]
        if self.has_abs:
            parts.append([abs(E[-1][4]) + 1e-3])
        return np.concatenate(parts)

    def _guess_zero(self, e0, accs):
        """Initial guess: u_bar = 0 (only the nominal input), rolled out on (5.10)."""
        d = self.d
        e = np.asarray(e0, float).copy()
        E, Ub = [e.copy()], []
        for k in range(d.horizon):
            a = accs[k]
            F = rot3(e[5]).T @ (d.mass * np.array([a[0], a[1], 0.0]))
            Ub.append(np.zeros(3))
            e = euler_step(e, F, d.omega0, d.radius, d.M, d.delta, a)
            E.append(e.copy())
        return self._pack(np.array(E), np.array(Ub))

    def phase1(self, e0, accs):
        """Smallest terminal-constraint excess sigma reachable from e0 (all other
        constraints of (5.12) kept): min over the two initial guesses (kappa_fb and
        u_bar = 0 rollouts) of IPOPT's local optimum. Returns (sigma, status, w)."""
        solver = self._phase1_solver()
        p = self._params(e0, accs)
        lb, ub = np.append(self.lbx, 0.0), np.append(self.ubx, np.inf)
        lbg = np.concatenate([self.lbg[:self.n_g_main], np.full(self.gT.numel(), -np.inf)])
        ubg = np.concatenate([self.ubg[:self.n_g_main], np.zeros(self.gT.numel())])
        best = (np.inf, "not solved", None)
        for guess in (self._guess_fb, self._guess_zero):
            x0 = guess(e0, accs)
            r = solver(x0=np.append(x0, 1.0), p=p, lbx=lb, ubx=ub, lbg=lbg, ubg=ubg)
            status = solver.stats()["return_status"]
            if status in SUCCESS and float(r["x"][-1]) < best[0]:
                best = (max(0.0, float(r["x"][-1])), status, np.asarray(r["x"]).reshape(-1)[:-1])
            if best[0] <= SIGMA_TOL:
                break
        return best

    def feasible_extent(self, e0, accs, iters=14):
        """Largest s in [0, 1] with (s e1, .., s e5, alpha) feasible by ``phase1`` (the
        segment from the reference to the start; bisection, accuracy 2^-iters)."""
        e0 = np.asarray(e0, float)

        def ok(s):
            e = np.concatenate([s * e0[:5], e0[5:]])
            return self.phase1(e, accs)[0] <= SIGMA_TOL

        if not ok(0.0):
            return 0.0
        lo, hi = 0.0, 1.0
        for _ in range(iters):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if ok(mid) else (lo, mid)
        return lo

    def start(self, e0, accs):
        """First solve. Raises InfeasibleStart if (5.12) has no solution at e0."""
        p = self._params(e0, accs)
        x0 = self._guess_fb(e0, accs)
        res, status, it, dt, p = self._solve(self.solver, x0, p)
        total_it, total_t = it, dt
        if status not in SUCCESS:
            sigma, st1, w1 = self.phase1(e0, accs)
            self.phase1_result = {"status": st1, "sigma": sigma if np.isfinite(sigma) else None,
                                  "form": self._scaled_form(), "nlp_status": status}
            if w1 is None:
                raise InfeasibleStart(f"the NMPC (5.12) has no solution at the start: IPOPT reports "
                                      f"{status!r}, and the phase-1 problem (terminal set relaxed) "
                                      f"could not be solved either")
            if sigma > SIGMA_TOL:
                raise InfeasibleStart(
                    f"the start is outside the feasible set of the NMPC (5.12) with horizon "
                    f"N = {self.d.horizon}: the terminal set cannot be reached in N steps (smallest "
                    f"terminal-constraint excess sigma = {sigma:.6g} in the scaled form "
                    f"{self._scaled_form()}, by IPOPT, a local method); IPOPT on (5.12): {status}")
            res, status, it, dt, p = self._solve(self.solver, w1, p)
            total_it, total_t = total_it + it, total_t + dt
            if status not in SUCCESS:
                raise DesignError(f"NMPC: IPOPT fails at the start ({status}) although the phase-1 "
                                  f"problem found a feasible point")
        sol = self._solution(res, p, status, total_it, total_t)
        self.prev, self.prev_raw, self.plan_age = sol, (np.asarray(res["x"]).reshape(-1),
                                                        np.asarray(res["lam_x"]).reshape(-1),
                                                        np.asarray(res["lam_g"]).reshape(-1)), 0
        return sol

    def _scaled_form(self):
        return "e'Pe/beta - 1 <= 0" if self.d.terminal_set["kind"] == "ellipsoid" else \
            "A (e1..e4) - b <= 0, |e5| - e5_max <= 0"

    def _shifted(self):
        x, lx, lg = self.prev_raw
        N = self.d.horizon
        E = x[:self.nw_e].reshape(N + 1, 6)
        Ub = x[self.nw_e:self.nw_e + self.nw_u].reshape(N, 3)
        E2 = np.vstack([E[1:], E[-1:]])
        Ub2 = np.vstack([Ub[1:], Ub[-1:]])
        x2 = np.concatenate([E2.reshape(-1), Ub2.reshape(-1), x[self.nw_e + self.nw_u:]])
        return x2, lx, lg

    def step(self, e0, accs):
        """A later solve; returns (Solution or None, F to apply, fallback kind or None)."""
        p = self._params(e0, accs)
        x0, lx, lg = self._shifted()
        x0 = x0.copy()
        x0[:6] = e0
        res, status, it, dt, p = self._solve(self.solver_warm, x0, p, (lx, lg))
        if status not in SUCCESS:                 # retry cold from the shifted guess
            res, status, it2, dt2, p = self._solve(self.solver, x0, p)
            it, dt = it + it2, dt + dt2
        if status in SUCCESS:
            sol = self._solution(res, p, status, it, dt)
            self.prev, self.plan_age = sol, 0
            self.prev_raw = (np.asarray(res["x"]).reshape(-1), np.asarray(res["lam_x"]).reshape(-1),
                             np.asarray(res["lam_g"]).reshape(-1))
            return sol, sol.F[0], None, it, dt
        self.fallback_steps += 1
        self.plan_age += 1
        if self.plan_age < self.d.horizon:
            F = self.prev.F[self.plan_age]
            kind = "shifted"
        else:
            d = self.d
            F, _, _ = kappa_fb(e0, d.gains, d.omega0, d.radius, d.M, self.U, chi_ddot=accs[0])
            kind = "kappa_fb"
        self.prev_raw = self._shifted()
        return None, F, kind, it, dt
