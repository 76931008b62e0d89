"""Tests of the mpQP solver (design/mpqp.py), its verification and the terminal-set code.

The brute-force reference enumerates every subset of QP rows with its own plain KKT algebra
(no lexicographic rule, no exploration) and keeps the full-dimensional critical regions.
"""
from itertools import combinations

import numpy as np
import pytest
from scipy.optimize import linprog

from design.mpqp.explorer import MPQPProblem, feasible_set, locate, solve_mpqp
from design.mpqp.kkt import prediction_matrices, raw_constraints
from design.mpqp.problems import box, one_axis_problem, two_axis_problem
from design.mpqp.verification import ReferenceQP, sample_points, verify_partition
from design.mpqp.output_admissible import lqr_output_admissible_set, lqr_terminal
from design.geometry.polyhedra import chebyshev_ball, minimal_polytope, remove_redundant_lp


def condensed_cost(problem):
    """H, C of J = U'HU + 2x'C'U + x'Yx, computed independently of design.mpqp.kkt.condense."""
    n, N = problem.n, problem.N
    Sx, Su = prediction_matrices(problem.A, problem.B, N)
    W = np.kron(np.eye(N + 1), problem.Q)
    W[N * n:, N * n:] = problem.P
    return Su.T @ W @ Su + np.kron(np.eye(N), problem.R), Su.T @ W @ Sx


def chebyshev_radius(A, b):
    nrm = np.linalg.norm(A, axis=1)
    res = linprog(np.r_[np.zeros(A.shape[1]), -1.0], A_ub=np.hstack([A, nrm[:, None]]), b_ub=b,
                  bounds=[(None, None)] * A.shape[1] + [(0, 10.0)], method="highs")
    return (res.x[:-1], res.x[-1]) if res.status == 0 else (None, 0.0)


def brute_force_regions(problem, radius_tol=1e-9):
    """All active sets (subsets of rows with G_i != 0) whose KKT region is full-dimensional, with
    the u_0 law (F, g) and the Chebyshev centre of the region."""
    H, C = condensed_cost(problem)
    G, w, E = raw_constraints(problem)
    par = np.linalg.norm(G, axis=1) < 1e-12
    rows = np.flatnonzero(~par)
    Hi = np.linalg.inv(H)
    m = problem.m
    found = {}
    for size in range(0, G.shape[1] + 1):
        for S in combinations(rows, size):
            S = list(S)
            GS = G[S]
            if size and np.linalg.matrix_rank(GS, tol=1e-9) < size:
                continue
            Msi = np.linalg.inv(GS @ Hi @ GS.T) if size else np.zeros((0, 0))
            # mu = -(G_S H^-1 G_S')^-1 (w_S + (E_S + G_S H^-1 C) x);  U = -H^-1 (C x + G_S' mu)
            Lmu = -Msi @ (E[S] + GS @ Hi @ C) if size else np.zeros((0, problem.n))
            lmu = -Msi @ w[S] if size else np.zeros(0)
            FU = -Hi @ (C + GS.T @ Lmu)
            gU = -Hi @ (GS.T @ lmu)
            A_r = np.vstack([-E[par], -Lmu, G @ FU - E])
            b_r = np.concatenate([w[par], lmu, w - G @ gU])
            keep = np.linalg.norm(A_r, axis=1) > 1e-12
            if np.any(b_r[~keep] < -1e-12):
                continue
            centre, radius = chebyshev_radius(A_r[keep], b_r[keep])
            if radius > radius_tol:
                found[tuple(int(i) for i in S)] = (FU[:m], gU[:m], centre)
    return found


def assert_matches_brute_force(problem, partition, same_sets=True):
    brute = brute_force_regions(problem)
    ours = {r.active_set: r for r in partition.regions}
    for S, (F, g, centre) in brute.items():
        i = locate(partition, centre)
        assert i >= 0, f"KKT region {S} (centre {centre}) not covered"
        reg = partition.regions[i]
        np.testing.assert_allclose(reg.F @ centre + reg.g, F @ centre + g, atol=1e-9)
        if same_sets:
            assert S in ours, f"full-dimensional active set {S} missing"
            np.testing.assert_allclose(ours[S].F, F, atol=1e-8)
            np.testing.assert_allclose(ours[S].g, g, atol=1e-8)
    assert set(ours) <= set(brute), "a region whose KKT set is not full-dimensional"
    return brute


