"""The pre-flight memory estimate against the measured peak RSS of a short run (docs/errors.md).

    PYTHONPATH=src python benchmarks/memory_estimate.py 96 paper
    PYTHONPATH=src mpirun -n 2 python benchmarks/memory_estimate.py 128 etdrk2 [KEY=VALUE ...]

The demo scene at N^3 (dx 0.8, cell centred), ``numerics.reference = none``, five steps with a
checkpoint; prints the estimate (arrays + LIBRARY_BYTES per rank) and the largest peak RSS over
the ranks (getrusage).  One run per process: the peak RSS never goes down.
"""

import contextlib
import io
import resource
import sys
import tempfile

from mpi4py import MPI

from phagompi.runs.run import run_scene
from phagompi.setup.memory import LIBRARY_BYTES, estimate_memory
from phagompi.setup.scene import load_scene

comm = MPI.COMM_WORLD
n, scheme, extra = int(sys.argv[1]), sys.argv[2], sys.argv[3:]
L = 0.8 * n
overrides = [f"grid.n={n}", f"time.scheme={scheme}", "time.dt=0.01", "time.t_end=0.05",
             "time.output_every=0.05", f"cell.center=[{L / 2},{L / 2},{L / 2 - 3}]",
             "numerics.reference=none", "output.checkpoint_every=0.05"] + extra
est = estimate_memory(load_scene("demo", overrides), comm.Get_size())
out = comm.bcast(tempfile.mkdtemp(prefix="phagompi-mem-") if comm.Get_rank() == 0 else None)
with contextlib.redirect_stdout(io.StringIO()):
    run_scene("demo", overrides, out + "/run")
peak = comm.allreduce(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024, op=MPI.MAX)
if comm.Get_rank() == 0:
    MiB = 2.0 ** 20
    print(f"{n}^3 {scheme} {' '.join(extra)} on {comm.Get_size()} rank(s): estimate "
          f"{(est + LIBRARY_BYTES) / MiB:.0f} MiB (arrays {est / MiB:.0f}), peak RSS "
          f"{peak / MiB:.0f} MiB, ratio {(est + LIBRARY_BYTES) / peak:.2f}")
