# Sourced by jobs/*.slurm (from the repository root): `phagompi_launch CMD ARGS...` starts CMD
# on the job's ranks and returns its exit status.
#   srun (default)  SLURM starts the ranks and sends them the job's --signal (SIGUSR1 ten
#                   minutes before walltime).  PHAGOMPI_SRUN_MPI picks srun's --mpi plugin:
#                   pmi2 by default (as before; MPICH, Intel MPI); Open MPI builds often want
#                   pmix, HPE Cray EX cray_shasta (`srun --mpi=list` names what the site has);
#                   set but empty: no --mpi, the site's default.
#   PHAGOMPI_LAUNCHER=mpirun
#                   the venv's launcher (.venv/bin/mpiexec, the MPI mpi4py was built against)
#                   on $SLURM_NTASKS ranks.  Submit with --signal=B:USR1@600 so that the
#                   signal reaches this shell: it hands SIGUSR1 (and a SIGTERM sent to this
#                   shell alone) to mpirun as SIGUSR1, which MPICH's and Open MPI's mpirun both
#                   forward to the ranks.  Open MPI's mpirun also forwards SIGTERM (and turns
#                   SIGINT into SIGTERM) but SIGKILLs the ranks odls_base_sigkill_timeout
#                   seconds later (default 1 s, before a checkpoint): set here to 30 s unless
#                   the site or the user sets it (MPICH ignores it).
phagompi_launch() {
    case "${PHAGOMPI_LAUNCHER:-srun}" in
    srun)
        local mpi=${PHAGOMPI_SRUN_MPI-pmi2}
        srun ${mpi:+--mpi=$mpi} "$@" ;;
    mpirun | mpiexec)
        local exe=.venv/bin/mpiexec status pid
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

# Requeue this job (jobs that stop before walltime); outside SLURM only say so.
phagompi_requeue() {
    if [ -n "${SLURM_JOB_ID:-}" ] && command -v scontrol >/dev/null; then
        scontrol requeue "$SLURM_JOB_ID"
    else
        echo "phagompi: not under SLURM: would requeue the job"
    fi
}
