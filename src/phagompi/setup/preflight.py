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
  smaller), or on the GPU.

The geometric checks live in :mod:`phagompi.setup.geometry_checks`, the memory model in
:mod:`phagompi.setup.memory`, the operating system's and the GPU's word on free memory in
:mod:`phagompi.setup.memory_probes`.

Particles presented later (``appear_time > 0``) without an explicit centre are placed against
the cell as it is then; their box fit is checked when they are presented.
"""

from __future__ import annotations

from phagompi.setup.geometry_checks import (cell_center, check_geometry, check_inside,
                                            check_reference_fits, half_extents, placed_bodies)
from phagompi.setup.memory import check_memory
from phagompi.setup.scene import SceneError

# the geometric helpers other modules take from here (their home: setup/geometry_checks.py)
__all__ = ["cell_center", "check_backend", "check_inside", "check_time", "half_extents",
           "placed_bodies", "preflight"]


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


def preflight(scene, comm):
    """Every cheap check of a resolved scene (module docstring), in order; raises the first
    refusal.  Returns the estimated bytes of arrays per rank."""
    check_backend(scene, comm.Get_size())
    check_time(scene)
    check_geometry(scene)
    check_reference_fits(scene)
    return check_memory(scene, comm)
