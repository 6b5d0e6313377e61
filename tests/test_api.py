"""The Python API (docs/api.md): its example runs as written and matches the CLI byte for byte."""

import csv
import re
import sys
import types
from pathlib import Path

import numpy as np
import pytest

import phagompi
from phagompi.commands import cli

DOC = Path(__file__).resolve().parents[1] / "docs" / "api.md"
SETS = ["cell.center=[12.8,12.8,11.0]", "grid.n=32", "cell.radius=5", "particles.0.radius=2",
        "time.dt=0.05", "time.t_end=1.0", "numerics.reference=none", "output.snapshot_every=0.5"]


def example():
    return re.search(r"```python\n(.*?)```", DOC.read_text(), re.S).group(1)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The docs' example (run in a fresh directory) and the same scene through the CLI."""
    import os

    root = tmp_path_factory.mktemp("api")
    cwd = os.getcwd()
    os.chdir(root)
    try:
        namespace = {}
        exec(compile(example(), str(DOC), "exec"), namespace)   # noqa: S102 (our own docs)
    finally:
        os.chdir(cwd)
    args = ["run", "demo", "--out", str(root / "cli")] + sum((["--set", s] for s in SETS), [])
    assert cli.main(args) == 0
    return root / "out" / "api-demo", root / "cli", namespace


def test_the_example_writes_what_the_cli_writes(runs):
    api_dir, cli_dir, ns = runs
    assert ns["result"].ok and ns["result"].state == "done" and ns["result"].out == Path("out/api-demo")
    for name in ("observables.csv", "scene.toml"):
        assert (api_dir / name).read_bytes() == (cli_dir / name).read_bytes(), name
    assert sorted(p.name for p in (api_dir / "snapshots").iterdir()) == \
        sorted(p.name for p in (cli_dir / "snapshots").iterdir())


