#!/bin/bash
# The quarter box against the full box, side by side (docs/benchmarks.md, "Mirror-symmetric
# boxes"): each run twice, alternating, one rank; the wall of each and the load.
#   bash benchmarks/mirror_speed.sh [OUT] [RANKS]    (default out/mirror-speed, 1 rank)
set -u
out=${1:-out/mirror-speed}; np=${2:-1}
mkdir -p "$out"
export OMP_NUM_THREADS=1
launch() { if [ "$np" -gt 1 ]; then .venv/bin/mpiexec -n "$np" "$@"; else "$@"; fi; }
F2="--set grid.n=[56,56,72] --set grid.dx=0.8 --set cell.center=[22.4,22.4,18.4] --set time.t_end=20 --set numerics.reference=none"
for rep in 1 2; do
  for s in none xy; do
    launch .venv/bin/phagompi run demo --set grid.symmetry=$s --set output.checkpoint_every=0 \
      --out "$out/demo-$s" --overwrite > "$out/demo-$s.log" 2>&1
    echo "demo $s: $(grep -o '[0-9]* steps, [0-9]* RHS evaluations, [0-9.]* s wall' "$out/demo-$s.log"), load $(cut -d' ' -f1 /proc/loadavg)"
  done
  for s in none xy; do
    launch .venv/bin/phagompi run sphere $F2 --set grid.symmetry=$s --set output.checkpoint_every=0 \
      --out "$out/fig2-$s" --overwrite > "$out/fig2-$s.log" 2>&1
    echo "fig2 box to 20 s $s: $(grep -o '[0-9]* steps, [0-9]* RHS evaluations, [0-9.]* s wall' "$out/fig2-$s.log"), load $(cut -d' ' -f1 /proc/loadavg)"
  done
done
