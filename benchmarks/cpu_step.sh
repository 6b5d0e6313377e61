#!/usr/bin/env bash
# CPU per-step cost against the FFT floor: the sphere scene at 64^3 and 128^3, float64 and
# float32, on 1 rank, 2 ranks, and 1 rank with 2 FFTW (and numexpr) threads; one table, then the
# 2-rank speedups of the step and of the bare transforms.  About 3-5 minutes on 2 cores.
# Usage: benchmarks/cpu_step.sh [steps]   (default 10)
set -euo pipefail
cd "$(dirname "$0")/.."
steps=${1:-10}
csv=$(mktemp /tmp/phagompi-cpu-step-XXXXXX.csv)
rm -f "$csv"
export OMP_NUM_THREADS=1
echo "load before: $(uptime)"
# one process per precision, so that each peak RSS is that precision's alone
run() {
    local np=$1
    shift
    for dtype in float64 float32; do
        mpirun -n "$np" .venv/bin/phagompi bench step --n 64 128 --dtype "$dtype" \
            --steps "$steps" --csv "$csv" "$@" >/dev/null
    done
}
run 1
run 2
run 1 --threads 2
echo "load after:  $(uptime)"
.venv/bin/python - "$csv" <<'PY'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
print(f"{'n':>5} {'ranks':>5} {'layout':>12} {'threads':>7} {'dtype':>8} {'ms/step':>9} {'FFT floor':>9} "
      f"{'ratio':>6} {'peak RSS MB':>11}")
for r in rows:
    print(f"{r['n']:>5} {r['ranks']:>5} {r['layout']:>12} {r['threads']:>7} {r['dtype']:>8} "
          f"{float(r['step_ms']):9.1f} {float(r['floor_ms']):9.1f} {float(r['ratio']):6.2f} "
          f"{float(r['rss_mb']):11.0f}")
key = lambda r: (r["n"], r["dtype"])
one = {key(r): r for r in rows if r["ranks"] == "1" and r["threads"] == "1"}
print("2-rank speedup (1-rank time / 2-rank time): step vs bare transforms")
for r in rows:
    if r["ranks"] == "2" and key(r) in one:
        o = one[key(r)]
        s_step = float(o["step_ms"]) / float(r["step_ms"])
        s_fft = float(o["floor_ms"]) / float(r["floor_ms"])
        print(f"  {r['n']:>4}^3 {r['dtype']}: step {s_step:.2f}x, transforms {s_fft:.2f}x, "
              f"ratio {s_step / s_fft:.0%} (target >= 90%)")
PY
rm -f "$csv"
