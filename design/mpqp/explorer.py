"""Explicit MPC by multi-parametric QP (Sec. 2.4, eq. (2.18)-(2.22); used for eq. (5.40)-(5.42)).

Problem (fixed project convention). Parameter x = x_0. Minimise
    sum_{k<N} (x_k' Q x_k + u_k' R u_k) + x_N' P x_N
subject to x_{k+1} = A x_k + B u_k, H_x x_k <= h_x (k = 0..N-1), H_u u_k <= h_u (k = 0..N-1) and
H_t x_N <= h_t. On each critical region {x : A_r x <= b_r}: u_0 = F x + g, V(x) = x'Hx + f'x + c.

Algorithm: geometric exploration with exact KKT regions, lexicographic tie-breaking, and a facet
covering test (Bemporad et al. 2002 [59], Fig. 2.2; Tondel, Johansen & Bemporad 2003; Spjotvold
et al. 2006 for the facet-to-facet issue).

1. Start at the x-part of the Chebyshev centre of the joint polytope {(x, U) : G U <= w + E x},
   which lies in the interior of the feasible set.
2. At a point, the condensed QP is solved by Clarabel (interior point, data updated in place). Its
   solution only *identifies* the optimal active set: the law, cost and region come from the exact
   KKT algebra of that set (design.mpqp.kkt), never from the solver's tolerance. When the
   identified set is degenerate (LICQ fails, weakly active rows, a point within tolerance of a
   boundary) subsets are searched, weakest multipliers first, for a linearly independent basis
   whose region is full-dimensional and contains the point.
3. Across each facet of a region the neighbour is first guessed combinatorially (drop the rows
   whose multiplier vanishes on the facet, add the rows whose slack vanishes there; if an added
   row depends linearly on the basis, the dual ratio test picks the row that leaves). The guess
   needs no QP and is accepted when its region contains the facet point and lies across the
   facet (for a piece left uncovered by a neighbour j, j's neighbours across the cutting facet are
   guessed too). Otherwise, when the facet's hyperplane supports the feasible set (one LP per
   direction, design.mpqp.kkt.SupportLP, cached), the facet is on the boundary; otherwise the QP at a point stepped a small distance across decides (step <= 1% of the
   facet size; infeasible there means the facet is on the boundary of the feasible set, which for
   a convex set holds for the whole facet). If the region found there does not reach back to the
   facet point (a sliver thinner than the step lies in between, as at near-degenerate vertices of
   the output-admissible terminal set), the segment back to the facet is walked through guessed
   neighbours. Facets of parameter-only rows are on the boundary by construction.
4. Covering: the neighbour must contain the whole facet; where it does not (no facet-to-facet
   property), the uncovered pieces of the facet are explored in turn. With every facet either on
   the boundary or covered, the union of the regions is the feasible set (no holes).
5. Regions are keyed by their (lexicographically chosen) basis, so each is produced once, and bases
   chosen by the lexicographic rule have disjoint interiors. Lower-dimensional regions (Chebyshev
   radius <= 1e-10 x the half-width of the parameter box) are dropped.

Why this method: it visits only the regions that exist (a combinatorial enumeration of active sets
is hopeless at N = 150, with hundreds of constraints), most neighbours cost only linear algebra
(one Cholesky factorisation of M_SS, the slack rows of all QP rows in one product) plus one exact
polygon clip (n = 2: clipped from a padded outer polygon of the feasible set, facet pieces as
exact sub-segments, design/mpqp/facets.py) or one small LP and a Qhull call (n >= 3), and every
accepted region is certified by its own KKT conditions. QPs are solved only where the combinatorial guesses
(with the ratio-test swaps) fail and the facet is not on the boundary (by the support LP): on
Appendix B's one-axis problem once per partition, at the start (it was 2-7 % of the regions before
issue 11, mostly boundary facets and pieces of non facet-to-facet neighbours); Clarabel's direct
API is used because an interior-point solution is unbiased among near-active rows (a warm-started
active-set QP would return the active set it started from, which is exactly what has to be found)
and its data can be updated in place.

Statistics (`Partition.stats`): regions, elapsed_s, qp_solves, region_builds (bases tried),
guess_hits, boundary_facets, cover_pieces (non facet-to-facet pieces explored), walk_steps,
subset_searches (degenerate points), and unresolved_facets / points_without_region, which should be
0 (otherwise run verify_partition). Many small dense operations: run with OPENBLAS_NUM_THREADS=1.
"""
from __future__ import annotations

