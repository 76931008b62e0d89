"""Issue 12: the generated NMPC C packages (templates/runtime/fsmpc_nmpc*.c + the rendered data) of
committed cases: strict builds in both precisions closing the loop, the example under sanitizers
and valgrind, the closed loop in Python and C, the Makefile fragment. The runtime against casadi +
IPOPT: tests/test_nmpc_c.py."""
import hashlib
import json
import os
import subprocess
from pathlib import Path

import pytest

from codegen_harness import require
from conftest import ROOT
from design.case import load_case
from design.errors import DesignError

# the design artifacts the NMPCs are built from (as tests/test_nmpc_c.py: FSMPC_NMPC_TEST_ARTIFACTS)
ARTIFACTS = Path(os.environ.get("FSMPC_NMPC_TEST_ARTIFACTS", ROOT / "artifacts"))
# appendix_b_long's packages: end-to-end on the whole committed case, run by `make test` (pytest.ini)
LONG = pytest.mark.integration


class _Generated(dict):
    """(case, precision) -> (folder, files) or None, each case rendered on first use (a test of
    appendix_b alone does not pay for appendix_b_long's value table)."""

    def __init__(self, tmp_path_factory):
        super().__init__()
        self.tmp = tmp_path_factory

    def __missing__(self, key):
        self.update(_generate(key[0], self.tmp))
        return self[key]


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """The NMPC C of appendix_b (kappa1 ellipsoid, kappa2 polytope) and appendix_b_long (384 rows),
    rendered by the codegen stage's environment, double and float."""
    return _Generated(tmp_path_factory)


def _generate(name, tmp_path_factory):
    """{(name, precision): (folder, files) or None} of one case (see ``generated``)."""
    import json
    from design.codegen.stage import environment
    from design.codegen.nmpc import nmpc_files, runtime_files
    from design.sim.nmpc_c import types_header
    from design.codegen.stage import runtime_files as case_runtime
    out = {}
    case = load_case(ROOT / "design" / "cases" / f"{name}.yaml")
    a = ARTIFACTS / name
    up = {k: json.loads((a / f).read_text()) for k, f in
          (("orbit", "virtual_fault.json"), ("kappa1", "kappa1.json"), ("kappa2", "kappa2.json"))}
    value = up["kappa2"]["terminal_cost"].get("kind") == "empc_closed_loop_cost"
    if value:                       # the value term is the closed-loop cost on the case's law table
        up["empc"] = json.loads((a / "empc_partition.json").read_text())
    for prec in ("double", "float"):
        if value and prec == "float":   # READINGS N9: refused, with a clear error
            with pytest.raises(DesignError, match="double only"):
                nmpc_files(case, up, prec, environment())
            out[name, prec] = None
            continue
        files, _ = nmpc_files(case, up, prec, environment())
        files.update(runtime_files())
        files.update({k: v for k, v in case_runtime().items()                   # fsmpc_runtime.h,
                      if k.endswith(".h") or k in ("c/fsmpc_empc.c", "c/fsmpc_empc_path.c")})
        if value:                   # the case package: fsmpc_<case>.c and the fixed runtime
            files.update({k: v for k, v in case_runtime().items() if k != "c/example_main.c"})
            files.update(_committed_case_data(case, a))
        d = tmp_path_factory.mktemp(f"{name}_{prec}")
        for rel, text in files.items():
            (d / Path(rel).name).write_text(text)
        (d / "fsmpc_types.h").write_text(types_header().read_text())
        out[name, prec] = (d, files)
    return out


def _committed_case_data(case, folder):
    """The case's data files (fsmpc_<case>.{h,c}, example_case.h, Makefile.inc) as committed in
    folder/c, instead of re-rendering a 28 541-region package (~34 CPU s; test_codegen tests the
    renderer, `pipeline.py check` that these files are what it renders now). Stale files fail:
    codegen.json must carry the case's inputs, the current runtime version and each file's sha256."""
    from design.codegen.runtime import RUNTIME_VERSION
    c = folder / "c"
    meta = json.loads((c / "codegen.json").read_text())
    assert meta["provenance"]["inputs_sha256"] == case.inputs_sha256, f"{c}: made from other inputs (stale)"
    assert meta["runtime"]["version"] == RUNTIME_VERSION, f"{c}: runtime version {meta['runtime']['version']} (stale)"
    out = {}
    for rel in (f"c/fsmpc_{case.name}.h", f"c/fsmpc_{case.name}.c", "c/example_case.h", "c/Makefile.inc"):
        text = (folder / rel).read_text()
        assert hashlib.sha256(text.encode()).hexdigest() == meta["sha256"][rel], f"{folder / rel}: edited or stale"
        out[rel] = text
    return out


