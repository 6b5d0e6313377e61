"""A run: scene -> A_full reference -> simulation -> outputs in one run directory.

Outputs in ``OUT`` (default ``out/<scene name>``), named and formatted by
:class:`~phagompi.io.rundir.RunDirectory`: the resolved scene (loadable again), the
observables (one row per output time, flushed per row), the log, the status word, the
checkpoints and, with ``output.snapshot_every``, the snapshots and their XDMF index.
An ``OUT`` that already holds a run is refused unless ``overwrite``.
Exit status: 0 done, 2 bad input or unusable checkpoint, 3 unstable, 4 stopped by a signal
after writing a checkpoint (resume with ``phagompi resume OUT``).
"""

from __future__ import annotations

import time
from pathlib import Path

from mpi4py import MPI

from phagompi import __version__
from phagompi.core.timesteppers import SCHEMES, make_integrator
from phagompi.io.rundir import RunDirectory
from phagompi.io.snapshots import SnapshotWriter
from phagompi.physics.observables import Observables
from phagompi.runs.outputs import Checkpointer, Progress, SettledStop, a_text
from phagompi.runs.reference import a_full
from phagompi.setup.build import build
from phagompi.setup.preflight import preflight
from phagompi.setup.scene import load_scene, to_toml
from phagompi.setup import symmetry
from phagompi.simulation.callbacks import add_standard_callbacks, standard_simulation
from phagompi.simulation.loop import Interrupted, Simulation, Unstable
from phagompi.simulation.schedules import Schedule, stride
from phagompi.simulation.signals import SignalFlag, stop_if_signalled

EXIT_UNSTABLE = 3
EXIT_INTERRUPTED = 4


def default_out(scene):
    """Where a run goes without ``--out``: ``out/<scene name>``."""
    return Path("out") / scene["name"]


def _rounded(values):
    return "[" + ", ".join(f"{v:.4g}" for v in values) + "]"


def describe_scene(scene):
    """The scene in a few lines: model, cell, time, each particle, the substrate."""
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
    """A new run in ``out`` (``phagompi run``); returns the exit status."""
    comm = MPI.COMM_WORLD if comm is None else comm
    scene = load_scene(source, overrides)          # validation before any heavy work
    auto = symmetry.resolve_auto(scene) if scene["grid"]["symmetry"] == "auto" else None
    preflight(scene, comm)                         # box, overlaps, time, memory: still no work
    check_schedules(scene)                         # output intervals against a fixed dt
    rundir = RunDirectory(out or default_out(scene)).prepare(comm, overwrite)
    log = rundir.logger(comm)
    log(f"phagompi {__version__}, {comm.Get_size()} rank(s)")
    log(describe_scene(scene))
    if auto is not None:
        log(f"grid.symmetry auto: {scene['grid']['symmetry']} ({auto})")
    full, errors = {}, {}
    flag = SignalFlag().install()           # a signal stops the reference too, its state kept
    try:
        if scene["numerics"]["reference"] == "auto":
            try:
                for i in range(len(scene["particles"])):
                    entry = a_full(scene, i, comm, log=log, signals=flag)
                    full[i], errors[i] = entry["A_full"], entry.get("A_full_error")
                seen = comm.allreduce(flag.seen(), op=MPI.MAX)   # after the reference's last step
                if seen:
                    raise Interrupted(f"stopped by {flag.name(seen)} at its end (its A_full cached)")
            except Interrupted as exc:
                log.stop(f"the A_full reference was {exc}; what it computed is kept: the same "
                         "command goes on from it")
                rundir.set_status("interrupted", comm)
                return EXIT_INTERRUPTED
        try:
            problem = build(scene, comm=comm, log=log, poll=lambda: stop_if_signalled(flag, comm))
            stop_if_signalled(flag, comm)    # one seen after the last relaxation step is not lost
        except Interrupted as exc:
            log.stop(f"{exc} during the set-up (the static fields, before the first step): "
                     "nothing to keep; the same command starts the run again")
            rundir.set_status("interrupted", comm)
            return EXIT_INTERRUPTED
        log(problem.grid.describe())
        rundir.write_scene(to_toml(scene), comm)
        # the loop's own flag goes over this one and takes over a signal it has already seen
        return execute(problem, rundir, full, log, errors=errors)
    finally:
        flag.restore()


