"""Figure and table of docs/reproduction.md, Fig. 2C: A at the end of each run and the
extrapolated A(t -> inf) (phagompi.analysis.extrapolate, the sweep's own method) against the
bead radius, one line per alpha.

    python tools/repro_uptake.py OUT.png RUN [RUN ...]

RUN: run directories (a sweep's cases/<id>/ or single runs), each with scene.toml and
observables.csv; the table is printed as markdown.
"""

import sys
import tomllib
from collections import defaultdict
from pathlib import Path

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from phagompi.analysis.extrapolate import final_engulfment


def main(argv):
    out, runs = argv[0], argv[1:]
    rows = defaultdict(list)
    for d in runs:
        scene = tomllib.loads((Path(d) / "scene.toml").read_text())
        o = np.genfromtxt(Path(d) / "observables.csv", delimiter=",", names=True)
        a_inf, err, flag, _ = final_engulfment(o["t"], o["A"])
        alpha, rp = scene["model"]["alpha"], scene["particles"][0]["radius"]
        rows[alpha].append((rp, o["A"][-1], o["t"][-1], a_inf, err, flag))
    print("| alpha | r_p | t_end | A(t_end) | A_inf | flag |")
    print("| --- | --- | --- | --- | --- | --- |")
    fig, ax = plt.subplots(figsize=(6, 4))
    for alpha in sorted(rows):
        r = sorted(rows[alpha])
        for rp, a_end, t_end, a_inf, err, flag in r:
            e = "" if not np.isfinite(err) else f" +- {err:.2f}"
            print(f"| {alpha:g} | {rp:g} | {t_end:g} s | {a_end:.3f} | {a_inf:.2f}{e} | {flag} |")
        x = [q[0] for q in r]
        line, = ax.plot(x, [q[1] for q in r], "o-", label=f"alpha {alpha:g}: A(400 s)")
        ax.errorbar(x, [q[3] for q in r], yerr=[q[4] if np.isfinite(q[4]) else 0 for q in r],
                    fmt="s--", color=line.get_color(), mfc="none", capsize=3,
                    label=f"alpha {alpha:g}: A_inf (fit)")
    ax.set_xlabel("bead radius r_p (um)")
    ax.set_ylabel("A")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title("r_c 14, dx 0.8: final engulfment against bead size", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    print("wrote", out)


if __name__ == "__main__":
    main(sys.argv[1:])
