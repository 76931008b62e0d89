#!/usr/bin/env python3
"""Command line of the fail-safe micro-orbiting toolchain.

Stages of `run` (design/stages.py; each reads the previous stages' JSON in the case's
artifact folder, so any stage can be rerun with --stage or cached by make):

{stages}

Exit status: 0 ok, 1 check found drift, 2 bad input or failed design, 3 a
simulation start outside the controller's feasible set.
"""

import argparse
import os
import sys
import warnings
from pathlib import Path

# one BLAS thread before numpy is imported, as make sets it: the same numbers on every call
# (issue 14 item 5); an explicit setting in the environment wins
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))
from design.errors import DesignError, InputError  # noqa: E402
from design.stages import STAGES  # noqa: E402
STAGE_NAMES = [s.name for s in STAGES]
LIBRARY_REDESIGN = "one"       # `check`: library entries designed again (all: ~5 CPU min for KTH K = 2, README)
DEFAULT_OUT = ROOT / "artifacts"


def _committed(path, folder):
    """Is ``path`` a committed input (design/<folder>/*.yaml), whose outputs belong in artifacts/?"""
    return Path(path).resolve().parent == (ROOT / "design" / folder).resolve()


def _out_dir(args, path, folder):
    """--out, or artifacts/ for the committed inputs only: artifacts/ holds exactly what design/
    produces (pipeline.py check), so your own robot or case needs --out DIR."""
    if args.out is not None:
        return Path(args.out)
    if _committed(path, folder):
        return DEFAULT_OUT
    raise InputError(path, "--out", f"not under design/{folder}/: give --out DIR (artifacts/ holds only "
                     f"the committed {folder})")


def _progress(message):
    """Stage progress on stderr: one status line, not one line per message (design/progress.py)."""
    global _STATUS
    if _STATUS is None:
        from design.progress import StatusLine
        _STATUS = StatusLine()
    _STATUS(message)


_STATUS = None


def cmd_scenarios(args):
    from design.artifacts import dumps, write_json
    from design.scenarios.robot import load_robot
    from design.scenarios.table import format_table, scenario_table
    robot = load_robot(args.robot)
    table = scenario_table(robot)
    if args.fault:
        table["scenario"] = _classify_given(robot, args.fault, args.robot)
    if args.no_write:
        pass
    elif args.out is None and not _committed(args.robot, "robots"):
        print(f"scenarios: {robot.name}: not written (the robot is not under design/robots/; "
              "give --out DIR to write DIR/<robot>/scenarios.json)", file=sys.stderr)
    else:
        write_json(_out_dir(args, args.robot, "robots") / robot.name / "scenarios.json", table)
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


def cmd_run(args):
    from design.artifacts import CreatedDirs, StagingDir
    from design.case import load_case
    from design.stages import run_stages
    case = load_case(args.case)
    target = _out_dir(args, args.case, "cases") / case.name
    if args.stage is None:
        with StagingDir(target) as tmp:
            run_stages(case, tmp, STAGE_NAMES, progress=_progress)
    else:
        # one stage: each file is replaced atomically, the others are kept
        with CreatedDirs(target):
            run_stages(case, target, [args.stage], progress=_progress)
    print(f"{case.name}: wrote {target}" + (f" ({args.stage})" if args.stage else ""), file=sys.stderr)
    return 0


def cmd_plot(args):
    """Fig. 6.1 into the case's artifact folder from its committed stage JSON."""
    from design.case import load_case
    from design.stages import FILES, run_stages
    case = load_case(args.case)
    folder = _out_dir(args, args.case, "cases") / case.name
    run_stages(case, folder, ["plots"])
    print(f"{case.name}: wrote {folder / FILES['plots']}", file=sys.stderr)
    return 0


