"""A run moved onto another grid of its box (``phagompi resume DIR --set grid.dx=...
--set 'grid.n=[...]'``): the spectral resampling is exact for band-limited fields, finer and
coarser, on any rank count; a run resumed on a 1.5x grid matches that grid's own run within
the coarse grid's space error; a resume that changes the box is refused."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from mpi4py import MPI

from phagompi.core.grid import Grid
from phagompi.io.checkpoint import CheckpointError, load_resampled, write_checkpoint
from phagompi.io.rundir import observables_arrays
from phagompi.runs.resume import resume_run
from phagompi.runs.run import run_scene
from test_checkpoint import shared_tmp

pytestmark = pytest.mark.mpi


def field(g, nyquist=0.0):
    """A band-limited field of modes every grid here holds (|m| < 5 per axis), plus
    ``nyquist`` times the 10-point grid's Nyquist mode along x."""
    x, y, z = g.coordinates()
    L = g.lengths
    u = (0.4 + 0.3 * np.cos(2 * math.pi * x / L[0] + 0.2) * np.sin(2 * math.pi * 3 * y / L[1])
         + 0.2 * np.cos(2 * math.pi * (4 * z / L[2] - 2 * x / L[0]) + 0.7)
         + 0.1 * np.sin(2 * math.pi * (y / L[1] + 2 * z / L[2])))
    return u + nyquist * np.cos(2 * math.pi * 5 * x / L[0])


def checkpoint_of(tmp, g, states):
    scene = {"grid": {"n": list(g.shape), "dx": g.dx[0]}}
    model = SimpleNamespace(V0=1.0, names=[f"u{i}" for i in range(len(states))], bodies=[])
    sim = SimpleNamespace(problem=SimpleNamespace(scene=scene, model=model, state=states),
                          grid=g, t=1.0, step=3, integrator=SimpleNamespace(dt=0.1, name="etdrk2"))
    return write_checkpoint(tmp, sim, keep=1)


@pytest.mark.parametrize("old, new", [((10, 10, 12), (15, 15, 18)), ((15, 15, 18), (10, 10, 12)),
                                      ((10, 10, 12), (25, 25, 30))])
def test_a_band_limited_state_is_the_same_function_on_the_new_grid(tmp_path_factory, old, new):
    tmp = shared_tmp(tmp_path_factory, f"resample-{old[0]}-{new[0]}")
    L = 12.0
    go, gn = Grid(old, L / old[0]), Grid(new, L / new[0])
    assert gn.lengths == pytest.approx(go.lengths)
    states = [go.forward(field(go)), go.forward(1.0 - 2.0 * field(go))]
    path = checkpoint_of(tmp, go, states)
    got = load_resampled(path, gn, ["u0", "u1"], old)
    compared = 0
    for s, want in zip(got, (field(gn), 1.0 - 2.0 * field(gn))):
        assert gn.norm_inf(gn.backward(s) - want) < 1e-13
        compared += gn.comm.allreduce(want.size)
    assert compared == 2 * math.prod(new)     # every point of the new grid, on every rank
    go.close()
    gn.close()


def test_the_old_grids_nyquist_mode_becomes_its_trigonometric_interpolant(tmp_path_factory):
    tmp = shared_tmp(tmp_path_factory, "resample-nyquist")
    go, gn = Grid((10, 10, 12), 1.2), Grid((20, 20, 24), 0.6)
    path = checkpoint_of(tmp, go, [go.forward(field(go, nyquist=0.25))])
    got = load_resampled(path, gn, ["u0"], go.shape)[0]
    assert gn.norm_inf(gn.backward(got) - field(gn, nyquist=0.25)) < 1e-13
    # a coarser grid cannot hold the finer grid's Nyquist mode: it drops it, nothing else
    path = checkpoint_of(tmp / "fine", gn, [gn.forward(field(gn) + 0.3 * np.cos(
        2 * math.pi * 10 * gn.coordinates()[0] / gn.lengths[0]))])
    back = load_resampled(path, go, ["u0"], gn.shape)[0]
    assert go.norm_inf(go.backward(back) - field(go)) < 1e-13
    go.close()
    gn.close()


def mirror_field(g, parity):
    """A band-limited field (modes |m| < 5) of ``parity`` about the mirror planes of x and y:
    cosines along an even axis, sines along an odd one."""
    x, y, z = g.coordinates()
    L = g.lengths

    def along(axis, m, c):
        arg = 2 * math.pi * m * c / L[axis]
        return np.sin(arg) if parity[axis] else np.cos(arg)
    u = (0.3 * along(0, 1, x) * along(1, 3, y)
         + 0.2 * along(0, 2, x) * along(1, 1, y) * np.cos(2 * math.pi * 4 * z / L[2] + 0.7)
         + 0.1 * along(0, 4, x) * along(1, 2, y) * np.sin(2 * math.pi * 2 * z / L[2]))
    return u + (0.4 if not any(parity[:2]) else 0.0)


