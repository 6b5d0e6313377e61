#!/bin/bash
# The uptake diagram (Fig. 2C) case by case, each bead in a box that fits it, at dx 0.8, with
# the settled stop and the resolution monitor (docs/reproduction.md, "Fig. 2C").  Every finished
# case goes into the committed table (--table), which later runs skip: run it again anywhere.
#   bash benchmarks/uptake_diagram.sh TABLE OUT CASE...     (case indices of `phagompi sweep
#   uptake-diagram --dry-run`; SETTLE=0.02 by default; SYMMETRY: the box, grid.symmetry
#   (docs/core.md): by default `case`, the quarter box (xy) for alpha <= 6 and the full box
#   (none) for alpha >= 7, whose full-box runs break the mirror symmetry (an off-axis actin cap,
#   docs/reproduction.md); xy or none for every case; the settled
#   stop tried from SETTLE_AFTER = 400 s on, the paper's run time: an extrapolation sees one
#   relaxation, not a later stage, docs/reproduction.md)
set -u
table=$1; out=$2; shift 2
settle=${SETTLE:-0.02}
choice=${SYMMETRY:-case}
export OMP_NUM_THREADS=1
for i in "$@"; do
  r=$(( i % 10 + 2 ))                      # particles.0.radius 2..11, the inner loop
  sym=$choice                              # alpha 0.5, 1, 2, ..., 10: index i / 10 >= 7 is alpha >= 7
  if [ "$choice" = case ]; then
    if [ $(( i / 10 )) -ge 7 ]; then sym=none; else sym=xy; fi
  fi
  if [ $r -le 5 ]; then box="[48,48,56]"; c="[19.2,19.2,17.6]"
  elif [ $r -le 8 ]; then box="[48,48,64]"; c="[19.2,19.2,17.6]"
  else box="[56,56,72]"; c="[22.4,22.4,18.4]"; fi
  .venv/bin/phagompi sweep uptake-diagram --case "$i" --table "$table" --refine 1 \
    --out "$out/box${box//[^0-9]/-}-settle$settle-sym$sym" --set "grid.n=$box" --set grid.dx=0.8 \
    --set "grid.symmetry=$sym" \
    --set "cell.center=$c" --set time.t_end=1500 --set time.settle_err=$settle \
    --set time.settle_after=${SETTLE_AFTER:-400} \
    --set numerics.reference_dt=0.02 --set output.tail_threshold=${THRESHOLD:-5e-3} \
    > "$out/case$i.log" 2>&1
  echo "case $i: exit $? $(date +%H:%M:%S)"
done
