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
SCHEME ``sbdf2-drift`` (the experiment behind ``time.scheme = "sbdf2"``, which is the code's own
version: phagompi.core.sbdf2; ``imex-drift``: first order) treats rho's drift and excluded volume
implicitly, -(alpha p + sum_b kappa_b grad Phi_b) . grad rho - rho lamPhi2 with p extrapolated,
by GMRES preconditioned with the diffusion solve (:class:`ImplicitDrift`; the rest of the
model explicit, the volume constraint implicit in the same solve: a rank-one term of the
operator); ``gmres=R`` sets the factor by which the solve reduces the residual of the
extrapolated guess (default 1e-3; 1e-2 with ``sbdf2-adaptive``); it also prints the
matrix-vector products.
CKPT ``start:ckpt_<step>.h5`` starts from the run's t = 0 state (built again from that
checkpoint's scene, static fields and V0) instead.  SCHEME ``sbdf2-adaptive`` (DT: its tol)
controls the step of ``sbdf2-drift`` (:func:`controlled_imex`) and prints a JSON line as
``adaptive`` does.  SCHEME ``cost`` (DT: repetitions) times a right-hand side against a
GMRES product of ``sbdf2-drift``, alternating (:func:`product_cost`).
One rank.  The state is the checkpoint's (rho and p spectral); the static fields are the
checkpoint's too, so only model parameters that do not shape the bodies may change (lambda,
alpha, beta, kappa, mu, tau, D_rho, D_p, numerics.constraint).  Prints one line: stable (and
how far rho, the overlap and P moved over T) or the model time where rho left [-0.5, 1.5] or
went non-finite.  A change of parameters also moves the steady state: the drift says how far.
"""

import json
import sys
import time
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


class ImplicitDrift:
    """SBDF2 (2nd order; ``order=1``: IMEX Euler) with the drift and the excluded volume of rho
    implicit (item 3's experiment: does an implicit drift lift the late step's limit, and at
    what cost?).  For rho, with c = 2 dt / 3 and E = N - J_v(rho) the explicit rest:

        (1 + c D_rho k^2) rho' - c J_v*(rho') + c mu w* (Int rho' - V0)
            = (4 rho - rho_old) / 3 + c (2 E - E_old),
        J_v(u) = -(alpha p + a) . grad u - lamPhi2 u,  v* from 2 p - p_old, w* = 2 w - w_old,

    solved for x = (1 + c D k^2) rho' in physical space by GMRES (right-preconditioned by the
    exact diffusion solve; each product: 1 forward and 4 backward transforms).  p: the same
    SBDF2 with its linear part D_p Lap - 1/tau implicit and the rest explicit."""

    def __init__(self, grid, model, dt, rtol=1e-3, order=2):
        from scipy.sparse.linalg import LinearOperator, gmres
        self.g, self.m, self.dt, self.rtol, self.order = grid, model, dt, rtol, order
        self._gmres, self._op = gmres, LinearOperator
        v = model._variables
        self.a = [v.get(f"a{c}") for c in "xyz"]
        self.lam = v.get("lamPhi2")
        self.alpha = model.params.alpha
        self.lin = model.linear_coefficients()
        self.old = None          # (state, E, v, mu w, h) of the step before
        self._here = None        # (state, what a step from it needs)
        self.products = 0
        self._u, self._grad = grid.empty(), tuple(grid.empty() for _ in range(3))

    def velocity(self, state):
        """v = alpha p + a on the physical grid (p from its spectral coefficients)."""
        g = self.g
        p = [g.backward(s) for s in state[1:4]]        # the grid keeps its inputs
        return [self.alpha * pc + (ac if ac is not None else 0.0) for pc, ac in zip(p, self.a)]

    def drift(self, u_hat, vel):
        """-v . grad u - lamPhi2 u, physical (u and grad u in one pass, into held arrays)."""
        u, gr = self.m.ops.values_and_gradient(u_hat, self._u, self._grad)
        out = -(vel[0] * gr[0] + vel[1] * gr[1] + vel[2] * gr[2])
        if self.lam is not None:
            out -= self.lam * u
        return out

    def _at(self, state, t):
        """What a step from ``state`` needs of it, made once (a rejected step retries it):
        the explicit rest E = N - J_v(rho), v, and the constraint's mu w (physical)."""
        if self._here is not None and self._here[0] is state:
            return self._here[1]
        g = self.g
        rhs = self.m.nonlinear(state, t)
        N, cp = rhs.arrays, rhs.coupling
        vel = self.velocity(state)
        E = [N[0] - g.forward(self.drift(state[0], vel))] + list(N[1:])
        w = None if cp is None else cp.gain * g.backward(cp.w)
        self._here = (state, (E, vel, w))
        return self._here[1]

    def step(self, state, t, h=None):
        """One step of size ``h`` (default: the fixed dt) from ``state``; ``accept`` it to go on
        (variable-step SBDF2: omega = h / h_old)."""
        g, h = self.g, (self.dt if h is None else h)
        E, vel, w = self._at(state, t)
        first = self.old is None or self.order == 1
        if first:
            gam, base, rest, vstar, wstar = 1.0, [s.copy() for s in state], E, vel, w
        else:
            so, Eo, vo, wo, ho = self.old
            om = h / ho
            gam = (1 + 2 * om) / (1 + om)
            base = [((1 + om) * s - om * om / (1 + om) * o) / gam for s, o in zip(state, so)]
            rest = [(1 + om) * e - om * eo for e, eo in zip(E, Eo)]
            vstar = [(1 + om) * a - om * b for a, b in zip(vel, vo)]
            wstar = None if w is None else (1 + om) * w - om * wo
        c = h / gam
        new = []
        for k, ((D, cc), b, r) in enumerate(zip(self.lin, base, rest)):
            if k > 0:
                new.append((b + c * r) / (1 + c * (D * g.k2 + cc)))
        pre = 1.0 + c * self.lin[0][0] * g.k2
        # the volume constraint (implicit): + c mu w* (Int rho' - V0); the preconditioner
        # keeps the mean, so Int rho' = Int x
        cw = None if wstar is None else c * wstar
        b_phys = g.backward(base[0] + c * rest[0], overwrite_input=True)
        if cw is not None:
            b_phys += cw * self.m.V0
        shape = b_phys.shape

        def apply(x):
            return self.product(x.reshape(shape), pre, c, vstar, cw).ravel()

        guess = state[0] if first else (1 + h / self.old[4]) * state[0] - h / self.old[4] * \
            self.old[0][0]
        guess = g.backward(pre * guess, overwrite_input=True)
        # the correction to the extrapolated guess, its residual reduced by rtol
        n = b_phys.size
        r0 = b_phys.ravel() - apply(guess.ravel())
        A = self._op((n, n), matvec=apply, dtype=float)
        dx, info = self._gmres(A, r0, rtol=self.rtol, restart=40, maxiter=20)
        if info != 0:
            raise RuntimeError(f"GMRES did not converge (info {info})")
        x = guess.ravel() + dx
        return [g.forward(x.reshape(shape)) / pre] + new

    def product(self, x, pre, c, vstar, cw):
        """The solve's operator on x: x - c J_v*(P^-1 x) [+ cw Int x], P = 1 + c D k^2."""
        self.products += 1
        g = self.g
        out = x - c * self.drift(g.forward(x) / pre, vstar)
        if cw is not None:
            out += cw * g.integral(x)
        return out

    def accept(self, state, h=None):
        """``state`` (the one the last step started from) becomes the step before."""
        E, vel, w = self._at(state, None)
        self.old = (state, E, vel, w, self.dt if h is None else h)

    def estimate(self, new, h, past):
        """The step's error, Milne's way: (2/11) |new - the quadratic extrapolation of the
        last three accepted states ``past`` = [(t, state), ...] to t + h| (the constant-step
        ratio of SBDF2's error constant to the extrapolation's), by the model's norm."""
        (t0, u0), (t1, u1), (t2, u2) = past[-3:]
        t = t2 + h
        l0 = (t - t1) * (t - t2) / ((t0 - t1) * (t0 - t2))
        l1 = (t - t0) * (t - t2) / ((t1 - t0) * (t1 - t2))
        l2 = (t - t0) * (t - t1) / ((t2 - t0) * (t2 - t1))
        diffs = [(2 / 11) * (a - (l0 * x + l1 * y + l2 * z)) for a, x, y, z in zip(new, u0, u1, u2)]
        return self.m.error_norm(self.g, diffs, new)


