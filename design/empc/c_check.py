"""The compiled generated C of a case's eMPC law table, called from Python (issue 14 item 4:
`pipeline.py verify CASE --json` evaluates it on the verification samples).

    compiled_evaluator(c_dir, case_name, precision) -> f(X) -> (status (k,), u (k x nu))

The case package's fsmpc_<case>.c and the fixed runtime sources beside it are compiled with the
flight flags (-std=c99 -O2 -Wall -Wextra -Wconversion -Werror -pedantic) into a shared library in
a temporary folder; statuses are the runtime's (0 OK, 1 outside the partition, ...).
"""
from __future__ import annotations

import ctypes
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from design.codegen.runtime import RUNTIME_SOURCES
from design.errors import DesignError

CFLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Wconversion", "-Werror", "-pedantic", "-fPIC", "-shared"]


def compiled_evaluator(c_dir, case_name, precision):
    c_dir = Path(c_dir)
    src = c_dir / f"fsmpc_{case_name}.c"
    cc = shutil.which("cc")
    if cc is None:
        raise DesignError("verify: no C compiler 'cc' on PATH to compile the generated C")
    if not src.exists():
        raise DesignError(f"verify: {src} does not exist: run the codegen stage first")
    with tempfile.TemporaryDirectory(prefix="fsmpc_verify_") as tmp:
        lib = Path(tmp) / "libcase.so"
        cmd = [cc, *CFLAGS, f"-DFSMPC_REAL_IS_FLOAT={int(precision == 'float')}", "-o", str(lib), str(src),
               *[str(c_dir / f) for f in RUNTIME_SOURCES], "-lm"]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise DesignError(f"verify: compiling {src} failed:\n{res.stderr}")
        dll = ctypes.CDLL(str(lib))            # loaded: the mapping outlives the removed file
    fn = getattr(dll, f"fsmpc_{case_name}_empc_evaluate")
    fn.restype = ctypes.c_int32
    dt = np.float32 if precision == "float" else np.float64

    def evaluate(X, nu):
        X = np.atleast_2d(np.asarray(X, float))
        status = np.zeros(len(X), dtype=np.int32)
        U = np.full((len(X), nu), np.nan)
        u = np.zeros(nu, dt)
        law = ctypes.c_int32(-1)
        for k, x in enumerate(X):
            xc = np.ascontiguousarray(x, dt)
            status[k] = fn(xc.ctypes.data_as(ctypes.c_void_p), u.ctypes.data_as(ctypes.c_void_p), ctypes.byref(law))
            if status[k] == 0:
                U[k] = u
        return status, U
    return evaluate
