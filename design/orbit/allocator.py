"""Control allocation (Appendix A): the minimum-energy thruster forces realising a
demanded resultant F (body frame, including the stuck thrusters' F_fault).

* ``allocate_qp``: the QP (A.1) for any layout, solved with Clarabel and then
  polished to machine precision by exact linear algebra on its active set, with
  the KKT conditions checked (also when the free thrusters span fewer than 3
  dimensions: the multipliers' undetermined part is taken from Clarabel's).
* ``PairAllocator``: the explicit one-variable solution (A.5-A.9) for layouts of
  four opposing thruster pairs sharing a line of action (the KTH freeflyer). With
  p_i = F_i,1 - F_i,2 the pair's net force, F - F_fault = V p (A.5) has a one-
  dimensional solution set p = p0 + c n (p0 = V^+ (F - F_fault), n spans null V;
  A.7 parametrises the same line by c = F_3). The energy sum p_i^2 (only one thruster
  of a pair fires) is minimal at c = 0 because p0 is orthogonal to n, so c is
  clipped to the interval C of (A.8) given by F_i in [F_i-, F_i+] (A.4).
Both report an infeasible demand (``feasible`` False) instead of clipping.
"""

from dataclasses import dataclass

import clarabel
import numpy as np
from scipy import sparse

from design.errors import DesignError
from design.orbit.input_sets import fault_force

FEAS_TOL = 1e-9


@dataclass(frozen=True)
class Allocation:
    forces: np.ndarray      # all thrusters, stuck ones at their stuck force (N)
    feasible: bool


def _bounds(robot, faults):
    ub = robot.f_max.copy()
    for i in faults:
        ub[i] = 0.0
    return ub


def _multipliers(Df, r, hint):
    """READINGS A2. lam with Df Df' lam = r (the free forces Df' lam realise r): the minimum-norm solution plus
    the component of ``hint`` (the QP solver's multipliers) in null(Df'). Where the free columns
    span fewer than 3 dimensions lam is not unique, and only a suitable null-space component
    satisfies the sign conditions on the bounded thrusters; the solver's multipliers pick it."""
    if Df.shape[1] == 0:
        return hint.copy()
    U, sv, _ = np.linalg.svd(Df)
    rank = int(np.sum(sv > 1e-12 * max(1.0, sv[0])))
    lam, *_ = np.linalg.lstsq(Df @ Df.T, r, rcond=None)
    N = U[:, rank:]
    return lam + N @ (N.T @ (hint - lam))


def _kkt_polish(D, rhs, x, ub, tol, hint):
    """Exact solution on the active set guessed from x; None if KKT fails. ``hint``: the solver's
    equality multipliers (used only in the directions the active set leaves undetermined)."""
    lower, upper = x <= tol, x >= ub - tol
    free = ~(lower | upper)
    fixed = np.where(upper, ub, 0.0)
    Df = D[:, free]
    r = rhs - D[:, ~free] @ fixed[~free]
    lam = _multipliers(Df, r, hint)
    out = fixed.copy()
    out[free] = Df.T @ lam
    g = D.T @ lam
    ok = (np.abs(D @ out - rhs).max() <= tol and (out[free] >= -tol).all() and (out[free] <= ub[free] + tol).all()
          and (g[lower & ~upper] <= tol).all() and (g[upper & (ub > 0)] >= ub[upper & (ub > 0)] - tol).all())
    return np.clip(out, 0.0, ub) if ok else None