def integrator_for(problem):
    """The scene's time integrator (time.scheme, dt, tol) for the problem's linear part, with
    the model's error norm for the adaptive ones; for ``sbdf2`` the model hands it rho's drift
    as an implicit part (:meth:`~phagompi.physics.model.PhagocytosisModel.split_drift`), for
    ``hybrid`` from when it switches to sbdf2."""
    t = problem.scene["time"]
    integ = make_integrator(t["scheme"], problem.grid, problem.model.linear_coefficients(),
                            t["dt"], tol=t["tol"], dt_max=t["dt_max"], dt_min=t["dt_min"],
                            norm=problem.model.error_norm, krylov_rtol=t["krylov_rtol"],
                            split=problem.model.split_drift)
    problem.model.split_drift(getattr(integ, "implicit", False))
    return integ


def bare_simulation(scene, comm=None):
    """The Simulation of a resolved scene without files and without the A_full reference (A is
    nan): the scene's integrator, the finite check and the observables rows every
    time.output_every (``sim.callback("observables").rows``)."""
    problem = build(scene, comm=comm)
    t = scene["time"]
    return standard_simulation(problem, integrator_for(problem), t["t_end"], t["output_every"],
                               Observables(problem, {}))


def check_schedules(scene):
    """Refuse, before any heavy work, a fixed-dt run whose t_end or output intervals are not
    multiples of time.dt (one line naming the key)."""
    t, o = scene["time"], scene["output"]
    if SCHEMES[t["scheme"]].adaptive:
        return
    stride(t["t_end"], t["dt"], "time.t_end")
    for key, every in (("time.output_every", t["output_every"]),
                       ("time.progress_every", t["progress_every"]),
                       ("time.settle_every", t["settle_every"] if t["settle_err"] > 0 else 0),
                       ("output.snapshot_every", o["snapshot_every"]),
                       ("output.checkpoint_every", o["checkpoint_every"])):
        if every > 0:
            stride(every, t["dt"], key)


def make_simulation(problem, rundir, full, log, header=None, signals=None, errors=None,
                    history=None):
    """The Simulation of a run in ``rundir``, every output attached as a callback.

    The integrator is the scene's ``time.scheme``; the callbacks, in order: the finite check,
    the observables (``time.output_every``, with the rho-range check), progress lines
    (``time.progress_every``), snapshots (``output.snapshot_every``, from t = 0), checkpoints
    (``output.checkpoint_every``, ``output.checkpoint_wall``, at the end and on a signal) and the
    presentation of particles.  ``header``: the checkpoint a resume starts from (``history``:
    the state of its step before, for a two-step scheme); ``errors``: A_full's estimated error
    per particle (written to the checkpoints)."""
    rundir = RunDirectory(rundir)
    comm = problem.grid.comm
    scene = problem.scene
    t, o = scene["time"], scene["output"]
    check_schedules(scene)
    integ = integrator_for(problem)
    start = {}
    if header is not None:
        start = dict(t0=float(header["t"]), step0=int(header["step"]))
        if hasattr(integ, "take_attrs"):     # hybrid: its phase, before its dt and history
            integ.take_attrs(header)
        if "dt_next" in header and integ.adaptive:
            integ.dt_next = float(header["dt_next"])
        if history is not None:          # a two-step scheme's step before (sbdf2)
            integ.restore(history, float(header["history_t"]), float(header["history_h"]),
                          problem.model.nonlinear)
    sim = Simulation(problem, integ, t["t_end"], log=log, signals=signals, **start)
    obs = Observables(problem, full)
    keep_rows = int(header["observables_rows"]) if header is not None else None
    output = add_standard_callbacks(sim, t["output_every"], obs, rows_kept=keep_rows or 0)
    earlier = earlier_rows(rundir, keep_rows, comm) if keep_rows else []
    sim.callback("resolution monitor").seed(earlier)
    if t["settle_err"] > 0:
        sim.add_callback(Schedule.time(t["settle_every"], key="time.settle_every", land=False),
                         SettledStop(output, t["settle_err"], t["settle_after"], earlier),
                         name="settled stop")
    sim.add_callback(Schedule.time(t["progress_every"], key="time.progress_every", land=False),
                     Progress(output), name="progress", final=True)
    snapshots = None
    if o["snapshot_every"] > 0:
        snapshots = SnapshotWriter(rundir, problem, o["snapshot_every"])
        snapshots.resume(int(header.get("snapshots", 0)) if header is not None else 0)
        sim.add_callback(Schedule.time(o["snapshot_every"], key="output.snapshot_every"),
                         snapshots, name="snapshots", initial=True)
    ckpt = Checkpointer(rundir, o["checkpoint_keep"], full, output, snapshots, errors)
    every = o["checkpoint_every"]
    sim.add_callback(Schedule.time(every, key="output.checkpoint_every") if every > 0 else None,
                     ckpt, name="output.checkpoint_every", final=True, on_signal=True)
    if o["checkpoint_wall"] > 0:
        sim.add_callback(Schedule.wall(o["checkpoint_wall"], key="output.checkpoint_wall"), ckpt,
                         name="wall-clock interval")
    output.writers.append(rundir.observables_writer(obs.columns + ["step"], comm,
                                                    keep_rows=keep_rows))
    return sim


