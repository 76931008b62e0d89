"""Architecture of design/ (issue 15): no import cycle between modules (function-local imports
included), no module over 450 lines, every module in a subpackage except the shared infrastructure."""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DESIGN = ROOT / "design"
MAX_LINES = 450
# Over the limit for now, with the reason; the entry goes when the module is split.
OVERSIZE = {}
TOP_LEVEL = {"__init__", "artifacts", "case", "check", "errors", "progress", "stages", "validate"}


def _module_name(path):
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path, modules):
    """Modules of design/ imported anywhere in ``path`` (``from pkg import mod`` resolves to the module)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[:len(package.split(".")) - node.level + 1] + ([base] if base else []))
            found.add(base)
            found |= {f"{base}.{a.name}" for a in node.names}
    return {m for m in found if m in modules and m != name}


def import_graph():
    files = sorted(DESIGN.rglob("*.py"))
    modules = {_module_name(p): p for p in files}
    return {m: _imports(p, modules) for m, p in modules.items()}


def find_cycle(graph):
    """One import cycle as a list of modules, or None (iterative depth-first search)."""
    state = {}
    for root in sorted(graph):
        if root in state:
            continue
        stack = [(root, iter(sorted(graph[root])))]
        state[root] = "open"
        while stack:
            node, it = stack[-1]
            nxt = next(it, None)
            if nxt is None:
                state[node] = "done"
                stack.pop()
            elif state.get(nxt) == "open":
                path = [n for n, _ in stack]
                return path[path.index(nxt):] + [nxt]
            elif nxt not in state:
                state[nxt] = "open"
                stack.append((nxt, iter(sorted(graph[nxt]))))
    return None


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
