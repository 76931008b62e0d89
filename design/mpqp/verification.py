"""Independent verification of an mpQP partition against direct QP solves (Req. 3).

The reference QP is built here from the MPQPProblem in the *sparse* (non-condensed) form, states
and inputs as variables with the dynamics as equalities, and solved by Clarabel with tight
tolerances (then polished and certified, see ReferenceQP.solve); it shares no code with the
condensation or the KKT algebra of the solver.
"""
from __future__ import annotations

import clarabel
import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog, nnls

from design.mpqp.explorer import locate
from design.geometry.polyhedra import bounding_box, chebyshev_ball, minimal_polytope, normalize_rows

LAW_TOL = 1e-7
COST_TOL = 1e-7


class ReferenceQP:
    """Sparse MPC QP over z = (x_0..x_N, u_0..u_{N-1}) with x_0 fixed by an equality."""

    def __init__(self, problem, tol=1e-12):
        n, m, N = problem.n, problem.m, problem.N
        self.n, self.m, self.N = n, m, N
        nx, nz = (N + 1) * n, (N + 1) * n + N * m
        P = sp.block_diag([sp.kron(sp.eye(N), problem.Q), problem.P,
                           sp.kron(sp.eye(N), problem.R)], format="csc") * 2.0
        Aeq = sp.lil_matrix((nx, nz))
        Aeq[:n, :n] = np.eye(n)
        for k in range(N):
            r = (k + 1) * n
            Aeq[r:r + n, k * n:(k + 1) * n] = -problem.A
            Aeq[r:r + n, r:r + n] = np.eye(n)
            Aeq[r:r + n, nx + k * m:nx + (k + 1) * m] = -problem.B
        Hx, hx = problem.state_constraints
        Hu, hu = problem.input_constraints
        Ht, ht = problem.terminal_set
        Ain = sp.block_diag([sp.kron(sp.eye(N), Hx), Ht, sp.kron(sp.eye(N), Hu)], format="csc")
        self.b_in = np.concatenate([np.tile(hx, N), ht, np.tile(hu, N)])
        self.A = sp.vstack([Aeq, Ain], format="csc")
        self.A_dense, self.P = self.A.toarray(), P.toarray()
        self.n_eq = nx
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False
        settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = tol
        settings.max_iter = 400
        cones = [clarabel.ZeroConeT(nx), clarabel.NonnegativeConeT(len(self.b_in))]
        self.solver = clarabel.DefaultSolver(sp.triu(P, format="csc"), np.zeros(nz), self.A,
                                             self._rhs(np.zeros(n)), cones, settings)

    def _rhs(self, x):
        beq = np.zeros(self.n_eq)
        beq[:self.n] = x
        return np.concatenate([beq, self.b_in])

    def solve(self, x, polish=False):
        """(u_0, cost) at x, or None when the QP is infeasible.

        With `polish`, the interior-point solution is polished on its active set and replaced only
        when the polished point is certified optimal (feasible, and a nonnegative multiplier
        vector found by NNLS satisfies stationarity to 1e-10), i.e. exact. Where LICQ fails the
        IPM alone stalls at about 1e-6; verification polishes every sample whose IPM answer is
        not within the tolerances.
        """
        rhs = self._rhs(x)
        self.solver.update(b=rhs)
        res = self.solver.solve()
        if str(res.status) not in ("Solved", "AlmostSolved"):
            return None
        z = np.array(res.x)
        if polish:
            z = self._polish(z, rhs)
        u0 = z[(self.N + 1) * self.n:(self.N + 1) * self.n + self.m]
        return u0, float(0.5 * z @ (self.P @ z))

    def _polish(self, z, rhs, max_iter=50):
        """Primal active-set refinement of the IPM point z: start from its rows with slack
        < 1e-7, add the most violated row / drop the most negative multiplier, and return the
        first iterate certified optimal (feasible; NNLS finds multipliers >= 0 with stationarity
        residual <= 1e-10). Returns z itself if no certified point is reached."""
        A, P, ne = self.A_dense, self.P, self.n_eq
        scale = max(1.0, np.abs(rhs).max())
        act = set(np.flatnonzero(rhs[ne:] - A[ne:] @ z < 1e-7).tolist())
        for _ in range(max_iter):
            rows = np.concatenate([np.arange(ne), ne + np.array(sorted(act), dtype=int)])
            Aa = A[rows]
            K = np.block([[P, Aa.T], [Aa, np.zeros((len(rows), len(rows)))]])
            sol = np.linalg.lstsq(K, np.concatenate([np.zeros(len(z)), rhs[rows]]), rcond=None)[0]
            zp, lam = sol[:len(z)], sol[len(z) + ne:]
            viol = A[ne:] @ zp - rhs[ne:]
            if viol.max() > 1e-10 * scale:
                act.add(int(np.argmax(viol)))
                continue
            M = np.hstack([Aa[ne:].T, A[:ne].T, -A[:ne].T])
            if nnls(M, -P @ zp)[1] <= 1e-10 * max(1.0, np.abs(P @ zp).max()):
                return zp
            if not act or lam.min() >= 0:
                return z
            act.discard(sorted(act)[int(np.argmin(lam))])
        return z


