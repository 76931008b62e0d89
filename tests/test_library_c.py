"""Issue 13: the C package of a fault library (dispatch runtime + library data + entries),
compiled with strict flags, against the Python reference (design/library/dispatch.py), under valgrind and
ASan/UBSan. A missing compiler or valgrind fails the tests (nothing is skipped)."""
import ctypes
import shutil
import subprocess

import numpy as np
import pytest

from conftest import ROOT
from design.library.dispatch import DispatchedController, EntryController, dispatch
from design.library.plan import plan_json
from design.codegen.library import package_defines, write_library_c
from design.codegen.stage import RUNTIME_SOURCES
from design.library.jobs import case_name
from design.orbit.orbit_model import robot_state

# one pytest-xdist worker designs the quick library (conftest `quick_library`, ~12 CPU s)
pytestmark = pytest.mark.xdist_group("quick_library")

STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wconversion", "-Werror", "-pedantic"]
NOT_IN_LIBRARY, NOT_MICRO_ORBIT, NOT_AVAILABLE = 16, 17, 19
# the tests on the designed quick library (two entries designed, compiled with the dispatch
# runtime) are end-to-end: run by `make test` (pytest.ini)
LIBRARY = pytest.mark.integration


def require(tool):
    path = shutil.which(tool)
    if path is None:
        pytest.fail(f"'{tool}' is not on PATH: the library C tests need it (apt-get install gcc valgrind)")
    return path


def run(cmd):
    res = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
    if res.returncode != 0:
        pytest.fail(f"command failed ({res.returncode}): {' '.join(map(str, cmd))}\n{res.stdout}\n{res.stderr}")
    return res


class Handle(ctypes.Structure):
    _fields_ = [("lib", ctypes.c_void_p), ("entry", ctypes.c_void_p), ("element", ctypes.c_void_p),
                ("entry_index", ctypes.c_uint32), ("element_index", ctypes.c_uint32), ("kind", ctypes.c_int32)]


@pytest.fixture(scope="module")
def package(quick_library):
    plan, lib, _ = quick_library
    data = plan_json(plan)
    data["provenance"] = {"inputs_sha256": "0" * 64}
    for c, e in zip(plan.classes, data["entries"]):
        name = case_name(plan.robot, c.representative)
        if (lib / "entries" / name / "summary.json").exists():
            e["files"] = f"library/entries/{name}"
    write_library_c(data, lib, plan.robot)
    cdir = lib / "c"
    entry_dirs = sorted(p.parent for p in lib.glob("entries/*/c/codegen.json"))
    return plan, lib, data, cdir, entry_dirs


def _objects(cc, cdir, entry_dirs, out, extra=()):
    inc = ["-I", cdir] + [a for d in entry_dirs for a in ("-I", d)] + package_defines(cdir)
    objs = []
    for src, flags in [(cdir / f, STRICT) for f in RUNTIME_SOURCES] + \
            [(cdir / "fsmpc_library.c", STRICT), (cdir / "fsmpc_kth_freeflyer_library.c", STRICT)] + \
            [(d / f"fsmpc_{d.parent.name}.c", STRICT) for d in entry_dirs]:
        obj = out / (src.stem + ".o")
        run([cc, *flags, *extra, "-O1", "-fPIC", *inc, "-c", "-o", obj, src])
        objs.append(obj)
    return objs


@pytest.fixture(scope="module")
def clib(package, tmp_path_factory):
    cc = require("cc")
    plan, lib, data, cdir, entry_dirs = package
    out = tmp_path_factory.mktemp("libc")
    so = out / "libfsmpc_kth_library.so"
    run([cc, "-shared", "-o", so, *_objects(cc, cdir, entry_dirs, out), "-lm"])
    return ctypes.CDLL(str(so))


def _dispatch_c(clib, mask, stuck):
    h = Handle()
    arr = (ctypes.c_double * 8)(*stuck)
    st = clib.fsmpc_kth_freeflyer_dispatch(ctypes.c_uint32(mask), arr, ctypes.byref(h))
    return st, h


