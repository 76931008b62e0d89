"""``pipeline.py check``: regenerate committed artifacts into a temporary directory
and compare them with ``artifacts/``.

Strings, integers, booleans, the structure of JSON and the non-numeric text of
generated C/Markdown must match exactly; floating-point numbers (JSON floats and
numeric literals in text) may differ by |a - b| <= 1e-8 + 1e-6 * max(|a|, |b|)
because solvers differ in their last digits across machines. Binary files (PNG)
must exist in both. The sha256 sums a JSON records of the files beside it (codegen.json) are checked
against those files on each side, and only their names compared (the files are compared as above,
so a last digit flipped by rounding noise is no drift, issue 14 item 5). Simulation runs (``sim/``) are not regenerated here: they are
outputs of ``pipeline.py simulate`` (with wall-clock solve times) rebuilt by
``make artifacts``. Each drift is printed as one readable line.

A robot's fault library (``artifacts/<robot>/library.json`` and ``library/``, the shared eMPC
tables included) is rebuilt from design/libraries.yaml (K, tuning file) and compared like a case:
the plan, the dispatch table, the case files, the shared tables and the C package always; of the
entry designs only the first one (``--library one``, the default: the others are reused where a
job's key, the hash of its inputs and of the code, and its files are unchanged), all (``--library
all``) or none (``--library none``); a reused entry (its files match its manifest's sha256 sums) is not compared
again. ``--only NAME`` checks one artifact folder (a case, or a robot and its library).
"""

import json
import re
import sys
import tempfile
from pathlib import Path

from design.artifacts import SIM_DIR
from design.errors import InputError
from design.sources import ROOT

REL_TOL = 1e-6
ABS_TOL = 1e-8
NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")
SKIP = {"manifest.json"}


def _close(a, b):
    return abs(a - b) <= ABS_TOL + REL_TOL * max(abs(a), abs(b))


