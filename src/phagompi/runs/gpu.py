"""The runs of the single-GPU check (``python -m phagompi.commands.gpucheck``): the same
paper steps on numpy and on cupy, and a GPU step timed against its FFT floor.

Both build the benchmark scene (:func:`~phagompi.runs.bench.sphere_scene`, the built-in
sphere at n^3, box 102.4 um) with the fixed-step ``paper`` scheme.
"""

from __future__ import annotations

import statistics

import numpy

from phagompi.core.timesteppers import make_integrator
from phagompi.physics.observables import Observables
from phagompi.runs.bench import count_transforms, sphere_scene, time_each_step, transform_floor
from phagompi.setup.build import build
from phagompi.simulation.loop import Simulation
from phagompi.simulation.schedules import Schedule


def _problem(n, dtype, backend):
    return build(sphere_scene(n, "paper", dtype, backend))


def compare_backends(n, dtype, steps=10, dt=0.01):
    """Run the same paper steps on numpy and cupy; relative differences of A(t) and fields."""
    runs = {}
    for backend in ("numpy", "cupy"):
        pr = _problem(n, dtype, backend)
        integ = make_integrator("paper", pr.grid, pr.model.linear_coefficients(), dt)
        obs = Observables(pr, {0: 1.0})
        series = []
        sim = Simulation(pr, integ, steps * dt)
        sim.add_callback(Schedule.steps(1), lambda s, o=obs, a=series: a.append(
            o.compute(s.problem.state, s.t)["overlap"]), name="overlap", initial=True)
        sim.run()
        runs[backend] = (pr, numpy.array(series))
    (cpu, a_cpu), (gpu, a_gpu) = runs["numpy"], runs["cupy"]
    a_rel = float(numpy.max(numpy.abs(a_gpu - a_cpu)) / numpy.max(numpy.abs(a_cpu)))
    field_rel = 0.0
    for s_gpu, s_cpu in zip(gpu.state, cpu.state):
        host = gpu.grid.backend.to_host(s_gpu)
        field_rel = max(field_rel, float(numpy.max(numpy.abs(host - s_cpu)) / numpy.max(numpy.abs(s_cpu))))
    return dict(n=n, dtype=dtype, A_rel=a_rel, field_rel=field_rel, steps=steps,
                kernels=gpu.grid.backend.kernels_compiled)


def time_gpu_step(n, dtype, steps=20, dt=1e-3, repeat_floor=5):
    """ms per paper step on the GPU, its FFT floor, and the pool high-water mark (bytes)."""
    import cupy

    pool = cupy.get_default_memory_pool()
    pool.free_all_blocks()
    device = cupy.cuda.Device()
    pr = _problem(n, dtype, "cupy")
    integ = make_integrator("paper", pr.grid, pr.model.linear_coefficients(), dt)
    nb, nf, pr.state = count_transforms(pr.grid, lambda: integ.step(pr.state, 0.0,
                                                                     pr.model.nonlinear).state)
    times = time_each_step(pr, integ, steps + 1, step0=1, sync=device.synchronize)[1:]
    peak = pool.total_bytes()
    pr.state = None
    floor = transform_floor(pr.grid, nb, nf, repeat=repeat_floor, sync=device.synchronize)
    step = 1e3 * statistics.median(times)
    return dict(n=n, dtype=dtype, step_ms=step, floor_ms=floor, ratio=step / floor,
                peak_gb=peak / 1e9, backward=nb, forward=nf)
