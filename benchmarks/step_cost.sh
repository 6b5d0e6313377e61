#!/usr/bin/env bash
# The cost of a step, BEFORE against AFTER, one table.
#
#   benchmarks/step_cost.sh [BEFORE_TREE] [OUT]
#
# BEFORE_TREE: a source tree with src/phagompi (default /work/frozen-base, main c22a6cc); AFTER
# is this checkout.  Both run benchmarks/step_cost.py (the API they share) with this checkout's
# .venv/bin/python, 1 rank, OMP_NUM_THREADS=1, each with its own fresh PHAGOMPI_CACHE (kernels
# compiled by a warm-up first, so that no row pays for numba).  The sides alternate row by row
# (B A, then A B) so that a drift in the machine's load falls on both.  About 12-14 minutes on
# a quiet 2-core machine (the 256^3 set-up rows are half of it).
#
# Rows: ms per right-hand side and its ratio to the FFT floor (the step's own transforms run
# bare, per RHS) for paper, etdrk2 and adaptive at 64^3 and 128^3 and paper at 256^3; the demo
# to 10 s (dx 0.8), adaptive tol 1e-4 against paper at dt 0.002 with the explicit constraint:
# ms/RHS of a run's loop and the adaptive/fixed ratio (and whether A is the same on both
# sides); FFTW_MEASURE against FFTW_ESTIMATE (AFTER only: the library is the same); the set-up
# at 256^3 against one step (AFTER: a cold cache, then a warm one: the relaxed static fields).
# QUICK=1: the same rows at toy sizes (16, 24, 32 for 64, 128, 256; the demo to 0.5 s), a minute
# or two: a check of the script, not a measurement.
set -euo pipefail
N1=64 N2=128 N3=256 TEND=10
[ "${QUICK:-0}" = 1 ] && N1=16 N2=24 N3=32 TEND=0.5
HERE=$(cd "$(dirname "$0")/.." && pwd)
BEFORE=${1:-/work/frozen-base}
OUT=${2:-$(mktemp -d /tmp/phagompi-step-cost.XXXXXX)}
PY=$HERE/.venv/bin/python
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PHAGOMPI_THREADS=1
mkdir -p "$OUT/before-cache" "$OUT/after-cache"
chmod 700 "$OUT/before-cache" "$OUT/after-cache"
echo "load before: $(uptime)"
t_start=$(date +%s)

side() {   # side before|after ARGS...: one measurement, its JSON on stdout
    local which=$1; shift
    local tree=$BEFORE
    [ "$which" = after ] && tree=$HERE
    PYTHONPATH="$tree/src" PHAGOMPI_CACHE="$OUT/$which-cache" \
        "$PY" "$HERE/benchmarks/step_cost.py" "$@" > "$OUT/last.$which.log" 2>&1 \
        || { echo "step_cost.py $* ($which) failed: $OUT/last.$which.log" >&2; cat "$OUT/last.$which.log" >&2; exit 1; }
    grep '^RESULT ' "$OUT/last.$which.log" | tail -1 | cut -c8-
}

flip=0
both() {   # both NAME ARGS...: before and after, alternating order; JSON into $OUT/NAME.*.json
    local name=$1; shift
    if [ $flip = 0 ]; then order="before after"; flip=1; else order="after before"; flip=0; fi
    for s in $order; do side "$s" "$@" > "$OUT/$name.$s.json"; done
}

# warm-up: compile the kernels of every scheme into both caches
for s in before after; do
    for scheme in paper etdrk2 adaptive; do side "$s" rhs 16 "$scheme" 2 > /dev/null; done
    side "$s" run adaptive 0.01 0.1 > /dev/null
done

for n in $N1 $N2; do
    for scheme in paper etdrk2 adaptive; do
        steps=10; [ "$scheme" = adaptive ] && steps=12
        both "rhs-$n-$scheme" rhs "$n" "$scheme" "$steps"
    done
