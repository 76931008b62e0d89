#!/usr/bin/env python3
"""Step time of the NMPC (5.12) in C (templates/runtime/fsmpc_nmpc*.c, through ctypes) against
Python + casadi + IPOPT (design/sim/nmpc.py), on the same states, in one run (issue 12).

States: the closed-loop states of a committed Python simulation (artifacts/<case>/sim/<run>/log.csv),
replayed in order through both controllers, each warm-started from its own previous plan (the
first state solves cold), the two controllers in turn at every state (alternating which goes
first), so that a slow phase of the loaded machine falls on both. Wall-clock per call
(perf_counter around the Python call; ctypes overhead included for C), the smallest of --repeats
calls from the same warm start: median,
worst, ratio; the worst C step against delta = 0.1 s; the same for the process CPU time (which
does not count waiting for a core: on a machine shared by several jobs the wall-clock worst case
is mostly preemption).
Instructions per step (valgrind callgrind, fsmpc_nmpc_step_d only, a C driver compiled with -O2 on
the case's generated data, repeatable to the instruction) and the work-array size in bytes.

    .venv/bin/python bench/bench_nmpc.py [--runs appendix_b/k1_point_inside ...] [--json OUT]

The machine may be loaded by other jobs: wall-clock numbers are indicative, the ratio is
measured in one run, the instruction counts are exact.
"""
import argparse
import copy
import csv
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

from design.case import load_case  # noqa: E402
from design.codegen.nmpc import nmpc_files, runtime_files  # noqa: E402
from design.codegen.stage import environment  # noqa: E402
from design.sim.controllers import build_controller  # noqa: E402
from design.sim.nmpc_c import CNMPC, STRICT, types_header  # noqa: E402
from design.sim.references import CircleReference  # noqa: E402
from design.orbit.artifact import read_orbit  # noqa: E402

RUNS = ("appendix_b/k1_point_inside", "appendix_b/k1_circle", "appendix_b_long/k2_point",
        "appendix_b_long/k2_circle_inside")
DRIVER = r"""
#include <stdio.h>
#include "%(p)s_nmpc.h"
#include "states.h"

static %(p)s_%(key)s_workspace ws;

int main(void)
{
    int k, bad = 0;
    for (k = 0; k < N_STATES; ++k) {
        fsmpc_real F[3];
        fsmpc_nmpc_info info;
        if (%(p)s_%(key)s_step(states[k], accs[k], &ws, F, &info) != FSMPC_OK || info.source != 0) {
            ++bad;
        }
    }
    printf("%%d\n", bad);
    return 0;
}
"""


def replay_states(case, run):
    """(e per step, chi'' over the horizon per step) of a committed simulation log."""
    folder = ROOT / "artifacts" / case.name / "sim" / run
    metrics = json.loads((folder / "metrics.json").read_text())
    rows = [r for r in csv.DictReader(open(folder / "log.csv")) if r.get("status")]
    E = np.array([[float(r[k]) for k in ("e1", "e2", "e3", "e4", "e5", "alpha")] for r in rows])
    N, delta = metrics["horizon"], metrics["delta"]
    ref = metrics["reference"]
    if ref["kind"] == "circle":
        circ = CircleReference(radius=ref["radius"], period=ref["period"])
        acc = lambda t: circ(t)[2]
    else:
        acc = lambda t: np.zeros(2)
    A = np.array([[acc(float(r["t"]) + j * delta) for j in range(N)] for r in rows])
    return E, A


def _state(nmpc):
    """Everything a step changes (to repeat a step from the same warm start)."""
    if isinstance(nmpc, CNMPC):
        return (nmpc.rt.work.copy(), nmpc.rt.mem.has_plan, nmpc.rt.mem.plan_age, nmpc.fallback_steps)
    return copy.deepcopy((nmpc.prev, nmpc.prev_raw, nmpc.plan_age, nmpc.fallback_steps))


def _restore(nmpc, st):
    if isinstance(nmpc, CNMPC):
        nmpc.rt.work[:] = st[0]
        nmpc.rt.mem.has_plan, nmpc.rt.mem.plan_age, nmpc.fallback_steps = st[1:]
    else:
        nmpc.prev, nmpc.prev_raw, nmpc.plan_age, nmpc.fallback_steps = copy.deepcopy(st)


