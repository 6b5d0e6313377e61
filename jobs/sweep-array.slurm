#!/bin/bash
# One case of a phagompi sweep per SLURM array task, from any directory (relative paths are
# the submit directory's):
#   n=$(.venv/bin/phagompi sweep SWEEP --dry-run [--set ...] | grep -c '^ *[0-9]')
#   sbatch --array=0-$((n - 1)) jobs/sweep-array.slurm SWEEP [--out DIR] [--set key=value ...]
#   (optional, once all tasks end)  sbatch --dependency=afterany:JOBID --ntasks=1 \
#       --wrap ".venv/bin/phagompi sweep SWEEP [--out DIR] [--set ...] --summary-only"
# Task I runs `phagompi sweep SWEEP --case I` on all its ranks: case I's directory is
# OUT/cases/<id>/, a finished case is skipped, an interrupted one resumes from its checkpoint.
# SLURM sends SIGUSR1 ten minutes before the time limit; the case writes a checkpoint and
# stops (exit 4); the summary-only step then reads its status and the task requeues itself, at
# most PHAGOMPI_MAX_REQUEUES times (default 10).  Any other exit status ends the task with that
# status, no requeue: 0 COMPLETED; 1 (the case failed or went unstable), 2 (bad sweep, changed
# OUT) or a crash FAILED.  Pass the same SWEEP and --set/--out to every step: they define the
# cases.  With PHAGOMPI_LAUNCHER=mpirun submit with --signal=B:USR1@600 instead (jobs/launch.sh).
#SBATCH --job-name=phagompi-sweep
#SBATCH --time=24:00:00
#SBATCH --ntasks=16
#SBATCH --cpus-per-task=1
#SBATCH --signal=USR1@600
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --output=phagompi-sweep-%A_%a.out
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
case_index=${SLURM_ARRAY_TASK_ID:?submit with sbatch --array=0-N}
if [ -z "$job_target" ]; then
    echo "phagompi job: usage: sbatch --array=0-N jobs/sweep-array.slurm SWEEP [--out DIR] [--set key=value ...]" >&2
    exit 2
fi

phagompi_launch "$PHAGOMPI" sweep "$@" --case "$case_index"
status=$?
# rewrite OUT/summary.csv from the case directories (serial, no simulation); its last line is
# "case I <id> <status>"
state=$("$PHAGOMPI" sweep "$@" --summary-only --case "$case_index" | awk '$1 == "case" {print $4}')
echo "phagompi job: sweep case $case_index: exit status $status, case status: ${state:-unknown}"
phagompi_finish "$status" "sweep $job_target case $case_index"