def diff_json(a, b, where, out):
    if isinstance(a, bool) or isinstance(b, bool) or isinstance(a, str) or a is None:
        if a != b:
            out.append(f"{where}: committed {a!r}, regenerated {b!r}")
    elif isinstance(a, int) and isinstance(b, int):
        if a != b:
            out.append(f"{where}: committed {a!r}, regenerated {b!r}")
    elif isinstance(a, (int, float)) and isinstance(b, (int, float)):
        if not _close(float(a), float(b)):
            out.append(f"{where}: committed {a!r}, regenerated {b!r} (beyond tolerance)")
    elif isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in b:
                out.append(f"{where}/{k}: only in the committed file")
            elif k not in a:
                out.append(f"{where}/{k}: only in the regenerated file")
            else:
                diff_json(a[k], b[k], f"{where}/{k}", out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{where}: committed length {len(a)}, regenerated {len(b)}")
        else:
            for i, (x, y) in enumerate(zip(a, b)):
                diff_json(x, y, f"{where}[{i}]", out)
    elif type(a) is not type(b):
        out.append(f"{where}: committed {type(a).__name__}, regenerated {type(b).__name__}")


def diff_text(a, b, where, out):
    la, lb = a.splitlines(), b.splitlines()
    if len(la) != len(lb):
        out.append(f"{where}: committed {len(la)} lines, regenerated {len(lb)}")
        return
    for n, (x, y) in enumerate(zip(la, lb), 1):
        if x == y:
            continue
        if NUMBER.sub("#", x) != NUMBER.sub("#", y):
            out.append(f"{where}:{n}: committed   {x.strip()}\n{' ' * len(where)}  regenerated {y.strip()}")
            continue
        for u, v in zip(NUMBER.findall(x), NUMBER.findall(y)):
            if u != v and not _close(float(u), float(v)):
                out.append(f"{where}:{n}: number {u} -> {v} beyond tolerance")
                break


def diff_folders(committed, regenerated, label, verified=()):
    """``verified``: relative folder prefixes whose files are known identical (a fault-library entry
    reused because its manifest's sha256 sums match): present in both, not compared again."""
    committed, regenerated = Path(committed), Path(regenerated)
    files_a = {p.relative_to(committed).as_posix() for p in committed.rglob("*") if p.is_file()
               and not p.name.startswith(".") and p.relative_to(committed).parts[0] != SIM_DIR}
    files_b = {p.relative_to(regenerated).as_posix() for p in regenerated.rglob("*") if p.is_file()
               and not p.name.startswith(".")}
    out = [f"{label}/{f}: only in the committed artifacts" for f in sorted(files_a - files_b)]
    out += [f"{label}/{f}: missing from the committed artifacts" for f in sorted(files_b - files_a)]
    for f in sorted(files_a & files_b):
        if f.split("/")[-1] in SKIP or f.startswith(tuple(verified)):
            continue
        pa, pb = committed / f, regenerated / f
        if f.endswith(".json"):
            try:
                ja = json.loads(pa.read_text())
            except json.JSONDecodeError as exc:
                out.append(f"{label}/{f}: committed file is not valid JSON ({exc})")
                continue
            jb = json.loads(pb.read_text())
            if isinstance(ja, dict) and isinstance(ja.get("sha256"), dict) and isinstance(jb, dict):
                out += _hash_drift(ja, committed, pa, f"{label}/{f} (committed)")
                out += _hash_drift(jb, regenerated, pb, f"{label}/{f} (regenerated)")
                ja, jb = dict(ja, sha256=sorted(ja["sha256"])), dict(jb, sha256=sorted(jb.get("sha256", {})))
            diff_json(ja, jb, f"{label}/{f}", out)
        elif f.endswith((".png",)):
            continue
        else:
            diff_text(pa.read_text(), pb.read_text(), f"{label}/{f}", out)
    return out


def _hash_drift(d, root, path, where):
    """The sha256 sums a JSON records (codegen.json) must match the files they name (relative to
    the case folder or to the JSON's folder). Between committed and regenerated only the names
    are compared: the files themselves are compared number by number, and a last digit flipped by
    rounding noise changes the sum (issue 14 item 5)."""
    import hashlib
    out = []
    # relative to the case folder: the compared folder, or (a fault-library entry's
    # library/entries/<case>/c/codegen.json) a folder between it and the JSON
    bases = [Path(root), *(p for p in Path(path).parents if p.is_relative_to(root) and p != Path(root))]
    for rel, digest in sorted(d["sha256"].items()):
        f = next((b / rel for b in bases if (b / rel).is_file()), None)
        if f is None:
            out.append(f"{where}/sha256/{rel}: names no file")
        elif hashlib.sha256(f.read_bytes()).hexdigest() != digest:
            out.append(f"{where}/sha256/{rel}: does not match the file")
    return out


def check_artifacts(art, only=(), library="one", jobs=1, progress=None):
    """Regenerate each artifact folder of ``art`` (those named in ``only``, or all) into a temporary
    directory from the case or robot file in design/ that produces it, and diff (diff_folders).
    ``library``: the fault-library entries designed again ("one", "all" or "none"). Returns the drift
    lines; prints one "check NAME: ok | N differences" line per folder on stderr."""
    folders = sorted(p for p in Path(art).iterdir() if p.is_dir() and not p.name.startswith("."))
    unknown = sorted(set(only) - {p.name for p in folders})
    if unknown:
        raise InputError("--only", ", ".join(unknown), f"no such folder in {art}")
    drift = []
    with tempfile.TemporaryDirectory() as tmpdir:
        for folder in (p for p in folders if not only or p.name in only):
            out = Path(tmpdir) / folder.name
            verified = _regenerate(folder, out, Path(tmpdir), (library, jobs, progress), drift)
            if verified is None:
                continue
            d = diff_folders(folder, out, f"artifacts/{folder.name}", verified)
            print(f"check {folder.name}: {'ok' if not d else f'{len(d)} differences'}", file=sys.stderr)
            drift += d
    return drift


def _regenerate(folder, out, tmp, how, drift):
    """One folder of check_artifacts into ``out``: a case's stages, or a robot's scenario table and
    fault library. Returns the prefixes of library entries reused (files match manifests), or None
    (with a drift line) when no file in design/ produces the folder."""
    from design.artifacts import write_json
    from design.case import load_case
    from design.scenarios.robot import load_robot
    from design.scenarios.table import scenario_table
    from design.stages import STAGES, run_stages
    case_file = ROOT / "design" / "cases" / f"{folder.name}.yaml"
    robot_file = ROOT / "design" / "robots" / f"{folder.name}.yaml"
    if case_file.exists():
        out.mkdir()
        run_stages(load_case(case_file), out, [s.name for s in STAGES])
        return []
    if robot_file.exists():
        write_json(out / "scenarios.json", scenario_table(load_robot(robot_file)))
        return _check_library(folder, tmp, robot_file, how, drift)
    drift.append(f"{folder.name}: no case or robot file in design/ produces it")
    return None


def _check_library(folder, tmp, robot_file, how, drift):
    """Regenerate a robot's library (its recorded K, tuning) into TMP/<robot>/, in artifacts/ also
    check design/libraries.yaml; returns the prefixes of the entries reused (files match manifests)."""
    from design.library.committed import committed_libraries
    from design.library.jobs import regenerate_library, spec_drift
    library, jobs, progress = how
    if folder.parent.resolve() == (ROOT / "artifacts").resolve():
        drift += spec_drift(folder, committed_libraries().get(folder.name), f"artifacts/{folder.name}")
    if not (folder / "library.json").exists():
        return []
    _, timings = regenerate_library(folder, tmp, robot_file, library, jobs, progress)
    return [f"library/entries/{n}/" for n, (_, outcome) in timings.items() if outcome == "reused"]
