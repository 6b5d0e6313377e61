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
import math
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
from phagompi.simulation.callbacks import CSVWriter, add_standard_callbacks
from phagompi.simulation.loop import Interrupted, Simulation, Unstable
from phagompi.simulation.schedules import Schedule, stride
from phagompi.io.snapshots import SnapshotWriter
from phagompi.core.timesteppers import SCHEMES, make_integrator

EXIT_UNSTABLE = 3
EXIT_INTERRUPTED = 4

#: Test hook, never set in production: ``callable(n) -> callable or None``, asked before the
#: n-th checkpoint write of this process for a ``kill_hook`` that
#: :func:`~phagompi.io.checkpoint.write_checkpoint` calls after each state dataset (the
#: SIGKILL-during-a-write test of ``tests/test_checkpoint.py`` sets it in its subprocess).
_checkpoint_fault = None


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


def default_out(scene):
    """Where a run goes without ``--out``: ``out/<scene name>``."""
    return Path("out") / scene["name"]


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
    out = prepare_output(out or default_out(scene), comm, overwrite)
    if comm.Get_rank() == 0:
        for old in list_checkpoints(out / "checkpoints"):
            old.unlink()                            # only with --overwrite: a new run
    log = Logger(comm, out / "run.log")
    log(f"phagompi {__version__}, {comm.Get_size()} rank(s)")
    log(describe_scene(scene))
    full, errors = {}, {}
    if scene["numerics"]["reference"] == "auto":
        for i in range(len(scene["particles"])):
            entry = a_full(scene, i, comm, log=log)
            full[i], errors[i] = entry["A_full"], entry.get("A_full_error")
    problem = build(scene, comm=comm, log=log)
    log(problem.grid.describe())
    if comm.Get_rank() == 0:
        (out / "scene.toml").write_text(to_toml(scene))
    return _execute(problem, out, full, log, errors=errors)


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
    problem = build(scene, grid=grid, V0=float(header["V0"]), static=static, log=log)
    if problem.model.names != names:
        raise CheckpointError(f"{path}: holds fields {names}, this scene evolves {problem.model.names}")
    problem.state = state
    log(f"phagompi {__version__}, {comm.Get_size()} rank(s): resuming {out} from {path} "
        f"(t = {float(header['t']):g} s, step {int(header['step'])}, written on "
        f"{int(header['ranks'])} rank(s))")
    full = {int(k): v for k, v in json.loads(header["a_full"]).items()}
    errors = {int(k): v for k, v in json.loads(header.get("a_full_error", "{}")).items()}
    if comm.Get_rank() == 0:
        (out / "scene.toml").write_text(to_toml(scene))
    return _execute(problem, out, full, log, header=header, errors=errors)


RESUMABLE_TEXT = "a resume may change only time.t_end, time.progress_every, numerics.threads and output.*"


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


def check_schedules(scene):
    """Refuse, before any heavy work, a fixed-dt run whose t_end or output intervals are not
    multiples of time.dt (one line naming the key)."""
    t, o = scene["time"], scene["output"]
    if SCHEMES[t["scheme"]].adaptive:
        return
    stride(t["t_end"], t["dt"], "time.t_end")
    for key, every in (("time.output_every", t["output_every"]),
                       ("time.progress_every", t["progress_every"]),
                       ("output.snapshot_every", o["snapshot_every"]),
                       ("output.checkpoint_every", o["checkpoint_every"])):
        if every > 0:
            stride(every, t["dt"], key)


def a_text(row):
    """``A = 0.1234`` where A is defined, else the overlap (no reference: A_full unknown)."""
    if math.isfinite(row["A"]):
        return f"A = {row['A']:.4f}"
    return f"overlap = {row['overlap']:.4g} um^3 (A: no reference)"


class Progress:
    """Action: one progress line from the current observables row: t, A (or the overlap), P,
    V, the step rate and the ETA (fixed dt) or dt and the rejections (adaptive)."""

    def __init__(self, output):
        self.output = output

    def __call__(self, sim):
        row = self.output.latest(sim)
        el = time.perf_counter() - sim.wall_start
        rate = (sim.step - sim.step_start) / el if el > 0 else float("nan")
        head = f"t = {sim.t:8.3f} s  {a_text(row)}  P = {row['P']:.4f}  V = {row['volume']:.1f}  "
        if sim.adaptive:
            sim.log(head + f"dt = {sim.integrator.dt_next:.3g}  {rate:6.1f} steps/s  "
                           f"{sim.rejections} rejected")
        else:
            eta = (sim.steps_total - sim.step) / rate if rate > 0 else float("nan")
            sim.log(head + f"{rate:6.1f} steps/s  ETA {eta:6.0f} s")


