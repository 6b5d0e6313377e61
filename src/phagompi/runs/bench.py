"""Timing helpers behind ``phagompi bench``; timings are medians over repeats, in one process.

``time_steps`` reports a step against its FFT floor: the time of exactly the transforms one
step does (counted by instrumenting the grid for one step), run bare on the same grid in the
same process -- FFTW or cuFFT on scratch arrays, no copies, no element-wise work -- so the
ratio is what the rest of the step costs on top of the transforms it cannot avoid.  The
``adaptive`` scheme is timed as a run steps it: its controller picks every dt (from 1e-3 s, to
the scene's ``time.tol``), so each step pays for its new factors; ``rhs_ms`` is the wall time
per right-hand side (rejected trials included), the unit in which schemes compare.
"""

from __future__ import annotations

import gc
import statistics
import time

import numpy

from phagompi.core import comm as _comm
from phagompi.core.grid import Grid
from phagompi.simulation.signals import stop_if_signalled

#: parts a step timing is split into, the FFT floor timed after each (time_steps)
CHUNKS = 4


def peak_rss_mb():
    """Peak resident memory of this process since the last :func:`reset_peak_rss`, MB."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:  # pragma: no cover - not Linux
        pass
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def reset_peak_rss():
    """Start a new peak-RSS window where Linux allows it (else the process-wide peak stays)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:  # pragma: no cover
        return False


def count_transforms(grid, call):
    """(backward, forward) transforms ``call()`` performs on ``grid``."""
    counts = [0, 0]
    orig_b, orig_f = grid.backward, grid.forward

    def backward(*a, **kw):
        counts[0] += 1
        return orig_b(*a, **kw)

    def forward(*a, **kw):
        counts[1] += 1
        return orig_f(*a, **kw)

    grid.backward, grid.forward = backward, forward
    try:
        result = call()
    finally:
        del grid.backward, grid.forward
    return counts[0], counts[1], result


class FloorTimer:
    """The bare transforms of a step (``n_backward`` backward and ``n_forward`` forward, each on
    its own scratch arrays of ``grid``), timed one repetition per call of :meth:`once`."""

    def __init__(self, grid, n_backward, n_forward, sync=None):
        self.grid, self.sync = grid, sync or (lambda: None)
        rng = numpy.random.default_rng(grid.rank)
        self.phys = grid.backend.from_host(
            rng.standard_normal(grid.physical.shape).astype(grid.real_dtype))
        self.spec = grid.forward(self.phys)
        self.spec_in = [grid.empty_spectral() for _ in range(n_backward)]
        self.phys_out = [grid.empty() for _ in range(n_backward)]
        self.phys_in = [grid.empty() for _ in range(n_forward)]
        self.spec_out = [grid.empty_spectral() for _ in range(n_forward)]

    def once(self):
        """Seconds (max over ranks) of one repetition, the inputs refilled first (untimed)."""
        grid = self.grid
        for a in self.spec_in:
            a[...] = self.spec
        for a in self.phys_in:
            a[...] = self.phys
        self.sync()
        grid.comm.Barrier()
        t0 = time.perf_counter()
        for a, o in zip(self.spec_in, self.phys_out):
            grid.backward(a, o, overwrite_input=True)
        for a, o in zip(self.phys_in, self.spec_out):
            grid.forward(a, o, overwrite_input=True)
        self.sync()
        return grid.comm.allreduce(time.perf_counter() - t0, op=_comm.MAX)


def transform_floor(grid, n_backward, n_forward, repeat=5, sync=None):
    """Median ms (max over ranks) of ``n_backward`` backward and ``n_forward`` forward
    transforms on distinct scratch arrays of ``grid``: the bare-transform cost of a step (the
    first of ``repeat + 1`` repetitions, a warm-up, not counted)."""
    timer = FloorTimer(grid, n_backward, n_forward, sync)
    times = [timer.once() for _ in range(repeat + 1)]
    return 1e3 * statistics.median(times[1:])


