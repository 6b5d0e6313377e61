"""The measurements of docs/cluster.md: trial steps of the benchmark scene with their
transforms, reductions and transposes counted (``steps``), this machine's MPI (``network``),
and the bytes the element-wise passes move (``elementwise``).

Everything is observed through public names, by wrapping, never by changing private state:
the grid's ``comm`` (a counting proxy), ``forward`` and ``backward`` (counted by
``phagompi.runs.bench.count_transforms``), the ``forward`` and ``backward`` of the
transposes of its plan (``grid.transposes``, timed), and its ``backend`` (a proxy counting the
bytes ``evaluate`` reads and writes).  The bytes a rank sends in a transpose come from the
decomposition (:func:`cluster.decomposition.transposes`, which tests/test_cluster_cost.py checks
against mpi4py-fft's datatypes).
"""

from __future__ import annotations

import gc
import json
import os
import statistics
import time
from pathlib import Path

from cluster.decomposition import off_rank, transposes

#: the first step of each scheme (the adaptive one varies it by 1 % a step)
FIRST_DT = {"paper": 1e-3, "etdrk2": 0.02, "adaptive": 0.01}


class CountingComm:
    """The grid's communicator with its ``allreduce`` calls counted (everything else passed
    through)."""

    def __init__(self, comm):
        self.comm, self.allreduces = comm, 0

    def allreduce(self, *a, **kw):
        self.allreduces += 1
        return self.comm.allreduce(*a, **kw)

    def __getattr__(self, name):
        return getattr(self.comm, name)


def plan_coordinates(grid):
    """This rank's (r0, r1) in the processor grid (p0, p1) of the pencil: its index in each
    sub-communicator of the plan's transposes (the p1 one first, then the p0 one)."""
    plan, p1 = grid.transposes, grid.process_grid[1]
    if not plan:
        return 0, 0
    if p1 > 1:
        return plan[1].comm.Get_rank(), plan[0].comm.Get_rank()
    return plan[0].comm.Get_rank(), 0


class TransferMeter:
    """Times the transposes of a grid's plan (``grid.transposes``), counts their calls, and
    adds up the bytes this rank sends to other ranks in them (from the decomposition: the
    forward transform sends a transpose's ``send``, the backward one its ``recv``)."""

    def __init__(self, grid):
        self.calls = self.bytes = self.messages = 0
        self.seconds = 0.0
        plan = grid.transposes
        mine = transposes(grid.shape, tuple(grid.process_grid[:2]), plan_coordinates(grid))
        if len(mine) != len(plan):
            raise RuntimeError(f"the plan has {len(plan)} transposes, the decomposition "
                               f"{len(mine)}: not the pencil this harness models")
        self.per_transfer = [dict(size=t["size"], rank=t["rank"], forward=t["send"],
                                  backward=t["recv"]) for t in mine]
        for t, m in zip(plan, mine):
            t.forward = self.timed(t.forward, off_rank(m, "send"), m["size"] - 1)
            t.backward = self.timed(t.backward, off_rank(m, "recv"), m["size"] - 1)

    def timed(self, call, nbytes, peers):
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


class CountingBackend:
    """A grid's backend with the bytes of the 3D arrays each ``evaluate`` reads and writes
    added up in ``total`` (broadcast 1D/2D factors left out: negligible)."""

    def __init__(self, backend, n):
        self.backend, self.n, self.total = backend, n, 0

    def evaluate(self, expr, variables, out=None):
        import numpy

        from phagompi.core.kernels import expressions

        names = expressions.variables(expr)
        nbytes = sum(variables[k].nbytes for k in names
                     if isinstance(variables.get(k), numpy.ndarray) and variables[k].ndim == 3
                     and variables[k].size > self.n)
        result = self.backend.evaluate(expr, variables, out=out)
        self.total += nbytes + result.nbytes
        return result

    def __getattr__(self, name):
        return getattr(self.backend, name)


