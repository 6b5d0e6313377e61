#!/usr/bin/env bash
# Work-precision study of the time schemes on 2 ranks (about 10 minutes on a 2-core machine).
# Writes benchmarks/out/wp.json and benchmarks/out/wp.png and prints the table.
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p benchmarks/out
mpirun -n "${NP:-2}" .venv/bin/phagompi bench wp --json benchmarks/out/wp.json --plot benchmarks/out/wp.png
