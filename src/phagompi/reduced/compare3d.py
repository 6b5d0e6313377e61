"""The reduced model against the full 3D model with the same epsilon-modified fields.

The 3D run solves eqs. (1)-(2) as appendix B assumes: lambda = 0, no -Phi^2 p term, and the
Gaussian static fields of eqs. (Phi)-(Psi) in unscaled units,

    Phi = exp(-eps^2 (|r - c| - r_b)^2 / D_rho),   Psi = exp(-eps^2 (|r - c| - r_b)^2 / (tau D_p)),

with the cell (radius R0 / eps) centred at the origin of the reduced model and the bead
(radius r_b = r0 / eps) touching it at c = (R0 + r0) / eps z^.  The projector normal is the bead's
radial unit vector (r - c) / |r - c| (as in the derivation: the Gaussian's own gradient vanishes
on the bead surface).  Parameters map by appendix B's scaling: alpha = eps alpha~,
mu = 3 eps^4 mu~ / (4 pi), beta, kappa, D_rho, D_p, tau unchanged, t = t~ / eps^2, lengths
r = R / eps.  The interface R3(theta) is read along rays from the cell centre (first crossing
of rho = 1/2, averaged over azimuths) and compared with R(theta, t~) at the same scaled times.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
from mpi4py import MPI

from phagompi.core.grid import Grid
from phagompi.physics.model import Body, Parameters, PhagocytosisModel
from phagompi.core.operators import Operators
from phagompi.physics.static_fields import tanh_sphere
from phagompi.core.timesteppers import make_integrator
from phagompi.simulation.loop import Simulation
from phagompi.simulation.schedules import TIMES_TOL, Schedule
from phagompi.simulation.signals import stop_if_signalled


def build_3d(scene, epsilon, dx, comm=None, dtype="float64", quasi_static_p=True):
    """Grid, model and initial state of the 3D counterpart of a reduced scene."""
    g, m = scene["geometry"], scene["model"]
    Rc, rb = g["R0"] / epsilon, g["r0"] / epsilon
    margin = 3.0 * math.sqrt(8.0 * m["D_rho"]) + 2.0
    # room for the cell below and the bead (and a cup around it) above
    half_x = Rc + margin
    z_lo, z_hi = -(Rc + margin), Rc + 2.0 * rb + margin
    n_x = 2 * math.ceil(half_x / dx)
    n_z = 2 * math.ceil((z_hi - z_lo) / (2.0 * dx))
    grid = Grid([n_x, n_x, n_z], dx, comm=comm, dtype=dtype)
    ops = Operators(grid)
    center = np.array([0.5 * n_x * dx, 0.5 * n_x * dx, -z_lo])
    bead_c = center + np.array([0.0, 0.0, Rc + rb])
    xp = grid.xp
    ox, oy, oz = grid.offsets(bead_c)
    dist = xp.sqrt(ox * ox + oy * oy + oz * oz)
    d2 = (epsilon * (dist - rb)) ** 2
    Phi = xp.exp(-d2 / m["D_rho"])
    Psi = xp.exp(-d2 / (m["tau"] * m["D_p"]))
    inv = 1.0 / xp.sqrt(dist * dist + (0.5 * dx) ** 2)
    normal = (ox * inv, oy * inv, oz * inv)
    body = Body(name="bead", kind="particle", Phi=Phi, Psi=Psi, kappa=m["kappa"], beta=m["beta"],
                lam=0.0, normal=normal, actin_sink=False)
    params = Parameters(alpha=epsilon * m["alpha_tilde"],
                        mu=3.0 * epsilon ** 4 * m["mu_tilde"] / (4.0 * math.pi),
                        D_rho=m["D_rho"], D_p=m["D_p"], tau=m["tau"])
    rho = tanh_sphere(grid, center, Rc, m["D_rho"])
    V0 = 4.0 * math.pi * Rc ** 3 / 3.0      # the reduced model's V0 = R0^3, unscaled
    model = PhagocytosisModel(grid, ops, params, [body], V0)
    state = [grid.forward(rho)] + [grid.zeros_spectral() for _ in range(3)]
    if quasi_static_p:
        # the reduced model's actin is slaved to the interface: start from the steady
        # (D_p Lap - 1/tau) p = beta Psi P(grad rho) of the initial cell instead of p = 0
        _, grad_rho, p = model.fields(state)
        src = model.actin_source_and_sink(grad_rho, p)
        state[1:] = [ops.helmholtz_solve(grid.forward(c), 1.0 / m["tau"], m["D_p"]) for c in src]
    return grid, model, state, center


def interface_radius(rho, dx, center, theta, n_phi=8, r_max=None):
    """R3(theta): distance from ``center`` of the first rho = 1/2 crossing along each ray
    (rho a global [x, y, z] array), averaged over ``n_phi`` azimuths; cubic interpolation."""
    from scipy.ndimage import map_coordinates
    r_max = r_max or 0.5 * min(rho.shape) * dx
    s = np.arange(0.0, 1.6 * r_max, 0.25 * dx)
    out = np.zeros((n_phi, theta.size))
    for k, ph in enumerate(np.linspace(0, 2 * np.pi, n_phi, endpoint=False)):
        dirs = np.stack([np.sin(theta) * np.cos(ph), np.sin(theta) * np.sin(ph), np.cos(theta)], 1)
        pts = center[None, None, :] + s[None, :, None] * dirs[:, None, :]
        vals = map_coordinates(rho, (pts / dx).reshape(-1, 3).T, order=3, mode="wrap")
        vals = vals.reshape(theta.size, s.size)
        for j in range(theta.size):
            below = np.nonzero(vals[j] < 0.5)[0]
            i = below[0]
            f0, f1 = vals[j, i - 1], vals[j, i]
            out[k, j] = s[i - 1] + (f0 - 0.5) / (f0 - f1) * (s[i] - s[i - 1])
    return out.mean(axis=0)


def compare(scene, epsilon, dx, dt, times, comm=None, log=print, result=None, quasi_static_p=True,
            signals=None):
    """Run both models to the scaled ``times``; rows of (t~, chi_reduced, chi_3d, max|dR|, ...).
    ``signals`` (a SignalFlag): a signal stops the 3D run after its step (Interrupted)."""
    from phagompi.reduced.run import solve_scene
    comm = comm or MPI.COMM_WORLD
    if result is None:
        result = solve_scene(scene)
    grid, model, state, center = build_3d(scene, epsilon, dx, comm, quasi_static_p=quasi_static_p)
    stop_if_signalled(signals, comm)
    integ = make_integrator("etdrk2", grid, model.linear_coefficients(), dt)
    theta = np.linspace(0.0, 0.5 * np.pi, 361)
    rows, shapes = [], []
    targets = sorted(tt / epsilon ** 2 for tt in times)
    pending = sorted(times)

    def sample(sim):
        """The rows of every scaled time reached by this step."""
        while pending and pending[0] / epsilon ** 2 <= sim.t + TIMES_TOL:
            compare_at(sim, pending.pop(0))

    def compare_at(sim, tt):
        rho = grid.gather(grid.backward(sim.problem.state[0]), layout=grid.physical)
        if comm.Get_rank() == 0:
            R3 = epsilon * interface_radius(rho, dx, center, theta)
            Rr = result.model.basis.evaluate(result.dense(tt) if tt <= result.t_stop else
                                             result.R[-1], theta)
            chi3 = _chi(result, R3, theta)
            chir = _chi(result, Rr, theta)
            rows.append({"t_scaled": tt, "t_3d": sim.t, "steps": sim.step, "chi_reduced_deg": chir,
                         "chi_3d_deg": chi3, "max_abs_dR": float(np.max(np.abs(R3 - Rr))),
                         "dR_at_pole": float(R3[0] - Rr[0]), "R3_max": float(R3.max()),
                         "Rr_max": float(Rr.max())})
            shapes.append((tt, Rr, R3))
            log(f"  t~ {tt:.3g} (3D t = {sim.t:.4g}, {sim.step} steps): chi reduced {chir:.1f} deg, "
                f"3D {chi3:.1f} deg, max|dR| {rows[-1]['max_abs_dR']:.3f}")

    # the first step at or past each target time (as the scaled times need not be multiples)
    steps = 0
    while steps * dt < targets[-1] - TIMES_TOL:
        steps += 1
    state_problem = SimpleNamespace(grid=grid, model=model, state=state)
    sim = Simulation(state_problem, integ, max(steps, 1) * dt, signals=signals)
    sim.add_callback(Schedule.times(targets), sample, name="compare",
                     initial=targets[0] <= TIMES_TOL)
    if steps:
        sim.run()
    else:
        sample(sim)
    return rows, theta, shapes


def _chi(result, R, theta):
    """Engulfed angle (deg) of a meridian R(theta) on [0, pi/2], the reduced model's criterion."""
    m = result.model
    G, _, _ = m.bead(R, theta)
    inside = G <= math.sqrt(m.p.D_rho * math.log(2.0))
    if not inside[0]:
        return 0.0
    last = int(np.argmin(inside)) - 1 if not inside.all() else theta.size - 1
    return math.degrees(float(m.bead.engulfed_angle(R[: last + 1], theta[: last + 1]).max()))