def time_transforms(sizes, repeat=5, dtypes=("float64",), decompositions=("pencil",),
                    signals=None):
    """Median and min wall time (ms, max over ranks) of forward+backward on n^3 grids; a signal
    (``signals``, a SignalFlag) stops it after the transform it interrupts."""
    comm = _comm.COMM_WORLD
    rows = []
    for n in sizes:
        for dtype in dtypes:
            for dec in decompositions:
                g = Grid(n, 0.4, dtype=dtype, decomposition=dec)
                rng = numpy.random.default_rng(comm.Get_rank())
                u = rng.standard_normal(g.physical.shape).astype(g.real_dtype)
                u_hat = g.zeros_spectral()
                out = g.zeros()
                g.backward(g.forward(u, u_hat), out)  # warm-up
                times = []
                for _ in range(repeat):
                    comm.Barrier()
                    t0 = time.perf_counter()
                    g.forward(u, u_hat)
                    g.backward(u_hat, out)
                    dt = time.perf_counter() - t0
                    times.append(comm.allreduce(dt, op=_comm.MAX))
                    stop_if_signalled(signals, comm)
                rows.append(dict(n=n, dtype=dtype, decomposition=dec, ranks=comm.Get_size(),
                                 median_ms=1e3 * statistics.median(times),
                                 min_ms=1e3 * min(times)))
    return rows


def time_each_step(problem, integrator, steps, step0=0, sync=None, evaluations=None,
                   signals=None):
    """Advance ``problem`` by ``steps`` steps (a :class:`Simulation` from step ``step0``); the
    wall seconds of each: ranks aligned before it, the device synchronised (``sync``) after
    it, the maximum over the ranks.  An adaptive integrator steps as in a run: its controller
    picks each dt (a new one nearly every step), a rejected trial counts in the step's time;
    ``evaluations`` (a list) receives the right-hand sides the steps took.  ``signals``: as in
    a run, a signal stops it after a step."""
    from phagompi.simulation.loop import Simulation
    from phagompi.simulation.schedules import Schedule

    comm, sync = problem.grid.comm, sync or (lambda: None)
    times, start = [], [0.0]

    def begin(sim):
        comm.Barrier()
        start[0] = time.perf_counter()

    def end(sim):
        sync()
        times.append(comm.allreduce(time.perf_counter() - start[0], op=_comm.MAX))
        if len(times) >= steps:
            sim.stop()

    dt = integrator.dt
    t_end = 1e9 if integrator.adaptive else (step0 + steps) * dt
    sim = Simulation(problem, integrator, t_end, t0=step0 * dt, step0=step0, signals=signals)
    sim.add_callback(Schedule.steps(1), begin, name="start the clock", callsite="before_step")
    sim.add_callback(Schedule.steps(1), end, name="stop the clock")
    sim.run()
    if evaluations is not None:
        evaluations.append(sim.rhs_evaluations)
    return times


def sphere_scene(n, scheme="paper", dtype="float64", backend="numpy", decomposition="pencil",
                 symmetry="none"):
    """The benchmark scene: the built-in sphere at n^3, box 102.4 um (the paper's)."""
    from phagompi.setup.scene import load_scene

    return load_scene("sphere", [f"grid.n={n}", f"grid.dx={102.4 / n}", f"time.scheme={scheme}",
                                 f"numerics.dtype={dtype}", f"numerics.backend={backend}",
                                 f"numerics.decomposition={decomposition}",
                                 "numerics.reference=none", f"grid.symmetry={symmetry}"])


