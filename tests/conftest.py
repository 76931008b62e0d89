import os
import re
import subprocess
import sys
import threading
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
KTH = ROOT / "design" / "robots" / "kth_freeflyer.yaml"
ASTROBEE = ROOT / "design" / "robots" / "astrobee_planar.yaml"
APPENDIX_B = ROOT / "design" / "cases" / "appendix_b.yaml"


def _one_highs_options_manager():
    """scipy 1.17's HiGHS wrapper builds a fresh HighsOptionsManager (the table of every HiGHS
    option, only read: option types and value checks) once per linprog call and once more per
    option passed, ~30 % of a small LP's time; the mpQP and geometry tests solve thousands of small LPs.
    The tests share one manager: the same checks, the same LP, the same result."""
    try:
        from scipy.optimize._highspy import _highs_options as hopt
        shared = hopt.HighsOptionsManager()
    except (ImportError, AttributeError):
        return
    hopt.HighsOptionsManager = lambda: shared


_one_highs_options_manager()


def run_cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, str(ROOT / "pipeline.py"), *map(str, args)], cwd=cwd,
                          capture_output=True, text=True)


def run_main(*args):
    """``pipeline.py ARGS`` in this process (no interpreter start and imports, ~1.3 CPU s a call):
    the same main(), exit status (argparse's SystemExit included), stdout and stderr, with every
    Python warning written to stderr as the command line would print it. For matrices of bad
    inputs; the process itself (entry point, exit status) is tested through run_cli."""
    import contextlib
    import io
    import warnings
    import pipeline
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
            warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            code = pipeline.main([str(a) for a in args])
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
    for w in caught:
        err.write(pipeline._warning_line(w.message, w.category, w.filename, w.lineno, w.line))  # as __main__
    return subprocess.CompletedProcess(["pipeline.py", *map(str, args)], code, out.getvalue(), err.getvalue())


@pytest.fixture
def write_case(tmp_path):
    """Write a case file (dict, YAML-dumped) next to a copy-free robot reference."""
    import yaml

    def _write(data, name="case.yaml"):
        path = tmp_path / name
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        return path
    return _write


@pytest.fixture
def appendix_b_dict():
    import yaml
    data = yaml.safe_load(APPENDIX_B.read_text())
    data["robot"] = str(KTH)
    return data


@pytest.fixture(scope="session")
def appendix_b_orbit():
    """virtual_fault.json of Appendix B as the orbit stage writes it now (not the committed file)."""
    import json
    from design.artifacts import dumps
    from design.case import load_case
    from design.orbit.stage import orbit_stage
    return json.loads(dumps(orbit_stage(load_case(APPENDIX_B))))


@pytest.fixture(scope="session")
def appendix_b_tuning():
    """The tuning of design/cases/appendix_b.yaml."""
    from design.case import load_case
    return load_case(APPENDIX_B).tuning


def kappa2_orbit_data(orbit):
    """kappa2's orbit inputs (design.kappa2.stage.upstream_inputs of virtual_fault.json) without the
    interpretation, as design_kappa2 takes them."""
    from design.kappa2.stage import upstream_inputs
    return {k: v for k, v in upstream_inputs(orbit).items() if k != "interpretation"}


def cylinder_geometry(orbit, interpretation, k_w=0.1):
    """The cylinder partition's InputGeometry (design/kappa2/cylinder.py) of virtual_fault.json."""
    from design.kappa2 import cylinder as cyl
    from design.kappa2.stage import upstream_inputs
    up = upstream_inputs(orbit)
    A, b = cyl.input_set_ucheck(up["A_U"], up["b_U"], up["M"], interpretation)
    return cyl.InputGeometry(A, b, up["omega0"], up["radius"], up["delta"], k_w)


