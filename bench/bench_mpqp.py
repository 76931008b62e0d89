"""Benchmark: our mpQP solver against a baseline revision of it, same run, same machine.

    .venv/bin/python bench/bench_mpqp.py [--baseline REV] [--horizons 50,89] [--umax U] [--json OUT]

The baseline is the solver of git revision REV (default: 5afeb16, the solver at the start of issue
11 item 2's fourth round, with issue 14's kernel-independent algebra; 91f6cb4 is the solver before
issue 11, whose region data differ by that accuracy fix, so the comparison fails there),
extracted with `git archive` into a temporary directory. Each solve runs in its own process
(one BLAS thread), baseline and ours alternating per horizon, on Appendix B's one-axis eMPC
(design.mpqp_problems.one_axis_problem) with the input bound of appendix_b_long's cylinder.
Printed per horizon: wall and CPU seconds of both, the ratios, the peak memory (max RSS) of both
solving processes, and the partition comparison:
region count, identical active sets, the largest difference of the region data (A, b, F, g, H, f,
c) after matching regions by active set, and the largest |u0 - u0_base| at sampled states
(env EMPC_BENCH_SAMPLES, default 2000). Exit status 1 when the partitions differ. --json writes
the figures (per horizon: CPU and wall seconds of both, regions, comparison) for
bench/bench_summary.py.
"""
from __future__ import annotations

import argparse
import json
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
BASELINE = "5afeb16"
UMAX = 0.0581454369664313      # appendix_b_long's polygon half side (the cylinder of its kappa2.json)
KEYS = ("A", "b", "F", "g", "H", "f", "c")


def worker(N, umax, out):
    """Solve and pickle the partition (runs with PYTHONPATH at the solver under test)."""
    import time
    try:                                   # the package layout of issue 15
        from design.mpqp.explorer import solve_mpqp
        from design.mpqp.problems import one_axis_problem
    except ImportError:                    # the flat layout of the baseline commit
        from design.mpqp import solve_mpqp
        from design.mpqp_problems import one_axis_problem
    problem = one_axis_problem(N, u_max=umax)
    w, c = time.perf_counter(), time.process_time()
    part = solve_mpqp(problem)
    w, c = time.perf_counter() - w, time.process_time() - c
    regions = [{k: np.asarray(getattr(r, k), float) for k in KEYS} | {"active": r.active_set}
               for r in part.regions]
    import resource
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0      # kB on Linux
    with open(out, "wb") as fh:
        pickle.dump({"regions": regions, "wall": w, "cpu": c, "stats": part.stats, "rss_mb": rss}, fh)


def run(src, N, umax, tmp, tag):
    out = Path(tmp) / f"{tag}_{N}.pkl"
    env = {**os.environ, "PYTHONPATH": str(src), "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", str(N), str(umax),
                    str(out)], check=True, env=env, cwd=str(src))
    with open(out, "rb") as fh:
        return pickle.load(fh)


def u0_at(regions, X):
    """u0 at the rows of X by the deepest region (nan outside)."""
    A = np.vstack([r["A"] for r in regions])
    b = np.concatenate([r["b"] for r in regions])
    starts = np.cumsum([0] + [len(r["b"]) for r in regions[:-1]])
    out = np.full(len(X), np.nan)
    for k, x in enumerate(X):
        m = np.maximum.reduceat(A @ x - b, starts)
        i = int(np.argmin(m))
        if m[i] <= 1e-9:
            out[k] = float((regions[i]["F"] @ x + regions[i]["g"])[0])
    return out


def compare(base, ours, samples, seed=0):
    """Partition comparison (see module docstring)."""
    rb = {r["active"]: r for r in base["regions"]}
    ro = {r["active"]: r for r in ours["regions"]}
    same = set(rb) == set(ro)
    diff = 0.0
    for S in set(rb) & set(ro):
        for k in KEYS:
            a, b = rb[S][k], ro[S][k]
            diff = max(diff, np.inf if a.shape != b.shape else float(np.max(np.abs(a - b), initial=0)))
    X = np.random.default_rng(seed).uniform([-5.0, -1.5], [5.0, 1.5], size=(samples, 2))
    ub, uo = u0_at(base["regions"], X), u0_at(ours["regions"], X)
    covered_same = bool(np.array_equal(np.isnan(ub), np.isnan(uo)))
    law = float(np.nanmax(np.abs(ub - uo))) if covered_same else np.inf
    return {"regions": (len(rb), len(ro)), "same_active_sets": same, "data_diff": diff,
            "law_diff": law, "covered_same": covered_same}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worker", nargs=3)
    ap.add_argument("--baseline", default=BASELINE)
    ap.add_argument("--horizons", default=os.environ.get("MPQP_BENCH_HORIZONS", "50,89"))
    ap.add_argument("--umax", type=float, default=UMAX)
    ap.add_argument("--samples", type=int, default=int(os.environ.get("EMPC_BENCH_SAMPLES", "2000")))
    ap.add_argument("--json", default=None, help="also write the figures to this file")
    args = ap.parse_args(argv)
    if args.worker:
        worker(int(args.worker[0]), float(args.worker[1]), args.worker[2])
        return 0
    ok, records = True, []
    with tempfile.TemporaryDirectory() as tmp:
        base_src = Path(tmp) / "baseline"
        base_src.mkdir()
        tar = subprocess.run(["git", "-C", str(ROOT), "archive", args.baseline, "design"],
                             check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(base_src)], input=tar, check=True)
        print(f"one-axis eMPC, u_max = {args.umax!r}; baseline = solver at {args.baseline}; "
              f"times in s (wall / CPU of the solving process)")
        for N in (int(h) for h in args.horizons.split(",")):
            b = run(base_src, N, args.umax, tmp, "base")
            o = run(ROOT, N, args.umax, tmp, "ours")
            c = compare(b, o, args.samples)
            ok &= c["same_active_sets"] and c["data_diff"] <= 1e-9 * 1e3 and c["covered_same"]
            print(f"N = {N:3d}: baseline {b['wall']:7.2f} / {b['cpu']:7.2f}   ours {o['wall']:7.2f} / "
                  f"{o['cpu']:7.2f}   speed-up {b['wall'] / o['wall']:5.2f}x wall, "
                  f"{b['cpu'] / o['cpu']:5.2f}x CPU; max RSS {b.get('rss_mb', float('nan')):.0f} / "
                  f"{o['rss_mb']:.0f} MB", flush=True)
            print(f"         regions {c['regions'][0]} / {c['regions'][1]}, same active sets: "
                  f"{c['same_active_sets']}, max region-data difference {c['data_diff']:.2e}, "
                  f"max |u0 - u0_base| at {args.samples} states {c['law_diff']:.2e}, "
                  f"same coverage: {c['covered_same']}", flush=True)
            print(f"         ours: {o['stats']}", flush=True)
            records.append({"N": N, "baseline": args.baseline, "base_cpu": b["cpu"], "ours_cpu": o["cpu"],
                            "base_wall": b["wall"], "ours_wall": o["wall"], "regions": c["regions"],
                            "same_partition": bool(c["same_active_sets"] and c["data_diff"] <= 1e-6
                                                   and c["covered_same"]),
                            "data_diff": c["data_diff"], "law_diff": c["law_diff"]})
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(records, indent=2))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
