"""The 2x2 pencil that clusters use, in CI: 4 ranks against 1 (``make test-mpi4`` runs it
oversubscribed on 2 cores; on fewer than 4 ranks it is skipped)."""

import csv
import time
from pathlib import Path

import pytest
from mpi4py import MPI

from phagompi.runs.run import run_scene
from phagompi.core.grid import Grid

SCENE = ["grid.n=32", "cell.radius=5", "particles.0.radius=2", "time.dt=0.05", "time.t_end=0.5",
         "cell.center=[12.8,12.8,11.0]", "numerics.reference=none", "output.checkpoint_every=0",
         "output.checkpoint_wall=0", "time.progress_every=100", "time.output_every=0.25",
         "model.static_relax_time=0.2"]


def idle_barrier(comm):
    """A barrier that sleeps while it waits: oversubscribed ranks spinning in MPI_Barrier would
    take the cores from the one rank still working."""
    req = comm.Ibarrier()
    while not req.Test():
        time.sleep(0.01)


@pytest.mark.mpi4
@pytest.mark.mpi(min_size=4)
def test_four_ranks_as_a_2x2_pencil_agree_with_one_rank(tmp_path_factory):
    comm = MPI.COMM_WORLD
    base = Path(comm.bcast(str(tmp_path_factory.mktemp("pencil4")) if comm.Get_rank() == 0
                           else None, root=0))
    grid = Grid(32, 0.8, comm=comm)
    assert grid._fft.subcomm_sizes()[:2] == (2, 2)          # a true pencil, not slabs
    grid.close()
    assert run_scene("demo", SCENE, base / "four") == 0
    if comm.Get_rank() == 0:
        assert run_scene("demo", SCENE, base / "one", comm=MPI.COMM_SELF) == 0
    idle_barrier(comm)
    four = list(csv.DictReader(open(base / "four" / "observables.csv")))
    one = list(csv.DictReader(open(base / "one" / "observables.csv")))
    assert len(four) == len(one) == 3
    for a, b in zip(four, one):
        for key in ("t", "P", "volume", "rho_min", "rho_max", "overlap", "tail_rho", "tail_p"):
            x, y = float(a[key]), float(b[key])
            assert abs(x - y) <= 1e-10 * max(1.0, abs(y)), (a["t"], key, x, y)
    assert float(four[-1]["overlap"]) > 0 and float(four[-1]["P"]) > 0
    assert float(four[-1]["tail_p"]) > 0 and float(four[-1]["tail_rho"]) > 0   # compared, not 0


@pytest.mark.mpi4
@pytest.mark.mpi(min_size=4)
def test_the_packed_transfer_on_a_2x2_pencil_moves_the_bytes_of_alltoallw():
    """Both transposes of the 2x2 pencil (uneven blocks), both paths (direct and packed)."""
    from test_grid import test_packed_transfer_moves_the_bytes_of_alltoallw as check

    for collapse in (True, False):
        check((20, 18, 14), "pencil", collapse, "float64")
