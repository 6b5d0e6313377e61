#!/bin/bash
# The drift implicit (tools/stability_probe.py sbdf2-drift) against the default
# on the Fig. 2 run's late phase (docs/benchmarks.md, "The drift implicit, tried"). One rank.
#   benchmarks/implicit_drift.sh [OUT]           # the run to 75 s, then the timings: ~4 min quiet
#   LATE=1 benchmarks/implicit_drift.sh [OUT]    # and 75 -> 400 s with errors: ~25 min more
#   WHOLE=1 benchmarks/implicit_drift.sh [OUT]   # and 0 -> 400 s, step controlled: ~20 min more
# Timings: 25 s from the t = 75 s checkpoint, one probe at a time, alternating, two rounds.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-$(mktemp -d /tmp/phagompi-drift-XXXXXX)}
PY=.venv/bin/python
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} OPENBLAS_NUM_THREADS=${OPENBLAS_NUM_THREADS:-1}   # one core each
mkdir -p "$OUT"
RUN=$OUT/fig2-75
if [ ! -d "$RUN/checkpoints" ]; then
    .venv/bin/phagompi run sphere --set grid.n=[56,56,72] --set grid.dx=0.8 \
        --set cell.center=[22.4,22.4,18.4] --set time.t_end=75 --set numerics.reference=none \
        --out "$RUN" > "$OUT/run.log"
fi
C=$(ls "$RUN/checkpoints" | tail -1)      # the last: t = 75 s
echo "checkpoint $C"
probe() { $PY tools/stability_probe.py "$RUN" "$C" "$@"; }
summary() { sed 's/, "series".*/}/' | grep -v '^\[\['; }
for round in 1 2; do
    for a in "adaptive 1e-4" "sbdf2-drift 0.5 gmres=1e-2" "etdrk2 0.1" "sbdf2-drift 1.0 gmres=1e-2"; do
        echo "== round $round: $a ($(date +%T), load $(cut -d' ' -f1 /proc/loadavg))"
        read -r s d r <<< "$a"
        probe "$s" "$d" 25 ${r:-} 2>&1 | summary | tail -4
    done
done
errors() {  # reference file, then the files to compare with it
    $PY - "$@" <<'PYEOF'
import json, sys
from pathlib import Path
def series(f):
    for line in Path(f).read_text().splitlines()[::-1]:
        if line.startswith("{"):
            d = json.loads(line)
            print(Path(f).name, {k: v for k, v in d.items() if k != "series"})
            return {round(t, 6): (o, p) for t, o, p in d["series"]}
ref = series(sys.argv[1])
for f in sys.argv[2:]:
    s = series(f)
    ts = sorted(set(s) & set(ref))
    do = max(abs(s[t][0] - ref[t][0]) for t in ts)
    dp = max(abs(s[t][1] - ref[t][1]) for t in ts)
    print(f"{Path(f).name}: {len(ts)} times, max|d overlap| {do:.4f} um^3, max|dP| {dp:.2e}")
PYEOF
}
if [ "${LATE:-0}" = 1 ]; then
    for a in "etdrk2 0.025" "adaptive 1e-4" "sbdf2-drift 0.5 gmres=1e-2" "sbdf2-drift 1.0 gmres=1e-2"; do
        read -r s d r <<< "$a"
        probe "$s" "$d" 325 ${r:-} > "$OUT/late-$s-$d.txt" 2>&1
    done
    errors "$OUT/late-etdrk2-0.025.txt" "$OUT"/late-{adaptive,sbdf2-drift}-*.txt
fi
if [ "${WHOLE:-0}" = 1 ]; then     # the whole run from t = 0; wall times whole, one at a time
    for a in "adaptive 1e-6" "adaptive 1e-4" "sbdf2-adaptive 1e-6"; do
        read -r s d <<< "$a"
        /usr/bin/time -f "$s $d: %e s wall, %U s user" \
            $PY tools/stability_probe.py "$RUN" "start:$C" "$s" "$d" 400 > "$OUT/whole-$s-$d.txt"
    done
    errors "$OUT/whole-adaptive-1e-6.txt" "$OUT/whole-adaptive-1e-4.txt" \
        "$OUT/whole-sbdf2-adaptive-1e-6.txt"
fi
