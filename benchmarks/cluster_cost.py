"""What a step costs, what it sends, and what the paper's reproduction costs on a cluster
(docs/cluster.md).

Measurements (each writes one JSON file; run on a quiet machine):

    PYTHONPATH=src python benchmarks/cluster_cost.py steps --n 64 128 256 --steps 10 5 3 --json D/steps-1.json
    PYTHONPATH=src python benchmarks/cluster_cost.py steps --n 32 48 96 --steps 20 20 10 --json D/b/steps-1.json
    PYTHONPATH=src mpirun -n 2 python benchmarks/cluster_cost.py steps --n 64 128 --json D/steps-2.json
    PYTHONPATH=src mpirun -n 2 python benchmarks/cluster_cost.py steps --n 256 --steps 2 --json D/b/steps-2.json
    PYTHONPATH=src mpirun -n 4 python benchmarks/cluster_cost.py steps --n 64 128 --json D/steps-4.json
    PYTHONPATH=src mpirun -n 2 python benchmarks/cluster_cost.py network --json D/net-2.json
    PYTHONPATH=src python benchmarks/cluster_cost.py report D      # the tables of docs/cluster.md

(``report`` reads every ``steps-*.json`` and ``net-*.json`` under D, subdirectories included.)

``steps`` times, per size, trial steps of the benchmark scene (``phagompi bench step``'s: the
built-in sphere scene, box 102.4 um, one r_p 10 bead with actin, the implicit volume
constraint) for three schemes, each step with the finite check a run makes after it:
``paper`` at the paper's fixed dt 1e-3 s; ``etdrk2`` at a fixed dt (what ``bench step
--scheme etdrk2`` times, and the A_full reference runs); ``adaptive`` with a new dt every step,
as in a run, so its exponential factors are recomputed every step (the factor cache holds only
the last four step sizes).  It counts, for one step of each, the transforms (by instrumenting the
grid), the MPI reductions (a counting proxy around the grid's communicator) and, on several
ranks, the bytes each rank sends to other ranks in the pencil transposes (the sizes of the MPI
subarray datatypes of mpi4py-fft's ``Transfer`` objects, the ``Alltoallw`` the transposes are,
as the decomposition gives them), summed over the other ranks of each sub-communicator, and
the wall time spent in those ``Alltoallw`` calls (the grid's ``transposes``, timed).

``network`` measures this machine's MPI "network" (shared memory): a ping-pong between ranks 0
and 1 (latency and bandwidth from a straight-line fit of the half round trip), and an
``Alltoall`` over all ranks.

The code, by concept, in benchmarks/cluster/: ``decomposition.py`` (the pure functions giving
the bytes of the transposes from the decomposition alone; ``tests/test_cluster_cost.py``
checks them against mpi4py-fft's datatypes), ``models.py`` (the stated models: ``CLUSTER``,
``GPU``, ``RUNS``), ``harness.py`` (the measurements) and ``report.py`` (which combines the
measurements with the models into the tables of docs/cluster.md: every model number it prints
is a projection or an estimate, not a measurement).  This file is the command line.
"""

from __future__ import annotations

import argparse
import sys

from cluster.harness import count_elementwise, measure_network, measure_steps
from cluster.report import report

def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("steps")
    s.add_argument("--n", type=int, nargs="+", default=[64, 128])
    s.add_argument("--steps", type=int, nargs="+", default=[5])
    s.add_argument("--schemes", nargs="+", default=["paper", "etdrk2", "adaptive"])
    s.add_argument("--json")
    s2 = sub.add_parser("network")
    s2.add_argument("--json")
    s3 = sub.add_parser("report")
    s3.add_argument("directory")
    s4 = sub.add_parser("elementwise")
    s4.add_argument("--n", type=int, default=32)
    a = ap.parse_args(argv)
    if a.cmd == "steps":
        steps = a.steps + [a.steps[-1]] * (len(a.n) - len(a.steps))
        measure_steps(a.n, steps, a.schemes, a.json)
    elif a.cmd == "network":
        measure_network(a.json)
    elif a.cmd == "elementwise":
        print(count_elementwise(a.n))
    else:
        report(a.directory)


if __name__ == "__main__":
    sys.exit(main())