def time_step(nmpc, k, e, a, repeats):
    """One step: the smallest wall-clock and the smallest process CPU time of ``repeats`` calls
    from the same warm start (the smallest is the least disturbed by other jobs on the machine;
    CPU time does not count the time the process waits for a core); (wall s, CPU s, iterations)."""
    best, best_cpu, it = np.inf, np.inf, 0
    for r in range(repeats):
        st = _state(nmpc) if r + 1 < repeats else None
        c0, t0 = time.process_time(), time.perf_counter()
        it = nmpc.start(e, a).iterations if k == 0 else nmpc.step(e, a)[3]
        best = min(best, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
        if st is not None:
            _restore(nmpc, st)
    return best, best_cpu, it


def time_controllers(nmpcs, E, A, repeats):
    """Per step, both controllers in turn (the order alternating from state to state), so that a
    slow phase of a loaded machine falls on both sides; per controller (wall, CPU, iterations)."""
    out = [([], [], []) for _ in nmpcs]
    for k, (e, a) in enumerate(zip(E, A)):
        order = range(len(nmpcs)) if k % 2 == 0 else reversed(range(len(nmpcs)))
        for i in order:
            for lst, v in zip(out[i], time_step(nmpcs[i], k, e, a, repeats)):
                lst.append(v)
    return [tuple(np.array(v) for v in o) for o in out]


def callgrind(case, kind, run, E, A, tmp):
    """Instructions per fsmpc_nmpc_step call of the compiled C on the same states."""
    if shutil.which("valgrind") is None:
        return None
    key = {"k1": "kappa1", "k2": "kappa2"}[kind]
    folder = ROOT / "artifacts" / case.name
    up = {"orbit": json.loads((folder / "virtual_fault.json").read_text())}
    up[key] = json.loads((folder / f"{key}.json").read_text())
    if up[key]["terminal_cost"].get("kind") == "empc_closed_loop_cost":    # READINGS N9: the case's law table
        up["empc"] = json.loads((folder / "empc_partition.json").read_text())
    files, _ = nmpc_files(case, up, "double", environment())
    files.update(runtime_files())
    from design.codegen.stage import render, runtime_files as case_runtime
    files.update(case_runtime())                # fsmpc_runtime.h, fsmpc_empc.c (point location)
    if "empc" in up:
        files.update(render(case.name, "double", up)[0])
    files.pop("c/example_main.c", None)
    cdir = Path(tmp) / f"{case.name}_{run}"
    cdir.mkdir(parents=True)
    for name, text in files.items():
        (cdir / Path(name).name).write_text(text)
    shutil.copy(types_header(), cdir / "fsmpc_types.h")
    fmt = lambda v: repr(float(v))
    states = ",\n".join("{" + ", ".join(fmt(v) for v in e) + "}" for e in E)
    accs = ",\n".join("{" + ", ".join(fmt(v) for v in a.ravel()) + "}" for a in A)
    (cdir / "states.h").write_text(f"#define N_STATES {len(E)}\nstatic const fsmpc_real states[{len(E)}][6] = "
                                   f"{{\n{states}\n}};\nstatic const fsmpc_real accs[{len(E)}][{A[0].size}] = "
                                   f"{{\n{accs}\n}};\n")
    (cdir / "driver.c").write_text(DRIVER % {"p": f"fsmpc_{case.name}", "key": key})
    srcs = ["driver.c"] + sorted(p.name for p in cdir.glob("fsmpc_*.c"))
    subprocess.run(["cc", *STRICT, "-O2", "-o", "driver", *srcs, "-lm"], cwd=cdir, check=True)
    r = subprocess.run(["valgrind", "--tool=callgrind", "--callgrind-out-file=cg.out.%p",
                        "--toggle-collect=fsmpc_nmpc_step_d", "--dump-after=fsmpc_nmpc_step_d", "./driver"],
                       cwd=cdir, capture_output=True, text=True, check=True)
    bad = int(r.stdout.strip())
    per = []                                   # one dump per call of fsmpc_nmpc_step
    for f in cdir.glob("cg.out.*"):
        m = re.search(r"^(?:summary|totals):\s+(\d+)", f.read_text(), re.M)
        if m and int(m.group(1)) > 0:
            per.append(int(m.group(1)))
    per = np.array(sorted(per))
    return {"instructions_per_step_median": float(np.median(per)), "instructions_per_step_max": int(per.max()),
            "instructions_per_step_mean": float(per.mean()), "steps": len(E), "dumps": len(per),
            "steps_not_solved": bad}


def bench_run(spec, tmp, repeats):
    case_name, run = spec.split("/")
    case = load_case(ROOT / "design" / "cases" / f"{case_name}.yaml")
    kind = run.split("_")[0]
    folder = ROOT / "artifacts" / case.name
    orbit = read_orbit(folder, case)
    E, A = replay_states(case, run)
    py = build_controller(kind, case, orbit, folder)[0].nmpc
    c = CNMPC(py.d)
    (tp, cp, ip), (tc, cc, ic) = time_controllers((py, c), E, A, repeats)
    delta = case.tuning.delta
    res = {"run": spec, "steps": len(E), "horizon": py.d.horizon, "repeats": repeats,
           "python_ipopt": {"median_s": float(np.median(tp)), "worst_s": float(tp.max()),
                            "cpu_median_s": float(np.median(cp)), "cpu_worst_s": float(cp.max()),
                            "iterations_median": float(np.median(ip)), "iterations_max": int(ip.max())},
           "c": {"median_s": float(np.median(tc)), "worst_s": float(tc.max()),
                 "cpu_median_s": float(np.median(cc)), "cpu_worst_s": float(cc.max()),
                 "iterations_median": float(np.median(ic)), "iterations_max": int(ic.max()),
                 "fallback_steps": int(c.fallback_steps),
                 "work_bytes": int(c.rt.n_work * 8), "memory_bytes": 8},
           "speedup_median": float(np.median(tp) / np.median(tc)),
           "speedup_worst": float(tp.max() / tc.max()),
           "speedup_cpu_median": float(np.median(cp) / np.median(cc)),
           "c_worst_margin_to_delta": float(delta / tc.max()),
           "c_worst_cpu_margin_to_delta": float(delta / cc.max())}
    res["c"]["callgrind"] = callgrind(case, kind, run, E, A, tmp)
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", nargs="+", default=list(RUNS), help="case/run of artifacts/<case>/sim/<run>")
    ap.add_argument("--json", help="write the results to this file")
    ap.add_argument("--repeats", type=int, default=3, help="calls per step from the same warm start (min taken)")
    args = ap.parse_args(argv)
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for spec in args.runs:
            r = bench_run(spec, tmp, args.repeats)
            out.append(r)
            cg = r["c"]["callgrind"]
            print(f"{spec}: {r['steps']} states; median C {r['c']['median_s'] * 1e3:.3f} ms vs Python+IPOPT "
                  f"{r['python_ipopt']['median_s'] * 1e3:.3f} ms ({r['speedup_median']:.1f}x); worst C "
                  f"{r['c']['worst_s'] * 1e3:.3f} ms vs {r['python_ipopt']['worst_s'] * 1e3:.3f} ms "
                  f"(delta / worst C = {r['c_worst_margin_to_delta']:.0f}x); CPU: median C "
                  f"{r['c']['cpu_median_s'] * 1e3:.3f} ms vs {r['python_ipopt']['cpu_median_s'] * 1e3:.3f} ms "
                  f"({r['speedup_cpu_median']:.1f}x), worst C {r['c']['cpu_worst_s'] * 1e3:.3f} ms (delta / worst = "
                  f"{r['c_worst_cpu_margin_to_delta']:.0f}x); work {r['c']['work_bytes']} B; "
                  + (f"callgrind Ir/step median {cg['instructions_per_step_median']:.0f}, max "
                     f"{cg['instructions_per_step_max']}" if cg else "no valgrind"))
    text = json.dumps({"machine_dependent": "wall-clock times (loaded machine); callgrind counts are exact",
                       "results": out}, indent=1)
    if args.json:
        Path(args.json).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