@LIBRARY
def test_c_dispatch_equals_python_for_every_scenario(package, clib):
    plan, lib, data, _, _ = package
    robot = plan.robot
    for c in plan.classes:
        for m in c.members:
            mask = sum(1 << i for i, _ in m.faults)
            stuck = np.zeros(robot.n)
            for i, f in m.faults:
                stuck[i] = f
            st, h = _dispatch_c(clib, mask, stuck)
            ref = dispatch(data, robot, dict(m.faults))
            assert st == 0 and ref.status == "ok"
            assert (h.entry_index, h.element_index) == (ref.entry["id"], ref.element)
    # statuses: not 0 / f_max, three failures, unknown bits
    assert _dispatch_c(clib, 0b10001, [0.5, 0, 0, 0, 1.75, 0, 0, 0])[0] == NOT_IN_LIBRARY
    assert _dispatch_c(clib, 0b111, [0.0] * 8)[0] == NOT_IN_LIBRARY
    assert _dispatch_c(clib, 1 << 9, [0.0] * 8)[0] == NOT_IN_LIBRARY
    st, h = _dispatch_c(clib, 0b1, [1.75 * (1 - 5e-10)] + [0.0] * 7)
    assert st == 0


@LIBRARY
def test_c_controllers_equal_python_reference(package, clib):
    """kappa_fb and the eMPC terminal controller through the dispatch (isometry in and out), for every
    member of the designed classes (rotations and reflections), against design/library/dispatch.py."""
    plan, lib, data, _, _ = package
    robot = plan.robot
    rng = np.random.default_rng(7)
    clib.fsmpc_lib_kappa_fb.argtypes = clib.fsmpc_lib_empc_terminal.argtypes = [
        ctypes.POINTER(Handle), ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_double)]
    n_fb = n_em = 0
    for c in plan.classes:
        folder = lib / "entries" / case_name(robot, c.representative)
        if not (folder / "summary.json").exists():
            continue
        rep = EntryController(folder, robot)
        for m in c.members:
            ref = dispatch(data, robot, dict(m.faults))
            py = DispatchedController(rep, ref.isometry)
            stuck = np.zeros(robot.n)
            for i, f in m.faults:
                stuck[i] = f
            st, h = _dispatch_c(clib, sum(1 << i for i, _ in m.faults), stuck)
            assert st == 0
            for _ in range(60):
                e = np.concatenate([rng.uniform(-0.03, 0.03, 5), rng.uniform(0, 2 * np.pi, 1)])
                x_rep = robot_state(e + np.array([0, 0, 0, 0, rep.omega0, 0]), rep.radius, rep.frame_angle)
                x = _state_out(ref.isometry, x_rep)            # a state near the orbit, in the own frame
                xa = (ctypes.c_double * 6)(*x)
                out = (ctypes.c_double * 8)()
                for fn, pyfn in ((clib.fsmpc_lib_kappa_fb, py.kappa_fb), (clib.fsmpc_lib_empc_terminal, py.empc_terminal)):
                    status = fn(ctypes.byref(h), xa, out)
                    expect = pyfn(x)
                    if np.isnan(expect).any():
                        assert status != 0
                        continue
                    assert status == 0
                    got = np.array(out[:])
                    assert np.abs(got - expect).max() <= 1e-9 * max(1.0, np.abs(expect).max()), (m.faults, x)
                    n_fb += fn is clib.fsmpc_lib_kappa_fb
                    n_em += fn is clib.fsmpc_lib_empc_terminal
    assert n_fb >= 600 and n_em >= 500


def _state_out(iso, x_rep):
    """Inverse of Isometry.state_in (W is an involution, det = +-1)."""
    x_rep = np.asarray(x_rep, float)
    W, d = iso.W, iso.det
    p, v = W @ x_rep[[0, 1]], W @ x_rep[[3, 4]]
    return np.array([p[0], p[1], d * (x_rep[2] - iso.psi), v[0], v[1], d * x_rep[5]])


@LIBRARY
def test_c_package_under_valgrind_and_sanitizers(package, tmp_path):
    cc, vg = require("cc"), require("valgrind")
    plan, lib, data, cdir, entry_dirs = package
    main = ROOT / "tests" / "c" / "library_main.c"
    inc = ["-I", cdir] + [a for d in entry_dirs for a in ("-I", d)]
    for name, extra, runner in (("vg", ["-g"], [vg, "--error-exitcode=1", "--leak-check=full", "-q"]),
                                ("asan", ["-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"], [])):
        out = tmp_path / name
        out.mkdir()
        objs = _objects(cc, cdir, entry_dirs, out, extra)
        exe = out / "library_main"
        run([cc, *STRICT, *extra, "-O1", "-DLIB=fsmpc_kth_freeflyer_library", *inc, "-o", exe, main, *objs, "-lm"])
        res = run([*runner, exe])
        assert "fails 0" in res.stdout and f"rows {data['scenarios']}" in res.stdout, res.stdout


