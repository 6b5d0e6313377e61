"""Is the settled stop's error bar honest?  For each run directory given, the estimate the
settled stop at time.settle_err = ERR (default 0.02) would have stopped with (the first check,
every 10 s from 50 s, whose flag is ok or saturated with an error bar within ERR: the run's
own rule, SettledStop), against the estimate from the whole run (longer, settled further).

    .venv/bin/python benchmarks/settle_honesty.py [--err 0.02] RUN_DIR ...
"""

import sys

from phagompi.analysis.extrapolate import final_engulfment
from phagompi.io.rundir import observables_arrays
from phagompi.runs.outputs import SETTLED_FLAGS


def first_settled(t, a, err, after=50.0, every=10.0):
    check = after
    while check <= t[-1] + 1e-9:
        keep = [i for i, x in enumerate(t) if x <= check + 1e-9]
        value, bar, flag, _ = final_engulfment([t[i] for i in keep], [a[i] for i in keep])
        if flag in SETTLED_FLAGS and bar <= err:
            return check, value, bar, flag
        check += every
    return None


def main(argv):
    err = 0.02
    if argv[:1] == ["--err"]:
        err, argv = float(argv[1]), argv[2:]
    print("| run | stop at err <= %g: t, A_inf +- err (flag) | whole run: t_end, A_inf +- err (flag) "
          "| difference | within the bar |" % err)
    print("| --- | --- | --- | --- | --- |")
    for d in argv:
        c = observables_arrays(d)
        t, a = list(map(float, c["t"])), list(map(float, c["A"]))
        whole = final_engulfment(t, a)
        first = first_settled(t, a, err)
        if first is None:
            print(f"| {d} | not settled by {t[-1]:g} s | {t[-1]:g} s, {whole[0]:.4f} +- "
                  f"{whole[1]:.2g} ({whole[2]}) | - | - |")
            continue
        ts, v, bar, flag = first
        diff = abs(v - whole[0])
        print(f"| {d} | {ts:g} s, {v:.4f} +- {bar:.2g} ({flag}) | {t[-1]:g} s, {whole[0]:.4f} +- "
              f"{whole[1]:.2g} ({whole[2]}) | {diff:.2g} | {'yes' if diff <= bar else 'NO'} |")


if __name__ == "__main__":
    main(sys.argv[1:])