def product_cost(grid, model, state, t, reps):
    """Median ms of one right-hand side and of one GMRES product of ``sbdf2-drift`` (the
    product as :meth:`ImplicitDrift.step` makes it, at dt 0.5), alternating, ``reps`` each."""
    imex = ImplicitDrift(grid, model, 0.5)
    vel = imex.velocity(state)
    pre = 1.0 + (0.5 / 1.5) * model.linear_coefficients()[0][0] * grid.k2
    x = grid.backward(pre * state[0], overwrite_input=True)
    # the same product with held arrays and one compiled pass (what an integrator could do)
    be, held = grid.backend, [grid.empty() for _ in range(6)]
    y_held = grid.empty_spectral()
    names = {"vx": vel[0], "vy": vel[1], "vz": vel[2], "u": held[0], "gx": held[1],
             "gy": held[2], "gz": held[3], "x": x, "lam": imex.lam, "c": 0.5 / 1.5}
    text = "x + c * (vx * gx + vy * gy + vz * gz + lam * u)"
    times = {"rhs": [], "product": [], "product_fused": []}
    for k in range(reps + 2):
        tic = time.perf_counter()
        model.nonlinear(state, t)
        a = time.perf_counter()
        out = imex.product(x, pre, 0.5 / 1.5, vel, x)       # x standing in for c mu w
        b = time.perf_counter()
        held[4][...] = x
        grid.forward(held[4], y_held, overwrite_input=True)
        np.divide(y_held, pre, out=y_held)
        model.ops.values_and_gradient(y_held, held[0], held[1:4])
        be.evaluate(text, names, out=held[5])
        held[5] += grid.integral(x) * x
        d = time.perf_counter()
        if k >= 2:                  # the first two load kernels
            times["rhs"].append(a - tic)
            times["product"].append(b - a)
            times["product_fused"].append(d - b)
    same = float(np.abs(held[5] - out).max() / np.abs(out).max())
    med = {k: 1e3 * float(np.median(v)) for k, v in times.items()}
    print(json.dumps(dict(reps=reps, ms=med, product_per_rhs=med["product"] / med["rhs"],
                          fused_per_rhs=med["product_fused"] / med["rhs"],
                          fused_vs_numpy_max_rel_diff=same)), flush=True)
    return 0