def feasible_margin(problem, qp, x):
    """max s with G U + s <= w + E x (LP): > 0 strictly feasible, < 0 infeasible."""
    nU = qp.G.shape[1]
    if np.any(qp.par_A @ x > qp.par_b):
        return float(np.min(qp.par_b - qp.par_A @ x))
    c = np.zeros(nU + 1)
    c[-1] = -1.0
    A_ub = np.hstack([qp.G, np.ones((qp.G.shape[0], 1))])
    res = linprog(c, A_ub=A_ub, b_ub=qp.w + qp.E @ x, bounds=[(None, None)] * nU + [(None, 1.0)],
                  method="highs")
    return float(res.x[-1]) if res.status == 0 else -np.inf


def sample_points(problem, partition, samples, seed):
    """Uniform points in the state-constraint box plus points within 1e-6 of region facets."""
    rng = np.random.default_rng(seed)
    lo, hi = state_box(problem)
    n_box = samples - samples // 4
    pts = [rng.uniform(lo, hi, size=(n_box, problem.n))]
    regions = partition.regions
    near = []
    for _ in range(samples - n_box):
        reg = regions[rng.integers(len(regions))]
        k = rng.integers(len(reg.b))
        x = _point_on_facet(reg, k, rng, (lo - 1.0, hi + 1.0))
        near.append(x + rng.choice([-1.0, 1.0]) * 1e-6 * (hi - lo).max() * reg.A[k])
    pts.append(np.array(near).reshape(-1, problem.n))
    return np.vstack(pts)


def state_box(problem):
    """Bounding box (lo, hi) of the state constraints."""
    A, b, _, _ = normalize_rows(*problem.state_constraints)
    return bounding_box(A, b)


def _point_on_facet(reg, k, rng, box):
    """A random convex combination of the vertices of facet k of a region."""
    poly = minimal_polytope(reg.A, reg.b, radius_tol=-1.0, box=box)
    if poly is None:
        return chebyshev_ball(reg.A, reg.b)[0]
    verts = poly.vertices[[v for v, rows in enumerate(poly.vertex_rows) if k in rows]]
    if len(verts) == 0:
        return poly.center
    w = rng.dirichlet(np.ones(len(verts)))
    return w @ verts


def verify_partition(problem, partition, samples=10000, seed=0, raise_on_failure=False,
                     max_pairs=20000, c_evaluate=None):
    """Compare the explicit law and cost with direct QP solves at `samples` states (Req. 3).

    Checks: |u_0 - u_0*| <= 1e-7 and |V - V*| <= 1e-7 (1 + |V*|) at feasible samples; every
    feasible sample lies in a region (holes); no infeasible sample lies in the interior of a region;
    no sample lies in the interior of two regions; no pair of regions with overlapping bounding boxes
    has an intersection with a ball of radius > 1e-7 (one LP per pair, at most `max_pairs`);
    the origin, when in the interior of the feasible set, lies in the unconstrained region.
    With ``c_evaluate`` (design/empc/c_check.py: the compiled generated C) the C law is compared
    too (issue 14 item 4): |u_0^C - u_0*| <= 1e-7 at feasible samples, no feasible sample outside
    in C, no infeasible sample (by more than 1e-7 scale) inside in C.
    """
    ref = ReferenceQP(problem)
    pts = sample_points(problem, partition, samples, seed)
    scale = float(np.max(np.abs(pts)))
    out = {"samples": len(pts), "feasible": 0, "infeasible": 0, "holes": 0,
           "infeasible_in_region": 0, "interior_overlaps": 0, "law_err_max": 0.0,
           "cost_rel_err_max": 0.0, "law_failures": 0, "cost_failures": 0}
    c_res = c_results(c_evaluate, pts, problem, out)
    for k, x in enumerate(pts):
        _check_sample(problem, partition, ref, x, scale, out,
                      None if c_res is None else (c_res[0][k], c_res[1][k]))
    out["max_law_error"] = out["law_err_max"]
    lo, hi = state_box(problem)
    out.update(_pairwise_overlap(partition, max_pairs, (lo - 1.0, hi + 1.0)))
    out["origin_unconstrained"] = _origin_check(partition, ref)
    out["ok"] = bool(out["holes"] == 0 and out["infeasible_in_region"] == 0
                     and out["interior_overlaps"] == 0 and out["law_failures"] == 0
                     and out["cost_failures"] == 0 and out["overlapping_pairs"] == 0
                     and out["origin_unconstrained"] is not False
                     and out.get("c_law_failures", 0) == 0 and out.get("c_outside_when_feasible", 0) == 0
                     and out.get("c_inside_when_infeasible", 0) == 0)
    if raise_on_failure and not out["ok"]:
        raise AssertionError(f"mpQP partition failed verification: {out}")
    return out


