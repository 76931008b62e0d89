"""The one reader of the terminal ingredients in kappa1.json and kappa2.json for the tools that run
the NMPC (simulation, horizon study): a frozen, typed view with its schema (stage, tool version) and
provenance checked against the case, and the file's sha256 for the run's metrics."""
from dataclasses import dataclass
from pathlib import Path

from design.artifacts import check_provenance, read_json, sha256_file
from design.errors import InputError

FILES = {"kappa1": "kappa1.json", "kappa2": "kappa2.json"}
# The kappa2 stage designs for point stabilisation: design_kappa2 is called without a nominal input
# set (U_bar = M.U, Sec. 5.3.3), so its guarantee covers references with zero acceleration only.
KAPPA2_DESIGN_ACCELERATION = 0.0


@dataclass(frozen=True)
class TerminalIngredients:
    stage: str                     # "kappa1" or "kappa2"
    terminal_cost: dict            # generic form of design/terminal/ingredients.py
    terminal_set: dict
    design_acceleration: float     # trajectory acceleration (m/s^2) the guarantee is designed for
    k_w: float | None              # kappa2: the gain of the terminal controller (5.43) (READINGS K2.2); kappa1: None
    file: str                      # file name
    sha256: str                    # of the file's bytes
    provenance: dict


def terminal_from_json(data, stage, where):
    """(design acceleration, k_w) of the parsed kappa1.json / kappa2.json, its schema checked."""
    if not isinstance(data, dict) or data.get("stage") != stage:
        raise InputError(where, "stage", f"expected the {stage} stage's {FILES[stage]}")
    for key in ("terminal_cost", "terminal_set"):
        if not isinstance(data.get(key), dict):
            raise InputError(where, key, "missing (not a terminal-ingredients artifact, or an older schema)")
    if stage == "kappa1":
        if not isinstance(data.get("max_accel"), (int, float)):
            raise InputError(where, "max_accel", "missing: the acceleration kappa1 was designed for")
        accel = float(data["max_accel"])
        return accel, None
    k_w = (data.get("weights") or {}).get("k_w")
    if not isinstance(k_w, (int, float)) or isinstance(k_w, bool) or not k_w > 0:
        raise InputError(where, "weights.k_w", "missing or not > 0: the gain of kappa2's terminal controller (5.43)")
    return KAPPA2_DESIGN_ACCELERATION, float(k_w)


def read_terminal(folder, case, stage):
    """kappa1.json or kappa2.json of ``case`` from ``folder`` (InputError if missing, stale or malformed)."""
    if stage not in FILES:
        raise InputError("--controller", "-", f"no terminal ingredients for {stage!r}")
    path = Path(folder) / FILES[stage]
    if not path.exists():
        raise InputError(case.path, f"--controller {'k1' if stage == 'kappa1' else 'k2'}",
                         f"needs {path.parent.name}/{FILES[stage]} (the terminal ingredients): run "
                         f"`pipeline.py run {case.source}` first")
    data = read_json(path)
    check_provenance(data, case, path)
    accel, k_w = terminal_from_json(data, stage, path)
    return TerminalIngredients(stage, data["terminal_cost"], data["terminal_set"], accel, k_w, FILES[stage],
                               sha256_file(path), dict(data["provenance"]))
