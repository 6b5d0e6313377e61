"""Pre-flight: every check of a resolved scene that needs no heavy work, before any is done.

``phagompi run`` and ``phagompi resume`` call :func:`preflight` first: before the A_full
reference run, before the output directory is made and before any field is allocated.  Each
refusal is one line naming the field (:class:`SceneError`) or the memory (:class:`ResourceError`),
the same on every rank.  What is checked, in this order (docs/errors.md lists them with the
reasons):

* the backend: CuPy importable and a GPU present for ``numerics.backend = "cupy"``, which runs
  on one rank and without 3/2 dealiasing; enough points per axis for the number of ranks;
* time: with a fixed-step scheme ``time.t_end`` is a whole number of ``time.dt``;
* the box: the cell and every particle placed at t = 0 fit in the periodic box with a margin of
  their interface width, along each axis by their real extent there (:func:`half_extents`);
* overlaps: no two bodies (particles, substrate) interpenetrate by more than half a grid
  spacing, and no particle present at t = 0 reaches deeper than :func:`cell_depth_limit` (one
  interface width of the cell) into the cell's initial sphere.  A particle placed with gap 0
  touches the cell: the diffuse profiles overlap by design, the sharp shapes do not;
* the reference: the engulfing shell of the A_full reference run fits in the box;
* memory: the arrays a run holds (:func:`phagompi.setup.memory.estimate_memory`) fit in the
  memory available to the ranks of each node (``MemAvailable``, or the cgroup limit when
  smaller), or on the GPU;
* run time: not a refusal but a warning on stderr (:func:`warn_run_time`), before the A_full
  reference and the set-up, when a run of the scene to ``time.t_end`` is estimated at over an
  hour (:func:`estimate_run_seconds`), with a smaller grid of the same box to try.

The geometric checks live in :mod:`phagompi.setup.geometry_checks`, the memory model in
:mod:`phagompi.setup.memory`, the operating system's and the GPU's word on free memory in
:mod:`phagompi.setup.memory_probes`.

Particles presented later (``appear_time > 0``) without an explicit centre are placed against
the cell as it is then; their box fit is checked when they are presented.
"""

from __future__ import annotations

import math
import sys

from phagompi.core.comm import print0
from phagompi.setup.geometry_checks import (cell_center, check_geometry, check_inside,
                                            check_reference_fits, half_extents, placed_bodies)
from phagompi.setup.symmetry import check_symmetry
from phagompi.setup.memory import check_memory
from phagompi.setup.scene import SceneError

# the geometric helpers other modules take from here (their home: setup/geometry_checks.py)
__all__ = ["cell_center", "check_backend", "check_inside", "check_time", "estimate_run_seconds",
           "half_extents", "placed_bodies", "preflight", "warn_run_time"]

#: The step cost on one rank, microseconds per grid point per trial step, by points per rank:
#: docs/cluster.md section 1 (one core of the 2-core development machine, the sphere scene at
#: 32^3, 64^3, 128^3 and 256^3).  ``sbdf2`` and ``hybrid`` are costed as ``adaptive``.
STEP_US_PER_POINT = {
    "paper": ((32 ** 3, 0.0916), (64 ** 3, 0.119), (128 ** 3, 0.110), (256 ** 3, 0.245)),
    "etdrk2": ((32 ** 3, 0.177), (64 ** 3, 0.155), (128 ** 3, 0.191), (256 ** 3, 0.532)),
    "adaptive": ((32 ** 3, 0.240), (64 ** 3, 0.194), (128 ** 3, 0.277), (256 ** 3, 0.682)),
}
#: Trial steps per model second of an adaptive scheme at tol 1e-4 (docs/cluster.md section 4,
#: the Fig. 2 scene): 14.2 in the first 50 s, 10.55 after.
ADAPTIVE_STEPS_PER_S = ((50.0, 14.2), (math.inf, 10.55))
#: Above this estimate (seconds) ``phagompi run`` warns.
RUN_TIME_WARNING_S = 3600.0



def check_backend(scene, ranks):
    """The array backend can run here on ``ranks`` ranks, and the grid splits over them."""
    nm = scene["numerics"]
    if nm["backend"] == "cupy":
        from phagompi.core.backend import get_backend  # noqa: PLC0415
        get_backend("cupy")                           # BackendError: CuPy or the GPU missing
        if ranks != 1:
            raise SceneError(f"numerics.backend = 'cupy' runs on one rank; this run has {ranks}")
        if nm["dealias"] == "3/2":
            raise SceneError("numerics.dealias = '3/2' needs mpi4py-fft: not available with "
                             "numerics.backend = 'cupy'")
    n = scene["grid"]["n"]
    if ranks > n[0] or (nm["decomposition"] == "pencil" and ranks > n[0] * n[1]):
        raise SceneError(f"grid.n = {n}: too few points for {ranks} ranks")


def check_time(scene):
    """With a fixed step, t_end must be a whole number of steps (the loop's own test)."""
    t = scene["time"]
    if t["scheme"] == "adaptive":
        return
    steps = int(round(t["t_end"] / t["dt"]))
    if abs(steps * t["dt"] - t["t_end"]) > 1e-9 * max(1.0, t["t_end"]):
        raise SceneError(f"time.t_end = {t['t_end']:g}: must be a multiple of time.dt = "
                         f"{t['dt']:g} (nearest: {steps * t['dt']:g})")


