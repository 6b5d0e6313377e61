"""The periodic box: global shape and spacing, the distributed transform, local arrays.

A :class:`Grid` owns everything that knows about the decomposition and the transforms, so
that the operators and the physics are written as if serial:

* the global shape ``(Nx, Ny, Nz)`` (non-cubic allowed) and spacing ``dx`` (one or three
  values, in microns), the box ``L = N * dx`` with points ``x_i = i * dx``;
* the mpi4py-fft ``PFFT`` plan: real-to-complex, FFTW backend, pencil decomposition by default
  (``decomposition="slab"`` or an explicit processor grid allowed), ``collapse=True``, fixed
  ``FFTW_ESTIMATE`` plans by default so that runs repeat bit for bit, ``threads`` FFTW threads
  per rank; executed without mpi4py-fft's copies (:mod:`.fft`), so arrays made by
  :meth:`Grid.zeros`/:meth:`Grid.empty` are the ones FFTW runs on;
* the local real block and local spectral pencil with their global offsets, and the
  wavenumbers of the local pencil;
* the dealiasing mode: ``"none"``, ``"2/3"`` (spectral truncation applied by every forward
  transform) or ``"3/2"`` (nonlinear products evaluated on a grid padded by 3/2);
* global reductions through ``allreduce``.

Spectral coefficients are normalised so that ``u_hat[0,0,0]`` is the mean of ``u``.
Only :meth:`Grid.gather` assembles a whole field on one rank (for tests and diagnostics).
"""

from __future__ import annotations

import atexit
import functools
import weakref
from dataclasses import dataclass

import numpy

from phagompi import config
from phagompi.core import comm as _comm
from phagompi.core.backend import Backend, get_backend, real_and_complex, set_threads
from phagompi.core.basis import SCALAR, Basis
from phagompi.core.fft import FFTWEngine, PaddedEngine, SerialEngine, make_pfft
from phagompi.core.mirror import MirrorEngine, SerialMirrorEngine
from phagompi.core.placement import Recycler
from phagompi.core.reductions import Reductions

_LIVE = weakref.WeakSet()


@atexit.register
def _release_plans():
    """Free the MPI datatypes and sub-communicators of every plan before MPI_Finalize (which
    mpi4py runs later at exit); MPICH otherwise reports them as leaked handles."""
    for grid in list(_LIVE):
        grid.close()


def _destroy_engines(*engines):
    """Free the MPI resources of transform engines (once: the grid's close or its collection;
    a grid dropped without close() otherwise leaks them: MPICH's 'yaksa: N leaked handle pool
    objects' at exit)."""
    for fft in engines:
        if fft is not None and hasattr(fft, "destroy") and _comm.mpi_alive():
            fft.destroy()

DEALIAS_MODES = ("none", "2/3", "3/2")
PLANNERS = ("FFTW_ESTIMATE", "FFTW_MEASURE", "FFTW_PATIENT")


def _three(value, name, kind):
    """Expand a scalar to three values and check each one."""
    vals = tuple(value) if isinstance(value, (tuple, list, numpy.ndarray)) else (value,) * 3
    if len(vals) == 1:
        vals = vals * 3
    if len(vals) != 3:
        raise ValueError(f"{name} = {value!r}: give one value or three")
    out = tuple(kind(v) for v in vals)
    return out


@dataclass(frozen=True)
class Layout:
    """One distributed real-space layout (the grid itself, or its 3/2-padded twin).

    Attributes are local to this rank: ``shape`` of the local block, ``slices`` into the global
    array, ``offset`` (the global index of the first local point), and the global ``global_shape``
    and spacing ``dx`` of this layout.
    """

    global_shape: tuple
    dx: tuple
    shape: tuple
    slices: tuple

    @property
    def offset(self):
        return tuple(s.start for s in self.slices)

    @property
    def cell_volume(self):
        return self.dx[0] * self.dx[1] * self.dx[2]


