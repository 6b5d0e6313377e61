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
* memory: the arrays a run holds (:func:`estimate_memory`) fit in the memory available to the
  ranks of each node (``MemAvailable``, or the cgroup limit when smaller), or on the GPU.

Particles presented later (``appear_time > 0``) without an explicit centre are placed against
the cell as it is then; their box fit is checked when they are presented.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy

from phagompi.core.errors import ResourceError
from phagompi.physics.geometry import Sphere, Spherocylinder, Spheroid, particle_shape, place_particle
from phagompi.physics.static_fields import interface_width
from phagompi.setup.scene import SceneError

MiB = 2.0 ** 20
GiB = 2.0 ** 30
# lattice points per axis at most when testing two shapes for a common point
OVERLAP_SAMPLES = 96
# headroom per rank beyond the arrays: the interpreter, numpy, MPI, FFTW, numba's compiled
# kernels, h5py (measured: docs/errors.md)
LIBRARY_BYTES = 260 * MiB


# ---------------------------------------------------------------------------- geometry
def box_lengths(scene):
    """The box lengths N * dx per axis, micron (as :class:`Grid` computes them)."""
    dx = float(scene["grid"]["dx"])
    return tuple(n * dx for n in scene["grid"]["n"])


def cell_center(scene, lengths):
    """cell.center, or the box centre; on a substrate, the cell starts resting on its surface."""
    c = scene["cell"]["center"]
    if c is not None:
        return numpy.asarray(c, dtype=float)
    c = [0.5 * L for L in lengths]
    if scene["substrate"]["enabled"]:
        c[2] = scene["substrate"]["height"] + scene["cell"]["radius"]
    return numpy.asarray(c, dtype=float)


def half_extents(shape):
    """How far ``shape`` reaches from its centre along x, y and z: its support along each axis
    (a spheroid's sqrt(a^2 (1 - n_i^2) + c^2 n_i^2), a spherocylinder's r + L |n_i| / 2)."""
    return numpy.array([shape.extent(e) for e in numpy.eye(3)])


def check_inside(lengths, name, center, half, margin):
    """Refuse a body reaching within ``margin`` of a face of the box (its field would wrap)."""
    center, half = numpy.asarray(center, dtype=float), numpy.asarray(half, dtype=float)
    for axis in range(3):
        lo, hi = center[axis] - half[axis] - margin, center[axis] + half[axis] + margin
        if lo < 0 or hi > lengths[axis]:
            reach = ", ".join(f"{h:.3g}" for h in half)
            raise SceneError(f"{name} (centre {_fmt(center)}, reach {reach} um along x, y, z) does "
                             f"not fit in the box {_fmt(lengths)} um with a margin of {margin:.2g} "
                             f"um; enlarge grid.n or move it")


def _fmt(values):
    return "[" + ", ".join(f"{v:.4g}" for v in values) + "]"


def cell_depth_limit(scene):
    """How deep a particle may start inside the cell's initial sphere: one interface width
    sqrt(8 D_rho) of the cell (2 um for table 1's D_rho = 0.5), where rho is still below 0.88:
    inside the diffuse boundary, not in the bulk."""
    return interface_width(scene["model"]["D_rho"])


def _shrunk(shape, by):
    """``shape`` with its surface moved inward by ``by`` (None when nothing is left)."""
    if isinstance(shape, Sphere):
        return Sphere(shape.center, shape.radius - by) if shape.radius > by else None
    if isinstance(shape, Spheroid):
        if min(shape.a, shape.c) <= by:
            return None
        return Spheroid(shape.center, shape.a - by, shape.c - by, shape.axis)
    if shape.radius <= by:
        return None
    return Spherocylinder(shape.center, shape.radius - by, shape.length, shape.axis)


