"""A resume: continue the run in a run directory from a checkpoint, on any number of ranks.

Only the keys of :data:`phagompi.setup.scene.RESUMABLE` may change, and the grid within the
same box (:data:`~phagompi.setup.scene.REGRID`: grid.n and grid.dx with n * dx unchanged per
axis): the state is then resampled onto the new grid by spectral interpolation
(:func:`~phagompi.io.checkpoint.load_resampled`), the static fields and A_full are made on it as
its own run makes them, and the rows already written are renormalised by the new A_full.  A
checkpoint of another run (its scene differs from the directory's scene.toml in anything else)
is refused."""

from __future__ import annotations

import copy
import csv
import json
import math
import tomllib
from pathlib import Path

from mpi4py import MPI

from phagompi import __version__
from phagompi.io.checkpoint import (CheckpointError, collective_header, load_arrays, load_history,
                                   load_resampled, newest_valid)
from phagompi.io.rundir import RunDirectory
from phagompi.runs.reference import a_full
from phagompi.runs.run import check_schedules, execute
from phagompi.setup.build import build, make_grid
from phagompi.setup.preflight import preflight
from phagompi.setup.scene import (RESUMABLE, RESUMABLE_TEXT, apply_override, first_difference,
                                  format_value, load_scene, resolve, stored, to_toml)


#: The keys a resume onto another grid of the same box changes (``phagompi resume DIR --set
#: grid.dx=... --set 'grid.n=[...]'``): the state is resampled spectrally.
REGRID = frozenset({("grid", "n"), ("grid", "dx")})


def box_of(scene):
    """The box of a scene, grid.n * grid.dx per axis, micron."""
    n, dx = scene["grid"]["n"], float(scene["grid"]["dx"])
    return [k * dx for k in (n if isinstance(n, (list, tuple)) else [n] * 3)]


def same_box(a, b):
    """True when the scenes' boxes agree to 1e-9 relative on every axis."""
    return all(math.isclose(x, y, rel_tol=1e-9) for x, y in zip(box_of(a), box_of(b)))


def resume_run(directory, overrides=(), checkpoint=None, comm=None):
    """``phagompi resume``: continue the run in ``directory`` from a checkpoint (default: the
    newest valid one); returns the exit status."""
    comm = MPI.COMM_WORLD if comm is None else comm
    rundir = RunDirectory(directory)
    if not rundir.is_run():
        raise CheckpointError(f"{rundir}: not a phagompi run directory (no {rundir.OBSERVABLES})")
    if not rundir.scene_path.exists():
        raise CheckpointError(f"{rundir}: not a complete phagompi run directory (no {rundir.SCENE})")
    try:
        own = load_scene(dict(stored(rundir.read_scene()), origin=str(rundir.scene_path)))
    except tomllib.TOMLDecodeError as exc:
        raise CheckpointError(f"{rundir.scene_path}: not a valid scene file ({exc})") from None
    log = rundir.logger(comm)
    if checkpoint is None:
        path, header = newest_valid(rundir.checkpoints, comm, log)
    else:
        path = Path(checkpoint)
        header = collective_header(path, comm)
    saved = stored(json.loads(header["scene"]))
    scene = resumed_scene(path, saved, overrides, own, rundir.scene_path)
    preflight(scene, comm)
    check_schedules(scene)
    old_n = list(saved_grid_n(saved, scene))
    regrid = old_n != list(scene["grid"]["n"])
    if regrid and scene["output"]["snapshot_every"] > 0:
        raise CheckpointError(f"{rundir}: a resume onto another grid writes no snapshots (its "
                              "snapshots and their XDMF index hold one grid): add --set "
                              "output.snapshot_every=0")
    grid = make_grid(scene, comm)
    names, bodies = json.loads(header["fields"]), json.loads(header["bodies"])
    if regrid:
        # the state resampled spectrally; the static fields, and A_full, made on the new grid
        # as that grid's own run makes them; a two-step scheme starts again with one step
        state, static, history = load_resampled(path, grid, names, old_n), None, None
    else:
        state, static = load_arrays(path, grid, names, bodies)
        history = load_history(path, grid, names) if "history_h" in header else None
    problem = build(scene, grid=grid, V0=float(header["V0"]), static=static, log=log)
    if problem.model.names != names:
        raise CheckpointError(f"{path}: holds fields {names}, this scene evolves {problem.model.names}")
    problem.state = state
    log(f"phagompi {__version__}, {comm.Get_size()} rank(s): resuming {rundir} from {path} "
        f"(t = {float(header['t']):g} s, step {int(header['step'])}, written on "
        f"{int(header['ranks'])} rank(s))")
    full = {int(k): v for k, v in json.loads(header["a_full"]).items()}
    errors = {int(k): v for k, v in json.loads(header.get("a_full_error", "{}")).items()}
    if regrid:
        log(f"regridded: the checkpoint's {'x'.join(map(str, old_n))} grid (dx "
            f"{float(saved['grid']['dx']):.6g} um) resampled onto {grid.describe()} by spectral "
            "interpolation; the static fields made on the new grid")
        full, errors = regrid_a_full(scene, full, errors, comm, log)
        rescale_rows(rundir, full, json.loads(header["a_full"]), int(header["observables_rows"]),
                     comm, log)
    rundir.write_scene(to_toml(scene), comm)
    return execute(problem, rundir, full, log, header=header, errors=errors, history=history)


