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
