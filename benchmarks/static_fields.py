"""The static fields of numerics.static_init smooth and pixel at dx 0.8 (docs/model.md).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/static_fields.py volume   # Int Phi vs the body
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/static_fields.py probe    # place on the grid

``volume``: Int Phi of r_p 3, 5, 10 and the Fig. 3 spheroids (48^3, dx 0.8, centre
[19.23, 19.41, 19.57]) against the continuum body's volume.  ``probe``: J = Int Phi rho of an
r_p 3 bead and a tanh sphere (radius 5, width 1) whose surface passes through the bead centre,
both moved by 0, 0.2, 0.3, 0.4, 0.5 dx along (0.1, 0.2, 1): the spread of J, for pixel and for
smooth at several heat-kernel factors (SMOOTH_EPS), against smooth at dx 0.2.
"""

import sys

import numpy

from phagompi.core.grid import Grid
from phagompi.core.operators import Operators
from phagompi.physics import static_fields
from phagompi.physics.geometry import Sphere, particle_shape, place_particle
from phagompi.physics.static_fields import relax_indicator, smooth_field, tanh_sphere
from phagompi.setup.scene import load_scene
from phagompi.setup.static_cache import static_field

BODIES = [("sphere", ["particles.0.radius=3"]), ("sphere", ["particles.0.radius=5"]),
          ("sphere", ["particles.0.radius=10"]), ("prolate-tip", []), ("prolate-side", []),
          ("oblate-bottom", []), ("oblate-rim", []), ("spherocylinder", [])]


def volume():
    grid = Grid(48, 0.8)
    ops = Operators(grid)
    for source, sets in BODIES:
        for init in ("smooth", "pixel"):
            scene = load_scene(source, sets + [f"numerics.static_init={init}"])
            p = dict(scene["particles"][0])
            place_particle(p, [0.0, 0.0, 0.0], lambda e: 14.0)
            shape = particle_shape(p, numpy.array([19.23, 19.41, 19.57]))
            phi = static_field(scene, grid, ops, shape, scene["model"]["D_phi"])
            v = grid.integral(phi)
            print(f"{source:14s} {' '.join(sets):22s} {init:6s} body {shape.volume:10.4f} "
                  f"Int Phi {v:10.4f} relative {v / shape.volume - 1:+.2e} max {grid.max(phi):.4f}")


def _probe(dx, init, move, eps=None, L=25.6):
    n = int(round(L / dx))
    grid = Grid(n, dx)
    ops = Operators(grid)
    c = numpy.full(3, 0.5 * L) + numpy.array([0.1, 0.2, 1.0]) * move * dx
    bead = Sphere(c, 3.0)
    if init == "pixel":
        phi = relax_indicator(grid, ops, bead.inside(*grid.offsets(c)), 0.5, 2.0, 0.01)
    else:
        static_fields.SMOOTH_EPS = eps
        phi = smooth_field(grid, ops, bead, 0.5, 2.0, 0.01)
    rho = tanh_sphere(grid, c + numpy.array([0.0, 0.0, -5.0]), 5.0, 0.125)
    return grid.integral(phi * rho)


def probe():
    moves = (0.0, 0.2, 0.3, 0.4, 0.5)
    for dx, cases in ((0.8, [("pixel", None), ("smooth", 1e-6), ("smooth", 1e-2),
                             ("smooth", 0.3), ("smooth", 1.0)]),
                      (0.4, [("pixel", None), ("smooth", 0.3)])):
        for init, eps in cases:
            j = numpy.array([_probe(dx, init, m, eps) for m in moves])
            print(f"dx {dx} {init:6s} eps {eps}: J {j.mean():.5f} spread "
                  f"{(j.max() - j.min()) / j.mean():.2e}")
    for eps in (1e-6, 0.3):
        print(f"dx 0.2 smooth eps {eps}: J {_probe(0.2, 'smooth', 0.0, eps):.5f}")


if __name__ == "__main__":
    {"volume": volume, "probe": probe}[sys.argv[1]]()
