#!/bin/bash
# Whole runs of the Fig. 2 scene (r_c 14 cell, r_p 10 bead, alpha 4; 56x56x72 at
# dx 0.8, 0 -> 400 s, as `phagompi run` runs them) with `sbdf2` or `hybrid` against the default
# `adaptive`, each error against `adaptive` at tol 1e-6 (docs/benchmarks.md, "`sbdf2`, the
# integrator" and "`hybrid`").
#   benchmarks/sbdf2_whole.sh [OUT]        # the reference (~10 min quiet), then the cases, one at a time
#   CASES="adaptive:1e-4 hybrid:1e-4" benchmarks/sbdf2_whole.sh OUT   # which cases (scheme:tol)
#   ROUNDS=2 CASES=... benchmarks/sbdf2_whole.sh OUT   # the cases in turn, twice (OUT/rN-scheme-tol)
# One rank, one thread; wall times whole (/usr/bin/time), with the machine's load at each start.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-$(mktemp -d /tmp/phagompi-sbdf2-XXXXXX)}
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1
mkdir -p "$OUT"
SCENE=(sphere --set grid.n=[56,56,72] --set grid.dx=0.8 --set cell.center=[22.4,22.4,18.4]
       --set time.t_end=400 --set numerics.reference=none --set time.progress_every=100)
run() {   # scheme tol [more --set ...]
    local s=$1 tol=$2 dir=$OUT/${PREFIX:-}$1-$2
    shift 2
    [ -f "$dir/observables.csv" ] && grep -q done "$dir/run.status" 2>/dev/null && return 0
    rm -rf "$dir"
    echo "== $s tol $tol ($(date +%T), load $(cut -d' ' -f1 /proc/loadavg))"
    /usr/bin/time -f "$s $tol: %e s wall, %U s user" .venv/bin/phagompi run "${SCENE[@]}" \
        --set time.scheme="$s" --set time.tol="$tol" "$@" --out "$dir" 2>&1 | grep -E "done:|wall" || true
}
run adaptive 1e-6
for r in $(seq "${ROUNDS:-1}"); do
    [ "${ROUNDS:-1}" -gt 1 ] && PREFIX=r$r-
    for c in ${CASES:-adaptive:1e-4 sbdf2:1e-4}; do run "${c%%:*}" "${c##*:}"; done
done
.venv/bin/python - "$OUT" <<'PYEOF'
import csv, sys
from pathlib import Path
A_FULL = 863.1       # A_full at dx 0.8 (docs/benchmarks.md, "The drift implicit, tried")
out = Path(sys.argv[1])
def rows(d):
    return {round(float(r["t"]), 6): (float(r["overlap"]), float(r["P"]))
            for r in csv.DictReader(open(d / "observables.csv"))}
ref = rows(out / "adaptive-1e-6")
for d in sorted(out.iterdir()):
    if d.name == "adaptive-1e-6" or not (d / "observables.csv").exists():
        continue
    s = rows(d)
    ts = sorted(set(s) & set(ref))
    do = max(abs(s[t][0] - ref[t][0]) for t in ts)
    dp = max(abs(s[t][1] - ref[t][1]) for t in ts)
    done = [l for l in (d / "run.log").read_text().splitlines() if "done:" in l]
    print(f"{d.name}: {len(ts)} times compared, max|d overlap| {do:.4f} um^3 ({do / A_FULL:.2e} "
          f"in A), max|dP| {dp:.2e}; {done[-1].split('done: ')[-1] if done else 'not done'}")
PYEOF