def controlled_imex(grid, model, obs, state, t0, tol, t_span, rtol):
    """``sbdf2-drift`` with its step controlled (:meth:`ImplicitDrift.estimate` against tol,
    h scaled by 0.9 (tol/err)^(1/3) within [0.2, 2]), from h 0.01, the first two steps taken
    without an estimate; steps stretched to land on each whole second after ``t0``."""
    imex = ImplicitDrift(grid, model, 0.01, rtol)
    t, mark, series, past = t0, t0 + 1.0, [], [(t0, state)]
    h, accepted, rejected, wall, sizes = 0.01, 0, 0, time.perf_counter(), []
    while t < t0 + t_span - 1e-9:
        k = max(1, int(np.ceil((mark - t) / h - 1e-9)))
        step = (mark - t) / k
        new = imex.step(state, t, step)
        err = imex.estimate(new, step, past) / tol if len(past) >= 3 else 0.0
        factor = min(2.0, max(0.2, 0.9 * err ** (-1 / 3))) if err > 0 else 2.0
        if err > 1.0:
            rejected += 1
            h = step * factor
            continue
        imex.accept(state, step)
        sizes.append(step)
        state, t, accepted = new, (mark if k == 1 else t + step), accepted + 1
        past = (past + [(t, state)])[-3:]
        h = step * factor if len(past) >= 3 else step
        if t == mark:
            o = obs.compute(state, t)
            series.append((t, o["overlap"], o["P"]))
            mark += 1.0
    print(json.dumps(dict(scheme="sbdf2-drift", tol=tol, accepted=accepted, rejected=rejected,
                          products=imex.products, wall=time.perf_counter() - wall,
                          h_quantiles=[float(q) for q in np.quantile(sizes, [0, .1, .5, .9, 1])],
                          s_at_1s_cap=float(sum(x for x in sizes if x > 1 - 1e-9)),
                          series=series)), flush=True)
    return 0