done
both "rhs-$N3-paper" rhs $N3 paper 3
both "run-adaptive" run adaptive 0.01 $TEND
both "run-paper" run paper 0.002 $TEND
side after planner $N1 20 > "$OUT/planner-1.after.json"
side after planner $N2 10 > "$OUT/planner-2.after.json"
side after planner $N3 4 > "$OUT/planner-3.after.json"
side before setup $N3 > "$OUT/setup.before.json"
side after setup $N3 > "$OUT/setup.after-cold.json"
side after setup $N3 > "$OUT/setup.after.json"
echo "load after:  $(uptime)"

"$PY" - "$OUT" "$N1" "$N2" "$N3" "$TEND" <<'EOF'
import json, sys
from pathlib import Path
out = Path(sys.argv[1])
sizes, tend = [int(v) for v in sys.argv[2:5]], sys.argv[5]
def j(name):
    return json.loads((out / name).read_text())
print("\n## Step cost: BEFORE = %s, AFTER = this tree; 1 rank" % "frozen base")
print("\n| item | case | before | after | after/before |")
print("| --- | --- | --- | --- | --- |")
for n in sizes:
    for scheme in ("paper", "etdrk2", "adaptive"):
        f = out / f"rhs-{n}-{scheme}.before.json"
        if not f.exists():
            continue
        b, a = j(f.name), j(f"rhs-{n}-{scheme}.after.json")
        print(f"| 1 | {scheme} {n}^3 ms/RHS (ratio to FFT floor) | {b['ms_rhs']:.1f} ({b['ratio']:.2f}x) "
              f"| {a['ms_rhs']:.1f} ({a['ratio']:.2f}x) | {a['ms_rhs'] / b['ms_rhs']:.3f} |")
ra, rp = {s: j(f"run-adaptive.{s}.json") for s in ("before", "after")}, \
         {s: j(f"run-paper.{s}.json") for s in ("before", "after")}
print(f"| 2 | demo {tend} s: adaptive ms/RHS ({ra['after']['rhs']} RHS) | {ra['before']['ms_rhs']:.2f} "
      f"| {ra['after']['ms_rhs']:.2f} | {ra['after']['ms_rhs'] / ra['before']['ms_rhs']:.3f} |")
print(f"| 2 | demo {tend} s: paper dt 0.002 explicit ms/RHS | {rp['before']['ms_rhs']:.2f} "
      f"| {rp['after']['ms_rhs']:.2f} | {rp['after']['ms_rhs'] / rp['before']['ms_rhs']:.3f} |")
print(f"| 2 | adaptive / fixed per RHS (target <= 1.1) | "
      f"{ra['before']['ms_rhs'] / rp['before']['ms_rhs']:.3f} | "
      f"{ra['after']['ms_rhs'] / rp['after']['ms_rhs']:.3f} | |")
same = ra["before"]["A"] == ra["after"]["A"] and rp["before"]["A"] == rp["after"]["A"]
print(f"| 2 | A(t) rows of both runs identical before/after | | {'yes' if same else 'NO'} | |")
for k, n in enumerate(sizes, 1):
    p = j(f"planner-{k}.after.json")
    print(f"| 5 | {n}^3 fwd+bwd ms, MEASURE vs ESTIMATE (planning s) | {p['ms_estimate']:.1f} "
          f"({p['plan_s_estimate']:.1f} s) | {p['ms_measure']:.1f} ({p['plan_s_measure']:.1f} s) "
          f"| {p['ratio']:.3f} |")
b, c, a = j("setup.before.json"), j("setup.after-cold.json"), j("setup.after.json")
print(f"| 6 | {sizes[2]}^3 set-up s (in steps; target <= 10) | {b['setup_s']:.1f} ({b['steps_worth']:.0f}) "
      f"| cold {c['setup_s']:.1f} ({c['steps_worth']:.0f}), cached {a['setup_s']:.1f} "
      f"({a['steps_worth']:.1f}) | {a['setup_s'] / b['setup_s']:.3f} |")
EOF
echo "total: $(( $(date +%s) - t_start )) s; raw results in $OUT"