@pytest.fixture(scope="module")
def appendix_b_10():
    problem = one_axis_problem(10, u_max=0.1)
    return problem, solve_mpqp(problem)


def test_problem_json_round_trip():
    problem = one_axis_problem(3)
    d = problem.to_json()
    assert set(d) == {"A", "B", "Q", "R", "P", "horizon", "state_constraints",
                      "input_constraints", "terminal_set"}
    assert set(d["terminal_set"]) == {"A", "b"} and isinstance(d["A"][0][0], float)
    again = MPQPProblem.from_json(d)
    assert again.N == 3 and np.array_equal(again.terminal_set[0], problem.terminal_set[0])


@pytest.fixture(scope="module")
def appendix_b_2():
    """N = 2 with the LQR output-admissible terminal set (58 QP rows), solved once with a progress
    callback: (problem, partition, the callback's calls)."""
    calls = []
    problem = one_axis_problem(2, u_max=0.1)
    return problem, solve_mpqp(problem, progress=lambda *a: calls.append(a)), calls


@pytest.mark.parametrize("N", [2, 3])
def test_small_horizon_matches_enumeration(N, appendix_b_2):
    """N = 2 with the LQR output-admissible terminal set (58 QP rows); N = 3 with a box
    terminal set, small enough to enumerate all subsets of up to 3 rows."""
    if N == 2:
        problem, partition, _ = appendix_b_2
    else:
        base = one_axis_problem(3, u_max=0.3)
        problem = MPQPProblem(base.A, base.B, base.Q, base.R, base.P, 3, base.state_constraints,
                              base.input_constraints, box([1.0, 0.2]))
        partition = solve_mpqp(problem)
    brute = assert_matches_brute_force(problem, partition)
    assert len(brute) == len(partition.regions) > 5
    json = partition.regions[0].to_json()
    assert {"A", "b", "F", "g", "H", "f", "c"} <= set(json)


def degenerate_problem():
    """LICQ fails on full-dimensional regions: the input set of u in R^2 lists |u_i| <= 1, the
    implied rows |u_1 + u_2| <= 2 through its corners, and a duplicated row; the terminal set
    repeats the state box rows and adds a row parallel to a state row."""
    A, B = np.eye(2), np.eye(2)
    Hu = np.vstack([np.eye(2), -np.eye(2), [[1, 1], [-1, -1]], [[1, 0]]])
    hu = np.array([1, 1, 1, 1, 2, 2, 1.0])
    Hx, hx = box([6.0, 6.0])
    Ht = np.vstack([Hx, [[1.0, 0.0]]])
    ht = np.concatenate([hx, [5.0]])
    return MPQPProblem(A, B, np.eye(2), 0.5 * np.eye(2), np.eye(2), 2, (Hx, hx), (Hu, hu),
                       (Ht, ht))


def test_degenerate_active_sets():
    problem = degenerate_problem()
    partition = solve_mpqp(problem)
    # degeneracy is really there: some region has more active rows than its basis
    G, w, E = raw_constraints(problem)
    H, C = condensed_cost(problem)
    ref = ReferenceQP(problem)
    excess = 0
    for reg in partition.regions:
        centre, _ = chebyshev_ball(reg.A, reg.b)
        U = _full_solution(problem, centre)
        active = np.sum(w + E @ centre - G @ U < 1e-7)
        excess = max(excess, active - len(reg.active_set))
        assert np.allclose(ref.solve(centre)[0], reg.u0(centre), atol=1e-7)
    assert excess >= 1
    assert_matches_brute_force(problem, partition, same_sets=False)
    report = verify_partition(problem, partition, samples=1000, seed=1)
    assert report["ok"], report


def _full_solution(problem, x):
    """Optimal input sequence at x by a dense QP (cvxpy + Clarabel), for counting active rows."""
    import cvxpy as cp
    H, C = condensed_cost(problem)
    G, w, E = raw_constraints(problem)
    U = cp.Variable(H.shape[0])
    cp.Problem(cp.Minimize(cp.quad_form(U, H) + 2 * (C @ x) @ U),
               [G @ U <= w + E @ x]).solve(solver=cp.CLARABEL, tol_gap_abs=1e-12,
                                           tol_gap_rel=1e-12, tol_feas=1e-12)
    return U.value