def shapes_intersect(a, b, spacing):
    """Do the shapes ``a`` and ``b`` share a point of a lattice of about ``spacing`` (at most
    OVERLAP_SAMPLES per axis) over the intersection of their bounding boxes?"""
    ca, cb = numpy.asarray(a.center, float), numpy.asarray(b.center, float)
    lo = numpy.maximum(ca - half_extents(a), cb - half_extents(b))
    hi = numpy.minimum(ca + half_extents(a), cb + half_extents(b))
    if numpy.any(lo >= hi):
        return False
    axes = []
    for i in range(3):
        count = int(min(OVERLAP_SAMPLES, max(2, math.ceil((hi[i] - lo[i]) / spacing))))
        axes.append(lo[i] + (numpy.arange(count) + 0.5) * (hi[i] - lo[i]) / count)
    x, y, z = numpy.meshgrid(*axes, indexing="ij", sparse=True)
    both = a.inside(x - ca[0], y - ca[1], z - ca[2]) & b.inside(x - cb[0], y - cb[1], z - cb[2])
    return bool(numpy.any(both))


def placed_bodies(scene):
    """(cell centre, {particle index: shape}) of the particles whose place is known before the
    run (present at t = 0, or given a centre); computed on a copy, the scene is left as it is."""
    lengths = box_lengths(scene)
    center = cell_center(scene, lengths)
    rc = scene["cell"]["radius"]
    shapes = {}
    for i, p in enumerate(scene["particles"]):
        if p["appear_time"] > 0 and p["center"] is None:
            continue
        shapes[i] = place_particle(copy.deepcopy(p), center, lambda e: rc)
    return center, shapes


def check_geometry(scene):
    """Box fit of the cell and the placed particles; overlaps of bodies and the cell depth."""
    lengths = box_lengths(scene)
    m = scene["model"]
    center, shapes = placed_bodies(scene)
    rc = scene["cell"]["radius"]
    check_inside(lengths, "the cell", center, [rc] * 3, interface_width(m["D_rho"]))
    for i, shape in shapes.items():
        check_inside(lengths, f"particles.{i}", shape.center, half_extents(shape),
                     interface_width(m["D_phi"]))
    dx = float(scene["grid"]["dx"])
    spacing = 0.25 * dx
    items = sorted(shapes.items())
    for k, (i, a) in enumerate(items):
        for j, b in items[k + 1:]:
            sa, sb = _shrunk(a, 0.25 * dx), _shrunk(b, 0.25 * dx)
            if sa is not None and sb is not None and shapes_intersect(sa, sb, spacing):
                raise SceneError(f"particles.{i} and particles.{j} overlap (centres "
                                 f"{_fmt(a.center)} and {_fmt(b.center)} um); move them apart")
    s = scene["substrate"]
    if s["enabled"]:
        for i, a in items:
            bottom = a.center[2] - half_extents(a)[2]
            if bottom < s["height"] - 0.5 * dx:
                raise SceneError(f"particles.{i} reaches into the substrate (lowest point z = "
                                 f"{bottom:.3g} um, substrate.height = {s['height']:g} um); "
                                 "raise it")
    depth = cell_depth_limit(scene)
    core = Sphere(center, rc - depth) if rc > depth else None
    for i, a in items:
        if scene["particles"][i]["appear_time"] > 0 or core is None:
            continue
        if shapes_intersect(core, a, min(spacing, 0.1 * rc)):
            raise SceneError(f"particles.{i} starts inside the cell, deeper than {depth:.3g} um "
                             f"below its surface (centre {_fmt(a.center)} um, cell radius {rc:g} "
                             f"um at {_fmt(center)}); raise particles.{i}.gap or move it")