def cmd_verify(args):
    """Verify the committed eMPC law partition (its law table, the Python walk of the C) and the
    compiled generated C against direct QP solves (issue 6 item 4, issue 14 items 3-4)."""
    import json
    from design.case import load_case
    from design.empc.artifact import load_empc_partition
    from design.empc.verify import verify_law_table
    from design.mpqp.explorer import MPQPProblem
    from design.stages import FILES
    case = load_case(args.case)
    path = _out_dir(args, args.case, "cases") / case.name / FILES["empc"]
    if not path.exists():
        raise InputError(path, "-", "no eMPC partition: run `pipeline.py run CASE` first")
    part = load_empc_partition(path, case)
    problem = MPQPProblem.from_json(part.problem)
    c_eval = None
    if not getattr(args, "no_c", False):     # issue 14 item 4: the compiled generated C on the same samples
        from design.empc.c_check import compiled_evaluator
        c_eval = compiled_evaluator(path.parent / "c", case.name, case.tuning.precision)
    report = verify_law_table(problem, part.table, samples=args.samples, seed=args.seed, c_evaluate=c_eval)
    report.update(regions=part.n_regions, laws=len(part.table["law_g"]), nodes=len(part.table["tree"]["node_plane"]))
    print(json.dumps(report, indent=None if getattr(args, "json", False) else 1, default=float))
    ok = bool(report.get("ok", False))
    print(f"verify {case.name}: {'passed' if ok else 'FAILED'} ({part.n_regions} regions, "
          f"{report['laws']} laws, {args.samples} samples)", file=sys.stderr)
    return 0 if ok else 1


def cmd_deps(args):
    """Make rules with content-hash freshness (design/makerules.py), on stdout."""
    from design.makerules import all_targets, case_targets, make_rules
    if args.case:
        from design.case import load_case
        targets = case_targets(load_case(args.case))
    else:
        targets = all_targets()
    sys.stdout.write(make_rules(targets))
    return 0


def cmd_stamp(args):
    """Record the inputs hash of a make target after its recipe succeeded."""
    from design.makerules import write_stamp
    if bool(args.all) == bool(args.output):
        raise InputError("pipeline.py stamp", "-", "give OUTPUT or --all")
    written = write_stamp(Path(args.output).as_posix() if args.output else None)
    if args.all:
        print(f"stamp: recorded {len(written)} targets", file=sys.stderr)
    return 0


def cmd_horizon(args):
    """The smallest eMPC horizon N_hat for which kappa2's NMPC is feasible from a start (READINGS K2.10)."""
    import json
    from design.artifacts import jsonable
    from design.case import load_case
    from design.kappa2.horizon_study import smallest_horizon, smallest_horizon_for_reach
    from design.orbit.stage import orbit_stage
    case = load_case(args.case)
    orbit = jsonable(orbit_stage(case))
    if args.reach is not None:       # issue 11: the smallest N_hat with e1_reach >= REACH (READINGS K2.12)
        print(json.dumps(smallest_horizon_for_reach(orbit, case.tuning, args.reach, progress=_progress), indent=1))
        return 0
    c = args.start
    e0 = [c[0], c[1], c[2], c[3], c[4] - float(orbit["virtual_fault"]["omega0"]), c[5]]
    res = smallest_horizon(orbit, case.tuning, e0, n_lo=1, progress=_progress)
    for v in res["tried"].values():
        if v["verified"]:
            v["verified"].pop("F", None)
    print(json.dumps(res, indent=1))
    return 0


def cmd_check(args):
    """Regenerate every committed case, robot scenario table and fault library, and diff."""
    from design.check import REL_TOL, ABS_TOL, check_artifacts
    drift = check_artifacts(Path(args.artifacts), args.only or (), args.library, args.jobs, _progress)
    if drift:
        print("\n".join(drift))
        print(f"check: {len(drift)} differences (floats compared with rel {REL_TOL:g}, abs {ABS_TOL:g})",
              file=sys.stderr)
        return 1
    print("check: committed artifacts match", file=sys.stderr)
    return 0


