"""Checkpoints, exact restarts, refusals, signals and ParaView snapshots."""

import csv
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
import pytest
from mpi4py import MPI

from launcher import mpirun, mpirun_env, stop_status
from phagompi.io.checkpoint import CheckpointError, checksum, list_checkpoints
from phagompi.core.grid import Grid
from phagompi.runs.resume import resume_run
from phagompi.runs.run import run_scene

SMALL = ["grid.n=32", "cell.radius=5", "particles.0.radius=2", "time.scheme=etdrk2", "time.dt=0.05",
         "cell.center=[12.8,12.8,11.0]", "numerics.reference=none", "output.checkpoint_every=0.5",
         "output.checkpoint_wall=0", "time.progress_every=100"]


def shared_tmp(tmp_path_factory, name):
    """One directory for every rank (rank 0 creates it)."""
    comm = MPI.COMM_WORLD
    path = str(tmp_path_factory.mktemp(name)) if comm.Get_rank() == 0 else None
    return Path(comm.bcast(path, root=0))


def final_state(directory):
    path = list_checkpoints(Path(directory) / "checkpoints")[-1]
    with h5py.File(path, "r") as f:
        return {k: f["state"][k][...] for k in f["state"]}, dict(f.attrs)


@pytest.mark.mpi
def test_checksum_is_decomposition_independent_and_detects_a_flip():
    rng = np.random.default_rng(5)
    full = rng.standard_normal((12, 10, 8))
    world = Grid((12, 10, 8), 0.5)
    local = world.local_part(full)
    c_world = checksum(world.comm, local, world.real.slices, (12, 10, 8))
    c_self = checksum(MPI.COMM_SELF, full, tuple(slice(0, n) for n in full.shape), full.shape)
    assert c_world == c_self
    flipped = full.copy()
    flipped.view(np.uint64)[3, 4, 5] ^= np.uint64(1)
    assert checksum(MPI.COMM_SELF, flipped, tuple(slice(0, n) for n in full.shape), full.shape) != c_self


@pytest.mark.mpi
def test_restart_is_bit_for_bit_on_the_same_rank_count(tmp_path_factory):
    base = shared_tmp(tmp_path_factory, "bitwise")
    assert run_scene("demo", SMALL + ["time.t_end=2"], base / "whole") == 0
    assert run_scene("demo", SMALL + ["time.t_end=1"], base / "half") == 0
    assert resume_run(base / "half", ["time.t_end=2"]) == 0
    MPI.COMM_WORLD.Barrier()
    a, ha = final_state(base / "whole")
    b, hb = final_state(base / "half")
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    assert (base / "whole" / "observables.csv").read_text() == (base / "half" / "observables.csv").read_text()
    assert ha["step"] == hb["step"] == 40


@pytest.mark.mpi(min_size=2)
def test_restart_across_rank_counts_to_round_off(tmp_path_factory):
    """2 ranks -> 1 rank and 1 rank -> 2 ranks agree with an uninterrupted run to round-off."""
    comm = MPI.COMM_WORLD
    base = shared_tmp(tmp_path_factory, "ranks")
    assert run_scene("demo", SMALL + ["time.t_end=2"], base / "whole") == 0
    assert run_scene("demo", SMALL + ["time.t_end=1"], base / "two_to_one") == 0
    if comm.Get_rank() == 0:                              # 1 rank writes, 2 ranks resume
        assert run_scene("demo", SMALL + ["time.t_end=1"], base / "one_to_two", comm=MPI.COMM_SELF) == 0
        assert resume_run(base / "two_to_one", ["time.t_end=2"], comm=MPI.COMM_SELF) == 0
    comm.Barrier()
    assert resume_run(base / "one_to_two", ["time.t_end=2"]) == 0
    comm.Barrier()
    ref, _ = final_state(base / "whole")
    for case in ("two_to_one", "one_to_two"):
        got, h = final_state(base / case)
        for k in ref:
            scale = np.abs(ref[k]).max()
            assert np.abs(got[k] - ref[k]).max() <= 1e-10 * scale, (case, k)
        rows = list(csv.DictReader(open(base / case / "observables.csv")))
        assert [float(r["t"]) for r in rows] == pytest.approx([0.5 * i for i in range(5)])


