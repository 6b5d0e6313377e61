"""The collective write shared by checkpoints and snapshots."""

from __future__ import annotations

from phagompi.core import comm as _comm


def write_block(dset, slices, host, comm):
    """Write this rank's ``host`` block into ``dset[slices]``: collectively (MPI-IO) when every
    rank holds points, else independently by the ranks that do (an empty block may not take
    part in a collective selection)."""
    nonempty = comm.allreduce(int(host.size > 0), op=_comm.MIN)
    if nonempty:
        with dset.collective:
            dset[slices] = host
    elif host.size:
        dset[slices] = host
