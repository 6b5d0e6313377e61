#!/usr/bin/env bash
# Work-precision study of the time schemes on whole runs: the demo to t = 30 s, the
# r_c 14 / r_p 10 sphere to t = 100 s, the space error at dx 0.8/0.57/0.4 and the paper's
# setting's cost per step; about 30 minutes on 1 rank of the loaded 2-core machine.
# Writes benchmarks/out/wp.json and benchmarks/out/wp.png and
# prints the table.
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p benchmarks/out
mpirun -n "${NP:-1}" .venv/bin/phagompi bench wp --json benchmarks/out/wp.json --plot benchmarks/out/wp.png