import time
from collections import Counter, OrderedDict, deque

import numpy as np

from design.geometry.polyhedra import (bounding_box, chebyshev_ball, minimal_polytope,
                                       normalize_rows)
from design.mpqp.facets import ExploredRegion, facet_labels, facet_piece, near_polygon, outer_polygon
from design.mpqp.kkt import (PointQP, SupportLP, basis_factor, basis_law, condense, factor_solve,
                             prediction_matrices, region_rows, value_function)
# the problem and partition types live in design/mpqp/partition.py; re-exported for the callers
from design.mpqp.partition import (CriticalRegion, MPQPProblem, Partition, feasible_set,  # noqa: F401
                                   locate)

INFEASIBLE = -2
MAX_COVER_DEPTH = 30
MAX_BASIS_TRIES = 400
LAW_CACHE = 256
NEAR = 1.5          # a neighbour's polygon is clipped first from the square of half-side NEAR x the region's extent


class _Explorer:
    """State of one geometric exploration (see module docstring, steps 1-5)."""

    def __init__(self, qp, progress):
        self.qp = qp
        self.point_qp = PointQP(qp)
        par_A, par_b, _, empty = normalize_rows(qp.par_A, qp.par_b)
        if empty or par_A.shape[0] == 0:
            raise ValueError("the parameter set (state constraints on x_0) is empty or missing")
        self.lo, self.hi = bounding_box(par_A, par_b)
        pad = 1e-3 * (self.hi - self.lo) + 1e-9
        self.box = (self.lo - pad, self.hi + pad)
        self.scale = float(np.max(self.hi - self.lo)) / 2.0
        self.tol = 1e-10 * self.scale
        self.regions, self.by_basis, self.done = [], {}, set()
        self.dependent = set()             # bases whose rows G_S are linearly dependent
        self.laws = OrderedDict()          # LRU cache of basis_law (a basis is often asked twice)
        self.support = SupportLP(qp)
        self.outer = outer_polygon(self.support, self.box, self.scale) if qp.n_params == 2 else None
        self.queue = deque()
        self.stats = Counter()
        self.progress, self.t0, self.t_last = progress, time.perf_counter(), 0.0

    def run(self):
        start = self.start_point()
        if self.region_at_point(start) < 0:
            raise RuntimeError("no critical region found at the start point")
        while self.queue:
            task = self.queue.popleft()
            if task[2] is None and task[:2] in self.done:
                continue
            self.process(*task)
            self.report()
        self.report(force=True)
        return self.regions

    def report(self, force=False):
        now = time.perf_counter() - self.t0
        if self.progress is not None and (force or now - self.t_last >= 0.25):
            self.t_last = now
            self.progress(len(self.regions), len(self.queue), now)

    def start_point(self):
        """x-part of the Chebyshev centre of {(x, U) : G U - E x <= w, par_A x <= par_b}."""
        qp = self.qp
        A = np.vstack([np.hstack([-qp.E, qp.G]),
                       np.hstack([qp.par_A, np.zeros((len(qp.par_b), qp.G.shape[1]))])])
        A, b, _, _ = normalize_rows(A, np.concatenate([qp.w, qp.par_b]))
        center, radius = chebyshev_ball(A, b)
        if center is None or radius <= 0:
            raise ValueError("the mpQP has an empty or lower-dimensional feasible set")
        return center[:qp.n_params]

    # --- regions of bases -------------------------------------------------------------------
    def law(self, S):
        """basis_law(qp, S), cached (least recently used; the factors are |S| x |S|)."""
        if S in self.laws:
            self.laws.move_to_end(S)
            return self.laws[S]
        law = self.laws[S] = basis_law(self.qp, S)
        if law is None:
            self.dependent.add(S)
        if len(self.laws) > LAW_CACHE:
            self.laws.popitem(last=False)
        return law

    def independent(self, S):
        """G_S has linearly independent rows (known without a factorisation when S has a region)."""
        if S in self.dependent:
            return False
        return self.by_basis.get(S, -1) >= 0 or self.law(S) is not None

    def region_of(self, S, near=None):
        """Index of the region of basis S (building it on first use), or -1 if it has none.
        `near` = (c, h): the region is expected near c (n = 2: facets.near_polygon first)."""
        if S in self.by_basis:
            return self.by_basis[S]
        self.stats["region_builds"] += 1
        idx = -1
        law = self.law(S)
        rows = None if law is None else region_rows(self.qp, law)
        if rows is not None:
            A, b, kind, index = rows
            if self.outer is None:
                keep = self.prefilter(A, b, kind)
                A, b, kind, index = A[keep], b[keep], kind[keep], index[keep]
            poly = None
            if near is not None and self.outer is not None:
                poly = near_polygon(A, b, near, self.tol, self.box)
                self.stats["near_misses"] += poly is None
            if poly is None:
                poly = minimal_polytope(A, b, radius_tol=self.tol, box=self.box, exact_ball=False,
                                        normalized=True, start=self.outer)
            if poly is not None:
                idx = self.add(law.without_factor(), poly, facet_labels(A, b, kind, index, poly))
        self.by_basis[S] = idx
        return idx

    def prefilter(self, A, b, kind):
        """Rows (unit norm) that can bind inside the parameter bounding box (all parameter rows
        included; n != 2: in 2-D the polygon clipping from `outer` drops the others itself)."""
        centre, half = (self.lo + self.hi) / 2, (self.hi - self.lo) / 2
        reach = A @ centre + np.abs(A) @ half
        return np.flatnonzero((reach >= b - 1e-12) | (kind == 0))

    def add(self, law, poly, labels):
        idx = len(self.regions)
        self.regions.append(ExploredRegion(law, poly, labels))
        self.queue.extend((idx, k, None, 0) for k, lab in enumerate(labels)
                          if all(kind != 0 for kind, _ in lab))
        return idx

    def holds(self, idx, x, tol):
        return self.regions[idx].holds(x.tolist(), tol)

    # --- regions at points ------------------------------------------------------------------
    def region_at_point(self, x):
        """Region containing x, found from the QP at x; INFEASIBLE, or -1 when none is found.

        Candidate active sets, in order: rows whose IPM multiplier exceeds their slack (the
        complementarity split z_i > s_i), rows with slack <= 1e-9 x scale, rows with slack <=
        1e-7 x scale or z_i > s_i; then subsets of the last, removing weakest multipliers first.
        """
        qp = self.qp
        if np.any(qp.par_A @ x > qp.par_b + 1e-12):
            return INFEASIBLE
        sol = self.point_qp.solve(x)
        if sol is None:
            return INFEASIBLE
        U, z = sol
        slack = qp.w + qp.E @ x - qp.G @ U
        by_ratio = z > np.maximum(slack, 0.0)
        loose = np.flatnonzero((slack <= 1e-7 * self.scale) | by_ratio)
        tight = np.flatnonzero(slack <= 1e-9 * self.scale)
        order = tuple(int(i) for i in loose[np.argsort(z[loose])])
        first = [tuple(int(i) for i in s) for s in (np.flatnonzero(by_ratio), tight, loose)]
        frontier, seen, tries = deque(first), set(), 0
        while frontier and tries < MAX_BASIS_TRIES:
            S = frontier.popleft()
            if S in seen:
                continue
            seen.add(S)
            tries += 1
            if self.consistent_at(S, x):
                idx = self.region_of(S)
                if idx >= 0 and self.holds(idx, x, 2 * self.tol):
                    self.stats["subset_searches"] += tries > len(first)
                    return idx
            frontier.extend(tuple(j for j in S if j != i) for i in order if i in S)
        self.stats["points_without_region"] += 1
        return -1

    def consistent_at(self, S, x):
        """Cheap test that basis S is KKT-feasible at x (multipliers and slacks >= -tol)."""
        law = self.law(S)
        if law is None:
            return False
        mu = law.Lmu @ x + law.lmu
        if mu.size and mu.min() < -1e-8 * max(1.0, np.abs(mu).max()):
            return False
        U = law.FU @ x + law.gU
        slack = self.qp.w + self.qp.E @ x - self.qp.G @ U
        return slack.min() >= -1e-8 * max(1.0, self.scale)

    # --- facets -----------------------------------------------------------------------------
    def process(self, ri, k, extra, depth, hint=None):
        """Explore across facet k of region ri (restricted to the piece cut out by `extra`;
        `hint` = (j, r): the piece lies beyond facet r of region j, whose neighbours across r are
        guessed too)."""
        verts = self.facet_vertices(ri, k, extra)
        if verts is None:
            return
        j = self.neighbour(ri, k, verts, hint)
        if j >= 0:
            self.cover(ri, k, extra, depth, verts, j)

    def neighbour(self, ri, k, verts, hint=None):
        """Region across facet k of ri at its facet point c (the centroid of the facet vertices
        `verts`; stepping along the outer normal a when no guess is accepted), or -1 (boundary of
        the feasible set, or unresolved)."""
        c = verts.sum(axis=0) / len(verts)
        a, b_k = self.regions[ri].poly.A[k], self.regions[ri].poly.b[k]
        guessed, tried = [-1], set()
        cl = c.tolist()
        near = (cl, NEAR * self.regions[ri].extent)
        for stage in self.candidate_stages(ri, k, c, hint):
            for g in stage():
                if g in tried:
                    continue
                tried.add(g)
                j = self.region_of(g, near)
                guessed.append(j)
                if j >= 0 and self.regions[j].holds(cl, 2 * self.tol) \
                        and a @ self.regions[j].poly.center > b_k:
                    self.stats["guess_hits"] += 1
                    return j
        if self.support.max(a) <= b_k + 10 * self.tol:
            self.stats["boundary_facets"] += 1     # the hyperplane supports the feasible set
            return -1
        no_candidate = max(guessed) < 0     # then one infeasible step decides "boundary"
        infeasible = 0
        size = float(np.max(np.ptp(verts, axis=0))) if len(verts) > 1 else self.scale
        step = max(min(1e-6 * self.scale, 1e-2 * size), 1e-11 * self.scale)
        steps = (step, 1e-2 * step)
        for eps in steps:
            x = c + eps * a
            j = self.region_at_point(x)
            infeasible += j == INFEASIBLE
            if j >= 0 and j != ri:
                j = self.walk_back(j, x, c)
                if j >= 0 and j != ri:
                    return j
            if infeasible and no_candidate:
                break
        if infeasible and (infeasible == len(steps) or no_candidate):
            self.stats["boundary_facets"] += 1
        else:
            self.stats["unresolved_facets"] += 1
        return -1

    def walk_back(self, j, x, c, max_steps=50):
        """From region j containing x, walk along the segment x -> c through neighbours guessed
        combinatorially until a region containing c is reached (regions thinner than the step,
        e.g. slivers at near-degenerate vertices of the terminal set, are found this way)."""
        d = c - x
        for _ in range(max_steps):
            if self.holds(j, c, 2 * self.tol):
                return j
            poly = self.regions[j].poly
            rate = poly.A @ d
            t = np.where(rate > 0, (poly.b - poly.A @ x) / np.where(rate > 0, rate, 1.0), np.inf)
            r = int(np.argmin(t))
            if self.regions[j].on_boundary(r):
                return -1
            x = x + t[r] * d
            nxt = [g for g in map(self.region_of, self.guesses(j, r, x))
                   if g >= 0 and self.holds(g, x, 2 * self.tol)]
            if not nxt:
                return -1
            j = nxt[0]
            self.stats["walk_steps"] += 1
        return -1

    def candidate_stages(self, ri, k, c, hint):
        """Neighbour bases in stages, tried lazily: the combinatorial guess (`guesses`); for a
        single added row whose basis is independent, the swaps of the dual ratio test (a row
        whose multiplier reaches 0 together with the slack leaves); across the cutting facet of
        the neighbour that left this piece uncovered."""
        yield lambda: self.guesses(ri, k, c)
        reg = self.regions[ri]
        add = [i for kind, i in reg.labels[k] if kind == 2]
        if len(add) == 1 and len(reg.labels[k]) == 1:
            yield lambda: self.pivots(reg.law, add[0], c)
        if hint is not None and not self.regions[hint[0]].on_boundary(hint[1]):
            yield lambda: self.guesses(*hint, c)

    def guesses(self, ri, k, c):
        """Combinatorial neighbour bases across facet k, most likely first.

        Drop the rows whose multiplier vanishes on the facet and add the rows whose slack
        vanishes there. If an added row j depends linearly on the basis (G_j = sum alpha_i G_i,
        LICQ would fail), one row must leave instead: the dual ratio test at the facet point c,
        argmin over alpha_i > 0 of mu_i(c) / alpha_i, picks it (ties give several candidates).
        """
        reg = self.regions[ri]
        drop = {i for kind, i in reg.labels[k] if kind == 1}
        add = {i for kind, i in reg.labels[k] if kind == 2}
        base = tuple(sorted((set(reg.law.S) - drop) | add))
        if len(add) != 1 or drop or self.independent(base):
            return [base]
        return [base] + self.pivots(reg.law, add.pop(), c)

    def pivots(self, law, j, c):
        """Bases S + j - i for the rows i of the dual ratio test (see `guesses`)."""
        s = np.array(law.S, dtype=int)
        if not s.size:
            return []
        cached = self.laws.get(law.S)          # the factor alone when the law left the cache
        fac = cached.factor if cached is not None else basis_factor(self.qp, law.S)
        alpha = factor_solve(fac, self.qp.M[s, j])    # M_SS alpha = M_Sj (S independent)
        mu = law.Lmu @ c + law.lmu
        pos = alpha > 1e-9 * np.abs(alpha).max()
        if not pos.any():
            return []
        ratio = np.where(pos, np.maximum(mu, 0.0) / np.where(pos, alpha, 1.0), np.inf)
        best = np.flatnonzero(ratio <= ratio.min() * (1 + 1e-6) + 1e-12)
        return [tuple(sorted(set(law.S) - {int(s[i])} | {j})) for i in best]

    def facet_vertices(self, ri, k, extra):
        """Vertices of facet k of region ri, intersected with the halfspaces `extra`."""
        reg = self.regions[ri]
        verts = reg.poly.vertices[reg.facet_verts[k]]
        return verts if extra is None else facet_piece(reg.poly, k, verts, extra, self.tol)

    def cover(self, ri, k, extra, depth, verts, j):
        """Queue the pieces of the facet that neighbour j does not contain (step 4)."""
        nreg, pts = self.regions[j], verts.tolist()
        bad = [r for r in range(len(nreg.rows)) if nreg.excess(r, pts) > 2 * self.tol]
        if not bad:
            if extra is None:
                self.mark_reverse(ri, k, j)
            return
        if depth >= MAX_COVER_DEPTH:
            self.stats["cover_depth_exceeded"] += 1
            return
        self.stats["cover_pieces"] += len(bad)
        nb = nreg.poly
        for r in bad:
            self.queue.append((ri, k, (extra or ()) + ((-nb.A[r], -nb.b[r]),), depth + 1, (j, r)))

    def mark_reverse(self, ri, k, j):
        """Facet k of ri lies in j; if j's facet on the same hyperplane lies in ri, it is done."""
        reg, nb = self.regions[ri], self.regions[j]
        a_k, b_k = reg.rows[k]
        for kk, (a, b) in enumerate(nb.rows):
            if abs(b + b_k) < 1e-9 * max(1.0, abs(b_k)) \
                    and max(abs(x + y) for x, y in zip(a, a_k)) < 1e-9 and not nb.on_boundary(kk) \
                    and all(reg.holds(v, 2 * self.tol) for v in nb.facet_points(kk)):
                self.done.add((j, kk))


