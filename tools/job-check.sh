#!/usr/bin/env bash
# jobs/long-run.slurm outside SLURM, PHAGOMPI_LAUNCHER=mpirun on 2 ranks (tools/cluster-check.sh
# runs it as the cluster user; it works on the Debian stack too).  From any directory:
#   bash tools/job-check.sh [OUTDIR]
# SIGUSR1 to the job's shell (what sbatch --signal=B:USR1@600 does) must stop the run with a
# checkpoint, run.status "interrupted" and exit status 4 (not requeued outside SLURM); the
# second start (what the requeue does) must resume it to the end, run.status "done", exit 0.
# Exit status 0 only then.  Under a real SLURM: tools/slurm-test.sh (make test-slurm).
set -u
out=${1:-$HOME/phagompi-job-check}
rm -rf "$out"
export SLURM_NTASKS=2 PHAGOMPI_LAUNCHER=mpirun
jobs=$(dirname "$0")/../jobs
bash "$jobs/long-run.slurm" demo --out "$out" --set grid.n=32 --set cell.radius=5 --set particles.0.radius=2 \
    --set numerics.reference=none --set time.t_end=400 --set time.dt=0.02 --set output.checkpoint_every=0 &
job=$!
for _ in $(seq 600); do
    [ "$(cat "$out/observables.csv" 2>/dev/null | wc -l)" -ge 4 ] && break
    sleep 0.2
done
kill -USR1 "$job"
wait "$job"
first_exit=$?
first=$(cat "$out/run.status" 2>/dev/null)
ckpt=$(ls "$out/checkpoints" 2>/dev/null | paste -sd ' ')
bash "$jobs/long-run.slurm" demo --out "$out" --set time.t_end=2
last_exit=$?
last=$(cat "$out/run.status" 2>/dev/null)
echo "job check: after SIGUSR1 exit $first_exit, run.status ${first:-none}, checkpoint ${ckpt:-none}; after the second start exit $last_exit, run.status ${last:-none}"
[ "$first_exit" = 4 ] && [ "$first" = interrupted ] && [ -n "$ckpt" ] && [ "$last_exit" = 0 ] && [ "$last" = done ]
