# Sourced by jobs/*.slurm once they have found the repository (PHAGOMPI_ROOT, see below).
#
# The three job scripts take phagompi's own arguments, from any directory (relative paths are
# the submit directory's, where SLURM starts the job):
#   jobs/run.slurm          SCENE [--out DIR] [--set key=value ...] [other `phagompi run` options]
#   jobs/long-run.slurm     SCENE  --out DIR  [--set key=value ...] [other `phagompi run` options]
#   jobs/sweep-array.slurm  SWEEP [--out DIR] [--set key=value ...] [other `phagompi sweep` options]
# Environment (sbatch passes the submitting shell's on):
#   PHAGOMPI_ROOT   the repository (default: found from the submitted script's path)
#   PHAGOMPI_VENV   the venv (default: $PHAGOMPI_ROOT/.venv)
#   PHAGOMPI_MAX_REQUEUES
#                   how often long-run.slurm and sweep-array.slurm requeue themselves
#                   (default 10; SLURM_RESTART_COUNT counts the requeues made)
#   PHAGOMPI_LAUNCHER, PHAGOMPI_SRUN_MPI: how the ranks start (phagompi_launch below)
# Exit status of a job: phagompi's (0 done, 2 bad input or unusable checkpoint, 3 unstable,
# 4 stopped by a signal after writing a checkpoint, anything else a crash), so SLURM shows a
# failed run as FAILED with its exit code.  Only exit 4 requeues (long-run, sweep-array), at
# most PHAGOMPI_MAX_REQUEUES times; a job whose requeue is spent or refused ends with 4.

PHAGOMPI_VENV=${PHAGOMPI_VENV:-$PHAGOMPI_ROOT/.venv}
PHAGOMPI=$PHAGOMPI_VENV/bin/phagompi
if [ ! -x "$PHAGOMPI" ]; then
    echo "phagompi job: $PHAGOMPI not found: run make setup in $PHAGOMPI_ROOT, or set PHAGOMPI_VENV" >&2
    exit 2
fi
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}

# phagompi_args ARGS...: split the job's arguments.  Sets job_target (SCENE or SWEEP, the
# first argument when it is no option), job_out (--out DIR, empty when not given), job_resume
# (the options a resume takes: --set, --threads) and job_overwrite (1 with --overwrite).
phagompi_args() {
    job_target= job_out= job_resume=() job_overwrite=
    if [ $# -gt 0 ] && [ "${1#-}" = "$1" ]; then job_target=$1; shift; fi
    while [ $# -gt 0 ]; do
        case $1 in
        --out) job_out=${2-}; shift ;;
        --out=*) job_out=${1#--out=} ;;
        --set | --threads) job_resume+=("$1" "${2-}"); shift ;;
        --set=* | --threads=*) job_resume+=("$1") ;;
        --overwrite) job_overwrite=1 ;;
        esac
        shift
    done
}

# phagompi_launch CMD ARGS...: start CMD on the job's ranks; returns its exit status.
#   srun (default)  SLURM starts the ranks and sends them the job's --signal (SIGUSR1 ten
#                   minutes before walltime).  PHAGOMPI_SRUN_MPI picks srun's --mpi plugin:
#                   pmi2 by default (as before; MPICH, Intel MPI); Open MPI builds often want
#                   pmix, HPE Cray EX cray_shasta (`srun --mpi=list` names what the site has);
#                   set but empty: no --mpi, the site's default.  The ranks get
#                   PHAGOMPI_PLAIN_EXIT=1 (below).
#   PHAGOMPI_LAUNCHER=mpirun
#                   the venv's launcher ($PHAGOMPI_VENV/bin/mpiexec, the MPI mpi4py was built
#                   against) on $SLURM_NTASKS ranks.  Submit with --signal=B:USR1@600 so that
#                   the signal reaches this shell: it hands SIGUSR1 (and a SIGTERM sent to this
#                   shell alone) to mpirun as SIGUSR1, which MPICH's and Open MPI's mpirun both
#                   forward to the ranks.  Open MPI's mpirun also forwards SIGTERM (and turns
#                   SIGINT into SIGTERM) but SIGKILLs the ranks odls_base_sigkill_timeout
#                   seconds later (default 1 s, before a checkpoint): set here to 30 s unless
#                   the site or the user sets it (MPICH ignores it).
phagompi_launch() {
    case "${PHAGOMPI_LAUNCHER:-srun}" in
    srun)
        # srun returns the ranks' own exit status, but 137 after an MPI_Abort (it kills the
        # step): PHAGOMPI_PLAIN_EXIT=1 makes a run stopped by a signal exit 4 on every rank
        local mpi=${PHAGOMPI_SRUN_MPI-pmi2}
        PHAGOMPI_PLAIN_EXIT=1 srun ${mpi:+--mpi=$mpi} "$@" ;;
    mpirun | mpiexec)
        local exe=$PHAGOMPI_VENV/bin/mpiexec status pid
        [ -x "$exe" ] || exe=mpirun
        export OMPI_MCA_odls_base_sigkill_timeout=${OMPI_MCA_odls_base_sigkill_timeout:-30}
        "$exe" -n "${SLURM_NTASKS:-1}" "$@" &
        pid=$!
        trap 'kill -USR1 '"$pid"' 2>/dev/null' USR1 TERM
        # a trapped signal ends `wait` early: wait again until mpirun itself has exited
        while kill -0 "$pid" 2>/dev/null; do wait "$pid" || true; done
        wait "$pid" && status=0 || status=$?
        trap - USR1 TERM
        return "$status" ;;
    *)
        echo "PHAGOMPI_LAUNCHER=$PHAGOMPI_LAUNCHER: expected srun or mpirun" >&2
        return 2 ;;
    esac
}

# phagompi_finish STATUS WHAT: end the job.  Exit 4 (stopped by a signal, checkpoint written)
# requeues the job unless it has been requeued PHAGOMPI_MAX_REQUEUES times already; every
# other status is the job's exit status.  WHAT names the run in the log line.
phagompi_finish() {
    local status=$1 what=$2 max=${PHAGOMPI_MAX_REQUEUES:-10} count=${SLURM_RESTART_COUNT:-0}
    case $status in
    0) echo "phagompi job: $what: done (exit status 0)"; exit 0 ;;
    4) ;;
    2) echo "phagompi job: $what: refused (exit status 2: bad input or unusable checkpoint); not requeued"; exit 2 ;;
    3) echo "phagompi job: $what: unstable (exit status 3); not requeued"; exit 3 ;;
    *) echo "phagompi job: $what: failed (exit status $status); not requeued"; exit "$status" ;;
    esac
    if [ -z "${SLURM_JOB_ID:-}" ] || ! command -v scontrol >/dev/null; then
        echo "phagompi job: $what: stopped with a checkpoint (exit status 4); not under SLURM: not requeued, start the job again to resume"
        exit 4
    fi
    if [ "$count" -ge "$max" ]; then
        echo "phagompi job: $what: stopped with a checkpoint (exit status 4) after $count requeue(s), PHAGOMPI_MAX_REQUEUES=$max: not requeued; submit again to resume"
        exit 4
    fi
    echo "phagompi job: $what: stopped with a checkpoint (exit status 4): requeue $((count + 1)) of at most $max"
    if ! scontrol requeue "$SLURM_JOB_ID"; then
        echo "phagompi job: $what: scontrol requeue $SLURM_JOB_ID refused (submitted with --no-requeue?); submit again to resume"
        exit 4
    fi
    exit 0
}
