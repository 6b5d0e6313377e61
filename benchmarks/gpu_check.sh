#!/usr/bin/env bash
# The single-GPU check, in one call of at most 5 minutes on a machine with an NVIDIA GPU:
#   1. correctness: the sphere scene at 64^3, 10 paper steps on numpy and on cupy from the same
#      start; relative differences of A(t) and of the fields <= 1e-10 (float64), <= 1e-4 (float32);
#   2. ms per step at 128^3 and 256^3 in both precisions, the FFT floor (the step's own
#      transforms run bare through cupy.fft), their ratio, the peak GPU memory;
#   3. tests/test_gpu.py, when pytest is installed.
# Needs only a Python with numpy and cupy (mpi4py, mpi4py-fft, numexpr, h5py optional; Python
# >= 3.11 for tomllib); it installs nothing and runs the package from src/.
# Usage: benchmarks/gpu_check.sh [--sizes 128 256] [--steps 20] ...   (PYTHON=... to choose)
set -uo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-}
if [ -z "$PY" ]; then
    for c in .venv/bin/python python3 python; do
        if command -v "$c" >/dev/null 2>&1 && "$c" -c "import cupy" >/dev/null 2>&1; then PY=$c; break; fi
    done
fi
if [ -z "$PY" ]; then
    echo "gpu_check: no Python with CuPy found (pip install cupy-cuda12x, or set PYTHON=...)" >&2
    exit 2
fi
command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
export PYTHONPATH="$PWD/src${PYTHONPATH:+:$PYTHONPATH}" OMP_NUM_THREADS=1
t0=$SECONDS
timeout 240 "$PY" -m phagompi.commands.gpucheck "$@"
status=$?
if "$PY" -c "import pytest" >/dev/null 2>&1; then
    # --noconftest: tests/conftest.py needs mpi4py, which this machine may lack
    timeout 50 "$PY" -m pytest --noconftest -q -p no:cacheprovider tests/test_gpu.py || status=1
fi
echo "gpu_check: exit status $status, $((SECONDS - t0)) s"
exit $status
