"""Issue 14 item 5: `pipeline.py check` of committed cases with the design regenerated on other
BLAS kernels / thread counts (`make check-repro`).

    .venv/bin/python bench/check_repro.py [--cases appendix_b,appendix_b_long] [--fresh-reference]
                                         [--work DIR]

For each case and each variant (OPENBLAS_CORETYPE=Prescott; OPENBLAS_NUM_THREADS=2) it runs
`pipeline.py check --artifacts DIR` where DIR holds only that case's committed folder (a symbolic
link to artifacts/CASE), so the check regenerates exactly that case under the variant's
environment and compares it with the committed files (numbers to the published tolerance).
The normalized eMPC table memo (build/empc_tables) is redirected to a fresh directory per run
(FSMPC_EMPC_TABLES), so every run solves its mpQP on its own kernel. With --fresh-reference the
reference is first regenerated into WORK with the default kernel and one thread (for a working
tree whose solver changed since the artifacts were committed). Exit status 1 when any check fails.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VARIANTS = {"prescott": {"OPENBLAS_CORETYPE": "Prescott", "OPENBLAS_NUM_THREADS": "1"},
            "threads2": {"OPENBLAS_NUM_THREADS": "2"}}


def _env(extra, memo):
    base = {k: v for k, v in os.environ.items() if not k.startswith("OPENBLAS_")}
    return {**base, "OPENBLAS_NUM_THREADS": "1", **extra, "FSMPC_EMPC_TABLES": str(memo)}


def _run(cmd, env, log):
    t = time.time()
    with open(log, "w") as fh:
        rc = subprocess.run(cmd, env=env, cwd=ROOT, stdout=fh, stderr=subprocess.STDOUT).returncode
    return rc, time.time() - t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="appendix_b")
    ap.add_argument("--fresh-reference", action="store_true")
    ap.add_argument("--work", default=None, help="scratch directory (default: a temporary one)")
    args = ap.parse_args(argv)
    work = Path(args.work or tempfile.mkdtemp(prefix="check_repro_"))
    work.mkdir(parents=True, exist_ok=True)
    py, ok = sys.executable, True
    for case in args.cases.split(","):
        ref = ROOT / "artifacts" / case
        if args.fresh_reference:
            out = work / "reference"
            rc, dt = _run([py, "pipeline.py", "run", f"design/cases/{case}.yaml", "--out", str(out)],
                          _env({}, work / "memo_reference"), work / f"{case}_reference.log")
            print(f"{case}: reference regenerated (default kernel, 1 thread): exit {rc}, {dt:.0f} s")
            if rc != 0:
                return 1
            ref = out / case
        for name, extra in VARIANTS.items():
            art = work / name / "art"
            art.mkdir(parents=True, exist_ok=True)
            link = art / case
            if link.is_symlink() or link.exists():
                link.unlink()
            link.symlink_to(ref.resolve(), target_is_directory=True)
            log = work / f"{case}_{name}.log"
            rc, dt = _run([py, "pipeline.py", "check", "--artifacts", str(art)],
                          _env(extra, work / f"memo_{name}_{case}"), log)
            ok &= rc == 0
            tail = log.read_text().strip().splitlines()[-1:] or [""]
            print(f"{case} {name} ({' '.join(f'{k}={v}' for k, v in extra.items())}): check exit {rc} "
                  f"in {dt:.0f} s: {tail[0]}  (log {log})")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
