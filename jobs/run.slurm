#!/bin/bash
# Run one phagompi scene on a cluster.  Usage:
#   sbatch --nodes=1 --ntasks=16 jobs/run.slurm sphere --set model.alpha=4 --out out/sphere-a4
# Build the venv once on the cluster (make setup) against an MPICH-ABI MPI.
#SBATCH --job-name=phagompi
#SBATCH --time=24:00:00
#SBATCH --ntasks=16
#SBATCH --cpus-per-task=1
#SBATCH --output=phagompi-%j.out
set -euo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
export OMP_NUM_THREADS=1
srun --mpi=pmi2 .venv/bin/phagompi run "$@"
