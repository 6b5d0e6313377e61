"""Particles presented during a run (``appear_time > 0``): placed against the cell as it is then.

:func:`present_particles` is the action the time loop calls at the appear times (a before-step
callback, see :func:`phagompi.simulation.callbacks.add_standard_callbacks`): each particle due is
placed along its direction against the cell's current extent, its static fields relaxed (or
taken from a checkpoint, ``problem.static``), and switched on in the model.
"""

from __future__ import annotations

from phagompi.physics.geometry import direction
from phagompi.setup.build import cell_center_of, make_particle_body, measure_extent

APPEAR_TOL = 1e-12   # s: a particle whose appear_time is this close above t is due


def present_particles(problem, t, log=None):
    """Present every pending particle of ``problem`` with appear_time <= t; activate the model."""
    log = log or (lambda *a: None)
    pr, grid = problem, problem.grid
    due = [i for i in pr.pending if pr.scene["particles"][i]["appear_time"] <= t + APPEAR_TOL]
    for i in due:
        p = pr.scene["particles"][i]
        e = direction(p["theta"], p["phi"])
        rho = grid.backward(pr.state[0])
        com, reach = measure_extent(grid, rho, e, radius=p["radius"],
                                    ref=cell_center_of(pr.scene, grid))
        body = make_particle_body(pr.scene, grid, pr.ops, i, com, lambda _e, r=reach: r, pr.static)
        pr.model.add_body(body)
        pr.pending.remove(i)
        log(f"t = {t:g} s: particle {i} presented at {[round(c, 2) for c in p['center']]} um")
    pr.model.activate(t)
    return due


def appear_times(problem):
    """The appear times of the particles still pending."""
    return sorted(problem.scene["particles"][i]["appear_time"] for i in problem.pending)
