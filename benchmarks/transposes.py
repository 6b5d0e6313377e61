"""Where the time of a distributed transform goes, one JSON line per size:

    mpiexec -n 2 .venv/bin/python benchmarks/transposes.py 128 [256 ...]        (REPEAT=9)
    mpiexec -n 2 .venv/bin/python benchmarks/transposes.py grid 128 [256 ...]   (the Grid)
    mpiexec -n 2 .venv/bin/python benchmarks/transposes.py contention 128 [256 ...]

For the grid's PFFT plan (FFTW_ESTIMATE, pencil, the axes that no rank splits collapsed into
one serial stage, as a run makes it; ``STAGED=1``: one stage per axis, the plan of the 3/2
padded grid) it times, median over
REPEAT, a forward and a backward transform whole, each of their serial FFT stages alone and
each redistribution alone: mpi4py-fft's ``Transfer`` (one ``Alltoallw`` with subarray
datatypes) against the Grid's default, :class:`phagompi.core.transfer.PackedTransfer` (contiguous
blocks by one ``Alltoallv``, ``packed``), and checks that both give the same array bit for bit
(a redistribution only moves values: any difference is a bug, and every element is compared).  On one rank there is no redistribution: the row gives the serial stages only.

``contention``: every rank times the Grid's one-rank transform of the whole grid (on
``COMM_SELF``, each rank its own copy) while the other ranks do the same at the same moment,
synchronised by a barrier of COMM_WORLD before each repetition: run with ``-n 1`` and ``-n 2``
and the ratio says how much slower a serial transform gets when the other core transforms too
(shared memory bandwidth and cache), the part of a 2-rank transform's cost that no
decomposition or transpose can remove.

``grid``: the Grid's own forward and backward (what a step pays: the engine a run takes, its
copies and scaling, with ``$PHAGOMPI_TRANSFER``'s redistribution), pencil and slab, and on one rank 1 and 2 FFTW threads, each twice,
alternating; and whether pencil and slab give the same transforms bit for bit (every element
of the gathered spectral and physical arrays compared).
"""

import json
import os
import statistics
import sys
import time

import numpy as np
from mpi4py import MPI

from phagompi.core.fft import make_pfft
from phagompi.core.transfer import PackedTransfer

REPEAT = int(os.environ.get("REPEAT", "9"))


def _median(comm, f):
    times = []
    for _ in range(REPEAT):
        comm.Barrier()
        t0 = time.perf_counter()
        f()
        comm.Barrier()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def measure(n):
    comm = MPI.COMM_WORLD
    pfft = make_pfft(comm, (n, n, n), np.float64, "pencil", "FFTW_ESTIMATE", None,
                     collapse=os.environ.get("STAGED") != "1")
    rng = np.random.default_rng(comm.Get_rank())
    u = rng.standard_normal(pfft.forward.input_array.shape)
    uh = pfft.forward(u).copy()
    row = dict(n=n, ranks=comm.Get_size(), repeat=REPEAT, stages=len(pfft.forward._xfftn),
               forward_ms=_median(comm, lambda: pfft.forward(u)),
               backward_ms=_median(comm, lambda: pfft.backward(uh)))
    fw = pfft.forward
    row["serial_ms"] = [_median(comm, lambda x=x: x()) for x in fw._xfftn]
    transfers, compared, differ = [], 0, 0
    for k, t in enumerate(pfft.transfer):
        a = fw._xfftn[k].output_array
        b = fw._xfftn[k + 1].input_array
        a[...] = rng.standard_normal(a.shape) + (1j * rng.standard_normal(a.shape)
                                                 if np.iscomplexobj(a) else 0)
        p = PackedTransfer(t, like=(a, b))
        ref_b, got_b = np.empty_like(b), np.empty_like(b)
        t.forward(a, ref_b)
        p.forward(a, got_b)
        ref_a, got_a = np.empty_like(a), np.empty_like(a)
        t.backward(ref_b, ref_a)
        p.backward(ref_b, got_a)
        for x, y in ((ref_b, got_b), (ref_a, got_a), (ref_a, a)):
            compared += x.size
            differ += int(np.count_nonzero(x.view(np.uint8) != y.view(np.uint8)))
        transfers.append(dict(
            bytes=int(a.nbytes),
            alltoallw_fwd_ms=_median(comm, lambda: t.forward(a, b)),
            packed_fwd_ms=_median(comm, lambda: p.forward(a, b)),
            alltoallw_bwd_ms=_median(comm, lambda: t.backward(b, a)),
            packed_bwd_ms=_median(comm, lambda: p.backward(b, a))))
    row["transfers"] = transfers
    row["compared"] = comm.allreduce(compared)
    row["differ"] = comm.allreduce(differ)
    pfft.destroy()
    return row


