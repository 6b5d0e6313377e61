"""The A_full reference sees the run's own particle: the run's field moved by whole grid points.

Phi starts as a pixel-wise step function (``numerics.static_init = "pixel"``, appendix A of the
paper) whose voxels depend on where the particle sits relative to the grid; lattice points on
its surface fall in or out by round-off.  The reference used to recompute the moved centre in
floating point (demo: 222 voxels in the run, 221 in the reference; r_p 5: 1012 vs 1016); now it
keeps the run's centre and moves the field by an index shift (``grid_shift``).
"""

import math

import numpy
import pytest

from phagompi.setup.build import build
from phagompi.setup.scene import load_scene
from phagompi.runs.reference import cache_key, grid_offset, reference_scene

pytestmark = pytest.mark.mpi

# r_c 6 cell, r_p 2.5 bead touching it from above, on a 32^3 grid at dx 0.8: the bead's centre
# (z = 12.4 + 8.5 = 20.9) is 0.125 grid spacings off the grid, the box centre is on it
SET = ["grid.symmetry=none", "grid.n=32", "grid.dx=0.8", "cell.radius=6", "particles.0.radius=2.5",
       "cell.center=[12.8,12.8,12.4]", "numerics.reference=none"]
PIXEL = ["numerics.static_init=pixel"]

# scenes with lattice points on the particle's surface (issue 21); relax time 0: Phi is the
# step function itself
ON_SURFACE = {
    "demo": ("demo", ["model.static_relax_time=0"], 3.0),
    "sphere r_p 5": ("sphere", ["particles.0.radius=5", "cell.center=[19.2,19.2,18.4]",
                                "grid.n=[48,48,64]", "grid.dx=0.8", "model.static_relax_time=0",
                                "grid.symmetry=none"],
                     5.0),
}


def _phi_volume(scene):
    problem = build(scene)
    body = problem.model.bodies[0]
    return problem.grid.integral(body.Phi)


def _global_phi(scene):
    problem = build(scene)
    return problem.grid, problem.grid.gather(problem.model.bodies[0].Phi)


@pytest.mark.parametrize("case", sorted(ON_SURFACE))
def test_the_reference_field_is_the_runs_moved_by_whole_points(case):
    source, sets, radius = ON_SURFACE[case]
    scene = load_scene(source, sets + PIXEL)
    ref = reference_scene(scene, 0)
    shift = ref["particles"][0]["grid_shift"]
    assert any(shift)                                   # it is moved
    grid, run = _global_phi(scene)
    _, moved = _global_phi(ref)
    if grid.rank != 0:
        return
    # the case has lattice points on the surface (those that fell in or out by round-off)
    c = ref["particles"][0]["center"]                  # the run's centre
    axes = [numpy.arange(n) * grid.dx[a] - c[a] for a, n in enumerate(grid.shape)]
    r2 = axes[0][:, None, None] ** 2 + axes[1][None, :, None] ** 2 + axes[2][None, None, :] ** 2
    on_surface = int(numpy.count_nonzero(numpy.abs(r2 - radius ** 2) < 1e-9))
    assert on_surface >= 4, on_surface
    compared = numpy.roll(run, shift, axis=(0, 1, 2))
    assert compared.size == math.prod(grid.shape)       # every point compared
    mismatched = int(numpy.count_nonzero(compared != moved))
    assert mismatched == 0, (f"{mismatched} of {compared.size} points differ; voxels: run "
                             f"{int(run.sum())}, reference {int(moved.sum())}")


def test_the_smooth_reference_field_is_the_runs_moved():
    source, sets, _ = ON_SURFACE["demo"]
    scene = load_scene(source, sets[:-1])               # smooth, relaxed 2 s
    ref = reference_scene(scene, 0)
    grid, run = _global_phi(scene)
    _, moved = _global_phi(ref)
    if grid.rank == 0:
        shifted = numpy.roll(run, ref["particles"][0]["grid_shift"], axis=(0, 1, 2))
        assert numpy.max(numpy.abs(shifted - moved)) < 1e-12
        assert numpy.max(numpy.abs(run - moved)) > 0.5   # it is moved


def test_the_reference_particle_has_the_runs_step_function():
    scene = load_scene("sphere", SET + PIXEL)
    ref = reference_scene(scene, 0)
    # the run's place (z 20.9) moved by whole grid points (10 x 0.8) towards the box centre
    assert ref["particles"][0]["center"] == pytest.approx([12.8, 12.8, 20.9])
    assert ref["particles"][0]["grid_shift"] == [0, 0, -10]
    assert ref["cell"]["center"] == pytest.approx([12.8, 12.8, 12.9])
    v_run, v_ref = _phi_volume(load_scene("sphere", SET + PIXEL)), _phi_volume(ref)
    assert v_ref == pytest.approx(v_run, rel=1e-12)
    # the former placement (box centre) gives another particle: it could fail
    moved = reference_scene(scene, 0)
    moved["particles"][0].update(center=[12.8, 12.8, 12.8], grid_shift=[0, 0, 0])
    v_box = _phi_volume(moved)
    exact = 4.0 / 3.0 * math.pi * 2.5 ** 3
    assert abs(v_box - v_run) > 1e-3 * exact


def test_grid_offset_and_the_cache_key_follow_the_place_on_the_grid():
    assert grid_offset([1.6, 0.8 * 7, 20.9], 0.8) == pytest.approx([0.0, 0.0, 0.125])
    assert grid_offset([1.6 + 0.8 * 3, 0.0, 20.9 - 0.8 * 5], 0.8) == pytest.approx([0.0, 0.0, 0.125])
    other = SET[:-2] + ["numerics.reference=none"]
    a = reference_scene(load_scene("sphere", SET), 0)
    b = reference_scene(load_scene("sphere", other + ["cell.center=[12.8,12.8,13.2]"]), 0)
    c = reference_scene(load_scene("sphere", other + ["cell.center=[12.8,12.8,12.5]"]), 0)
    assert cache_key(a)[0] == cache_key(b)[0]        # shifted by one grid point: same particle
    assert cache_key(a)[0] != cache_key(c)[0]        # shifted by 1/8 of a spacing: another one
    # the step function depends on the exact centre: no sharing across places
    pa = reference_scene(load_scene("sphere", SET + PIXEL), 0)
    pb = reference_scene(load_scene("sphere", other + PIXEL + ["cell.center=[12.8,12.8,13.2]"]), 0)
    assert cache_key(pa)[0] != cache_key(pb)[0]
    assert cache_key(pa)[0] != cache_key(a)[0]
