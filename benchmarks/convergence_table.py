"""The table of benchmarks/convergence.sh: max over t of |A_dx - A_finest|, |P_dx - P_finest|, the
observed order, and a Richardson estimate of each grid's error.

    .venv/bin/python benchmarks/convergence_table.py OUTDIR smooth pixel
"""
import csv, math, sys
import numpy
DX = {32: 1.0, 40: 0.8, 56: 0.5714285714285714, 80: 0.4}

def load(path):
    rows = list(csv.DictReader(open(path)))
    return {round(float(r["t"]), 6): (float(r["A"]), float(r["P"])) for r in rows}

def order3(d12, d23, h1, h2, h3):
    """p with (h1^p - h2^p) / (h2^p - h3^p) = d12 / d23 (bisection on [0.05, 8])."""
    q = d12 / d23
    def f(p):
        return (h1 ** p - h2 ** p) / (h2 ** p - h3 ** p) - q
    lo, hi = 0.05, 8.0
    if f(lo) * f(hi) > 0:
        return float("nan")
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if f(lo) * f(mid) <= 0: hi = mid
        else: lo = mid
    return 0.5 * (lo + hi)

base = sys.argv[1]
for init in sys.argv[2:]:
    runs = {}
    for n in DX:
        try:
            runs[n] = load(f"{base}/{init}-{n}/observables.csv")
        except OSError:
            pass
    ns = sorted(runs)
    if len(ns) < 2:
        continue
    times = sorted(set.intersection(*[set(runs[n]) for n in ns]))
    A = {n: numpy.array([runs[n][t][0] for t in times]) for n in ns}
    P = {n: numpy.array([runs[n][t][1] for t in times]) for n in ns}
    fin = ns[-1]
    print(f"## {init}: {len(times)} common times 0..{times[-1]} s; finest dx {DX[fin]:.3f}")
    for name, X in (("A", A), ("P", P)):
        print(f"  {name}: dx, max_t |X_dx - X_finest|, final |X_dx - X_finest|, order vs next")
        errs = {n: numpy.max(numpy.abs(X[n] - X[fin])) for n in ns[:-1]}
        for i, n in enumerate(ns[:-1]):
            nxt = ns[i + 1]
            p = (math.log(errs[n] / errs[nxt]) / math.log(DX[n] / DX[nxt])
                 if nxt in errs and errs[nxt] > 0 else float("nan"))
            print(f"    dx {DX[n]:.3f}: max {errs[n]:.2e}  final {abs(X[n][-1] - X[fin][-1]):.2e}  order {p:.2f}")
        if len(ns) >= 3:
            h1, h2, h3 = (DX[n] for n in ns[-3:])
            d12 = numpy.max(numpy.abs(X[ns[-3]] - X[ns[-2]])); d23 = numpy.max(numpy.abs(X[ns[-2]] - X[ns[-1]]))
            p = order3(d12, d23, h1, h2, h3)
            if math.isfinite(p):
                lim = X[ns[-1]] + (X[ns[-1]] - X[ns[-2]]) / ((h2 / h3) ** p - 1.0)
                print(f"    three finest grids: observed order {p:.2f}; Richardson estimate of each grid's max error:")
                for n in ns:
                    print(f"      dx {DX[n]:.3f}: {numpy.max(numpy.abs(X[n] - lim)):.2e}")
            else:
                print(f"    three finest grids: no order (differences {d12:.2e}, {d23:.2e} not shrinking)")
