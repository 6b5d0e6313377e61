"""Which term limits the step of a run's late phase (issue 24 item 3): from a checkpoint of a
run, step its state with a fixed-step scheme at DT for T s of model time, with scene keys
changed (a term switched off or scaled), and say whether it stays stable:

    .venv/bin/python tools/stability_probe.py RUN CKPT SCHEME DT T [KEY=VALUE ...]
    .venv/bin/python tools/stability_probe.py /tmp/a4r10 ckpt_0000008106.h5 etdrk2 0.3 30 \\
        model.lambda=5

With SCHEME ``adaptive``, DT is its tol: the controller steps (from dt 0.05), stopping at
every whole second for the observables, and one JSON line gives the accepted and rejected
steps and the (t, overlap, P) series, to compare against a run at a finer tol:

    .venv/bin/python tools/stability_probe.py RUN CKPT adaptive 1e-4 25 stab.rho=10

``split.lambda=L`` takes the excluded volume out of the right-hand side (model.lambda 0) and
applies it as the exact pointwise factor exp(-L Phi^2 dt/2) on rho before and after each step
(Strang splitting; observables as of the run's lambda, A_full aside).
``stab.rho=S`` / ``stab.p=S`` move a constant S from the right-hand side into the linear
part of rho / of the three p (L - S, N + S u: a stabilised splitting of the same equation);
``stab.drho=s`` moves a diffusion s Lap rho the same way (L - s k^2, N + s k^2 rho_hat).
One rank.  The state is the checkpoint's (rho and p spectral); the static fields are the
checkpoint's too, so only model parameters that do not shape the bodies may change (lambda,
alpha, beta, kappa, mu, tau, D_rho, D_p, numerics.constraint).  Prints one line: stable (and
how far rho, the overlap and P moved over T) or the model time where rho left [-0.5, 1.5] or
went non-finite.  A change of parameters also moves the steady state: the drift says how far.
"""

import json
import sys
from pathlib import Path

import numpy as np
from mpi4py import MPI

from phagompi.core.timesteppers import make_integrator
from phagompi.io.checkpoint import collective_header, load_arrays
from phagompi.physics.observables import Observables
from phagompi.setup.build import build, make_grid
from phagompi.setup.scene import apply_override, resolve, stored


def stabilised(model, stab):
    """(linear coefficients, right-hand side) with the constant ``stab[name]`` moved from the
    right-hand side into the linear part of each component (rho, or the three p): L - S, N + S u
    (the same equation; a stabilising decay, exact in the exponential factors)."""
    if not stab:
        return model.linear_coefficients(), model.nonlinear
    S = [stab.get(n if n == "rho" else "p", 0.0) for n in model.names]
    sig = [stab.get("drho", 0.0) if n == "rho" else 0.0 for n in model.names]
    linear = [(D + d, c + s) for (D, c), s, d in zip(model.linear_coefficients(), S, sig)]
    grid = model.grid

    def nonlinear(state, t):
        n = model.nonlinear(state, t)
        for arr, u, s, d in zip(n.arrays, state, S, sig):
            if s:
                arr += s * u
            if d:
                arr += (d * grid.k2) * u
        c = n.coupling
        if c is not None:
            n.coupling = c._replace(source=c.source + S[c.index] * (c.excess + model.V0),
                                    target=model.V0)
        return n
    return linear, nonlinear


class Split:
    """Strang splitting of the excluded volume: ``-rho sum_b lam Phi_b^2`` (``lam`` per unit
    of Phi^2, the run's model.lambda; the model itself runs with lambda 0) as the exact
    pointwise factor exp(-lam Phi^2 dt/2) on rho before and after each step of the rest."""

    def __init__(self, grid, problem, lam):
        self.grid = grid
        self.rate = lam * sum(b.Phi ** 2 for b in problem.model.bodies)

    def half(self, state, dt):
        g = self.grid
        rho = g.backward(state[0].copy())
        rho *= np.exp(-0.5 * dt * self.rate)
        return [g.forward(rho)] + list(state[1:])

    def step(self, integ, state, t, nonlinear, dt):
        r = integ.step(self.half(state, dt), t, nonlinear, dt=dt)
        if not r.accepted:
            return r
        return r._replace(state=self.half(r.state, dt))


