"""`pipeline.py verify CASE`: the committed law partition (empc_partition.json) and the compiled
generated C against direct QP solves (issue 14 items 3-4).

The reference is design/mpqp/verification.py's sparse QP (Clarabel, polished where it looks off),
which shares no code with the solver or the law table. Samples: 3/4 uniform in the state
constraints' box, 1/4 within 1e-6 (of the box extent) of the stored tree planes (a random point of
a node's plane inside the root box, pushed to either side), seeded. Per sample:

  feasible (the QP solves)  the table's law (design/empc/laws.py walk, the Python reference of the
                            C) must give u0 within LAW_TOL of the QP's; "outside" there is a hole
                            unless the sample lies within 1e-9 of the feasible set's boundary
                            (feasible_margin)
  infeasible                the table must not return a law more than 1e-7 scale outside the
                            feasible set (infeasible_in_table)
  compiled C (optional)     the same, counted as max_law_error_c, c_outside_when_feasible,
                            c_inside_when_infeasible
and at the origin (when interior) the law must be the unconstrained LQR law u = -K x (K of the
problem's terminal weight P, the DARE solution: the empty-active-set region).
"""
from __future__ import annotations

import numpy as np

from design.empc.laws import scaled_table, table_evaluate
from design.mpqp.verification import LAW_TOL, ReferenceQP, c_results, check_c_sample, feasible_margin, state_box


def table_samples(problem, table, samples, seed):
    """Uniform points in the state box plus points within 1e-6 of the tree's planes."""
    rng = np.random.default_rng(seed)
    lo, hi = state_box(problem)
    n_box = samples - samples // 4
    pts = [rng.uniform(lo, hi, size=(n_box, problem.n))]
    tree = scaled_table(table)["tree"]                            # (a normalized table: its scale written out)
    H, d = np.asarray(tree["planes_h"]), np.asarray(tree["planes_d"])
    blo, bhi = np.asarray(tree["box_lo"]), np.asarray(tree["box_hi"])
    plane = np.asarray(tree["node_plane"], dtype=np.int64)
    near, step = [], 1e-6 * float((hi - lo).max())
    while len(near) < samples - n_box and len(plane):
        j = plane[rng.integers(len(plane))]
        p = rng.uniform(blo, bhi)
        x = p - (H[j] @ p - d[j]) / (H[j] @ H[j]) * H[j]          # onto the plane
        if np.all((x >= blo) & (x <= bhi)):
            near.append(x + rng.choice([-1.0, 1.0]) * step * H[j])
    pts.append(np.array(near).reshape(-1, problem.n))
    return np.vstack(pts)


def _origin_law(problem, table):
    """True/False: the law at 0 is -K x (unconstrained LQR law); None when 0 is not interior."""
    x0 = np.zeros(problem.n)
    from design.mpqp.kkt import condense
    if feasible_margin(problem, condense(problem), x0) <= 1e-9:
        return None
    law, _ = table_evaluate(table, x0)
    if law[0] < 0:
        return False
    B, P = problem.B, problem.P
    K = np.linalg.solve(problem.R + B.T @ P @ B, B.T @ P @ problem.A)
    F = np.asarray(table["law_F"])[law[0]].reshape(problem.m, problem.n)
    g = np.asarray(table["law_g"])[law[0]]
    return bool(np.abs(F + K).max() <= LAW_TOL * (1 + np.abs(K).max()) and np.abs(g).max() <= LAW_TOL)


def verify_law_table(problem, table, samples=10000, seed=0, c_evaluate=None):
    """The checks of the module docstring on ``samples`` states; the report dict (``ok``)."""
    from design.mpqp.kkt import condense
    ref, qp = ReferenceQP(problem), condense(problem)
    pts = table_samples(problem, table, samples, seed)
    scale = float(np.max(np.abs(pts)))
    law, U = table_evaluate(table, pts)
    out = {"samples": len(pts), "feasible": 0, "infeasible": 0, "holes": 0, "infeasible_in_table": 0,
           "max_law_error": 0.0, "law_failures": 0}
    c_res = c_results(c_evaluate, pts, problem, out)
    for k, x in enumerate(pts):
        sol = ref.solve(x)
        if sol is None:
            out["infeasible"] += 1
            inside_t = law[k] >= 0
            inside_c = c_res is not None and c_res[0][k] == 0
            if (inside_t or inside_c) and feasible_margin(problem, qp, x) < -1e-7 * scale:
                out["infeasible_in_table"] += int(inside_t)
                if c_res is not None:
                    out["c_inside_when_infeasible"] += int(inside_c)
            continue
        out["feasible"] += 1
        if c_res is not None:
            check_c_sample(x, sol, (c_res[0][k], c_res[1][k]), out, lambda: ref.solve(x, polish=True))
        if law[k] < 0:
            out["holes"] += int(feasible_margin(problem, qp, x) > 1e-9)
            continue
        _check_table(U[k], sol, out, lambda: ref.solve(x, polish=True))
    out["origin_unconstrained"] = _origin_law(problem, table)
    out["ok"] = bool(out["holes"] == 0 and out["infeasible_in_table"] == 0 and out["law_failures"] == 0
                     and out["origin_unconstrained"] is not False
                     and out.get("c_law_failures", 0) == 0 and out.get("c_outside_when_feasible", 0) == 0
                     and out.get("c_inside_when_infeasible", 0) == 0)
    return out


def _check_table(u, sol, out, polished):
    """The table's law at a feasible sample vs the direct QP (polished if it looks off)."""
    law_err = float(np.max(np.abs(u - sol[0])))
    if law_err > 0.1 * LAW_TOL:
        law_err = float(np.max(np.abs(u - polished()[0])))
    out["max_law_error"] = max(out["max_law_error"], law_err)
    out["law_failures"] += int(law_err > LAW_TOL)
