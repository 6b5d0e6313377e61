#!/usr/bin/env bash
# make test-slurm: the job scripts (jobs/*.slurm) under a real single-node SLURM on this
# machine.  Run as root (it installs and starts daemons):
#   make test-slurm                 # or: bash tools/slurm-test.sh [VENV]
# Installs slurm-wlm and munge with apt-get when slurmctld, slurmd or munged is missing (it
# says so), writes a single-node slurm.conf into a temporary directory (its own ports, munge
# socket, spool and state: it does not touch /etc/slurm or a munged already running), starts
# munged, slurmctld and slurmd, submits from a directory outside the repository
#   run.slurm        the demo scene, tiny                          -> COMPLETED, exit 0, done
#   run.slurm        a scene that is refused (a bad key)           -> FAILED, exit 2, no requeue
#   long-run.slurm   a crash (a stand-in phagompi leaves run.status "running" and dies of
#                    SIGSEGV)                                      -> FAILED, exit 139, no requeue
#   long-run.slurm   --time=2 --signal=USR1@60, 120 s of steps at the speed the first run
#                    measured: the signal stops the run with a checkpoint, the job requeues
#                    itself and the resume finishes                -> COMPLETED, requeued >= 1
#   long-run.slurm   the same directory with a changed grid.n      -> FAILED, exit 2, no requeue
#   long-run.slurm   --time=1 --signal=USR1@30, PHAGOMPI_MAX_REQUEUES=0 -> FAILED, exit 4, no requeue
#   sweep-array.slurm --array=0-1, two tiny cases                  -> COMPLETED twice, done
# checks each job's final state, exit code and restart count (scontrol show job; sacct needs
# slurmdbd, which this does not set up), and the observables (the last time reached, times
# increasing across the resume, run.status, the sweep's summary.csv); then stops the daemons
# it started, by their PIDs.  Exit status 0 only when every check passed.  Logs and outputs
# stay in the temporary directory it names (PHAGOMPI_SLURM_TEST_DIR to choose it).
set -u
root=$(cd "$(dirname "$0")/.." && pwd)
VENV=$(cd "${1:-${VENV:-$root/.venv}}" 2>/dev/null && pwd) || { echo "[slurm-test] no venv: run make setup" >&2; exit 2; }
[ -x "$VENV/bin/phagompi" ] || { echo "[slurm-test] $VENV/bin/phagompi missing: run make setup" >&2; exit 2; }
say() { echo "[slurm-test] $*"; }
fail=0
check() {   # check WHAT COMMAND...: one line, pass or FAIL
    if "${@:2}"; then say "ok    $1"; else say "FAIL  $1"; fail=1; fi
}

# --- the packages -------------------------------------------------------------------------
if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v munged >/dev/null; then
    if [ "$(id -u)" != 0 ]; then say "slurmctld, slurmd or munged missing, and not root: apt-get install slurm-wlm munge"; exit 2; fi
    say "slurmctld, slurmd or munged missing: apt-get install slurm-wlm munge"
    DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends slurm-wlm munge ||
        { say "apt-get install slurm-wlm munge failed"; exit 2; }
fi
[ "$(id -u)" = 0 ] || { say "run as root: slurmd starts the jobs' processes"; exit 2; }
say "$(slurmctld -V), $(munged -V 2>&1 | head -n 1)"