def saved_grid_n(saved, scene):
    """The checkpoint's grid.n as three ints (its scene resolved)."""
    return resolve({k: v for k, v in saved.items() if k != "origin"})["grid"]["n"]


def regrid_a_full(scene, full, errors, comm, log):
    """A_full of every particle on the new grid (as that grid's own run has it: the reference
    of the new scene, cached), where the run has a reference; else the checkpoint's."""
    if scene["numerics"]["reference"] != "auto" or not full:
        return full, errors
    new, new_err = {}, {}
    for i in range(len(scene["particles"])):
        entry = a_full(scene, i, comm, log=log)
        new[i], new_err[i] = entry["A_full"], entry.get("A_full_error")
    return new, new_err


def rescale_rows(rundir, full, old_full, keep_rows, comm, log):
    """Rank 0: the kept rows of observables.csv normalised by the new grid's A_full (A_i times
    old / new A_full, A their mean over the particles with a value), so that A is one series
    across the change of grid; one log line with the factors."""
    old = {int(k): float(v) for k, v in old_full.items()}
    factors = {i: old[i] / full[i] for i in full if i in old and old[i] and full[i]}
    if not factors or all(f == 1.0 for f in factors.values()):
        return
    if comm.Get_rank() == 0:
        path = rundir.observables_path
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
        head, body = rows[0], rows[1:]
        col = {name: j for j, name in enumerate(head)}
        several = "A_1" in col
        for r in body[:keep_rows]:
            if several:
                vals = []
                for i, fac in factors.items():
                    j = col[f"A_{i + 1}"]
                    v = float(r[j]) * fac
                    r[j] = repr(v)
                    vals += [v] if math.isfinite(v) else []
                r[col["A"]] = repr(sum(vals) / len(vals)) if vals else "nan"
            else:
                r[col["A"]] = repr(float(r[col["A"]]) * factors[0])
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "w", newline="") as f:
            csv.writer(f).writerows([head] + body[:keep_rows])
        tmp.replace(path)
    comm.Barrier()
    log("A of the rows before the regrid renormalised by the new grid's A_full: "
        + ", ".join(f"particle {i}: {old[i]:.6g} -> {full[i]:.6g}" for i in factors))


def resumed_scene(path, saved, overrides, own=None, own_path=RunDirectory.SCENE):
    """The checkpoint's scene with the allowed overrides; anything else refused.

    ``own`` is the run directory's resolved scene.toml: a checkpoint whose scene differs from
    it in anything a resume may not change belongs to another run and is refused."""
    raw = {k: v for k, v in copy.deepcopy(saved).items() if k != "origin"}
    if own is not None:
        # a run resumed onto another grid of its box has that grid in its scene.toml
        regridded = same_box(resolve(raw), own)
        diff = first_difference(resolve(raw), own, RESUMABLE | REGRID if regridded else RESUMABLE,
                                unplaced=True)
        if diff is not None:
            key, theirs, ours = diff
            raise CheckpointError(f"{path}: belongs to another run: its {key} = "
                                  f"{format_value(theirs)}, {own_path} has {format_value(ours)}; "
                                  "resume from a checkpoint of this run")
    for item in overrides:
        apply_override(raw, item)
    scene = resolve(raw)
    before = resolve({k: v for k, v in saved.items() if k != "origin"})
    diff = first_difference(scene, before, RESUMABLE | REGRID)
    if diff is not None:
        key, ours, theirs = diff
        raise CheckpointError(f"{path}: was written for {key} = {format_value(theirs)}, not "
                              f"{format_value(ours)}; a resume may change only {RESUMABLE_TEXT}, "
                              "and the grid within the same box")
    if not same_box(scene, before):
        raise CheckpointError(
            f"{path}: was written on the box {format_value(box_of(before))} um (grid.n * "
            f"grid.dx); grid.n = {format_value(scene['grid']['n'])} at grid.dx = "
            f"{format_value(scene['grid']['dx'])} makes {format_value(box_of(scene))} um; a "
            "resume may change the grid only within the same box")
    scene["origin"] = saved.get("origin", str(path))
    return scene