def one_step(problem, integ, scheme, dt0):
    """A function advancing ``problem`` by one step of ``integ`` (the k-th: the adaptive one
    at a new step size each step, as the controller gives), with the finite check a run makes."""
    from phagompi.simulation.callbacks import nonfinite_fields

    clock = {"t": 0.0}

    def one(k):
        dt = dt0 * (1.0 + 0.01 * k) if scheme == "adaptive" else None
        res = integ.step(problem.state, clock["t"], problem.model.nonlinear, dt=dt)
        problem.state = res.state
        clock["t"] += integ.dt
        nonfinite_fields(problem.grid, problem.state)
    return one


def time_scheme(problem, meter, counting, scheme, steps, comm):
    """Per-step wall seconds (max over ranks) of ``steps`` steps of ``scheme`` after one
    warm-up step, and the counts of one step (transforms, reductions, transposes)."""
    from phagompi.runs.bench import count_transforms
    from phagompi.core import comm as mpi
    from phagompi.core.timesteppers import make_integrator

    dt0 = FIRST_DT[scheme]
    integ = make_integrator(scheme, problem.grid, problem.model.linear_coefficients(), dt0,
                            tol=1e-4)
    one = one_step(problem, integ, scheme, dt0)
    before = (meter.snapshot(), counting.allreduces)
    nb, nf, _ = count_transforms(problem.grid, lambda: one(0))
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
        times.append(comm.allreduce(time.perf_counter() - t0, op=mpi.MAX))
        comm_times.append(comm.allreduce(meter.seconds - s0, op=mpi.MAX))
    return dict(scheme=scheme, steps=steps, median_s=statistics.median(times), min_s=min(times),
                times_s=times, transposes_s=statistics.median(comm_times),
                bytes_sent_max=comm.allreduce(counts["bytes_sent"], op=mpi.MAX),
                accepted=getattr(integ, "accepted", None),
                rejected=getattr(integ, "rejected", None), **counts)


def bench_scene(n):
    """``phagompi bench step``'s scene (the built-in sphere at n^3, box 102.4 um) with a short
    relaxation of the static fields (set-up only: the step does the same work)."""
    from phagompi.runs.bench import sphere_scene
    from phagompi.setup.scene import load_scene

    return load_scene(sphere_scene(n, "adaptive"), ["model.static_relax_time=0.1"])


def fits_here(scene, comm):
    """The memory estimate of ``scene`` on this communicator fits in 80 % of this node's."""
    from phagompi.setup.memory import LIBRARY_BYTES, estimate_memory
    from phagompi.setup.memory_probes import available_host_memory

    need = estimate_memory(scene, comm.Get_size()) + LIBRARY_BYTES
    avail = available_host_memory()
    ok = avail is None or need * comm.Get_size() <= 0.8 * avail     # the node's ranks share it
    if not ok and comm.Get_rank() == 0:
        print(f"{scene['grid']['n'][0]}^3 on {comm.Get_size()} rank(s): estimate "
              f"{need / 2**30:.1f} GiB per rank, {avail / 2**30:.1f} GiB available: skipped",
              flush=True)
    return ok, need


def measure_size(n, nsteps, schemes, comm):
    """The rows of ``steps`` for one size (empty where it does not fit here)."""
    from phagompi.core.grid import Grid
    from phagompi.setup.build import build

    scene = bench_scene(n)
    ok, need = fits_here(scene, comm)
    if not ok:
        return []
    t0 = time.perf_counter()
    g = scene["grid"]
    grid = Grid(g["n"], g["dx"], comm=comm)
    counting = grid.comm = CountingComm(comm)     # the plan keeps the real one
    problem = build(scene, comm=comm, grid=grid)
    meter = TransferMeter(grid)
    setup_s = time.perf_counter() - t0
    rows = []
    for scheme in schemes:
        row = time_scheme(problem, meter, counting, scheme, nsteps, comm)
        row.update(n=n, ranks=comm.Get_size(), process_grid=list(grid.process_grid),
                   setup_s=setup_s, estimate_gib=need / 2**30, per_transfer=meter.per_transfer)
        rows.append(row)
        if comm.Get_rank() == 0:
            print(f"{n}^3 {comm.Get_size()} rank(s) {scheme:8s} {1e3 * row['median_s']:9.1f} ms/step "
                  f"(min {1e3 * row['min_s']:.1f}; transposes {1e3 * row['transposes_s']:.1f}) "
                  f"transforms {row['backward']}+{row['forward']} reductions {row['reductions']} "
                  f"sent {row['bytes_sent_max'] / 1e6:.2f} MB", flush=True)
    grid.close()
    return rows