def cmd_library(args):
    """Fault library of a robot (issue 13): classes, kinds, one design per micro_orbit class."""
    import shlex
    from design.artifacts import dumps
    from design.library.jobs import build_library, job_command, parse_overrides
    tuning = args.tuning or str(ROOT / "design" / "cases" / "appendix_b.yaml")
    data, timings = build_library(args.robot, args.max_failures, tuning, args.out, parse_overrides(args.set),
                                  workers=args.jobs, progress=_progress, plan_only=args.plan_only)
    if args.plan_only:
        for case, _ in timings:
            print(shlex.join(job_command(case)))
        print(f"library: {len(timings)} jobs to run (one per line); then rerun without --plan-only to "
              f"assemble library.json", file=sys.stderr)
        return 0
    designed = sum(1 for _, how in timings.values() if how == "designed")
    print(f"library {data['robot']}: {data['scenarios']} scenarios, {data['classes']} classes, "
          f"{data['kinds']['micro_orbit']['classes']} micro_orbit entries ({designed} designed, "
          f"{len(timings) - designed} reused); wrote {Path(args.out) / data['robot']}", file=sys.stderr)
    if args.json:
        sys.stdout.write(dumps(data))
    return 0


def cmd_library_job(args):
    """One class of a fault library: `run` its case file into ../entries/, then stamp it."""
    from design.artifacts import StagingDir
    from design.case import load_case
    from design.artifacts import write_json
    from design.library.jobs import JOB_STAMP, job_key
    from design.library.tables import run_entry
    case = load_case(args.case)
    key = job_key(args.case)                  # before the stages: the code that runs them
    lib = Path(args.case).resolve().parent.parent
    target = lib / "entries" / case.name
    with StagingDir(target) as tmp:           # the normalized table goes to lib/tables/ (shared)
        run_entry(case, tmp, lib)
    write_json(target / JOB_STAMP, key)
    print(f"{case.name}: wrote {target}", file=sys.stderr)
    return 0


def _library_parsers(sub):
    """`library` and `library-job` (issue 13)."""
    lb = sub.add_parser("library", help="fault library of a robot: every scenario, one design per class",
                        description="Enumerate every scenario with at most K failed thrusters, each stuck at 0 "
                        "or f_max; group them into congruence classes (as `scenarios`); classify each class "
                        "micro_orbit / nominal / uncontrollable; design each micro_orbit class's "
                        "representative once as an ordinary case (OUT/<robot>/library/cases/*.yaml, run like "
                        "`pipeline.py run`), in parallel and incrementally; write OUT/<robot>/library.json.")
    lb.add_argument("--robot", required=True, help="robot description YAML")
    lb.add_argument("--max-failures", type=int, required=True, metavar="K")
    lb.add_argument("--tuning", metavar="CASE.yaml", help="case file whose tuning is used "
                    "(default: design/cases/appendix_b.yaml)")
    lb.add_argument("--set", action="append", metavar="KEY.PATH=VALUE",
                    help="override one tuning value (YAML), e.g. kappa2.empc.horizon=10; repeatable")
    lb.add_argument("--out", default=str(DEFAULT_OUT), help="artifact directory (default: artifacts/)")
    lb.add_argument("--json", action="store_true", help="print library.json")
    lb.add_argument("-j", "--jobs", type=int, default=1, help="designs run in parallel (processes)")
    lb.add_argument("--plan-only", action="store_true",
                    help="write the case files and print the stale jobs' command lines (one per line) for "
                    "another executor (make -j, a cluster, Dask, Ray); design nothing")
    lb.set_defaults(func=cmd_library)

    lj = sub.add_parser("library-job", help="design one class of a fault library (a job of `library`)",
                        description="Run every stage of a library case file (OUT/<robot>/library/cases/X.yaml) "
                        "into OUT/<robot>/library/entries/X/ and stamp it with the hash of its inputs and "
                        "of the code, so that `library` reuses it.")
    lj.add_argument("case")
    lj.set_defaults(func=cmd_library_job)