def write_outputs(out, rows, theta, shapes, result, epsilon):
    """compare.csv (one row per time) and compare-sections.png (both meridians per time)."""
    import csv
    from pathlib import Path
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "compare.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    from phagompi.reduced.figures import bead_circle, pyplot
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.2, 5.2), constrained_layout=True)
    cmap = plt.get_cmap("viridis")
    for i, (tt, Rr, R3) in enumerate(shapes):
        c = cmap(i / max(1, len(shapes) - 1) * 0.85)
        ax.plot(Rr * np.sin(theta), Rr * np.cos(theta), color=c, lw=1.6, label=f"reduced, t~ = {tt:.3g}")
        ax.plot(R3 * np.sin(theta), R3 * np.cos(theta), color=c, lw=1.2, ls="--",
                label=f"3D, t = {tt / epsilon ** 2:.3g} s")
    bx, bz = bead_circle(result)
    ax.fill(bx, bz, color="tab:green", alpha=0.6, lw=0)
    ax.set_aspect("equal")
    ax.set_xlim(0, None)
    ax.set_xlabel("x (scaled length)")
    ax.set_ylabel("z (scaled length)")
    ax.set_title(f"reduced model vs 3D model, eps = {epsilon:g}")
    ax.legend(fontsize=7, loc="lower left")
    fig.savefig(out / "compare-sections.png", dpi=150)
    plt.close(fig)
    return out / "compare.csv", out / "compare-sections.png"
