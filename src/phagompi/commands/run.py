"""``phagompi run``: scene -> reference -> simulation -> outputs in one directory.

Outputs in ``OUT`` (default ``out/<scene name>``): ``scene.toml`` (the resolved scene, loadable
again), ``observables.csv`` (one row per output time, flushed per row), ``run.log``,
``checkpoints/`` and, with ``output.snapshot_every``, ``snapshots/`` and ``fields.xdmf``.
An ``OUT`` that already holds a run is refused unless ``--overwrite`` is given.
Exit status: 0 done, 2 bad input or unusable checkpoint, 3 unstable, 4 stopped by a signal
after writing a checkpoint (resume with ``phagompi resume OUT``).
"""

from __future__ import annotations

import copy
import json
import os
import signal
import time
from pathlib import Path

from mpi4py import MPI

from phagompi import __version__
from phagompi.core.errors import InputError
from phagompi.setup.build import build, make_grid
from phagompi.setup.preflight import preflight
from phagompi.io.checkpoint import (CheckpointError, collective_header, list_checkpoints, load_arrays,
                         newest_valid, write_checkpoint)
from phagompi.physics.observables import Observables
from phagompi.simulation.reference import a_full
from phagompi.setup.scene import (apply_override, first_difference, format_value, load_scene,
                                  resolve, to_toml)
from phagompi.simulation.signals import SignalFlag
from phagompi.simulation.loop import CSVWriter, Interrupted, Simulation, Unstable
from phagompi.io.snapshots import SnapshotWriter
from phagompi.core.timesteppers import make_integrator

EXIT_UNSTABLE = 3
EXIT_INTERRUPTED = 4


class Logger:
    """Rank 0 prints and appends to run.log."""

    def __init__(self, comm, path=None):
        self.comm = comm
        self._f = open(path, "a") if (path is not None and comm.Get_rank() == 0) else None

    def __call__(self, *parts):
        if self.comm.Get_rank() == 0:
            text = " ".join(str(p) for p in parts)
            print(text, flush=True)
            if self._f is not None:
                self._f.write(text + "\n")
                self._f.flush()


def prepare_output(out, comm, overwrite):
    out = Path(out)
    ok, error = True, None
    if comm.Get_rank() == 0:
        held = [n for n in ("observables.csv", "scene.toml") if (out / n).exists()]
        ok = overwrite or not held
        try:
            if ok:
                out.mkdir(parents=True, exist_ok=True)
                if overwrite:
                    for n in ("observables.csv", "run.log"):
                        (out / n).unlink(missing_ok=True)
        except OSError as exc:
            error = f"--out {out}: cannot be written ({exc.strerror or exc})"
    ok, error = comm.bcast((ok, error), root=0)
    if error is not None:
        raise InputError(error)
    if not ok:
        raise InputError(f"--out {out}: holds an earlier run (observables.csv); choose another "
                         "directory or pass --overwrite")
    return out


def _rounded(values):
    return "[" + ", ".join(f"{v:.4g}" for v in values) + "]"


def describe_scene(scene):
    m, c = scene["model"], scene["cell"]
    lines = [f"scene {scene['name']} ({scene['origin']}): {scene['description']}",
             f"  model: alpha {m['alpha']:g}, beta {m['beta']:g}, kappa {m['kappa']:g}, lambda "
             f"{m['lambda']:g}, tau {m['tau']:g}, mu {m['mu']:g}, D_rho {m['D_rho']:g}, D_p {m['D_p']:g}"
             f"{', surface-tension correction' if m['surface_tension_correction'] else ''}",
             f"  cell: radius {c['radius']:g} um; time: t_end {scene['time']['t_end']:g} s, "
             f"dt {scene['time']['dt']:g} s, scheme {scene['time']['scheme']}"]
    for i, p in enumerate(scene["particles"]):
        geo = (f"semi-axes {_rounded(p['semi_axes'])}" if p["shape"] == "spheroid" else
               f"radius {p['radius']:g}" + (f", length {p['length']:g}"
                                            if p["shape"] == "spherocylinder" else ""))
        where = (f"centre {_rounded(p['center'])}" if p["center"] is not None else
                 f"touching at theta {p['theta']:g} deg, {p['contact']} first")
        lines.append(f"  particle {i}: {p['shape']} {geo}, {where}, kappa {p['kappa']:g}, "
                     f"beta {p['beta']:g}" + (f", presented at t = {p['appear_time']:g} s"
                                                if p["appear_time"] > 0 else ""))
    if scene["substrate"]["enabled"]:
        s = scene["substrate"]
        lines.append(f"  substrate: surface at z = {s['height']:g} um, kappa {s['kappa']:g}, "
                     f"beta {s['beta']:g}")
    return "\n".join(lines)


