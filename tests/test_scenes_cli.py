"""Scene files, overrides, the command line, and every built-in scene at a coarse grid."""

import csv
import math
import os
import subprocess
import sys

import pytest

from phagompi.setup.scene import SceneError, builtin_names, load_scene, resolve, to_toml

PAPER_SCENES = {"sphere", "small-sphere", "large-sphere", "spherocylinder", "two-beads-45",
                "two-beads-90", "two-beads-180", "substrate", "oblate-bottom", "oblate-rim",
                "prolate-side", "prolate-tip", "demo"}


def phagompi(*args, cwd=None, env=None):
    return subprocess.run([sys.executable, "-m", "phagompi.commands.cli", *args], capture_output=True,
                          text=True, cwd=cwd, env=env, timeout=600)


def test_every_panel_of_the_paper_is_built_in():
    assert PAPER_SCENES <= set(builtin_names())


def test_defaults_are_table_1_and_beta_is_three_alpha():
    s = load_scene("sphere", ["model.alpha=2.5"])
    m = s["model"]
    assert (m["tau"], m["D_rho"], m["D_p"], m["D_phi"], m["kappa"], m["lambda"]) == (10, 0.5, 0.2, 0.5, 12, 10)
    assert m["beta"] == 7.5 and s["particles"][0]["beta"] == 7.5
    assert s["cell"]["radius"] == 14 and s["particles"][0]["radius"] == 10


def test_overrides_reach_nested_and_list_keys():
    s = load_scene("two-beads-90", ["grid.n=64", "particles.1.radius=3", "model.surface_tension_correction=true"])
    assert s["grid"]["n"] == [64, 64, 64]
    assert s["particles"][1]["radius"] == 3.0 and s["particles"][0]["radius"] == 4.0
    assert s["model"]["surface_tension_correction"] is True


def test_equal_volume_spheroids():
    for name, aspect in (("oblate-rim", 0.25), ("prolate-tip", 4.0)):
        a, c = load_scene(name)["particles"][0]["semi_axes"]
        assert c / a == pytest.approx(aspect)
        assert a * a * c == pytest.approx(5.0 ** 3)


def test_resolved_scene_round_trips_through_toml(tmp_path):
    s = load_scene("substrate", ["grid.n=32"])
    path = tmp_path / "scene.toml"
    path.write_text(to_toml(s))
    again = load_scene(str(path))
    for key in ("grid", "time", "model", "cell", "substrate", "numerics", "particles"):
        assert again[key] == s[key]


@pytest.mark.parametrize("override,field", [
    ("model.alpha=-1", "model.alpha"),
    ("grid.n=7", "grid.n"),
    ("grid.n=[32,32]", "grid.n"),
    ("time.scheme=rk9", "time.scheme"),
    ("model.alpah=1", "model.alpah"),
    ("particles.0.shape=cube", "particles.0.shape"),
    ("numerics.dtype=float16", "numerics.dtype"),
    ("particles.5.radius=1", "particles.5"),
])
def test_bad_values_name_the_field(override, field):
    with pytest.raises(SceneError, match=field.replace(".", r"\.")):
        load_scene("demo", [override])


def test_spheroid_needs_its_axes():
    with pytest.raises(SceneError, match="spheroid needs"):
        resolve({"particles": [{"shape": "spheroid"}]})


def test_bad_scene_file_gives_one_line_and_status_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[model]\nkappa = 'strong'\n")
    r = phagompi("run", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "model.kappa" in lines[0]
    assert not (tmp_path / "o").exists()       # refused before any work


def test_scene_that_does_not_fit_is_refused(tmp_path):
    r = phagompi("run", "sphere", "--set", "grid.n=32", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "does not fit in the box" in r.stderr


def test_run_writes_outputs_and_refuses_to_overwrite(tmp_path):
    out = tmp_path / "demo"
    args = ["run", "demo", "--out", str(out), "--set", "grid.n=32", "--set", "cell.radius=5",
            "--set", "particles.0.radius=2", "--set", "time.t_end=0.5", "--set", "time.dt=0.05",
            "--set", "cell.center=[12.8,12.8,11.0]", "--set", "numerics.reference=none"]
    r = phagompi(*args)
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(open(out / "observables.csv")))
    assert [float(row["t"]) for row in rows] == pytest.approx([0.0, 0.5])
    assert {"t", "A", "P", "volume", "overlap"} <= set(rows[0])
    assert load_scene(str(out / "scene.toml"))["cell"]["radius"] == 5.0
    before = (out / "observables.csv").read_text()
    again = phagompi(*args)
    assert again.returncode == 2 and "--overwrite" in again.stderr
    assert (out / "observables.csv").read_text() == before


@pytest.mark.parametrize("name", sorted(PAPER_SCENES))
def test_builtin_scene_runs_coarse(tmp_path, name):
    """Every built-in scene at 48^3, dx 2.2 (box 105.6 um): builds, runs, stays in range."""
    from phagompi.runs.run import run_scene

    overrides = ["grid.n=48", "grid.dx=2.2", "time.dt=0.01", "time.t_end=0.3",
                 "time.output_every=0.1", "numerics.reference=none", "model.static_relax_time=1.0"]
    scene = load_scene(name)
    if any(p["appear_time"] > 0 for p in scene["particles"]):
        overrides.append("particles.0.appear_time=0.1")
    if name == "demo":
        overrides += ["cell.center=[52.8,52.8,52.8]"]
    assert run_scene(name, overrides, tmp_path / name) == 0
    rows = list(csv.DictReader(open(tmp_path / name / "observables.csv")))
    for row in rows:
        assert -0.05 < float(row["rho_min"]) and float(row["rho_max"]) < 1.05
        assert math.isfinite(float(row["volume"])) and float(row["P"]) >= 0
    assert float(rows[-1]["overlap"]) > 0


def test_reference_refuses_a_cell_without_bulk(tmp_path):
    """A cell barely larger than the interface around a big bead has no bulk: refused, after
    the two retries at half the step (24^3 and reference_dt 0.08 instead of 32^3 and 0.02: the
    same three runs and refusal, rho_max 0.02 instead of 0.01, 5x less CPU time)."""
    from phagompi.runs.reference import a_full
    from mpi4py import MPI

    scene = load_scene("demo", ["grid.n=24", "cell.radius=2", "particles.0.radius=6",
                                "numerics.reference_t_max=25", "cell.center=[9.6,9.6,9.6]",
                                "numerics.reference_dt=0.08"])
    os.environ["PHAGOMPI_CACHE"] = str(tmp_path)
    log = []
    with pytest.raises(SceneError, match="reference run for A_full: the cell around the particle "
                                         "has no bulk"):
        a_full(scene, 0, MPI.COMM_SELF, log=log.append)
    assert sum("retrying with reference_dt" in line for line in log) == 2
