#!/usr/bin/env bash
# The cluster install, simulated on this Debian machine with Open MPI (CI runs only the Debian
# MPICH path; this takes about 15-25 min on the 2-core development machine).  Run as root:
#   tools/cluster-check.sh [--setup-only]
# 1. As root: installs Debian's Open MPI stack (libopenmpi-dev openmpi-bin libhdf5-openmpi-dev
#    libfftw3-dev pkg-config) in place of a site's modules, without letting Debian's
#    alternatives move /usr/bin/mpicc, mpirun, h5pcc or hdf5.pc off MPICH (Open MPI has the
#    higher priority on amd64): they are pinned to what they point at before, checked after.
#    A "module" directory $SITE/bin holds mpicc, mpiexec and mpirun of Open MPI; $SITE/module.sh
#    does what `module load openmpi hdf5 fftw` does (PATH, HDF5_DIR).
# 2. Creates the unprivileged user $CHECK_USER (default phagocheck) with no sudo; its PATH puts
#    shims for apt-get, apt, dpkg-query and sudo first that fail and log the call.
# 3. As that user, in a fresh clone of this repository's current branch (committed state):
#    `make setup` (the site-stack path), `make test-serial` (1 rank; the tests that start
#    mpirun use Open MPI's), `make test-mpi` (2 ranks under Open MPI's mpirun) and
#    tools/job-check.sh (jobs/long-run.slurm with PHAGOMPI_LAUNCHER=mpirun: stopped by SIGUSR1,
#    resumed), each timed.
# It ends with a summary: the times, the pytest summaries, whether a shim was called, and the
# alternatives afterwards.  Its exit status is 0 only if every step passed.
set -uo pipefail

[ "$(id -u)" -eq 0 ] || { echo "cluster-check: run as root (it installs packages and creates a user)" >&2; exit 2; }
SETUP_ONLY=""; [ "${1:-}" = --setup-only ] && SETUP_ONLY=1
# (bash reads a script as it runs: run a copy if you edit the checkout meanwhile, with REPO set)
REPO=${REPO:-$(git -C "$(dirname "$0")/.." rev-parse --show-toplevel)}
BRANCH=$(git -C "$REPO" rev-parse --abbrev-ref HEAD)
COMMIT=$(git -C "$REPO" rev-parse --short HEAD)
CHECK_USER=${CHECK_USER:-phagocheck}
SITE=${SITE:-/opt/phagompi-site-openmpi}
WORK=/tmp/phagompi-cluster-check
OMPI_PKGS="libopenmpi-dev openmpi-bin libhdf5-openmpi-dev libfftw3-dev pkg-config"
ALTS="mpi mpirun mpi-x86_64-linux-gnu h5pcc hdf5.pc"
log() { printf '[cluster-check %s] %s\n' "$(date +%T)" "$*"; }
[ -z "$(git -C "$REPO" status --porcelain --untracked-files=no)" ] ||
    log "note: $REPO has uncommitted changes; the check clones the committed $BRANCH ($COMMIT)"

# ---- 1. root: Open MPI stack, alternatives kept --------------------------------------------
alt_now() { for a in $ALTS; do update-alternatives --query "$a" 2>/dev/null | awk -v a="$a" '/^Value:/ {print a, $2}'; done; }
before=$(alt_now)
while read -r a v; do update-alternatives --set "$a" "$v" >/dev/null; done <<< "$before"
missing=""
for p in $OMPI_PKGS; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
t0=$(date +%s)
if [ -n "$missing" ]; then
    log "apt-get install$missing"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing >/dev/null ||
        { log "FAIL: apt-get install"; exit 1; }
fi
t_apt=$(( $(date +%s) - t0 ))
after=$(alt_now)
if [ "$after" != "$before" ]; then
    log "alternatives moved by the install; restoring"
    while read -r a v; do update-alternatives --set "$a" "$v" >/dev/null; done <<< "$before"
fi
log "alternatives (unchanged, manual): $(alt_now | tr '\n' ';')"

mkdir -p "$SITE/bin"
for t in mpicc mpicxx mpiexec mpirun; do
    printf '#!/bin/sh\nexec /usr/bin/%s.openmpi "$@"\n' "$t" > "$SITE/bin/$t"