def measure_steps(sizes, steps, schemes, out):
    from mpi4py import MPI

    from phagompi.runs.bench import peak_rss_mb, reset_peak_rss

    comm = MPI.COMM_WORLD
    rows = []
    for n, nsteps in zip(sizes, steps):
        reset_peak_rss()
        new = measure_size(n, nsteps, schemes, comm)
        rss = comm.allreduce(peak_rss_mb(), op=MPI.MAX)
        for row in new:
            row["rss_mb"] = rss
        rows += new
        gc.collect()
    if comm.Get_rank() == 0 and out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(rows, indent=1))


def ping_pong(comm, repeat):
    """Half round trips between ranks 0 and 1 for 8 B to 8 MiB (median of ``repeat``)."""
    import numpy

    rank, rows = comm.Get_rank(), []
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
    return rows


def all_to_all(comm):
    """Alltoall over all ranks for 8 B, 64 KiB and 1 MiB per peer (median of 10)."""
    import numpy
    from mpi4py import MPI

    rows = []
    for per_peer in (8, 65536, 1 << 20):
        send = numpy.zeros(per_peer * comm.Get_size(), dtype=numpy.uint8)
        recv = numpy.empty_like(send)
        times = []
        for _ in range(10):
            comm.Barrier()
            t0 = time.perf_counter()
            comm.Alltoall(send, recv)
            times.append(comm.allreduce(time.perf_counter() - t0, op=MPI.MAX))
        rows.append(dict(kind="alltoall", ranks=comm.Get_size(), bytes_per_peer=per_peer,
                         seconds=statistics.median(times)))
    return rows


def measure_network(out, repeat=50):
    """Ping-pong between ranks 0 and 1 (half round trip) and Alltoall over all ranks, with the
    least-squares line t = latency + bytes / bandwidth through the ping-pong sizes."""
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    rows = ping_pong(comm, repeat) + all_to_all(comm)
    if comm.Get_rank() != 0:
        return
    xs = [r["bytes"] for r in rows if r["kind"] == "pingpong"]
    ys = [r["seconds"] for r in rows if r["kind"] == "pingpong"]
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)
    rows.append(dict(kind="fit", latency_s=ys[0], bandwidth_Bps=1.0 / slope, ranks=comm.Get_size()))
    for r in rows:
        print(r, flush=True)
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(rows, indent=1))


def count_elementwise(n=32):
    """Bytes per grid point that ``backend.evaluate`` reads and writes in one ``adaptive``
    step (both right-hand sides on the separate-passes path, the one the CUDA backend takes,
    and the integrator's stage, corrector and error passes), and in one right-hand side alone;
    float64, the benchmark scene.  The separate passes: the model is built with the compiled
    loops off (``PHAGOMPI_JIT=0``, numexpr's passes: the same texts)."""
    import numpy

    from phagompi.core.grid import Grid
    from phagompi.core.timesteppers import make_integrator
    from phagompi.setup.build import build

    scene = bench_scene(n)
    g = scene["grid"]
    saved = os.environ.get("PHAGOMPI_JIT")
    os.environ["PHAGOMPI_JIT"] = "0"
    try:
        grid = Grid(g["n"], g["dx"])
        problem = build(scene, grid=grid)
    finally:
        if saved is None:
            del os.environ["PHAGOMPI_JIT"]
        else:
            os.environ["PHAGOMPI_JIT"] = saved
    model = problem.model
    integ = make_integrator("adaptive", grid, model.linear_coefficients(), 0.01)
    counting = grid.backend = CountingBackend(grid.backend, n)
    model.nonlinear(problem.state, 0.0)
    rhs, counting.total = counting.total, 0
    integ.step(problem.state, 0.0, model.nonlinear, dt=0.011)
    step = counting.total
    points = float(numpy.prod(grid.shape))
    spec = grid.empty_spectral().nbytes / points
    grid.close()
    return dict(rhs=rhs / points, step=step / points, spectral=spec, n=n)