def earlier_rows(rundir, keep_rows, comm):
    """The first ``keep_rows`` rows of a resumed run's observables.csv (t, A and the tails;
    read by rank 0, given to every rank): the rows before the checkpoint, which the settled
    stop's extrapolation and the monitor's worst tail count with this run's own."""
    rows = None
    if comm.Get_rank() == 0:
        try:
            cols = RunDirectory(rundir).observables()
        except (OSError, ValueError):
            cols = {}
        keys = [k for k in cols if k in ("t", "A") or k.startswith("tail_")]
        n = min([keep_rows] + [len(cols[k]) for k in keys]) if keys else 0
        rows = [{k: float(cols[k][i]) for k in keys} for i in range(n)]
    return comm.bcast(rows, root=0)


def execute(problem, rundir, full, log, header=None, errors=None, history=None):
    """Run a built problem into ``rundir`` to time.t_end (from ``header``'s checkpoint on a
    resume), keeping run.status; returns the exit status."""
    rundir = RunDirectory(rundir)
    t = problem.scene["time"]
    t0 = float(header["t"]) if header is not None else 0.0
    if t0 >= t["t_end"] - 1e-9 * max(1.0, t["t_end"]):
        log(f"nothing to do: the run is at t = {t0:g} s, time.t_end = {t['t_end']:g} s")
        return 0
    comm = problem.grid.comm
    flag = SignalFlag().install()
    try:
        sim = make_simulation(problem, rundir, full, log, header, signals=flag, errors=errors,
                              history=history)
        wall0 = time.perf_counter()
        rundir.set_status("running", comm)
        sim.run()
    except Unstable as exc:
        log.stop(f"stopped: {exc}")
        rundir.write_resolution(dict(sim.callback("resolution monitor").record(),
                                     stopped_t=sim.t), comm)
        rundir.set_status("unstable", comm)
        return EXIT_UNSTABLE
    except Interrupted as exc:
        log.stop(f"{exc}; resume with: phagompi resume {rundir}")
        rundir.set_status("interrupted", comm)
        return EXIT_INTERRUPTED
    finally:
        flag.restore()
    rundir.set_status("done", comm)
    wall = time.perf_counter() - wall0
    rows = sim.callback("observables").rows
    last = rows[-1] if rows else {"t": sim.t, "A": float("nan"), "P": float("nan"),
                                  "volume": float("nan"), "overlap": float("nan")}
    log(f"done: t = {last['t']:g} s, {a_text(last)}, P = {last['P']:.4f}, volume "
        f"{last['volume']:.1f} ({100 * (last['volume'] / problem.model.V0 - 1):+.2f} % of V0), "
        f"{sim.step} steps, {sim.rhs_evaluations} RHS evaluations{_krylov(sim.integrator)}, "
        f"{wall:.1f} s wall; observables in {rundir.observables_path}")
    log(sim.callback("resolution monitor").summary(sim))
    rundir.write_resolution(sim.callback("resolution monitor").record(), comm)
    if t["settle_err"] > 0:
        log(sim.callback("settled stop").summary())
    return 0


def _krylov(integ):
    """``, 1234 Krylov products (0 failed solves)`` for a scheme with a solve (and hybrid's
    phases), else nothing."""
    if not hasattr(integ, "products"):
        return ""
    phases = f" ({integ.describe()})" if hasattr(integ, "describe") else ""
    return f", {integ.products} Krylov products ({integ.failed_solves} failed solves){phases}"
