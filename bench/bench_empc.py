"""Benchmark: our mpQP solver (design/mpqp.py) against PPOPT on Appendix B's one-axis eMPC.

Run through bench/run_empc.sh, which builds bench/.venv-ppopt (PPOPT with its free back-ends:
GLPK via cvxopt for LPs, DAQP for QPs) and calls

    .venv/bin/python bench/bench_empc.py --ppopt-python bench/.venv-ppopt/bin/python

This driver runs in the project venv. PPOPT is never imported here: for each horizon the driver
writes the condensed QP (and the sample states) to an .npz file and starts this same file in the
PPOPT venv with `--ppopt-worker`, under a wall-clock cap; the worker only needs numpy and ppopt.
Both partitions are then scored on the same states against the reference QP of
design/mpqp_verify.py (max |u_0 - u_0*| over the feasible states that the partition covers;
"holes" counts feasible states it does not cover).

Environment: EMPC_BENCH_HORIZONS (default "5,10,20,50"), EMPC_BENCH_PPOPT_TIMEOUT (seconds,
default 400), EMPC_BENCH_UMAX (default 0.1), EMPC_BENCH_SAMPLES (default 2000),
EMPC_BENCH_PPOPT_ALGORITHM (PPOPT's mpqp_algorithm name, default "graph": at N = 5 it is
PPOPT's fastest complete algorithm here; "combinatorial" exceeds 120 s and "geometric" misses
regions).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def ppopt_worker(npz_path, out_path, algorithm):
    """Solve the condensed mpQP with PPOPT (runs inside bench/.venv-ppopt)."""
    from ppopt.mp_solvers.solve_mpqp import mpqp_algorithm, solve_mpqp
    from ppopt.mpqp_program import MPQP_Program
    from ppopt.solver import Solver

    d = np.load(npz_path)
    t0, c0 = time.perf_counter(), time.process_time()
    # PPOPT: min 1/2 U'QU + theta'H'U  s.t.  A U <= b + F theta,  A_t theta <= b_t.
    # Ours:  min U'HU + 2 x'C'U (+ x'Yx)  s.t.  G U <= w + E x.
    prog = MPQP_Program(d["G"], d["w"][:, None], np.zeros((d["G"].shape[1], 1)), 2.0 * d["C"],
                        2.0 * d["H"], d["par_A"], d["par_b"][:, None], d["E"],
                        solver=Solver({"lp": "glpk", "qp": "daqp"}))
    sol = solve_mpqp(prog, getattr(mpqp_algorithm, algorithm))
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    m = int(d["m"])
    u0 = np.full((len(d["samples"]), m), np.nan)
    for k, x in enumerate(d["samples"]):
        u = sol.evaluate(x[:, None])
        if u is not None:
            u0[k] = np.asarray(u).ravel()[:m]
    np.savez(out_path, elapsed=elapsed, cpu=cpu, regions=len(sol.critical_regions), u0=u0)


def run_ppopt(python, qp, samples, m, cap, algorithm):
    """PPOPT result dict, or {"status": "timeout"/"error"}."""
    with tempfile.TemporaryDirectory() as tmp:
        inp, out = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        np.savez(inp, H=qp.H, C=qp.C, G=qp.G, w=qp.w, E=qp.E, par_A=qp.par_A, par_b=qp.par_b,
                 samples=samples, m=m)
        cmd = [python, str(Path(__file__).resolve()), "--ppopt-worker", str(inp), str(out),
               "--algorithm", algorithm]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=cap,
                                  env={**os.environ, "PYTHONPATH": ""})
        except subprocess.TimeoutExpired:
            return {"status": "timeout"}
        if proc.returncode != 0 or not out.exists():
            return {"status": "error", "detail": proc.stderr[-2000:]}
        r = np.load(out)
        return {"status": "ok", "elapsed": float(r["elapsed"]), "cpu": float(r["cpu"]), "regions": int(r["regions"]),
                "u0": r["u0"]}


def score(u0, reference):
    """(max |u0 - u0*| over covered feasible states, number of uncovered feasible states)."""
    errs, holes = [], 0
    for u, ref in zip(u0, reference):
        if ref is None:
            continue
        if np.any(np.isnan(u)):
            holes += 1
        else:
            errs.append(np.max(np.abs(u - ref)))
    return (max(errs) if errs else float("nan")), holes


def raw_qp(problem):
    """Condensed QP with every row of (2.18) whose G_i != 0 (no deduplication): PPOPT's input."""
    from design.mpqp.kkt import condense, raw_constraints
    qp = condense(problem)
    G, w, E = raw_constraints(problem)
    keep = np.linalg.norm(G, axis=1) > 1e-12
    return SimpleNamespace(H=qp.H, C=qp.C, G=G[keep], w=w[keep], E=E[keep], par_A=-E[~keep],
                           par_b=w[~keep])


