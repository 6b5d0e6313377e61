"""One A_full whichever command computes it: ``phagompi run`` (also behind ``converge`` and
``sweep``) and the work-precision study (``phagompi bench wp``) reach the reference run by two
code paths, with two reference steps (the scene's ``numerics.reference_dt``; the study's
``workprecision.REF_FULL_DT``), so two cache entries.  Both must give the same A_full for the
same scene: the reference's ETDRK2 has the PDE's steady states as its fixed points whatever
its step (measured on the scene below: 2.1e-9 relative apart; on the demo 1.5e-11).

The scene is one where a mix-up would show: its bead sits 0.4 grid spacings off the grid, so
the paper's ``pixel`` static fields give an A_full 5 % above the default ``smooth`` ones
(the demo: 76.4476 against 76.1872), far outside the tolerance of the comparison.  And the
study's demo sections compute their A_full (a constant there, as the pixel-era 76.4476 once
was in a test and the docs, would not follow the fields)."""

import json
from pathlib import Path

import pytest
from mpi4py import MPI

from phagompi.io.checkpoint import list_checkpoints, read_header
from phagompi.runs import reference
from phagompi.runs import workprecision as wp
from phagompi.runs.run import run_scene

# r_c 6 cell, r_p 1.5 bead on top of it, dx 1.0 (bead centre z = 15.6: 0.4 grid spacings off
# the grid); its reference converges by t = 25 s, the shortest a reference runs
SETS = ["grid.n=[20,20,22]", "grid.dx=1.0", "cell.radius=6", "particles.0.radius=1.5",
        "cell.center=[10,10,8.1]"]
AGREE = 1e-6          # relative; measured 2.1e-9
PIXEL_APART = 1e-2    # relative; measured 5.2e-2


def test_the_run_and_the_study_compute_the_same_a_full(tmp_path, monkeypatch):
    for plan in (wp.FULL, wp.QUICK):
        assert not any("A_full" in cfg for name, cfg in plan["scenes"].items()
                       if name.startswith("demo"))
    comm = MPI.COMM_WORLD
    cache = Path(comm.bcast(str(tmp_path) if comm.Get_rank() == 0 else None))
    monkeypatch.setattr(reference, "cache_dir", lambda: cache)
    # the run's path, at a reference step of its own (0.05; the study's: REF_FULL_DT, 0.1)
    out = cache / "run"
    assert run_scene("demo", SETS + ["time.t_end=0.1", "numerics.reference_dt=0.05",
                                     "output.checkpoint_wall=0"], out=str(out), comm=comm) == 0
    # the study's path: study_scene -> its own reference (REF_FULL_DT) of the same scene
    cfg = dict(scene="demo", over=SETS, t_end=0.1, output_every=0.1, ref_dt=0.05, cases=[])
    study = wp.study_scene(cfg, lambda *a: None, comm)["A_full"]
    # the same scene with the paper's step-function fields: what a path that mixed up
    # numerics.static_init (or a pixel-era constant) would give
    pixel = wp._full(wp.make_scene("demo", SETS, 0.1, 0.1, ["numerics.static_init=pixel"]),
                     comm, None)[0]
    if comm.Get_rank() != 0:
        return
    run = json.loads(read_header(list_checkpoints(out / "checkpoints")[-1])["a_full"])["0"]
    assert abs(study - run) <= AGREE * abs(run), (run, study)
    assert abs(pixel - run) >= PIXEL_APART * abs(run), (run, pixel)
    # three reference runs, none a cache hit: the two paths computed it each
    entries = json.loads((cache / "a_full.json").read_text())
    assert sorted(e["reference_dt"] for e in entries.values()) == [0.05, 0.1, 0.1]
    # and the run's A is its overlap over that A_full
    with open(out / "observables.csv") as f:
        head = next(f).strip().split(",")
        row = dict(zip(head, map(float, next(f).split(","))))
    assert row["A"] == pytest.approx(row["overlap"] / run, rel=1e-12)
