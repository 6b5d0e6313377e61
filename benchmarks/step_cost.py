"""Measurements behind benchmarks/step_cost.sh, one per call, one JSON line out.

Written against the API that the frozen base (main c22a6cc) and later trees share, so that the
script runs it under either ``PYTHONPATH``; 1 rank, OMP_NUM_THREADS=1.

  step_cost.py rhs N SCHEME STEPS     ms per right-hand side of the sphere scene (box 102.4 um,
                                      static relaxation 0.1 s) and its FFT floor; ``adaptive``
                                      steps with its controller's dt from 1e-3 s (tol 1e-4)
  step_cost.py run SCHEME DT T_END [warm] [CONSTRAINT]
                                      the demo (dx 0.8, no reference) to T_END: a run's loop
                                      with its callbacks (finite check, observables), ms/RHS,
                                      A per output; ``paper`` with the explicit constraint
                                      unless CONSTRAINT says; ``warm``: the same run made once
                                      before the timed one in the same process (kernels
                                      loaded, imports done: the steady cost a long run sees)
  step_cost.py setup N                set-up of the sphere scene at N^3 (plans, static fields,
                                      model, state) and one ``paper`` step, seconds
  step_cost.py planner N REPS         fwd+bwd ms with FFTW_ESTIMATE and FFTW_MEASURE, planning s
"""

import json
import statistics
import sys
import time

from phagompi.core.grid import Grid
from phagompi.core.timesteppers import make_integrator
from phagompi.runs.bench import count_transforms, sphere_scene, transform_floor
from phagompi.setup.build import build


def _integrator(problem, scheme, dt):
    t, model = problem.scene["time"], problem.model
    return make_integrator(scheme, problem.grid, model.linear_coefficients(), dt, tol=t["tol"],
                           dt_max=t["dt_max"], dt_min=t["dt_min"], norm=model.error_norm)


def rhs(n, scheme, steps):
    scene = sphere_scene(n, scheme)
    scene["model"]["static_relax_time"] = 0.1
    problem = build(scene)
    integ = _integrator(problem, scheme, 1e-3)
    model, grid = problem.model, problem.grid
    nb, nf, state = count_transforms(grid, lambda: integ.step(problem.state, 0.0, model.nonlinear,
                                                                 dt=1e-3).state)
    integ.dt_next = 1e-3
    count = [0]

    def N(s, t):
        count[0] += 1
        return model.nonlinear(s, t)

    t, times = 0.0, []
    for _ in range(steps):
        dt = integ.dt_next if integ.adaptive else 1e-3
        t0 = time.perf_counter()
        r = integ.step(state, t, N, dt=dt)
        times.append(time.perf_counter() - t0)
        if r.accepted:
            state, t = r.state, t + dt
    floor = transform_floor(grid, nb, nf, repeat=5) / integ.stages
    per_rhs = 1e3 * sum(times) / count[0]
    return dict(n=n, scheme=scheme, ms_rhs=per_rhs, floor_rhs=floor, ratio=per_rhs / floor,
                rhs=count[0], dt_last=integ.dt)


def run(scheme, dt, t_end, warm="cold", constraint=None):
    from phagompi.physics.observables import Observables
    from phagompi.setup.scene import load_scene
    from phagompi.simulation.callbacks import standard_simulation

    constraint = constraint or ("explicit" if scheme == "paper" else None)
    sets = ["numerics.reference=none", f"time.t_end={t_end}", f"time.scheme={scheme}",
            f"time.dt={dt}"] + ([f"numerics.constraint={constraint}"] if constraint else [])
    scene = load_scene("demo", sets)
    for _ in range(2 if warm == "warm" else 1):
        problem = build(scene)
        integ = _integrator(problem, scheme, dt)
        sim = standard_simulation(problem, integ, t_end, scene["time"]["output_every"],
                                  Observables(problem, {0: 1.0}))
        t0 = time.perf_counter()
        sim.run()
        wall = time.perf_counter() - t0
    rows = sim.callback("observables").rows
    return dict(scheme=scheme, dt=dt, t_end=t_end, warm=warm, steps=sim.step, rhs=sim.rhs_evaluations,
                wall_s=wall, ms_rhs=1e3 * wall / sim.rhs_evaluations,
                A=[r["A"] for r in rows])


def setup(n):
    t0 = time.perf_counter()
    problem = build(sphere_scene(n, "paper"))
    t_setup = time.perf_counter() - t0
    integ = _integrator(problem, "paper", 1e-3)
    state = integ.step(problem.state, 0.0, problem.model.nonlinear).state     # warm
    t0 = time.perf_counter()
    integ.step(state, 1e-3, problem.model.nonlinear)
    t_step = time.perf_counter() - t0
    return dict(n=n, setup_s=t_setup, step_s=t_step, steps_worth=t_setup / t_step)


def planner(n, reps):
    import numpy

    out = dict(n=n)
    grids = {}
    for p in ("FFTW_ESTIMATE", "FFTW_MEASURE"):
        t0 = time.perf_counter()
        grids[p] = Grid(n, 102.4 / n, planner=p)
        out[f"plan_s_{p[5:].lower()}"] = time.perf_counter() - t0
    times = {p: [] for p in grids}
    for _ in range(reps):                     # alternating
        for p, g in grids.items():
            u = numpy.random.default_rng(0).standard_normal(g.physical.shape)
            u_hat, back = g.zeros_spectral(), g.zeros()
            t0 = time.perf_counter()
            g.forward(u, u_hat)
            g.backward(u_hat, back)
            times[p].append(time.perf_counter() - t0)
    for p, ts in times.items():
        out[f"ms_{p[5:].lower()}"] = 1e3 * statistics.median(ts)
    out["ratio"] = out["ms_measure"] / out["ms_estimate"]
    return out


if __name__ == "__main__":
    what, args = sys.argv[1], sys.argv[2:]
    if what == "rhs":
        r = rhs(int(args[0]), args[1], int(args[2]))
    elif what == "run":
        r = run(args[0], float(args[1]), float(args[2]), *args[3:5])
    elif what == "setup":
        r = setup(int(args[0]))
    elif what == "planner":
        r = planner(int(args[0]), int(args[1]))
    else:
        sys.exit(f"step_cost.py: unknown measurement {what!r}")
    print("RESULT " + json.dumps(r))
