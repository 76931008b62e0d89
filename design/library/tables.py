"""The fault library's shared normalized eMPC tables (issue 13; READINGS S13.1-S13.4).

Entries whose kappa2 table is normalized (``table.kind`` = normalized, READINGS E1) store the same
a = 1 law table but for their scale a. The library stores that table once per ``table.key``, in
``library/tables/empc_<key>.json``, and each entry's ``empc_partition.json`` holds a reference in
place of its ``law_table``:

    "law_table": {"shared": {"key": KEY, "file": "../../tables/empc_KEY.json"}, "scale_a": a}

(the rest of the file, problem data and provenance included, is the entry's own). A job
(``pipeline.py library-job``) runs the stages up to kappa2 and the plot, moves the table out
(``share_table``), then runs codegen and the summary on the resolved table: the entry's C then
holds no copy of the table (its ``fsmpc_<case>_empc`` is defined on the library's one copy,
design/codegen/library.py), and its manifest lists the reference file. Every reader of a library
entry's partition goes through ``load_entry_partition`` (or ``resolve_shared``).
"""
from pathlib import Path

from design.artifacts import check_provenance, dumps, read_json, write_atomic, write_json, write_manifest
from design.empc.artifact import read_empc_partition
from design.errors import DesignError
from design.stages import BY_NAME, STAGES, run_stages

SCHEMA = "fsmpc.empc_shared_table"
SCHEMA_VERSION = 1
TABLES = "tables"
AFTER = ("codegen", "summary")                       # stages run on the resolved shared table
BEFORE = tuple(s.name for s in STAGES if s.name not in AFTER)   # on the entry's own table


def table_file(lib, key):
    return Path(lib) / TABLES / f"empc_{key}.json"


def shared_key(partition_json):
    """The key of a library entry's reference (None when the entry stores its own table)."""
    ref = partition_json.get("law_table", {}).get("shared")
    return ref.get("key") if isinstance(ref, dict) else None


def share_table(folder, lib):
    """Move a normalized table of ``folder``/empc_partition.json into LIB/tables/empc_<key>.json
    (written when its bytes differ: all entries of one key design the same a = 1 table) and leave
    the reference. Returns the key, or None for an entry with its own table (kept as it is)."""
    path = Path(folder) / "empc_partition.json"
    data = read_json(path)
    lt = data["law_table"]
    if data["table"].get("kind") != "normalized" or "scale_a" not in lt:
        return None
    key = data["table"]["key"]
    doc = {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, "key": key, "axes": data["axes"],
           "regions": data["regions"], "readings": "READINGS S13.1-S13.4",
           "law_table": {k: v for k, v in lt.items() if k != "scale_a"}}
    target, text = table_file(lib, key), dumps(doc)
    if not target.is_file() or target.read_text() != text:
        write_atomic(target, text)
    rel = Path("..", "..", TABLES, target.name).as_posix()
    write_json(path, {**data, "law_table": {"shared": {"key": key, "file": rel}, "scale_a": lt["scale_a"]}})
    return key


def resolve_shared(data, path):
    """The parsed empc_partition.json ``data`` of ``path`` with a shared table's law_table inlined
    (``law_table.shared`` = key kept as the marker codegen reads); unchanged without a reference.
    A missing or mismatched table file is an error naming both files."""
    ref = data.get("law_table", {}).get("shared")
    if ref is None or "laws" in data["law_table"]:          # its own table, or already inlined
        return data
    where = Path(path)
    if not isinstance(ref, dict) or not isinstance(ref.get("file"), str):
        raise DesignError(f"{where}: law_table.shared: expected {{key, file}}, got {ref!r}")
    tfile = where.parent / ref["file"]
    if not tfile.is_file():
        raise DesignError(f"{where}: law_table.shared.file: {tfile} is missing (the library's shared "
                          "tables/ folder must be kept beside entries/)")
    doc = read_json(tfile)
    if doc.get("schema") != SCHEMA or doc.get("schema_version") != SCHEMA_VERSION:
        raise DesignError(f"{tfile}: schema: expected {SCHEMA!r} version {SCHEMA_VERSION}")
    if not (doc.get("key") == ref.get("key") == data.get("table", {}).get("key")):
        raise DesignError(f"{tfile}: key {doc.get('key')!r} is not the key {ref.get('key')!r} that {where} "
                          f"references (table.key {data.get('table', {}).get('key')!r})")
    if doc.get("axes") != data.get("axes") or doc.get("regions") != data.get("regions"):
        raise DesignError(f"{tfile}: axes/regions do not match {where}")
    return {**data, "law_table": {**doc["law_table"], "scale_a": data["law_table"]["scale_a"],
                                  "shared": ref["key"]}}


def load_entry_partition(path):
    """EmpcPartition of a library entry's (or a case's) empc_partition.json, shared table resolved."""
    return read_empc_partition(resolve_shared(read_json(path), path), path)


def run_entry(case, folder, lib):
    """The stages of one library entry into ``folder``: BEFORE, share the table, AFTER on the
    resolved table (the upstream of design.stages.run_stages, with the table inlined)."""
    folder = Path(folder)
    run_stages(case, folder, BEFORE)
    if share_table(folder, lib) is None:
        run_stages(case, folder, AFTER)
        return
    path = folder / "empc_partition.json"
    named = {"orbit": "virtual_fault.json", "kappa1": "kappa1.json", "kappa2": "kappa2.json"}
    upstream = {k: read_json(folder / f) for k, f in named.items() if (folder / f).is_file()}
    upstream["empc"] = resolve_shared(read_json(path), path)
    for k, data in upstream.items():
        check_provenance(data, case, folder / named.get(k, "empc_partition.json"))
    for fname, content in BY_NAME["codegen"].call(case, upstream).items():
        (write_atomic if isinstance(content, (bytes, str)) else write_json)(folder / fname, content)
    upstream["codegen"] = read_json(folder / "c" / "codegen.json")
    write_json(folder / "summary.json", BY_NAME["summary"].call(case, upstream)["summary.json"])
    write_manifest(folder, case.inputs_sha256)


def referenced(lib):
    """{key: [entry folder names]} of the references under LIB/entries/."""
    out = {}
    for p in sorted((Path(lib) / "entries").glob("*/empc_partition.json")):
        key = shared_key(read_json(p))
        if key:
            out.setdefault(key, []).append(p.parent.name)
    return out