OUT_HELP = {"help": "artifact directory (default: artifacts/, for the cases under design/cases/ only; your own "
                    "case needs --out DIR)"}
CASE = (("case",), {"help": "case YAML (robot, faults, tuning)"})


def _commands():
    """(name, function, help, description, arguments) of every subcommand but simulate and report."""
    stages = "; ".join(f"{s.name}: {s.help}" for s in STAGES)
    return [
        ("scenarios", cmd_scenarios, "fault scenarios of a robot: Table 3.1 and Table 3.2",
         "Enumerate all failed-thruster subsets of a robot, group them into congruence classes under the layout's "
         "symmetry group, and classify fault cases C1-C4 for stuck forces at 0 and f_max. Writes "
         "OUT/<robot>/scenarios.json.",
         [(("--robot",), {"required": True, "help": "robot description YAML"}),
          (("--json",), {"action": "store_true", "help": "print the JSON object instead of the table"}),
          (("--fault",), {"action": "append", "metavar": "NAME=FORCE",
                          "help": "also classify this scenario (repeat for several failed thrusters)"}),
          (("--out",), {"help": "artifact directory (default: artifacts/ for robots under design/robots/; other "
                                "robots are not written without --out)"}),
          (("--no-write",), {"action": "store_true", "help": "do not write scenarios.json"})]),
        ("run", cmd_run, "run the design stages of a case file",
         "Run the design stages of CASE and write OUT/<case name>/ (stage JSON, summary.json, manifest.json). "
         "Nothing is written on error. The kappa2 stage solves the eMPC (5.42) as an mpQP: with the default "
         "square input set (tuning.kappa2.empc.polygon_sides: 4) it is two copies of one 2-state problem; other "
         "side counts give the coupled 4-state mpQP, whose partition grows very fast with the eMPC horizon "
         "(already thousands of regions at horizon 1-2).",
         [CASE, (("--out",), OUT_HELP),
          (("--stage",), {"choices": STAGE_NAMES, "metavar": "STAGE",
                          "help": "run only this stage (its inputs must exist): " + stages})]),
        ("plot", cmd_plot, "terminal-set plot (Fig. 6.1) of a case",
         "Draw the slices e2 = e4 = e5 = 0 of the kappa1 (red) and kappa2 (cyan) terminal sets in the e1-e3 "
         "plane into OUT/<case>/terminal_sets.png, from the stage JSON.", [CASE, (("--out",), OUT_HELP)]),
        ("verify", cmd_verify, "verify a case's eMPC partition against direct QP solves",
         "Sample states of the eMPC state box and check: the explicit law equals a direct QP solve of (5.42) to "
         "1e-7 and its cost to 1e-7 relative; every feasible state lies in a region (no holes); infeasible states "
         "lie in none; region interiors do not overlap; the compiled generated C (OUT/<case>/c) gives the "
         "same law on the same samples (max_law_error_c, c_outside_when_feasible, c_inside_when_infeasible). "
         "Exit 1 on any failure.",
         [CASE, (("--out",), OUT_HELP), (("--samples",), {"type": int, "default": 10000}),
          (("--seed",), {"type": int, "default": 0}),
          (("--json",), {"action": "store_true", "help": "the report as one JSON line on stdout"}),
          (("--no-c",), {"action": "store_true", "help": "do not compile and evaluate the generated C"})]),
        ("horizon", cmd_horizon, "smallest eMPC horizon N_hat making kappa2 feasible from a start",
         "Find the smallest eMPC horizon N_hat for which the kappa2 NMPC (5.12) with the terminal set "
         "X_t,1(N_hat) x X_t,2 is feasible from START (READINGS K2.10): the one-axis controllable sets by "
         "backward recursion, feasibility by the NMPC's phase-1 problem (IPOPT) verified by an Euler rollout, "
         "bisection over N_hat, and an independent check of N_hat - 1. Prints JSON (N_hat, every horizon tried); "
         "writes nothing. The case's eMPC must be separable (square input set).",
         [CASE, (("--start",), {"nargs": 6, "type": float, "default": [5.0, 5.0, 0.1, 0.0, 0.0, 0.0],
                                "metavar": ("c1", "c2", "c3", "c4", "omega", "alpha"),
                                "help": "orbit-centre start c (eq. 4.17; 5th entry omega); default Sec. 6.2's "
                                        "(5, 5, 0.1, 0, 0, 0)"}),
          (("--reach",), {"type": float, "default": None,
                          "help": "instead: the smallest N_hat with e1_reach >= REACH m by bisection on the "
                                  "exact sets X_t,1(N_hat) (READINGS K2.12; 4.9 gives appendix_b_5m)"})]),
        ("deps", cmd_deps, "print the make rules of `make artifacts` (from the stage table)",
         "Print the make rules of every stage of every case in design/cases/, of the robots' scenario tables, of "
         "the simulations in design/simulations.yaml and of REPORT.md (the Makefile includes them as "
         "build/deps.mk). Each target is fresh when the sha256 of its inputs (case and robot files, upstream "
         "artifacts, the source modules its stage imports, its command) equals the one recorded beside it by "
         "`pipeline.py stamp`, so make rebuilds only what changed, whatever the file times. With CASE: only "
         "that case's stages.",
         [(("case",), {"nargs": "?", "help": "one case file (default: everything `make artifacts` builds)"})]),
        ("stamp", cmd_stamp, "record a make target's inputs hash (used by the make rules)",
         "Write the stamp .<name>.inputs of the target whose output is OUTPUT (repository-relative), after its "
         "recipe succeeded; see `pipeline.py deps --help`.",
         [(("output",), {"nargs": "?"}),
          (("--all",), {"action": "store_true", "help": "stamp every target whose outputs exist (as they are)"})]),
    ]


