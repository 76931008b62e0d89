"""The stage table: the one list of design stages, from which ``pipeline.py run`` (order, inputs,
outputs, ``--stage`` choices, ``--help``) and the Makefile's rules (``pipeline.py deps``) are derived.

Each stage reads the JSON of its input stages from the case's artifact folder and returns the files
it writes ({relative path: JSON object, text or bytes}); the runner writes them atomically. A
stage's make prerequisites are the case and robot files, the outputs of its inputs, its ``data``
files and the source closure (design/sources.py) of its ``module`` plus design.case and
design.stages, so a changed module reruns exactly the stages that import it.

Adding a stage (issues 11-14): write ``def my_stage(case, upstream, progress)`` in its module
(``upstream`` maps each input key to the parsed JSON of that file; ``progress`` is a callable taking
one message, or None), append ``Stage("my", "design.pkg.module", "my_stage", outputs=(("my",
"my.json"),), inputs=("orbit", ...))`` to STAGES below (after the stages it reads), and, if the
stage is part of ``make artifacts``, nothing else: ``pipeline.py deps`` emits its rule. The summary
step stays last.
"""
import importlib
from dataclasses import dataclass

from design.artifacts import check_provenance, read_json, write_atomic, write_json, write_manifest
from design.errors import InputError


@dataclass(frozen=True)
class Stage:
    name: str                        # --stage NAME
    module: str                      # module holding the function (its source closure is the make dependency)
    function: str                    # function(case, upstream, progress) -> {relative path: content}
    outputs: tuple                   # ((key, relative path), ...): the files it writes, keyed for downstream
    inputs: tuple = ()               # output keys that must exist in the folder
    optional: tuple = ()             # output keys used when present
    data: tuple = ()                 # non-Python files it reads (repository-relative globs)
    help: str = ""

    @property
    def files(self):
        return tuple(f for _, f in self.outputs)

    def call(self, case, upstream, progress=None):
        fn = getattr(importlib.import_module(self.module), self.function)
        return fn(case, upstream, progress)


STAGES = (
    Stage("orbit", "design.orbit.stage", "orbit_files", (("orbit", "virtual_fault.json"),),
          help="scenario, fault case, virtual fault, micro-orbit, kappa_fb, allocator"),
    Stage("kappa1", "design.kappa1.stage", "kappa1_stage", (("kappa1", "kappa1.json"),), inputs=("orbit",),
          help="terminal ingredients of kappa1 and their certificate"),
    Stage("kappa2", "design.kappa2.stage", "kappa2_stage",
          (("kappa2", "kappa2.json"), ("empc", "empc_partition.json")), inputs=("orbit",),
          help="cylinder partition, explicit MPC partition, terminal ingredients of kappa2"),
    Stage("plots", "design.report.terminal_sets", "plots_stage", (("plots", "terminal_sets.png"),),
          inputs=("kappa1",), optional=("kappa2",), help="terminal-set plot (Fig. 6.1)"),
    Stage("codegen", "design.codegen.stage", "codegen_stage", (("codegen", "c/codegen.json"),),
          inputs=("orbit",), optional=("kappa1", "kappa2", "empc"), data=("templates/*.j2", "templates/runtime/*"),
          help="C code rendered from the JSON artifacts"),
    Stage("summary", "design.stages", "summary_files", (("summary", "summary.json"),
                                                        ("manifest", "manifest.json")),
          inputs=("orbit",), optional=("kappa1", "kappa2", "codegen", "plots"),
          help="summary.json (the stages' summaries) and manifest.json (sha256 of every file)"),
)
BY_NAME = {s.name: s for s in STAGES}
FILES = {key: f for s in STAGES for key, f in s.outputs}          # output key -> relative path
PRODUCER = {key: s for s in STAGES for key, _ in s.outputs}       # output key -> stage
# the JSON whose "summary" sections summary.json merges: each stage's first output
SUMMARY_KEYS = tuple(s.outputs[0][0] for s in STAGES if s.files[0].endswith(".json") and s.name != "summary")


def summary_files(case, upstream, progress=None):
    """summary.json: the ``summary`` sections of the stage JSON files, merged in stage order."""
    summary = {}
    for key in SUMMARY_KEYS:
        if key in upstream:
            summary.update(upstream[key].get("summary", {}))
    prov = upstream[[k for k in SUMMARY_KEYS if k in upstream][-1]]["provenance"]
    summary["inputs_sha256"] = prov["inputs_sha256"]
    summary["tool_version"] = prov["tool_version"]
    return {"summary.json": summary}


def _upstream(stage, case, folder):
    missing = [k for k in stage.inputs if not (folder / FILES[k]).exists()]
    if missing:
        raise InputError(case.path, "-", f"stage {stage.name} needs {', '.join(FILES[k] for k in missing)}"
                         f" in {folder.name}/: run those stages first")
    keys = [k for k in (*stage.inputs, *stage.optional) if (folder / FILES[k]).exists()]
    upstream = {k: read_json(folder / FILES[k]) for k in keys if FILES[k].endswith(".json")}
    for k, data in upstream.items():          # every input was made by this tool from this case's files
        check_provenance(data, case, folder / FILES[k])
    return upstream


def run_stages(case, folder, names, progress=None):
    """Run the named stages in table order into ``folder`` (each file replaced atomically)."""
    for stage in (s for s in STAGES if s.name in names):
        files = stage.call(case, _upstream(stage, case, folder), progress)
        for fname, content in files.items():
            if isinstance(content, (bytes, str)):
                write_atomic(folder / fname, content)
            else:
                write_json(folder / fname, content)
        if stage.name == "summary":
            write_manifest(folder, case.inputs_sha256)
