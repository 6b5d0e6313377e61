#!/bin/bash
# Issue 24 item 3: the drift implicit (tools/stability_probe.py sbdf2-drift) against the default
# on the Fig. 2 run's late phase (docs/benchmarks.md, "The drift implicit, tried"). One rank.
#   benchmarks/implicit_drift.sh [OUT]           # the run to 75 s, then the timings: ~4 min quiet
#   LATE=1 benchmarks/implicit_drift.sh [OUT]    # and 75 -> 400 s with errors: ~25 min more
# Timings: 25 s from the t = 75 s checkpoint, one probe at a time, alternating, two rounds.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-$(mktemp -d /tmp/phagompi-drift-XXXXXX)}
PY=.venv/bin/python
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
if [ "${LATE:-0}" = 1 ]; then
    for a in "etdrk2 0.025" "adaptive 1e-4" "sbdf2-drift 0.5 gmres=1e-2" "sbdf2-drift 1.0 gmres=1e-2"; do
        read -r s d r <<< "$a"
        probe "$s" "$d" 325 ${r:-} > "$OUT/late-$s-$d.txt" 2>&1
    done
    $PY - "$OUT" <<'PYEOF'
import json, sys
from pathlib import Path
out = Path(sys.argv[1])
def series(f):
    for line in f.read_text().splitlines()[::-1]:
        if line.startswith("{"):
            return {round(t, 6): (o, p) for t, o, p in json.loads(line)["series"]}
ref = series(out / "late-etdrk2-0.025.txt")
for f in sorted(out.glob("late-*.txt")):
    s = series(f)
    ts = sorted(set(s) & set(ref))
    do = max(abs(s[t][0] - ref[t][0]) for t in ts)
    dp = max(abs(s[t][1] - ref[t][1]) for t in ts)
    print(f"{f.name}: {len(ts)} times, max|d overlap| {do:.4f} um^3, max|dP| {dp:.2e}")
PYEOF
fi