def build_parser():
    stages = "\n".join(f"  {s.name:<9} {s.help}" for s in STAGES)
    p = argparse.ArgumentParser(prog="pipeline.py", description=__doc__.format(stages=stages),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    for name, func, short, description, arguments in _commands():
        c = sub.add_parser(name, help=short, description=description)
        for flags, kwargs in arguments:
            c.add_argument(*flags, **kwargs)
        c.set_defaults(func=func)
    from design.report import reproduction as report
    from design.sim import cli as sim_cli
    sim_cli.register(sub)
    report.register(sub)
    _library_parsers(sub)
    c = sub.add_parser("check", help="regenerate committed artifacts and diff them",
                       description=__import__("design.check", fromlist=["x"]).__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    c.add_argument("--artifacts", default=str(DEFAULT_OUT), help="committed artifact directory")
    c.add_argument("--library", choices=("all", "one", "none"), default=LIBRARY_REDESIGN,
                   help="fault-library entries designed again: all; one (the first micro_orbit entry, the others "
                   "reused where their job key, the hash of their inputs and of the code, and files are "
                   f"unchanged); none (default: {LIBRARY_REDESIGN})")
    c.add_argument("--only", action="append", metavar="NAME",
                   help="check only the artifact folder NAME (a case, or a robot: its scenario table and fault "
                   "library, e.g. --only kth_freeflyer); repeatable")
    c.add_argument("-j", "--jobs", type=int, default=1, help="library designs run in parallel")
    c.set_defaults(func=cmd_check)
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (InputError, DesignError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def _warning_line(message, category, filename, lineno, line=None):
    """The design's warnings (loose symmetry, tiny terminal sets, ...) as one stderr line for a
    user of the command line: what and which tuning to change, not the source line that warned."""
    return f"warning: {message}\n"


if __name__ == "__main__":
    warnings.formatwarning = _warning_line
    sys.exit(main())