def test_appendix_b_n10_verifies(appendix_b_10):
    problem, partition = appendix_b_10
    report = verify_partition(problem, partition, samples=3000, seed=0)      # 1 401 regions
    assert report["ok"], report
    assert report["feasible"] > 600 and report["infeasible"] > 300
    assert report["law_err_max"] < 1e-7 and report["cost_rel_err_max"] < 1e-7
    assert report["origin_unconstrained"] is True


def test_origin_in_unconstrained_region(appendix_b_10):
    problem, partition = appendix_b_10
    reg = partition.regions[locate(partition, np.zeros(2))]
    assert reg.active_set == ()
    _, K = lqr_terminal(problem.A, problem.B, problem.Q, problem.R)
    np.testing.assert_allclose(reg.F, -K, atol=1e-9)      # unconstrained MPC = LQR (P = DARE)
    np.testing.assert_allclose(reg.H, problem.P, atol=1e-8)


def test_verification_detects_errors(appendix_b_10):
    problem, partition = appendix_b_10
    from dataclasses import replace
    regions = list(partition.regions)
    # tamper with the region that most of the verifier's own samples (same seed) fall into
    hits = [locate(partition, x) for x in sample_points(problem, partition, 600, 0)]
    i = int(np.argmax(np.bincount([r for r in hits if r >= 0], minlength=len(regions))))
    regions[i] = replace(regions[i], g=regions[i].g + 1e-5)
    broken = type(partition)(problem, partition.qp, tuple(regions), partition.stats)
    assert verify_partition(problem, broken, samples=600, max_pairs=100)["law_failures"] > 0
    holes = type(partition)(problem, partition.qp, tuple(regions[:i] + regions[i + 1:]),
                            partition.stats)
    assert verify_partition(problem, holes, samples=600, max_pairs=100)["holes"] > 0


def test_feasible_set_is_union(appendix_b_10):
    problem, partition = appendix_b_10
    A, b = feasible_set(partition)
    outer = (np.array([-6.0, -2.0]), np.array([6.0, 2.0]))
    verts = np.vstack([minimal_polytope(r.A, r.b, radius_tol=-1, box=outer).vertices
                       for r in partition.regions])
    rng = np.random.default_rng(3)
    pts = rng.uniform(verts.min(axis=0) - 0.05, verts.max(axis=0) + 0.05, size=(3000, 2))
    inside = np.all(pts @ A.T <= b + 1e-9, axis=1)
    located = np.array([locate(partition, x, tol=1e-9) >= 0 for x in pts])
    assert np.mean(inside == located) > 0.999 and 500 < inside.sum() < 2900
    assert np.all(np.abs(np.linalg.norm(A, axis=1) - 1) < 1e-12)
    assert np.all(verts @ A.T <= b + 1e-9)


def test_output_admissible_set():
    A = np.array([[1, 0.1], [0, 1]])
    B = np.array([[0], [0.1]])
    states, inputs = box([5, 1.5]), box([0.1])
    P, K = lqr_terminal(A, B, np.eye(2), np.array([[10.0]]))
    assert np.allclose(P, A.T @ P @ A - A.T @ P @ B @ K + np.eye(2))  # DARE
    H, h = lqr_output_admissible_set(A, B, K, states, inputs)
    Acl = A - B @ K
    rng = np.random.default_rng(0)
    pts = rng.uniform([-5, -1.5], [5, 1.5], size=(20000, 2))
    inside = pts[np.all(pts @ H.T <= h + 1e-12, axis=1)]
    outside = pts[~np.all(pts @ H.T <= h + 1e-12, axis=1)]
    assert len(inside) > 100
    for x in inside:        # invariance and constraint satisfaction
        assert np.all(H @ (Acl @ x) <= h + 1e-9)
        assert np.all(np.abs(K @ x) <= 0.1 + 1e-12) and np.all(np.abs(x) <= [5, 1.5])
    violated = np.zeros(len(outside), bool)   # maximality: some future state/input violates
    xs = outside.copy()
    for _ in range(400):
        violated |= np.any(np.abs(xs) > [5, 1.5], axis=1) | (np.abs(xs @ K.T)[:, 0] > 0.1)
        xs = xs @ Acl.T
    assert violated.all()
    assert len(remove_redundant_lp(H, h)) == len(h)


