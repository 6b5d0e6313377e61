#!/bin/bash
# The hard cases at the top of the range (docs/benchmarks.md, "Hard cases at the top of the
# range"): alpha 8 and 10 on the scenes of Figs. 1C, 1E, 3 and 4, each in its figure's box at
# dx 0.8 to its figure's time, on the full box, with the resolution monitor: a case whose tail
# crosses output.tail_threshold (5e-3), or that stops unstable, continues on the 1.5x finer
# grid from its last checkpoint before the crossing (`phagompi sweep --refine 1`).  No A_full
# reference (`numerics.reference = "none"`: at alpha 8 the reference is a hard case of its own,
# docs/benchmarks.md "Hard cases on refined grids"): the rows give how far each ran, its grid,
# tail and P, not A.  Each scene
# is a two-case sweep over model.alpha; its finished rows go into TABLES/SCENE.csv (default
# docs/data/top-of-range of this tree), which a later run skips.
#   bash benchmarks/top_of_range.sh OUT [SCENE ...]        (default: every scene below)
#   .venv/bin/python benchmarks/top_of_range_table.py      (the table of docs/benchmarks.md)
set -u
out=$1; shift
export OMP_NUM_THREADS=1
here=$(cd "$(dirname "$0")/.." && pwd)
tables=${TABLES:-$here/docs/data/top-of-range}
mkdir -p "$out" "$tables"
source "$(dirname "$0")/figure_boxes.sh"
scenes=("$@")
[ ${#scenes[@]} -gt 0 ] || scenes=(prolate-tip prolate-side oblate-bottom spherocylinder
                                   two-beads-90 two-beads-45 two-beads-180 substrate)
for s in "${scenes[@]}"; do
  set -- ${FIGURE_BOX[$s]}
  n=$1; c=$2; t=$3; shift 3
  {
    echo "name = \"top-of-range-$s\""
    echo "base = \"$s\""
    echo "[vary]"
    echo "model.alpha = [8, 10]"
  } > "$out/$s.toml"
  sets=(--set "grid.n=$n" --set grid.dx=0.8 --set time.t_end=$t --set grid.symmetry=none
        --set time.output_every=0.5 --set time.progress_every=10 --set output.checkpoint_every=5
        --set output.snapshot_every=0 --set output.tail_threshold=5e-3
        --set numerics.reference=none)
  [ "$c" = - ] || sets+=(--set "cell.center=$c")
  for extra in "$@"; do sets+=(--set "$extra"); done
  .venv/bin/phagompi sweep "$out/$s.toml" --refine 1 --out "$out/$s" \
    --table "$tables/$s.csv" "${sets[@]}" > "$out/$s.log" 2>&1
  echo "$s: exit $? $(date +%H:%M:%S)"
done
