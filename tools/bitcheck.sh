#!/usr/bin/env bash
# Bit-for-bit check of a change: the same short runs with two phagompi versions, their
# observables.csv compared byte for byte (cmp).
#
#   tools/bitcheck.sh BEFORE AFTER [WORK]     run both, then compare (exit 1 on a difference)
#   tools/bitcheck.sh run SIDE OUT            only the runs of one version, into OUT/<case>
#   tools/bitcheck.sh compare OUT_A OUT_B     only the comparison of two such directories
#
# BEFORE, AFTER, SIDE: a phagompi executable (e.g. /work/main/.venv/bin/phagompi), or a source
# tree (a directory with src/phagompi, e.g. a `git worktree add --detach /tmp/base <commit>`),
# run with $PYTHON (default: this checkout's .venv/bin/python) and PYTHONPATH=<tree>/src.
# WORK defaults to a new directory under /tmp.  Each version gets its own $PHAGOMPI_CACHE, so
# the A_full reference runs and the compiled kernels are made afresh on both sides.
# One rank, one thread; about 5 minutes per version on a loaded 2-core machine.
set -euo pipefail

HERE=$(cd "$(dirname "$0")/.." && pwd)
PYTHON=${PYTHON:-$HERE/.venv/bin/python}
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PHAGOMPI_THREADS=1

# case name | PHAGOMPI_JIT | scene and --set overrides
CASES=$(cat <<'EOF'
demo-adaptive|1|demo --set time.t_end=5
two-beads-45|1|two-beads-45 --set grid.n=32 --set grid.dx=1.0 --set cell.radius=8 --set particles.0.radius=2.5 --set particles.1.radius=2.5 --set time.t_end=3 --set model.static_relax_time=0.5
demo-etdrk2|1|demo --set time.scheme=etdrk2 --set time.dt=0.05 --set time.t_end=3 --set numerics.reference=none
demo-paper-explicit|1|demo --set time.scheme=paper --set time.dt=0.02 --set time.t_end=2 --set numerics.constraint=explicit --set numerics.reference=none
demo-stc-paper|1|demo --set time.scheme=paper --set time.dt=0.02 --set time.t_end=1 --set model.surface_tension_correction=true --set numerics.reference=none
demo-adaptive-numexpr|0|demo --set time.t_end=2 --set numerics.reference=none
EOF
)

phagompi() {   # phagompi SIDE ARGS...: the command of one version
    local side=$1; shift
    if [ -d "$side" ]; then
        PYTHONPATH="$side/src" "$PYTHON" -c \
            'import sys; from phagompi.commands.cli import main; sys.exit(main())' "$@"
    else
        "$side" "$@"
    fi
}

run_side() {   # run_side SIDE OUT
    local side=$1 out=$2
    mkdir -p "$out"
    export PHAGOMPI_CACHE="$out/.cache"
    while IFS='|' read -r name jit args; do
        [ -n "$name" ] || continue
        echo "[bitcheck] $side: $name" >&2
        # shellcheck disable=SC2086
        PHAGOMPI_JIT=$jit phagompi "$side" run $args --out "$out/$name" --overwrite \
            > "$out/$name.stdout" 2>&1 || { echo "[bitcheck] $name failed: $out/$name.stdout" >&2; return 1; }
    done <<< "$CASES"
}

compare() {    # compare OUT_A OUT_B
    local a=$1 b=$2 bad=0
    while IFS='|' read -r name _ _; do
        [ -n "$name" ] || continue
        if cmp -s "$a/$name/observables.csv" "$b/$name/observables.csv"; then
            echo "same      $name ($(wc -l < "$a/$name/observables.csv") lines)"
        else
            echo "DIFFERENT $name"; bad=1
            cmp "$a/$name/observables.csv" "$b/$name/observables.csv" || true
        fi
    done <<< "$CASES"
    return $bad
}

case "${1:-}" in
    run) run_side "$2" "$3" ;;
    compare) compare "$2" "$3" ;;
    ""|-h|--help) sed -n 2,15p "$0"; exit 2 ;;
    *)
        [ $# -ge 2 ] || { sed -n 2,15p "$0"; exit 2; }
        work=${3:-$(mktemp -d /tmp/bitcheck.XXXXXX)}
        run_side "$1" "$work/before"
        run_side "$2" "$work/after"
        compare "$work/before" "$work/after"
        ;;
esac
