#!/usr/bin/env python3
"""Cost of the eMPC point location in instructions per query (valgrind callgrind, repeatable to
the instruction under any load) and its compiled size (`size`, gcc -O2), the law table of
issue 14 (fsmpc_<case>_empc_locate / _evaluate of a generated package) against the region-tree
package of commit 91f6cb4 (`git archive 91f6cb4 artifacts/<case>/c`, the pre-issue-10 baseline of
issue 10's +10 % budget) in the same run, on the same queries.

    .venv/bin/python bench/bench_pointloc.py --package DIR [--case appendix_b] [--baseline 91f6cb4]
                                             [--queries 2000] [--seed 0] [--json OUT]

DIR is a generated package (OUT/<case>/c of `pipeline.py run`); the case's partition is read from
DIR/../empc_partition.json (query points: --queries uniform in the partition's bounding box kept
when inside a region, and --queries raw box points). "worst" is the query of the deepest tree walk
(design/empc/law_tree.py walk on the package's tables), measured alone. Last record:
bench/bench_pointloc_issue15.json (runtime version 5).
"""
from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


DRIVER = r"""
#include <stdio.h>
#include <string.h>
#include "fsmpc_CASE.h"
#include "queries.h"

int main(int argc, char **argv)
{
    long sum = 0;
    int32_t r, q;
    fsmpc_real u[2], cost;
    int evaluate = argc > 1 && strcmp(argv[1], "evaluate") == 0;
    (void)cost;
    for (q = 0; q < N_QUERIES; ++q) {
        fsmpc_status st;
        if (evaluate) {
            st = fsmpc_CASE_empc_evaluate(queries[q], u COST_ARG, &r);
            sum += (st == FSMPC_OK) ? (long)(1e6 * (double)u[0]) : 0;
            continue;
        }
        st = fsmpc_CASE_empc_locate(queries[q], &r);
        sum += (long)st + (r < 0);
    }
    printf("%ld\n", sum);
    return 0;
}
"""


def callgrind(vg, exe, mode, func, workdir):
    out = workdir / f"callgrind.{mode}.out"
    subprocess.run([vg, "--tool=callgrind", f"--callgrind-out-file={out}", f"--toggle-collect={func}",
                    str(exe), mode], check=True, capture_output=True, text=True)
    m = re.search(r"^(?:summary|totals):\s+(\d+)", out.read_text(), re.M)
    return int(m.group(1))


def sizes(cc, pkg, case, work, render_float=None):
    """`size` text+data+bss (bytes) of the case data object and of the runtime's eMPC object (the
    baseline has no runtime: its one case file holds everything), gcc -O2; the float package is
    rendered from the same JSON by ``render_float`` (the baseline: double only)."""
    out = {}
    for prec in ("double", "float"):
        src_dir = pkg
        if prec == "float":
            if render_float is None:
                continue
            src_dir = work / "float_pkg"
            src_dir.mkdir(parents=True, exist_ok=True)
            for rel, text in render_float().items():
                (src_dir / Path(rel).name).write_text(text)
        objs = {}
        for src in [f for f in (f"fsmpc_{case}.c", "fsmpc_empc.c") if (src_dir / f).exists()]:
            o = work / f"{prec}_{src}.o"
            subprocess.run([cc, "-std=c99", "-O2", f"-DFSMPC_REAL_IS_FLOAT={int(prec == 'float')}",
                            "-I", str(src_dir), "-c", "-o", str(o), str(src_dir / src)], check=True)
            line = subprocess.run(["size", str(o)], check=True, capture_output=True, text=True).stdout.splitlines()[1]
            text, data, bss = (int(v) for v in line.split()[:3])
            objs[src] = text + data + bss
        out[prec] = dict(objs, total=sum(objs.values()))
    return out


def measure(vg, cc, pkg, case, X, work, cost_arg):
    work.mkdir(parents=True, exist_ok=True)
    nx = X.shape[1]
    rows = ",\n".join("    {" + ", ".join(repr(float(v)) for v in x) + "}" for x in X)
    (work / "queries.h").write_text(f"#define N_QUERIES {len(X)}\nstatic const fsmpc_real queries[N_QUERIES][{nx}] = "
                                    f"{{\n{rows}\n}};\n")
    (work / "driver.c").write_text(DRIVER.replace("CASE", case).replace("COST_ARG", cost_arg))
    srcs = sorted(str(p) for p in pkg.glob("fsmpc_*.c") if "nmpc" not in p.name)
    exe = work / "driver"
    subprocess.run([cc, "-std=c99", "-O2", "-g", "-I", str(pkg), "-I", str(work), "-o", str(exe),
                    str(work / "driver.c"), *srcs, "-lm"], check=True)
    answer = subprocess.run([str(exe), "evaluate"], check=True, capture_output=True, text=True).stdout.strip()
    return {"queries": len(X), "locate_Ir": callgrind(vg, exe, "locate", f"fsmpc_{case}_empc_locate", work) / len(X),
            "evaluate_Ir": callgrind(vg, exe, "evaluate", f"fsmpc_{case}_empc_evaluate", work) / len(X),
            "answer": answer}


