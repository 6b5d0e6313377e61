#!/usr/bin/env bash
# Where a distributed transform's time goes: benchmarks/transposes.py on 1 and
# 2 ranks, twice, alternating; the Grid's transforms (pencil, slab, 1 and 2 FFTW threads) and
# mpi4py-fft's stages and redistributions (Alltoallw against packed Alltoallv; the Grid's
# rows on 2 ranks with each PHAGOMPI_TRANSFER); one serial
# transform alone against two at once, one per core (contention).  About 5 min
# on a quiet 2-core machine.  Usage: benchmarks/transposes.sh [SIZES]   (default "128 256")
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1
PY=$PWD/.venv/bin/python
SIZES=${1:-128 256}
echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"
for rep in 1 2; do
    $PY benchmarks/transposes.py grid $SIZES
    PHAGOMPI_TRANSFER=alltoallw .venv/bin/mpiexec -n 2 $PY benchmarks/transposes.py grid $SIZES
    PHAGOMPI_TRANSFER=packed .venv/bin/mpiexec -n 2 $PY benchmarks/transposes.py grid $SIZES
    $PY benchmarks/transposes.py $SIZES
    .venv/bin/mpiexec -n 2 $PY benchmarks/transposes.py $SIZES
    $PY benchmarks/transposes.py contention $SIZES
    .venv/bin/mpiexec -n 2 $PY benchmarks/transposes.py contention $SIZES
done
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
