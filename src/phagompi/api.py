"""The Python API, re-exported by ``import phagompi`` (docs/api.md): load a scene, build or run
it, resume a run, read a run directory back.

The command line calls the same functions (``phagompi run`` is :func:`run`, ``phagompi resume``
is :func:`resume`), so a run started here writes what the CLI writes: ``scene.toml``,
``observables.csv``, ``run.log``, ``run.status``, ``checkpoints/`` and the snapshots.  Under
``mpirun -n N python script.py`` every rank calls :func:`run` (it is collective); the readers
are serial (call them on one rank).

Overrides are given as the CLI's ``"key=value"`` strings, as a dict ``{"grid.n": 32}``, or as
keywords with ``__`` for the dots (``grid__n=32``, ``particles__0__radius=3``); Python values
are written as TOML values, so floats keep every bit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from phagompi.io.rundir import Fields, RunDirectory, observables_arrays, read_fields

__all__ = ["load_scene", "build_simulation", "run", "resume", "read_observables", "read_fields",
           "RunResult", "Fields"]


def overrides_of(overrides=(), sets=None):
    """The override strings of ``overrides`` (strings, or a dict) and keywords ``sets``."""
    from phagompi.setup.scene import SceneError, toml_value

    if isinstance(overrides, str):
        overrides = [overrides]
    pairs = list(overrides.items()) if isinstance(overrides, dict) else []
    items = [] if isinstance(overrides, dict) else [str(o) for o in overrides]
    pairs += [(k.replace("__", "."), v) for k, v in (sets or {}).items()]
    for key, value in pairs:
        if value is None:
            raise SceneError(f"{key}: None is not a value (leave the key out for its default)")
        items.append(f"{key}={toml_value(value)}")
    return items


def load_scene(source=None, overrides=(), **sets):
    """A validated, fully resolved scene (a dict) from a built-in name (None: "demo"), a TOML
    file, or a scene dict (checked again), with overrides applied.

    >>> scene = phagompi.load_scene("demo", grid__n=24, time__t_end=1.0)

    A bad key raises :class:`phagompi.setup.scene.SceneError` (a ValueError) naming it."""
    from phagompi.setup.scene import load_scene as _load

    return _load(source, overrides_of(overrides, sets))


def build_simulation(scene, comm=None):
    """The :class:`~phagompi.simulation.loop.Simulation` of a scene (a source or a dict as for
    :func:`load_scene`) without files and without the A_full reference run: its ``problem``
    holds the grid, the model and the spectral state; ``run()`` advances it to time.t_end,
    checking that the fields stay finite and keeping one observables row every
    time.output_every in ``sim.callback("observables").rows`` (A is nan: no reference).
    More actions attach with ``sim.add_callback(Schedule..., action)``."""
    from phagompi.runs.run import bare_simulation

    return bare_simulation(load_scene(scene), comm=comm)


@dataclass
class RunResult:
    """What a run or resume ended with.

    ``status``: the CLI's exit status (0 done, 3 unstable, 4 stopped by a signal after a
    checkpoint); ``state``: the word in ``OUT/run.status`` afterwards (done, unstable,
    interrupted; None when absent); ``out``: the run directory; ``last``: the last row of
    ``observables.csv`` as {column: value} ({} when none)."""

    status: int
    state: str | None
    out: Path
    last: dict = field(default_factory=dict)

    @property
    def ok(self):
        return self.status == 0

    def observables(self):
        """:func:`read_observables` of the run directory."""
        return read_observables(self.out)

    def fields(self, t=None, kind=None):
        """:func:`read_fields` of the run directory."""
        return read_fields(self.out, t, kind)


def run(scene=None, out=None, *, overrides=(), overwrite=False, comm=None, **sets):
    """Run a scene (a source or a dict as for :func:`load_scene`, with overrides) into ``out``
    (default ``out/<scene name>``), exactly as ``phagompi run``; collective over ``comm``
    (default COMM_WORLD).  An ``out`` holding a run is refused unless ``overwrite``."""
    from phagompi.runs.run import default_out, run_scene

    scene = load_scene(scene, overrides, **sets)
    out = Path(out) if out is not None else default_out(scene)
    status = run_scene(scene, (), out, overwrite=overwrite, comm=comm)
    return _result(status, out, comm)


def resume(directory, *, overrides=(), checkpoint=None, comm=None, **sets):
    """Continue the run in ``directory`` from its newest valid checkpoint (or ``checkpoint``),
    exactly as ``phagompi resume``; only the keys of ``phagompi.setup.scene.RESUMABLE``
    (``RESUMABLE_TEXT``: time.t_end, time.progress_every, the settled stop's time.settle_*,
    numerics.threads and output.*) may be overridden, and grid.n with grid.dx for another grid
    of the same box (the state resampled spectrally onto it)."""
    from phagompi.runs.resume import resume_run

    status = resume_run(directory, overrides_of(overrides, sets), checkpoint=checkpoint, comm=comm)
    return _result(status, Path(directory), comm)


def _result(status, out, comm):
    from mpi4py import MPI

    comm = MPI.COMM_WORLD if comm is None else comm
    summary = None
    if comm.Get_rank() == 0:                # a rank alone must not raise before the bcast
        rundir = RunDirectory(out)
        summary = (rundir.status(), rundir.last_observables())
    word, last = comm.bcast(summary, root=0)
    return RunResult(int(status), word, out, last)


def read_observables(directory, frame=None):
    """``observables.csv`` of a run directory: a pandas DataFrame when pandas is importable
    (``frame=None``) or asked for (``frame=True``), else ``{column: numpy array}``; ``step``
    is int64, the other columns float64, each value exactly as written."""
    columns = observables_arrays(directory)
    if frame is False:
        return columns
    try:
        import pandas
    except ImportError:
        if frame:
            raise
        return columns
    return pandas.DataFrame(columns)