@pytest.fixture(scope="session")
def voronoi_4d():
    """The synthetic coupled 4-state partition (design/codegen/synth.py: 40 Voronoi cells, seed 3)
    and its law table, built once per session (the n-D law tree takes ~4 CPU s): (regions, table).
    Shared by the codegen (kth_diag), artifact round-trip and law-tree tests; they only read it."""
    from design.codegen.synth import voronoi_regions
    from design.empc.laws import law_table
    regions = voronoi_regions(4, 40, seed=3)[0]
    return regions, law_table(regions)


@pytest.fixture(scope="session")
def cases(tmp_path_factory, c_build, voronoi_4d):
    """The generated and compiled C cases of tests/codegen_harness.py (appendix_b, appendix_b_f32,
    kth_diag, astrobee_c2), built once per session for tests/test_codegen*.py; afterwards the max
    C-vs-Python error per function is printed (pytest -s)."""
    from codegen_harness import build_cases, print_report
    yield build_cases(tmp_path_factory.mktemp("codegen"), c_build, voronoi_4d)
    print_report()


@pytest.fixture(scope="session")
def quick_library(tmp_path_factory):
    """Issue 13: the KTH K = 2 library plan with two representatives designed (F11 = F21 = F_max,
    F11 = F31 = F_max) at a short eMPC horizon (5: congruence does not need 50). Returns
    (plan, library folder, tuning mapping). Each job runs as `pipeline.py library-job CASE` in this
    process (run_main: no interpreter start and imports, ~3 CPU s a job); the jobs as processes
    (run_jobs, the `library` command) are run by make test's `pipeline.py check --library all`."""
    from design.library.plan import plan_library
    from design.library.jobs import case_name, library_tuning, write_jobs
    from design.scenarios.robot import load_robot
    robot = load_robot(KTH)
    tuning, t, _ = library_tuning(APPENDIX_B, [(("kappa2", "empc", "horizon"), 5)])
    plan = plan_library(robot, 2, t.radius)
    lib = tmp_path_factory.mktemp("library") / "kth_freeflyer" / "library"
    jobs = write_jobs(plan, KTH, tuning, lib)
    wanted = {case_name(robot, c.representative) for c in plan.classes
              if c.representative in (((0, 1.75), (2, 1.75)), ((0, 1.75), (4, 1.75)))}
    for case, _ in (j for j in jobs if j[0].stem in wanted):
        r = run_main("library-job", case)
        assert r.returncode == 0, f"library-job {case.name} failed ({r.returncode}):\n{r.stdout}{r.stderr}"
    return plan, lib, tuning


