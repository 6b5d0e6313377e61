"""The static fields: ``numerics.static_init`` ``smooth`` (the continuum body) and ``pixel``
(appendix A of the paper: the relaxed step function, today's fields bit for bit)."""

import math

import numpy
import pytest

from phagompi.core.grid import Grid
from phagompi.core.operators import Operators
from phagompi.physics.geometry import Sphere, Spherocylinder, Spheroid, particle_shape, place_particle
from phagompi.physics.static_fields import tanh_sphere
from phagompi.setup.build import build
from phagompi.setup.scene import load_scene
from phagompi.setup.static_cache import static_field

pytestmark = pytest.mark.mpi

# r_p 3, 5, 10, the Fig. 3 spheroids (equal volume to r 5, aspect 4 and 1/4), a spherocylinder
BODIES = [("sphere", ["particles.0.radius=3"]), ("sphere", ["particles.0.radius=5"]),
          ("sphere", ["particles.0.radius=10"]), ("prolate-tip", []), ("prolate-side", []),
          ("oblate-bottom", []), ("oblate-rim", []), ("spherocylinder", [])]
OFF_GRID = numpy.array([19.23, 19.41, 19.57])     # no symmetry with the grid points


@pytest.fixture(scope="module")
def grid48():
    g = Grid(48, 0.8)
    return g, Operators(g)


def _shape(scene, center):
    p = dict(scene["particles"][0])
    place_particle(p, [0.0, 0.0, 0.0], lambda e: scene["cell"]["radius"])   # resolves the axis
    return particle_shape(p, center)


@pytest.mark.parametrize("source,sets", BODIES)
def test_the_smooth_field_holds_the_continuum_bodys_volume(grid48, source, sets):
    grid, ops = grid48
    scene = load_scene(source, sets + ["grid.dx=0.8"])
    shape = _shape(scene, OFF_GRID)
    phi = static_field(scene, grid, ops, shape, scene["model"]["D_phi"])
    assert grid.integral(phi) == pytest.approx(shape.volume, rel=1e-4)
    assert 0.8 < grid.max(phi) < 1.01 and grid.min(phi) > -0.01
    # the step function (relax time 0: the relaxation keeps its volume exactly) is off by more
    pixel = load_scene(source, sets + ["numerics.static_init=pixel", "model.static_relax_time=0"])
    step = static_field(pixel, grid, ops, shape, pixel["model"]["D_phi"])
    assert abs(grid.integral(step) / shape.volume - 1.0) > 5e-4


def test_pixel_gives_todays_fields_to_round_off():
    """Sums of Phi, Phi^2, Psi^2 measured on main c19cfb1 (before static_init existed), one rank:
    the same to round-off (the last bits follow the machine's FFTW codelets and numpy's sums:
    4e-15 apart on two machines), the smooth default 0.1 and more away."""
    sets = ["grid.symmetry=none", "grid.n=32", "grid.dx=0.8", "cell.radius=6", "particles.0.radius=2.5",
            "cell.center=[12.8,12.8,12.4]", "numerics.reference=none",
            "model.static_relax_time=0.5", "particles.0.D_psi=0.2"]
    body = build(load_scene("sphere", sets + ["numerics.static_init=pixel"])).model.bodies[0]
    smooth = build(load_scene("sphere", sets)).model.bodies[0]
    grid = Grid(32, 0.8)
    if grid.size == 1:
        assert grid.sum(body.Phi) == 127.0
        assert grid.sum(body.Phi * body.Phi) == pytest.approx(70.86460054252417, rel=1e-13)
        assert grid.sum(body.Psi * body.Psi) == pytest.approx(91.24633671687604, rel=1e-13)
    assert abs(grid.sum(smooth.Phi) - 127.0) > 0.1      # the default is another field
    sub = ["grid.symmetry=none", "grid.n=[32,32,40]", "grid.dx=0.8", "cell.radius=6",
           "model.static_relax_time=0.5",
           "numerics.reference=none"]
    slab = build(load_scene("substrate", sub + ["numerics.static_init=pixel"])).model.bodies[0]
    if grid.size == 1:
        assert grid.sum(slab.Phi * slab.Phi) == pytest.approx(7262.619280929596, rel=1e-13)
    scene = load_scene("substrate", sub)
    smooth_slab = build(scene).model.bodies[0]
    height = scene["substrate"]["height"]
    assert grid.sum(smooth_slab.Phi) * 0.8 ** 3 == pytest.approx(25.6 * 25.6 * height, rel=1e-12)
    assert abs(grid.sum(slab.Phi) * 0.8 ** 3 / (25.6 * 25.6 * height) - 1.0) > 0.01


def _probe_overlap(scene, grid, ops, shift):
    """Int Phi rho of an r_p 3 bead and a probe cell (tanh, width 1) whose surface passes
    through the bead's centre, both moved by ``shift`` (microns)."""
    c = numpy.array([12.8, 12.8, 12.8]) + shift
    phi = static_field(scene, grid, ops, Sphere(c, 3.0), scene["model"]["D_phi"])
    rho = tanh_sphere(grid, c + numpy.array([0.0, 0.0, -5.0]), 5.0, 0.125)
    return grid.integral(phi * rho)


def test_the_smooth_field_does_not_see_where_the_grid_points_are():
    grid = Grid(32, 0.8)
    ops = Operators(grid)
    moves = [numpy.array([0.1, 0.2, 1.0]) * f * 0.8 for f in (0.0, 0.25, 0.5)]
    spread = {}
    for init in ("smooth", "pixel"):
        scene = load_scene("sphere", [f"numerics.static_init={init}"])
        j = [_probe_overlap(scene, grid, ops, m) for m in moves]
        spread[init] = (max(j) - min(j)) / numpy.mean(j)
    assert spread["smooth"] < 1e-4, spread      # measured 2.6e-5 over 5 offsets
    assert spread["pixel"] > 1e-2, spread       # measured 0.16


def test_the_fourier_transforms_agree_where_the_shapes_do():
    k = [numpy.linspace(-3.0, 3.0, 7)[:, None, None], numpy.linspace(-2.0, 2.5, 5)[None, :, None],
         numpy.linspace(0.0, 4.0, 6)[None, None, :]]
    ball = Sphere(numpy.zeros(3), 2.0).fourier(*k)
    axis = numpy.array([0.6, 0.0, 0.8])
    assert numpy.allclose(Spheroid(numpy.zeros(3), 2.0, 2.0, axis).fourier(*k), ball, atol=1e-12)
    assert numpy.allclose(Spherocylinder(numpy.zeros(3), 2.0, 0.0, axis).fourier(*k), ball,
                          atol=1e-10)
    capsule = Spherocylinder(numpy.zeros(3), 1.5, 3.0, axis)
    assert capsule.fourier(0.0, 0.0, 0.0) == pytest.approx(capsule.volume, rel=1e-12)
    # along the axis: the slab areas pi rho(s)^2 integrated against cos(k s), by quadrature
    s = numpy.linspace(-3.0, 3.0, 200001)
    rho2 = numpy.where(numpy.abs(s) <= 1.5, 1.5 ** 2,
                       numpy.maximum(1.5 ** 2 - (numpy.abs(s) - 1.5) ** 2, 0.0))
    for kk in (0.7, 2.3):
        direct = numpy.trapezoid(math.pi * rho2 * numpy.cos(kk * s), s)
        assert capsule.fourier(*(kk * axis)) == pytest.approx(direct, rel=1e-6)
