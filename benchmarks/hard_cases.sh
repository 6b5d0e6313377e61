#!/usr/bin/env bash
# Full-size versions of the hard cases of tests/test_stability.py (paper geometry, r_c 14).
# For each case: the adaptive scheme, then paper and etdrk2 at a fixed dt; prints, per run, the
# final A, P, the volume error and rho's range, or the instability message.
#   benchmarks/hard_cases.sh                 # 256^3, dx 0.4 (the paper's grid): hours per case
#   N=128 DX=0.8 T_END=20 benchmarks/hard_cases.sh   # a workstation-sized version
set -uo pipefail
cd "$(dirname "$0")/.."
N=${N:-256}; DX=${DX:-0.4}; T_END=${T_END:-50}; DT=${DT:-0.02}; NP=${NP:-2}
common=(--set grid.n=$N --set grid.dx=$DX --set time.t_end=$T_END --set time.output_every=1
        --set output.checkpoint_every=0 --set numerics.reference_dt=${REF_DT:-0.01} ${EXTRA:-})
declare -A cases=(
  [alpha10]="sphere --set model.alpha=10"
  [kappa18]="sphere --set model.kappa=18 --set particles.0.kappa=18"
  [lambda50]="sphere --set model.lambda=50"
  [stiff-mu]="sphere --set model.mu=1.0"
  [beads-nearly-touching]="two-beads-45 --set particles.1.theta=28"
  [thin-spherocylinder]="spherocylinder --set particles.0.radius=2 --set particles.0.length=8"
  [large-bead]="large-sphere"
  [surface-tension]="sphere --set model.surface_tension_correction=true"
)
mkdir -p benchmarks/out
for name in "${!cases[@]}"; do
  for scheme in adaptive paper etdrk2; do
    out=benchmarks/out/hard-$name-$scheme
    # shellcheck disable=SC2086
    mpirun -n "$NP" .venv/bin/phagompi run ${cases[$name]} "${common[@]}" --set time.scheme=$scheme \
        --set time.dt=$DT --out "$out" --overwrite > "$out.log" 2>&1
    echo "$name $scheme: exit $? $(grep -E '^done|stopped' "$out.log" | tail -1)"
  done
done
