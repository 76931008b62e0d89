"""Make rules for ``make artifacts``, derived from the stage table (design/stages.py), the robots, the
simulation table (design/simulations.yaml), the fault libraries (design/libraries.yaml) and the
reproduction report: ``pipeline.py deps``.

Freshness is decided by content, not by file times (a fresh clone checks files out in any order):
every target has a stamp beside it, ``.<name>.inputs`` (a dot file: outside manifests and
``check``), holding the sha256 of its inputs' paths and bytes and of its command, written by
``pipeline.py stamp`` after the recipe succeeded. A target is fresh when its output and stamp exist,
the stamp matches the inputs now, and every target it reads is fresh; a fresh target gets only
order-only prerequisites, a stale one depends on its inputs and on FORCE. So after ``make setup``
a clone with untouched sources has nothing to do (``make -q artifacts`` exits 0), and a changed
module reruns exactly the stages whose source closure (design/sources.py) contains it.
"""
import glob
import hashlib
from dataclasses import dataclass
from pathlib import Path

from design.errors import InputError
from design.library.committed import committed_libraries
from design.sources import ROOT, import_graph, source_closure
from design.stages import FILES, PRODUCER, STAGES
from design.validate import Reader, load_yaml

SIMULATIONS = ROOT / "design" / "simulations.yaml"
CASES = ROOT / "design" / "cases"
ROBOTS = ROOT / "design" / "robots"
RUNNER = ("design.case", "design.stages")        # every stage is loaded and run through these
SIM_EXIT_INFEASIBLE = 3


@dataclass(frozen=True)
class Target:
    outputs: tuple          # repository-relative files the recipe writes (the first one is tracked)
    inputs: tuple           # repository-relative files whose bytes decide freshness
    reads: tuple            # targets (first outputs) among the inputs, built first
    command: str            # shell command (make syntax: $(PY))
    stamp: str              # repository-relative stamp file
    accept_status: int = 0  # a second accepted exit status (simulation starts outside the feasible set)


def _rel(path):
    p = Path(path).resolve()
    return p.relative_to(ROOT).as_posix() if p.is_relative_to(ROOT) else p.as_posix()


def _stamp(first_output, tag):
    p = Path(first_output)
    return (p.parent / f".{tag}.inputs").as_posix()


def inputs_hash(target):
    """sha256 over the command and every input's path and bytes (absent files count as absent)."""
    h = hashlib.sha256(target.command.encode())
    for name in target.inputs:
        p = ROOT / name
        digest = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "absent"
        h.update(f"\0{name}\0{digest}".encode())
    return h.hexdigest()


def _stage_targets(case, graph):
    folder = f"artifacts/{case.name}"
    given = [_rel(case.path), _rel(case.robot_path)]
    out = []
    for stage in STAGES:
        keys = (*stage.inputs, *stage.optional)
        reads = tuple(f"{folder}/{PRODUCER[k].files[0]}" for k in keys)
        data = sorted(_rel(p) for pattern in stage.data for p in glob.glob(str(ROOT / pattern)))
        inputs = (*given, *(f"{folder}/{FILES[k]}" for k in keys), *data,
                  *source_closure([stage.module, *RUNNER], graph))
        outputs = tuple(f"{folder}/{f}" for f in stage.files)
        out.append(Target(outputs, tuple(dict.fromkeys(inputs)), tuple(dict.fromkeys(reads)),
                          f"$(PY) pipeline.py run {given[0]} --stage {stage.name}", f"{folder}/.{stage.name}.inputs"))
    return out


def simulation_runs(path=SIMULATIONS):
    """[(case name, run name, options)] of design/simulations.yaml."""
    data, _ = load_yaml(path)
    r = Reader(path, data)
    r.check_keys(["runs"])
    runs = r.sub("runs")
    out = []
    for key in runs.data:
        case, _, name = str(key).partition("/")
        if not case or not name or "/" in name:
            raise InputError(path, f"runs.{key}", "expected CASE/NAME")
        if not (CASES / f"{case}.yaml").exists():
            raise InputError(path, f"runs.{key}", f"no case file design/cases/{case}.yaml")
        out.append((case, name, runs.string(key)))
    return out


def _sim_target(case, name, options, graph):
    folder = f"artifacts/{case.name}"
    out = f"{folder}/sim/{name}/metrics.json"
    words = options.split()
    controller = words[words.index("--controller") + 1] if "--controller" in words[:-1] else None
    terminal = {"k1": ("kappa1",), "k2": ("kappa2",)}.get(controller, ())
    design = [f"{folder}/{FILES[k]}" for k in ("orbit", *terminal)]        # what the run reads
    cmd = (f"$(PY) pipeline.py simulate {_rel(case.path)} {options} --quiet --out {folder}/sim/{name}")
    inputs = (_rel(case.path), _rel(case.robot_path), *design, *source_closure(["design.sim.cli"], graph))
    if "--runtime c" in options:           # issue 12: the compiled NMPC runtime is an input of the run
        rt = ROOT / "templates" / "runtime"             # (+ the closed-loop eMPC cost, N9)
        inputs += tuple(_rel(p) for p in sorted(rt.glob("fsmpc_nmpc*")) + [rt / "fsmpc_empc.c", rt / "fsmpc_empc_path.c",
                                                                          rt / "fsmpc_runtime.h", rt / "fsmpc_rt_util.h"])
    return Target((out,), inputs, tuple(design), cmd, _stamp(out, "metrics"), SIM_EXIT_INFEASIBLE)


