"""A resume: continue the run in a run directory from a checkpoint, on any number of ranks.

Only the keys of :data:`phagompi.setup.scene.RESUMABLE` may change; a checkpoint of another
run (its scene differs from the directory's scene.toml in anything else) is refused."""

from __future__ import annotations

import copy
import json
import tomllib
from pathlib import Path

from mpi4py import MPI

from phagompi import __version__
from phagompi.io.checkpoint import (CheckpointError, collective_header, load_arrays, load_history,
                                   newest_valid)
from phagompi.io.rundir import RunDirectory
from phagompi.runs.run import check_schedules, execute
from phagompi.setup.build import build, make_grid
from phagompi.setup.preflight import preflight
from phagompi.setup.scene import (RESUMABLE_TEXT, apply_override, first_difference, format_value,
                                  load_scene, resolve, stored, to_toml)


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
    grid = make_grid(scene, comm)
    names, bodies = json.loads(header["fields"]), json.loads(header["bodies"])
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
    rundir.write_scene(to_toml(scene), comm)
    return execute(problem, rundir, full, log, header=header, errors=errors, history=history)


def resumed_scene(path, saved, overrides, own=None, own_path=RunDirectory.SCENE):
    """The checkpoint's scene with the allowed overrides; anything else refused.

    ``own`` is the run directory's resolved scene.toml: a checkpoint whose scene differs from
    it in anything a resume may not change belongs to another run and is refused."""
    raw = {k: v for k, v in copy.deepcopy(saved).items() if k != "origin"}
    if own is not None:
        diff = first_difference(resolve(raw), own, unplaced=True)
        if diff is not None:
            key, theirs, ours = diff
            raise CheckpointError(f"{path}: belongs to another run: its {key} = "
                                  f"{format_value(theirs)}, {own_path} has {format_value(ours)}; "
                                  "resume from a checkpoint of this run")
    for item in overrides:
        apply_override(raw, item)
    scene = resolve(raw)
    diff = first_difference(scene, resolve({k: v for k, v in saved.items() if k != "origin"}))
    if diff is not None:
        key, ours, theirs = diff
        raise CheckpointError(f"{path}: was written for {key} = {format_value(theirs)}, not "
                              f"{format_value(ours)}; a resume may change only {RESUMABLE_TEXT}")
    scene["origin"] = saved.get("origin", str(path))
    return scene
