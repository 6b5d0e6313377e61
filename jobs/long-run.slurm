#!/bin/bash
# A long phagompi run that checkpoints before walltime and requeues itself to resume.
#   sbatch jobs/long-run.slurm SCENE OUTDIR [--set key=value ...]
# SLURM sends SIGUSR1 to the tasks 10 minutes before the time limit; phagompi agrees on it on
# every rank, writes a checkpoint, writes "interrupted" to OUTDIR/run.status and stops; this
# script then requeues the job, and the next start resumes from the newest valid checkpoint.
# With PHAGOMPI_LAUNCHER=mpirun (jobs/launch.sh) submit with --signal=B:USR1@600 instead.
#SBATCH --job-name=phagompi-long
#SBATCH --time=24:00:00
#SBATCH --ntasks=16
#SBATCH --cpus-per-task=1
#SBATCH --signal=USR1@600
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --output=phagompi-long-%j.out
set -uo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
. jobs/launch.sh              # phagompi_launch: srun, or PHAGOMPI_LAUNCHER=mpirun
export OMP_NUM_THREADS=1
scene=$1; out=$2; shift 2

if ls "$out"/checkpoints/ckpt_*.h5 >/dev/null 2>&1; then
    phagompi_launch .venv/bin/phagompi resume "$out" "$@"
else
    phagompi_launch .venv/bin/phagompi run "$scene" --out "$out" "$@"
fi
status=$?
state=$(cat "$out/run.status" 2>/dev/null || echo unknown)
echo "phagompi exit status $status, run.status: $state"
if [ "$state" = "interrupted" ] || [ "$state" = "running" ]; then
    phagompi_requeue
fi
exit 0
