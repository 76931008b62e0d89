"""Architecture of design/ (issue 15): no import cycle between modules (function-local imports
included), no module over 450 lines, every module in a subpackage except the shared infrastructure."""
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from design.sources import DESIGN, find_cycle, import_graph, source_closure  # noqa: E402

MAX_LINES = 450
# Over the limit for now, with the reason; the entry goes when the module is split.
OVERSIZE = {}
TOP_LEVEL = {"__init__", "artifacts", "case", "check", "errors", "makerules", "progress", "sources", "stages",
             "validate"}


def test_no_import_cycle():
    assert find_cycle(import_graph()) is None, " -> ".join(find_cycle(import_graph()))


def test_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_module_sizes_and_subpackages():
    too_long = {p.relative_to(ROOT).as_posix(): n for p in DESIGN.rglob("*.py")
                if (n := len(p.read_text().splitlines())) > MAX_LINES
                and p.relative_to(ROOT).as_posix() not in OVERSIZE}
    assert not too_long, f"modules over {MAX_LINES} lines: {too_long}"
    loose = sorted(p.stem for p in DESIGN.glob("*.py") if p.stem not in TOP_LEVEL)
    assert not loose, f"modules outside a subpackage: {loose}"
    packages = [p for p in DESIGN.iterdir() if (p / "__init__.py").exists()]
    assert len(packages) >= 6


def test_source_closure_follows_imports():
    files = source_closure(["design.kappa1.stage"])
    assert "design/kappa1/stage.py" in files and "design/kappa1/__init__.py" in files
    assert "design/orbit/orbit_model.py" in files and "design/__init__.py" in files     # imported
    assert not any(f.startswith(("design/sim/", "design/codegen/")) for f in files)     # not imported