def test_two_axis_hexagon_small_horizon():
    """Coupled 4-state case (5.40) with a hexagonal input set. The LQR output-admissible set has
    156 facets in 4-D and gives thousands of regions already at N = 2, so the test uses a box
    terminal set to stay fast (and never builds the LQR set)."""
    problem = two_axis_problem(2, r_empc=0.1, sides=6, terminal_set=box([1.0, 1.0, 0.2, 0.2]))
    partition = solve_mpqp(problem)
    assert partition.stats["regions"] > 10
    report = verify_partition(problem, partition, samples=400, seed=2, max_pairs=300)
    assert report["ok"], report


def test_progress_callback(appendix_b_2):
    calls = appendix_b_2[2]                     # N = 2: the same callback path as N = 10
    assert calls and all(len(c) == 3 for c in calls) and calls[-1][1] == 0


def test_terminal_maps_match_direct_solves(appendix_b_10):
    """The solver's terminal maps x_N = Phi_i x + phi_i equal those rebuilt from each active set and
    the terminal state of a direct QP solve."""
    problem, partition = appendix_b_10
    Phi, phi = partition.terminal
    assert Phi.shape == (len(partition.regions), 2, 2)
    rebuilt = _terminal_maps(partition, problem)
    np.testing.assert_array_equal(Phi, rebuilt[0])
    np.testing.assert_array_equal(phi, rebuilt[1])
    Sx, Su = prediction_matrices(problem.A, problem.B, problem.N)
    rng = np.random.default_rng(4)
    for i in rng.choice(len(partition.regions), 12, replace=False):
        reg = partition.regions[i]
        centre, _ = chebyshev_ball(reg.A, reg.b)
        xN = Sx[-2:] @ centre + Su[-2:] @ _direct_sequence(problem, centre)
        np.testing.assert_allclose(Phi[i] @ centre + phi[i], xN, atol=1e-4)   # x_N is ~1e-5 accurate


def _terminal_maps(part, prob):
    """Reference: per region (the partition's order) Phi_i (n x n) and phi_i (n,) with x_N = Phi_i x + phi_i:
    the solver's own (`part.terminal`, the same basis_law algebra), else from each active set."""
    from design.mpqp.kkt import basis_law
    qp, N, n = part.qp, prob.N, prob.n
    Sx, Su = prediction_matrices(prob.A, prob.B, N)
    SxN, SuN = Sx[N * n:], Su[N * n:]
    to_qp = {int(r): i for i, r in enumerate(qp.rows)}
    Phi, phi = np.empty((len(part.regions), n, n)), np.empty((len(part.regions), n))
    for k, reg in enumerate(part.regions):
        law = basis_law(qp, tuple(sorted(to_qp[int(a)] for a in reg.active_set)))
        if law is None:
            raise AssertionError(f"region {k} has a linearly dependent active set")
        Phi[k], phi[k] = SxN + SuN @ law.FU, SuN @ law.gU
    return Phi, phi


def _direct_sequence(problem, x):
    """Optimal input sequence at x by cvxpy (default solver and tolerances)."""
    import cvxpy as cp
    H, C = condensed_cost(problem)
    G, w, E = raw_constraints(problem)
    U = cp.Variable(H.shape[0])
    cp.Problem(cp.Minimize(cp.quad_form(U, H) + 2 * (C @ x) @ U), [G @ U <= w + E @ x]).solve()
    return U.value


def test_support_lp_matches_a_fresh_lp():
    """The warm-started support LP (one HiGHS model re-solved, READINGS S2(c)) gives the value of a
    fresh LP per direction, in any order of the directions."""
    from design.mpqp.kkt import SupportLP, condense
    qp = condense(one_axis_problem(10, u_max=0.0581454369664313))
    n, nu = qp.n_params, qp.G.shape[1]
    A_ub = np.vstack([np.hstack([-qp.E, qp.G]), np.hstack([qp.par_A, np.zeros((len(qp.par_b), nu))])])
    b_ub = np.concatenate([qp.w, qp.par_b])
    support = SupportLP(qp)
    ang = np.random.default_rng(3).permutation(np.linspace(0.0, 2 * np.pi, 24, endpoint=False))
    for t in ang:
        a = np.array([np.cos(t), np.sin(t)])
        res = linprog(np.concatenate([-a, np.zeros(nu)]), A_ub=A_ub, b_ub=b_ub,
                      bounds=[(None, None)] * (n + nu), method="highs")
        assert abs(support.max(a) - (-res.fun)) <= 1e-9
    assert support.solves == len(ang)


