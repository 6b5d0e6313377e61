#!/bin/bash
# A long phagompi run that checkpoints before walltime and requeues itself to resume, from any
# directory (relative paths are the submit directory's):
#   sbatch jobs/long-run.slurm SCENE --out DIR [--set key=value ...]
# SLURM sends SIGUSR1 to the tasks 10 minutes before the time limit; phagompi agrees on it on
# every rank, writes a checkpoint, writes "interrupted" to DIR/run.status and exits with 4; this
# script then requeues the job (at most PHAGOMPI_MAX_REQUEUES times, default 10), and the next
# start resumes from the newest valid checkpoint (`phagompi resume DIR` with the same --set:
# a changed scene key is refused).  Any other exit status ends the job with that status, no
# requeue: 0 COMPLETED, 2 (bad input, refused resume), 3 (unstable) or a crash FAILED.
# With PHAGOMPI_LAUNCHER=mpirun submit with --signal=B:USR1@600 instead (jobs/launch.sh).
#SBATCH --job-name=phagompi-long
#SBATCH --time=24:00:00
#SBATCH --ntasks=16
#SBATCH --cpus-per-task=1
#SBATCH --signal=USR1@600
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --output=phagompi-long-%j.out
set -uo pipefail
# the repository: PHAGOMPI_ROOT, else the one this script lies in (SLURM runs a copy of the
# script: then the path it was submitted with, scontrol's Command less the arguments)
job_script=$(scontrol show job "${SLURM_JOB_ID:-none}" 2>/dev/null | sed -n 's/^ *Command=//p' | head -n 1)
while [ ! -f "$job_script" ] && [ "${job_script% *}" != "$job_script" ]; do job_script=${job_script% *}; done
for PHAGOMPI_ROOT in "${PHAGOMPI_ROOT:-}" "$(dirname "${BASH_SOURCE[0]}")/.." "$(dirname "$job_script")/.."; do
    [ -f "$PHAGOMPI_ROOT/jobs/launch.sh" ] && break
done
[ -f "$PHAGOMPI_ROOT/jobs/launch.sh" ] || { echo "phagompi job: repository not found: set PHAGOMPI_ROOT" >&2; exit 2; }
PHAGOMPI_ROOT=$(cd "$PHAGOMPI_ROOT" && pwd)
. "$PHAGOMPI_ROOT/jobs/launch.sh"    # phagompi_args, phagompi_launch, phagompi_finish

phagompi_args "$@"
if [ -z "$job_target" ] || [ -z "$job_out" ]; then
    echo "phagompi job: usage: sbatch jobs/long-run.slurm SCENE --out DIR [--set key=value ...]" >&2
    exit 2
fi
# a first start with --overwrite replaces an earlier run; every other start resumes from a checkpoint
if ls "$job_out"/checkpoints/ckpt_*.h5 >/dev/null 2>&1 &&
        ! { [ -n "$job_overwrite" ] && [ "${SLURM_RESTART_COUNT:-0}" = 0 ]; }; then
    phagompi_launch "$PHAGOMPI" resume "$job_out" ${job_resume[@]+"${job_resume[@]}"}
else
    phagompi_launch "$PHAGOMPI" run "$@"
fi
status=$?
echo "phagompi job: exit status $status, run.status: $(cat "$job_out/run.status" 2>/dev/null || echo none)"
phagompi_finish "$status" "$job_out"