class Grid(Reductions):
    """A periodic box distributed over the ranks of ``comm``.

    Parameters
    ----------
    shape : int or 3 ints -- global number of points per axis (each >= 4).
    dx : float or 3 floats -- spacing per axis, microns (> 0).
    comm : MPI communicator, default ``COMM_WORLD``.
    dtype : "float64" (default) or "float32".
    decomposition : "pencil" (default), "slab", or a tuple of processor counts per axis
        for the first two axes (e.g. ``(2, 1)``).
    dealias : "none" (default), "2/3" or "3/2".
    backend : "numpy" (default) or "cupy" (one GPU, one rank).
    planner : FFTW planner effort (default: $PHAGOMPI_PLANNER, else "FFTW_ESTIMATE", which
        gives repeatable plans); a measuring one keeps its plans as wisdom in the cache
        (:func:`phagompi.core.fft.make_pfft`).
    threads : FFTW and numexpr threads per rank (default: $PHAGOMPI_THREADS, else 1).
    symmetry : "none" (default), "x" or "xy": the mirrored axes (:mod:`.basis`); ``shape``
        and ``dx`` stay the full box's, the arrays hold the kept points.
    """

    def __init__(self, shape, dx, comm=None, dtype="float64", decomposition="pencil",
                 dealias="none", backend="numpy", planner=None, threads=None, symmetry="none"):
        self.comm = _comm.COMM_WORLD if comm is None else comm
        self.shape = _three(shape, "grid.n", int)
        if min(self.shape) < 4:
            raise ValueError(f"grid.n = {shape!r}: every axis needs at least 4 points")
        self.dx = _three(dx, "grid.dx", float)
        if min(self.dx) <= 0 or not all(numpy.isfinite(self.dx)):
            raise ValueError(f"grid.dx = {dx!r}: must be positive and finite")
        self.lengths = tuple(n * h for n, h in zip(self.shape, self.dx))
        #: the basis of each axis: transforms, wavenumbers, parities, weights
        self.basis = Basis(self.shape, self.dx, symmetry)
        self.dtype_name = dtype
        self.real_dtype, self.complex_dtype = real_and_complex(dtype)
        if dealias not in DEALIAS_MODES:
            raise ValueError(f"numerics.dealias = {dealias!r}: allowed values are {DEALIAS_MODES}")
        self.dealias = dealias
        if planner is None and config.planner() not in PLANNERS:
            raise ValueError(f"PHAGOMPI_PLANNER = {config.planner()!r}: allowed values are "
                             f"{', '.join(PLANNERS)}")
        planner = config.planner() if planner is None else planner
        if planner not in PLANNERS:
            raise ValueError(f"Grid(planner={planner!r}): allowed values are {PLANNERS} (FFTW's "
                             "planner effort; runs use $PHAGOMPI_PLANNER, default FFTW_ESTIMATE)")
        self.planner = planner
        self.threads = int(config.threads() if threads is None else threads)
        if self.threads < 1:
            raise ValueError(f"threads = {threads!r}: must be at least 1")
        self.backend: Backend = get_backend(backend)
        self.xp = self.backend.xp
        self.decomposition = decomposition

        if self.backend.name == "cupy" and self.comm.Get_size() != 1:
            raise ValueError("numerics.backend = 'cupy' runs on one rank; "
                             f"this run has {self.comm.Get_size()}")
        if self.basis.mirrored and (dealias == "3/2" or self.backend.name != "numpy"):
            raise ValueError(f"grid.symmetry = {self.basis.name!r} runs on the CPU without 3/2 "
                             "padding: set grid.symmetry = 'none', or numerics.dealias = 'none' "
                             "or '2/3' and numerics.backend = 'numpy'")
        self._fft, self._fft_pad = self._make_engines(decomposition, planner)
        if self.backend.name == "numpy":
            set_threads(self.threads)

        self.real = Layout(self.basis.shape, self.dx, tuple(self._fft.shape(False)),
                           tuple(self._fft.local_slice(False)))
        self.spectral_shape = tuple(self._fft.global_shape(True))
        self.spectral_local_shape = tuple(self._fft.shape(True))
        self.spectral_slices = tuple(self._fft.local_slice(True))
        if self._fft_pad is not None:
            pshape = tuple(self._fft_pad.global_shape(False))
            pdx = tuple(L / n for L, n in zip(self.lengths, pshape))
            self.physical = Layout(pshape, pdx, tuple(self._fft_pad.shape(False)),
                                   tuple(self._fft_pad.local_slice(False)))
            if tuple(self._fft_pad.local_slice(True)) != self.spectral_slices:
                raise RuntimeError("padded and unpadded plans disagree on the spectral pencil")
        else:
            self.physical = self.real
        self._build_wavenumbers()
        make = functools.partial(self._fft.empty, self.spectral_local_shape, self.complex_dtype,
                                 False)   # not a bound method: no cycle (test_placement.py)
        self._recycler = Recycler(make) if self.backend.name == "numpy" else None
        self._release = weakref.finalize(self, _destroy_engines, self._fft, self._fft_pad)
        _LIVE.add(self)

    def _make_engines(self, decomposition, planner):
        """(unpadded engine, padded engine or None) for this backend and dealiasing mode."""
        pad = self.dealias == "3/2"
        if self.basis.mirrored:
            try:
                return MirrorEngine(make_pfft(self.comm, self.basis.shape, self.real_dtype,
                                              decomposition, planner, None, False, self.threads),
                                    self.basis, threads=self.threads), None
            except ImportError:
                if self.comm.Get_size() != 1:
                    raise
                return SerialMirrorEngine(self.basis, self.real_dtype), None
        if self.backend.name == "numpy":
            try:
                # the padded plan cannot collapse axes; both plans must share one spectral pencil
                main = FFTWEngine(make_pfft(self.comm, self.shape, self.real_dtype, decomposition,
                                            planner, None, not pad, self.threads),
                                  planner=planner, threads=self.threads)
                padded = (PaddedEngine(make_pfft(self.comm, self.shape, self.real_dtype,
                                                 decomposition, planner, padding=1.5,
                                                 threads=self.threads)) if pad else None)
                return main, padded
            except ImportError:
                if self.comm.Get_size() != 1:
                    raise
                # one rank without mpi4py-fft (a bare GPU machine's CPU reference): numpy.fft
        return (SerialEngine(self.xp, self.shape, self.real_dtype),
                SerialEngine(self.xp, self.shape, self.real_dtype, padding=1.5) if pad else None)

    def close(self):
        """Release the transform plans' MPI resources (the grid is unusable afterwards)."""
        self._release()
        self._fft = self._fft_pad = None
        _LIVE.discard(self)

    # ------------------------------------------------------------------ description
    @property
    def rank(self):
        return self.comm.Get_rank()

    @property
    def size(self):
        return self.comm.Get_size()

    @property
    def volume(self):
        """Box volume, micron^3."""
        return self.lengths[0] * self.lengths[1] * self.lengths[2]

    @property
    def process_grid(self):
        """Ranks along each axis of the processor grid, e.g. ``(2, 1, 1)`` (``(1, 1, 1)`` on one
        rank)."""
        return tuple(self._fft.subcomm_sizes())

    @property
    def transposes(self):
        """The all-to-all exchanges between the stages of the transform plan (each with its
        ``comm``, ``forward`` and ``backward``: :class:`~phagompi.core.fft.PackedTransfer` by
        default, mpi4py-fft's ``Transfer`` with ``PHAGOMPI_TRANSFER=alltoallw``; none on one
        rank or on the GPU): what benchmarks/cluster/harness.py times."""
        return list(getattr(self._fft, "transfers", []))

    def describe(self):
        """One line: shape, spacing, ranks, decomposition, dtype, dealiasing."""
        procs = self.process_grid
        return (f"grid {self.shape[0]}x{self.shape[1]}x{self.shape[2]}, dx "
                f"{'x'.join(f'{h:g}' for h in self.dx)} um, box "
                f"{'x'.join(f'{L:g}' for L in self.lengths)} um, {self.size} rank(s) as "
                f"{'x'.join(map(str, procs))}, {self.dtype_name}, {self.backend.name} "
                f"({self._fft.name}, {self.threads} thread(s) per rank), dealias {self.dealias}"
                + (f", symmetry {self.basis.describe()}" if self.basis.mirrored else ""))

    # ------------------------------------------------------------------ arrays
    def zeros(self, layout=None):
        """A zeroed local real array on ``layout`` (default: the physical layout)."""
        return self.empty(layout, zero=True)

    def empty(self, layout=None, zero=False):
        """A local real array on ``layout`` (default physical), uninitialised unless ``zero``;
        laid out so that the transforms run on it without a copy."""
        layout = self.physical if layout is None else layout
        engine = self._fft_pad if (layout is self.physical and self._fft_pad is not None) else self._fft
        return engine.empty(layout.shape, self.real_dtype, zero)

    def adopt(self, a):
        """``a`` copied into an array laid out as :meth:`empty`'s (own cache slot, placement)."""
        plain = tuple(a.shape) == tuple(self.physical.shape) and a.dtype == self.real_dtype
        out = self.empty() if plain else self._fft.empty(a.shape, a.dtype, False)
        out[...] = a
        return out

    def recycled_spectral(self):
        """An uninitialised spectral array, one made before that nothing else references where
        there is one (:class:`~phagompi.core.placement.Recycler`): for the arrays a step drops."""
        return self.empty_spectral() if self._recycler is None else self._recycler.take()

    def zeros_spectral(self):
        """A zeroed local spectral array."""
        return self._fft.empty(self.spectral_local_shape, self.complex_dtype, True)

    def empty_spectral(self):
        """An uninitialised local spectral array (for outputs written whole)."""
        return self._fft.empty(self.spectral_local_shape, self.complex_dtype, False)

    def coordinates(self, layout=None, shift=None):
        """Local point coordinates ``(x, y, z)`` in microns, broadcastable to the local block.

        ``shift`` (whole grid points per axis): point ``i`` gets the coordinate of point
        ``(i - shift) mod n``, bit for bit, so that a field of them is the unshifted one moved by
        ``shift`` points."""
        layout = self.physical if layout is None else layout
        out = []
        for axis in range(3):
            sl = layout.slices[axis]
            if shift is None:
                c = numpy.arange(sl.start, sl.stop, dtype=numpy.float64) * layout.dx[axis]
            else:
                idx = (numpy.arange(sl.start, sl.stop) - int(shift[axis])) % layout.global_shape[axis]
                c = idx.astype(numpy.float64) * layout.dx[axis]
            shape = [1, 1, 1]
            shape[axis] = c.size
            out.append(self.backend.from_host(c.reshape(shape).astype(self.real_dtype)))
        return tuple(out)

    def offsets(self, center, layout=None, shift=None):
        """Minimum-image offsets ``(x - c)`` of the local points from ``center``: periodic, so
        that a body's field is the same whichever whole number of cells it is shifted by
        (``shift``: see :meth:`coordinates`)."""
        out = []
        for axis, c in enumerate(self.coordinates(layout, shift)):
            L = self.lengths[axis]
            d = c - float(center[axis])
            out.append(d - L * self.xp.round(d / L))
        return tuple(out)

    def local_part(self, global_array, layout=None):
        """This rank's block of a global (host) array every rank holds; for tests and set-up."""
        layout = self.real if layout is None else layout
        block = numpy.ascontiguousarray(numpy.asarray(global_array)[layout.slices])
        return self.backend.from_host(block.astype(self.real_dtype))

    def gather(self, a, root=0, layout=None):
        """Assemble the global real array on ``root`` (None elsewhere).

        The only place a full field reaches one rank: use it for small tests and diagnostics,
        never inside a time step.
        """
        layout = self.real if layout is None else layout
        pieces = self.comm.gather((layout.slices, self.backend.to_host(a)), root=root)
        if self.rank != root:
            return None
        full = numpy.empty(layout.global_shape, dtype=numpy.asarray(pieces[0][1]).dtype)
        for slices, block in pieces:
            full[slices] = block
        return full

    # ------------------------------------------------------------------ transforms
    # ``overwrite_input=True`` lets FFTW work in the input array itself (it is destroyed):
    # for scratch arrays only; without it inputs are preserved.
    # ``parity`` (mirrored axes only, :mod:`.basis`): the field's, SCALAR by default.
    def forward(self, u, out=None, overwrite_input=False, parity=None):
        """Spectral coefficients of the physical-layout array ``u`` (2/3 mask applied)."""
        out = self.empty_spectral() if out is None else out
        if self._fft_pad is not None:
            return self._fft_pad.forward(u, out, overwrite_input)
        return self._fft.forward(u, out, overwrite_input, mask=self._forward_mask,
                                 **self._parity(parity))

    def backward(self, u_hat, out=None, overwrite_input=False, parity=None):
        """Physical-layout values of ``u_hat`` (on the padded grid when dealias = 3/2)."""
        out = self.empty(self.physical) if out is None else out
        fft = self._fft_pad if self._fft_pad is not None else self._fft
        return fft.backward(u_hat, out, overwrite_input, **self._parity(parity))

    def forward_real(self, u, out=None, overwrite_input=False, parity=None):
        """Spectral coefficients of an array on the unpadded real layout (no mask)."""
        out = self.empty_spectral() if out is None else out
        return self._fft.forward(u, out, overwrite_input, **self._parity(parity))

    def backward_real(self, u_hat, out=None, overwrite_input=False, parity=None):
        """Values of ``u_hat`` on the unpadded real layout (for output and checkpoints)."""
        out = self.empty(self.real) if out is None else out
        return self._fft.backward(u_hat, out, overwrite_input, **self._parity(parity))

    def _parity(self, parity):
        if not self.basis.mirrored:
            return {}
        return {"parity": SCALAR if parity is None else tuple(parity)}

    # ------------------------------------------------------------------ wavenumbers
    def _build_wavenumbers(self):
        ks, ks_odd, masks, weights = [], [], [], []
        for axis in range(3):
            sl = self.spectral_slices[axis]
            shape = [1, 1, 1]
            shape[axis] = sl.stop - sl.start
            k, k_odd = self.basis.wavenumbers(axis)
            ks.append(self.backend.from_host(k[sl].reshape(shape).astype(self.real_dtype)))
            ks_odd.append(self.backend.from_host(k_odd[sl].reshape(shape).astype(self.real_dtype)))
            masks.append(self.basis.dealias_mask(axis)[sl].reshape(shape))
            weights.append(self.basis.spectral_weights(axis)[sl].reshape(shape))
        #: wavenumbers of the local spectral pencil, 1/micron, broadcastable
        self.k = tuple(ks)
        #: the same with the Nyquist modes zeroed, for first derivatives
        self.k_odd = tuple(ks_odd)
        self.k2 = self.k[0] ** 2 + self.k[1] ** 2 + self.k[2] ** 2
        mask = masks[0] & masks[1] & masks[2]
        # the 2/3 rule and the 1/N of the forward transform, applied in one pass
        self._forward_mask = (self.backend.from_host((mask * self._fft.scale).astype(self.real_dtype))
                              if self.dealias == "2/3" else None)
        #: the full box's modes each stored coefficient stands for (Parseval's sums): the
        #: product over the axes, broadcastable, and the last axis's alone
        w = weights[2] if not self.basis.mirrored else weights[0] * weights[1] * weights[2]
        self.mode_weights = self.backend.from_host(w)
        self.mode_weights_last = numpy.ascontiguousarray(weights[2].ravel(), dtype=numpy.float64)
        #: the full box's points each kept point stands for over the local (x, y) (mirrored
        #: axes; None on the full box)
        rw = [self.basis.real_weights(a)[self.real.slices[a]] for a in (0, 1)]
        self.point_weights = (numpy.multiply.outer(rw[0], rw[1]) if self.basis.mirrored
                             else None)
        self._derivatives = {}

    def derivative_factors(self, parity=SCALAR):
        """The three factors that give the spectral derivatives of a field of ``parity``
        (``i k`` with the Nyquist modes zeroed on a periodic box; on a mirrored axis ``-k`` for
        an even field and ``+k`` for an odd one: :mod:`.basis`)."""
        key = tuple(parity) if self.basis.mirrored else SCALAR
        if key not in self._derivatives:
            self._derivatives[key] = tuple(
                (self.basis.derivative_sign(a, key) * self.k_odd[a]).astype(self.complex_dtype)
                for a in range(3))
        return self._derivatives[key]
