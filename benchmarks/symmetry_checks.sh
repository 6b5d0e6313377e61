#!/bin/bash
# Each built-in scene whose bodies are mirror-symmetric about x = 0, L/2 and y = 0, L/2, on the
# full box (grid.symmetry = "none") in its figure's box at dx 0.8 to its figure's time: does the
# state keep the symmetry (asym_p and asym_rho of observables.csv at round-off), or does it
# break (the first time either passes 1e-6)?  docs/core.md, "Mirror-symmetric boxes".
#   bash benchmarks/symmetry_checks.sh OUT [SCENE ...]
#   .venv/bin/python benchmarks/symmetry_checks.py OUT        (the table)
set -u
out=$1; shift
export OMP_NUM_THREADS=1
mkdir -p "$out"
source "$(dirname "$0")/figure_boxes.sh"
scenes=("$@")
[ ${#scenes[@]} -gt 0 ] || scenes=(demo spherocylinder prolate-tip prolate-side oblate-bottom
                                   oblate-rim substrate small-sphere sphere large-sphere)
for s in "${scenes[@]}"; do
  set -- ${FIGURE_BOX[$s]}
  n=$1; c=$2; t=$3; shift 3
  sets=(--set grid.symmetry=none --set time.t_end=$t --set time.output_every=1
        --set time.progress_every=50 --set output.checkpoint_every=0 --set output.snapshot_every=0
        --set numerics.reference=none)
  [ "$n" = - ] || sets+=(--set "grid.n=$n" --set grid.dx=0.8)
  [ "$c" = - ] || sets+=(--set "cell.center=$c")
  for extra in "$@"; do sets+=(--set "$extra"); done
  .venv/bin/phagompi run "$s" "${sets[@]}" --out "$out/$s" --overwrite > "$out/$s.log" 2>&1
  echo "$s: exit $? $(date +%H:%M:%S)"
done
