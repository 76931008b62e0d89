#!/usr/bin/env python3
"""Command line of the fail-safe micro-orbiting toolchain.

Stages (each reads the previous stages' JSON in the case's artifact folder, so any
stage can be rerun or cached by make):

  orbit     scenario, fault case, virtual fault, micro-orbit, kappa_fb, allocator
  kappa1    terminal ingredients of kappa1 and their certificate
  kappa2    cylinder partition, explicit MPC partition, terminal ingredients of kappa2
  codegen   C code rendered from the JSON artifacts

Exit status: 0 ok, 1 check found drift, 2 bad input or failed design, 3 a
simulation start outside the controller's feasible set.
"""

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))
from design.errors import DesignError, InputError  # noqa: E402
DEFAULT_OUT = ROOT / "artifacts"


def _stages():
    """Stage registry: name -> (function(case, upstream) -> {file: json}, upstream names)."""
    from design.codegen.stage import codegen_stage
    from design.kappa1.stage import kappa1_stage
    from design.kappa2.stage import kappa2_stage
    from design.orbit.stage import orbit_stage
    from design.report.terminal_sets import plots_stage
    stages = {
        "orbit": (lambda case, up: {"virtual_fault.json": orbit_stage(case)}, ()),
        "kappa1": (kappa1_stage, ("orbit",)),
        "kappa2": (lambda case, up: kappa2_stage(case, up, progress=_progress), ("orbit",)),
        "plots": (plots_stage, ("kappa1", "kappa2")),
        "codegen": (codegen_stage, ("orbit", "kappa1", "kappa2", "empc")),
    }
    return stages


def _progress(message):
    print(f"  {message}", file=sys.stderr, flush=True)


STAGE_FILES = {"orbit": "virtual_fault.json", "kappa1": "kappa1.json", "kappa2": "kappa2.json",
               "empc": "empc_partition.json", "plots": "terminal_sets.png", "codegen": "c/codegen.json"}
JSON_STAGES = ("orbit", "kappa1", "kappa2", "codegen")
OPTIONAL_UPSTREAM = {"plots": ("kappa2",), "codegen": ("kappa1", "kappa2", "empc")}


def cmd_scenarios(args):
    from design.artifacts import dumps, write_json
    from design.scenarios.robot import load_robot
    from design.scenarios.table import format_table, scenario_table
    robot = load_robot(args.robot)
    table = scenario_table(robot)
    if args.fault:
        table["scenario"] = _classify_given(robot, args.fault, args.robot)
    if not args.no_write:
        write_json(Path(args.out) / robot.name / "scenarios.json", table)
    if args.json:
        sys.stdout.write(dumps(table))
    else:
        print(format_table(table))
        if args.fault:
            s = table["scenario"]
            print(f"\nscenario {s['failed']}: case {s['fault_case']}, orientation controllable: "
                  f"{s['orientation_controllable']}, canonical {s['canonical']}")
    return 0


def _classify_given(robot, items, source):
    from design.errors import InputError
    from design.orbit.input_sets import fault_case
    from design.scenarios.symmetry import canonical_scenario, congruence_classes
    faults = {}
    for item in items:
        name, _, value = item.partition("=")
        if name not in robot.names:
            raise InputError(source, f"--fault {item}", f"unknown thruster {name!r}")
        try:
            force = float(value)
        except ValueError:
            raise InputError(source, f"--fault {item}", "expected NAME=FORCE (newtons)") from None
        i = robot.index(name)
        if not 0.0 <= force <= robot.thrusters[i].f_max:
            raise InputError(source, f"--fault {item}", f"stuck force must be in [0, {robot.thrusters[i].f_max}]")
        faults[i] = force
    case, orient = fault_case(robot, faults)
    canon, _ = canonical_scenario(robot, congruence_classes(robot), faults)
    return {"failed": {robot.thrusters[i].name: f for i, f in sorted(faults.items())}, "fault_case": case,
            "orientation_controllable": orient,
            "canonical": {robot.thrusters[i].name: f for i, f in sorted(canon.items())}}


def _summary(folder):
    """summary.json: the ``summary`` sections of all stage files, merged in stage order."""
    from design.artifacts import read_json
    summary = {}
    for name in (STAGE_FILES[s] for s in JSON_STAGES):
        path = folder / name
        if path.exists():
            data = read_json(path)
            summary.update(data.get("summary", {}))
            prov = data["provenance"]
    summary["inputs_sha256"] = prov["inputs_sha256"]
    summary["tool_version"] = prov["tool_version"]
    return summary