def bench_horizon(N, args):
    from design.mpqp.explorer import locate, solve_mpqp
    from design.mpqp.problems import one_axis_problem
    from design.mpqp.verification import ReferenceQP

    problem = one_axis_problem(N, u_max=args.umax)
    rng = np.random.default_rng(N)
    samples = rng.uniform([-5.0, -1.5], [5.0, 1.5], size=(args.samples, 2))
    ref_qp = ReferenceQP(problem)
    reference = [None if (s := ref_qp.solve(x)) is None else s[0] for x in samples]

    c0 = time.process_time()
    part = solve_mpqp(problem)
    cpu = time.process_time() - c0
    ours_u0 = np.array([part.regions[i].u0(x) if (i := locate(part, x, 1e-9)) >= 0
                        else np.full(problem.m, np.nan) for x in samples])
    ours = {"status": "ok", "elapsed": part.stats["elapsed_s"], "cpu": cpu, "regions": len(part.regions)}
    ours["law_err"], ours["holes"] = score(ours_u0, reference)

    theirs = {"status": "skipped"}
    if args.ppopt_python and N <= args.ppopt_max_horizon:
        theirs = run_ppopt(args.ppopt_python, raw_qp(problem), samples, problem.m, args.cap,
                           args.algorithm)
        if theirs["status"] == "ok":
            theirs["law_err"], theirs["holes"] = score(theirs.pop("u0"), reference)
    return {"N": N, "ours": ours, "ppopt": theirs, "feasible": sum(r is not None for r in reference)}


def fmt(res):
    if res["status"] != "ok":
        return f"{res['status']:>10} {'-':>8} {'-':>10} {'-':>6}"
    return (f"{res['elapsed']:10.2f} {res['regions']:8d} {res['law_err']:10.1e} "
            f"{res['holes']:6d}")


def print_table(rows, args):
    print(f"\nAppendix B one-axis eMPC, u_max = {args.umax}, {args.samples} sample states, "
          f"PPOPT cap {args.cap:.0f} s (algorithm: {args.algorithm}, lp=glpk, qp=daqp)")
    head = f"{'time [s]':>10} {'regions':>8} {'law err':>10} {'holes':>6}"
    print(f"{'N':>4} | {'ours':^37} | {'PPOPT':^37} | speed-up")
    print(f"{'':>4} | {head} | {head} |")
    for r in rows:
        o, p = r["ours"], r["ppopt"]
        speed = (f"{p['elapsed'] / o['elapsed']:7.1f}x wall, {p['cpu'] / o['cpu']:7.1f}x CPU"
                 if p["status"] == "ok" else "      -")
        print(f"{r['N']:>4} | {fmt(o)} | {fmt(p)} | {speed}")
        if p["status"] == "error":
            print(f"     PPOPT error: {p['detail'].strip().splitlines()[-1:]}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ppopt-worker", nargs=2, metavar=("IN", "OUT"))
    ap.add_argument("--algorithm", default=os.environ.get("EMPC_BENCH_PPOPT_ALGORITHM",
                                                          "graph"))
    ap.add_argument("--ppopt-python", default=None)
    ap.add_argument("--horizons", default=os.environ.get("EMPC_BENCH_HORIZONS", "5,10,20,50"))
    ap.add_argument("--cap", type=float,
                    default=float(os.environ.get("EMPC_BENCH_PPOPT_TIMEOUT", "400")))
    ap.add_argument("--ppopt-max-horizon", type=int, default=10 ** 6)
    ap.add_argument("--umax", type=float, default=float(os.environ.get("EMPC_BENCH_UMAX", "0.1")))
    ap.add_argument("--samples", type=int,
                    default=int(os.environ.get("EMPC_BENCH_SAMPLES", "2000")))
    ap.add_argument("--json", default=None, help="also write the results to this file")
    args = ap.parse_args(argv)
    if args.ppopt_worker:
        ppopt_worker(*args.ppopt_worker, args.algorithm)
        return
    sys.path.insert(0, str(ROOT))
    rows = []
    for N in (int(h) for h in args.horizons.split(",")):
        rows.append(bench_horizon(N, args))
        print(f"N={N}: ours {fmt(rows[-1]['ours'])} | PPOPT {fmt(rows[-1]['ppopt'])}",
              file=sys.stderr, flush=True)
    print_table(rows, args)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(rows, indent=2, default=float))


if __name__ == "__main__":
    main()
