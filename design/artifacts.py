"""Deterministic artifact I/O: JSON whose floats round-trip (``repr``), no
timestamps, no absolute paths, provenance in every file, atomic writes (a
temporary file or directory, then rename), and a manifest of sha256 sums."""

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from design import TOOL_VERSION
from design.errors import InputError

_UMASK = os.umask(0o022)
os.umask(_UMASK)


def jsonable(obj):
    """Plain JSON types; numpy scalars/arrays become Python floats/ints/lists."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        value = float(obj)
        if value == 0.0:
            return 0.0          # no "-0.0" churn in diffs
        return value
    return obj


SIM_DIR = "sim"


def provenance(inputs_sha256):
    return {"inputs_sha256": inputs_sha256, "tool_version": TOOL_VERSION}


def check_provenance(data, case, path):
    """InputError unless the artifact ``data`` (read from ``path``) was written by this tool version
    (its schema) from the bytes of ``case``'s case and robot files."""
    prov = data.get("provenance") if isinstance(data, dict) else None
    rerun = f"rerun `pipeline.py run {case.source}`"
    if not isinstance(prov, dict):
        raise InputError(path, "provenance", "missing: not an artifact of this tool")
    if prov.get("tool_version") != TOOL_VERSION:
        raise InputError(path, "provenance.tool_version", f"written by version {prov.get('tool_version')!r}, "
                         f"this is {TOOL_VERSION} (another schema): {rerun}")
    if prov.get("inputs_sha256") != case.inputs_sha256:
        raise InputError(path, "provenance.inputs_sha256", f"made from other inputs (case or robot file "
                         f"changed): {rerun}")


def _scalar(v):
    return v is None or isinstance(v, (bool, int, float, str))


def _flat(v):
    """A scalar, a list of scalars or a matrix (list of lists of scalars): written on one line."""
    return _scalar(v) or (isinstance(v, list) and all(
        _scalar(x) or (isinstance(x, list) and all(_scalar(y) for y in x)) for x in v))


def _one(v):
    return json.dumps(v, allow_nan=False, ensure_ascii=True)


def _lines(v, depth, in_list):
    """Compact, diffable JSON: numeric arrays on one line, a record of a table (a dict in a list
    whose values are all flat) on one line, everything else one key or item per line."""
    pad = " " * (depth + 1)
    if _flat(v) or (in_list and isinstance(v, dict) and all(_flat(x) for x in v.values())):
        return _one(v)
    if isinstance(v, dict):
        if not v:
            return "{}"
        items = [f"{pad}{_one(k)}: {_lines(x, depth + 1, False)}" for k, x in v.items()]
        return "{\n" + ",\n".join(items) + "\n" + " " * depth + "}"
    items = [pad + _lines(x, depth + 1, True) for x in v]
    return "[\n" + ",\n".join(items) + "\n" + " " * depth + "]"


def dumps(obj):
    """Artifact JSON text: floats by ``repr`` (round-trip), no NaN/inf, ASCII, LF, final newline."""
    return _lines(jsonable(obj), 0, False) + "\n"


def write_atomic(path, content):
    """Write str (UTF-8, LF) or bytes to a temporary file beside ``path``, then rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = content.encode("utf-8") if isinstance(content, str) else content
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, 0o666 & ~_UMASK)       # mkstemp makes 0600; artifacts are shared files
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json(path, obj):
    write_atomic(path, dumps(obj))


def read_json(path):
    return json.loads(Path(path).read_text(encoding="utf-8"))


def sha256_file(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def write_manifest(folder, inputs_sha256):
    """``manifest.json``: every design file of the folder (but itself) with its sha256.
    Simulation runs (``sim/``) are outputs of ``pipeline.py simulate``, not of the design
    stages, and carry their own provenance in their metrics.json."""
    folder = Path(folder)
    files = sorted(p for p in folder.rglob("*") if p.is_file() and p.name != "manifest.json"
                   and not p.name.startswith(".") and p.relative_to(folder).parts[0] != SIM_DIR)
    entries = {p.relative_to(folder).as_posix(): sha256_file(p) for p in files}
    write_json(folder / "manifest.json", {"provenance": provenance(inputs_sha256), "files": entries})


class CreatedDirs:
    """Create ``path`` and its missing parents; if the block fails, remove again the directories this
    created (those left empty), so a failed run leaves nothing behind."""

    def __init__(self, path):
        self.path = Path(path)
        self.created = []

    def __enter__(self):
        p = self.path
        while not p.exists():
            self.created.append(p)           # deepest first
            p = p.parent
        self.path.mkdir(parents=True, exist_ok=True)
        return self.path

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            for p in self.created:
                try:
                    p.rmdir()
                except OSError:             # not empty (another writer) or gone: keep the rest
                    break
        return False


class StagingDir:
    """Build a folder in a temporary sibling directory; on success replace the target
    folder by it in one rename, on failure leave the target untouched."""

    def __init__(self, target):
        self.target = Path(target)

    def __enter__(self):
        self.parents = CreatedDirs(self.target.parent)
        self.parents.__enter__()
        self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.", dir=self.target.parent))
        os.chmod(self.tmp, 0o777 & ~_UMASK)
        if self.target.exists():          # keep stage files that this run does not rebuild
            shutil.copytree(self.target, self.tmp, dirs_exist_ok=True)
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.parents.__exit__(exc_type, exc, tb)
            return False
        old = None
        if self.target.exists():
            old = self.target.with_name(f".{self.target.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(self.target, old)
        os.replace(self.tmp, self.target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return False
