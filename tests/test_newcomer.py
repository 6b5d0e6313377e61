"""What a newcomer meets first: `inspect` of several files, `scenes` with grid, dx and t_end,
the run-time warning before the set-up, the default scheme as the README words it, and the
release's version, licence and citation agreeing with each other."""

import re
import tomllib
from pathlib import Path

import h5py
import pytest

from phagompi.commands import cli
from phagompi.setup import preflight as pre
from phagompi.setup.scene import SECTIONS, builtin_names, load_scene, resolve

ROOT = Path(__file__).resolve().parents[1]


def text_of(name):
    return " ".join((ROOT / name).read_text().split())


# ---------------------------------------------------------------------------- inspect
def test_inspect_takes_several_files(tmp_path, capsys):
    paths = []
    for i, t in enumerate((2.5, 5.0)):
        p = tmp_path / f"snap_{i}.h5"
        with h5py.File(p, "w") as f:
            f.attrs["t"] = t
            f["rho"] = [[float(i)]]
        paths.append(str(p))
    assert cli.main(["inspect", *paths]) == 0
    out = capsys.readouterr().out
    assert f"{paths[0]}:" in out and f"{paths[1]}:" in out
    assert "snapshot at t = 2.5 s" in out and "snapshot at t = 5 s" in out


def test_inspect_names_the_one_missing_file_among_several(tmp_path, capsys):
    p = tmp_path / "a.h5"
    with h5py.File(p, "w") as f:
        f.attrs["t"] = 1.0
    assert cli.main(["inspect", str(p), str(tmp_path / "gone.h5")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "gone.h5: does not exist" in err


# ---------------------------------------------------------------------------- scenes
def test_scenes_lists_grid_dx_and_t_end_of_every_scene(capsys):
    assert cli.main(["scenes"]) == 0
    lines = capsys.readouterr().out.splitlines()
    for name in builtin_names():
        s = load_scene(name)
        row = next(line for line in lines if line.split()[0] == name)
        n = s["grid"]["n"]
        grid = f"{n[0]}^3" if len(set(n)) == 1 else "x".join(map(str, n))
        assert row.split()[1:5] == [grid, f"{s['grid']['dx']:g}", f"{s['time']['t_end']:g}",
                                    s["time"]["scheme"]], row
    demo = next(line for line in lines if line.startswith("demo "))
    assert demo.split()[1:4] == ["40^3", "0.8", "30"]


# ---------------------------------------------------------------------------- run time
def test_the_cost_model_is_the_table_of_docs_cluster():
    """STEP_US_PER_POINT against docs/cluster.md section 1's ms/step, within rounding."""
    text = (ROOT / "docs" / "cluster.md").read_text()
    rows = re.findall(r"^\| (32|64|128|256) \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \|", text, re.M)
    assert len(rows) == 4
    for n, *ms in rows:
        points = int(n) ** 3
        for scheme, value in zip(("paper", "etdrk2", "adaptive"), ms):
            assert pre._us_per_point(scheme, points) * points * 1e-3 == pytest.approx(
                float(value), rel=0.01), (n, scheme)


def test_estimates_grow_with_the_grid_and_the_demo_is_short():
    demo, sphere = load_scene("demo"), load_scene("sphere")
    assert pre.estimate_run_seconds(demo) < 60
    assert pre.estimate_run_seconds(sphere) > 10 * 3600          # 256^3 to 400 s on one core
    half = load_scene("sphere", ["grid.n=[128,128,128]", "grid.dx=0.8"])
    assert pre.estimate_run_seconds(half) < 3600 < pre.estimate_run_seconds(sphere)
    assert pre.estimate_run_seconds(sphere, 4) < pre.estimate_run_seconds(sphere)
    fixed = load_scene("demo", ["time.scheme=paper", "time.dt=0.001"])
    assert pre.trial_steps(fixed) == pytest.approx(30000)


@pytest.mark.mpi
def test_run_warns_of_a_long_run_before_the_reference_and_the_set_up(tmp_path_factory, monkeypatch,
                                                                    capsys):
    from mpi4py import MPI

    from phagompi.runs import run as run_module

    class Started(Exception):
        pass

    def heavy(*a, **k):
        raise Started
    monkeypatch.setattr(run_module, "a_full", heavy)
    monkeypatch.setattr(run_module, "build", heavy)
    monkeypatch.setattr(pre, "check_memory", lambda scene, comm: 0)   # 256^3 on any machine
    out = Path(MPI.COMM_WORLD.bcast(str(tmp_path_factory.mktemp("long")), root=0)) / "o"
    with pytest.raises(Started):
        run_module.run_scene("sphere", [], out)
    err = capsys.readouterr().err
    if MPI.COMM_WORLD.Get_rank() == 0:
        line = next(x for x in err.splitlines() if x.startswith("phagompi: warning: this run"))
        assert "256^3 at dx 0.4" in line and re.search(r"estimated at about [\d.]+ (h|days)", line)
        ranks = MPI.COMM_WORLD.Get_size()
        n = pre.smaller_grid(load_scene("sphere"), ranks)[0][0]
        assert f"--set 'grid.n=[{n},{n},{n}]' --set grid.dx={102.4 / n:g}" in line
    else:
        assert "warning" not in err


def test_a_short_run_gives_no_warning(capsys):
    from mpi4py import MPI

    assert pre.warn_run_time(load_scene("demo"), MPI.COMM_WORLD) < 3600
    assert "warning" not in capsys.readouterr().err


# ---------------------------------------------------------------------------- the default scheme
def test_the_readme_and_scenes_page_word_the_default_scheme_as_the_schema_has_it():
    scheme, dt = SECTIONS["time"]["scheme"][1], SECTIONS["time"]["dt"][1]
    bare = resolve({})
    assert (bare["time"]["scheme"], bare["time"]["dt"]) == (scheme, dt)
    for page in ("README.md", "docs/scenes.md"):
        text = text_of(page)
        assert f"names no scheme gets `{scheme}` at dt {dt:g}" in text, page
    assert "`adaptive` (the default" not in text_of("README.md")
    # and what the README says every built-in scene sets, they do set (in their own files)
    for name in builtin_names():
        assert load_scene(name)["time"]["scheme"] == "adaptive", name


# ---------------------------------------------------------------------------- the release
def test_version_licence_and_citation_agree():
    import phagompi

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    version = project["version"]
    assert phagompi.__version__ == version
    cff = (ROOT / "CITATION.cff").read_text()
    assert re.search(rf"^version: {re.escape(version)}$", cff, re.M)
    assert "preferred-citation:" in cff and "Physical phase field model for phagocytosis" in cff
    assert re.search(r"^license: MIT$", cff, re.M) and project["license"] == "MIT"
    lic = (ROOT / "LICENSE").read_text()
    assert lic.startswith("MIT License") and "the phagompi developers" in lic
    headings = re.findall(r"^## \[([^\]]+)\](.*)$", (ROOT / "CHANGELOG.md").read_text(), re.M)
    assert headings[0] == ("Unreleased", "")
    assert headings[1][0] == version and re.fullmatch(r" - \d{4}-\d{2}-\d{2}", headings[1][1])


def test_setup_sh_asks_for_the_python_pyproject_requires():
    need = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["requires-python"]
    major, minor = re.fullmatch(r">=(\d+)\.(\d+)", need).groups()
    sh = (ROOT / "tools" / "setup.sh").read_text()
    assert f"sys.version_info < ({major}, {minor})" in sh
    assert f"older than {major}.{minor} " in sh and f"({major}.{minor} or newer)" in sh


def test_the_scenes_page_has_every_key_of_the_schema_with_its_default():
    """docs/scenes.md, "Every key": one row per key of every section and of a particle, its
    default the schema's."""
    from phagompi.setup.scene import PARTICLE

    rows = dict(re.findall(r"^\| `([\w.N]+)` \| ([^|]*) \|", (ROOT / "docs/scenes.md").read_text(),
                           re.M))
    keys = [(f"{s}.{k}", spec[1]) for s, section in SECTIONS.items() for k, spec in section.items()]
    keys += [(f"particles.N.{k}", spec[1]) for k, spec in PARTICLE.items()]
    missing = [k for k, _ in keys if k not in rows]
    assert not missing, f"docs/scenes.md has no row for {missing}"
    wrong = [(k, rows[k].strip(), str(d)) for k, d in keys if rows[k].strip() != str(d)]
    assert not wrong, f"docs/scenes.md: defaults differ from the schema's: {wrong}"