def _build(d, name, prec, extra=()):
    """The example, each source compiled by its own compiler, two at a time (2 cores), then linked;
    built once per package folder (one precision each) and extra flags (the build test and the
    valgrind test share the plain one)."""
    from concurrent.futures import ThreadPoolExecutor
    from design.sim.nmpc_c import STRICT
    srcs = ["nmpc_example.c"] + sorted(p.name for p in d.glob("fsmpc_*.c"))
    tag = "".join(x.strip("-=,") for x in extra)
    if (d / ("ex" + tag)).exists():
        return d / ("ex" + tag)
    flags = [*STRICT, "-O1", "-g", f"-DFSMPC_REAL_IS_FLOAT={int(prec == 'float')}", *extra]
    objs = [f"{Path(s).stem}.{tag or 'plain'}.o" for s in srcs]
    with ThreadPoolExecutor(2) as pool:
        list(pool.map(lambda so: subprocess.run(["cc", *flags, "-c", "-o", so[1], so[0]], cwd=d, check=True),
                      zip(srcs, objs)))
    exe = d / ("ex" + tag)
    subprocess.run(["cc", *flags, "-o", str(exe), *objs, "-lm"], cwd=d, check=True)
    return exe


@pytest.mark.parametrize("name", ["appendix_b", pytest.param("appendix_b_long", marks=LONG)])
@pytest.mark.parametrize("prec", ["double", "float"])
def test_generated_c_builds_and_closes_the_loop(generated, name, prec):
    """Strict flags in both precisions; the generated .c is data only (no loop); the example closed
    loop converges with no fallback and F in U (float: READINGS N8 for its accuracy)."""
    import re
    if generated[name, prec] is None:
        pytest.skip(f"{name}: the value terminal cost is refused in {prec} (READINGS N9, asserted by the fixture)")
    d, files = generated[name, prec]
    code = re.sub(r"/\*.*?\*/", "", files[f"c/fsmpc_{name}_nmpc.c"], flags=re.S)
    assert not re.search(r"\b(for|while|do)\b", code)
    exe = _build(d, name, prec)
    r = subprocess.run([str(exe)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    fast = subprocess.run(["cc", "-std=c99", "-ffast-math", "-c", "-o", "/dev/null", "fsmpc_nmpc.c"], cwd=d,
                          capture_output=True, text=True)
    assert fast.returncode != 0 and "ffast-math" in fast.stderr


@pytest.mark.integration        # the NMPC example of a committed case under ASan/UBSan (end to end) (pytest.ini)
@pytest.mark.parametrize("name", ["appendix_b", pytest.param("appendix_b_long", marks=LONG)])
def test_example_under_sanitizers(generated, name):
    d, _ = generated[name, "double"]
    exe = _build(d, name, "double", ("-fsanitize=address,undefined", "-fno-sanitize-recover=all"))
    r = subprocess.run([str(exe)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "runtime error" not in r.stderr and "AddressSanitizer" not in r.stderr, r.stderr


@pytest.mark.integration        # the NMPC example of a committed case under valgrind (end to end) (pytest.ini)
def test_example_under_valgrind(generated):
    require("valgrind")
    d, _ = generated["appendix_b", "double"]
    exe = _build(d, "appendix_b", "double")
    r = subprocess.run(["valgrind", "--error-exitcode=9", "--leak-check=full", "-q", str(exe), "30"],
                       capture_output=True, text=True)
    assert r.returncode != 9 and "ERROR SUMMARY" not in r.stderr, r.stderr


@pytest.mark.integration        # the closed loop of a committed case in Python and C (end to end) (pytest.ini)
def test_simulate_runtime_c(tmp_path):
    """`simulate --runtime c` runs the same closed loop: same metrics keys, runtime "c", one solve
    time per step, and the Python run's trajectory to 1e-6 (3 s of kappa1 from Sec. 6.2's inside
    start); --state-box is refused for the C runtime."""
    from design.errors import InputError
    from design.sim.simulate import Experiment, simulate
    case = load_case(ROOT / "design" / "cases" / "appendix_b.yaml")
    start = (0.4, 0.16, 0.08, -0.08, 0.5, 0.0)
    runs = {rt: simulate(case, ROOT / "artifacts", Experiment("k1", "point", start, 3.0, runtime=rt), tmp_path / rt,
                         progress=False) for rt in ("python", "c")}
    p, c = runs["python"], runs["c"]
    assert c["runtime"] == "c" and p["runtime"] == "python" and set(c) == set(p)
    assert len(c["solve_time"]["per_step"]) == c["controller_steps"] == 30
    assert c["constraint_violations"] == 0 and c["fallback_steps"] == 0
    assert abs(c["final_error"] - p["final_error"]) <= 1e-6
    with pytest.raises(InputError, match="state constraint"):
        simulate(case, ROOT / "artifacts", Experiment("k1", "point", start, 1.0, state_box=(1, 1, 1, 1, 1),
                                                      runtime="c"), tmp_path / "box", progress=False)


@pytest.mark.integration        # make builds and runs the committed case's NMPC example (end to end) (pytest.ini)
def test_makefile_fragment_builds_the_example(generated):
    """c/Makefile.nmpc.inc builds and runs the example from another directory (relative paths)."""
    require("make")
    d, _ = generated["appendix_b", "double"]
    r = subprocess.run(["make", "-f", str(d / "Makefile.nmpc.inc"), "fsmpc_appendix_b_nmpc_run",
                        "FSMPC_APPENDIX_B_NMPC_BUILD=" + str(d / "mkbuild")], cwd=d.parent, capture_output=True, text=True)
    assert r.returncode == 0 and "kappa2" in r.stdout, r.stdout + r.stderr
