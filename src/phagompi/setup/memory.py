"""The memory model of a run: the bytes of arrays per rank a resolved scene needs at its peak
(:func:`estimate_memory`), counted from the declarations of what holds them (the model's
terms, bodies and work arrays, the integrator's stages and factors, the FFT plans), and the
check that they fit in what the ranks of a node, or the GPU, can give (:func:`check_memory`).

Measured against numpy's traced allocations: tests/test_preflight.py; the libraries' own
memory per rank (:data:`LIBRARY_BYTES`): docs/errors.md.
"""

from __future__ import annotations

import math

from phagompi.core.errors import ResourceError
from phagompi.core.fft import transfer_method
from phagompi.core.kernels import jit
from phagompi.core.timesteppers import SCHEMES
from phagompi.physics.model import DRIFT_ARRAYS, Body, Parameters, held_arrays
from phagompi.setup import memory_probes

MiB = 2.0 ** 20
GiB = 2.0 ** 30
# headroom per rank beyond the arrays: the interpreter, numpy, MPI, FFTW, numba's compiled
# kernels, h5py (measured: docs/errors.md)
LIBRARY_BYTES = 260 * MiB


def _split(count, parts):
    return -(-count // parts)


def process_dims(scene, ranks):
    """The plan's processor grid [p0, p1] on ``ranks`` ranks (slab: [ranks, 1])."""
    from mpi4py import MPI  # noqa: PLC0415

    if scene["numerics"]["decomposition"] == "slab" or ranks == 1:
        return [ranks, 1]
    return MPI.Compute_dims(ranks, 2)


def local_sizes(scene, ranks, padded=False):
    """(largest local real block, largest local spectral block) in points on ``ranks`` ranks,
    of the grid or (``padded``) of its 3/2-padded twin, and the FFT stages of its plan."""
    n = list(scene["grid"]["n"])
    if padded:
        n = [int(math.ceil(1.5 * v)) for v in n]
    dims = process_dims(scene, ranks)
    spec = [n[0], n[1], n[2] // 2 + 1]
    nr = _split(n[0], dims[0]) * _split(n[1], dims[1]) * n[2]
    ns = spec[0] * _split(spec[1], dims[0]) * _split(spec[2], dims[1])
    # one collapsed stage on one rank; the 3/2 plans do not collapse
    stages = 1 if ranks == 1 and scene["numerics"]["dealias"] != "3/2" else (2 if dims[1] == 1 else 3)
    return nr, ns, stages


def model_of(scene):
    """(parameters, bodies, whether actin evolves, bodies with a Psi of their own) of the model a
    run of ``scene`` builds, every body present (its peak): the bodies carry their
    coefficients, no fields."""
    m, sub = scene["model"], scene["substrate"]
    bodies = [Body(f"particle {i}", "particle", None, None, p["kappa"], p["beta"], m["lambda"],
                   index=i) for i, p in enumerate(scene["particles"])]
    if sub["enabled"]:
        bodies.append(Body("substrate", "substrate", None, None, sub["kappa"], sub["beta"],
                           sub["lambda"]))
    params = Parameters.from_scene(m)
    actin = params.alpha > 0 or any(b.beta > 0 for b in bodies)
    own_psi = sum(1 for p in scene["particles"] if p["D_psi"] is not None
                  and p["D_psi"] != m["D_phi"])
    return params, bodies, actin, own_psi


#: real arrays of the observables' temporaries (physics/observables.py)
OBSERVABLE_ARRAYS = 3


def array_counts(scene):
    """(real arrays, complex spectral arrays, real spectral arrays) a run holds at its peak, per
    rank: the model's (the bodies' fields, the bindings of its terms and its work arrays, from
    their declarations: :func:`~phagompi.physics.model.held_arrays`), the observables'
    temporaries, the state and the integrator's stages and factors (its ``arrays``), the
    operators' scratch and the grid's wavenumbers and masks (FFT buffers are added by
    :func:`estimate_memory`)."""
    params, bodies, actin, own_psi = model_of(scene)
    cls = SCHEMES[scene["time"]["scheme"]]
    real = held_arrays(params, bodies, actin, own_psi) + OBSERVABLE_ARRAYS
    if hasattr(cls, "real_arrays"):     # sbdf2, hybrid: the solve's arrays, the model's drift's
        real += cls.real_arrays() + DRIFT_ARRAYS
    stages, factors = cls.arrays
    if scene["numerics"]["reference"] == "auto" and scene["particles"]:
        ref = SCHEMES["etdrk2"].arrays                       # the reference runs ETDRK2
        stages, factors = max(stages, ref[0]), max(factors, ref[1])
    nf = 4 if actin else 1
    spectral = stages * nf + 1                              # state, stages; the operators' scratch
    if (scene["numerics"]["backend"] == "numpy" and scene["numerics"]["dtype"] == "float64"
            and jit.enabled()):
        spectral += 4         # Operators.values_and_gradient's copy and products, held
    # + the index (intp) of a tabulating scheme's k^2 table, and the adaptive error's two
    # arrays of squares (Grid.spectral_sum_squares)
    real_spectral = (factors * (2 if actin else 1) + 2 + (scene["numerics"]["dealias"] == "2/3")
                     + cls.tabulate + 2 * cls.adaptive)
    return real, spectral, real_spectral


def _packing(scene, ranks, ns, stages):
    """Real items of the packing buffers of the default redistribution
    (:class:`~phagompi.core.transfer.PackedTransfer`): per redistribution between stages that
    moves data (its sub-communicator of p > 1 ranks) and each direction, a send and a receive
    buffer (both where the ranks' arrays do not share an offset modulo 64 bytes; usually only
    the strided side's), each holding the blocks of the p - 1 other ranks: (p - 1)/p of a
    complex stage array (at most ``ns`` points)."""
    if transfer_method() != "packed" or ranks == 1:
        return 0
    sizes = [ranks] if stages == 2 else [d for d in process_dims(scene, ranks) if d > 1]
    # (uneven blocks and each block's padding to 64 bytes: up to a quarter more)
    return int(math.ceil(2 * 2 * 2 * ns * sum(min(1.0, 1.25 * (p - 1) / p) for p in sizes)))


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
        if stages == 1:                           # + FFTWEngine's input-keeping backward's
            fft += 2 * ns
        fft += _packing(scene, ranks, ns, stages)
    if scene["numerics"]["dealias"] == "3/2":     # the fields live on the padded grid
        pr, ps, pstages = local_sizes(scene, ranks, padded=True)
        nr, fft = pr, fft + pr + 2 * (2 * pstages - 1) * ps + _packing(scene, ranks, ps, pstages)
    return itemsize * (nr * real + ns * (2 * spectral + real_spectral) + fft)


HINT = ("use more ranks on more nodes, numerics.dtype = \"float32\" (half the memory) or a "
        "smaller grid.n")


def check_memory(scene, comm):
    """Refuse a run whose arrays do not fit: per node for the numpy backend (the ranks of a node
    share its memory), on the GPU for cupy.  The decision is the same on every rank."""
    from mpi4py import MPI  # noqa: PLC0415

    ranks = comm.Get_size()
    per_rank = estimate_memory(scene, ranks)
    if scene["numerics"]["backend"] == "cupy":
        need, avail = per_rank, memory_probes.available_gpu_memory()
        if need > avail:
            raise ResourceError(f"grid.n = {scene['grid']['n']}: the run needs about "
                                f"{per_rank / GiB:.3g} GiB of GPU memory, {avail / GiB:.3g} GiB "
                                f"are free on the GPU; {HINT}")
        return per_rank
    node = comm.Split_type(MPI.COMM_TYPE_SHARED)
    try:
        local = node.Get_size()
        avail = node.bcast(memory_probes.available_host_memory() if node.Get_rank() == 0 else None, root=0)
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
