"""Architecture of design/ (issue 15): no import cycle between modules (function-local imports
included), no module over 450 lines (in design/, tests/, bench/ and pipeline.py), no function over
80 lines or with more than 10 parameters, every module in a subpackage except the shared
infrastructure."""
import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from design.sources import DESIGN, find_cycle, import_graph, source_closure  # noqa: E402

MAX_LINES = 450
MAX_FUNCTION_LINES = 80
MAX_PARAMETERS = 10            # self/cls not counted
HAND_WRITTEN = [ROOT / "pipeline.py", *sorted((ROOT / "design").rglob("*.py")), *sorted((ROOT / "tests").glob("*.py")),
                *sorted((ROOT / "bench").glob("*.py"))]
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
    too_long = {p.relative_to(ROOT).as_posix(): n for p in HAND_WRITTEN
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


def _oversized_functions(path, root=ROOT):
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            a = node.args
            names = [x.arg for x in (*a.posonlyargs, *a.args, *a.kwonlyargs)] + [x.arg for x in (a.vararg, a.kwarg) if x]
            params = len([n for n in names if n not in ("self", "cls")])
            lines = node.end_lineno - node.lineno + 1
            if lines > MAX_FUNCTION_LINES or params > MAX_PARAMETERS:
                out.append(f"{path.relative_to(root).as_posix()}:{node.lineno} {node.name}: {lines} lines, "
                           f"{params} parameters")
    return out


def test_function_sizes():
    big = [f for p in HAND_WRITTEN for f in _oversized_functions(p)]
    assert not big, f"functions over {MAX_FUNCTION_LINES} lines or {MAX_PARAMETERS} parameters: {big}"


def test_oversized_function_finder(tmp_path):
    p = tmp_path / "m.py"
    p.write_text("def f(" + ", ".join(f"a{i}" for i in range(11)) + "):\n    pass\n\n\n"
                 "class C:\n    def g(self, " + ", ".join(f"b{i}" for i in range(10)) + "):\n"
                 + "        x = 1\n" * 80)
    assert _oversized_functions(p, tmp_path) == ["m.py:1 f: 2 lines, 11 parameters", "m.py:6 g: 81 lines, 10 parameters"]