def run_stages(case, folder, names):
    from design.artifacts import read_json, write_atomic, write_json, write_manifest
    stages = _stages()
    for name in names:
        if name == "summary":
            write_json(folder / "summary.json", _summary(folder))
            write_manifest(folder, case.inputs_sha256)
            continue
        fn, ups = stages[name]
        optional = OPTIONAL_UPSTREAM.get(name, ())
        missing = [u for u in ups if u not in optional and not (folder / STAGE_FILES[u]).exists()]
        ups = [u for u in ups if (folder / STAGE_FILES[u]).exists()]
        if missing:
            raise InputError(case.path, "-", f"stage {name} needs {', '.join(STAGE_FILES[u] for u in missing)}"
                             f" in {folder.name}/: run those stages first")
        upstream = {u: read_json(folder / STAGE_FILES[u]) for u in ups}
        for fname, content in fn(case, upstream).items():
            if isinstance(content, (bytes, str)):
                write_atomic(folder / fname, content)
            else:
                write_json(folder / fname, content)


def cmd_run(args):
    from design.artifacts import StagingDir
    from design.case import load_case
    case = load_case(args.case)
    target = Path(args.out) / case.name
    if args.stage is None:
        with StagingDir(target) as tmp:
            run_stages(case, tmp, [*_stages(), "summary"])
    else:
        # one stage: each file is replaced atomically, the others are kept
        target.mkdir(parents=True, exist_ok=True)
        run_stages(case, target, [args.stage])
    print(f"{case.name}: wrote {target}" + (f" ({args.stage})" if args.stage else ""), file=sys.stderr)
    return 0


def cmd_plot(args):
    """Fig. 6.1 into the case's artifact folder from its committed stage JSON."""
    from design.case import load_case
    case = load_case(args.case)
    folder = Path(args.out) / case.name
    run_stages(case, folder, ["plots"])
    print(f"{case.name}: wrote {folder / STAGE_FILES['plots']}", file=sys.stderr)
    return 0


def cmd_verify(args):
    """Verify the committed eMPC partition against direct QP solves (issue 6, item 4)."""
    import json
    from design.artifacts import read_json
    from design.case import load_case
    import numpy as np
    from design.mpqp.explorer import CriticalRegion, MPQPProblem, Partition
    from design.mpqp.kkt import condense
    from design.mpqp.verification import verify_partition
    case = load_case(args.case)
    path = Path(args.out) / case.name / STAGE_FILES["empc"]
    if not path.exists():
        raise InputError(path, "-", "no eMPC partition: run `pipeline.py run CASE` first")
    data = read_json(path)
    problem = MPQPProblem.from_json(data["problem"])
    regions = tuple(CriticalRegion(*(np.asarray(r[k], float) for k in ("A", "b", "F", "g", "H", "f")),
                                   float(r["c"]), tuple(r.get("active", ()))) for r in data["regions"])
    partition = Partition(problem, condense(problem), regions, {})
    report = verify_partition(problem, partition, samples=args.samples, seed=args.seed)
    print(json.dumps(report, indent=1, default=float))
    ok = bool(report.get("ok", False))
    print(f"verify {case.name}: {'passed' if ok else 'FAILED'} ({len(partition.regions)} regions, "
          f"{args.samples} samples)", file=sys.stderr)
    return 0 if ok else 1


def cmd_deps(args):
    """Make dependencies of a case on its robot file (relative paths)."""
    from design.case import load_case
    case = load_case(args.case)
    robot = Path(case.robot_path).resolve().relative_to(ROOT) if Path(case.robot_path).resolve().is_relative_to(ROOT) \
        else Path(case.robot_path).resolve()
    for name in STAGE_FILES.values():
        print(f"artifacts/{case.name}/{name}: {robot.as_posix()}")
    return 0