def _test_field(g):
    """A smooth, non-symmetric field on the Grid ``g`` (the same in every mode)."""
    x, y, z = g.coordinates()
    return np.sin(0.3 * x + 0.1) * np.cos(0.2 * y) * np.exp(-((z - 40) / 20) ** 2) + 0.01 * x * y


def grid_rows(n):
    from phagompi.core.grid import Grid

    comm = MPI.COMM_WORLD
    cases = [("pencil", 1), ("slab", 1)] + ([("pencil", 2)] if comm.Get_size() == 1 else [])
    rows, results = [], {}
    for rep in range(2):
        for dec, threads in cases:
            g = Grid((n, n, n), 0.8, decomposition=dec, threads=threads)
            u = _test_field(g)
            uh = g.forward(u.copy())
            row = dict(n=n, ranks=comm.Get_size(), decomposition=dec, threads=threads, rep=rep,
                       transfer=getattr(g._fft, "transfer", None),
                       forward_ms=_median(comm, lambda: g.forward(u)),
                       backward_ms=_median(comm, lambda: g.backward(uh)))
            rows.append(row)
            if rep == 0 and threads == 1:
                pieces = comm.gather((g.spectral_slices, uh.copy()))
                spec = None
                if comm.Get_rank() == 0:
                    spec = np.empty(g.spectral_shape, uh.dtype)
                    for sl, blk in pieces:
                        spec[sl] = blk
                results[dec] = (spec, g.gather(g.backward(uh.copy())))
            g.close()
    same = None
    if comm.Get_rank() == 0:
        (a, b), (c, d) = results["pencil"], results["slab"]
        same = dict(compared=int(a.size + b.size),
                    differ=int(np.count_nonzero(a != c) + np.count_nonzero(b != d)))
    return rows, same


def contention_row(n):
    from phagompi.core.grid import Grid

    world = MPI.COMM_WORLD
    g = Grid((n, n, n), 0.8, comm=MPI.COMM_SELF)
    u = _test_field(g)
    uh = g.forward(u.copy())
    fwd = _median(world, lambda: g.forward(u))
    bwd = _median(world, lambda: g.backward(uh))
    g.close()
    per_rank = world.gather((fwd, bwd))
    if world.Get_rank() == 0:
        return dict(n=n, concurrent_processes=world.Get_size(), repeat=REPEAT,
                    forward_ms=[round(f, 3) for f, _ in per_rank],
                    backward_ms=[round(b, 3) for _, b in per_rank])
    return None


if __name__ == "__main__":
    if sys.argv[1] == "contention":
        for arg in sys.argv[2:]:
            row = contention_row(int(arg))
            if row is not None:
                print("CONTENTION " + json.dumps(row), flush=True)
        sys.exit(0)
    if sys.argv[1] == "grid":
        for arg in sys.argv[2:]:
            rows, same = grid_rows(int(arg))
            if MPI.COMM_WORLD.Get_rank() == 0:
                for r in rows:
                    print("RESULT " + json.dumps(r), flush=True)
                print("SAME " + json.dumps(same), flush=True)
                if same["differ"]:
                    sys.exit("transposes.py: pencil and slab transforms differ")
        sys.exit(0)
    for arg in sys.argv[1:]:
        r = measure(int(arg))
        if MPI.COMM_WORLD.Get_rank() == 0:
            print("RESULT " + json.dumps(r), flush=True)
            if r["differ"]:
                sys.exit(f"transposes.py: the packed redistribution differs in {r['differ']} "
                         f"of {r['compared']} bytes compared")