class Checkpointer:
    """Action: a checkpoint of the run in ``out`` (see :mod:`phagompi.io.checkpoint`), with
    what a resume needs besides the fields: A_full (and its estimated error), the rows of
    observables.csv to keep, the snapshot count and the step-size controller's next dt."""

    def __init__(self, out, keep, full, output, snapshots, errors=None):
        self.out, self.keep, self.full, self.errors = out, keep, full, errors or {}
        self.output, self.snapshots = output, snapshots
        self.written = 0

    def __call__(self, sim):
        self.written += 1
        hook = _checkpoint_fault(self.written) if _checkpoint_fault is not None else None
        extra = {"a_full": json.dumps({str(k): v for k, v in self.full.items()}),
                 "a_full_error": json.dumps({str(k): v for k, v in self.errors.items()}),
                 "snapshots": self.snapshots.index if self.snapshots is not None else 0}
        if sim.adaptive:
            extra["dt_next"] = sim.integrator.dt_next      # the step-size controller's state
        path = write_checkpoint(self.out / "checkpoints", sim, keep=self.keep, kill_hook=hook,
                                extra_attrs=extra, observables_rows=self.output.rows_kept)
        if sim.final and not sim.trigger.startswith("signal"):
            sim.log(f"checkpoint {path} (end of run, t = {sim.t:g} s)")
        else:
            sim.log(f"checkpoint {path} ({sim.trigger}, t = {sim.t:g} s, step {sim.step})")
        return path


def integrator_for(problem):
    """The scene's time integrator (time.scheme, dt, tol) for the problem's linear part."""
    t = problem.scene["time"]
    return make_integrator(t["scheme"], problem.grid, problem.model.linear_coefficients(), t["dt"],
                           tol=t["tol"], dt_max=t["dt_max"], dt_min=t["dt_min"])


def make_simulation(problem, out, full, log, header=None, signals=None, errors=None):
    """The Simulation of a run in ``out``, every output attached as a callback.

    The integrator is the scene's ``time.scheme``; the callbacks, in order: the finite check,
    observables.csv (``time.output_every``, with the rho-range check), progress lines
    (``time.progress_every``), snapshots (``output.snapshot_every``, from t = 0), checkpoints
    (``output.checkpoint_every``, ``output.checkpoint_wall``, at the end and on a signal) and the
    presentation of particles.  ``header``: the checkpoint a resume starts from."""
    comm = problem.grid.comm
    scene = problem.scene
    t, o = scene["time"], scene["output"]
    check_schedules(scene)
    integ = integrator_for(problem)
    start = {}
    if header is not None:
        start = dict(t0=float(header["t"]), step0=int(header["step"]))
        if "dt_next" in header and integ.adaptive:
            integ.dt_next = float(header["dt_next"])
    sim = Simulation(problem, integ, t["t_end"], log=log, signals=signals, **start)
    obs = Observables(problem, full)
    keep_rows = int(header["observables_rows"]) if header is not None else None
    output = add_standard_callbacks(sim, t["output_every"], obs, rows_kept=keep_rows or 0)
    sim.add_callback(Schedule.time(t["progress_every"], key="time.progress_every", land=False),
                     Progress(output), name="progress", final=True)
    snapshots = None
    if o["snapshot_every"] > 0:
        snapshots = SnapshotWriter(out, problem, o["snapshot_every"])
        snapshots.resume(int(header.get("snapshots", 0)) if header is not None else 0)
        sim.add_callback(Schedule.time(o["snapshot_every"], key="output.snapshot_every"),
                         snapshots, name="snapshots", initial=True)
    ckpt = Checkpointer(out, o["checkpoint_keep"], full, output, snapshots, errors)
    every = o["checkpoint_every"]
    sim.add_callback(Schedule.time(every, key="output.checkpoint_every") if every > 0 else None,
                     ckpt, name="output.checkpoint_every", final=True, on_signal=True)
    if o["checkpoint_wall"] > 0:
        sim.add_callback(Schedule.wall(o["checkpoint_wall"], key="output.checkpoint_wall"), ckpt,
                         name="wall-clock interval")
    output.writers.append(CSVWriter(out / "observables.csv", obs.columns + ["step"], comm,
                                    keep_rows=keep_rows))
    return sim


def _execute(problem, out, full, log, header=None, errors=None):
    t = problem.scene["time"]
    t0 = float(header["t"]) if header is not None else 0.0
    if t0 >= t["t_end"] - 1e-9 * max(1.0, t["t_end"]):
        log(f"nothing to do: the run is at t = {t0:g} s, time.t_end = {t['t_end']:g} s")
        return 0
    comm = problem.grid.comm
    flag = SignalFlag().install()
    try:
        sim = make_simulation(problem, out, full, log, header, signals=flag, errors=errors)
        wall0 = time.perf_counter()
        _status(out, comm, "running")
        sim.run()
    except Unstable as exc:
        log(f"phagompi: stopped: {exc}")
        _status(out, comm, "unstable")
        return EXIT_UNSTABLE
    except Interrupted as exc:
        log(f"phagompi: {exc}; resume with: phagompi resume {out}")
        _status(out, comm, "interrupted")
        return EXIT_INTERRUPTED
    finally:
        flag.restore()
    _status(out, comm, "done")
    wall = time.perf_counter() - wall0
    rows = sim.callback("observables").rows
    last = rows[-1] if rows else {"t": sim.t, "A": float("nan"), "P": float("nan"),
                                  "volume": float("nan"), "overlap": float("nan")}
    log(f"done: t = {last['t']:g} s, {a_text(last)}, P = {last['P']:.4f}, volume "
        f"{last['volume']:.1f} ({100 * (last['volume'] / problem.model.V0 - 1):+.2f} % of V0), "
        f"{sim.step} steps, {sim.rhs_evaluations} RHS evaluations, {wall:.1f} s wall; "
        f"observables in {out / 'observables.csv'}")
    return 0