def _us_per_point(scheme, points):
    """The table's cost per point at ``points`` per rank, log-linear between its rows, held at
    its ends."""
    rows = STEP_US_PER_POINT.get(scheme, STEP_US_PER_POINT["adaptive"])
    if points <= rows[0][0]:
        return rows[0][1]
    for (n0, c0), (n1, c1) in zip(rows, rows[1:]):
        if points <= n1:
            f = math.log(points / n0) / math.log(n1 / n0)
            return c0 + f * (c1 - c0)
    return rows[-1][1]


def trial_steps(scene):
    """The trial steps of a run of ``scene`` from t = 0 to time.t_end: t_end / dt for a fixed
    step, :data:`ADAPTIVE_STEPS_PER_S` for the adaptive schemes."""
    from phagompi.core.timesteppers import SCHEMES  # noqa: PLC0415

    t = scene["time"]
    if not SCHEMES[t["scheme"]].adaptive:
        return t["t_end"] / t["dt"]
    steps, start = 0.0, 0.0
    for until, rate in ADAPTIVE_STEPS_PER_S:
        steps += rate * max(0.0, min(t["t_end"], until) - start)
        start = until
    return steps


def estimate_run_seconds(scene, ranks=1):
    """Wall seconds of a run of ``scene`` to time.t_end on ``ranks`` ranks, at this project's
    measured one-rank step costs (:data:`STEP_US_PER_POINT`) for the points of one rank: the
    time steps alone.  The set-up, the outputs, the transposes between ranks and the A_full
    reference run (:func:`estimate_reference_seconds`) are not counted, so it is low where they
    weigh (the demo: about 6 s on one rank against a 14 s run), and made for the long runs
    :func:`warn_run_time` warns of."""
    points = math.prod(scene["grid"]["n"]) / ranks
    if scene["numerics"]["dealias"] == "3/2":
        points *= 1.5 ** 3
    return trial_steps(scene) * points * _us_per_point(scene["time"]["scheme"], points) * 1e-6


def estimate_reference_seconds(scene, ranks=1):
    """Wall seconds of the A_full reference runs of ``scene`` when none is cached: one per
    particle with ``numerics.reference = "auto"``, each at least 20 s of model time in ETDRK2
    steps of ``numerics.reference_dt`` on the run's grid."""
    nm = scene["numerics"]
    if nm["reference"] != "auto" or not scene["particles"]:
        return 0.0
    points = math.prod(scene["grid"]["n"]) / ranks
    if nm["dealias"] == "3/2":
        points *= 1.5 ** 3
    steps = 20.0 / nm["reference_dt"]
    return len(scene["particles"]) * steps * points * _us_per_point("etdrk2", points) * 1e-6


def human_time(seconds):
    """``42 s``, ``12 min``, ``3.4 h``, ``2.1 days``."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} days"


def smaller_grid(scene, ranks=1, limit=RUN_TIME_WARNING_S):
    """(n, dx, seconds): the grid of the same box with n halved (dx doubled) until the estimate
    is under ``limit``, or n would go below 32 points per axis; None when it cannot halve."""
    import copy  # noqa: PLC0415

    s = copy.deepcopy(scene)
    best = None
    while min(s["grid"]["n"]) >= 64 and all(v % 2 == 0 for v in s["grid"]["n"]):
        s["grid"]["n"] = [v // 2 for v in s["grid"]["n"]]
        s["grid"]["dx"] = s["grid"]["dx"] * 2
        best = (list(s["grid"]["n"]), s["grid"]["dx"], estimate_run_seconds(s, ranks))
        if best[2] < limit:
            break
    return best


def warn_run_time(scene, comm, limit=RUN_TIME_WARNING_S, file=None):
    """One warning on stderr (rank 0) when :func:`estimate_run_seconds` is over ``limit``:
    the estimate and a smaller grid of the same box to try.  Returns the estimate, seconds."""
    ranks = comm.Get_size()
    est = estimate_run_seconds(scene, ranks)
    if est <= limit or scene["numerics"]["backend"] != "numpy":     # the table is the CPU's
        return est
    g, t = scene["grid"], scene["time"]
    n = g["n"]
    grid = f"{n[0]}^3" if len(set(n)) == 1 else "x".join(str(v) for v in n)
    ref = estimate_reference_seconds(scene, ranks)
    text = (f"phagompi: warning: this run ({grid} at dx {g['dx']:g}, {t['scheme']}, to t_end "
            f"{t['t_end']:g} s, {ranks} rank(s)) is estimated at about {human_time(est)} of time "
            "steps on one core per rank of the development machine (docs/cluster.md)"
            + (f", and its A_full reference at about {human_time(ref)} more where not cached"
               if ref > 0 else ""))
    small = smaller_grid(scene, ranks, limit)
    if small is not None:
        sn, sdx, st = small
        text += (f"; to try a smaller grid of the same box (about {human_time(st)}): --set "
                 f"'grid.n=[{sn[0]},{sn[1]},{sn[2]}]' --set grid.dx={sdx:g} (a coarser grid "
                 "has a larger space error: docs/convergence.md)")
    print0(text, file=sys.stderr if file is None else file, comm=comm)
    return est


def preflight(scene, comm):
    """Every cheap check of a resolved scene (module docstring), in order; raises the first
    refusal, then warns of a run estimated at over an hour.  Returns the estimated bytes of
    arrays per rank."""
    check_backend(scene, comm.Get_size())
    check_time(scene)
    check_geometry(scene)
    check_symmetry(scene)
    check_reference_fits(scene)
    nbytes = check_memory(scene, comm)
    warn_run_time(scene, comm)
    return nbytes
