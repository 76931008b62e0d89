#!/usr/bin/env python3
"""Cost of the generated eMPC point location, in instructions per query (valgrind callgrind):
the binary search tree (fsmpc_<case>_empc_locate) against a linear scan over the same regions
(fsmpc_<case>_empc_locate_linear, compiled with -DFSMPC_ENABLE_TEST_API), on the same query
points, and the cost of the whole law evaluation (fsmpc_<case>_empc_evaluate: locate, u0, V).
The C package is compiled as generated: every .c file of it but example_main.c (the case's data
file and, since issue 10, the fixed runtime).

Partition used, in order of preference:
  1. --partition FILE (an empc_partition.json);
  2. artifacts/appendix_b/empc_partition.json when it exists (the real Appendix B eMPC);
  3. a double-integrator eMPC computed here with design/mpqp.py (one axis of Appendix B's eMPC:
     delta = 0.1 s, Q = I, R = 10, |u| <= --umax, state box (5 m, 1.5 m/s), horizon --horizon);
  4. a Voronoi partition (design/codegen_synth.py) if design/mpqp.py is not available.

Queries: --queries points drawn uniformly in the partition's bounding box and kept only when they
lie in the partition (so the linear scan does real work; outside points cost it the full scan),
plus a second run on raw box points (inside and outside). Everything is deterministic (--seed),
so the instruction counts are repeatable to the instruction.

    .venv/bin/python bench/bench_pointloc.py [--partition FILE] [--queries 2000] [--json OUT] [--label TEXT]

Last recorded result: bench/bench_pointloc.json.
"""
from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from design.codegen.stage import render  # noqa: E402
from design.codegen.bst import region_vertices  # noqa: E402

NAME = "bench"
DRIVER = r"""
#include <stdio.h>
#include <string.h>
#include "fsmpc_bench.h"
#include "queries.h"

int main(int argc, char **argv)
{
    long sum = 0;
    int32_t r, q;
    fsmpc_real u[2], cost;
    int linear = argc > 1 && strcmp(argv[1], "linear") == 0;
    int evaluate = argc > 1 && strcmp(argv[1], "evaluate") == 0;
    for (q = 0; q < N_QUERIES; ++q) {
        fsmpc_status st;
        if (evaluate) {
            st = fsmpc_bench_empc_evaluate(queries[q], u, &cost, &r);
            sum += (st == FSMPC_OK) ? (long)(1e6 * (double)u[0]) : 0;
            continue;
        }
        st = linear ? fsmpc_bench_empc_locate_linear(queries[q], &r) : fsmpc_bench_empc_locate(queries[q], &r);
        sum += (r < 0 ? 0L : (long)st * 1000003L) + r;      /* outside: status differs by version */
    }
    printf("%ld\n", sum);
    return 0;
}
"""


def double_integrator_partition(horizon, umax):
    from scipy.linalg import solve_discrete_are
    from design.mpqp.explorer import MPQPProblem, solve_mpqp
    d = 0.1
    A = np.array([[1, d], [0, 1.0]])
    B = np.array([[0], [d]])
    Q, R = np.eye(2), np.array([[10.0]])
    P = solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    Hx, hx = np.vstack([np.eye(2), -np.eye(2)]), np.array([5, 1.5, 5, 1.5])
    Hu, hu = np.array([[1.0], [-1.0]]), np.array([umax, umax])
    prob = MPQPProblem(A, B, Q, R, P, horizon, (Hx, hx), (Hu, hu), (np.vstack([Hx, K, -K]), np.r_[hx, umax, umax]))
    part = solve_mpqp(prob)
    return {"axes": "separable", **part.to_json()}


def load_partition(args):
    if args.partition:
        return json.loads(Path(args.partition).read_text()), args.partition
    real = ROOT / "artifacts/appendix_b/empc_partition.json"
    if real.exists():
        return json.loads(real.read_text()), "artifacts/appendix_b/empc_partition.json"
    try:
        t = time.time()
        part = double_integrator_partition(args.horizon, args.umax)
        return part, (f"double-integrator eMPC by design/mpqp.py (horizon {args.horizon}, |u| <= {args.umax}, "
                      f"{time.time() - t:.0f} s)")
    except ImportError:
        from design.codegen.synth import voronoi_partition
        return voronoi_partition(2, 1000, seed=args.seed), "Voronoi partition, 1000 cells"


def c_rows(X):
    return ",\n".join("    {" + ", ".join(repr(float(v)) for v in x) + "}" for x in X)


def callgrind(vg, exe, mode, func, workdir):
    out = workdir / f"callgrind.{mode}.out"
    subprocess.run([vg, "--tool=callgrind", f"--callgrind-out-file={out}", f"--toggle-collect={func}",
                    str(exe), mode], check=True, capture_output=True, text=True)
    text = out.read_text()
    m = re.search(r"^summary:\s+(\d+)", text, re.M) or re.search(r"^totals:\s+(\d+)", text, re.M)
    return int(m.group(1))