def test_region_rows_shortcut_decides_as_exact_magnitudes(appendix_b_10, monkeypatch):
    """region_rows decides most constant rows without |M_jS| (READINGS S2(b)); with every
    candidate's exact magnitude (the rule of S1(b)) the rows and the empty bases are the same."""
    import design.mpqp.kkt as kkt
    problem, partition = appendix_b_10
    qp = partition.qp
    to_qp = {int(r): i for i, r in enumerate(qp.rows)}
    bases = {tuple(sorted(to_qp[a] for a in reg.active_set)) for reg in partition.regions}
    rng = np.random.default_rng(5)
    for S in list(bases)[:150]:      # neighbours of regions: one row more or one row less
        extra = int(rng.integers(qp.G.shape[0]))
        bases |= {tuple(sorted(set(S) ^ {extra})), S[1:]}
    laws = [law for S in sorted(bases) if (law := kkt.basis_law(qp, S)) is not None]
    fast = [kkt.region_rows(qp, law) for law in laws]

    def exact(qp, X, anorm, mag, const, s, out, base, n_mu):
        ns = s.size
        c = np.flatnonzero(const[ns:])
        Mc = qp.M[np.ix_(out[c], s)]
        mag[ns + c] = base[c] + np.sqrt(np.einsum("ij,ij->i", Mc, Mc)) * n_mu
        const[ns + c] = anorm[ns + c] <= kkt.AFFINE_ZERO * np.maximum(mag[ns + c], 1e-300)

    monkeypatch.setattr(kkt, "_exact_magnitudes", exact)
    slow = [kkt.region_rows(qp, law) for law in laws]
    assert sum(r is None for r in slow) > 0 and sum(r is not None for r in slow) > 100
    for f, s in zip(fast, slow):
        assert (f is None) == (s is None)
        if f is not None:
            for x, y in zip(f, s):
                np.testing.assert_array_equal(x, y)


def _slab(thickness, tilt=0.0):
    """The 4-D cube |x_i| <= 1 cut by -x0 + tilt x1 <= -(1 - thickness): with tilt 0 the slab
    1 - thickness <= x0 <= 1, what the overlap check of verify_partition hands minimal_polytope
    for two regions that only touch (a Chebyshev radius of rounding size)."""
    A, b = box([1.0] * 4)
    a = np.array([-1.0, tilt, 0.0, 0.0])
    return np.vstack([A, a / np.linalg.norm(a)]), np.concatenate([b, [-(1 - thickness) / np.linalg.norm(a)]])


@pytest.mark.parametrize("thickness", [3e-14, 1e-13, 1e-11])
def test_flat_polytope_is_lower_dimensional_not_a_qhull_failure(thickness):
    """Qhull gave infinite vertices (then a LinAlgError) at 3e-14, and at 1e-13 and 1e-11 two
    "facets", an unbounded description of a bounded set; flat to 1e-9 of its size, it is
    lower-dimensional: None, also for the callers that accept any radius."""
    A, b = _slab(thickness)
    for tol in (-1.0, 0.0, 1e-9):
        assert minimal_polytope(A, b, radius_tol=tol) is None


def test_thin_polytope_and_the_enumeration_fallback_are_exact():
    """A thin wedge (inradius 5e-4 in a cube of side 2) by Qhull, and the exact enumeration that
    takes over where Qhull fails: the same 7 facets and 12 vertices, each tight on 4 rows."""
    from design.geometry.polyhedra import _enumerated_vertices
    A, b = _slab(1e-14, tilt=1e-3)
    p = minimal_polytope(A, b, radius_tol=-1.0)
    assert len(p.b) == 7 and len(p.vertices) == 12 and 4e-4 < p.radius < 6e-4
    assert np.all(p.vertices @ A.T <= b + 1e-12)
    V, tight = _enumerated_vertices(p.A, p.b)
    assert len(V) == 12 and all(len(t) == 4 for t in tight)
    key = lambda X: sorted(map(tuple, np.round(X, 9)))
    assert key(V) == key(p.vertices)