def check_reference_fits(scene):
    """The A_full reference puts each particle at the box centre inside a shell of the cell's
    volume plus the particle's, radius (r_c^3 + r_eq^3)^(1/3); it needs 2 um to the box faces."""
    if scene["numerics"]["reference"] != "auto":
        return
    lengths = box_lengths(scene)
    rc = scene["cell"]["radius"]
    for i, p in enumerate(scene["particles"]):
        probe = dict(p, axis=p["axis"] if p["axis"] is not None else [0.0, 0.0, 1.0])
        r_eq = (3.0 * particle_shape(probe, numpy.zeros(3)).volume / (4.0 * math.pi)) ** (1 / 3)
        r_out = (rc ** 3 + r_eq ** 3) ** (1.0 / 3.0)
        if r_out + 2.0 > 0.5 * min(lengths):
            raise SceneError(f"reference run for A_full of particles.{i}: the engulfing shell "
                             f"(radius {r_out:.3g} um) does not fit in the box {_fmt(lengths)} um; "
                             "enlarge grid.n")


# ---------------------------------------------------------------------------- backend and time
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


# ---------------------------------------------------------------------------- memory
def _split(count, parts):
    return -(-count // parts)


def local_sizes(scene, ranks, padded=False):
    """(largest local real block, largest local spectral block) in points on ``ranks`` ranks,
    of the grid or (``padded``) of its 3/2-padded twin, and the FFT stages of its plan."""
    from mpi4py import MPI  # noqa: PLC0415

    n = list(scene["grid"]["n"])
    if padded:
        n = [int(math.ceil(1.5 * v)) for v in n]
    if scene["numerics"]["decomposition"] == "slab" or ranks == 1:
        dims = [ranks, 1]
    else:
        dims = MPI.Compute_dims(ranks, 2)
    spec = [n[0], n[1], n[2] // 2 + 1]
    nr = _split(n[0], dims[0]) * _split(n[1], dims[1]) * n[2]
    ns = spec[0] * _split(spec[1], dims[0]) * _split(spec[2], dims[1])
    # one collapsed stage on one rank; the 3/2 plans do not collapse
    stages = 1 if ranks == 1 and scene["numerics"]["dealias"] != "3/2" else (2 if dims[1] == 1 else 3)
    return nr, ns, stages


def array_counts(scene):
    """(real arrays, complex spectral arrays, real spectral arrays) a run holds at its peak, per
    rank, counted from the code: the state and the integrator's stages and factors, the bodies'
    fields (Phi, Psi, grad Phi, the projector's normal), the summed body terms, the model's work
    arrays, the grid's wavenumbers and masks, the operators' scratch and the observables'
    temporaries (FFT buffers are added by :func:`estimate_memory`)."""
    m, t = scene["model"], scene["time"]
    particles = [p for p in scene["particles"]]
    sub = scene["substrate"]["enabled"]
    betas = [p["beta"] for p in particles] + ([scene["substrate"]["beta"]] if sub else [])
    actin = m["alpha"] > 0 or any(b > 0 for b in betas)
    sources = sum(1 for b in betas if b > 0)
    nf = 4 if actin else 1
    bodies = len(particles) + sub
    real = 0
    real += 4 * bodies + 3 * sources                        # Phi, grad Phi; normal where beta > 0
    real += sum(1 for p in particles if p["D_psi"] is not None and p["D_psi"] != m["D_phi"])
    real += 3 + 1 + (1 if actin else 0)                     # sum kappa grad Phi, sum lambda Phi^2, sink
    real += sources + (1 if sources else 0)                 # beta Psi per source, their sum
    real += 5 + 3 * actin + max(0, sources - 1)             # the model's work arrays
    real += 3                                               # observables' temporaries
    schemes = {"paper": (2, 1), "etdrk2": (4, 3), "adaptive": (6, 12)}
    stages, factors = schemes[t["scheme"]]
    if scene["numerics"]["reference"] == "auto" and particles:
        stages, factors = max(stages, 4), max(factors, 3)   # the reference runs ETDRK2
    spectral = stages * nf + 1                              # state, stages; the operators' scratch
    real_spectral = factors * (2 if actin else 1) + 2 + (scene["numerics"]["dealias"] == "2/3")
    return real, spectral, real_spectral


def estimate_memory(scene, ranks):
    """Bytes of arrays per rank (the largest rank) a run of ``scene`` on ``ranks`` ranks holds
    at its peak, FFT buffers included, libraries not (:data:`LIBRARY_BYTES`)."""
    itemsize = 4 if scene["numerics"]["dtype"] == "float32" else 8
    nr, ns, stages = local_sizes(scene, ranks)
    real, spectral, real_spectral = array_counts(scene)
    if scene["numerics"]["backend"] == "cupy":
        fft = 2 * 2 * ns                # cuFFT: a new output per transform and its work area
    else:
        fft = nr + 2 * (2 * stages - 1) * ns      # FFTW: the plan's real array, complex stages
    if scene["numerics"]["dealias"] == "3/2":     # the fields live on the padded grid
        pr, ps, pstages = local_sizes(scene, ranks, padded=True)
        nr, fft = pr, fft + pr + 2 * (2 * pstages - 1) * ps
    return itemsize * (nr * real + ns * (2 * spectral + real_spectral) + fft)


def available_host_memory():
    """Bytes this node can still give: MemAvailable, or the cgroup's limit minus its usage
    when that is smaller; None where neither can be read."""
    values = []
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                values.append(int(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    for limit, usage in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                         ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                          "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        try:
            text = Path(limit).read_text().strip()
            if text != "max" and int(text) < 2 ** 60:
                values.append(int(text) - int(Path(usage).read_text().strip()))
            break
        except (OSError, ValueError):
            continue
    return min(values) if values else None


def available_gpu_memory():
    """Free bytes on the current GPU (CuPy's ``memGetInfo``) plus what CuPy's pool holds."""
    import cupy  # noqa: PLC0415

    free, _total = cupy.cuda.runtime.memGetInfo()
    try:
        pool = cupy.get_default_memory_pool()
        free += pool.total_bytes() - pool.used_bytes()
    except AttributeError:
        pass
    return int(free)


HINT = ("use more ranks on more nodes, numerics.dtype = \"float32\" (half the memory) or a "
        "smaller grid.n")


def check_memory(scene, comm):
    """Refuse a run whose arrays do not fit: per node for the numpy backend (the ranks of a node
    share its memory), on the GPU for cupy.  The decision is the same on every rank."""
    from mpi4py import MPI  # noqa: PLC0415

    ranks = comm.Get_size()
    per_rank = estimate_memory(scene, ranks)
    if scene["numerics"]["backend"] == "cupy":
        need, avail = per_rank, available_gpu_memory()
        if need > avail:
            raise ResourceError(f"grid.n = {scene['grid']['n']}: the run needs about "
                                f"{per_rank / GiB:.3g} GiB of GPU memory, {avail / GiB:.3g} GiB "
                                f"are free on the GPU; {HINT}")
        return per_rank
    node = comm.Split_type(MPI.COMM_TYPE_SHARED)
    try:
        local = node.Get_size()
        avail = node.bcast(available_host_memory() if node.Get_rank() == 0 else None, root=0)
    finally:
        node.Free()
    need = local * (per_rank + LIBRARY_BYTES)
    ok = comm.allreduce(avail is None or need <= avail, op=MPI.LAND)
    if not ok:
        worst = comm.allreduce((need - (avail or 0), need, avail or 0, local), op=MPI.MAX)
        _, need, avail, local = worst
        raise ResourceError(f"grid.n = {scene['grid']['n']}: the run needs about "
                            f"{per_rank / GiB:.3g} GiB of arrays per rank ({need / GiB:.3g} GiB "
                            f"for the {local} rank(s) of a node, libraries included), "
                            f"{avail / GiB:.3g} GiB are available there; {HINT}")
    return per_rank


# ---------------------------------------------------------------------------- all of it
def preflight(scene, comm):
    """Every cheap check of a resolved scene (module docstring), in order; raises the first
    refusal.  Returns the estimated bytes of arrays per rank."""
    check_backend(scene, comm.Get_size())
    check_time(scene)
    check_geometry(scene)
    check_reference_fits(scene)
    return check_memory(scene, comm)
