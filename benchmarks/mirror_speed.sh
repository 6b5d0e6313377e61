#!/bin/bash
# The quarter (or half) box against the full box, side by side (docs/benchmarks.md,
# "Mirror-symmetric boxes"): each run twice, alternating, one rank; the wall of each and the load.
#   bash benchmarks/mirror_speed.sh [OUT] [RANKS]    (default out/mirror-speed, 1 rank)
#   CASES="demo fig2 twobeads" by default: the demo (quarter box), the Fig. 2 box to 20 s
#   (quarter), two-beads-90 to 30 s (half box: it is symmetric about y = 0, L/2 only)
set -u
out=${1:-out/mirror-speed}; np=${2:-1}
mkdir -p "$out"
export OMP_NUM_THREADS=1
launch() { if [ "$np" -gt 1 ]; then .venv/bin/mpiexec -n "$np" "$@"; else "$@"; fi; }
declare -A scene=([demo]=demo [fig2]=sphere [twobeads]=two-beads-90)
declare -A sym=([demo]=xy [fig2]=xy [twobeads]=y)
declare -A sets=(
  [demo]=""
  [fig2]="--set grid.n=[56,56,72] --set grid.dx=0.8 --set cell.center=[22.4,22.4,18.4] --set time.t_end=20 --set numerics.reference=none"
  [twobeads]="--set grid.n=[64,48,64] --set grid.dx=0.8 --set time.t_end=30 --set numerics.reference=none"
)
for rep in 1 2; do
  for c in ${CASES:-demo fig2 twobeads}; do
    for s in none ${sym[$c]}; do
      set -f                                       # the [..] of the sets are values, not globs
      launch .venv/bin/phagompi run ${scene[$c]} ${sets[$c]} --set grid.symmetry=$s \
        --set output.checkpoint_every=0 --out "$out/$c-$s" --overwrite > "$out/$c-$s.log" 2>&1
      set +f
      echo "$c $s: $(grep -o '[0-9]* steps, [0-9]* RHS evaluations, [0-9.]* s wall' "$out/$c-$s.log"), load $(cut -d' ' -f1 /proc/loadavg)"
    done
  done
done