def solve_mpqp(problem, progress=None):
    """Full critical-region partition of the feasible parameter set of `problem` (MPQPProblem).

    `progress(regions_found, queue_length, elapsed_s)` is called at most 4 times per second.
    """
    t0 = time.perf_counter()
    qp = condense(problem)
    explorer = _Explorer(qp, progress)
    found = explorer.run()
    order = sorted(range(len(found)), key=lambda i: _sort_key(qp, found[i]))
    regions = tuple(_critical_region(qp, found[i]) for i in order)
    stats = dict(explorer.stats)
    stats.update(regions=len(regions), elapsed_s=time.perf_counter() - t0,
                 qp_solves=explorer.point_qp.solves,
                 support_lps=explorer.support.solves, qp_rows=int(qp.G.shape[0]),
                 parameter_rows=int(len(qp.par_b)))
    return Partition(problem, qp, regions, stats, _terminal_maps(problem, [found[i].law for i in order]))


def _sort_key(qp, reg):
    active = tuple(sorted(int(qp.rows[i]) for i in reg.law.S))
    return len(active), active


def _terminal_maps(problem, laws):
    """(Phi, phi), x_N = Phi[i] x + phi[i] on region i (eq. (2.19): x_N = S_x,N x + S_u,N U)."""
    n, N = problem.n, problem.N
    Sx, Su = prediction_matrices(problem.A, problem.B, N)
    SxN, SuN = Sx[N * n:], Su[N * n:]
    Phi, phi = np.empty((len(laws), n, n)), np.empty((len(laws), n))
    for k, law in enumerate(laws):
        Phi[k], phi[k] = SxN + SuN @ law.FU, SuN @ law.gU
    return Phi, phi


def _critical_region(qp, reg):
    F, g, H, f, c = value_function(qp, reg.law)
    active = tuple(sorted(int(qp.rows[i]) for i in reg.law.S))
    return CriticalRegion(reg.poly.A, reg.poly.b, F, g, H, f, c, active)
