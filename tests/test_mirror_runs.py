"""A run on mirrored axes (``grid.symmetry``) is the full box's run of the same scene: the
observables of the two agree to 1e-10 relative, row by row; a scene that breaks a mirror plane
is refused in one line before any work."""

import csv

import pytest

import phagompi
from phagompi.setup.preflight import preflight
from phagompi.setup.scene import SceneError, load_scene
from phagompi.core.comm import COMM_WORLD

SMALL = ["grid.n=[32,32,32]", "cell.radius=5", "particles.0.radius=2",
         "cell.center=[12.8,12.8,11.0]", "time.t_end=1.5", "time.output_every=0.25",
         "numerics.reference=none", "output.checkpoint_every=0"]
COMPARED = ("overlap", "P", "volume", "rho_max", "tail_rho", "tail_p")


def rows(directory):
    with open(directory / "observables.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def full_boxes(tmp_path_factory):
    """The full box's run of each scheme, made once."""
    made = {}

    def get(scheme):
        if scheme not in made:
            out = tmp_path_factory.mktemp("mirror") / scheme
            result = phagompi.run(load_scene("demo", SMALL + [f"time.scheme={scheme}"]),
                                  out=str(out))
            assert result.ok
            made[scheme] = rows(out), out
        return made[scheme]
    return get


@pytest.mark.parametrize("symmetry,scheme", [("xy", "adaptive"), ("x", "adaptive"),
                                             ("y", "adaptive"), ("xy", "sbdf2")])
def test_a_symmetric_run_is_the_full_box_run(full_boxes, tmp_path, symmetry, scheme):
    full_box, full_dir = full_boxes(scheme)
    scene = load_scene("demo", SMALL + [f"grid.symmetry={symmetry}", f"time.scheme={scheme}"])
    result = phagompi.run(scene, out=str(tmp_path / symmetry))
    assert result.ok
    mine = rows(tmp_path / symmetry)
    assert len(mine) == len(full_box) == 7
    compared = 0
    for a, b in zip(mine, full_box):
        assert a["t"] == b["t"] and a["step"] == b["step"]
        for key in COMPARED:
            x, y = float(a[key]), float(b[key])
            # the tails are energy fractions: round-off of the total energy, 1e-16, is their floor
            floor = 1e-14 if key.startswith("tail_") else 0.0
            assert abs(x - y) <= 1e-10 * abs(y) + floor, (symmetry, a["t"], key, x, y)
            compared += 1
    assert compared == 7 * len(COMPARED)
    assert float(mine[-1]["overlap"]) > 1.0       # the bead is being taken up: not a trivial case
    # the full box records how far its state is from its mirror image about x: round-off here
    assert all(float(r["asym_rho"]) < 1e-13 and float(r["asym_p"]) < 1e-12 for r in full_box)
    if "x" in symmetry:
        assert all(float(r["asym_rho"]) == 0.0 for r in mine)
    # its checkpoint reads back as the full box's fields (unfolded)
    a = phagompi.read_fields(tmp_path / symmetry, kind="checkpoint")
    b = phagompi.read_fields(full_dir, kind="checkpoint")
    assert a.rho.shape == b.rho.shape == (32, 32, 32) and a.p.shape == b.p.shape
    assert abs(a.rho - b.rho).max() < 1e-12 and abs(a.p - b.p).max() < 1e-12 * abs(b.p).max()


def test_the_full_box_measures_a_broken_symmetry(tmp_path):
    """The same scene with the cell moved 0.4 um off the plane x = L/2: asymmetric from t = 0."""
    scene = load_scene("demo", SMALL + ["cell.center=[13.2,12.8,11.0]", "time.t_end=0.5"])
    assert phagompi.run(scene, out=str(tmp_path / "off")).ok
    got = rows(tmp_path / "off")
    assert all(float(r["asym_rho"]) > 1e-3 for r in got)
    assert float(got[-1]["asym_p"]) > 1e-3


def test_a_scene_that_breaks_the_planes_is_refused():
    off = load_scene("demo", SMALL + ["grid.symmetry=xy", "cell.center=[12.0,12.8,11.0]"])
    with pytest.raises(SceneError, match=r"the cell is centred at x = 12 um, not on a mirror plane"):
        preflight(off, COMM_WORLD)
    two = load_scene("two-beads-90", ["grid.symmetry=xy"])
    with pytest.raises(SceneError, match=r"particles.1 is centred at x = 69.2 um"):
        preflight(two, COMM_WORLD)
    tilted = load_scene("prolate-side", ["grid.symmetry=x", "particles.0.axis=[1,0,1]"])
    with pytest.raises(SceneError, match=r"not symmetric about that plane"):
        preflight(tilted, COMM_WORLD)


def test_a_symmetric_run_resumes_bit_for_bit_and_refuses_another_symmetry(tmp_path):
    from phagompi.commands import cli

    sets = SMALL + ["grid.symmetry=xy", "output.checkpoint_every=0.5", "time.t_end=1.0"]
    assert phagompi.run(load_scene("demo", sets), out=str(tmp_path / "straight")).ok
    half = load_scene("demo", sets + ["time.t_end=0.5"])
    assert phagompi.run(half, out=str(tmp_path / "halves")).ok
    assert cli.main(["resume", str(tmp_path / "halves"), "--set", "time.t_end=1.0"]) == 0
    a, b = rows(tmp_path / "straight"), rows(tmp_path / "halves")
    assert len(a) == len(b) == 5 and a == b                   # every column, every digit
    # another box is refused in one line, exit 2, the run left as it was
    assert cli.main(["resume", str(tmp_path / "halves"), "--set", "grid.symmetry=none",
                     "--set", "time.t_end=1.5"]) == 2
    assert rows(tmp_path / "halves") == b


def test_a_quarter_box_moved_onto_a_finer_grid_is_the_full_box_moved(tmp_path):
    """``resume --set grid.dx --set grid.n`` on the quarter box: the resampled cosine and sine
    series and the rest of the run are the full box's regridded run, row by row."""
    from phagompi.commands import cli

    finer = ["--set", "grid.n=[48,48,48]", "--set", f"grid.dx={25.6 / 48!r}",
             "--set", "time.t_end=1.0"]
    out = {}
    for sym in ("none", "xy"):
        out[sym] = tmp_path / sym
        sets = SMALL + [f"grid.symmetry={sym}", "output.checkpoint_every=0.5", "time.t_end=0.5"]
        assert phagompi.run(load_scene("demo", sets), out=str(out[sym])).ok
        assert cli.main(["resume", str(out[sym]), *finer]) == 0
        assert "regridded: the checkpoint's 32x32x32 grid" in (out[sym] / "run.log").read_text()
    full, quarter = rows(out["none"]), rows(out["xy"])
    assert len(full) == len(quarter) == 5 and float(full[-1]["t"]) == 1.0
    compared = 0
    for a, b in zip(full, quarter):
        for key in COMPARED:
            assert float(b[key]) == pytest.approx(float(a[key]), rel=1e-10, abs=1e-14), (a["t"], key)
            compared += 1
    assert compared == 5 * len(COMPARED)


def test_snapshots_of_a_symmetric_run_are_the_full_box_s(tmp_path):
    import h5py
    import numpy as np

    sets = SMALL + ["output.snapshot_every=0.5", "time.t_end=1.0"]
    for s in ("none", "xy"):
        assert phagompi.run(load_scene("demo", sets + [f"grid.symmetry={s}"]),
                            out=str(tmp_path / s)).ok
    compared = 0
    for name in ("static.h5", "snap_000001.h5", "snap_000003.h5"):
        with h5py.File(tmp_path / "none" / "snapshots" / name) as a, \
             h5py.File(tmp_path / "xy" / "snapshots" / name) as b:
            assert sorted(a) == sorted(b)
            for key in a:
                x, y = a[key][...], b[key][...]
                assert x.shape == y.shape == (32, 32, 32)
                assert np.max(np.abs(x - y)) <= 1e-12 * max(np.max(np.abs(x)), 1e-300), key
                compared += 1
    assert compared >= 1 + 2 * 5
    xdmf = (tmp_path / "xy" / "fields.xdmf").read_text()
    assert xdmf == (tmp_path / "none" / "fields.xdmf").read_text()


def test_auto_takes_the_planes_the_scene_has():
    from phagompi.setup.symmetry import resolve_auto

    cases = [([], "xy", "every body is its own mirror image about x = 0, L/2 and y = 0, L/2"),
             (["cell.center=[12.0,12.8,11.0]"], "y", "the cell is centred at x = 12 um"),
             (["cell.center=[12.0,12.0,11.0]"], "none", "centred at y = 12 um"),
             (["numerics.dealias=3/2"], "none", "3/2 padding and CuPy take no mirror box")]
    for sets, want, why in cases:
        scene = load_scene("demo", SMALL + ["grid.symmetry=auto"] + sets)
        assert why in resolve_auto(scene)
        assert scene["grid"]["symmetry"] == want
    strong = load_scene("demo", SMALL + ["grid.symmetry=auto", "model.alpha=7"])
    assert "from alpha 7 on the state breaks" in resolve_auto(strong)
    assert strong["grid"]["symmetry"] == "none"
    two = load_scene("two-beads-90", ["grid.symmetry=auto"])
    assert "particles.1 is centred at x = 69.2 um" in resolve_auto(two)
    assert two["grid"]["symmetry"] == "y"


def test_a_particle_presented_mid_run_sits_where_the_full_box_puts_it(tmp_path):
    """The substrate scene's bead, presented at t = 0.5 s: on the quarter box and on the full box
    at the cell's centre over x and y, and the two runs the same, row by row."""
    sets = ["grid.n=[32,32,40]", "grid.dx=0.8", "cell.radius=6", "numerics.reference=none",
            "particles.0.radius=2.5", "particles.0.appear_time=0.5", "time.t_end=1.0",
            "time.output_every=0.25", "output.checkpoint_every=0", "model.static_relax_time=0.5"]
    out = {}
    for sym in ("none", "xy"):
        out[sym] = tmp_path / sym
        assert phagompi.run(load_scene("substrate", sets + [f"grid.symmetry={sym}"]),
                            out=str(out[sym])).ok
        log = (out[sym] / "run.log").read_text()
        assert "particle 0 presented at [np.float64(12.8), np.float64(12.8)," in log, sym
    full, quarter = rows(out["none"]), rows(out["xy"])
    assert float(full[-1]["overlap"]) > 1.0                     # the bead is in contact
    compared = 0
    for a, b in zip(full, quarter):
        for key in COMPARED:
            assert float(b[key]) == pytest.approx(float(a[key]), rel=1e-10, abs=1e-14), (a["t"], key)
            compared += 1
        assert float(a["asym_p"]) < 1e-12                      # the full box stays symmetric
    assert compared == len(full) * len(COMPARED) and len(full) == 5


def test_the_centre_of_mass_of_a_symmetric_field_is_its_centre_whatever_its_tails():
    """A field symmetric about the box centre whose tail reaches the box faces: its centre of
    mass is the centre to round-off (the raw mean of x would be pulled by the face x = 0, whose
    mirror image is itself)."""
    import numpy as np

    from phagompi.core.grid import Grid
    from phagompi.setup.build import centre_of_mass

    g = Grid((24, 24, 20), 1.0)
    x, y, z = g.coordinates()
    c = np.array([12.0, 12.0, 10.0])
    dx, dy, dz = g.offsets(c)
    rho = np.exp(-(dx ** 2 + dy ** 2 + dz ** 2) / 40.0)          # 2.7e-2 of its peak at x = 0
    got = centre_of_mass(g, rho, c)
    assert np.abs(got - c).max() < 1e-12
    raw = np.array([g.integral(rho * v) / g.integral(rho) for v in (x, y, z)])
    assert np.abs(raw - c).max() > 1e-3                          # what the raw mean gives
    q = Grid((24, 24, 20), 1.0, symmetry="xy")                  # the quarter box: the planes
    qx, qy, qz = q.offsets(c)
    rq = np.exp(-(qx ** 2 + qy ** 2 + qz ** 2) / 40.0)
    assert np.abs(centre_of_mass(q, rq, c) - c).max() < 1e-12


def test_a_two_bead_half_box_is_the_full_box_bead_by_bead(tmp_path):
    """two-beads-90 is its own mirror image about y = 0, L/2 only: on the half box (symmetry y)
    every column, the per-bead A_i and P_i among them, is the full box's, row by row (P_i
    shares the actin of points where the beads' Psi tie to round-off)."""
    sets = ["grid.n=[32,24,32]", "grid.dx=1.6", "numerics.reference=none", "time.t_end=2.0",
            "time.output_every=0.5", "output.checkpoint_every=0"]
    out = {}
    for sym in ("none", "y"):
        out[sym] = tmp_path / sym
        assert phagompi.run(load_scene("two-beads-90", sets + [f"grid.symmetry={sym}"]),
                            out=str(out[sym])).ok
    full, half = rows(out["none"]), rows(out["y"])
    keys = [*COMPARED, "overlap_1", "P_1", "P_2"]
    keys = [k for k in keys if k in full[0]]
    assert {"P_1", "P_2"} <= set(keys) and len(full) == len(half) == 5
    for a, b in zip(full, half):
        for key in keys:
            assert float(b[key]) == pytest.approx(float(a[key]), rel=1e-10, abs=1e-14), (a["t"], key)
    assert float(full[-1]["P_1"]) > 0


CHECKED = ("sphere", "small-sphere", "large-sphere", "prolate-tip", "prolate-side",
           "oblate-bottom", "oblate-rim", "spherocylinder", "substrate")


def test_the_scenes_checked_on_the_full_box_default_to_the_quarter_box_below_alpha_7():
    """The built-in scenes of docs/core.md's full-box check set auto: the quarter box at their
    own alpha, the full box from alpha 7 on; the others (the demo, the two-bead scenes) none."""
    from phagompi.setup.scene import builtin_names
    from phagompi.setup.symmetry import resolve_auto

    for name in builtin_names():
        scene = load_scene(name)
        if name not in CHECKED:
            assert scene["grid"]["symmetry"] == "none", name
            continue
        assert scene["grid"]["symmetry"] == "auto", name
        resolve_auto(scene)
        assert scene["grid"]["symmetry"] == "xy", name
        strong = load_scene(name, ["model.alpha=7"])
        resolve_auto(strong)
        assert strong["grid"]["symmetry"] == "none", name