def controlled(grid, linear, nonlinear, obs, state, t0, tol, t_span, stab, split=None):
    """``adaptive`` at ``tol`` for ``t_span`` s, landing on each whole second after ``t0``."""
    integ = make_integrator("adaptive", grid, linear, 0.05, tol=tol)
    t, mark, series = t0, t0 + 1.0, []
    while t < t0 + t_span - 1e-9:
        dt = min(integ.dt_next, mark - t)
        r = (integ.step(state, t, nonlinear, dt=dt) if split is None
             else split.step(integ, state, t, nonlinear, dt))
        if r.accepted:
            state, t = r.state, (mark if dt == mark - t else t + dt)
            if t == mark:
                o = obs.compute(state, t)
                series.append((t, o["overlap"], o["P"]))
                mark += 1.0
    print(json.dumps(dict(tol=tol, stab=stab, accepted=integ.accepted, rejected=integ.rejected,
                          series=series)), flush=True)
    return 0


def main(run, ckpt, scheme, dt, t_span, sets):
    comm = MPI.COMM_SELF
    stab = {k[5:]: float(v) for k, v in (x.split("=", 1) for x in sets if x.startswith("stab."))}
    split_lam = [float(x.split("=", 1)[1]) for x in sets if x.startswith("split.lambda=")]
    sets = [x for x in sets if not x.startswith(("stab.", "split."))]
    if split_lam:
        sets.append("model.lambda=0")
    run = Path(run)
    path = run / "checkpoints" / ckpt
    header = collective_header(path, comm)
    raw = stored(json.loads(header["scene"]))
    raw = {k: v for k, v in raw.items() if k != "origin"}
    for item in sets:
        apply_override(raw, item)
    scene = resolve(raw)
    grid = make_grid(scene, comm)
    names, bodies = json.loads(header["fields"]), json.loads(header["bodies"])
    state, static = load_arrays(path, grid, names, bodies)
    problem = build(scene, grid=grid, V0=float(header["V0"]), static=static)
    model = problem.model
    obs = Observables(problem, {0: 1.0})
    first = obs.compute(state, float(header["t"]))
    linear, nonlinear = stabilised(model, stab)
    split = Split(grid, problem, split_lam[0]) if split_lam else None
    if scheme == "adaptive":
        return controlled(grid, linear, nonlinear, obs, state, float(header["t"]), dt, t_span,
                          stab, split)
    integ = make_integrator(scheme, grid, linear, dt)
    t0 = t = float(header["t"])
    steps = int(round(t_span / dt))
    for k in range(steps):
        state = (integ.step(state, t, nonlinear).state if split is None
                 else split.step(integ, state, t, nonlinear, dt).state)
        t = t0 + (k + 1) * dt
        rho = grid.backward(state[0])
        lo, hi = grid.min(rho), grid.max(rho)
        if not (np.isfinite(lo) and np.isfinite(hi)) or lo < -0.5 or hi > 1.5:
            print(f"UNSTABLE {scheme} dt {dt:g} {' '.join(sets)}: rho left [-0.5, 1.5] at "
                  f"t = {t - t0:.4g} s after the checkpoint (step {k + 1}; min {lo:.3g}, max "
                  f"{hi:.3g})", flush=True)
            return 3
    last = obs.compute(state, t)
    print(f"stable {scheme} dt {dt:g} {' '.join(sets)}: {steps} steps, {t_span:g} s; overlap "
          f"{first['overlap']:.3f} -> {last['overlap']:.3f}, P {first['P']:.4f} -> "
          f"{last['P']:.4f}, rho in [{last['rho_min']:.3f}, {last['rho_max']:.3f}]", flush=True)
    return 0


if __name__ == "__main__":
    a = sys.argv[1:]
    if len(a) < 5:
        sys.exit(__doc__)
    sys.exit(main(a[0], a[1], a[2], float(a[3]), float(a[4]), a[5:]))
