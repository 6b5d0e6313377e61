#!/usr/bin/env bash
# Transform and model-step timings on 1 and 2 ranks, one after the other in one session.
# Usage: benchmarks/fft_and_step.sh [sizes...]   (default: 64 128)
set -euo pipefail
cd "$(dirname "$0")/.."
sizes=${*:-64 128}
for np in 1 2; do
    mpirun -n "$np" .venv/bin/phagompi bench fft --n $sizes --repeat 10
    mpirun -n "$np" .venv/bin/phagompi bench step --n $sizes --steps 10
done