def run_scene(source, overrides=(), out=None, overwrite=False, comm=None):
    """``phagompi run``: a new run in ``out``; returns the exit status."""
    comm = MPI.COMM_WORLD if comm is None else comm
    scene = load_scene(source, overrides)          # validation before any heavy work
    preflight(scene, comm)                         # box, overlaps, time, memory: still no work
    out = prepare_output(out or Path("out") / scene["name"], comm, overwrite)
    if comm.Get_rank() == 0:
        for old in list_checkpoints(out / "checkpoints"):
            old.unlink()                            # only with --overwrite: a new run
    log = Logger(comm, out / "run.log")
    log(f"phagompi {__version__}, {comm.Get_size()} rank(s)")
    log(describe_scene(scene))
    full = {}
    if scene["numerics"]["reference"] == "auto":
        for i in range(len(scene["particles"])):
            full[i] = a_full(scene, i, comm, log=log)["A_full"]
    problem = build(scene, comm=comm)
    log(problem.grid.describe())
    if comm.Get_rank() == 0:
        (out / "scene.toml").write_text(to_toml(scene))
    return _execute(problem, out, full, log)


def resume_run(directory, overrides=(), checkpoint=None, comm=None):
    """``phagompi resume``: continue the run in ``directory`` from a checkpoint."""
    comm = MPI.COMM_WORLD if comm is None else comm
    out = Path(directory)
    if not (out / "observables.csv").exists():
        raise CheckpointError(f"{out}: not a phagompi run directory (no observables.csv)")
    if not (out / "scene.toml").exists():
        raise CheckpointError(f"{out}: not a complete phagompi run directory (no scene.toml)")
    own = load_scene(str(out / "scene.toml"))
    log = Logger(comm, out / "run.log")
    if checkpoint is None:
        path, header = newest_valid(out / "checkpoints", comm, log)
    else:
        path = Path(checkpoint)
        header = collective_header(path, comm)
    saved = json.loads(header["scene"])
    scene = _resumed_scene(path, saved, overrides, own, out / "scene.toml")
    preflight(scene, comm)
    grid = make_grid(scene, comm)
    names, bodies = json.loads(header["fields"]), json.loads(header["bodies"])
    state, static = load_arrays(path, grid, names, bodies)
    problem = build(scene, grid=grid, V0=float(header["V0"]), static=static)
    if problem.model.names != names:
        raise CheckpointError(f"{path}: holds fields {names}, this scene evolves {problem.model.names}")
    problem.state = state
    log(f"phagompi {__version__}, {comm.Get_size()} rank(s): resuming {out} from {path} "
        f"(t = {float(header['t']):g} s, step {int(header['step'])}, written on "
        f"{int(header['ranks'])} rank(s))")
    full = {int(k): v for k, v in json.loads(header["a_full"]).items()}
    if comm.Get_rank() == 0:
        (out / "scene.toml").write_text(to_toml(scene))
    return _execute(problem, out, full, log, header=header)


RESUMABLE_TEXT = "a resume may change only time.t_end, time.progress_every and output.*"


def _resumed_scene(path, saved, overrides, own=None, own_path="scene.toml"):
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
                              f"{format_value(ours)}; {RESUMABLE_TEXT}")
    scene["origin"] = saved.get("origin", str(path))
    return scene


def _status(out, comm, word):
    """OUT/run.status: running, done, interrupted (resume it) or unstable; for job scripts."""
    if comm.Get_rank() == 0:
        (out / "run.status").write_text(word + "\n")


