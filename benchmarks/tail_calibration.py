"""The resolution monitor's calibration table and plot (docs/convergence.md, "The resolution
monitor"): for each study of benchmarks/tail_calibration.sh, each grid's worst spectral tail
over its run (the maximum of the tail_* columns of its observables.csv) beside the space error
of A that `phagompi converge` measured for it (its converge.csv: the geometric bound where the
command gives one (spectral convergence), else the Richardson estimate, else the difference to
the finest grid).  A study without a reference measured the overlap: its errors are divided by
the scene's A_full (A_FULL), the error of A at a fixed A_full.

    .venv/bin/python benchmarks/tail_calibration.py OUT [PLOT.png]        # from the studies
    .venv/bin/python benchmarks/tail_calibration.py --csv docs/data/tail-calibration.csv [PLOT.png]

The first form also writes OUT/tail-calibration.csv (scene, dx, worst tail, space error of A,
its kind): the committed docs/data/tail-calibration.csv is that table, which the second form
prints and plots again without the studies.
"""

import csv
import json
import math
import sys
import tomllib
from pathlib import Path

from phagompi.io.rundir import observables_arrays


#: A_full of the reference-free studies' scenes at dx 0.8 (docs/benchmarks.md and
#: docs/convergence.md: each scene's own reference run; for the small bead at alpha 8, whose
#: reference does not finish at dx 0.8, its overlap at 25 s on the finest grid, which is at most
#: A_full, so that its errors are over-, not underestimated)
A_FULL = {"fig2-a4": 863.122, "fig2-a8": 862.699, "prolate-tip": 256.364, "small-a8": 76.16}
#: lone runs whose space error another study measured: (error of A, where): the alpha 8 Fig. 2
#: study of docs/convergence.md (its geometric bounds, same box, 20 s, each grid's A_full)
KNOWN = {"fig2-a8-dx0.8": (4.0e-3, "bound, alpha 8 study"),
         "fig2-a8-dx0.64": (1.1e-3, "bound, alpha 8 study")}


def study_a_full(study):
    """None for a study with a reference (its A is normalised already), else the A_full its
    overlap errors are divided by."""
    definition = json.loads((Path(study) / "converge.json").read_text())
    raw = tomllib.loads(definition["scene"])
    if raw["numerics"]["reference"] != "none":
        return None
    return A_FULL[Path(study).name]


def worst_tail(run):
    cols = observables_arrays(run)
    best = (0.0, "-", math.nan)
    for k, v in cols.items():
        if k.startswith("tail_"):
            for t, x in zip(cols["t"], v):
                if math.isfinite(x) and x > best[0]:
                    best = (float(x), k[5:], float(t))
    return best, float(cols["t"][-1])


def num(text):
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def rows_of(study):
    """(label, dx, n, tail, field, t_tail, t_end, error, kind) per grid of a study directory, or
    of a lone run directory (its error unknown)."""
    study = Path(study)
    out = []
    table = study / "converge.csv"
    if table.exists():
        full = study_a_full(study)
        with open(table, newline="") as f:
            for r in csv.DictReader(f):
                if r["quantity"] not in ("A", "overlap"):
                    continue
                dx = num(r["dx"])
                run = next(p for p in study.iterdir() if p.is_dir() and p.name.startswith("dx")
                           and math.isclose(float(p.name[2:]), dx, rel_tol=1e-6))
                (tail, field, tt), t_end = worst_tail(run)
                for key, kind in (("geometric_bound", "bound"), ("est_err_max", "Richardson"),
                                  ("max_diff_to_finest", "to finest")):
                    err = num(r.get(key))
                    if math.isfinite(err):
                        break
                else:
                    err, kind = math.nan, "finest"
                if full is not None:
                    err, kind = err / full, f"{kind}, overlap / A_full {full:.5g}"
                out.append((study.name, dx, r["n"], tail, field, tt, t_end, err, kind))
    elif (study / "observables.csv").exists():
        (tail, field, tt), t_end = worst_tail(study)
        status = (study / "run.status").read_text().strip()
        err, kind = KNOWN.get(study.name, (math.nan, status))
        grid = tomllib.loads((study / "scene.toml").read_text())["grid"]
        n = "x".join(map(str, grid["n"])) if isinstance(grid["n"], list) else str(grid["n"])
        out.append((study.name, float(grid["dx"]), n, tail, field, tt, t_end, err, kind))
    return out


def scene(name):
    return name.split("-dx")[0]


def write_csv(rows, path):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["scene", "dx", "worst_tail", "space_error_A", "error_kind"])
        for label, dx, _, tail, _, _, _, err, kind in rows:
            w.writerow([scene(label), f"{dx:.4g}", f"{tail:.3g}",
                        f"{err:.3g}" if math.isfinite(err) else "", kind])


def read_csv(path):
    """The rows of a written table, as rows_of gives them (grid and times unknown)."""
    with open(path, newline="") as f:
        return [(r["scene"], float(r["dx"]), "-", float(r["worst_tail"]), "-", math.nan,
                 math.nan, num(r["space_error_A"]), r["error_kind"]) for r in csv.DictReader(f)]


def main(root, plot=None):
    if root == "--csv":
        root, plot = plot, None if len(sys.argv) < 4 else sys.argv[3]
        rows = read_csv(root)
        print("| scene | dx | worst tail | space error of A | error from |")
        print("| --- | --- | --- | --- | --- |")
        for label, dx, _, tail, _, _, _, err, kind in rows:
            shown = f"{err:.2e}" if math.isfinite(err) else "-"
            print(f"| {label} | {dx:.4g} | {tail:.2e} | {shown} | {kind} |")
    else:
        rows = []
        for study in sorted(Path(root).iterdir()):
            if study.is_dir():
                rows += rows_of(study)
        print("| study | dx | grid | worst tail (field, t) | run to | space error of A (kind) |")
        print("| --- | --- | --- | --- | --- | --- |")
        for label, dx, n, tail, field, tt, t_end, err, kind in rows:
            print(f"| {label} | {dx:.4g} | {n} | {tail:.2e} ({field}, {tt:g} s) | {t_end:g} s | "
                  f"{err:.2e} ({kind}) |")
        write_csv(rows, Path(root) / "tail-calibration.csv")
    if plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(6, 4.2))
        for label in dict.fromkeys(scene(r[0]) for r in rows):
            pts = sorted((r[3], r[7]) for r in rows
                         if scene(r[0]) == label and math.isfinite(r[7]) and r[7] > 0)
            if pts:
                ax.loglog(*zip(*pts), "o-", label=label)
        lo = min(r[3] for r in rows if r[3] > 0)
        ax.loglog([lo, 0.05], [lo, 0.05], color="0.6", lw=0.8, label="error = 1.0 x tail")
        ax.axhline(1e-3, color="k", lw=0.8, ls="--")
        ax.axvline(1e-3, color="k", lw=0.8, ls=":", label="default threshold")
        ax.set_xlabel("worst spectral tail over the run (energy above 2/3 Nyquist)")
        ax.set_ylabel("space error of A")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(plot, dpi=110)


if __name__ == "__main__":
    main(*sys.argv[1:3])
