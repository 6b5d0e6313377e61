"""``phagompi run``: scene -> reference -> simulation -> outputs in one directory.

Outputs in ``OUT`` (default ``out/<scene name>``): ``scene.toml`` (the resolved scene, loadable
again), ``observables.csv`` (one row per output time, flushed per row) and ``run.log``.
An ``OUT`` that already holds a run is refused unless ``--overwrite`` is given.
"""

from __future__ import annotations

import time
from pathlib import Path

from mpi4py import MPI

from . import __version__
from .build import build
from .observables import Observables
from .reference import a_full
from .scene import load_scene, to_toml
from .simulation import CSVWriter, Simulation, Unstable
from .timestepping import make_integrator

EXIT_UNSTABLE = 3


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
    ok = True
    if comm.Get_rank() == 0:
        held = [n for n in ("observables.csv", "scene.toml") if (out / n).exists()]
        ok = overwrite or not held
        if ok:
            out.mkdir(parents=True, exist_ok=True)
            if overwrite:
                for n in ("observables.csv", "run.log"):
                    (out / n).unlink(missing_ok=True)
    if not comm.bcast(ok, root=0):
        raise ValueError(f"--out {out}: holds an earlier run (observables.csv); choose another "
                         "directory or pass --overwrite")
    return out


def describe_scene(scene):
    m, c = scene["model"], scene["cell"]
    lines = [f"scene {scene['name']} ({scene['origin']}): {scene['description']}",
             f"  model: alpha {m['alpha']:g}, beta {m['beta']:g}, kappa {m['kappa']:g}, lambda "
             f"{m['lambda']:g}, tau {m['tau']:g}, mu {m['mu']:g}, D_rho {m['D_rho']:g}, D_p {m['D_p']:g}"
             f"{', surface-tension correction' if m['surface_tension_correction'] else ''}",
             f"  cell: radius {c['radius']:g} um; time: t_end {scene['time']['t_end']:g} s, "
             f"dt {scene['time']['dt']:g} s, scheme {scene['time']['scheme']}"]
    for i, p in enumerate(scene["particles"]):
        geo = {"sphere": f"radius {p['radius']:g}",
               "spheroid": f"semi-axes {p['semi_axes']}",
               "spherocylinder": f"radius {p['radius']:g}, length {p['length']}"}[p["shape"]]
        where = (f"centre {p['center']}" if p["center"] is not None else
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
    comm = MPI.COMM_WORLD if comm is None else comm
    scene = load_scene(source, overrides)          # validation before any heavy work
    out = prepare_output(out or Path("out") / scene["name"], comm, overwrite)
    log = Logger(comm, out / "run.log")
    log(f"phagompi {__version__}, {comm.Get_size()} rank(s)")
    log(describe_scene(scene))
    wall0 = time.perf_counter()
    full = {}
    if scene["numerics"]["reference"] == "auto":
        for i in range(len(scene["particles"])):
            full[i] = a_full(scene, i, comm, log=log)["A_full"]
    problem = build(scene, comm=comm)
    log(problem.grid.describe())
    if comm.Get_rank() == 0:
        (out / "scene.toml").write_text(to_toml(scene))
    t = scene["time"]
    integ = make_integrator(t["scheme"], problem.grid, problem.model.linear_coefficients(), t["dt"])
    obs = Observables(problem, full)
    writer = CSVWriter(out / "observables.csv", obs.columns + ["step"], comm)
    sim = Simulation(problem, integ, t["t_end"], t["output_every"], obs, [writer],
                     progress_every=t["progress_every"], log=log)
    try:
        rows = sim.run()
    except Unstable as exc:
        log(f"phagompi: stopped: {exc}")
        return EXIT_UNSTABLE
    wall = time.perf_counter() - wall0
    last = rows[-1]
    log(f"done: t = {last['t']:g} s, A = {last['A']:.4f}, P = {last['P']:.4f}, volume "
        f"{last['volume']:.1f} ({100 * (last['volume'] / problem.model.V0 - 1):+.2f} % of V0), "
        f"{sim.step} steps, {sim.rhs_evaluations} RHS evaluations, {wall:.1f} s wall; "
        f"observables in {out / 'observables.csv'}")
    return 0
