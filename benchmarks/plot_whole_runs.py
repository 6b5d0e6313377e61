"""The figure of benchmarks/whole_runs.sh: A(t) of the demo in the paper's
setting and with the default numerics, and each one's |A - A_ref| against the fine reference,
the whole-command wall times in the legend.

    .venv/bin/python benchmarks/plot_whole_runs.py OUT PNG [TITLE]

OUT is whole_runs.sh's directory (its ``paper``, ``default`` and ``ref`` runs and
``walls.txt``).  TITLE names the case (default: the demo's).
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from phagompi import read_observables  # noqa: E402


def main(out, png, title="The demo (dx 0.8, 40^3, 1 rank) to 30 s"):
    out = Path(out)
    walls = dict(line.split() for line in (out / "walls.txt").read_text().splitlines())
    ref = read_observables(out / "ref", frame=False)
    runs = {"paper": ("the paper's setting: paper, dt 1e-3 s, explicit constraint", "C3"),
            "default": ("the default: adaptive, tol 1e-4", "C0")}
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(6.4, 6.0), sharex=True)
    top.plot(ref["t"], ref["A"], color="k", lw=3, alpha=0.3,
             label=f"reference: adaptive, tol 1e-6 ({float(walls['ref']):.0f} s)")
    for name, (label, color) in runs.items():
        d = read_observables(out / name, frame=False)
        steps = int(d["step"][-1])
        text = f"{label}: {float(walls[name]):.1f} s, {steps} steps"
        top.plot(d["t"], d["A"], color=color, lw=1.2, label=text)
        err = np.abs(np.asarray(d["A"]) - np.asarray(ref["A"]))
        bottom.semilogy(d["t"][1:], np.maximum(err[1:], 1e-12), color=color, lw=1.2,
                        label=f"max {err.max():.1e}")
    top.set_ylabel("A(t)")
    top.legend(fontsize=7, loc="lower right")
    bottom.axhline(1e-4, color="grey", ls=":", lw=1)
    bottom.set_ylabel("|A - A_ref|")
    bottom.set_xlabel("t (s)")
    bottom.legend(fontsize=7, loc="lower right")
    ratio = float(walls["paper"]) / float(walls["default"])
    top.set_title(f"{title}, whole commands: {ratio:.1f}x", fontsize=9)
    fig.tight_layout()
    fig.savefig(png, dpi=90)


if __name__ == "__main__":
    if len(sys.argv) not in (3, 4):
        sys.exit(__doc__)
    main(*sys.argv[1:])
