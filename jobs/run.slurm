#!/bin/bash
# Run one phagompi scene on a cluster, from any directory (relative paths are the submit
# directory's).  Usage:
#   sbatch --nodes=1 --ntasks=16 jobs/run.slurm sphere --out out/sphere-a4 --set model.alpha=4
# Build the venv once on the cluster with the site's modules loaded (make setup; docs/setup.md,
# Clusters), and load the same modules in the job (e.g. in ~/.bashrc or before sbatch: sbatch
# passes the environment on).  Ranks start with srun; PHAGOMPI_LAUNCHER=mpirun uses the venv's
# mpirun instead.  The job's exit status is phagompi's (a refused scene: FAILED, exit code 2);
# it never requeues (jobs/long-run.slurm does).  Arguments and environment: jobs/launch.sh.
#SBATCH --job-name=phagompi
#SBATCH --time=24:00:00
#SBATCH --ntasks=16
#SBATCH --cpus-per-task=1
#SBATCH --output=phagompi-%j.out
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
phagompi_launch "$PHAGOMPI" run "$@"
status=$?
if [ "$status" = 4 ]; then
    echo "phagompi job: run ${job_target:-demo}: stopped with a checkpoint (exit status 4); not requeued (jobs/long-run.slurm requeues)"
    exit 4
fi
phagompi_finish "$status" "run ${job_target:-demo}"
