#!/bin/bash
# The resolution monitor's calibration (docs/convergence.md, "The resolution monitor"): five
# scenes, each at three or four spacings of one box with `phagompi converge`, then
# benchmarks/tail_calibration.py tabulates each grid's worst spectral tail against the space
# error of A and plots it.  The demo with each grid's own A_full; the others without a reference
# (the overlap's space error, divided by the A_full of the scene's dx 0.8 reference, which
# tail_calibration.py computes: the error of A at a fixed A_full).  Two queues of one rank.
#   bash benchmarks/tail_calibration.sh [OUT]     (default out/calibration)
#   .venv/bin/python benchmarks/tail_calibration.py OUT docs/img/tail-calibration.png
set -u
out=${1:-out/calibration}
mkdir -p "$out"
export OMP_NUM_THREADS=1
C=".venv/bin/phagompi converge"
T="--set time.output_every=0.5 --set time.progress_every=5 --set output.checkpoint_every=0"
N="--set numerics.reference=none"
F2="--set 'grid.n=[56,56,72]' --set grid.dx=0.8 --set 'cell.center=[22.4,22.4,18.4]'"
S3="--set model.alpha=8 --set 'grid.n=[48,48,56]' --set grid.dx=0.8 --set 'cell.center=[19.2,19.2,17.6]'"
queue_a() {
  [ -f "$out/demo/converge.csv" ] || $C demo --dx 1.0 0.8 0.571 0.4 $T --out "$out/demo" --no-plot > "$out/demo.log" 2>&1
  for a in 4 8; do
    eval $C sphere --dx 0.8 0.533 0.4 $F2 --set model.alpha=$a --set time.t_end=25 $T $N \
      --out "$out/fig2-a$a" --no-plot > "$out/fig2-a$a.log" 2>&1
  done
}
queue_b() {
  # the small bead at alpha 8 stops at dx 0.8: that grid alone, its tail at the stop kept
  eval .venv/bin/phagompi run small-sphere $S3 --set time.t_end=25 $T $N \
    --out "$out/small-a8-dx0.8" --overwrite > "$out/small-a8-dx0.8.log" 2>&1
  eval $C small-sphere --dx 0.64 0.533 0.4 $S3 --set time.t_end=25 $T $N --out "$out/small-a8" \
    --no-plot > "$out/small-a8.log" 2>&1
  eval $C prolate-tip --dx 0.8 0.533 0.4 --set "'grid.n=[48,48,76]'" --set grid.dx=0.8 \
    --set "'cell.center=[19.2,19.2,18.4]'" --set time.t_end=10 $T $N --set grid.symmetry=xy \
    --out "$out/prolate-tip" \
    --no-plot > "$out/prolate-tip.log" 2>&1
}
case "${2:-both}" in
  a) queue_a ;;
  b) queue_b ;;
  *) queue_a & queue_b & wait ;;
esac
echo done