@LIBRARY
def test_c_refuses_fast_math(package, tmp_path):
    cc = require("cc")
    _, _, _, cdir, _ = package
    res = subprocess.run([cc, *STRICT, "-ffast-math", "-I", str(cdir), "-c", "-o", str(tmp_path / "x.o"),
                          str(cdir / "fsmpc_library.c")], capture_output=True, text=True)
    assert res.returncode != 0 and "ffast-math" in res.stderr


def test_c_dispatch_other_layout(tmp_path):
    """The Astrobee layout (K = 2, no designs needed for dispatch): the C dispatch returns, for every
    scenario, the class and element of the Python plan, which test_library checks against `scenarios`."""
    from conftest import ASTROBEE
    from design.library.plan import plan_library
    from design.scenarios.robot import load_robot
    cc = require("cc")
    robot = load_robot(ASTROBEE)
    plan = plan_library(robot, 2, 0.5)
    data = plan_json(plan)
    data["provenance"] = {"inputs_sha256": "0" * 64}
    lib = tmp_path / "astrobee_planar" / "library"
    lib.mkdir(parents=True)
    write_library_c(data, lib, robot)
    cdir = lib / "c"
    so = tmp_path / "libastro.so"
    run([cc, *STRICT, "-O1", "-fPIC", "-shared", "-I", cdir, "-o", so, *[cdir / f for f in RUNTIME_SOURCES],
         cdir / "fsmpc_library.c", cdir / "fsmpc_astrobee_planar_library.c", "-lm"])
    clib = ctypes.CDLL(str(so))
    n = 0
    for row in data["dispatch"]:
        stuck = (ctypes.c_double * robot.n)(*[row["failed"].get(t.name, 0.0) for t in robot.thrusters])
        h = Handle()
        st = clib.fsmpc_astrobee_planar_dispatch(ctypes.c_uint32(row["mask"]), stuck, ctypes.byref(h))
        assert st == 0 and (h.entry_index, h.element_index, h.kind) == \
            (row["class"], row["element"], {"micro_orbit": 0, "nominal": 1}.get(data["entries"][row["class"]]["kind"], 2))
        n += 1
    assert n == data["scenarios"] == 289


def test_entries_share_one_normalized_table(package, tmp_path):
    """Issue 13/14 (READINGS S13.3, S13.4): the two designed entries (same delta, N_hat, Q, R, box
    inactive) reference one a = 1 table, library/tables/empc_<key>.json, each with its own scale;
    the entries' files and C hold no copy of it (their C refuses to compile without the library's
    -D<P>_EMPC_SHARED), the package's library data holds it once."""
    import json
    from design.library.tables import load_entry_partition, table_file
    plan, lib, data, cdir, entry_dirs = package
    parts = [json.loads((d.parent / "empc_partition.json").read_text()) for d in entry_dirs]
    assert len(parts) == 2 and all(set(p["law_table"]) == {"shared", "scale_a"} for p in parts)
    keys = {p["table"]["key"] for p in parts} | {p["law_table"]["shared"]["key"] for p in parts}
    assert len(keys) == 1 and table_file(lib, keys.pop()).is_file()
    assert [p.name for p in (lib / "tables").iterdir()] == [table_file(lib, parts[0]["table"]["key"]).name]
    assert parts[0]["law_table"]["scale_a"] != parts[1]["law_table"]["scale_a"]
    tabs = [load_entry_partition(d.parent / "empc_partition.json").table for d in entry_dirs]
    assert np.array_equal(tabs[0]["law_F"], tabs[1]["law_F"]) and tabs[0]["scale_a"] != tabs[1]["scale_a"]
    text = (cdir / "fsmpc_kth_freeflyer_library.c").read_text()
    assert text.count("shared normalized eMPC table") == 1 and text.count("_law_F[") == 1
    defines = package_defines(cdir)
    assert sorted(defines) == sorted([f"-DFSMPC_{d.parent.name.upper()}_EMPC_SHARED" for d in entry_dirs]
                                     + ["-DFSMPC_REAL_IS_FLOAT=0"])
    cc = require("cc")
    inc = ["-I", cdir, *[a for d in entry_dirs for a in ("-I", d)]]
    for i, d in enumerate(entry_dirs):
        src = d / f"fsmpc_{d.parent.name}.c"
        assert "_law_F[" not in src.read_text()
        res = subprocess.run([cc, *STRICT, *inc, "-c", "-o", tmp_path / f"own{i}.o", src], capture_output=True, text=True)
        assert res.returncode != 0 and "shared one" in res.stderr
        run([cc, *STRICT, "-O2", *inc, *defines, "-c", "-o", tmp_path / f"sh{i}.o", src])