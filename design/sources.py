"""The source files a module of design/ depends on: its import graph (function-local imports
included), read from the source text with ``ast`` (nothing is imported). Used for the make
dependencies and content hashes of the stages (design/stages.py) and by the layout tests."""
import ast
import functools
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DESIGN = ROOT / "design"


def module_name(path):
    """``design/kappa2/stage.py`` -> ``design.kappa2.stage``; a package's ``__init__.py`` -> the package."""
    parts = Path(path).resolve().relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path, modules):
    """Modules of design/ imported anywhere in ``path`` (``from pkg import mod`` resolves to the module)."""
    name = module_name(path)
    return {m for m in _imported_names(str(path), path.read_text(encoding="utf-8"))
            if m in modules and m != name}


@functools.lru_cache(maxsize=None)
def _imported_names(path, text):
    """Every module name an import in ``text`` (the source of ``path``) names, resolved; parsed once
    per process and source text (a library job hashes the closure of its stages, ~1 CPU s a parse
    of design/)."""
    path = Path(path)
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(text, str(path))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(parent + ([base] if base else []))
            found.add(base)
            found |= {f"{base}.{a.name}" for a in node.names}
    return frozenset(found)


def module_files():
    """{module name: path} of every module under design/."""
    return {module_name(p): p for p in sorted(DESIGN.rglob("*.py"))}


def import_graph():
    """{module: set of design modules it imports}."""
    modules = module_files()
    return {m: _imports(p, modules) for m, p in modules.items()}


def find_cycle(graph):
    """One import cycle as a list of modules (first == last), or None (iterative depth-first search)."""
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


def source_closure(modules, graph=None):
    """Repository-relative paths (sorted) of ``modules``, everything they import transitively, and
    the ``__init__.py`` of every package on the way (Python runs those on import)."""
    graph = import_graph() if graph is None else graph
    files = module_files()
    seen, todo = set(), list(modules)
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        if m not in graph:
            raise KeyError(f"no module {m} under design/")
        seen.add(m)
        parts = m.split(".")
        todo += [".".join(parts[:k]) for k in range(1, len(parts))] + sorted(graph[m])
    return sorted(files[m].relative_to(ROOT).as_posix() for m in seen)
