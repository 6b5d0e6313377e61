#!/bin/bash
# One case of a phagompi sweep per SLURM array task, each requeued until it is done.
#   n=$(.venv/bin/phagompi sweep SWEEP --dry-run [--set ...] | grep -c '^ *[0-9]')
#   sbatch --array=0-$((n - 1)) jobs/sweep-array.slurm SWEEP [--out DIR] [--set key=value ...]
#   (optional, once all tasks end)  sbatch --dependency=afterany:JOBID --ntasks=1 \
#       --wrap ".venv/bin/phagompi sweep SWEEP [--out DIR] [--set ...] --summary-only"
# Task I runs `phagompi sweep SWEEP --case I` on all its ranks: case I's directory is
# OUT/cases/<id>/, a finished case is skipped, an interrupted one resumes from its checkpoint.
# SLURM sends SIGUSR1 ten minutes before the time limit; the case writes a checkpoint and
# stops; the summary-only step then reads its status and the task requeues itself.  Pass the
# same SWEEP and --set/--out to every step: they define the cases.  With
# PHAGOMPI_LAUNCHER=mpirun (jobs/launch.sh) submit with --signal=B:USR1@600 instead.
#SBATCH --job-name=phagompi-sweep
#SBATCH --time=24:00:00
#SBATCH --ntasks=16
#SBATCH --cpus-per-task=1
#SBATCH --signal=USR1@600
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --output=phagompi-sweep-%A_%a.out
set -uo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
. jobs/launch.sh              # phagompi_launch: srun, or PHAGOMPI_LAUNCHER=mpirun
export OMP_NUM_THREADS=1
sweep=$1; shift
case_index=${SLURM_ARRAY_TASK_ID:?submit with sbatch --array=0-N}

phagompi_launch .venv/bin/phagompi sweep "$sweep" "$@" --case "$case_index"
status=$?
# rewrite OUT/summary.csv from the case directories (serial, no simulation); its last line is
# "case I <id> <status>"
state=$(.venv/bin/phagompi sweep "$sweep" "$@" --summary-only --case "$case_index" |
        awk '$1 == "case" {print $4}')
echo "phagompi sweep case $case_index: exit status $status, case status: ${state:-unknown}"
if [ "$state" = "interrupted" ] || [ "$state" = "running" ]; then
    phagompi_requeue
fi
exit 0
