"""The normalized one-axis eMPC table (issue 14 item 2, READINGS E1).

Homogeneity. The one-axis eMPC (5.42) of a case, x = (position, velocity), x+ = A x + B u,
min sum_{k<N} x_k'Q x_k + R u_k^2 + x_N'P x_N subject to |u_k| <= a, x_k in the state box X and x_N
in the LQR maximal output-admissible set O_a, has no linear terms and only the bound a in its input
constraint. Whenever the state box is inactive (below), x -> x/a, u -> u/a maps it onto the same
problem with a = 1 ("normalized"), so one partition per (delta, N_hat, Q, R) serves every case and
every fault scenario (issue 13) with
    regions {x : A_r x <= a b_r},  u0 = F_r x + a g_r,  V_a(x) = a^2 V_1(x/a) = x'H_r x + a f_r'x + a^2 c_r.

Proof that the box is inactive (exact, no sampling). With the box removed, O_free = {x : |K (A - BK)^k x|
<= 1 for all k} (Gilbert & Tan) is invariant under the admissible LQR law, so the k-step controllable
sets S_k = Pre(S_(k-1)), S_0 = O_free, are nested (S_k subset of S_(k+1)) and every feasible trajectory
x_0..x_N of the box-free problem from x_0 in S_N has x_k in S_(N-k), a subset of S_N. S_N is a polygon
computed exactly by the backward recursion (design/kappa2/controllable_sets.py). Hence if
    ratio = max over the vertices v of S_N and coordinates i of |v_i| a / box_i  <  1,
every trajectory of the box-free problem satisfies the box, the box problem has the same feasible set
and the same unique solutions, and O_a = a O_free (O_free subset of S_N): the box is inactive and the
case's partition is the scaled normalized one. ratio >= 1: the box can be active and the case solves
its own table.

The normalized problem is solved with a canonical state box, a function of (delta, N_hat, Q, R)
only: per coordinate the power of two at or above twice the extent of S_N (so its rows are inactive
too, by the same argument with a = 1), whichever case asks first.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np

from design.errors import DesignError
from design.geometry.polygons import polygon_vertices
from design.kappa2.controllable_sets import controllable_sets_2d

MARGIN = 1e-6            # ratio must be <= 1 - MARGIN (rounding of the recursion is ~1e-12)
ROOT = Path(__file__).resolve().parents[2]
# gitignored; one file per normalized problem and solver code; FSMPC_EMPC_TABLES moves it (make check-repro)
MEMO = Path(os.environ.get("FSMPC_EMPC_TABLES") or ROOT / "build" / "empc_tables")


def free_feasible_set(A, B, K, N):
    """Vertices of S_N of the box-free normalized problem (|u| <= 1) and O_free as (H, h)."""
    from design.mpqp.output_admissible import lqr_output_admissible_set
    Ht, ht = lqr_output_admissible_set(A, B, K, (np.zeros((0, 2)), np.zeros(0)),
                                       (np.array([[1.0], [-1.0]]), np.ones(2)))
    S = controllable_sets_2d(A, B, (-1.0, 1.0), np.zeros((0, 2)), np.zeros(0), polygon_vertices(Ht, ht), N)[N]
    return S, (Ht, ht)


def box_inactive_proof(S, a, box):
    """The exact test above: S = vertices of S_N (normalized), input bound ``a``, state box ``box``
    = (|x1|, |x2|) bounds."""
    box = np.asarray(box, float)
    extent = np.abs(S).max(axis=0)                       # normalized units
    ratio = float(np.max(extent * a / box))
    return {"ratio": ratio, "inactive": bool(ratio <= 1.0 - MARGIN), "input_bound": float(a),
            "state_box": box.tolist(), "normalized_extent": extent.tolist(),
            "method": ("S_N of the box-free normalized problem by the backward recursion from the LQR "
                       "output-admissible set (every feasible trajectory stays in S_N); ratio = max over "
                       "its vertices of |x_i| a / box_i < 1 proves the state box inactive (READINGS E1)")}


def canonical_box(S):
    """The normalized problem's state box: powers of two at or above twice S_N's extent."""
    return np.array([2.0 ** math.ceil(math.log2(2.0 * e)) for e in np.abs(S).max(axis=0)])


def scaled_partition(part_hat, prob, a):
    """The case's partition from the normalized one (module docstring): same regions, active sets
    and order; the problem is the case's own (``prob``, whose constraint rows correspond one to one
    to the normalized problem's: same box rows, input rows scaled, terminal rows a O_free)."""
    from design.mpqp.kkt import condense
    from design.mpqp.partition import CriticalRegion, Partition
    regions = tuple(CriticalRegion(r.A, a * r.b, r.F, a * r.g, r.H, a * r.f, a * a * float(r.c), r.active_set)
                    for r in part_hat.regions)
    qp = condense(prob)
    stats = dict(part_hat.stats, qp_rows=int(qp.G.shape[0]), parameter_rows=int(len(qp.par_b)))
    terminal = None                 # x_N = Phi x + phi on a region: x_N(x) = a (Phi x/a + phi)
    if part_hat.terminal is not None:
        terminal = (part_hat.terminal[0], a * part_hat.terminal[1])
    return Partition(prob, qp, regions, stats, terminal, normalized=(part_hat, a))


