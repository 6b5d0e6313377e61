"""The A_full reference sees the run's own particle: same place relative to the grid points.

Phi starts as a pixel-wise step function whose volume depends on where the particle sits
relative to the grid (appendix A of the paper); the reference used to move the particle to the
box centre, which normalised an off-grid run by a particle of another volume.
"""

import math

import pytest

from phagompi.setup.build import build
from phagompi.setup.scene import load_scene
from phagompi.runs.reference import cache_key, grid_offset, reference_scene

# r_c 6 cell, r_p 2.5 bead touching it from above, on a 32^3 grid at dx 0.8: the bead's centre
# (z = 12.4 + 8.5 = 20.9) is 0.125 grid spacings off the grid, the box centre is on it
SET = ["grid.n=32", "grid.dx=0.8", "cell.radius=6", "particles.0.radius=2.5",
       "cell.center=[12.8,12.8,12.4]", "numerics.reference=none"]


def _phi_volume(scene):
    problem = build(scene)
    body = problem.model.bodies[0]
    return problem.grid.integral(body.Phi)


def test_the_reference_particle_has_the_runs_step_function():
    scene = load_scene("sphere", SET)
    ref = reference_scene(scene, 0)
    # the run's place (z 20.9) moved by whole grid points (10 x 0.8) towards the box centre
    assert ref["particles"][0]["center"] == pytest.approx([12.8, 12.8, 12.9])
    assert ref["cell"]["center"] == ref["particles"][0]["center"]
    v_run, v_ref = _phi_volume(load_scene("sphere", SET)), _phi_volume(ref)
    assert v_ref == pytest.approx(v_run, rel=1e-12)
    # the former placement (box centre) gives another particle: it could fail
    moved = reference_scene(scene, 0)
    moved["particles"][0]["center"] = [12.8, 12.8, 12.8]
    v_box = _phi_volume(moved)
    exact = 4.0 / 3.0 * math.pi * 2.5 ** 3
    assert abs(v_box - v_run) > 1e-3 * exact


def test_grid_offset_and_the_cache_key_follow_the_place_on_the_grid():
    assert grid_offset([1.6, 0.8 * 7, 20.9], 0.8) == pytest.approx([0.0, 0.0, 0.125])
    assert grid_offset([1.6 + 0.8 * 3, 0.0, 20.9 - 0.8 * 5], 0.8) == pytest.approx([0.0, 0.0, 0.125])
    a = reference_scene(load_scene("sphere", SET), 0)
    b = reference_scene(load_scene("sphere", SET[:-2] + ["cell.center=[12.8,12.8,13.2]",
                                                          "numerics.reference=none"]), 0)
    c = reference_scene(load_scene("sphere", SET[:-2] + ["cell.center=[12.8,12.8,12.5]",
                                                          "numerics.reference=none"]), 0)
    assert cache_key(a)[0] == cache_key(b)[0]        # shifted by one grid point: same particle
    assert cache_key(a)[0] != cache_key(c)[0]        # shifted by 1/8 of a spacing: another one
