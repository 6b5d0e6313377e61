"""What a step costs, what it sends, and what the paper's reproduction costs on a cluster
(docs/cluster.md).

Measurements (each writes one JSON file; run on a quiet machine):

    PYTHONPATH=src python benchmarks/cluster_cost.py steps --n 64 128 256 --steps 10 5 3 --json D/steps-1.json
    PYTHONPATH=src python benchmarks/cluster_cost.py steps --n 32 48 96 --steps 20 20 10 --json D/b/steps-1.json
    PYTHONPATH=src mpirun -n 2 python benchmarks/cluster_cost.py steps --n 64 128 --json D/steps-2.json
    PYTHONPATH=src mpirun -n 2 python benchmarks/cluster_cost.py steps --n 256 --steps 2 --json D/b/steps-2.json
    PYTHONPATH=src mpirun -n 4 python benchmarks/cluster_cost.py steps --n 64 128 --json D/steps-4.json
    PYTHONPATH=src mpirun -n 2 python benchmarks/cluster_cost.py network --json D/net-2.json
    PYTHONPATH=src python benchmarks/cluster_cost.py report D      # the tables of docs/cluster.md

(``report`` reads every ``steps-*.json`` and ``net-*.json`` under D, subdirectories included.)

``steps`` times, per size, trial steps of the benchmark scene (``phagompi bench step``'s: the
built-in sphere scene, box 102.4 um, one r_p 10 bead with actin, the implicit volume
constraint) for three schemes, each step with the finite check a run makes after it:
``paper`` at the paper's fixed dt 1e-3 s; ``etdrk2`` at a fixed dt (what ``bench step
--scheme etdrk2`` times, and the A_full reference runs); ``adaptive`` with a new dt every step,
as in a run, so its exponential factors are recomputed every step (the factor cache holds only
the last four step sizes).  It counts, for one step of each, the transforms (by instrumenting the
grid), the MPI reductions (a counting proxy around the grid's communicator) and, on several
ranks, the bytes each rank sends to other ranks in the pencil transposes: from the sizes of the
MPI subarray datatypes of mpi4py-fft's ``Transfer`` objects (the ``Alltoallw`` the
transposes are), summed over the other ranks of each sub-communicator, and the wall time
spent in those ``Alltoallw`` calls.

``network`` measures this machine's MPI "network" (shared memory): a ping-pong between ranks 0
and 1 (latency and bandwidth from a straight-line fit of the half round trip), and an
``Alltoall`` over all ranks.

The pure functions (:func:`blockdist`, :func:`process_grid`, :func:`transposes`,
:func:`bytes_per_transform`) give the bytes of the transposes from the decomposition alone;
``tests/test_cluster_cost.py`` checks them against mpi4py-fft's datatypes.  ``report``
combines the measurements with the stated models (:data:`CLUSTER`, :data:`GPU`, :data:`RUNS`)
into the tables of docs/cluster.md: every model number it prints is a projection or an
estimate, not a measurement.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import statistics
import sys
import time
from pathlib import Path

COMPLEX128 = 16       # bytes of one spectral coefficient (float64 runs)


# --------------------------------------------------------------------------- decomposition
def blockdist(n, p, i):
    """(count, start) of block ``i`` of ``n`` points over ``p`` ranks: the first ``n % p``
    blocks hold one point more (mpi4py-fft's rule)."""
    q, r = divmod(n, p)
    return q + (1 if i < r else 0), i * q + min(i, r)


def process_grid(ranks):
    """The 2D processor grid (p0, p1), p0 >= p1, p0 * p1 = ranks, as balanced as possible:
    what ``MPI.Compute_dims(ranks, 2)`` gives and mpi4py-fft's pencil uses."""
    p1 = max(d for d in range(1, int(math.isqrt(ranks)) + 1) if ranks % d == 0)
    return ranks // p1, p1


def transposes(shape, pgrid, coords, itemsize=COMPLEX128):
    """The transposes of one forward transform as rank ``coords = (r0, r1)`` of the processor
    grid ``pgrid = (p0, p1)`` does them (mpi4py-fft PFFT, real-to-complex along the last axis
    first, ``collapse=True``: a sub-communicator of size 1 makes no transpose).

    Returns one dict per transpose: ``sub`` (1: the p1 sub-communicator, 0: the p0 one),
    ``size`` (ranks of its sub-communicator), ``rank`` (this
    rank's index in it), ``send`` and ``recv`` (bytes to and from each rank of it, this one
    included).  The backward transform does the same transposes in reverse: it sends what the
    forward one receives.

    The local arrays: real (N0/p0, N1/p1, N2); after the r2c transform of the last axis the
    complex (n0, n1, Nh), Nh = N2 // 2 + 1; transpose in the p1 sub-communicator to
    (n0, N1, Nh/p1); transpose in the p0 one to (N0, N1/p0, Nh/p1).  With p1 = 1 (a slab)
    one transpose, in the p0 sub-communicator, from (n0, N1, Nh) to (N0, N1, Nh/p0)."""
    N0, N1, N2 = shape
    Nh = N2 // 2 + 1
    p0, p1 = pgrid
    r0, r1 = coords
    n0 = blockdist(N0, p0, r0)[0]
    n1 = blockdist(N1, p1, r1)[0]
    out = []
    if p1 > 1:
        # (n0, n1, Nh) split along axis 2 over p1 -> (n0, N1, h2), h2 = Nh/p1
        h2 = blockdist(Nh, p1, r1)[0]
        send = [n0 * n1 * blockdist(Nh, p1, j)[0] * itemsize for j in range(p1)]
        recv = [n0 * blockdist(N1, p1, j)[0] * h2 * itemsize for j in range(p1)]
        out.append(dict(sub=1, size=p1, rank=r1, send=send, recv=recv))
        if p0 > 1:
            # (n0, N1, h2) split along axis 1 over p0 -> (N0, m1, h2)
            m1 = blockdist(N1, p0, r0)[0]
            send = [n0 * blockdist(N1, p0, j)[0] * h2 * itemsize for j in range(p0)]
            recv = [blockdist(N0, p0, j)[0] * m1 * h2 * itemsize for j in range(p0)]
            out.append(dict(sub=0, size=p0, rank=r0, send=send, recv=recv))
    elif p0 > 1:
        # slab: (n0, N1, Nh) split along axis 2 over p0 -> (N0, N1, Nh/p0)
        h = blockdist(Nh, p0, r0)[0]
        send = [n0 * N1 * blockdist(Nh, p0, j)[0] * itemsize for j in range(p0)]
        recv = [blockdist(N0, p0, j)[0] * N1 * h * itemsize for j in range(p0)]
        out.append(dict(sub=0, size=p0, rank=r0, send=send, recv=recv))
    return out


def off_rank(t, key="send"):
    """Bytes of transpose ``t`` that leave (``send``) or reach (``recv``) this rank."""
    return sum(b for j, b in enumerate(t[key]) if j != t["rank"])


def bytes_per_transform(shape, pgrid, coords, itemsize=COMPLEX128):
    """(forward, backward): bytes rank ``coords`` sends to other ranks in one transform."""
    ts = transposes(shape, pgrid, coords, itemsize)
    return sum(off_rank(t, "send") for t in ts), sum(off_rank(t, "recv") for t in ts)


def even_split_bytes(shape, pgrid, itemsize=COMPLEX128):
    """The closed form where every split is even: each transpose moves the whole local complex
    array, 16 N0 N1 (N2/2+1) / P bytes, of which the fraction (p - 1)/p leaves the rank."""
    N0, N1, N2 = shape
    P = pgrid[0] * pgrid[1]
    local = itemsize * N0 * N1 * (N2 // 2 + 1) / P
    return local * sum((p - 1) / p for p in pgrid if p > 1)


def max_bytes_per_step(shape, ranks, n_backward, n_forward, itemsize=COMPLEX128):
    """The largest bytes any rank sends per step of ``n_backward`` + ``n_forward`` transforms."""
    pg = process_grid(ranks)
    best = 0
    for r0 in range(pg[0]):
        for r1 in range(pg[1]):
            f, b = bytes_per_transform(shape, pg, (r0, r1), itemsize)
            best = max(best, n_forward * f + n_backward * b)
    return best


# --------------------------------------------------------------------------- cluster model
#: The network and node the projection assumes (stated in docs/cluster.md; nothing here is
#: measured except the Alltoallw rate, which :func:`report` replaces by this machine's measured
#: rates, ``pack_curve``, by the size of the rank's complex array).
#: HDR InfiniBand: 200 Gb/s = 25 GB/s per direction per node link.
CLUSTER = dict(
    name="HDR InfiniBand 200 Gb/s, one NIC per node, 64 ranks (cores) per node",
    ranks_per_node=64,
    nic_GBps=25.0,             # link bandwidth per direction
    alltoall_efficiency=0.5,   # of the link, for an all-to-all through a fat tree under load
    latency_inter_us=1.5,      # MPI small-message latency between nodes
    latency_intra_us=0.5,      # MPI small-message latency inside a node (shared memory)
    pack_GBps=0.8,             # bytes sent per second per rank through Alltoallw's subarray
                               # datatypes (pack, copy, unpack; the rank's own block copied too)
    pack_curve=None,           # [(bytes of the rank's complex array, GB/s)]: replaces pack_GBps
)
PROJECTION_RANKS = (1, 8, 16, 32, 64, 128, 256, 512)


def pessimistic(net):
    """``net`` at half its bandwidths and twice its latencies (a busy machine, a poorer fabric)."""
    return dict(net, name="the nominal network at half the bandwidths, twice the latencies",
                nic_GBps=net["nic_GBps"] / 2, pack_GBps=net["pack_GBps"] / 2,
                pack_curve=[(b, r / 2) for b, r in net["pack_curve"] or []] or None,
                latency_inter_us=2 * net["latency_inter_us"],
                latency_intra_us=2 * net["latency_intra_us"])


def pencil_limit(n):
    """Most ranks a pencil of n^3 can take, every rank holding points: p0 <= n (it splits N0 of
    the real array and N1 of the spectral one), p1 <= n/2 + 1 (it splits N1 and Nh)."""
    return n * (n // 2 + 1)


def pencil_traffic(shape, ranks, ranks_per_node, itemsize=COMPLEX128):
    """Per transform, for the busiest rank, averaged over forward and backward: a list of
    (sub-communicator size, bytes to ranks on the same node, bytes to other nodes, peers on
    the same node, peers on other nodes).  Ranks are placed in order, ``ranks_per_node`` per
    node: the p1 sub-communicator (consecutive ranks) lies inside a node when p1 divides it;
    the p0 one (stride p1) spans ``ceil(p0 p1 / ranks_per_node)`` nodes."""
    p0, p1 = process_grid(ranks)
    worst = None
    for r0 in range(p0):
        for r1 in range(p1):
            ts = transposes(shape, (p0, p1), (r0, r1), itemsize)
            rank = r0 * p1 + r1
            rows = []
            for t in ts:
                stride = p1 if t["sub"] == 0 else 1     # ranks are r0 * p1 + r1
                base = rank - t["rank"] * stride
                on = off = peers_on = peers_off = 0
                for j in range(t["size"]):
                    if j == t["rank"]:
                        continue
                    b = 0.5 * (t["send"][j] + t["recv"][j])
                    same = (base + j * stride) // ranks_per_node == rank // ranks_per_node
                    if same:
                        on, peers_on = on + b, peers_on + 1
                    else:
                        off, peers_off = off + b, peers_off + 1
                rows.append((t["size"], on, off, peers_on, peers_off))
            total = sum(r[1] + r[2] for r in rows)
            if worst is None or total > worst[0]:
                worst = (total, rows)
    return worst[1] if worst else []


def latency_bandwidth_split(n, ranks, transforms, net=CLUSTER):
    """(latency part, bandwidth part), seconds, of the transposes of ``transforms`` transforms of
    an n^3 grid on ``ranks`` ranks (:func:`pencil_traffic`): per transpose, (peers) x latency;
    every byte sent through the datatype engine at :func:`pack_GBps`; and the node's bytes to other
    nodes (every rank of the node sends as much) through the node's effective link."""
    if ranks == 1:
        return 0.0, 0.0
    R = min(net["ranks_per_node"], ranks)
    link = net["nic_GBps"] * 1e9 * net["alltoall_efficiency"]
    local = COMPLEX128 * n * n * (n // 2 + 1) / ranks
    lat = bw = 0.0
    for _size, on, off, peers_on, peers_off in pencil_traffic((n,) * 3, ranks, R):
        lat += peers_on * net["latency_intra_us"] * 1e-6 + peers_off * net["latency_inter_us"] * 1e-6
        bw += (on + off) / (pack_GBps(local, net) * 1e9) + R * off / link
    return transforms * lat, transforms * bw


def pack_GBps(local_bytes, net):
    """The Alltoallw rate of a rank whose complex array has ``local_bytes``: ``pack_curve``
    interpolated log-log in the array size (constant beyond its ends), else ``pack_GBps``."""
    curve = sorted(net.get("pack_curve") or [])
    if not curve:
        return net["pack_GBps"]
    if local_bytes <= curve[0][0]:
        return curve[0][1]
    for (b0, r0), (b1, r1) in zip(curve, curve[1:]):
        if local_bytes <= b1:
            return r0 * (r1 / r0) ** (math.log(local_bytes / b0) / math.log(b1 / b0))
    return curve[-1][1]


def reduction_seconds(ranks, net=CLUSTER):
    """One small allreduce: 2 log2(P) latencies (recursive doubling, up and down)."""
    if ranks == 1:
        return 0.0
    lat = net["latency_inter_us"] if ranks > net["ranks_per_node"] else net["latency_intra_us"]
    return 2 * math.log2(ranks) * lat * 1e-6


def local_compute(points, measured):
    """Seconds of one step's local work on a rank holding ``points`` grid points: the measured
    one-rank step times ``measured`` = [(points, seconds), ...] interpolated log-log; above the
    largest, its last slope; below the smallest, the smallest's cost per point (which leaves
    out the fixed per-step cost of small blocks: optimistic there).  This carries the measured per-point cost of each block size (it grows
    with the size: caches, TLB) and the fixed per-step cost of small blocks."""
    pts = sorted(measured)
    if len(pts) == 1 or points < pts[0][0]:
        return pts[0][1] * points / pts[0][0]     # below the smallest: its cost per point
    k = next((i for i in range(1, len(pts) - 1) if points <= pts[i][0]), len(pts) - 1)
    (x0, y0), (x1, y1) = pts[k - 1], pts[k]
    slope = math.log(y1 / y0) / math.log(x1 / x0)
    return y0 * (points / x0) ** slope


def projected_step(n, ranks, measured, transforms, reductions, net=CLUSTER):
    """(compute, transposes, reductions) seconds of one step of an n^3 grid on ``ranks``
    ranks: :func:`local_compute` of the n^3 / P points of a rank, the transposes of
    ``transforms`` transforms (:func:`latency_bandwidth_split`), ``reductions`` allreduces."""
    return (local_compute(n ** 3 / ranks, measured),
            sum(latency_bandwidth_split(n, ranks, transforms, net)),
            reductions * reduction_seconds(ranks, net))


# --------------------------------------------------------------------------- GPU model
#: The GPU estimate's assumptions (docs/cluster.md): an H100 SXM, memory-bound kernels.
GPU = dict(
    name="NVIDIA H100 SXM (80 GB HBM3, 3.35 TB/s)",
    peak_TBps=3.35,
    efficiency=0.7,            # of the peak bandwidth, for streaming element-wise kernels and cuFFT
    fft_passes=3,              # read+write passes of the complex array per 3D cuFFT at 256^3-512^3
)


# --------------------------------------------------------------------------- the reproduction
#: Every "Full resolution" command of docs/reproduction.md, at the built-in scenes' grids (all
#: 256^3, dx 0.4): figure and scene | runs | model seconds each | reference dt of its A_full run
#: (the scene's t_end unless the command sets one; the sweep sets reference_dt 0.01).
RUNS_TABLE = """
1A small-sphere                                   |   1 | 400 | 0.02
1B large-sphere                                   |   1 | 400 | 0.02
1C spherocylinder (--set time.t_end=400)          |   1 | 400 | 0.02
1D two-beads-90 (--set time.t_end=10)             |   1 |  10 | 0.02
1E substrate                                      |   1 | 200 | 0.02
2A/B sphere, alpha 0.5 1 2 4 8                    |   5 | 400 | 0.02
2C uptake-diagram, 11 alphas x 10 radii           | 110 | 400 | 0.01
3A/B small-sphere r_p 5, alpha 1                  |   1 | 400 | 0.02
3A/B four spheroids, alpha 1                      |   4 | 200 | 0.02
3C small-sphere r_p 5, alpha 4                    |   1 | 400 | 0.02
3C four spheroids, alpha 4                        |   4 | 200 | 0.02
4 small-sphere r_p 4 (one bead)                   |   1 | 400 | 0.02
4 two-beads-45, -90, -180                         |   3 | 200 | 0.02
"""
RUNS = [(name.strip(), int(count), float(t), float(dt)) for name, count, t, dt in
        (line.split("|") for line in RUNS_TABLE.strip().splitlines())]
REFERENCE_T = 20.0     # s of model time of an A_full reference run (its minimum; measured at dx 0.4)

#: Adaptive steps of the Fig. 2 scene at tol 1e-4 (measured by the lead, 2 ranks): at dx 0.4
#: (112x112x144, /tmp/work/conv/dx0.4) 670 accepted and 41 rejected steps in the first 50 s
#: (1422 right-hand sides), 100 accepted between t = 40 and 50 s (dt 0.096-0.101 s); at dx 0.8
#: to 400 s (56x56x72, /tmp/work/r15/f2a4) dt stayed at 0.12-0.13 s from 50 s to 400 s, with
#: 152 rejections against 2744 accepted steps (5.5 %).  Held: dx 0.4's late rate, 10 accepted
#: steps per model second, with 5.5 % rejections, from 50 s on.
ADAPTIVE = dict(first_t=50.0, first_accepted=670, first_rejected=41,
                late_accepted_per_s=10.0, late_rejected_per_s=0.55)


def adaptive_trials(t_end, a=ADAPTIVE):
    """(accepted, rejected) steps of a run to ``t_end``: the measured first 50 s, then the
    late rate of :data:`ADAPTIVE` (dt about 0.1 s, at the stability limit) held to t_end."""
    if t_end <= a["first_t"]:
        f = t_end / a["first_t"]    # the early steps are the short ones: a lower bound here
        return a["first_accepted"] * f, a["first_rejected"] * f
    rest = t_end - a["first_t"]
    return (a["first_accepted"] + rest * a["late_accepted_per_s"],
            a["first_rejected"] + rest * a["late_rejected_per_s"])


# --------------------------------------------------------------------------- measurements
class CountingComm:
    """The grid's communicator with its ``allreduce`` calls counted (everything else passed
    through)."""

    def __init__(self, comm):
        self._comm, self.allreduces = comm, 0

    def allreduce(self, *a, **kw):
        self.allreduces += 1
        return self._comm.allreduce(*a, **kw)

    def __getattr__(self, name):
        return getattr(self._comm, name)


class TransferMeter:
    """Wraps the ``Transfer`` objects of a grid's FFTW engine: counts the calls, the bytes
    this rank sends to other ranks (the sizes of the MPI subarray datatypes mpi4py-fft's
    Alltoallw uses, this rank's own block left out) and the wall seconds in them."""

    def __init__(self, grid):
        self.calls = self.bytes = self.messages = 0
        self.seconds = 0.0
        self.per_transfer = []
        for t in getattr(grid._fft, "transfers", []):
            me = t.comm.Get_rank()
            fwd = [d.Get_size() for d in t._subtypesA]
            bwd = [d.Get_size() for d in t._subtypesB]
            self.per_transfer.append(dict(size=t.comm.Get_size(), rank=me, forward=fwd, backward=bwd))
            t.forward = self._wrap(t.forward, sum(b for j, b in enumerate(fwd) if j != me),
                                   t.comm.Get_size() - 1)
            t.backward = self._wrap(t.backward, sum(b for j, b in enumerate(bwd) if j != me),
                                    t.comm.Get_size() - 1)

    def _wrap(self, call, nbytes, peers):
        def wrapped(*a, **kw):
            t0 = time.perf_counter()
            out = call(*a, **kw)
            self.seconds += time.perf_counter() - t0
            self.calls += 1
            self.bytes += nbytes
            self.messages += peers
            return out
        return wrapped

    def snapshot(self):
        return dict(calls=self.calls, bytes=self.bytes, messages=self.messages, seconds=self.seconds)


def time_scheme(problem, scheme, steps, comm):
    """Per-step wall seconds (max over ranks) of ``steps`` steps of ``scheme`` after one
    warm-up step, and the counts of one step (transforms, reductions, transposes)."""
    from phagompi.runs.bench import count_transforms
    from phagompi.core import comm as _comm
    from phagompi.core.timesteppers import make_integrator
    from phagompi.simulation.callbacks import nonfinite_fields

    grid, model = problem.grid, problem.model
    dt0 = {"paper": 1e-3, "etdrk2": 0.02, "adaptive": 0.01}[scheme]
    integ = make_integrator(scheme, grid, model.linear_coefficients(), dt0, tol=1e-4)
    meter = problem.meter
    counting = grid.comm
    state, t = problem.state, 0.0

    def one(k):
        nonlocal state, t
        # adaptive: a new step size every step, as the controller gives (factors recomputed)
        dt = dt0 * (1.0 + 0.01 * k) if scheme == "adaptive" else None
        res = integ.step(state, t, model.nonlinear, dt=dt)
        state = res.state
        t += integ.dt
        nonfinite_fields(grid, state)          # what a run does after every step

    before = (meter.snapshot(), counting.allreduces)
    nb, nf, _ = count_transforms(grid, lambda: one(0))
    after = (meter.snapshot(), counting.allreduces)
    counts = dict(backward=nb, forward=nf, reductions=after[1] - before[1],
                  transposes=after[0]["calls"] - before[0]["calls"],
                  bytes_sent=after[0]["bytes"] - before[0]["bytes"],
                  messages=after[0]["messages"] - before[0]["messages"])
    times, comm_times = [], []
    for k in range(1, steps + 1):
        comm.Barrier()
        s0 = meter.seconds
        t0 = time.perf_counter()
        one(k)
        dt_wall = time.perf_counter() - t0
        times.append(comm.allreduce(dt_wall, op=_comm.MAX))
        comm_times.append(comm.allreduce(meter.seconds - s0, op=_comm.MAX))
    problem.state = state
    nbytes_max = comm.allreduce(counts["bytes_sent"], op=_comm.MAX)
    return dict(scheme=scheme, steps=steps, median_s=statistics.median(times), min_s=min(times),
                times_s=times, transposes_s=statistics.median(comm_times),
                bytes_sent_max=nbytes_max, accepted=getattr(integ, "accepted", None),
                rejected=getattr(integ, "rejected", None), **counts)


def bench_scene(n):
    """``phagompi bench step``'s scene (the built-in sphere at n^3, box 102.4 um) with a short
    relaxation of the static fields (set-up only: the step does the same work)."""
    from phagompi.runs.bench import sphere_scene
    from phagompi.setup.scene import load_scene

    return load_scene(sphere_scene(n, "adaptive"), ["model.static_relax_time=0.1"])


def measure_steps(sizes, steps, schemes, out):
    from mpi4py import MPI

    from phagompi.runs.bench import peak_rss_mb, reset_peak_rss
    from phagompi.core.grid import Grid
    from phagompi.setup.build import build
    from phagompi.setup.memory import LIBRARY_BYTES, estimate_memory
    from phagompi.setup.memory_probes import available_host_memory

    comm = MPI.COMM_WORLD
    rows = []
    for n, nsteps in zip(sizes, steps):
        scene = bench_scene(n)
        need = estimate_memory(scene, comm.Get_size()) + LIBRARY_BYTES
        avail = available_host_memory()
        # the ranks of a node share its memory
        if avail is not None and need * comm.Get_size() > 0.8 * avail:
            if comm.Get_rank() == 0:
                print(f"{n}^3 on {comm.Get_size()} rank(s): estimate {need / 2**30:.1f} GiB per "
                      f"rank, {avail / 2**30:.1f} GiB available: skipped", flush=True)
            continue
        reset_peak_rss()
        t0 = time.perf_counter()
        g = scene["grid"]
        grid = Grid(g["n"], g["dx"], comm=comm)
        grid.comm = CountingComm(comm)     # the plan keeps the real one; reductions counted
        problem = build(scene, comm=comm, grid=grid)
        problem.meter = TransferMeter(grid)
        setup_s = time.perf_counter() - t0
        for scheme in schemes:
            row = time_scheme(problem, scheme, nsteps, comm)
            row.update(n=n, ranks=comm.Get_size(), process_grid=list(grid.process_grid),
                       setup_s=setup_s, estimate_gib=need / 2**30,
                       per_transfer=problem.meter.per_transfer)
            rows.append(row)
            if comm.Get_rank() == 0:
                print(f"{n}^3 {comm.Get_size()} rank(s) {scheme:8s} {1e3 * row['median_s']:9.1f} ms/step "
                      f"(min {1e3 * row['min_s']:.1f}; transposes {1e3 * row['transposes_s']:.1f}) "
                      f"transforms {row['backward']}+{row['forward']} reductions {row['reductions']} "
                      f"sent {row['bytes_sent_max'] / 1e6:.2f} MB", flush=True)
        rss = comm.allreduce(peak_rss_mb(), op=MPI.MAX)
        for row in rows:
            if row["n"] == n:
                row["rss_mb"] = rss
        grid.close()
        del problem, grid
        gc.collect()
    if comm.Get_rank() == 0 and out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(rows, indent=1))


def measure_network(out, repeat=50):
    """Ping-pong between ranks 0 and 1 (half round trip) and Alltoall over all ranks."""
    import numpy
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    rank, size = comm.Get_rank(), comm.Get_size()
    rows = []
    for nbytes in (8, 1024, 65536, 1 << 20, 8 << 20):
        buf = numpy.zeros(nbytes, dtype=numpy.uint8)
        comm.Barrier()
        times = []
        for _ in range(repeat if nbytes <= 65536 else 10):
            t0 = time.perf_counter()
            if rank == 0:
                comm.Send(buf, dest=1)
                comm.Recv(buf, source=1)
            elif rank == 1:
                comm.Recv(buf, source=0)
                comm.Send(buf, dest=0)
            times.append((time.perf_counter() - t0) / 2)
        comm.Barrier()
        t = comm.bcast(statistics.median(times) if rank == 0 else None)
        rows.append(dict(kind="pingpong", bytes=nbytes, seconds=t))
    for per_peer in (8, 65536, 1 << 20):
        send = numpy.zeros(per_peer * size, dtype=numpy.uint8)
        recv = numpy.empty_like(send)
        times = []
        for _ in range(10):
            comm.Barrier()
            t0 = time.perf_counter()
            comm.Alltoall(send, recv)
            times.append(comm.allreduce(time.perf_counter() - t0, op=MPI.MAX))
        rows.append(dict(kind="alltoall", ranks=size, bytes_per_peer=per_peer,
                         seconds=statistics.median(times)))
    if rank == 0:
        # least squares t = alpha + bytes / beta over the ping-pong sizes
        xs = [r["bytes"] for r in rows if r["kind"] == "pingpong"]
        ys = [r["seconds"] for r in rows if r["kind"] == "pingpong"]
        mx, my = statistics.fmean(xs), statistics.fmean(ys)
        slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)
        fit = dict(kind="fit", latency_s=ys[0], bandwidth_Bps=1.0 / slope, ranks=size)
        rows.append(fit)
        for r in rows:
            print(r, flush=True)
        if out:
            Path(out).parent.mkdir(parents=True, exist_ok=True)
            Path(out).write_text(json.dumps(rows, indent=1))


# --------------------------------------------------------------------------- report
def _load(directory, pattern):
    rows = []
    for p in sorted(Path(directory).glob(pattern)):
        rows += json.loads(p.read_text())
    return rows


def _row(rows, n, ranks, scheme):
    for r in rows:
        if r["n"] == n and r["ranks"] == ranks and r["scheme"] == scheme:
            return r
    return None


def _ms(x):
    return f"{1e3 * x:.1f}"


def _measured_curve(steps, scheme):
    """[(points, seconds)] of the one-rank rows of ``scheme`` at power-of-two n (the lengths of
    the projected grids' transforms; FFTW is slower per point at 48 and 96, measured)."""
    return [(r["n"] ** 3, r["median_s"]) for r in steps if r["ranks"] == 1 and r["scheme"] == scheme
            and r["n"] & (r["n"] - 1) == 0]


def pack_curve(steps):
    """[(bytes of a rank's complex array, GB/s)]: per size of the 2-rank rows, the median over
    the schemes of the rate through Alltoallw (bytes sent over the time in the calls)."""
    out = []
    for n in sorted({r["n"] for r in steps if r["ranks"] == 2}):
        rates = [r["bytes_sent_max"] / r["transposes_s"] for r in steps
                 if r["ranks"] == 2 and r["n"] == n and r["transposes_s"] > 0]
        if rates:
            out.append((COMPLEX128 * n * n * (n // 2 + 1) / 2, statistics.median(rates) / 1e9))
    return out


def pack_rate(steps):
    """Median bytes per second through Alltoallw of the 2-rank rows (bytes each rank sends to
    the other over the wall time in the transposes, the largest rank's of each)."""
    rates = [r["bytes_sent_max"] / r["transposes_s"] for r in steps
             if r["ranks"] == 2 and r["transposes_s"] > 0]
    return statistics.median(rates) if rates else None, rates


def report(directory, out=print):
    """The tables of docs/cluster.md from the JSON files under ``directory``."""
    steps = _load(directory, "**/steps-*.json")
    nets = _load(directory, "**/net-*.json")
    p = out
    sizes_1 = sorted({r["n"] for r in steps if r["ranks"] == 1})

    p("## 1. One step on one rank (measured)\n")
    p("| n^3 | paper ms | etdrk2 ms (fixed dt) | adaptive ms (new dt each step) | adaptive / etdrk2 | "
      "adaptive us per point | peak RSS MiB |")
    p("| --- | --- | --- | --- | --- | --- | --- |")
    for n in sizes_1:
        q, e, a = (_row(steps, n, 1, s) for s in ("paper", "etdrk2", "adaptive"))
        if q and e and a:
            p(f"| {n} | {_ms(q['median_s'])} | {_ms(e['median_s'])} | {_ms(a['median_s'])} | "
              f"{a['median_s'] / e['median_s']:.2f} | {1e6 * a['median_s'] / n ** 3:.3f} | {a['rss_mb']:.0f} |")
    r = _row(steps, sizes_1[-1], 1, "adaptive") if sizes_1 else None
    if r:
        p(f"\ntransforms per step (counted): paper {_row(steps, sizes_1[-1], 1, 'paper')['backward']}+"
          f"{_row(steps, sizes_1[-1], 1, 'paper')['forward']}, etdrk2 and adaptive {r['backward']}+{r['forward']} "
          f"(backward+forward)")

    p("\n## 2. Bytes each rank sends in the transposes per step (counted vs formula)\n")
    p("| n^3 | ranks | p0 x p1 | scheme | transposes/step | counted MB (largest rank) | formula MB (largest rank) | "
      "even-split MB | peers per rank per step | small reductions/step |")
    p("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    multi = sorted((r for r in steps if r["ranks"] > 1), key=lambda r: (r["ranks"], r["n"], r["scheme"]))
    for r in multi:
        shape = (r["n"],) * 3
        f = max_bytes_per_step(shape, r["ranks"], r["backward"], r["forward"])
        pg = process_grid(r["ranks"])
        even = even_split_bytes(shape, pg) * (r["backward"] + r["forward"])
        p(f"| {r['n']} | {r['ranks']} | {pg[0]}x{pg[1]} | {r['scheme']} | {r['transposes']} | "
          f"{r['bytes_sent_max'] / 1e6:.3f} | {f / 1e6:.3f} | {even / 1e6:.3f} | {r['messages']} | {r['reductions']} |")
    reductions = {r["scheme"]: r["reductions"] for r in multi}

    p("\n## 5. This machine's MPI, and the check of the model on 2 and 4 ranks\n")
    for path in sorted(Path(directory).glob("**/net-*.json")):
        rows = json.loads(path.read_text())
        fit_p = next(x for x in rows if x["kind"] == "fit")
        p(f"{fit_p['ranks']} ranks: ping-pong (ranks 0 and 1) " + ", ".join(
            f"{x['bytes']} B {1e6 * x['seconds']:.2f} us" for x in rows if x["kind"] == "pingpong"))
        p(f"{fit_p['ranks']} ranks: Alltoall " + ", ".join(
            f"{x['bytes_per_peer']} B per peer {1e6 * x['seconds']:.2f} us" for x in rows if x["kind"] == "alltoall"))
    fit = next((x for x in nets if x["kind"] == "fit" and x["ranks"] == 2), None)
    rate, rates = pack_rate(steps)
    small = min((r["n"] for r in multi), default=None)
    rate_small, _ = pack_rate([r for r in steps if r["n"] == small])
    if fit:
        p(f"\n2 ranks, ping-pong: latency (8 B) {1e6 * fit['latency_s']:.2f} us, bandwidth "
          f"{fit['bandwidth_Bps'] / 1e9:.2f} GB/s (straight line through 8 B - 8 MiB)")
    if rate:
        p(f"2 ranks, Alltoallw of the transposes: {rate / 1e9:.2f} GB/s sent per rank (median of "
          f"{', '.join(f'{x / 1e9:.2f}' for x in rates)}); from the {small}^3 rows alone "
          f"{rate_small / 1e9:.2f} GB/s (the check below uses this one)")
    if fit and rate_small:
        p("\n| n^3 | ranks | scheme | measured ms/step | in Alltoallw | outside | 1-rank step / min(P, 2) | "
          f"transposes: ping-pong model | transposes: {small}^3-rate model | measured / (1-rank / min(P, 2) + rate model) |")
        p("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
        for r in sorted(multi, key=lambda r: (r["n"], r["ranks"], r["scheme"])):
            one = _row(steps, r["n"], 1, r["scheme"])
            if not one:
                continue
            compute = one["median_s"] / min(r["ranks"], 2)
            wire = r["messages"] * fit["latency_s"] + r["bytes_sent_max"] / fit["bandwidth_Bps"]
            packed = r["messages"] * fit["latency_s"] + r["bytes_sent_max"] / rate_small
            p(f"| {r['n']} | {r['ranks']} | {r['scheme']} | {_ms(r['median_s'])} | {_ms(r['transposes_s'])} | "
              f"{_ms(r['median_s'] - r['transposes_s'])} | {_ms(compute)} | {_ms(wire)} | {_ms(packed)} | "
              f"{r['median_s'] / (compute + packed):.2f} |")

    if not sizes_1:
        return
    net = dict(CLUSTER, pack_curve=pack_curve(steps) or None)
    p("\nAlltoallw rate by the size of the rank's complex array (2 ranks, median over the schemes): "
      + ", ".join(f"{b / 1e6:.1f} MB {r:.2f} GB/s" for b, r in net["pack_curve"] or []))
    worse = pessimistic(net)
    p("\n## 3. Strong-scaling projection (a projection from the stated model, not a measurement)\n")
    p(f"nominal: {net}")
    p(f"pessimistic: {worse}")
    proj = {}
    for s in ("adaptive", "paper", "etdrk2"):
        curve = _measured_curve(steps, s)
        if not curve:
            continue
        r1 = _row(steps, sizes_1[-1], 1, s)
        transforms = r1["backward"] + r1["forward"]
        red = reductions.get(s, r1["reductions"])
        show = s != "etdrk2"
        if show:
            p(f"\n{s}: local compute from the one-rank steps at {', '.join(str(round(x ** (1 / 3))) for x, _ in sorted(curve))}^3 "
              f"(log-log interpolation at the rank's N^3/P points); {transforms} transforms and {red} small "
              "reductions per step\n")
            p("| n^3 | ranks | p0 x p1 | nodes | points/rank | compute ms | transposes + reductions ms | "
              "ms/step | communication share | efficiency | pessimistic ms/step | efficiency | MB sent/rank/step |")
            p("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
        for n in (256, 512):
            for P in PROJECTION_RANKS:
                if n == 512 and P == 1:
                    continue              # 512^3 on one rank: about 70 GB, not a case to run
                c, x, rd = projected_step(n, P, curve, transforms, red, net)
                cp, xp, rdp = projected_step(n, P, curve, transforms, red, worse)
                proj[(s, n, P)] = (c + x + rd, cp + xp + rdp)
        if not show:
            continue
        for n in (256, 512):
            P0 = 1 if n == 256 else 8
            for P in PROJECTION_RANKS:
                if (s, n, P) not in proj:
                    continue
                c, x, rd = projected_step(n, P, curve, transforms, red, net)
                tot, totp = proj[(s, n, P)]
                eff = P0 * proj[(s, n, P0)][0] / (P * tot)
                effp = P0 * proj[(s, n, P0)][1] / (P * totp)
                pg = process_grid(P)
                mb = max_bytes_per_step((n,) * 3, P, r1["backward"], r1["forward"]) / 1e6
                p(f"| {n} | {P} | {pg[0]}x{pg[1]} | {math.ceil(P / net['ranks_per_node'])} | {n ** 3 // P:,} | "
                  f"{_ms(c)} | {_ms(x + rd)} | {_ms(tot)} | {(x + rd) / tot:.0%} | {eff:.0%} | {_ms(totp)} | "
                  f"{effp:.0%} | {mb:.1f} |")
        for n in (256, 512):
            cross = next((P for P in (2 ** k for k in range(3, 22))
                          if latency_bandwidth_split(n, P, transforms, net)[0]
                          > latency_bandwidth_split(n, P, transforms, net)[1]), None)
            p(f"\n{n}^3: the latency part of the transposes passes their bandwidth part from {cross} "
              f"ranks on (nominal); the pencil takes at most {pencil_limit(n):,} ranks")

    p("\n## 4. The whole reproduction (an estimate from the measured steps and the models)\n")
    if ("adaptive", 256, 1) not in proj or ("etdrk2", 256, 1) not in proj:
        p("(needs the 256^3 one-rank rows)")
        return
    p("| runs (docs/reproduction.md, full resolution) | count | model s each | accepted steps each | "
      "rejected each | A_full reference: ETDRK2 steps each |")
    p("| --- | --- | --- | --- | --- | --- |")
    total_trials = total_ref = 0.0
    for name, count, t_end, ref_dt in RUNS:
        acc, rej = adaptive_trials(t_end)
        total_trials += count * (acc + rej)
        total_ref += count * REFERENCE_T / ref_dt
        p(f"| {name} | {count} | {t_end:g} | {acc:.0f} | {rej:.0f} | {REFERENCE_T / ref_dt:.0f} |")
    runs = sum(c for _, c, _, _ in RUNS)
    p(f"\ntotal: {runs} runs, {total_trials:,.0f} adaptive trial steps (accepted + rejected), "
      f"{total_ref:,.0f} reference steps")

    def wall(P, k):
        """(one 400 s run, all runs one after the other) seconds on P ranks per run."""
        ta, tr = proj[("adaptive", 256, P)][k], proj[("etdrk2", 256, P)][k]
        one = sum(adaptive_trials(400.0)) * ta + REFERENCE_T / 0.02 * tr
        return one, total_trials * ta + total_ref * tr

    one1, all1 = wall(1, 0)
    p(f"one rank (this machine's core, measured 256^3 steps): one 400 s run {one1 / 86400:.1f} days; "
      f"all runs {all1 / 3600:,.0f} core-hours")
    p("\n| ranks per run | nodes per run | one 400 s run, wall h | all runs, core-hours | "
      "all runs side by side: cores | wall h |")
    p("| --- | --- | --- | --- | --- | --- |")
    for P in (16, 64, 128, 256):
        (o, a_), (op, ap) = wall(P, 0), wall(P, 1)
        p(f"| {P} | {math.ceil(P / net['ranks_per_node'])} | {o / 3600:.2f} ({op / 3600:.2f}) | "
          f"{a_ * P / 3600:,.0f} ({ap * P / 3600:,.0f}) | {runs * P:,} | {o / 3600:.2f} ({op / 3600:.2f}) |")
    p("(in brackets: the pessimistic network)")
    for cores in (1024, 4096):
        for P in (64, 128):
            p(f"on an allocation of {cores} cores, {P} ranks per run ({cores // P} runs at a time): "
              f"the whole set in about {wall(P, 0)[1] * P / cores / 3600:.1f} h "
              f"({wall(P, 1)[1] * P / cores / 3600:.1f} h pessimistic)")

    counts = count_elementwise(32)
    p(f"\nGPU: element-wise bytes counted at 32^3: {counts['step']:.0f} B/point per adaptive step "
      f"(both right-hand sides and the integrator), {counts['rhs']:.0f} per right-hand side")
    for eff in (GPU["efficiency"], 0.85, 0.4):
        g = dict(GPU, efficiency=eff)
        ta, ba = gpu_step_seconds(256, counts, 2, gpu=g)
        tp, bp = gpu_step_seconds(256, counts, 1, gpu=g)
        tot = (total_trials + total_ref) * ta      # a reference step: two right-hand sides too
        one = (sum(adaptive_trials(400.0)) + REFERENCE_T / 0.02) * ta
        p(f"{GPU['name']} at {eff:.0%} of peak: adaptive step {ba / 1e9:.1f} GB, {_ms(ta)} ms; "
          f"paper step {bp / 1e9:.1f} GB, {_ms(tp)} ms; one 400 s run {one / 60:.1f} min; "
          f"all runs {tot / 3600:.1f} h")
    from phagompi.setup.memory import estimate_memory
    from phagompi.setup.scene import load_scene
    for n in (256, 512):
        gib = estimate_memory(load_scene(bench_scene(n), ["numerics.backend=cupy"]), 1) / 2 ** 30
        p(f"GPU memory, preflight estimate, adaptive at {n}^3 float64: {gib:.1f} GiB")
    # the paper's own numerics, for scale: scheme paper at dt 1e-3, 4e5 steps per 400 s run
    q1 = proj[("paper", 256, 1)][0]
    q64 = proj[("paper", 256, 64)][0]
    tq, _ = gpu_step_seconds(256, counts, 1)
    p(f"for scale, the paper's numerics (paper scheme, dt 1e-3 s): one 400 s run is 400,000 steps: "
      f"{4e5 * q1 / 86400:.0f} days on one core here, {4e5 * q64 / 3600:.0f} h on 64 ranks (nominal), "
      f"{4e5 * tq / 3600:.1f} h on the GPU estimate")


#: Passes over memory outside ``backend.evaluate`` (not counted by instrumenting it), in units
#: of one spectral array S = 16 N0 N1 (N2/2+1) bytes (a real array is about S, a real
#: spectral-shaped one S/2); each read or write of a whole array counts once.  Counted from the
#: code by hand (an estimate): per right-hand side the gradient's three i k_j rho_hat products
#: (read + write each); per transform on the GPU path (SerialEngine) the input copy cuFFT's
#: c2r needs and the copy into the caller's array (backward), the scaling into the caller's
#: array (forward) -- about 2 read+write pairs either way; per adaptive step five
#: spectral_sum_squares (real**2, imag**2, their sum, the Hermitian weight, the reduction:
#: about 6.5 S each), the exponential factors of the new dt for the two linear coefficients
#: (z, exp, the two phi functions with their series branch: about 25 operations on S/2 arrays
#: each, 25 S per coefficient) and the finite check (4.5 S).
HAND_PASSES = dict(gradient_per_rhs=6.0, copies_per_transform=4.0, sum_squares_per_step=32.5,
                   factors_per_step=50.0, finite_check_per_step=4.5)


def count_elementwise(n=32):
    """Bytes per grid point that ``backend.evaluate`` reads and writes in one ``adaptive``
    step (both right-hand sides on the separate-passes path, the one the CUDA backend takes,
    and the integrator's stage, corrector and error passes), and in one right-hand side alone;
    float64, the benchmark scene."""
    import numpy

    from phagompi.core.grid import Grid
    from phagompi.core.kernels import expressions
    from phagompi.core.timesteppers import make_integrator
    from phagompi.setup.build import build

    scene = bench_scene(n)
    g = scene["grid"]
    grid = Grid(g["n"], g["dx"])
    problem = build(scene, grid=grid)
    model = problem.model
    model._loop = None          # separate passes (the CUDA path)
    integ = make_integrator("adaptive", grid, model.linear_coefficients(), 0.01)
    total = [0]
    be = grid.backend
    orig = be.evaluate

    def counted(expr, variables, out=None):
        names = expressions.variables(expr)
        nbytes = sum(variables[k].nbytes for k in names
                     if isinstance(variables.get(k), numpy.ndarray) and variables[k].ndim == 3
                     and variables[k].size > n)      # broadcast 1D/2D factors: negligible
        result = orig(expr, variables, out=out)
        total[0] += nbytes + result.nbytes
        return result

    object.__setattr__(be, "evaluate", counted)
    try:
        model.nonlinear(problem.state, 0.0)
        rhs = total[0]
        total[0] = 0
        integ.step(problem.state, 0.0, model.nonlinear, dt=0.011)
        step = total[0]
    finally:
        object.__delattr__(be, "evaluate")
    points = float(numpy.prod(grid.shape))
    spec = grid.empty_spectral().nbytes / points
    grid.close()
    return dict(rhs=rhs / points, step=step / points, spectral=spec, n=n)


def gpu_step_seconds(n, counts, rhs_per_step=2, transforms_per_rhs=12, gpu=GPU):
    """The GPU estimate of one adaptive step (``rhs_per_step`` 2) or one paper step (1) at n^3:
    the bytes it moves over the device memory at ``efficiency`` of the peak bandwidth.
    ``counts``: :func:`count_elementwise`'s result (bytes per point, scaled to n^3)."""
    bw = gpu["peak_TBps"] * 1e12 * gpu["efficiency"]
    points = float(n) ** 3
    S = COMPLEX128 * n * n * (n // 2 + 1)
    h = HAND_PASSES
    fft = 2 * gpu["fft_passes"] * S + h["copies_per_transform"] * S
    per_rhs = transforms_per_rhs * fft + h["gradient_per_rhs"] * S
    if rhs_per_step == 2:
        elem = counts["step"] * points + (h["sum_squares_per_step"] + h["factors_per_step"]
                                          + h["finite_check_per_step"]) * S
    else:
        elem = counts["rhs"] * points * 1.2 + h["finite_check_per_step"] * S   # + the update
    total = rhs_per_step * per_rhs + elem
    return total / bw, total


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("steps")
    s.add_argument("--n", type=int, nargs="+", default=[64, 128])
    s.add_argument("--steps", type=int, nargs="+", default=[5])
    s.add_argument("--schemes", nargs="+", default=["paper", "etdrk2", "adaptive"])
    s.add_argument("--json")
    s2 = sub.add_parser("network")
    s2.add_argument("--json")
    s3 = sub.add_parser("report")
    s3.add_argument("directory")
    s4 = sub.add_parser("elementwise")
    s4.add_argument("--n", type=int, default=32)
    a = ap.parse_args(argv)
    if a.cmd == "steps":
        steps = a.steps + [a.steps[-1]] * (len(a.n) - len(a.steps))
        measure_steps(a.n, steps, a.schemes, a.json)
    elif a.cmd == "network":
        measure_network(a.json)
    elif a.cmd == "elementwise":
        print(count_elementwise(a.n))
    else:
        report(a.directory)


if __name__ == "__main__":
    sys.exit(main())