def _check_sample(problem, partition, ref, x, scale, out, c=None):
    margins = partition.margins(x)
    out["interior_overlaps"] += int(np.sum(margins < -1e-9 * scale) > 1)
    sol = ref.solve(x)
    if sol is None:
        out["infeasible"] += 1
        if margins.min() < -1e-7 * scale and feasible_margin(problem, partition.qp, x) < 0:
            out["infeasible_in_region"] += 1
        if c is not None and c[0] == 0 and feasible_margin(problem, partition.qp, x) < -1e-7 * scale:
            out["c_inside_when_infeasible"] += 1
        return
    out["feasible"] += 1
    if c is not None:
        check_c_sample(x, sol, c, out, lambda: ref.solve(x, polish=True))
    i = locate(partition, x, tol=1e-7 * scale)
    if i < 0:
        out["holes"] += int(feasible_margin(problem, partition.qp, x) > 1e-9)
        return
    reg = partition.regions[i]
    law_err, cost_err = _errors(reg, x, sol)
    if law_err > 0.1 * LAW_TOL or cost_err > 0.1 * COST_TOL:
        law_err, cost_err = _errors(reg, x, ref.solve(x, polish=True))
    out["law_err_max"] = max(out["law_err_max"], law_err)
    out["cost_rel_err_max"] = max(out["cost_rel_err_max"], cost_err)
    out["law_failures"] += int(law_err > LAW_TOL)
    out["cost_failures"] += int(cost_err > COST_TOL)


def c_results(c_evaluate, pts, problem, out):
    """The compiled C's (status, u0) at ``pts`` (None without a C evaluator), and its counters in
    ``out`` (shared by the partition and the law-table verifiers)."""
    if c_evaluate is None:
        return None
    out.update({"max_law_error_c": 0.0, "c_law_failures": 0, "c_outside_when_feasible": 0,
                "c_inside_when_infeasible": 0})
    return c_evaluate(pts, problem.m)


def check_c_sample(x, sol, c, out, polished):
    """The compiled C's law at a feasible sample vs the direct QP (polished if it looks off)."""
    status, u = c
    if status != 0:
        out["c_outside_when_feasible"] += 1
        return
    err = float(np.max(np.abs(u - sol[0])))
    if err > 0.1 * LAW_TOL:
        err = float(np.max(np.abs(u - polished()[0])))
    out["max_law_error_c"] = max(out["max_law_error_c"], err)
    out["c_law_failures"] += int(err > LAW_TOL)


def _errors(reg, x, sol):
    u_ref, v_ref = sol
    return (float(np.max(np.abs(reg.u0(x) - u_ref))),
            abs(reg.value(x) - v_ref) / max(1.0, abs(v_ref)))


def _pairwise_overlap(partition, max_pairs, outer):
    """Chebyshev radius of pairwise intersections for regions with overlapping bounding boxes
    (`outer` is a box containing every region)."""
    boxes = [_vertex_box(r, outer) for r in partition.regions]
    lo = np.array([bx[0] for bx in boxes])
    hi = np.array([bx[1] for bx in boxes])
    checked = overlapping = 0
    worst = -np.inf
    for i in range(len(boxes)):
        cand = np.flatnonzero(np.all(lo[i + 1:] < hi[i] - 1e-7, axis=1)
                              & np.all(hi[i + 1:] > lo[i] + 1e-7, axis=1)) + i + 1
        for j in cand[:max(0, max_pairs - checked)]:
            ri, rj = partition.regions[i], partition.regions[j]
            box = (np.maximum(lo[i], lo[j]) - 1e-6, np.minimum(hi[i], hi[j]) + 1e-6)
            both = minimal_polytope(np.vstack([ri.A, rj.A]), np.concatenate([ri.b, rj.b]),
                                    radius_tol=-1.0, box=box)
            rad = -np.inf if both is None else both.radius
            checked += 1
            worst = max(worst, rad)
            overlapping += int(rad > 1e-7)
    return {"pairs_checked": checked, "overlapping_pairs": overlapping,
            "max_pair_intersection_radius": float(worst)}


def _vertex_box(region, outer):
    poly = minimal_polytope(region.A, region.b, radius_tol=-1.0, box=outer)
    if poly is None:      # too thin for Qhull (n >= 3): bounding box by LP
        return bounding_box(region.A, region.b)
    return poly.vertices.min(axis=0), poly.vertices.max(axis=0)


def _origin_check(partition, ref):
    """True/False: origin lies in the region with empty active set; None if 0 is not interior."""
    n = partition.problem.n
    x0 = np.zeros(n)
    if ref.solve(x0) is None or feasible_margin(partition.problem, partition.qp, x0) <= 1e-9:
        return None
    i = locate(partition, x0)
    return bool(i >= 0 and partition.regions[i].active_set == ())