done
printf '#!/bin/sh\nexec /usr/bin/ompi_info "$@"\n' > "$SITE/bin/ompi_info"
chmod 755 "$SITE/bin/"*
cat > "$SITE/module.sh" <<EOF
# what \`module load openmpi hdf5 fftw\` does on a cluster (FFTW: pkg-config fftw3)
export PATH=$SITE/bin:\$PATH
export HDF5_DIR=/usr/lib/x86_64-linux-gnu/hdf5/openmpi
EOF

# ---- 2. the unprivileged user, without apt or sudo -------------------------------------------
id "$CHECK_USER" >/dev/null 2>&1 || useradd -m -s /bin/bash "$CHECK_USER"
id -nG "$CHECK_USER" | grep -qw -E 'sudo|root|adm' && { log "FAIL: $CHECK_USER is privileged"; exit 1; }
HOME_U=$(getent passwd "$CHECK_USER" | cut -d: -f6)
rm -rf "$WORK"; mkdir -p "$WORK/noapt"
for t in apt-get apt dpkg-query sudo; do
    printf '#!/bin/sh\necho "%s $*" >> %s/shim-calls.log\necho "%s: not available on this cluster account" >&2\nexit 100\n' \
        "$t" "$WORK" "$t" > "$WORK/noapt/$t"
done
chmod 755 "$WORK/noapt/"*
git clone -q --bare --single-branch --branch "$BRANCH" "$REPO" "$WORK/src.git"
chown -R "$CHECK_USER" "$WORK"

as_user() {  # a login-like environment: HOME, the module, the shims first, no root variables
    runuser -u "$CHECK_USER" -- env -i HOME="$HOME_U" USER="$CHECK_USER" LANG=C.UTF-8 \
        PATH="$WORK/noapt:/usr/local/bin:/usr/bin:/bin" OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 \
        $(env | grep -E '^PIP_(INDEX_URL|EXTRA_INDEX_URL|FIND_LINKS|CERT|DEFAULT_TIMEOUT)=' | tr '\n' ' ') \
        bash -c ". $SITE/module.sh && cd $HOME_U && $1"
}
declare -A took rc
step() {  # name, command (as the user)
    local t=$(date +%s)
    log "$1: $2"
    as_user "$2" 2>&1 | tee "$WORK/$1.log"
    rc[$1]=${PIPESTATUS[0]}; took[$1]=$(( $(date +%s) - t ))
    log "$1: exit status ${rc[$1]}, $(( took[$1] / 60 )) min $(( took[$1] % 60 )) s"
}

# ---- 3. as the user: fresh clone, set-up, tests ----------------------------------------------
step clone "rm -rf phagompi && git clone -q $WORK/src.git phagompi && git -C phagompi log -1 --format='%h %s'"
step setup "cd phagompi && id && command -v mpicc && make setup"
if [ -z "$SETUP_ONLY" ] && [ "${rc[setup]}" -eq 0 ]; then
    step test1 "cd phagompi && make test-serial"
    step test2 "cd phagompi && make test-mpi"
    step job "cd phagompi && bash tools/job-check.sh"
fi

# ---- summary ---------------------------------------------------------------------------------
log "summary ($BRANCH $COMMIT, user $CHECK_USER, Open MPI from $SITE)"
log "  apt-get install as root: ${t_apt} s"
ok=0
for s in clone setup test1 test2 job; do
    [ -n "${rc[$s]:-}" ] || continue
    summary=$(sed 's/\x1b\[[0-9;]*m//g' "$WORK/$s.log" |
              grep -a -E '^(=+ )?[0-9]+ (passed|failed)|^\[setup\] (ok|ERROR)|^job check' | sed 's/=//g' | paste -sd '|')
    log "  $s: exit status ${rc[$s]}, $(( took[$s] / 60 )) min $(( took[$s] % 60 )) s ${summary:+ -- $summary}"
    [ "${rc[$s]}" -eq 0 ] || ok=1
done
if [ -s "$WORK/shim-calls.log" ]; then log "  FAIL: the set-up called: $(paste -sd ';' "$WORK/shim-calls.log")"; ok=1
else log "  apt-get, dpkg-query, sudo: never called"; fi
log "  alternatives now: $(alt_now | tr '\n' ';')"
[ "$(alt_now)" = "$before" ] || { log "  FAIL: alternatives changed"; ok=1; }
log "  logs: $WORK/{setup,test1,test2,job}.log"
exit $ok