def cmd_check(args):
    """Regenerate every committed case (and robot scenario table) and diff."""
    import tempfile
    from design.check import diff_folders, REL_TOL, ABS_TOL
    from design.case import load_case
    from design.scenarios.robot import load_robot
    from design.scenarios.table import scenario_table
    from design.artifacts import write_json
    art = Path(args.artifacts)
    drift = []
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        for folder in sorted(p for p in art.iterdir() if p.is_dir() and not p.name.startswith(".")):
            case_file = ROOT / "design" / "cases" / f"{folder.name}.yaml"
            robot_file = ROOT / "design" / "robots" / f"{folder.name}.yaml"
            out = tmp / folder.name
            if case_file.exists():
                case = load_case(case_file)
                out.mkdir()
                run_stages(case, out, [*_stages(), "summary"])
            elif robot_file.exists():
                write_json(out / "scenarios.json", scenario_table(load_robot(robot_file)))
            else:
                drift.append(f"{folder.name}: no case or robot file in design/ produces it")
                continue
            d = diff_folders(folder, out, f"artifacts/{folder.name}")
            print(f"check {folder.name}: {'ok' if not d else f'{len(d)} differences'}", file=sys.stderr)
            drift += d
    if drift:
        print("\n".join(drift))
        print(f"check: {len(drift)} differences (floats compared with rel {REL_TOL:g}, abs {ABS_TOL:g})",
              file=sys.stderr)
        return 1
    print("check: committed artifacts match", file=sys.stderr)
    return 0


def build_parser():
    p = argparse.ArgumentParser(prog="pipeline.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("scenarios", help="fault scenarios of a robot: Table 3.1 and Table 3.2",
                       description="Enumerate all failed-thruster subsets of a robot, group them into "
                       "congruence classes under the layout's symmetry group, and classify fault cases "
                       "C1-C4 for stuck forces at 0 and f_max. Writes OUT/<robot>/scenarios.json.")
    s.add_argument("--robot", required=True, help="robot description YAML")
    s.add_argument("--json", action="store_true", help="print the JSON object instead of the table")
    s.add_argument("--fault", action="append", metavar="NAME=FORCE",
                   help="also classify this scenario (repeat for several failed thrusters)")
    s.add_argument("--out", default=str(DEFAULT_OUT), help="artifact directory (default: artifacts/)")
    s.add_argument("--no-write", action="store_true", help="do not write scenarios.json")
    s.set_defaults(func=cmd_scenarios)

    r = sub.add_parser("run", help="run the design stages of a case file",
                       description="Run the design stages of CASE and write OUT/<case name>/ "
                       "(stage JSON, summary.json, manifest.json). Nothing is written on error. "
                       "The kappa2 stage solves the eMPC (5.42) as an mpQP: with the default square input "
                       "set (tuning.kappa2.empc.polygon_sides: 4) it is two copies of one 2-state problem; "
                       "other side counts give the coupled 4-state mpQP, whose partition grows very fast "
                       "with the eMPC horizon (already thousands of regions at horizon 1-2).")
    r.add_argument("case", help="case YAML (robot, faults, tuning)")
    r.add_argument("--out", default=str(DEFAULT_OUT), help="artifact directory (default: artifacts/)")
    r.add_argument("--stage", choices=[s for s in STAGE_FILES if s != "empc"] + ["summary"],
                   help="run only this stage (its inputs must exist); 'summary' writes summary.json and manifest.json")
    r.set_defaults(func=cmd_run)

    pl = sub.add_parser("plot", help="terminal-set plot (Fig. 6.1) of a case",
                        description="Draw the slices e2 = e4 = e5 = 0 of the kappa1 (red) and kappa2 (cyan) "
                        "terminal sets in the e1-e3 plane into OUT/<case>/terminal_sets.png, from the stage JSON.")
    pl.add_argument("case")
    pl.add_argument("--out", default=str(DEFAULT_OUT), help="artifact directory (default: artifacts/)")
    pl.set_defaults(func=cmd_plot)

    v = sub.add_parser("verify", help="verify a case's eMPC partition against direct QP solves",
                       description="Sample states of the eMPC state box and check: the explicit law equals a "
                       "direct QP solve of (5.42) to 1e-7 and its cost to 1e-7 relative; every feasible state "
                       "lies in a region (no holes); infeasible states lie in none; region interiors do not "
                       "overlap. Exit 1 on any failure.")
    v.add_argument("case")
    v.add_argument("--out", default=str(DEFAULT_OUT), help="artifact directory (default: artifacts/)")
    v.add_argument("--samples", type=int, default=10000)
    v.add_argument("--seed", type=int, default=0)
    v.set_defaults(func=cmd_verify)

    from design.report import reproduction as report
    from design.sim import cli as sim_cli
    sim_cli.register(sub)
    report.register(sub)

    d = sub.add_parser("deps", help="print make dependencies of a case file")
    d.add_argument("case")
    d.set_defaults(func=cmd_deps)

    c = sub.add_parser("check", help="regenerate committed artifacts and diff them",
                       description=__import__("design.check", fromlist=["x"]).__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    c.add_argument("--artifacts", default=str(DEFAULT_OUT), help="committed artifact directory")
    c.set_defaults(func=cmd_check)
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (InputError, DesignError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
