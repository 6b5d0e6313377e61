"""Timing helpers behind ``phagompi bench``; timings are medians over repeats, in one process."""

from __future__ import annotations

import statistics
import time

import numpy
from mpi4py import MPI

from .grid import Grid


def time_transforms(sizes, repeat=5, dtypes=("float64",), decompositions=("pencil",)):
    """Median and min wall time (ms, max over ranks) of forward+backward on n^3 grids."""
    comm = MPI.COMM_WORLD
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
                    times.append(comm.allreduce(dt, op=MPI.MAX))
                rows.append(dict(n=n, dtype=dtype, decomposition=dec, ranks=comm.Get_size(),
                                 median_ms=1e3 * statistics.median(times),
                                 min_ms=1e3 * min(times)))
    return rows


def time_steps(sizes, steps=20, scheme="paper", dtype="float64"):
    """Median wall time (ms, max over ranks) of one model step of the sphere scene at n^3,
    dx scaled so that the box stays 102.4 um (the paper's box)."""
    from .build import build
    from .scene import load_scene
    from .timestepping import make_integrator

    comm = MPI.COMM_WORLD
    rows = []
    for n in sizes:
        scene = load_scene("sphere", [f"grid.n={n}", f"grid.dx={102.4 / n}", f"time.scheme={scheme}",
                                      f"numerics.dtype={dtype}", "numerics.reference=none"])
        problem = build(scene, comm=comm)
        model = problem.model
        integ = make_integrator(scheme, problem.grid, model.linear_coefficients(), 1e-3)
        state = integ.step(problem.state, 0.0, model.nonlinear)   # warm-up
        times = []
        for k in range(steps):
            comm.Barrier()
            t0 = time.perf_counter()
            state = integ.step(state, k * 1e-3, model.nonlinear)
            times.append(comm.allreduce(time.perf_counter() - t0, op=MPI.MAX))
        rows.append(dict(n=n, scheme=scheme, dtype=dtype, ranks=comm.Get_size(),
                         median_ms=1e3 * statistics.median(times), min_ms=1e3 * min(times)))
    return rows


def time_checkpoint(n, directory, repeat=3):
    """Median wall time (s) to write and to read (verified) a checkpoint of the sphere scene
    at n^3 (box 102.4 um), and the file size."""
    import os
    from pathlib import Path

    from .build import build
    from .checkpoint import list_checkpoints, load_arrays, write_checkpoint
    from .scene import load_scene
    from .simulation import Simulation
    from .timestepping import make_integrator

    comm = MPI.COMM_WORLD
    scene = load_scene("sphere", [f"grid.n={n}", f"grid.dx={102.4 / n}", "numerics.reference=none",
                                  "model.static_relax_time=0.1"])
    problem = build(scene, comm=comm)
    integ = make_integrator("paper", problem.grid, problem.model.linear_coefficients(), 1e-3)
    sim = Simulation(problem, integ, 1e-3, 1e-3)
    directory = Path(directory)
    writes, reads = [], []
    for k in range(repeat):
        sim.step = k
        comm.Barrier()
        t0 = time.perf_counter()
        path = write_checkpoint(directory, sim, keep=1)
        writes.append(comm.allreduce(time.perf_counter() - t0, op=MPI.MAX))
        comm.Barrier()
        t0 = time.perf_counter()
        load_arrays(path, problem.grid, problem.model.names, [b.name for b in problem.model.bodies])
        reads.append(comm.allreduce(time.perf_counter() - t0, op=MPI.MAX))
    size = os.path.getsize(list_checkpoints(directory)[-1]) if comm.Get_rank() == 0 else 0
    return dict(n=n, ranks=comm.Get_size(), write_s=statistics.median(writes),
                read_s=statistics.median(reads), size_mb=size / 1e6)
