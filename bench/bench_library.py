#!/usr/bin/env python3
"""Fault library budgets (issue 13): compiled size of a library's C package (all entries, the
runtime and the library data; `size` of -O2 objects, text + data) and the cost of the dispatch in
instructions (valgrind callgrind, repeatable on a loaded machine): fsmpc_lib_dispatch per call
(inclusive), and the controllers through the dispatch (isometry in and out) per call.

    .venv/bin/python bench/bench_library.py [--library artifacts/kth_freeflyer] [--reps 20] [--json OUT]

The library folder must hold library.json and library/ (run `pipeline.py library` first).
Last recorded result: bench/bench_library.json.
"""
import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from design.codegen.library import package_defines, write_library_c  # noqa: E402
from design.codegen.stage import RUNTIME_SOURCES  # noqa: E402
from design.scenarios.robot import load_robot  # noqa: E402

FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic"]


def run(cmd):
    res = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
    if res.returncode != 0:
        sys.exit(f"failed: {' '.join(map(str, cmd))}\n{res.stderr}")
    return res


def compile_package(folder, out):
    lib = folder / "library"
    data = json.loads((folder / "library.json").read_text())
    robot = load_robot(lib / "robot.yaml")
    if not (lib / "c" / "fsmpc_library.c").exists():
        write_library_c(data, lib, robot)
    cdir = lib / "c"
    entry_dirs = sorted(p.parent for p in lib.glob("entries/*/c/codegen.json"))
    inc = ["-I", cdir] + [a for d in entry_dirs for a in ("-I", d)] + package_defines(cdir)   # shared tables
    objs, sizes = [], {}
    for src in [cdir / f for f in RUNTIME_SOURCES] + [cdir / "fsmpc_library.c", cdir / f"fsmpc_{robot.name}_library.c"] + \
            [d / f"fsmpc_{d.parent.name}.c" for d in entry_dirs]:
        obj = out / (src.stem + ".o")
        run(["cc", *FLAGS, *inc, "-c", "-o", obj, src])
        text, dat, bss = (int(v) for v in run(["size", obj]).stdout.splitlines()[1].split()[:3])
        sizes[src.stem] = text + dat
        objs.append(obj)
    return data, robot, inc, objs, sizes


def callgrind(robot, inc, objs, out, reps):
    exe = out / "dispatch_main"
    run(["cc", *FLAGS, "-g", f"-DREPS={reps}u", f"-DLIB=fsmpc_{robot.name}_library", *inc, "-o", exe,
         ROOT / "bench" / "library_dispatch_main.c", *objs, "-lm"])
    cg = out / "callgrind.out"
    run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={cg}", exe])
    ann = run(["callgrind_annotate", "--inclusive=yes", str(cg)]).stdout
    per = {}
    for fn in ("fsmpc_lib_dispatch", "fsmpc_lib_kappa_fb", "fsmpc_lib_empc_terminal"):
        m = re.search(r"^\s*([\d,]+)\s.*\b" + fn + r"\b", ann, re.M)
        per[fn] = int(m.group(1).replace(",", "")) if m else None
    return per


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--library", default=str(ROOT / "artifacts" / "kth_freeflyer"))
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--json")
    args = ap.parse_args()
    for tool in ("cc", "size", "valgrind", "callgrind_annotate"):
        if shutil.which(tool) is None:
            sys.exit(f"{tool} is not on PATH")
    folder = Path(args.library)
    with tempfile.TemporaryDirectory() as tmp:
        data, robot, inc, objs, sizes = compile_package(folder, Path(tmp))
        ir = callgrind(robot, inc, objs, Path(tmp), args.reps)
    rows = data["scenarios"]
    micro = sum(len(e["member_scenarios"]) for e in data["entries"] if e["kind"] == "micro_orbit")
    result = {"robot": robot.name, "max_failures": data["max_failures"], "scenarios": rows,
              "entries_micro_orbit": data["kinds"]["micro_orbit"]["classes"],
              "compiled_bytes_total": sum(sizes.values()), "compiled_bytes": sizes,
              "dispatch_ir_per_call": ir["fsmpc_lib_dispatch"] / (rows * args.reps) if ir["fsmpc_lib_dispatch"] else None,
              "kappa_fb_ir_per_call": ir["fsmpc_lib_kappa_fb"] / micro if ir["fsmpc_lib_kappa_fb"] else None,
              "empc_terminal_ir_per_call": ir["fsmpc_lib_empc_terminal"] / micro if ir["fsmpc_lib_empc_terminal"] else None,
              "flags": FLAGS}
    print(json.dumps(result, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
