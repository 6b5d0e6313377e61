"""The communicator the grid reduces over: mpi4py's, or a one-rank stand-in without mpi4py.

The CPU path always has mpi4py.  The single-GPU path may run on a machine with CuPy but no
MPI: there :data:`COMM_WORLD` is :class:`SerialComm`, which implements the few collective
calls the numerics use, for one rank.  The reduction operators are mpi4py's when it is
installed, else plain Python callables that :class:`SerialComm` never needs to apply.
"""

from __future__ import annotations

try:
    from mpi4py import MPI
except ImportError:  # pragma: no cover - exercised on a GPU machine without MPI
    MPI = None


class SerialComm:
    """One rank, no MPI: every collective returns this rank's own contribution."""

    def Get_rank(self):  # noqa: N802 (the mpi4py spelling)
        return 0

    def Get_size(self):  # noqa: N802
        return 1

    def allreduce(self, value, op=None):
        return value

    def bcast(self, value, root=0):
        return value

    def gather(self, value, root=0):
        return [value]

    def allgather(self, value):
        return [value]

    def Barrier(self):  # noqa: N802
        pass


if MPI is not None:
    COMM_WORLD = MPI.COMM_WORLD
    SUM, MIN, MAX, LAND = MPI.SUM, MPI.MIN, MPI.MAX, MPI.LAND
else:  # pragma: no cover
    COMM_WORLD = SerialComm()
    SUM, MIN, MAX, LAND = sum, min, max, all


def print0(*args, comm=None, **kw):
    """``print`` on rank 0 of ``comm`` (default :data:`COMM_WORLD`) only, flushed at once."""
    if (COMM_WORLD if comm is None else comm).Get_rank() == 0:
        print(*args, **kw, flush=True)


def sum_each(a, b):
    """Element-wise sum of two sequences of numbers: an ``allreduce`` operator for a list of
    sums in one reduction."""
    return [x + y for x, y in zip(a, b)]


def max_each(a, b):
    """Element-wise maximum of two sequences: an ``allreduce`` operator for several flags."""
    return tuple(max(x, y) for x, y in zip(a, b))


def mpi_alive():
    """True while MPI handles may be freed (initialised and not yet finalised)."""
    return MPI is not None and MPI.Is_initialized() and not MPI.Is_finalized()
