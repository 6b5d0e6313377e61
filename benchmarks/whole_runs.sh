#!/usr/bin/env bash
# Whole runs against the paper's setting, measured whole, no extrapolation:
# the demo (dx 0.8, 40^3) to 30 s, or with CASE=fig2 the Fig. 2 scene (r_p 10, alpha 4, dx 0.8,
# 56x56x72) to 100 s; one rank each, one after the other (SIDE_BY_SIDE=1: the paper's setting
# on one core while the others run one after the other on the other core, so that each run
# sees the other core busy with one solver run):
#   paper   `paper` at dt 0.001 with the explicit volume constraint (the paper's setting)
#   default the built-in numerics (`adaptive`, tol 1e-4), with this tree's code
#   before   the same with BEFORE=<source tree> (optional: the code before a change)
#   ref      `adaptive` at tol 1e-6, the fine reference of the errors
# All share one PHAGOMPI_CACHE whose A_full is computed first (not timed), so every A has the
# same normalisation.  Prints wall time, steps, max over t of |A - A_ref| and |P - P_ref|,
# and the wall-time ratio paper / default.  About 5-8 min on an idle 2-core machine for the
# demo; CASE=fig2 about 100 min (the paper's setting is 100000 steps).
# Usage: benchmarks/whole_runs.sh [OUT]     (BEFORE=/path/to/tree for the before row;
#        EXTRA="--set time.t_end=1" appends overrides to every timed run, for a quick try)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-$(mktemp -d /tmp/phagompi-whole-XXXXXX)}
mkdir -p "$OUT"
export OMP_NUM_THREADS=1 PHAGOMPI_CACHE=$OUT/cache
PY=$PWD/.venv/bin/python
case ${CASE:-demo} in
    demo) SCENE=(demo) ;;
    fig2) SCENE=(sphere --set grid.n=[56,56,72] --set grid.dx=0.8 --set cell.center=[22.4,22.4,18.4]
                 --set time.t_end=100 --set time.output_every=0.5 --set time.progress_every=10) ;;
    *) echo "CASE=${CASE}: allowed values are demo, fig2" >&2; exit 2 ;;
esac
echo "load before: $(uptime)"
run() {  # name, source tree, --set ...
    local name=$1 src=$2; shift 2
    local t0 t1
    t0=$(date +%s.%N)
    PYTHONPATH=$src/src $PY -m phagompi.commands.cli run "${SCENE[@]}" --out "$OUT/$name" --overwrite "$@" \
        ${EXTRA:-} > "$OUT/$name.log" 2>&1
    t1=$(date +%s.%N)
    echo "$name $(echo "$t1 - $t0" | bc)" >> "$OUT/walls.txt"
}
rm -f "$OUT/walls.txt"
PYTHONPATH=$PWD/src $PY -m phagompi.commands.cli run "${SCENE[@]}" --out "$OUT/warm" --overwrite \
    --set time.t_end=0.5 > "$OUT/warm.log" 2>&1          # the A_full reference, cached
PAPER=(--set time.scheme=paper --set time.dt=0.001 --set numerics.constraint=explicit)
if [ -n "${SIDE_BY_SIDE:-}" ]; then run paper "$PWD" "${PAPER[@]}" & fi
run default "$PWD"
[ -n "${BEFORE:-}" ] && run before "$BEFORE"
run ref "$PWD" --set time.tol=1e-6
if [ -n "${SIDE_BY_SIDE:-}" ]; then wait; else run paper "$PWD" "${PAPER[@]}"; fi
echo "load after:  $(uptime)"
$PY - "$OUT" <<'PY'
import csv, sys
out = sys.argv[1]
walls = dict(line.split() for line in open(f"{out}/walls.txt"))
def load(name):
    return {round(float(r["t"]), 6): r for r in csv.DictReader(open(f"{out}/{name}/observables.csv"))}
ref = load("ref")
print(f"{'run':>8} {'wall s':>8} {'steps':>6} {'max|dA|':>9} {'max|dP|':>9}")
for name in [n for n in ("ref", "default", "before", "paper") if n in walls]:
    rows = load(name)
    common = sorted(set(rows) & set(ref))
    dA = max(abs(float(rows[t]["A"]) - float(ref[t]["A"])) for t in common)
    dP = max(abs(float(rows[t]["P"]) - float(ref[t]["P"])) for t in common)
    steps = int(list(rows.values())[-1]["step"])
    print(f"{name:>8} {float(walls[name]):8.1f} {steps:6d} {dA:9.2e} {dP:9.2e}  ({len(common)} times)")
print(f"paper / default wall: {float(walls['paper']) / float(walls['default']):.1f}x")
if "before" in walls:
    print(f"paper / before wall: {float(walls['paper']) / float(walls['before']):.1f}x")
PY
