"""The uptake diagram's committed table (docs/data/uptake-diagram.csv) as the markdown table of
docs/reproduction.md ("The diagram, case by case, settled"), one row per finished case.

    .venv/bin/python benchmarks/diagram_table.py [docs/data/uptake-diagram.csv]
"""

import csv
import sys


def main(path="docs/data/uptake-diagram.csv"):
    with open(path, newline="") as f:
        rows = sorted(csv.DictReader(f), key=lambda r: (float(r["particles.0.radius"]),
                                                        float(r["model.alpha"])))
    print("| alpha | r_p | status | t_end (s) | A(t_end) | A_inf +- err | flag | dx (grid) | box | "
          "worst tail | wall (s) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    cost = {}
    for r in rows:
        err = f"{float(r['A_inf']):.4f} +- {float(r['A_inf_err']):.4f}" if r["A_inf"] else "-"
        box = BOXES.get(r.get("symmetry", ""), r.get("symmetry") or "-")
        print(f"| {float(r['model.alpha']):g} | {float(r['particles.0.radius']):g} | "
              f"{r['status']} | {float(r['t_end']):g} | {float(r['A_final']):.4f} | {err} | "
              f"{r['A_inf_flag'] or '-'} | {float(r['dx']):g} ({r['n']}) | {box} | "
              f"{float(r['worst_tail']):.1e} | {float(r['wall_s']):.0f} |")
        n, wall = cost.get(box, (0, 0.0))
        cost[box] = (n + 1, wall + float(r["wall_s"]))
    total = sum(w for _, w in cost.values())
    parts = "; ".join(f"{box} box {n} cells, {w / 3600:.2f} h" for box, (n, w) in sorted(cost.items()))
    print(f"\n**Done: {len(rows)} of 110.** Their cost: {total / 3600:.2f} h of one core ({parts}).")


BOXES = {"xy": "quarter", "x": "half", "y": "half", "none": "full"}


if __name__ == "__main__":
    main(*sys.argv[1:2])