def queries(part, n, seed):
    """n states inside the feasible set (the law table's walk finds a law) and n raw ones, uniform
    in the tree's root box (the law partition stores no regions, design/empc/artifact.py), in the
    states of the case: a normalized table's box times its scale_a (design/empc/laws.py scaled_table)."""
    from design.empc.laws import scaled_table, table_evaluate
    table = scaled_table(part.table)
    tree = table["tree"]
    lo, hi = np.asarray(tree["box_lo"]), np.asarray(tree["box_hi"])
    rng = np.random.default_rng(seed)
    inside, raw = [], rng.uniform(lo, hi, (n, len(lo)))
    while len(inside) < n:
        X = rng.uniform(lo, hi, (1000, len(lo)))
        inside.extend(X[table_evaluate(table, X)[0] >= 0])
    return np.array(inside[:n]), raw


def deepest(pkg_json, X):
    """Index of the query with the longest walk in the law tree (tables of codegen.json's context)."""
    from design.codegen.inputs import empc_context
    from design.empc.laws import scaled_table
    ctx = empc_context(pkg_json["partition"], "double")
    tree, depth = scaled_table(ctx["table"])["tree"], np.zeros(len(X), int)
    ref = np.full(len(X), tree["root"])
    H, d = np.asarray(tree["planes_h"]), np.asarray(tree["planes_d"])
    plane, left, right = (np.asarray(tree[k]) for k in ("node_plane", "node_left", "node_right"))
    inbox = np.all((X >= tree["box_lo"]) & (X <= tree["box_hi"]), axis=1)
    ref[~inbox] = -1
    for _ in range(tree["depth"]):
        act = ref >= 0
        depth += act
        j = plane[ref[act]]
        s = np.einsum("kj,kj->k", H[j], X[act]) - d[j]
        ref[act] = np.where(s <= 0, left[ref[act]], right[ref[act]])
    return int(np.argmax(depth)), int(depth.max()), float(depth.mean())


def render_float(folder, case):
    """The case package rendered in float from the JSON of ``folder`` (design/codegen/stage.py)."""
    from design.codegen.stage import render
    up = {k: json.loads((folder / f).read_text()) for k, f in
          (("orbit", "virtual_fault.json"), ("kappa1", "kappa1.json"), ("kappa2", "kappa2.json"),
           ("empc", "empc_partition.json"))}
    return render(case, "float", up)[0]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--package", required=True, help="generated C package (OUT/<case>/c)")
    ap.add_argument("--case", default="appendix_b")
    ap.add_argument("--baseline", default="91f6cb4", help="commit whose artifacts/<case>/c is the baseline ('' none)")
    ap.add_argument("--queries", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="also write the results to this file")
    args = ap.parse_args(argv)
    vg, cc = shutil.which("valgrind"), shutil.which("cc")
    if vg is None or cc is None:
        sys.exit("bench_pointloc: needs valgrind and cc on PATH")
    pkg = Path(args.package).resolve()
    from design.empc.artifact import load_empc_partition
    part = load_empc_partition(pkg.parent / "empc_partition.json")
    inside, raw = queries(part, args.queries, args.seed)
    k, dmax, dmean = deepest({"partition": part}, inside)
    result = {"case": args.case, "regions": part.n_regions,
              "compiler": "cc -O2 (gcc)", "tool": "valgrind --tool=callgrind, Ir inside the function per query",
              "law_tree_depth": {"max_over_inside_queries": dmax, "mean_over_inside_queries": round(dmean, 2)}}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        pkgs = {"law_table": (pkg, "")}          # evaluate(x, u, law) since the cost argument went
        if args.baseline:
            base = tmp / "base"
            base.mkdir()
            tar = subprocess.run(["git", "-C", str(ROOT), "archive", args.baseline, f"artifacts/{args.case}/c"],
                                 check=True, capture_output=True).stdout
            subprocess.run(["tar", "-x", "-C", str(base)], input=tar, check=True)
            pkgs[f"baseline_{args.baseline}"] = (base / "artifacts" / args.case / "c", ", &cost")
        for name, (p, cost) in pkgs.items():
            r = {"inside_partition": measure(vg, cc, p, args.case, inside, tmp / name / "in", cost),
                 "bounding_box": measure(vg, cc, p, args.case, raw, tmp / name / "box", cost),
                 "deepest_query": measure(vg, cc, p, args.case, inside[k:k + 1], tmp / name / "deep", cost),
                 "size_bytes": sizes(cc, p, args.case, tmp / name,
                                     (lambda: render_float(pkg.parent, args.case)) if name == "law_table" else None)}
            result[name] = r
        if args.baseline:
            b, n = result[f"baseline_{args.baseline}"], result["law_table"]
            result["ratio_law_table_over_baseline"] = {
                s: {m: n[s][m] / b[s][m] for m in ("locate_Ir", "evaluate_Ir")} for s in ("inside_partition", "bounding_box")}
    print(json.dumps(result, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