def allocate_qp(robot, faults, F):
    """min 1/2 |F_ij|^2 s.t. F = D F_ij + F_fault, 0 <= F_ij <= F_bound (A.1-A.2). The QP is solved
    for the demand scaled to unit size (Clarabel's tolerances are absolute: a tiny demand would
    otherwise be solved to a few per cent), then polished and scaled back."""
    n, D = robot.n, robot.D
    ub = _bounds(robot, faults)
    rhs = np.asarray(F, float) - fault_force(robot, faults)
    stuck = np.zeros(n)
    for i, f in faults.items():
        stuck[i] = f
    size = float(np.abs(rhs).max())
    if size == 0.0:
        return Allocation(stuck, True)                 # f = 0 is feasible and optimal
    s = min(size, max(1.0, float(ub.max())))           # scale of the demand (never scaled up)
    A = sparse.csc_matrix(np.vstack([D, -np.eye(n), np.eye(n)]))
    b = np.concatenate([rhs / s, np.zeros(n), ub / s])
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-12
    solver = clarabel.DefaultSolver(sparse.identity(n, format="csc"), np.zeros(n), A, b,
                                    [clarabel.ZeroConeT(3), clarabel.NonnegativeConeT(2 * n)], settings)
    sol = solver.solve()
    if sol.status in (clarabel.SolverStatus.PrimalInfeasible, clarabel.SolverStatus.AlmostPrimalInfeasible):
        return Allocation(stuck, False)
    # MaxIterations / InsufficientProgress happen for demands within roundoff of the boundary of
    # the realisable set (e.g. a component 2e-16 outside): the KKT check below is the certificate
    undecided = (clarabel.SolverStatus.MaxIterations, clarabel.SolverStatus.InsufficientProgress)
    if sol.status not in (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved, *undecided):
        raise DesignError(f"allocation QP (A.1): Clarabel status {sol.status}")
    scale = max(1.0, float(np.abs(rhs).max()), float(ub.max()))
    for tol in (1e-9, 1e-7, 1e-5):
        x = _kkt_polish(D, rhs, s * np.asarray(sol.x), ub, tol * scale, -s * np.asarray(sol.z[:3]))
        if x is not None:
            return Allocation(x + stuck, True)
    raise DesignError(f"allocation QP (A.1): the KKT conditions do not hold at Clarabel's solution ({sol.status})")


def opposing_pairs(robot):
    """Pairs (i, j), i < j, of thrusters on one line of action with opposite directions."""
    D, pairs, used = robot.D, [], set()
    for i in range(robot.n):
        for j in range(i + 1, robot.n):
            if i not in used and j not in used and np.abs(D[:, i] + D[:, j]).max() <= 1e-12:
                pairs.append((i, j))
                used |= {i, j}
    return pairs if len(used) == robot.n else None


@dataclass(frozen=True)
class PairAllocator:
    """Explicit allocator data (A.5-A.9); everything the C code needs."""
    pairs: tuple            # ((i1, i2), ...) thruster indices, first = positive direction
    V: np.ndarray           # 3 x 4, column of the first thruster of each pair (A.5)
    V_pinv: np.ndarray      # 4 x 3
    null: np.ndarray        # unit vector spanning null(V)
    lo: np.ndarray          # F_i- (A.4)
    hi: np.ndarray          # F_i+
    F_fault: np.ndarray
    stuck: np.ndarray       # all thrusters' stuck forces (0 for working ones)

    def allocate(self, F):
        p0 = self.V_pinv @ (np.asarray(F, float) - self.F_fault)
        n = self.null
        scale = max(1.0, float(np.abs(p0).max()))
        tol = FEAS_TOL * scale
        c_lo, c_hi = -np.inf, np.inf
        for i in range(4):
            if abs(n[i]) > 1e-12:
                a, b = sorted(((self.lo[i] - p0[i]) / n[i], (self.hi[i] - p0[i]) / n[i]))
                c_lo, c_hi = max(c_lo, a), min(c_hi, b)
            elif not self.lo[i] - tol <= p0[i] <= self.hi[i] + tol:
                return Allocation(self.stuck.copy(), False)
        if c_lo > c_hi + tol:
            return Allocation(self.stuck.copy(), False)
        c = min(max(0.0, c_lo), c_hi)                      # (A.9): unconstrained optimum c = 0
        p = np.clip(p0 + c * n, self.lo, self.hi)
        out = self.stuck.copy()
        for (i1, i2), pi in zip(self.pairs, p):
            out[i1] += max(pi, 0.0)
            out[i2] += max(-pi, 0.0)
        return Allocation(out, True)


def pair_allocator(robot, faults):
    """The explicit allocator, or None if the layout is not four opposing pairs."""
    pairs = opposing_pairs(robot)
    if pairs is None or len(pairs) != 4:
        return None
    D = robot.D
    V = D[:, [i for i, _ in pairs]]
    if np.linalg.matrix_rank(V) != 3:
        return None
    ub = _bounds(robot, faults)
    lo = np.array([-ub[j] for _, j in pairs])
    hi = np.array([ub[i] for i, _ in pairs])
    null = np.linalg.svd(V)[2][-1]
    k = int(np.flatnonzero(np.abs(null) > 1e-12)[0])
    null = null * np.sign(null[k])
    stuck = np.zeros(robot.n)
    for i, f in faults.items():
        stuck[i] = f
    return PairAllocator(tuple(pairs), V, np.linalg.pinv(V), null, lo, hi, fault_force(robot, faults), stuck)