# --- pytest-xdist: one worker per module ------------------------------------------------------
def pytest_collection_modifyitems(config, items):
    """With --dist loadgroup (pytest.ini) every test module runs on one worker, so its module-scoped
    fixtures are built once, not once per worker; modules that share an expensive session fixture
    name one xdist_group (e.g. "codegen_cases") and run on one worker together."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))


# --- CPU time per test (wall-clock durations mean little on a loaded machine) -----------------
# FSMPC_TEST_CPU=N prints the N tests with the most CPU seconds (this process and its children:
# compilers, command lines), setup and call together, at the end of the run.
_CPU = {}


def _cpu_now():
    import resource
    import time
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    start = _cpu_now()
    yield
    _CPU[item.nodeid] = _cpu_now() - start


def pytest_terminal_summary(terminalreporter):
    import os
    n = int(os.environ.get("FSMPC_TEST_CPU", "0") or 0)
    if n <= 0 or not _CPU:
        return
    terminalreporter.write_sep("=", f"most CPU seconds per test (of {sum(_CPU.values()):.1f} in {len(_CPU)} tests)")
    for nodeid, cpu in sorted(_CPU.items(), key=lambda kv: -kv[1])[:n]:
        terminalreporter.write_line(f"{cpu:8.2f}s cpu  {nodeid}")


# --- compiled C objects, once per session --------------------------------------------------
# The fixed runtime is byte-identical in every case package: its objects are compiled once per
# (compiler, flags, source bytes, bytes of the headers it includes) and linked into every library
# that needs them; the compilers run two at a time (2 cores). The headers are the closure of the
# source's #include "..." lines, resolved as the compiler does (the including file's folder, then
# the -I folders in order): a case's own header beside a runtime source does not enter that
# source's key (it did: every case recompiled the whole runtime). A quoted include found nowhere
# (the compiler will fail on it) or a forced -include hashes every header of those folders.
_INCLUDE = re.compile(r'^\s*#\s*include\s*"([^"]+)"', re.M)


def _include_dirs(flags):
    dirs = [Path(flags[i + 1]) for i, f in enumerate(flags[:-1]) if f == "-I"]
    return dirs + [Path(f[2:]) for f in flags if f.startswith("-I") and len(f) > 2]


def _included_headers(src, dirs):
    """[(include name, bytes)] of the quoted-include closure of src (each header searched in its
    includer's folder, then ``dirs``), or None if one is found nowhere."""
    seen, out, todo = set(), [], [Path(src)]
    while todo:
        current = todo.pop()
        for name in _INCLUDE.findall(current.read_text(errors="replace")):
            found = next((d / name for d in [current.parent, *dirs] if (d / name).is_file()), None)
            if found is None:
                return None
            if found.resolve() not in seen:
                seen.add(found.resolve())
                out.append((name, found.read_bytes()))
                todo.append(found)
    return out


def _object_key(cc, flags, src):
    import hashlib
    src, flags = Path(src), [str(f) for f in flags]
    h = hashlib.sha256("\0".join([str(cc), *flags]).encode())
    h.update(src.read_bytes())
    dirs = _include_dirs(flags)
    headers = None if "-include" in flags else _included_headers(src, dirs)
    if headers is None:
        headers = [(p.name, p.read_bytes()) for d in [src.parent, *dirs] for p in sorted(Path(d).glob("*.h"))]
    for name, data in sorted(headers):
        h.update(name.encode() + b"\0" + data + b"\0")
    return h.hexdigest()[:24]


@pytest.fixture(scope="session")
def c_build(tmp_path_factory):
    """build(cc, flags, sources, out, libs=("-lm",), shared=True, source_flags=None): compile each
    source with flags (cached objects; ``source_flags`` maps a source's file name to extra flags for
    it alone, e.g. a -D only that file reads), link them into out (a shared library, or an
    executable); returns out. A compiler error fails the test with its message."""
    from concurrent.futures import ThreadPoolExecutor
    objects = tmp_path_factory.mktemp("objects")

    def compile_one(cc, flags, src):
        obj = objects / f"{Path(src).stem}.{_object_key(cc, flags, src)}.o"
        if not obj.exists():
            tmp = obj.with_suffix(f".tmp{threading.get_ident()}.o")
            r = subprocess.run([str(cc), *map(str, flags), "-c", "-o", str(tmp), str(src)], capture_output=True,
                               text=True)
            if r.returncode != 0:
                return f"compiling {src} failed ({r.returncode}):\n{r.stdout}{r.stderr}"
            os.replace(tmp, obj)
        return obj

    def build(cc, flags, sources, out, libs=("-lm",), shared=True, source_flags=None):
        flags = [str(f) for f in flags] + (["-fPIC"] if shared else [])
        extra = {k: [str(f) for f in v] for k, v in (source_flags or {}).items()}
        with ThreadPoolExecutor(2) as pool:
            objs = list(pool.map(lambda s: compile_one(cc, flags + extra.get(Path(s).name, []), s), sources))
        errors = [o for o in objs if isinstance(o, str)]
        if errors:
            pytest.fail("\n".join(errors))
        link = [str(cc), *flags, *(["-shared"] if shared else []), "-o", str(out), *map(str, objs), *libs]
        r = subprocess.run(link, capture_output=True, text=True)
        if r.returncode != 0:
            pytest.fail(f"linking {out} failed ({r.returncode}):\n{r.stdout}{r.stderr}")
        return out
    return build
