"""When does a scene's A_full reference blow up, at each of several step sizes?  The model time
of the first non-finite step at each ``reference_dt`` (docs/model.md: the same model time at two
step sizes is the model's blow-up, not the step's):

    .venv/bin/python tools/reference_blowup.py SCENE DT1,DT2,... [KEY=VALUE ...]
    .venv/bin/python tools/reference_blowup.py demo 0.8,0.4,0.2
    .venv/bin/python tools/reference_blowup.py sphere 0.02,0.01 particles.0.radius=5 \\
        model.alpha=8 "cell.center=[19.2,19.2,18.4]" "grid.n=[48,48,64]" grid.dx=0.8
"""

import sys
import time

from mpi4py import MPI

from phagompi.setup.scene import SceneError, load_scene
from phagompi.runs import reference


def main(argv):
    scene = load_scene(argv[0], argv[2:])
    ref = reference.reference_scene(scene, 0)
    for dt in (float(x) for x in argv[1].split(",")):
        ref["numerics"]["reference_dt"] = dt
        wall = time.perf_counter()
        try:
            e = reference.run_reference(ref, MPI.COMM_WORLD, lambda *a: None)
            line = f"finite to t = {e['t']:g} s, A_full {e['A_full']:.6g}"
        except reference.NonFinite as exc:
            line = f"non-finite at t = {exc.t:.6g} s ({exc.field})"
        except SceneError as exc:
            line = f"{type(exc).__name__}: {exc}"
        if MPI.COMM_WORLD.Get_rank() == 0:
            print(f"reference_dt {dt:g}: {line} ({time.perf_counter() - wall:.0f} s wall)", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
