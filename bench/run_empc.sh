#!/usr/bin/env bash
# Benchmark our explicit-MPC solver against PPOPT (see bench/bench_empc.py).
# PPOPT lives only in bench/.venv-ppopt, created here on first use; the project venv is not touched.
# Usage: bench/run_empc.sh [extra bench_empc.py args]; env: EMPC_BENCH_HORIZONS,
# EMPC_BENCH_PPOPT_TIMEOUT (s, default 400), EMPC_BENCH_UMAX, EMPC_BENCH_SAMPLES, PYTHON.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(dirname "$here")"
venv="$here/.venv-ppopt"
project_python="${PYTHON:-$root/.venv/bin/python}"

if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import ppopt, daqp, cvxopt" 2>/dev/null; then
    echo "creating $venv (PPOPT 1.6.12 with the free back-ends DAQP and GLPK/cvxopt)" >&2
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet --upgrade pip
    "$venv/bin/pip" install --quiet "numpy==2.4.6" "scipy==1.17.1" "ppopt==1.6.12" \
        "daqp==0.11.0" "cvxopt==1.3.3" "quadprog==0.1.14"
fi

# One BLAS thread per process: the solver does many small dense operations, for which
# OpenBLAS threads only contend (2 cores).
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
exec "$project_python" "$here/bench_empc.py" --ppopt-python "$venv/bin/python" "$@"
