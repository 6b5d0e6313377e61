#!/bin/bash
# Reduced space-convergence study (docs/benchmarks.md): the demo, t_end 10 s, at
# dx 1.0, 0.8, 0.571, 0.4 (same 32 um box), numerics.static_init smooth and pixel, 2 ranks.
#   bash benchmarks/convergence.sh OUTDIR; .venv/bin/python benchmarks/convergence_table.py OUTDIR smooth pixel
set -e
out=${1:-out/convergence}
mkdir -p "$out"
export OMP_NUM_THREADS=1
for init in smooth pixel; do
  for spec in "32 1.0" "40 0.8" "56 0.5714285714285714" "80 0.4"; do
    set -- $spec
    run=$out/$init-$1
    [ -f $run/run.status ] && grep -q done $run/run.status && continue
    .venv/bin/mpiexec -n 2 .venv/bin/phagompi run demo --set grid.n=$1 --set grid.dx=$2 \
      --set time.t_end=10 --set time.output_every=0.5 --set numerics.reference_dt=0.05 \
      --set numerics.static_init=$init --out $run --overwrite > $run.log 2>&1
  done
done
