"""Figure of docs/reproduction.md, "The four disagreements": the early growth of A - A(0)
(touching against a 2 um gap) and P against A (where P has its maximum), from run directories.

    python tools/repro_hypotheses.py OUT.png TOUCHING GAP -- RUN [RUN ...]

TOUCHING, GAP: the alpha 8 runs placed touching and at particles.0.gap = 2 (left panel);
RUN ...: the runs of the right panel, labelled by the keys in which they differ from the first.
"""

import sys
import tomllib
from pathlib import Path

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def load(d):
    return np.genfromtxt(Path(d) / "observables.csv", delimiter=",", names=True)


def flat(scene, prefix=""):
    out = {}
    for k, v in scene.items():
        if isinstance(v, dict):
            out.update(flat(v, prefix + k + "."))
        elif k != "particles":
            out[prefix + k] = v
    for i, p in enumerate(scene.get("particles", [])):
        out.update(flat(p, f"particles.{i}."))
    return out


def label(d, first):
    s = flat(tomllib.loads((Path(d) / "scene.toml").read_text()))
    f = flat(tomllib.loads((Path(first) / "scene.toml").read_text()))
    keys = ("model.alpha", "model.tau", "model.mu", "particles.0.gap")
    diff = [f"{k.split('.')[-1]} {s[k]:g}" for k in keys if s.get(k) != f.get(k)]
    return ", ".join(diff) or f"alpha {s['model.alpha']:g}, tau {s['model.tau']:g} (base)"


def main(argv):
    out, touching, gap = argv[0], argv[1], argv[2]
    runs = argv[argv.index("--") + 1:]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    for d, name in ((touching, "touching"), (gap, "gap 2 um")):
        o = load(d)
        keep = o["t"] > 0
        a1.loglog(o["t"][keep], o["A"][keep] - o["A"][0], label=f"A - A(0), {name} (A(0) = {o['A'][0]:.3f})")
    t = np.array([1.0, 5.0])
    a1.loglog(t, 0.012 * t ** 2, "k--", label=r"$\propto t^2$")
    a1.set_xlim(0.4, 60)
    a1.set_ylim(1e-3, 1.2)
    a1.set_xlabel("t (s)")
    a1.set_ylabel("A(t) - A(0)")
    a1.legend(fontsize=8)
    a1.set_title("alpha 8, r_p 10, dx 0.8", fontsize=9)
    for d in runs:
        o = load(d)
        k = int(np.argmax(o["P"]))
        line, = a2.plot(o["A"], o["P"], label=label(d, runs[0]))
        a2.plot(o["A"][k], o["P"][k], "o", color=line.get_color())
    a2.axvline(0.5, color="0.6", lw=0.8, ls=":")
    a2.set_xlabel("A")
    a2.set_ylabel("P")
    a2.legend(fontsize=8)
    a2.set_title("P against A; dots: the maximum of P", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    print("wrote", out)


if __name__ == "__main__":
    main(sys.argv[1:])