def _scenario_target(robot_file, graph):
    out = f"artifacts/{Path(robot_file).stem}/scenarios.json"
    inputs = (_rel(robot_file), "pipeline.py", *source_closure(["design.scenarios.table", "design.scenarios.robot"],
                                                                graph))
    return Target((out,), inputs, (), f"$(PY) pipeline.py scenarios --robot {_rel(robot_file)} > /dev/null",
                  _stamp(out, "scenarios"))


LIBRARY_MODULES = ("design.library.jobs", "design.library.tables", "design.library.committed",
                   "design.codegen.library")
LIBRARY_DATA = ("templates/*.j2", "templates/runtime/*", "templates/library/*")


def _library_target(spec, graph):
    """One robot's fault library (design/libraries.yaml; issue 13): library.json and library/, made
    by `pipeline.py library` (its jobs run every stage, so every stage module is an input)."""
    out = f"artifacts/{spec.robot}/library.json"
    data = sorted(_rel(p) for pattern in LIBRARY_DATA for p in glob.glob(str(ROOT / pattern)))
    modules = [*LIBRARY_MODULES, *(s.module for s in STAGES), *RUNNER]
    inputs = (_rel(spec.robot_file), _rel(spec.tuning_file), "design/libraries.yaml", "pipeline.py", *data,
              *source_closure(modules, graph))
    cmd = (f"$(PY) pipeline.py library --robot {_rel(spec.robot_file)} --max-failures {spec.max_failures} "
           f"--tuning {_rel(spec.tuning_file)} -j $(LIBRARY_JOBS)")
    return Target((out,), tuple(dict.fromkeys(inputs)), (), cmd, _stamp(out, "library"))


def _report_target(sims, scenarios, cases, graph, libraries=()):
    reads = tuple(t.outputs[0] for t in (*sims, *scenarios, *libraries)) + \
        tuple(f"artifacts/{c.name}/{FILES['manifest']}" for c in cases)
    inputs = (*reads, *(_rel(c.path) for c in cases), *source_closure(["design.report.reproduction"], graph))
    return Target(("artifacts/REPORT.md",), inputs, reads, "$(PY) pipeline.py report", "artifacts/.REPORT.inputs")


def case_targets(case):
    """The stage targets of one case (any case file, e.g. your own robot's)."""
    return _stage_targets(case, import_graph())


def all_targets():
    """Every target of ``make artifacts``, upstream before downstream."""
    from design.case import load_case
    graph = import_graph()
    cases = [load_case(p) for p in sorted(CASES.glob("*.yaml"))]
    by_name = {c.name: c for c in cases}
    targets = [t for c in cases for t in _stage_targets(c, graph)]
    scen = [_scenario_target(p, graph) for p in sorted(ROBOTS.glob("*.yaml"))]
    sims = [_sim_target(by_name[c], n, o, graph) for c, n, o in simulation_runs()]
    libs = [_library_target(spec, graph) for spec in committed_libraries().values()]
    return targets + scen + sims + libs + [_report_target(sims, scen, cases, graph, libs)]


def fresh_targets(targets):
    """Set of outputs that are up to date (by content; see the module docstring)."""
    fresh = set()
    for t in targets:                       # upstream first
        stamp = ROOT / t.stamp
        ok = all((ROOT / o).exists() for o in t.outputs) and stamp.is_file() \
            and stamp.read_text().strip() == inputs_hash(t) and all(r in fresh for r in t.reads)
        if ok:
            fresh.update(t.outputs)
    return fresh


def make_rules(targets):
    """The text of build/deps.mk."""
    fresh = fresh_targets(targets)
    lines = ["# generated by `pipeline.py deps` from design/stages.py, design/simulations.yaml; do not edit", ""]
    for t in targets:
        sep = "&:" if len(t.outputs) > 1 else ":"
        if t.outputs[0] in fresh:
            prereq = "| " + " ".join(t.reads) if t.reads else ""
        else:
            prereq = " ".join([*t.inputs, "FORCE"])
        status = f" || test $$? -eq {t.accept_status}" if t.accept_status else ""
        lines += [f"{' '.join(t.outputs)} {sep} {prereq}".rstrip(), f"\t{t.command}{status}",
                  f"\t$(PY) pipeline.py stamp {t.outputs[0]}", ""]
    manifest = FILES["manifest"]
    cases = sorted({o.split("/")[1] for t in targets for o in t.outputs if o.endswith("/" + manifest)})
    for c in cases:
        lines.append(f"case-{c}: artifacts/{c}/{FILES['manifest']}")
    robots = sorted(o.split("/")[1] for t in targets for o in t.outputs if o.endswith("/library.json"))
    for r in robots:
        lines.append(f"library-{r}: artifacts/{r}/library.json")
    lines += ["", "CASE_TARGETS := " + " ".join(f"case-{c}" for c in cases),
              "LIBRARY_TARGETS := " + " ".join(f"library-{r}" for r in robots),
              "ARTIFACT_TARGETS := " + " ".join(t.outputs[0] for t in targets), ""]
    return "\n".join(lines)


def write_stamp(output=None):
    """Record the inputs hash of the target whose first output is ``output`` (after its recipe), or
    (None) of every target whose outputs exist. Returns the stamp paths written."""
    targets = all_targets()
    chosen = [t for t in targets if (output in t.outputs if output else all((ROOT / o).exists() for o in t.outputs))]
    if output and not chosen:
        raise InputError(output, "-", "not a target of `make artifacts` (see `pipeline.py deps`)")
    for t in chosen:
        (ROOT / t.stamp).write_text(inputs_hash(t) + "\n")
    return [t.stamp for t in chosen]
