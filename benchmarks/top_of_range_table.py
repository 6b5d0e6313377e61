"""The hard cases at the top of the range (benchmarks/top_of_range.sh) as the markdown table of
docs/benchmarks.md, one row per finished case of docs/data/top-of-range/SCENE.csv.

    .venv/bin/python benchmarks/top_of_range_table.py [docs/data/top-of-range]
"""

import csv
import sys
from pathlib import Path


def main(folder="docs/data/top-of-range"):
    print("| scene | alpha | status | t_end (s) | P max (at s) | dx (grid) | box | worst tail | "
          "wall (s) | note |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for path in sorted(Path(folder).glob("*.csv")):
        with open(path, newline="") as f:
            rows = sorted(csv.DictReader(f), key=lambda r: float(r["model.alpha"]))
        for r in rows:
            pmax = (f"{float(r['P_max']):.3f} ({float(r['t_P_max']):g})" if r["P_max"] else "-")
            tail = f"{float(r['worst_tail']):.1e}" if r["worst_tail"] else "-"
            print(f"| {path.stem} | {float(r['model.alpha']):g} | {r['status']} | "
                  f"{float(r['t_end']):g} | {pmax} | {float(r['dx']):g} ({r['n']}) | "
                  f"{r.get('symmetry') or '-'} | {tail} | {float(r['wall_s']):.0f} | "
                  f"{r['message'] or '-'} |")


if __name__ == "__main__":
    main(*sys.argv[1:2])
