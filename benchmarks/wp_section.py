"""One section of ``phagompi bench wp`` on its own, its cases cut to some schemes, with the table
and the JSON the study writes (docs/benchmarks.md, "`sbdf2` and `hybrid` in the study"):

    PYTHONPATH=src .venv/bin/python benchmarks/wp_section.py demo OUT.json adaptive sbdf2 hybrid
    PYTHONPATH=src .venv/bin/python benchmarks/wp_section.py sphere OUT.json     # every case
    TOLS=1e-3,1e-4,1e-5 ... demo OUT.json adaptive sbdf2 hybrid      # those tolerances only

The section's reference and A_full are the study's; the cases run one after the other in this
process, in the study's order (for ``demo`` with tolerance schemes only: tol by tol, the schemes
alternating)."""
import os
import sys

from mpi4py import MPI

from phagompi.runs import workprecision as wp

name, out, schemes = sys.argv[1], sys.argv[2], sys.argv[3:]
cfg = dict(wp.FULL["scenes"][f"{name} dx 0.8"])
if schemes:
    cases = [c for c in cfg["cases"] if c[0] in schemes and c[2:] == ("implicit", "float64")]
    if all(c[0] in wp.TOLERANCE_SCHEMES for c in cases):     # tol by tol, schemes alternating
        cases.sort(key=lambda c: (-c[1], schemes.index(c[0])))
    cfg["cases"] = cases
if os.environ.get("TOLS"):
    tols = [float(t) for t in os.environ["TOLS"].split(",")]
    cfg["cases"] = [c for c in cfg["cases"] if c[0] not in wp.TOLERANCE_SCHEMES or c[1] in tols]
comm = MPI.COMM_WORLD
log = print if comm.Get_rank() == 0 else (lambda *a: None)      # one copy of each line
res = {"ranks": comm.Get_size(), "quick": False,
       "scenes": {f"{name} dx 0.8": wp.study_scene(cfg, log, comm)}}
log(wp.table(res), flush=True)
if comm.Get_rank() == 0:
    wp.write_json(res, out)
