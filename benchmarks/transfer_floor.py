"""The FFT floor of a step (``phagompi bench step``'s: 14 backward and 10 forward transforms,
an `etdrk2` step's, on distinct arrays) by redistribution, one JSON line per size:

    PYTHONPATH=src .venv/bin/python benchmarks/transfer_floor.py 128 256
    PYTHONPATH=src mpiexec -n 2 .venv/bin/python benchmarks/transfer_floor.py 128 256

On one rank: the floor.  On several: the floor with mpi4py-fft's ``Alltoallw`` (``alltoallw``),
with :class:`phagompi.core.transfer.PackedTransfer` (``packed``, the default) and with no
redistribution at all (``none``: each transfer replaced by a no-op, wrong results, the floor
that free communication would give: what is left is the serial stages, the Grid's copies and
scaling, and what two ranks computing at once cost each other)."""
import json
import os
import sys

from mpi4py import MPI

from phagompi.core.grid import Grid
from phagompi.runs.bench import transform_floor

REPEAT = int(os.environ.get("REPEAT", "5"))


class _NoTransfer:
    def forward(self, a, b):
        return b

    def backward(self, b, a):
        return a


def main(sizes):
    comm = MPI.COMM_WORLD
    methods = ["packed", "alltoallw", "none"] if comm.Get_size() > 1 else ["-"]
    for n in sizes:
        row = dict(n=n, ranks=comm.Get_size())
        for method in methods:
            os.environ["PHAGOMPI_TRANSFER"] = "alltoallw" if method == "alltoallw" else "packed"
            g = Grid((n, n, n), 0.8)
            if method == "none":
                g._fft.transfers = [_NoTransfer() for _ in g._fft.transfers]
            row[f"floor_ms_{method}"] = round(transform_floor(g, 14, 10, repeat=REPEAT), 1)
            g.close()
        if comm.Get_rank() == 0:
            print("RESULT " + json.dumps(row), flush=True)


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [128])