@pytest.mark.mpi
def test_bad_checkpoints_are_refused_and_nothing_is_overwritten(tmp_path_factory):
    comm = MPI.COMM_WORLD
    base = shared_tmp(tmp_path_factory, "refuse")
    run = base / "run"
    assert run_scene("demo", SMALL + ["time.t_end=1"], run) == 0
    cks = list_checkpoints(run / "checkpoints")
    newest = cks[-1]

    def listing():
        return sorted((p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in run.rglob("*"))

    # a scene change beyond t_end and output settings
    before = listing()
    with pytest.raises(CheckpointError, match=r"model\.alpha"):
        resume_run(run, ["time.t_end=2", "model.alpha=1"])
    # a corrupted dataset: refused with the file's name
    if comm.Get_rank() == 0:
        with h5py.File(newest, "r+") as f:
            d = f["state/rho"]
            d[0, 0, 0] = d[0, 0, 0] + 1e-3
    comm.Barrier()
    before = listing()
    with pytest.raises(CheckpointError, match="fails its checksum"):
        resume_run(run, ["time.t_end=2"], checkpoint=newest)
    # an incompatible version
    if comm.Get_rank() == 0:
        with h5py.File(cks[0], "r+") as f:
            f.attrs["format_version"] = 99
    comm.Barrier()
    with pytest.raises(CheckpointError, match="incompatible"):
        resume_run(run, ["time.t_end=2"], checkpoint=cks[0])
    # a truncated file
    if comm.Get_rank() == 0:
        data = newest.read_bytes()
        newest.write_bytes(data[: len(data) // 3])
    comm.Barrier()
    before = listing()
    with pytest.raises(CheckpointError, match=newest.name):
        resume_run(run, ["time.t_end=2"], checkpoint=newest)
    comm.Barrier()
    assert listing() == before


def cli(*args, env=None):
    return [sys.executable, "-m", "phagompi.commands.cli", *args]


def test_sigkill_during_a_checkpoint_write_leaves_the_previous_one(tmp_path):
    out = tmp_path / "run"
    sets = sum((["--set", s] for s in SMALL + ["time.t_end=2"]), [])
    # SIGKILL inside the second checkpoint's write: the script wraps the collective block
    # write that checkpoint.py uses (no hook in the production code) and kills the process at
    # its first call into any checkpoint file but the first
    script = ("import os, signal, sys\n"
              "from phagompi.commands import cli\n"
              "from phagompi.io import checkpoint\n"
              "write = checkpoint.write_block\n"
              "def killing(dset, *a, **k):\n"
              "    name = os.path.basename(dset.file.filename)\n"
              "    if name.startswith('.ckpt_') and '0000000010' not in name:\n"
              "        os.kill(os.getpid(), signal.SIGKILL)\n"
              "    return write(dset, *a, **k)\n"
              "checkpoint.write_block = killing\n"
              "sys.exit(cli.main(sys.argv[1:]))\n")
    r = subprocess.run([sys.executable, "-c", script, "run", "demo", "--out", str(out), *sets],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == -signal.SIGKILL
    names = [p.name for p in (out / "checkpoints").iterdir()]
    assert any(n.endswith(".tmp") for n in names)          # the interrupted write
    assert [p.name for p in list_checkpoints(out / "checkpoints")] == ["ckpt_0000000010.h5"]
    r = subprocess.run(cli("resume", str(out)), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    rows = list(csv.DictReader(open(out / "observables.csv")))
    assert [float(x["t"]) for x in rows] == pytest.approx([0.5 * i for i in range(5)])


@pytest.mark.alone      # 2 ranks, whose checkpoint must beat Open MPI's SIGKILL: no test beside
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGUSR1], ids=["SIGTERM", "SIGUSR1"])
def test_a_signal_to_mpirun_checkpoints_and_resumes_on_two_ranks(tmp_path, signum):
    # Open MPI's mpirun forwards SIGTERM too, and SIGKILLs the ranks odls_base_sigkill_timeout
    # seconds later (mpirun_env sets 5 s; its default of 1 s kills them before the checkpoint);
    # it then returns 1, not 4 (tests/launcher.py)
    out = tmp_path / "run"
    sets = sum((["--set", s] for s in SMALL[:-3] + ["time.t_end=400", "time.dt=0.02",
                                                     "output.checkpoint_every=0"]), [])
    proc = subprocess.Popen(mpirun(2, *cli("run", "demo", "--out", str(out), *sets)),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=mpirun_env())
    csv_path = out / "observables.csv"
    deadline = time.time() + 120
    while time.time() < deadline and (not csv_path.exists() or len(csv_path.read_text().splitlines()) < 4):
        time.sleep(0.2)
    proc.send_signal(signum)
    output, _ = proc.communicate(timeout=120)
    assert proc.returncode == stop_status(signum, 2)[0], output
    assert "checkpoint" in output and signal.Signals(signum).name in output
    assert (out / "run.status").read_text() == "interrupted\n"
    ck = list_checkpoints(out / "checkpoints")
    assert len(ck) == 1
    with h5py.File(ck[0], "r") as f:
        t_stop, rows = float(f.attrs["t"]), int(f.attrs["observables_rows"])
    t_end = 0.5 * int(t_stop / 0.5) + 1.0
    r = subprocess.run(mpirun(2, *cli("resume", str(out), "--set", f"time.t_end={t_end}")),
                       capture_output=True, text=True, timeout=300, env=mpirun_env())
    assert r.returncode == 0, r.stdout + r.stderr
    assert (out / "run.status").read_text() == "done\n"
    ts = [float(x["t"]) for x in csv.DictReader(open(csv_path))]
    assert ts == sorted(set(ts)) and len(ts) >= rows          # no duplicated or lost rows
    assert all(abs(b - a - 0.5) < 1e-9 for a, b in zip(ts, ts[1:]))


@pytest.mark.mpi
def test_xdmf_is_valid_and_names_existing_datasets(tmp_path_factory):
    base = shared_tmp(tmp_path_factory, "xdmf")
    out = base / "run"
    assert run_scene("demo", SMALL + ["time.t_end=1", "output.snapshot_every=0.5",
                                      "grid.n=[32,28,30]"], out) == 0
    MPI.COMM_WORLD.Barrier()
    root = ET.parse(out / "fields.xdmf").getroot()
    grids = root.findall("./Domain/Grid/Grid")
    assert [float(g.find("Time").get("Value")) for g in grids] == [0.0, 0.5, 1.0]   # from t = 0
    n_items = 0
    for g in grids:
        dims = tuple(int(v) for v in g.find("Topology").get("Dimensions").split())
        assert dims == (30, 28, 32)                      # z, y, x
        for item in g.iter("DataItem"):
            if item.get("Format") != "HDF":
                continue
            fname, dpath = item.text.strip().split(":")
            with h5py.File(out / fname, "r") as f:
                assert f[dpath].shape == tuple(int(v) for v in item.get("Dimensions").split())
            n_items += 1
    assert n_items >= 3 * 6
    # the stored arrays are [z, y, x]: rho from a snapshot equals the checkpoint's field
    with h5py.File(out / "snapshots" / "snap_000003.h5", "r") as f:
        rho = f["rho"][...].transpose(2, 1, 0)
    state, _ = final_state(out)
    ref = np.fft.irfftn(state["rho"] * (32 * 28 * 30), s=(32, 28, 30), axes=(0, 1, 2))
    assert np.abs(rho - ref).max() < 1e-12


@pytest.mark.mpi
def test_wall_clock_checkpoints_keep_only_the_newest(tmp_path_factory):
    base = shared_tmp(tmp_path_factory, "wall")
    out = base / "run"
    # 1e-5 minutes: a wall-clock checkpoint after every step; keep 3
    assert run_scene("demo", SMALL + ["time.t_end=0.5", "output.checkpoint_every=0",
                                      "output.checkpoint_wall=1e-5", "output.checkpoint_keep=3"], out) == 0
    MPI.COMM_WORLD.Barrier()
    names = [p.name for p in list_checkpoints(out / "checkpoints")]
    assert names == ["ckpt_0000000008.h5", "ckpt_0000000009.h5", "ckpt_0000000010.h5"]
    assert "wall-clock interval" in (out / "run.log").read_text()


def test_a_run_stored_before_static_init_resumes_as_the_pixel_run_it_was(tmp_path):
    """A run made before ``numerics.static_init`` existed (stored without the key: scene.toml and
    the checkpoint's scene) used pixel fields, which its checkpoint holds; a resume says so in
    scene.toml instead of the new default ``smooth`` (setup.scene.BEFORE_KEY)."""
    import json
    import tomllib

    out = tmp_path / "old"
    assert run_scene("demo", SMALL + ["time.t_end=1", "numerics.static_init=pixel"], out) == 0
    text = (out / "scene.toml").read_text()
    assert 'static_init = "pixel"' in text
    (out / "scene.toml").write_text(text.replace('static_init = "pixel"\n', ""))
    for ck in list_checkpoints(out / "checkpoints"):
        with h5py.File(ck, "r+") as f:
            scene = json.loads(f.attrs["scene"])
            del scene["numerics"]["static_init"]
            f.attrs["scene"] = json.dumps(scene)
    assert "static_init" not in (out / "scene.toml").read_text()
    assert resume_run(out, ["time.t_end=1.5"]) == 0
    resumed = tomllib.loads((out / "scene.toml").read_text())
    assert resumed["numerics"]["static_init"] == "pixel"
    # a scene file a user writes without the key still gets the default
    from phagompi.setup.scene import load_scene
    assert load_scene("demo")["numerics"]["static_init"] == "smooth"
