"""A convergence study (``phagompi converge``, docs/convergence.md): one scene at two or more
grid spacings in the same box, the space error of A(t) and P(t) between them, the observed
order and a Richardson estimate of each grid's error (:mod:`phagompi.analysis.convergence`).

Each spacing is an ordinary run directory ``OUT/dx<value>/`` (resume, plot and inspect work on
it); every rank works on one spacing at a time (under ``mpirun -n N``, N ranks per run).  A
rerun skips the finished spacings, resumes interrupted ones (or extends them to a later
time.t_end) and refuses a changed scene.  Exit status: 0 every spacing done and the table
written, 1 a spacing went unstable or failed, 2 bad input, 4 stopped by a signal (rerun it).
"""

from __future__ import annotations

import math
import tomllib
from functools import reduce

import numpy
from mpi4py import MPI

from phagompi.analysis.convergence import MAX_ALGEBRAIC, coarsest_meeting, study
from phagompi.core.comm import print0
from phagompi.core.errors import InputError
from phagompi.io.sweepdir import ConvergenceDirectory
from phagompi.runs.resume import resume_run
from phagompi.runs.run import EXIT_INTERRUPTED, EXIT_UNSTABLE, run_scene
from phagompi.setup.preflight import preflight
from phagompi.setup.scene import (RESUMABLE_KEYS, first_difference, format_value, load_scene,
                                  to_toml, toml_value)

EXIT_FAILED = 1
MAX_PLAUSIBLE_ORDER = 4.0    # the schemes here are of order 1 (pixel) to 2 (smooth) in dx
QUANTITIES = ("A", "P")
COLUMNS = ["quantity", "dx", "n", "max_diff_to_finest", "final_diff_to_finest", "order",
           "est_err_max", "est_err_final", "monotone", "consistent", "geometric_bound"]


