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
from pathlib import Path

from design.artifacts import SIM_DIR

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