def _execute(problem, out, full, log, header=None):
    comm = problem.grid.comm
    scene = problem.scene
    t, o = scene["time"], scene["output"]
    integ = make_integrator(t["scheme"], problem.grid, problem.model.linear_coefficients(), t["dt"],
                            tol=t["tol"], dt_max=t["dt_max"], dt_min=t["dt_min"])
    if header is not None and "dt_next" in header and getattr(integ, "adaptive", False):
        integ.dt_next = float(header["dt_next"])
    obs = Observables(problem, full)
    keep_rows = int(header["observables_rows"]) if header is not None else None
    writer = CSVWriter(out / "observables.csv", obs.columns + ["step"], comm, keep_rows=keep_rows)
    sim = Simulation(problem, integ, t["t_end"], t["output_every"], obs, [writer],
                     progress_every=t["progress_every"], log=log)
    snap_index = 0
    if header is not None:
        sim.step, sim.t = int(header["step"]), float(header["t"])
        sim.rows_written = keep_rows
        snap_index = int(header.get("snapshots", 0))
    if o["snapshot_every"] > 0:
        sim.snapshots = SnapshotWriter(out, problem, o["snapshot_every"], start_index=0)
        sim.snapshots.resume(snap_index)
        sim.snapshot_stride = max(1, int(round(o["snapshot_every"] / t["dt"])))
    kill_at = int(os.environ.get("PHAGOMPI_TEST_SIGKILL_IN_CHECKPOINT", "0"))
    written = [0]

    def checkpointer(s):
        written[0] += 1
        hook = None
        if kill_at and written[0] == kill_at:
            hook = lambda: os.kill(os.getpid(), signal.SIGKILL)  # noqa: E731 (test only)
        extra = {"a_full": json.dumps({str(k): v for k, v in full.items()}),
                 "snapshots": sim.snapshots.index if sim.snapshots is not None else 0}
        if getattr(s.integrator, "adaptive", False):
            extra["dt_next"] = s.integrator.dt_next      # the step-size controller's state
        return write_checkpoint(out / "checkpoints", s, keep=o["checkpoint_keep"],
                                kill_hook=hook, extra_attrs=extra)

    sim.checkpointer = checkpointer
    sim.checkpoint_stride = (max(1, int(round(o["checkpoint_every"] / t["dt"])))
                             if o["checkpoint_every"] > 0 else None)
    sim.checkpoint_wall = 60.0 * o["checkpoint_wall"] if o["checkpoint_wall"] > 0 else None
    sim.checkpoint_every = o["checkpoint_every"] if o["checkpoint_every"] > 0 else None
    if sim.t >= t["t_end"] - 1e-9 * max(1.0, t["t_end"]):
        log(f"nothing to do: the run is at t = {sim.t:g} s, time.t_end = {t['t_end']:g} s")
        writer.close()
        return 0
    flag = SignalFlag().install()
    sim.signals = flag
    wall0 = time.perf_counter()
    _status(out, comm, "running")
    try:
        rows = sim.run()
    except Unstable as exc:
        log(f"phagompi: stopped: {exc}")
        _status(out, comm, "unstable")
        return EXIT_UNSTABLE
    except Interrupted as exc:
        log(f"phagompi: {exc}")
        _status(out, comm, "interrupted")
        return EXIT_INTERRUPTED
    finally:
        flag.restore()
    _status(out, comm, "done")
    wall = time.perf_counter() - wall0
    last = rows[-1] if rows else {"t": sim.t, "A": float("nan"), "P": float("nan"),
                                  "volume": float("nan")}
    log(f"done: t = {last['t']:g} s, A = {last['A']:.4f}, P = {last['P']:.4f}, volume "
        f"{last['volume']:.1f} ({100 * (last['volume'] / problem.model.V0 - 1):+.2f} % of V0), "
        f"{sim.step} steps, {sim.rhs_evaluations} RHS evaluations, {wall:.1f} s wall; "
        f"observables in {out / 'observables.csv'}")
    return 0