def test_observables_read_back_equal_the_csv(runs):
    api_dir, cli_dir, ns = runs
    with open(cli_dir / "observables.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    obs = ns["obs"]                                  # no pandas here: the dict of arrays
    if not isinstance(obs, dict):
        obs = {k: obs[k].to_numpy() for k in obs.columns}
    assert list(obs) == list(rows[0])
    assert obs["t"].tolist() == [0.0, 0.5, 1.0]
    assert obs["step"].tolist() == [int(r["step"]) for r in rows] and obs["step"][0] == 0
    for k in rows[0]:
        want = [int(r[k]) if k == "step" else float(r[k]) for r in rows]
        # every value exactly as the CLI wrote it (A is NaN: no reference run)
        assert np.array_equal(obs[k], np.array(want), equal_nan=True), k
    last = ns["result"].last
    assert list(last) == list(rows[-1]) and [repr(v) for v in last.values()] == \
        [repr(int(v) if k == "step" else float(v)) for k, v in rows[-1].items()]


def test_observables_as_a_frame_when_pandas_is_importable(runs, monkeypatch):
    api_dir = runs[0]
    made = []
    fake = types.ModuleType("pandas")
    fake.DataFrame = lambda columns: made.append(columns) or "frame"
    monkeypatch.setitem(sys.modules, "pandas", fake)
    assert phagompi.read_observables(api_dir) == "frame"
    assert list(made[0]) == ["t", "A", "P", "volume", "rho_min", "rho_max", "overlap", "tail_rho",
                            "tail_p", "asym_rho", "asym_p", "step"]
    assert isinstance(phagompi.read_observables(api_dir, frame=False), dict)
    monkeypatch.setitem(sys.modules, "pandas", None)           # import pandas fails
    assert isinstance(phagompi.read_observables(api_dir), dict)
    with pytest.raises(ImportError):
        phagompi.read_observables(api_dir, frame=True)


def test_fields_from_a_snapshot_and_from_the_checkpoint_agree(runs):
    api_dir = runs[0]
    snap = phagompi.read_fields(api_dir, t=1.0)
    ckpt = phagompi.read_fields(api_dir, t=1.0, kind="checkpoint")
    half = phagompi.read_fields(api_dir, t=0.4)
    assert (snap.kind, ckpt.kind, snap.t, ckpt.t, half.t) == ("snapshot", "checkpoint", 1.0, 1.0, 0.5)
    assert snap.rho.shape == (32, 32, 32) and snap.p.shape == (3, 32, 32, 32)
    assert snap.dx == (0.8, 0.8, 0.8)
    # the checkpoint's spectral state transformed back on one rank: the snapshot's values
    np.testing.assert_allclose(ckpt.rho, snap.rho, rtol=0, atol=1e-13)
    np.testing.assert_allclose(ckpt.p, snap.p, rtol=0, atol=1e-13)
    # the field is the cell: rho near 1 inside, near 0 at the box corner, volume as written
    assert snap.rho.max() > 0.9 and abs(snap.rho[0, 0, 0]) < 1e-3
    volume = float(snap.rho.sum()) * 0.8 ** 3
    assert volume == pytest.approx(runs[2]["result"].last["volume"], rel=1e-12)
    assert not np.array_equal(half.rho, snap.rho)
    with pytest.raises(ValueError, match="kind"):
        phagompi.read_fields(api_dir, kind="movie")


def test_build_simulation_steps_to_the_run_s_state(runs):
    api_dir, _, ns = runs
    sim = phagompi.build_simulation(ns["scene"])
    sim.run()
    g = sim.grid
    rho = g.gather(g.backward_real(sim.problem.state[0]))
    ckpt = phagompi.read_fields(api_dir, kind="checkpoint")
    np.testing.assert_array_equal(rho, ckpt.rho)


def test_overrides_in_every_form_and_bad_ones():
    a = phagompi.load_scene("demo", ["grid.n=32", "model.alpha=2.5"])
    b = phagompi.load_scene("demo", {"grid.n": 32, "model.alpha": 2.5})
    c = phagompi.load_scene("demo", grid__n=32, model__alpha=2.5)
    d = phagompi.load_scene(c)                          # a resolved scene loads to itself
    assert a == b == c == d and a["grid"]["n"] == [32, 32, 32] and a["model"]["beta"] == 7.5
    with pytest.raises(ValueError, match="model.alpha"):
        phagompi.load_scene("demo", model__alpha=-1)
    with pytest.raises(ValueError, match="time.scheme"):
        phagompi.load_scene("demo", time__scheme="rk4")
    with pytest.raises(ValueError, match="grid.n: None"):
        phagompi.load_scene("demo", grid__n=None)


def test_import_phagompi_is_light_and_lists_the_api():
    import subprocess

    code = ("import sys, phagompi; assert 'mpi4py' not in sys.modules and 'h5py' not in sys.modules;"
            "print(sorted(set(dir(phagompi)) & set(phagompi.__all__)))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    for name in ("load_scene", "build_simulation", "run", "resume", "read_observables",
                 "read_fields"):
        assert name in r.stdout and callable(getattr(phagompi, name))
    with pytest.raises(AttributeError):
        phagompi.no_such_thing


def test_threads_from_the_scene_the_flag_and_the_environment(monkeypatch):
    from phagompi.setup.build import make_grid

    monkeypatch.setenv("PHAGOMPI_THREADS", "2")
    grids = [make_grid(phagompi.load_scene("demo", grid__n=16, **extra))
             for extra in ({}, {"numerics__threads": 1})]
    assert [g.threads for g in grids] == [2, 1]         # the environment, then the scene key
    for g in grids:
        g.close()
    args = cli.build_parser().parse_args(["run", "demo", "--threads", "3", "--set", "grid.n=16"])
    assert cli._sets(args) == ["grid.n=16", "numerics.threads=3"]
    with pytest.raises(ValueError, match="numerics.threads"):
        phagompi.load_scene("demo", numerics__threads=0)


@pytest.mark.mpi
def test_run_and_resume_under_mpi_write_what_the_cli_writes(tmp_path_factory):
    """On every rank count: phagompi.run and phagompi.resume against the CLI in the same job."""
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    root = Path(comm.bcast(str(tmp_path_factory.mktemp("api-mpi")) if comm.rank == 0 else None))
    sets = [s for s in SETS if not s.startswith("output.snapshot")] + ["time.t_end=0.5", "time.scheme=etdrk2"]
    result = phagompi.run("demo", root / "api", overrides=sets)
    assert cli.main(["run", "demo", "--out", str(root / "cli")]
                    + sum((["--set", s] for s in sets), [])) == 0
    again = phagompi.resume(root / "api", time__t_end=1.0)
    assert cli.main(["resume", str(root / "cli"), "--set", "time.t_end=1.0"]) == 0
    assert (result.status, result.state, again.status, again.state) == (0, "done", 0, "done")
    assert result.last["t"] == 0.5 and again.last["t"] == 1.0 and again.last["step"] == 20
    comm.Barrier()
    if comm.rank == 0:
        assert (root / "api" / "observables.csv").read_bytes() == \
            (root / "cli" / "observables.csv").read_bytes()
        assert phagompi.read_fields(root / "api").t == 1.0
