"""The full-box symmetry checks of benchmarks/symmetry_checks.sh as the markdown table of
docs/core.md ("Which scenes keep the symmetry"): per scene, how far it ran, the largest asym_rho
and asym_p over the run (and when), and the first time either passed 1e-6.

    .venv/bin/python benchmarks/symmetry_checks.py OUT
"""

import csv
import sys
import tomllib
from pathlib import Path

BROKEN = 1e-6


def main(out):
    print("| scene | grid | t_end (s) | max asym_rho (at s) | max asym_p (at s) | past 1e-6 | alpha |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for d in sorted(p for p in Path(out).iterdir() if (p / "observables.csv").is_file()):
        with open(d / "observables.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        scene = tomllib.loads((d / "scene.toml").read_text())
        grid, alpha = scene["grid"]["n"], scene["model"]["alpha"]
        cells = []
        for key in ("asym_rho", "asym_p"):
            values = [(float(r[key]), float(r["t"])) for r in rows if r.get(key) not in ("", None)]
            v, t = max(values) if values else (float("nan"), float("nan"))
            cells.append(f"{v:.1e} ({t:g})")
        past = next((float(r["t"]) for r in rows
                     if max(float(r["asym_rho"]), float(r["asym_p"])) > BROKEN), None)
        print(f"| {d.name} | {grid} | {float(rows[-1]['t']):g} | {cells[0]} | {cells[1]} | "
              f"{'no' if past is None else f'at {past:g} s'} | {alpha} |")


if __name__ == "__main__":
    main(sys.argv[1])
