"""The normalized one-axis eMPC table (issue 14 item 2, READINGS E1): the box-inactivity proof is
exact (tight at ratio 1), and the scaled a = 1 partition equals the directly solved partition of a
second input bound a (same active sets in the same order, same region data, same laws and values
against direct QP solves)."""
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from design.kappa2.normalized_table import box_inactive_proof, empc_table, free_feasible_set  # noqa: E402
from design.mpqp.explorer import solve_mpqp  # noqa: E402
from design.mpqp.kkt import PointQP  # noqa: E402
from design.mpqp.output_admissible import lqr_terminal  # noqa: E402
from design.mpqp.problems import box, lqr_empc_problem, one_axis_problem  # noqa: E402

N = 6


def _K(prob):
    return lqr_terminal(prob.A, prob.B, prob.Q, prob.R)[1]


def _problem(a, bounds):
    p = one_axis_problem(N, u_max=a)
    return lqr_empc_problem(p.A, p.B, N, box(bounds), box([a]), p.Q, p.R)


def _same_partition(p1, p2, a):
    assert len(p1.regions) == len(p2.regions)
    for r, q in zip(p1.regions, p2.regions):
        assert r.active_set == q.active_set
        assert r.A.shape == q.A.shape
        np.testing.assert_allclose(r.A, q.A, rtol=0, atol=1e-9)
        np.testing.assert_allclose(r.b, q.b, rtol=0, atol=1e-9 * a)
        np.testing.assert_allclose(r.F, q.F, rtol=0, atol=1e-9)
        np.testing.assert_allclose(r.g, q.g, rtol=0, atol=1e-9 * a)


def test_scaled_normalized_table_equals_the_direct_solve():
    a = 0.02                       # a second bound beside the case's own (pipeline.py check covers that one)
    prob = one_axis_problem(N, u_max=a)
    case, part, rec = empc_table(prob, {"lqr_K": _K(prob)}, solve_mpqp, (5.0, 1.5))
    assert rec["kind"] == "normalized" and rec["scale"] == a and rec["box_inactive_proof"]["ratio"] < 1
    direct = solve_mpqp(prob)
    _same_partition(part, direct, a)
    # laws and values against direct QP solves of the case's own problem, inside the feasible set
    qp, rng = PointQP(direct.qp), np.random.default_rng(1)
    S, _ = free_feasible_set(prob.A, prob.B, _K(prob), N)
    lo, hi = a * S.min(axis=0), a * S.max(axis=0)
    checked = 0
    for x in rng.uniform(lo, hi, (400, 2)):
        sol = qp.solve(x)
        i = np.flatnonzero(part.margins(x) <= 1e-10)
        assert (sol is None) == (len(i) == 0) or abs(part.margins(x).min()) < 1e-8 * a
        if sol is None or len(i) == 0:
            continue
        r = part.regions[i[0]]
        assert abs(float(r.u0(x)[0]) - sol[0][0]) <= 1e-7             # Clarabel's accuracy (tol 1e-10)
        checked += 1
    assert checked >= 100


def test_box_proof_is_tight():
    """Box just outside S_N: inactive, the partition is the box-free one; box just inside: the proof
    refuses, and the directly solved partition really differs (the box is active)."""
    a = 0.3
    p = one_axis_problem(N, u_max=a)
    S, _ = free_feasible_set(p.A, p.B, _K(p), N)
    extent = a * np.abs(S).max(axis=0)
    outer, inner = _problem(a, 1.001 * extent), _problem(a, 0.98 * extent)
    assert box_inactive_proof(S, a, 1.001 * extent)["inactive"]
    assert not box_inactive_proof(S, a, 0.98 * extent)["inactive"]
    case, part, rec = empc_table(outer, {"lqr_K": _K(outer)}, solve_mpqp, 1.001 * extent)
    assert rec["kind"] == "normalized"
    _same_partition(part, solve_mpqp(outer), a)
    own = empc_table(inner, {"lqr_K": _K(inner)}, solve_mpqp, 0.98 * extent)
    assert own[2]["kind"] == "own"
    assert len(own[1].regions) != len(part.regions)       # the box is active: another partition


