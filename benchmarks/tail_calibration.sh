#!/bin/bash
# The resolution monitor's calibration (docs/convergence.md, "The resolution monitor"): five
# scenes, each at three or four spacings of one box with `phagompi converge` (each grid its own
# A_full), then benchmarks/tail_calibration.py tabulates each grid's worst spectral tail against
# the space error of A and plots it.  2 ranks; about an hour on a 2-core machine.
#   bash benchmarks/tail_calibration.sh [OUT]     (default out/calibration)
#   .venv/bin/python benchmarks/tail_calibration.py OUT docs/img/tail-calibration.png
set -u
out=${1:-out/calibration}
mkdir -p "$out"
export OMP_NUM_THREADS=1
C=".venv/bin/mpiexec -n 2 .venv/bin/phagompi converge"
T="--set time.output_every=0.5 --set time.progress_every=5 --set output.checkpoint_every=0"
$C demo --dx 1.0 0.8 0.571 0.4 $T --out "$out/demo" --no-plot > "$out/demo.log" 2>&1
for a in 4 8; do
  $C sphere --dx 0.8 0.533 0.4 --set 'grid.n=[56,56,72]' --set grid.dx=0.8 --set 'cell.center=[22.4,22.4,18.4]' \
    --set model.alpha=$a --set time.t_end=25 $T --out "$out/fig2-a$a" --no-plot > "$out/fig2-a$a.log" 2>&1
done
# the small bead at alpha 8 stops at dx 0.8: that grid is run alone, its tail at the stop kept
.venv/bin/mpiexec -n 2 .venv/bin/phagompi run small-sphere --set model.alpha=8 \
  --set 'grid.n=[48,48,56]' --set grid.dx=0.8 --set 'cell.center=[19.2,19.2,17.6]' \
  --set time.t_end=25 $T --out "$out/small-a8-dx0.8" --overwrite > "$out/small-a8-dx0.8.log" 2>&1
$C small-sphere --dx 0.64 0.533 0.4 --set model.alpha=8 --set 'grid.n=[48,48,56]' --set grid.dx=0.8 \
  --set 'cell.center=[19.2,19.2,17.6]' --set time.t_end=25 $T --out "$out/small-a8" --no-plot \
  > "$out/small-a8.log" 2>&1
$C prolate-tip --dx 0.8 0.64 0.533 --set 'grid.n=[48,48,76]' --set grid.dx=0.8 --set 'cell.center=[19.2,19.2,18.4]' \
  --set time.t_end=20 $T --out "$out/prolate-tip" --no-plot > "$out/prolate-tip.log" 2>&1
echo done