def normalized_problems(prob, a, S, O_free):
    """(normalized problem with the canonical box, the case's problem with terminal set a O_free).
    ``prob``: the case's one-axis MPQPProblem (input rows |u| <= a, LQR terminal set)."""
    from design.mpqp.partition import MPQPProblem
    Hx, _ = prob.state_constraints
    if not (np.all(np.sort(np.abs(Hx), axis=1) == [0.0, 1.0]) and len(Hx) == 4):
        raise DesignError("kappa2: the normalized eMPC table needs the one-axis state box rows (+-x1, +-x2)")
    Hu, hu = prob.input_constraints
    Ht, ht = O_free
    hat = MPQPProblem(prob.A, prob.B, prob.Q, prob.R, prob.P, prob.N, (Hx, np.abs(Hx) @ canonical_box(S)),
                      (Hu, hu / a), (Ht, ht))
    case = MPQPProblem(prob.A, prob.B, prob.Q, prob.R, prob.P, prob.N, prob.state_constraints,
                       prob.input_constraints, (Ht, a * ht))
    return hat, case


def problem_key(problem):
    """The published ``table.key`` (READINGS S13.2): sha256 of the data that define the normalized
    problem, (A, B, Q, R, N_hat, canonical box, |u| <= 1), each float printed to 12 significant digits.
    P and the terminal set are functions of these and are left out, and neither the solver's code nor
    the last bits of a BLAS kernel enter it, so the key names the problem on every machine and is
    stable under refactors of the solver (a key that hashed design/mpqp/*.py changed with a comment)."""
    def canon(v):
        return [float(f"{x:.12g}") + 0.0 for x in np.ravel(np.asarray(v, float))]
    data = {"A": canon(problem.A), "B": canon(problem.B), "Q": canon(problem.Q), "R": canon(problem.R),
            "horizon": int(problem.N), "state_constraints": [canon(m) for m in problem.state_constraints],
            "input_constraints": [canon(m) for m in problem.input_constraints]}
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def _memo_key(problem):
    """Key of the on-disk memo: the normalized problem's full data (P and terminal set included) and
    the solver's code (design/mpqp/, this module), so a solver change recomputes the table."""
    h = hashlib.sha256(json.dumps(problem.to_json(), sort_keys=True).encode())
    for f in sorted((ROOT / "design" / "mpqp").glob("*.py")) + [Path(__file__)]:
        h.update(f.read_bytes())
    return h.hexdigest()


def memo_solve(hat, solve, memo=MEMO):
    """``solve(hat)``, memoized on disk by content hash: the classes of a fault library (and cases
    with the same delta, N_hat, Q, R) solve the normalized table once. A memo file that does not
    parse or does not match its key is recomputed; writes are atomic."""
    from design.artifacts import dumps, write_atomic
    from design.mpqp.kkt import condense
    from design.mpqp.partition import CriticalRegion, Partition
    key = _memo_key(hat)
    path = Path(memo) / f"{key}.json"
    try:
        d = json.loads(path.read_text())
        if d["key"] != key:
            raise ValueError("key")
        regions = tuple(CriticalRegion(*(np.asarray(r[k], float) for k in ("A", "b", "F", "g", "H", "f")),
                                       float(r["c"]), tuple(r["active"])) for r in d["regions"])
        return Partition(hat, condense(hat), regions, d["stats"])
    except (OSError, ValueError, KeyError, TypeError):
        pass
    part = solve(hat)
    rows = [dict(r.to_json(), active=list(r.active_set)) for r in part.regions]
    write_atomic(path, dumps({"key": key, "stats": part.stats, "regions": rows}))
    return part


def _no_box_row_active(part, prob):
    """Cross-check of the proof on the solved partition: no state-box row is in any active set."""
    nb, nu = len(prob.state_constraints[1]), len(prob.input_constraints[1])
    box_rows = {k * (nb + nu) + j for k in range(prob.N) for j in range(nb)}   # raw row order (kkt.py)
    hit = [i for i, r in enumerate(part.regions) if box_rows.intersection(r.active_set)]
    if hit:
        raise DesignError(f"kappa2: normalized eMPC table: the state box is active in {len(hit)} regions "
                          f"although S_N lies inside it (first: region {hit[0]})")


def empc_table(prob, lq, solve, box):
    """The case's one-axis partition: the scaled normalized table when the box is proven inactive,
    else its own. ``solve(problem)`` -> Partition (the mpQP solver, design/mpqp/explorer.py).
    Returns (problem the partition belongs to, partition, record for kappa2.json "empc.table")."""
    a = float(prob.input_constraints[1][0])
    if not np.allclose(prob.input_constraints[1], a, rtol=0, atol=0):
        raise DesignError("kappa2: the normalized eMPC table needs a symmetric input bound |u| <= a")
    S, O_free = free_feasible_set(prob.A, prob.B, lq["lqr_K"], prob.N)
    proof = box_inactive_proof(S, a, box)
    if not proof["inactive"]:
        return prob, solve(prob), {"kind": "own", "scale": a, "box_inactive_proof": proof}
    hat, case = normalized_problems(prob, a, S, O_free)
    part_hat = memo_solve(hat, solve)
    _no_box_row_active(part_hat, hat)
    part = scaled_partition(part_hat, case, a)
    return case, part, {"kind": "normalized", "scale": a, "key": problem_key(hat), "box_inactive_proof": proof,
                        "normalized_state_box": canonical_box(S).tolist(),
                        "law": "u0 = a k(x/a), V_a(x) = a^2 V(x/a): the a = 1 partition scaled (READINGS E1)"}