def time_steps(sizes, steps=20, scheme="paper", dtypes=("float64",), threads=1,
               decomposition="pencil", repeat_floor=5, signals=None, symmetry="none"):
    """Per size and dtype: median ms of one model step of the sphere scene (max over ranks),
    its FFT floor, their ratio, and the peak RSS (MB, max over ranks) of building and stepping.

    The steps run in :data:`CHUNKS` parts with the floor timed after each part
    (``ceil(repeat_floor / CHUNKS)`` repetitions each, after one warm-up), so the two medians
    are taken over the same stretches of time; the peak RSS is read after the first part,
    before the floor's arrays exist."""
    from phagompi.setup.build import build
    from phagompi.core.timesteppers import make_integrator

    comm = _comm.COMM_WORLD
    rows = []
    for n in sizes:
        for dtype in dtypes:
            reset_peak_rss()
            scene = sphere_scene(n, scheme, dtype, decomposition=decomposition, symmetry=symmetry)
            g = scene["grid"]
            grid = Grid(g["n"], g["dx"], comm=comm, dtype=dtype, decomposition=decomposition,
                        threads=threads, symmetry=symmetry)
            problem = build(scene, comm=comm, grid=grid, poll=None if signals is None else
                            lambda: stop_if_signalled(signals, comm))
            model = problem.model
            t = scene["time"]
            integ = make_integrator(scheme, grid, model.linear_coefficients(), 1e-3, tol=t["tol"],
                                    dt_max=t["dt_max"], dt_min=t["dt_min"], norm=model.error_norm,
                                    split=model.split_drift)
            model.split_drift(getattr(integ, "implicit", False))     # sbdf2's implicit drift
            nb, nf, problem.state = count_transforms(
                grid, lambda: integ.step(problem.state, 0.0, model.nonlinear, dt=1e-3).state)
            integ.dt_next = 1e-3
            # the steps in CHUNKS parts, the floor timed between them: both medians then come
            # from the same stretches of time (a slow spell of a shared machine shifts both)
            chunks = max(1, min(CHUNKS, steps))
            evaluations, times, floors, rss, timer = [], [], [], None, None
            for c in range(chunks):
                part = steps * (c + 1) // chunks - steps * c // chunks
                times += time_each_step(problem, integ, part, step0=len(times),
                                        evaluations=evaluations, signals=signals)
                if rss is None:     # before the floor's arrays: building and stepping only
                    rss = comm.allreduce(peak_rss_mb(), op=_comm.MAX)
                    timer = FloorTimer(grid, nb, nf)
                    timer.once()                               # a warm-up, not counted
                stop_if_signalled(signals, comm)
                floors += [timer.once() for _ in range(-(-repeat_floor // chunks))]
            floor = 1e3 * statistics.median(floors)
            step = 1e3 * statistics.median(times)
            layout = f"{decomposition} {'x'.join(map(str, grid.process_grid))}"
            rows.append(dict(n=n, scheme=scheme, symmetry=symmetry, dtype=dtype,
                             ranks=comm.Get_size(), threads=threads,
                             layout=layout, step_ms=step, min_ms=1e3 * min(times), floor_ms=floor,
                             ratio=step / floor, rss_mb=rss, backward=nb, forward=nf,
                             rhs_ms=1e3 * sum(times) / sum(evaluations),
                             floor_rhs_ms=floor / integ.stages, dt_last=integ.dt))
            grid.close()
            del problem, model, integ, grid, timer
            gc.collect()          # the next case's peak RSS must not hold this one's arrays
    return rows


def time_checkpoint(n, directory, repeat=3):
    """Median wall time (s) to write and to read (verified) a checkpoint of the sphere scene
    at n^3 (box 102.4 um), and the file size."""
    import os
    from pathlib import Path

    from phagompi.setup.build import build
    from phagompi.io.checkpoint import list_checkpoints, load_arrays, write_checkpoint
    from phagompi.setup.scene import load_scene
    from phagompi.simulation.loop import Simulation
    from phagompi.core.timesteppers import make_integrator

    comm = _comm.COMM_WORLD
    scene = load_scene("sphere", [f"grid.n={n}", f"grid.dx={102.4 / n}", "numerics.reference=none",
                                  "model.static_relax_time=0.1"])
    problem = build(scene, comm=comm)
    integ = make_integrator("paper", problem.grid, problem.model.linear_coefficients(), 1e-3)
    directory = Path(directory)
    writes, reads = [], []
    for k in range(repeat):
        sim = Simulation(problem, integ, 1e-3, step0=k)
        comm.Barrier()
        t0 = time.perf_counter()
        path = write_checkpoint(directory, sim, keep=1)
        writes.append(comm.allreduce(time.perf_counter() - t0, op=_comm.MAX))
        comm.Barrier()
        t0 = time.perf_counter()
        load_arrays(path, problem.grid, problem.model.names, [b.name for b in problem.model.bodies])
        reads.append(comm.allreduce(time.perf_counter() - t0, op=_comm.MAX))
    size = os.path.getsize(list_checkpoints(directory)[-1]) if comm.Get_rank() == 0 else 0
    return dict(n=n, ranks=comm.Get_size(), write_s=statistics.median(writes),
                read_s=statistics.median(reads), size_mb=size / 1e6)