@pytest.mark.parametrize("old, new", [((12, 12, 10), (18, 18, 15)), ((18, 18, 15), (12, 12, 10))])
def test_a_band_limited_mirror_state_of_each_parity_is_the_same_function(tmp_path_factory, old,
                                                                         new):
    """On the quarter box (grid.symmetry xy), finer and coarser: every parity of x and y."""
    tmp = shared_tmp(tmp_path_factory, f"resample-mirror-{old[0]}-{new[0]}")
    L = 12.0
    go, gn = Grid(old, L / old[0], symmetry="xy"), Grid(new, L / new[0], symmetry="xy")
    parities = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (1, 1, 0)]

    def nyquist(g):        # the old grid's Nyquist cosine along x, where the new grid is finer
        x = g.coordinates()[0]
        return 0.25 * np.cos(2 * math.pi * (old[0] // 2) * x / L) if new[0] > old[0] else 0.0
    states = [go.forward(mirror_field(go, p) + (nyquist(go) if p == (0, 0, 0) else 0.0),
                         parity=p) for p in parities]
    path = checkpoint_of(tmp, go, states)
    got = load_resampled(path, gn, [f"u{i}" for i in range(4)], old)
    compared = 0
    for s, p in zip(got, parities):
        want = mirror_field(gn, p) + (nyquist(gn) if p == (0, 0, 0) else 0.0)
        assert gn.norm_inf(want) > 0.1
        assert gn.norm_inf(gn.backward(s, parity=p) - want) < 1e-13, p
        compared += gn.comm.allreduce(want.size)
    assert compared == 4 * (new[0] // 2 + 1) * (new[1] // 2 + 1) * new[2]   # every kept point
    go.close()
    gn.close()


SMALL = ["cell.radius=5", "particles.0.radius=2", "cell.center=[12.8,12.8,11.0]",
         "numerics.reference=none", "output.checkpoint_wall=0", "time.output_every=0.25",
         "time.progress_every=1", "time.scheme=adaptive", "time.tol=1e-5"]


def grid_of(n):
    return [f"grid.n={n}", f"grid.dx={25.6 / n!r}"]


def test_a_run_resumed_on_a_finer_grid_matches_that_grids_own_run(tmp_path_factory):
    base = shared_tmp(tmp_path_factory, "regrid-run")
    t_end = ["time.t_end=2.0"]
    assert run_scene("demo", SMALL + grid_of(24) + t_end, base / "coarse") == 0
    assert run_scene("demo", SMALL + grid_of(36) + t_end, base / "fine") == 0
    assert run_scene("demo", SMALL + grid_of(24) + ["time.t_end=1.0",
                                                     "output.checkpoint_every=1.0"],
                     base / "moved") == 0
    assert resume_run(base / "moved", grid_of(36) + t_end) == 0
    MPI.COMM_WORLD.Barrier()
    ov = {k: observables_arrays(base / k) for k in ("coarse", "fine", "moved")}
    assert list(ov["moved"]["t"]) == pytest.approx(list(ov["fine"]["t"]))
    assert np.all(np.isfinite(ov["moved"]["tail_p"]))
    err_coarse = abs(ov["coarse"]["overlap"][-1] - ov["fine"]["overlap"][-1])
    err_moved = abs(ov["moved"]["overlap"][-1] - ov["fine"]["overlap"][-1])
    assert err_coarse > 0 and err_moved < 0.75 * err_coarse    # the finer grid took over
    # the first second is the coarse run's, bit for bit
    half = ov["moved"]["t"] <= 1.0
    assert np.array_equal(ov["moved"]["overlap"][half], ov["coarse"]["overlap"][half])
    log = (base / "moved" / "run.log").read_text()
    assert "regridded: the checkpoint's 24x24x24 grid" in log


def test_a_resume_onto_another_box_is_refused_in_one_line(tmp_path_factory):
    base = shared_tmp(tmp_path_factory, "regrid-box")
    assert run_scene("demo", SMALL + grid_of(24) + ["time.t_end=0.5"], base / "run") == 0
    with pytest.raises(CheckpointError, match=r"a resume may change the grid only within the "
                                              r"same box$"):
        resume_run(base / "run", ["grid.n=36", "time.t_end=1.0"])