def spacings(scene, wanted):
    """[(dx, n)] for the asked spacings in the scene's box: n = k * (n0 / gcd(n0)) points per
    axis, so that the box n * dx stays the same on every axis; dx is the nearest such spacing
    (it is what the run uses, and what is reported).  Descending, duplicates refused."""
    n0, dx0 = list(scene["grid"]["n"]), float(scene["grid"]["dx"])
    g = reduce(math.gcd, n0)
    unit = [n // g for n in n0]
    out = []
    for want in wanted:
        if not (isinstance(want, (int, float)) and math.isfinite(want) and want > 0):
            raise InputError(f"--dx {want!r}: must be a positive number (micron)")
        k = max(1, round(g * dx0 / want))
        out.append((g * dx0 / k, [k * u for u in unit]))
    out.sort(key=lambda s: -s[0])
    for (a, na), (b, _) in zip(out, out[1:]):
        if math.isclose(a, b):
            raise InputError(f"--dx: {a:.6g} um asked twice (box {[n * dx0 for n in n0]} um allows "
                             f"only dx = {g * dx0:g} / k for whole k)")
    if len(out) < 2:
        raise InputError("--dx: a convergence study needs two or more spacings")
    return out


def case_overrides(overrides, dx, n):
    return list(overrides) + [f"grid.n={toml_value(n)}", f"grid.dx={toml_value(dx)}"]


def _resumable(overrides):
    return [o for o in overrides if o.split("=", 1)[0].strip() in RESUMABLE_KEYS]


def check_definition(cdir, base, grid, comm):
    """Rank 0: refuse a study directory made for another scene or other spacings; store the
    definition of a new one.  The error is raised on every rank."""
    err = None
    if comm.Get_rank() == 0:
        try:
            old = cdir.read_definition()
            if old is not None:
                diff = first_difference(base, load_scene(tomllib.loads(old["scene"])))
                if diff is not None:
                    key, ours, theirs = diff
                    raise InputError(f"{cdir.definition}: was made for {key} = "
                                     f"{format_value(theirs)}, not {format_value(ours)}; use "
                                     "another --out")
                if [list(s) for s in old["spacings"]] != [[dx, n] for dx, n in grid]:
                    raise InputError(f"{cdir.definition}: was made for the spacings "
                                     f"{[s[0] for s in old['spacings']]}, not "
                                     f"{[dx for dx, _ in grid]}; use another --out")
            else:
                cdir.write_definition({"scene": to_toml(base), "spacings": [[dx, n] for dx, n in grid]})
        except (OSError, KeyError, TypeError) as exc:
            err = f"{cdir.definition}: cannot be used ({exc})"
        except InputError as exc:
            err = str(exc)
    err = comm.bcast(err, root=0)
    if err is not None:
        raise InputError(err)


def plan(rundir, t_end):
    """run, resume or skip for one spacing's run directory."""
    status = rundir.status()
    if status == "done":
        try:
            have = float(rundir.read_scene()["time"]["t_end"])
        except (InputError, KeyError, ValueError, OSError):
            return "run"
        return "skip" if have >= t_end - 1e-9 * max(1.0, t_end) else "resume"
    if status in ("interrupted", "running") and rundir.has_checkpoints():
        return "resume"
    return "run"


def run_study(source, overrides=(), wanted=(0.8, 0.571, 0.4), out=None, tol=None, comm=None,
              plot=True):
    """``phagompi converge``: run the scene at every spacing, then the error table; returns the
    exit status."""
    comm = MPI.COMM_WORLD if comm is None else comm
    base = load_scene(source, overrides)
    grid = spacings(base, wanted)
    scenes = [load_scene(source, case_overrides(overrides, dx, n)) for dx, n in grid]
    for scene in scenes:                       # every spacing checked before any heavy work
        preflight(scene, comm)
    cdir = ConvergenceDirectory(out or f"out/converge/{base['name']}")
    check_definition(cdir, base, grid, comm)
    t_end = base["time"]["t_end"]
    words = []
    for (dx, n), scene in zip(grid, scenes):
        rundir = cdir.case(dx)
        action = comm.bcast(plan(rundir, t_end) if comm.Get_rank() == 0 else None, root=0)
        print0(f"[converge] dx {dx:.6g} um ({n[0]}x{n[1]}x{n[2]}): {action}", comm=comm)
        if action == "skip":
            rc = 0
        elif action == "resume":
            rc = resume_run(rundir.path, _resumable(overrides) + [f"time.t_end={toml_value(t_end)}"],
                            comm=comm)
        else:
            rc = run_scene(source, case_overrides(overrides, dx, n), rundir.path, overwrite=True,
                           comm=comm)
        words.append({0: "done", EXIT_UNSTABLE: "unstable", EXIT_INTERRUPTED: "interrupted"}.get(rc, "failed"))
        if rc == EXIT_INTERRUPTED:
            print0("[converge] stopped by a signal; run the same command again to go on", comm=comm)
            return EXIT_INTERRUPTED
    status = 0
    if comm.Get_rank() == 0:
        status = report(cdir, grid, words, tol, plot)
    return comm.bcast(status, root=0)


def results(cdir, grid):
    """{quantity: study result} from the spacings' observables (quantities with finite data;
    A needs an A_full reference, else the overlap is studied instead)."""
    runs = [(dx, cdir.case(dx).observables()) for dx, _ in grid]
    out = {}
    for q in QUANTITIES:
        if q == "A" and not all(len(c["A"]) and numpy.isfinite(c["A"]).all() for _, c in runs):
            q = "overlap"
        out[q] = study(runs, q)
    return out


def table_rows(res, grid):
    rows = []
    for q, r in res.items():
        for i, (dx, n) in enumerate(grid):
            order = r["order"][i] if i < len(r["order"]) else math.nan
            rows.append({"quantity": q, "dx": f"{dx:.6g}", "n": "x".join(map(str, n)),
                         "max_diff_to_finest": _g(r["max_diff"][i]),
                         "final_diff_to_finest": _g(r["final_diff"][i]), "order": _g(order),
                         "est_err_max": _g(r["err_max"][i]), "est_err_final": _g(r["err_final"][i]),
                         "monotone": str(r["monotone"]).lower(),
                         "consistent": str(r["consistent"]).lower(),
                         "geometric_bound": _g(r["bound"][i]) if r["bound"] else ""})
    return rows


def _g(v):
    return "" if v is None or not math.isfinite(v) else f"{v:.4g}"


def report(cdir, grid, words, tol, plot):
    """Rank 0: print the table, write converge.csv (and the figure); returns the exit status."""
    if any(w != "done" for w in words):
        bad = [f"dx {dx:.6g}: {w}" for (dx, _), w in zip(grid, words) if w != "done"]
        print(f"[converge] no table: {', '.join(bad)}", flush=True)
        return EXIT_FAILED
    res = results(cdir, grid)
    rows = table_rows(res, grid)
    cdir.write_table(rows, COLUMNS)
    for q, r in res.items():
        p = r["p"]
        head = (f"[converge] {q}: observed order {p:.2f} from the three finest grids"
                if math.isfinite(p) else f"[converge] {q}: no observed order "
                f"({'two grids' if len(grid) < 3 else 'the differences do not shrink'})")
        if math.isfinite(p) and p > MAX_PLAUSIBLE_ORDER:
            head += (f" (above {MAX_PLAUSIBLE_ORDER:g}: the coarse grids are likely not in the "
                     "asymptotic range; add a finer grid before citing the estimates)")
        if r["limit"] is None:
            head += "; no error estimate"
        elif r["monotone"] and r["consistent"]:
            head += "; error estimates are Richardson's"
        else:
            head += ("; NOT in the asymptotic range of one power of dx (" + ("the difference "
                     "to the finest grid does not shrink with each refinement" if not r["monotone"]
                     else "the estimated errors do not scale as dx^p") + "): the Richardson "
                     "estimates below are not an error bar")
        print(head, flush=True)
        if r["bound"] is not None and r["monotone"]:
            bounds = ", ".join(f"dx {h:.6g}: {b:.2g}" for h, b in zip(r["h"], r["bound"])
                               if math.isfinite(b))
            print(f"[converge] {q}: on the finest grids the observed order is above "
                  f"{MAX_ALGEBRAIC:g} and the differences contract by {r['contraction']:.3g} or "
                  f"more per refinement (spectral convergence); assuming the errors contract as "
                  f"fast, error bounds {bounds}", flush=True)
        print(f"{'dx':>10} {'grid':>14} {'max|d| to finest':>17} {'final |d|':>10} "
              f"{'order':>6} {'est. error max':>15} {'final':>10}   (order: this grid and the "
              "next two)", flush=True)
        for row in (x for x in rows if x["quantity"] == q):
            print(f"{row['dx']:>10} {row['n']:>14} {row['max_diff_to_finest'] or '-':>17} "
                  f"{row['final_diff_to_finest'] or '-':>10} {row['order'] or '-':>6} "
                  f"{row['est_err_max'] or '-':>15} {row['est_err_final'] or '-':>10}", flush=True)
        if tol is not None and q != "overlap":        # the overlap is in um^3, tol is not
            h = coarsest_meeting(r, tol)
            print(f"[converge] {q}: coarsest dx within {tol:g}: "
                  + (f"{h:.6g} um" if h is not None else "none (no grid is shown to meet it)"),
                  flush=True)
    print(f"[converge] table in {cdir.table_path}", flush=True)
    if plot:
        from phagompi.analysis.convergence import plot_convergence

        plot_convergence(res).savefig(cdir.figure_path, dpi=150)
        print(f"[converge] figure in {cdir.figure_path}", flush=True)
    return 0
