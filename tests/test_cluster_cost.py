"""The transpose byte count of benchmarks/cluster/decomposition.py (docs/cluster.md): the formula from
the decomposition alone against a hand count, against its own global balance, and (under
mpirun) against the MPI datatypes mpi4py-fft's transposes actually send."""

import sys
from pathlib import Path

import pytest
from mpi4py import MPI

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from cluster import decomposition as cc  # noqa: E402 (benchmarks/ is not installed)


def test_process_grid_is_mpis_balanced_grid():
    for ranks in list(range(1, 65)) + [96, 128, 256, 512, 1000]:
        assert cc.process_grid(ranks) == tuple(MPI.Compute_dims(ranks, 2)), ranks


def test_blockdist_tiles_the_axis():
    for n, p in ((17, 2), (129, 16), (30, 7), (5, 5)):
        blocks = [cc.blockdist(n, p, i) for i in range(p)]
        assert sum(b for b, _ in blocks) == n
        assert all(s == sum(b for b, _ in blocks[:i]) for i, (_, s) in enumerate(blocks))
        assert max(b for b, _ in blocks) - min(b for b, _ in blocks) <= 1


def test_hand_counted_2x2_pencil_of_32_cubed():
    # rank (0, 0): real block 16x16x32, complex 16x16x17; Nh = 17 splits 9 + 8
    first, second = cc.transposes((32, 32, 32), (2, 2), (0, 0))
    assert first["size"] == second["size"] == 2
    assert first["send"] == [16 * 16 * 9 * 16, 16 * 16 * 8 * 16]      # keeps 9, sends 8
    assert second["send"] == [16 * 16 * 9 * 16, 16 * 16 * 9 * 16]     # N1 = 32 splits 16 + 16
    forward, backward = cc.bytes_per_transform((32, 32, 32), (2, 2), (0, 0))
    assert forward == 16 * 16 * 8 * 16 + 16 * 16 * 9 * 16
    # backward sends what forward receives: rank (0, 1) holds the 8-wide half of Nh
    assert backward == 16 * 16 * 9 * 16 + 16 * 16 * 9 * 16
    # one rank, no transposes; two ranks, one (a slab)
    assert cc.transposes((32, 32, 32), (1, 1), (0, 0)) == []
    (slab,) = cc.transposes((32, 32, 32), (2, 1), (1, 0))
    assert slab["send"] == [16 * 32 * 9 * 16, 16 * 32 * 8 * 16]


def test_even_split_closed_form():
    # 8 x 8 x 6 (Nh = 4) on 2 x 2: every split even, each rank sends half of each transpose
    for coords in ((0, 0), (0, 1), (1, 0), (1, 1)):
        f, b = cc.bytes_per_transform((8, 8, 6), (2, 2), coords)
        assert f == b == cc.even_split_bytes((8, 8, 6), (2, 2)) == 16 * 8 * 8 * 4 / 4


@pytest.mark.parametrize("shape, pgrid", [((30, 22, 18), (3, 2)), ((256, 256, 256), (16, 8)),
                                          ((20, 18, 14), (4, 1)), ((64, 64, 64), (4, 4))])
def test_every_byte_sent_is_received(shape, pgrid):
    """Within each sub-communicator, what rank i sends to rank j is what j receives from i."""
    p0, p1 = pgrid
    ts = {(r0, r1): cc.transposes(shape, pgrid, (r0, r1)) for r0 in range(p0) for r1 in range(p1)}
    for (r0, r1), mine in ts.items():
        for k, t in enumerate(mine):
            for j in range(t["size"]):
                peer = (r0, j) if t["sub"] == 1 else (j, r1)
                assert t["send"][j] == ts[peer][k]["recv"][t["rank"]]


@pytest.mark.mpi(min_size=2)
def test_formula_matches_the_datatypes_the_transposes_send():
    from phagompi.core.grid import Grid

    shape = (20, 18, 14)            # uneven splits on 2, 3 and 4 ranks
    grid = Grid(shape, 0.8)
    transfers = grid._fft.transfers
    pgrid = cc.process_grid(grid.size)
    # this rank's coordinates: its index in each sub-communicator of the plan
    if pgrid[1] > 1:
        coords = (transfers[1].comm.Get_rank(), transfers[0].comm.Get_rank())
    else:
        coords = (transfers[0].comm.Get_rank(), 0)
    mine = cc.transposes(shape, pgrid, coords)
    assert len(mine) == len(transfers)
    for t, plan in zip(mine, transfers):
        plan = getattr(plan, "transfer", plan)      # the Alltoallw Transfer a PackedTransfer wraps
        assert t["size"] == plan.comm.Get_size() and t["rank"] == plan.comm.Get_rank()
        assert t["send"] == [d.Get_size() for d in plan._subtypesA]     # forward
        assert t["recv"] == [d.Get_size() for d in plan._subtypesB]     # backward sends these
    grid.close()