def controlled(grid, linear, nonlinear, obs, state, t0, tol, t_span, stab, split=None):
    """``adaptive`` at ``tol`` for ``t_span`` s, landing on each whole second after ``t0``."""
    integ = make_integrator("adaptive", grid, linear, 0.05, tol=tol)
    t, mark, series = t0, t0 + 1.0, []
    trials, wall, t_obs = 0, None, 0.0
    while t < t0 + t_span - 1e-9:
        trials += 1
        if trials == 6:                     # the first 5 trial steps compile kernels
            wall, t_obs = time.perf_counter(), 0.0
        dt = min(integ.dt_next, mark - t)
        r = (integ.step(state, t, nonlinear, dt=dt) if split is None
             else split.step(integ, state, t, nonlinear, dt))
        if r.accepted:
            state, t = r.state, (mark if dt == mark - t else t + dt)
            if t == mark:
                tic = time.perf_counter()
                o = obs.compute(state, t)
                series.append((t, o["overlap"], o["P"]))
                mark += 1.0
                t_obs += time.perf_counter() - tic
    wall = None if wall is None else time.perf_counter() - wall - t_obs
    print(json.dumps(dict(tol=tol, stab=stab, accepted=integ.accepted, rejected=integ.rejected,
                          wall_after_5_trials=wall,
                          ms_per_trial=None if wall is None else 1e3 * wall / (trials - 5),
                          series=series)),
          flush=True)
    return 0


def main(run, ckpt, scheme, dt, t_span, sets):
    comm = MPI.COMM_SELF
    stab = {k[5:]: float(v) for k, v in (x.split("=", 1) for x in sets if x.startswith("stab."))}
    split_lam = [float(x.split("=", 1)[1]) for x in sets if x.startswith("split.lambda=")]
    gm = [x.split("=", 1)[1] for x in sets if x.startswith("gmres=")]
    sets = [x for x in sets if not x.startswith(("stab.", "split.", "gmres="))]
    if split_lam:
        sets.append("model.lambda=0")
    fresh = ckpt.startswith("start:")      # the run's t = 0 state, its scene and bodies
    run, ckpt = Path(run), ckpt.removeprefix("start:")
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
    t_start = 0.0 if fresh else float(header["t"])
    if fresh:
        state = problem.state
    model = problem.model
    obs = Observables(problem, {0: 1.0})
    first = obs.compute(state, t_start)
    linear, nonlinear = stabilised(model, stab)
    split = Split(grid, problem, split_lam[0]) if split_lam else None
    if scheme == "adaptive":
        return controlled(grid, linear, nonlinear, obs, state, t_start, dt, t_span,
                          stab, split)
    if scheme == "cost":        # a GMRES product against a right-hand side, DT: repetitions
        return product_cost(grid, model, state, t_start, int(dt))
    if scheme == "sbdf2-adaptive":
        return controlled_imex(grid, model, obs, state, t_start, dt, t_span,
                               float(gm[0]) if gm else 1e-2)
    imex = None
    if scheme in ("sbdf2-drift", "imex-drift"):
        imex = ImplicitDrift(grid, model, dt, float(gm[0]) if gm else 1e-3,
                             order=2 if scheme == "sbdf2-drift" else 1)
    else:
        integ = make_integrator(scheme, grid, linear, dt)
    t0 = t = t_start
    steps = int(round(t_span / dt))
    wall = time.perf_counter()
    series, skip, t_obs = [], min(5, steps // 4), 0.0    # the first steps compile kernels
    for k in range(steps):
        if k == skip:
            wall = time.perf_counter()
        if imex is not None:
            state, start = imex.step(state, t), state
            imex.accept(start)
        else:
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
        if abs(t - round(t)) < 1e-9 and round(t) > round(t0):
            tic = time.perf_counter()
            o = obs.compute(state, t)
            series.append((round(t, 9), o["overlap"], o["P"]))
            t_obs += time.perf_counter() - tic if k >= skip else 0.0
    wall = time.perf_counter() - wall - t_obs
    last = obs.compute(state, t)
    print(f"{steps - skip} steps after the first {skip} in {wall:.1f} s "
          f"({1e3 * wall / (steps - skip):.1f} ms a step, observables left out)", flush=True)
    if imex is not None:
        print(f"GMRES: {imex.products} products in {steps} steps ({imex.products / steps:.1f} a "
              f"step, rtol {imex.rtol:g})", flush=True)
    print(json.dumps(dict(scheme=scheme, dt=dt, steps=steps, series=series)), flush=True)
    print(f"stable {scheme} dt {dt:g} {' '.join(sets)}: {steps} steps, {t_span:g} s; overlap "
          f"{first['overlap']:.3f} -> {last['overlap']:.3f}, P {first['P']:.4f} -> "
          f"{last['P']:.4f}, rho in [{last['rho_min']:.3f}, {last['rho_max']:.3f}]", flush=True)
    return 0


if __name__ == "__main__":
    a = sys.argv[1:]
    if len(a) < 5:
        sys.exit(__doc__)
    sys.exit(main(a[0], a[1], a[2], float(a[3]), float(a[4]), a[5:]))
