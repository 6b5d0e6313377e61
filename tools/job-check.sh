#!/usr/bin/env bash
# jobs/long-run.slurm outside SLURM, PHAGOMPI_LAUNCHER=mpirun on 2 ranks (tools/cluster-check.sh
# runs it as the cluster user; it works on the Debian stack too).  From the repository root:
#   bash tools/job-check.sh [OUTDIR]
# SIGUSR1 to the job's shell (what sbatch --signal=B:USR1@600 does) must stop the run with a
# checkpoint and run.status "interrupted"; the second start (what the requeue does) must resume
# it to the end, run.status "done".  Exit status 0 only then.
set -u
out=${1:-$HOME/phagompi-job-check}
rm -rf "$out"
export SLURM_NTASKS=2 PHAGOMPI_LAUNCHER=mpirun
bash jobs/long-run.slurm demo "$out" --set grid.n=32 --set cell.radius=5 --set particles.0.radius=2 \
    --set numerics.reference=none --set time.t_end=400 --set time.dt=0.02 --set output.checkpoint_every=0 &
job=$!
for _ in $(seq 600); do
    [ "$(cat "$out/observables.csv" 2>/dev/null | wc -l)" -ge 4 ] && break
    sleep 0.2
done
kill -USR1 "$job"
wait "$job"
first=$(cat "$out/run.status" 2>/dev/null)
ckpt=$(ls "$out/checkpoints" 2>/dev/null | paste -sd ' ')
bash jobs/long-run.slurm demo "$out" --set time.t_end=2
last=$(cat "$out/run.status" 2>/dev/null)
echo "job check: after SIGUSR1 run.status ${first:-none}, checkpoint ${ckpt:-none}; after the second start run.status ${last:-none}"
[ "$first" = interrupted ] && [ -n "$ckpt" ] && [ "$last" = done ]
