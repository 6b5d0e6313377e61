"""What a run directory holds after runs and resumes (issue 14, items 2, 10, 11): a resumed
run's observables.csv is the uninterrupted run's, byte for byte; without a reference the
progress and done lines give the overlap, not ``A = nan``; snapshots start at t = 0."""

import h5py
import pytest
from mpi4py import MPI

from phagompi.runs.resume import resume_run
from phagompi.runs.run import run_scene
from test_checkpoint import shared_tmp

pytestmark = pytest.mark.mpi

SMALL = ["grid.n=32", "cell.radius=5", "particles.0.radius=2", "time.dt=0.05",
         "cell.center=[12.8,12.8,11.0]", "numerics.reference=none", "output.checkpoint_wall=0",
         "time.output_every=0.5", "time.progress_every=0.1"]


def test_a_resume_from_an_end_off_the_output_grid_gives_the_uninterrupted_file(tmp_path_factory):
    """The first run ends at t = 0.2, not on the 0.5 grid: its end row must not survive."""
    base = shared_tmp(tmp_path_factory, "resume-grid")
    sets = SMALL + ["output.checkpoint_every=0.2"]
    assert run_scene("demo", sets + ["time.t_end=0.6"], base / "whole") == 0
    assert run_scene("demo", sets + ["time.t_end=0.2"], base / "part") == 0
    assert resume_run(base / "part", ["time.t_end=0.6"]) == 0
    MPI.COMM_WORLD.Barrier()
    whole = (base / "whole" / "observables.csv").read_bytes()
    ts = [float(r.split(b",")[0]) for r in whole.splitlines()[1:]]
    assert ts == pytest.approx([0.0, 0.5, 0.6], abs=1e-12)
    assert (base / "part" / "observables.csv").read_bytes() == whole


def test_without_a_reference_the_lines_give_the_overlap(tmp_path_factory):
    out = shared_tmp(tmp_path_factory, "no-ref") / "run"
    assert run_scene("demo", SMALL + ["time.t_end=0.2", "output.checkpoint_every=0"], out) == 0
    MPI.COMM_WORLD.Barrier()
    log = (out / "run.log").read_text()
    progress = [ln for ln in log.splitlines() if ln.startswith("t =") or ln.startswith("done:")]
    assert len(progress) == 3                       # t = 0.1, 0.2 and the done line
    assert "nan" not in log
    assert all("overlap = " in ln for ln in progress)


def test_snapshots_start_at_t_0(tmp_path_factory):
    out = shared_tmp(tmp_path_factory, "snap0") / "run"
    assert run_scene("demo", SMALL + ["time.t_end=0.2", "output.checkpoint_every=0",
                                      "output.snapshot_every=0.1"], out) == 0
    MPI.COMM_WORLD.Barrier()
    ts = []
    for path in sorted((out / "snapshots").glob("snap_*.h5")):
        with h5py.File(path, "r") as f:
            ts.append(float(f.attrs["t"]))
    assert ts == pytest.approx([0.0, 0.1, 0.2], abs=1e-12)
    assert 'Time Value="0.0"' in (out / "fields.xdmf").read_text()