def measure(vg, cc, ctx_files, X, workdir, linear=True):
    nx = X.shape[1]
    for rel, text in ctx_files.items():
        (workdir / Path(rel).name).write_text(text)
    (workdir / "queries.h").write_text(f"#define N_QUERIES {len(X)}\nstatic const fsmpc_real queries[N_QUERIES][{nx}] = "
                                       f"{{\n{c_rows(X)}\n}};\n")
    (workdir / "driver.c").write_text(DRIVER)
    exe = workdir / "driver"
    package = sorted(str(workdir / Path(rel).name) for rel in ctx_files
                     if rel.endswith(".c") and not rel.endswith("example_main.c"))
    subprocess.run([cc, "-std=c99", "-O2", "-g", "-DFSMPC_ENABLE_TEST_API", "-I", str(workdir), "-o", str(exe),
                    str(workdir / "driver.c"), *package, "-lm"], check=True)
    sums = {m: subprocess.run([str(exe), m], check=True, capture_output=True, text=True).stdout.strip()
            for m in ("tree", "linear")}
    tree = callgrind(vg, exe, "tree", f"fsmpc_{NAME}_empc_locate", workdir)
    evaluate = callgrind(vg, exe, "evaluate", f"fsmpc_{NAME}_empc_evaluate", workdir)
    out = {"queries": len(X), "tree_instructions_per_query": tree / len(X),
           "evaluate_instructions_per_query": evaluate / len(X), "same_answers": sums["tree"] == sums["linear"]}
    if linear:
        lin = callgrind(vg, exe, "linear", f"fsmpc_{NAME}_empc_locate_linear", workdir)
        out.update(linear_instructions_per_query=lin / len(X), ratio_linear_over_tree=lin / tree)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--partition", help="empc_partition.json to measure")
    ap.add_argument("--queries", type=int, default=2000)
    ap.add_argument("--horizon", type=int, default=25, help="horizon of the fallback double-integrator eMPC")
    ap.add_argument("--umax", type=float, default=0.05, help="input bound of the fallback eMPC (m/s^2)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="also write the results to this file")
    ap.add_argument("--label", help="description of the partition recorded in the results (default: its source)")
    ap.add_argument("--no-linear", action="store_true", help="skip the (slow) callgrind run of the linear scan")
    args = ap.parse_args(argv)
    vg, cc = shutil.which("valgrind"), shutil.which("cc")
    if vg is None or cc is None:
        sys.exit("bench_pointloc: needs valgrind and cc on PATH")
    part, source = load_partition(args)
    source = args.label or source
    orbit = json.loads((ROOT / "artifacts/appendix_b/virtual_fault.json").read_text())
    part = {**part, "provenance": orbit["provenance"]}
    t = time.time()
    files, ctx = render(NAME, "double", {"orbit": orbit, "empc": part})
    build_s = time.time() - t
    em = ctx["empc"]
    regs = [(np.array(r["A"]), np.array(r["b"])) for r in part["regions"]]
    A = np.vstack([a for a, _ in regs])
    b = np.concatenate([bb for _, bb in regs])
    starts = np.cumsum([0] + [len(bb) for _, bb in regs[:-1]])
    verts = np.vstack([region_vertices(a, bb, 1.0) for a, bb in regs])
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    rng = np.random.default_rng(args.seed)
    inside, raw = [], rng.uniform(lo, hi, (args.queries, len(lo)))
    while len(inside) < args.queries:          # in blocks: (points x rows) stays ~ 100 MB
        X = rng.uniform(lo, hi, (max(1, min(1000, 10_000_000 // len(b))), len(lo)))
        m = np.maximum.reduceat(X @ A.T - b, starts, axis=1).min(axis=1)
        inside.extend(X[m <= 0])
    inside = np.array(inside[:args.queries])
    result = {"partition": source, "regions": em["n_regions"], "rows": em["n_rows"],
              "tree": {"nodes": len(em["node_d"]), "leaves": len(em["tree"]["leaves"]),
                       "max_depth": em["tree"]["depth"], "build_s": round(build_s, 1),
                       "max_leaf_regions": max(len(x) for x in em["tree"]["leaves"])},
              "compiler": "cc -O2", "tool": "valgrind --tool=callgrind, instructions (Ir) inside the locate function"}
    with tempfile.TemporaryDirectory() as tmp:
        result["inside_partition"] = measure(vg, cc, files, inside, Path(tmp), not args.no_linear)
        result["bounding_box"] = measure(vg, cc, files, raw, Path(tmp), not args.no_linear)
    print(json.dumps(result, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    return 0 if all(result[k]["same_answers"] for k in ("inside_partition", "bounding_box")) else 1


if __name__ == "__main__":
    sys.exit(main())