# --- the cluster --------------------------------------------------------------------------
T=${PHAGOMPI_SLURM_TEST_DIR:-$(mktemp -d /tmp/phagompi-slurm-test.XXXXXX)}
mkdir -p "$T"/{state,spool,run,munge} && chmod 700 "$T"
say "directory $T"
pids=()
stop() {
    local p
    # first the jobs still there (slurmstepd and the ranks outlive slurmd), then the daemons
    if [ ${#pids[@]} -gt 0 ] && [ -n "$(squeue -h -o %i 2>/dev/null)" ]; then
        scancel --user="$(id -un)" 2>/dev/null
        for _ in $(seq 60); do [ -z "$(squeue -h -o %i 2>/dev/null)" ] && break; sleep 1; done
    fi
    for p in "${pids[@]}"; do kill "$p" 2>/dev/null; done
    for p in "${pids[@]}"; do
        for _ in $(seq 50); do kill -0 "$p" 2>/dev/null || break; sleep 0.2; done
        kill -0 "$p" 2>/dev/null && kill -KILL "$p" 2>/dev/null
    done
    [ ${#pids[@]} -gt 0 ] && say "stopped the daemons it started (PIDs ${pids[*]})"
    pids=()
}
trap 'stop' EXIT
trap 'stop; exit 130' INT TERM
port() { python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
host=$(hostname -s)
cpus=$(getconf _NPROCESSORS_ONLN)     # not nproc: it follows OMP_NUM_THREADS
dd if=/dev/urandom of="$T/munge/munge.key" bs=1024 count=1 status=none && chmod 600 "$T/munge/munge.key"
cat > "$T/slurm.conf" <<EOF
ClusterName=phagompi-test
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
SlurmctldPort=$(port)
SlurmdPort=$(port)
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$T/munge/munge.socket
StateSaveLocation=$T/state
SlurmdSpoolDir=$T/spool
SlurmctldPidFile=$T/run/slurmctld.pid
SlurmdPidFile=$T/run/slurmd.pid
SlurmctldLogFile=$T/slurmctld.log
SlurmdLogFile=$T/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc=$T/jobcomp.txt
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=pmi2
ReturnToService=2
MinJobAge=3600
KillWait=20
InactiveLimit=0
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF=$T/slurm.conf
munged -F --force --socket="$T/munge/munge.socket" --key-file="$T/munge/munge.key" \
    --pid-file="$T/run/munged.pid" --log-file="$T/munged.log" --seed-file="$T/munge/seed" \
    >"$T/munged.out" 2>&1 &
pids+=($!)
slurmctld -D -f "$SLURM_CONF" >"$T/slurmctld.out" 2>&1 &
pids+=($!)
slurmd -D -f "$SLURM_CONF" >"$T/slurmd.out" 2>&1 &
pids+=($!)
up=
for _ in $(seq 60); do
    sinfo -h -o %T 2>/dev/null | grep -qE '^idle' && { up=1; break; }
    sleep 1
done
if [ -z "$up" ]; then
    say "SLURM did not come up in 60 s: sinfo says '$(sinfo -h -o %T 2>&1 | head -n 1)'"
    tail -n 5 "$T"/munged.log "$T"/slurmctld.log "$T"/slurmd.log "$T"/*.out 2>/dev/null
    exit 1
fi
say "up: munged, slurmctld, slurmd (PIDs ${pids[*]}), node $host with $cpus CPUs, $(sinfo -h -o '%P %T')"

# --- the jobs, submitted from a directory outside the repository --------------------------
work=$T/work
mkdir -p "$work" && cd "$work" || exit 1
export PHAGOMPI_VENV=$VENV OMP_NUM_THREADS=1 PHAGOMPI_CACHE=$T/cache
# a tiny demo: 16^3 at dx 1.6, a smaller cell and bead, no A_full reference
tiny=(--set 'grid.n=[16,16,16]' --set grid.dx=1.6 --set cell.radius=5 --set particles.0.radius=2
      --set numerics.reference=none)
submit() { sbatch --parsable "$@" | cut -d';' -f1; }
# the stand-in for a crash: a "venv" whose phagompi leaves run.status running and dies
mkdir -p "$T/crash-venv/bin"
printf '#!/bin/sh\necho running > crash/run.status 2>/dev/null || { mkdir -p crash; echo running > crash/run.status; }\nkill -SEGV $$\n' \
    > "$T/crash-venv/bin/phagompi"
chmod +x "$T/crash-venv/bin/phagompi"

t0=$(date +%s)
# fixed steps (etdrk2, dt 0.05) so that the long run's length can be set from this machine's speed
fixed=(--set time.scheme=etdrk2 --set time.dt=0.05)
# (its last progress line, from t = 1 to 2, gives the speed once the kernels are compiled)
j_run=$(submit --ntasks=2 --time=5 "$root/jobs/run.slurm" demo --out run "${tiny[@]}" "${fixed[@]}" \
        --set time.t_end=2 --set time.progress_every=1)

field() { scontrol show job "$1" 2>/dev/null | tr ' ' '\n' | sed -n "s/^$2=//p" | head -n 1; }
final() {   # final JOBID...: wait (15 min at most) until none is pending, running or requeued
    local j busy
    for _ in $(seq 900); do
        busy=
        for j in "$@"; do
            case $(field "$j" JobState) in
            PENDING | RUNNING | REQUEUED | COMPLETING | CONFIGURING | REQUEUE_HOLD | REQUEUE_FED) busy=1 ;;
            esac
        done
        [ -z "$busy" ] && return 0
        sleep 1
    done
    return 1
}
say "submitted from $work: run $j_run (alone: it measures this machine's speed)"
final "$j_run" || say "FAIL  run.slurm did not end in 15 min"
# the long run: --time=2 --signal=USR1@60 sends SIGUSR1 60-90 s after the start (slurmctld
# checks the time limits every 30 s); its length, 120 s of this machine's steps as the first
# run measured them, makes the signal stop it with a checkpoint, and the resume after the
# requeue end it (SLURM starts a requeued job about 2 min later)
rate=$(grep 'steps/s' run/run.log | tail -n 1 | sed -n 's|.* \([0-9.]*\) steps/s.*|\1|p')
steps=$(awk -v r="${rate:-2}" 'BEGIN {n = int(r * 120); print (n < 30 ? 30 : n > 20000 ? 20000 : n)}')
t_end_long=$(awk -v n="$steps" 'BEGIN {print n * 0.05}')
j_long=$(submit --ntasks=2 --time=2 --signal=USR1@60 "$root/jobs/long-run.slurm" demo --out long "${tiny[@]}" \
         "${fixed[@]}" --set time.t_end="$t_end_long")
say "the first run did ${rate:-?} steps/s: long-run $j_long to t = $t_end_long s ($steps steps)"
# the others, which run while the long run waits to be started again
j_bad=$(submit --ntasks=1 --time=5 "$root/jobs/run.slurm" demo --out bad --set grid.no_such_key=1)
j_crash=$(PHAGOMPI_VENV=$T/crash-venv submit --ntasks=1 --time=15 "$root/jobs/long-run.slurm" demo --out crash)
j_cap=$(PHAGOMPI_MAX_REQUEUES=0 submit --ntasks=1 --time=1 --signal=USR1@30 "$root/jobs/long-run.slurm" demo \
        --out cap "${tiny[@]}" --set time.t_end=10000)
cat > sweep.toml <<'EOF'
base = "demo"
out = "sweep"
[set]
"grid.n" = [16, 16, 16]
"grid.dx" = 1.6
"cell.radius" = 5
"numerics.reference" = "none"
"time.t_end" = 2
[vary]
"particles.0.radius" = [2.0, 2.5]
EOF
# (--time=15: the script's --signal=USR1@600 would stop a case with less than 10 min at once)
j_sweep=$(submit --ntasks=1 --time=15 --array=0-1 "$root/jobs/sweep-array.slurm" sweep.toml)
say "submitted from $work: run $j_run, long-run $j_long, refused $j_bad, crash $j_crash, capped $j_cap, sweep array $j_sweep"
final "$j_bad" "$j_crash" "$j_long" "$j_cap" "${j_sweep}_0" "${j_sweep}_1" || say "FAIL  not all jobs ended in 15 min"
say "all jobs ended after $(( $(date +%s) - t0 )) s"
report() { say "job $1 ($2): $(field "$1" JobState), exit code $(field "$1" ExitCode), restarts $(field "$1" Restarts), run time $(field "$1" RunTime)"; }
report "$j_run" run; report "$j_bad" refused; report "$j_crash" crash; report "$j_long" long-run
report "$j_cap" capped; report "${j_sweep}_0" "sweep case 0"; report "${j_sweep}_1" "sweep case 1"
is() { [ "$(field "$1" JobState) $(field "$1" ExitCode) $(field "$1" Restarts)" = "$2" ]; }
ge() { [ "${1:-0}" -ge "$2" ] 2>/dev/null; }
# the last time in observables.csv, and whether the times increase
tcol() { awk -F, 'NR == 1 {for (i = 1; i <= NF; i++) if ($i == "t") c = i; next} {print $c}' "$1/observables.csv" 2>/dev/null; }
last_t() { tcol "$1" | tail -n 1; }
increasing() { tcol "$1" | awk 'NR > 1 && $1 <= p {bad = 1} {p = $1} END {exit bad || NR < 2}'; }
reached() { awk -v a="$(last_t "$1")" -v b="$2" 'BEGIN {exit !(a != "" && a + 1e-9 >= b)}'; }

check "run.slurm: COMPLETED, exit 0, not requeued" is "$j_run" "COMPLETED 0:0 0"
check "run.slurm: run.status done, observables to t = 2" eval '[ "$(cat run/run.status)" = done ] && reached run 2 && increasing run'
check "run.slurm, refused scene: FAILED, exit 2, not requeued" is "$j_bad" "FAILED 2:0 0"
check "run.slurm, refused scene: the refusal is in the job's output" grep -q 'no_such_key' "phagompi-$j_bad.out"
check "long-run.slurm, crash: FAILED, exit 139, not requeued" is "$j_crash" "FAILED 139:0 0"
check "long-run.slurm: COMPLETED, exit 0" eval '[ "$(field "$j_long" JobState) $(field "$j_long" ExitCode)" = "COMPLETED 0:0" ]'
check "long-run.slurm: requeued at least once after a checkpoint" ge "$(field "$j_long" Restarts)" 1
check "long-run.slurm: stopped by the signal (exit 4) and resumed" eval \
    'grep -q "exit status 4, run.status: interrupted" "phagompi-long-$j_long.out" && grep -q "resuming" long/run.log'
check "long-run.slurm: run.status done, observables to t_end, times increasing" eval \
    '[ "$(cat long/run.status)" = done ] && reached long "$t_end_long" && increasing long'
check "long-run.slurm, PHAGOMPI_MAX_REQUEUES=0: FAILED, exit 4, not requeued" is "$j_cap" "FAILED 4:0 0"
check "long-run.slurm, PHAGOMPI_MAX_REQUEUES=0: a checkpoint, run.status interrupted" eval \
    'ls cap/checkpoints/ckpt_*.h5 >/dev/null 2>&1 && [ "$(cat cap/run.status)" = interrupted ]'
# a resume of the finished long run with another grid is refused: FAILED, never requeued
j_refused=$(submit --ntasks=2 --time=5 "$root/jobs/long-run.slurm" demo --out long "${tiny[@]}" \
            --set 'grid.n=[20,20,20]' "${fixed[@]}" --set time.t_end=$t_end_long)
final "$j_refused"
report "$j_refused" "refused resume"
check "long-run.slurm, refused resume: FAILED, exit 2, not requeued" is "$j_refused" "FAILED 2:0 0"
check "long-run.slurm, refused resume: run.status still done" eval '[ "$(cat long/run.status)" = done ]'
for i in 0 1; do
    check "sweep-array.slurm case $i: COMPLETED, exit 0, not requeued" is "${j_sweep}_$i" "COMPLETED 0:0 0"
done
check "sweep-array.slurm: summary.csv has both cases done" eval \
    '[ "$(awk -F, '"'"'NR == 1 {for (i = 1; i <= NF; i++) if ($i == "status") c = i; next} $c == "done"'"'"' sweep/summary.csv | wc -l)" = 2 ]'
say "job completion log (jobcomp/filetxt): $T/jobcomp.txt"
awk '{for (i = 1; i <= NF; i++) if ($i ~ /^(JobId|JobState|ExitCode|Name)=/) printf "%s ", $i; print ""}' "$T/jobcomp.txt" |
    sed 's/^/[slurm-test]   /'
stop
say "$( [ $fail = 0 ] && echo 'all checks passed' || echo 'some checks FAILED') in $(( $(date +%s) - t0 )) s of jobs; logs and outputs in $T"
exit $fail
