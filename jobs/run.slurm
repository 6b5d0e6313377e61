#!/bin/bash
# Run one phagompi scene on a cluster.  Usage:
#   sbatch --nodes=1 --ntasks=16 jobs/run.slurm sphere --set model.alpha=4 --out out/sphere-a4
# Build the venv once on the cluster with the site's modules loaded (make setup; docs/setup.md,
# Clusters), and load the same modules in the job (e.g. in ~/.bashrc or before sbatch: sbatch
# passes the environment on).  Ranks start with srun; PHAGOMPI_LAUNCHER=mpirun uses the venv's
# mpirun instead (jobs/launch.sh).
#SBATCH --job-name=phagompi
#SBATCH --time=24:00:00
#SBATCH --ntasks=16
#SBATCH --cpus-per-task=1
#SBATCH --output=phagompi-%j.out
set -euo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
. jobs/launch.sh              # phagompi_launch: srun, or PHAGOMPI_LAUNCHER=mpirun
export OMP_NUM_THREADS=1
phagompi_launch .venv/bin/phagompi run "$@"
