"""``pipeline.py simulate``: the command line of the closed-loop simulation."""
import argparse
import math
import sys
from pathlib import Path

from design.case import load_case
from design.errors import InputError
from design.sim.references import CIRCLE_PERIOD, SplineReference
from design.sim.simulate import (CONTROLLERS, DEFAULT_ARTIFACTS, EXIT_INFEASIBLE, Experiment,
                                 InfeasibleStartError, default_start, parse_start, simulate)

HELP = """\
Closed-loop simulation of one controller on one task (thesis Ch. 6, Appendix B).

The plant is the full robot dynamics (3.2) with the case's stuck thrusters,
integrated by RK4 at delta_env (tuning.simulation.delta_env, 0.01 s), with
Appendix B's uniform noise on position and orientation (delta_env * U[-0.25, 0.25]
per step, seeded); the controller runs at delta (0.1 s) and acts through the
allocator (Appendix A), thruster bounds enforced at every step.

Controllers:
  kfb   feedback-linearising law (5.2) with truncation (Def. 10)
  k1    NMPC (5.12) with kappa1's terminal ingredients (artifacts/<case>/kappa1.json)
  k2    NMPC (5.12) with kappa2's terminal ingredients (artifacts/<case>/kappa2.json)
  The NMPCs use the case's horizon and weights, the Euler model (5.10), F in U at
  every step and the nominal input (5.11); IPOPT via casadi, built once per run.
  --runtime c solves the same NMPC with the compiled C runtime (interior point,
  templates/runtime/fsmpc_nmpc*.c, through ctypes; fallback chain in C); metrics.json
  then says runtime "c". --runtime python (default): casadi + IPOPT.

Tasks:
  point    stabilise the orbit centre at the origin
  circle   track a circle of radius 2 m through the origin (centre (-2, 0)), angular
           rate 2 pi / --circle-period (default 30 s: 0.209 rad/s, 0.088 m/s^2)
  FILE     a CSV file "time,x,y" (header, then rows; s, m); cubic spline with zero
           end velocities; must be dynamically feasible (m |chi''| inside U)

Start (--start c1,c2,c3,c4,omega,alpha): the orbit-centre state of eq. (4.17); the
fifth entry is omega (rad/s), NOT e5 = omega - omega0. Defaults are the thesis'
starts: kfb and k2 point (5,5,0.1,0,0,0); k1 point (0.5,0.2,0.1,-0.1,0.5,0);
k2 circle (5,5,0.2,0.3,0.5,0); k1 circle (0.2,0.5,-0.1,0.1,0.5,0).

Writes OUT (default artifacts/<case>/sim/<controller>_<task>/): log.csv, path.png
(Fig. 6.2/6.4), states.png (Fig. 6.3), metrics.json (time_to_converge, final_error,
distances to the reference, constraint_violations, solve_time (machine-dependent),
iterations, fallback_steps, ...). Deterministic for a seed except solve_time.

Exit status: 0 ok; 2 bad input (or missing/stale artifacts: run `pipeline.py run
CASE` first); 3 the NMPC has no solution at the start (start outside its feasible
set; reported with the phase-1 diagnosis in OUT/metrics.json, never run with a
relaxed constraint).
"""


def cmd_simulate(args):
    case = load_case(args.case)
    task = args.task
    if task not in ("point", "circle") and not Path(task).exists():
        raise InputError(task, "--task", "expected point, circle or an existing CSV file")
    start = parse_start(args.start) if args.start else default_start(args.controller, task)
    tname = task if task in ("point", "circle") else Path(task).stem
    seconds = args.seconds
    if seconds is None:
        seconds = 60.0
        if task not in ("point", "circle"):
            seconds = math.ceil(SplineReference(task).duration + 10.0)
    out = Path(args.out) if args.out else Path(args.artifacts) / case.name / "sim" / f"{args.controller}_{tname}"
    box = None
    if args.state_box:
        try:
            box = [float(v) for v in args.state_box.split(",")]
        except ValueError:
            box = []
        if len(box) != 5 or not all(v > 0 and math.isfinite(v) for v in box):
            raise InputError("--state-box", "-", "expected five positive numbers e1,e2,e3,e4,e5")
    try:
        ex = Experiment(args.controller, task, start, seconds, args.seed, args.circle_period,
                        None if box is None else tuple(box), args.runtime)
        m = simulate(case, args.artifacts, ex, out, progress=not args.quiet)
    except InfeasibleStartError as exc:
        print(f"error: infeasible start: {exc}", file=sys.stderr)
        print(f"(diagnosis written to {out / 'metrics.json'})", file=sys.stderr)
        return EXIT_INFEASIBLE
    ttc = m["time_to_converge"]
    print(f"{case.name} {args.controller} {tname}: wrote {out}; time_to_converge "
          f"{'never' if ttc is None else f'{ttc:.1f} s'}, final error {m['final_error']:.4f}, "
          f"violations {m['constraint_violations']}, fallback steps {m['fallback_steps']}", file=sys.stderr)
    return 0


def register(subparsers):
    """Add the ``simulate`` subcommand (call with the object from add_subparsers())."""
    p = subparsers.add_parser("simulate", help="closed-loop simulation of kfb, k1 or k2 (Ch. 6)",
                              description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("case", help="case YAML (its artifacts must exist: pipeline.py run CASE)")
    p.add_argument("--controller", required=True, choices=CONTROLLERS, help="kfb, k1 or k2")
    p.add_argument("--task", required=True, metavar="point|circle|FILE",
                   help="point stabilisation, the 2 m circle, or a CSV trajectory file (time,x,y)")
    p.add_argument("--start", metavar="c1,c2,c3,c4,w,alpha",
                   help="orbit-centre start (eq. 4.17; 5th entry omega); default: the thesis' start")
    p.add_argument("--seconds", type=float, help="simulated time in s (default 60; FILE: its duration + 10)")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    p.add_argument("--out", help="output folder (default artifacts/<case>/sim/<controller>_<task>)")
    p.add_argument("--artifacts", default=str(DEFAULT_ARTIFACTS),
                   help="design artifact directory to read (default artifacts/)")
    p.add_argument("--circle-period", type=float, default=CIRCLE_PERIOD,
                   help=f"period of the circle task in s (default {CIRCLE_PERIOD:g})")
    p.add_argument("--state-box", metavar="e1,e2,e3,e4,e5",
                   help="optional state constraint X of (5.12): |e_i| <= value (NMPC only)")
    p.add_argument("--runtime", choices=("python", "c"), default="python",
                   help="NMPC solver: python (casadi + IPOPT, default) or c (the compiled C runtime)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_simulate)
    return p