def test_appendix_b_box_is_active_for_a_large_bound():
    prob = one_axis_problem(10, u_max=0.3)                 # box (5, 1.5): active (issue 14's N = 10, a = 0.3)
    S, _ = free_feasible_set(prob.A, prob.B, _K(prob), 10)
    assert not box_inactive_proof(S, 0.3, (5.0, 1.5))["inactive"]


def test_normalized_table_is_solved_once_and_memo_survives_corruption(tmp_path):
    from design.kappa2.normalized_table import memo_solve, normalized_problems
    a = 0.05
    prob = one_axis_problem(4, u_max=a)
    S, O_free = free_feasible_set(prob.A, prob.B, _K(prob), 4)
    hat, _ = normalized_problems(prob, a, S, O_free)
    calls = []

    def solve(p):
        calls.append(p)
        return solve_mpqp(p)
    first = memo_solve(hat, solve, memo=tmp_path)
    again = memo_solve(hat, solve, memo=tmp_path)
    assert len(calls) == 1
    _same_partition(first, again, 1.0)
    for r, q in zip(first.regions, again.regions):
        assert r.H.tolist() == q.H.tolist() and r.c == q.c            # bit-exact round trip
    (memo,) = tmp_path.glob("*.json")
    memo.write_text(memo.read_text()[:100])                           # truncated file
    _same_partition(memo_solve(hat, solve, memo=tmp_path), first, 1.0)
    assert len(calls) == 2


def test_stored_normalized_table_is_shared_and_exact():
    """The kappa2 stage's law partition of a normalized case stores the a = 1 table with scale_a = a
    (READINGS S13.2): for two bounds the stored tables are the same bytes but for scale_a, with the
    same key, and the stored table evaluated at scale a agrees with direct QP solves of that case's
    own problem (design/empc/verify.py: no holes, law error <= 1e-7)."""
    from design.artifacts import dumps, jsonable
    from design.empc.artifact import read_empc_partition
    from design.empc.verify import verify_law_table
    from design.kappa2.stage import _law_partition
    blocks = {}
    for a in (0.02, 0.0581):
        prob = one_axis_problem(N, u_max=a)
        case, part, rec = empc_table(prob, {"lqr_K": _K(prob)}, solve_mpqp, (5.0, 1.5))
        d = {"terminal_cost": {"kind": "quadratic"}, "empc": {"axes": "separable", "table": rec}}
        js = jsonable(_law_partition(d, part, {"inputs_sha256": "t", "tool_version": "t"}, None))
        p = read_empc_partition(js, "t.json")
        assert p.table["scale_a"] == a and p.table["key"] == rec["key"] == js["table"]["key"]
        rep = verify_law_table(case, p.table, samples=600, seed=2)
        assert rep["ok"] and rep["holes"] == 0 and rep["max_law_error"] <= 1e-7, rep
        blocks[a] = (rec["key"], dumps({k: v for k, v in js["law_table"].items() if k != "scale_a"}))
    assert blocks[0.02] == blocks[0.0581]


def test_published_key_names_the_problem_only():
    """READINGS S13.2: table.key depends on (A, B, Q, R, N, box, input rows) and nothing else: not
    on P or the terminal set, not on the last bits of a float (a BLAS kernel's rounding), and not on
    the solver's source (the memo key does change with the source)."""
    from dataclasses import replace
    from design.kappa2 import normalized_table as nt
    p = _problem(1.0, (10.0, 1.0))
    k = nt.problem_key(p)
    wobble = replace(p, A=p.A * (1 + 2.0 ** -50), P=p.P * (1 + 1e-9), terminal_set=(p.terminal_set[0],
                                                                                      p.terminal_set[1] * 2))
    assert nt.problem_key(wobble) == k
    assert nt.problem_key(replace(p, R=p.R * 1.01)) != k
    assert nt.problem_key(replace(p, N=p.N + 1)) != k
    assert nt.problem_key(replace(p, Q=p.Q * 2)) != k
    assert nt._memo_key(wobble) != nt._memo_key(p)
