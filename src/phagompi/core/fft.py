"""The real-to-complex transforms behind :class:`~phagompi.core.grid.Grid`.

Three engines with one small interface (``shape``, ``global_shape``, ``local_slice``,
``forward(u, out, overwrite_input)``, ``backward(u_hat, out, overwrite_input)``, ``empty``):

* :class:`FFTWEngine` -- an mpi4py-fft ``PFFT`` plan (FFTW, any number of ranks) executed
  straight on the caller's arrays.  mpi4py-fft's own call copies every input into the plan's
  array and every output out of it, and scales the output of every stage: at 128^3 that was a
  third of the transform time.  Here FFTW runs on the caller's arrays whenever they have the
  planned shape, are contiguous and sit at the planned address modulo 64 (FFTW's new-array
  rule; :meth:`FFTWEngine.empty` allocates such arrays), and the forward output is scaled once,
  by 1/N.  FFTW's complex-to-real transform destroys its input, and the real-to-complex one may:
  an input is copied into the plan's own array first unless the caller passes
  ``overwrite_input=True`` (a scratch array it no longer needs).
* :class:`PaddedEngine` -- the 3/2-padded plan through mpi4py-fft's own (copying) calls.
* :class:`SerialEngine` -- one rank, ``numpy.fft`` or ``cupy.fft`` (cuFFT; CuPy caches the
  plans per shape and type): the single-GPU path, and the CPU path where mpi4py-fft is missing.

Plans are made with FFTW_ESTIMATE unless the grid asks for a measuring planner
(``$PHAGOMPI_PLANNER``): then FFTW's wisdom is imported from the private cache before planning
and exported after (:func:`wisdom_files`), so that the measurement is paid once per size and
rank layout and a later plan is the wisdom's (measured: at 256^3, 1 rank, MEASURE took 21 %
off a transform pair; at 128^3 nothing, hence off by default).

Every forward transform is normalised so that ``u_hat[0,0,0]`` is the mean of ``u``; backward
transforms are not scaled.
"""

from __future__ import annotations

import os

import numpy

from phagompi import config
from phagompi.core.placement import aligned_like, staggered_empty
from phagompi.core.transfer import ALIGN, PackedTransfer

DECOMPOSITIONS = ("pencil", "slab")   # by name; two processor counts [p0, p1] also work


def make_pfft(comm, shape, real_dtype, decomposition, planner, padding, collapse=False, threads=1):
    """An mpi4py-fft PFFT plan with the grid's conventions (see Grid)."""
    from mpi4py_fft import PFFT  # noqa: PLC0415 (heavy import, CPU path only)

    kw = dict(axes=(0, 1, 2), dtype=real_dtype, collapse=collapse, backend="fftw",
              planner_effort=planner, threads=int(threads))
    if padding is not None:
        kw["padding"] = [padding] * 3
    if decomposition == "pencil":
        pass
    elif decomposition == "slab":
        kw["grid"] = (-1,)
    elif isinstance(decomposition, (tuple, list)) and len(decomposition) == 2:
        p0, p1 = (int(v) for v in decomposition)
        if p0 * p1 != comm.Get_size():
            raise ValueError(f"numerics.decomposition = {tuple(decomposition)}: the product must "
                             f"equal the number of ranks ({comm.Get_size()})")
        kw["grid"] = (p0, p1)
    else:
        raise ValueError(f"numerics.decomposition = {decomposition!r}: allowed values are "
                         "'pencil', 'slab' or two processor counts [p0, p1]")
    nproc = comm.Get_size()
    if nproc > shape[0] or (decomposition == "pencil" and nproc > shape[0] * shape[1]):
        raise ValueError(f"grid.n = {shape}: too few points for {nproc} ranks")
    if planner == "FFTW_ESTIMATE":
        return PFFT(comm, shape, **kw)
    files = wisdom_files(comm)
    load_wisdom(files)
    pfft = PFFT(comm, shape, **kw)
    save_wisdom(files)
    return pfft


def wisdom_files(comm):
    """This rank's FFTW wisdom files by precision (F: single, D: double), in the private cache
    directory ``$PHAGOMPI_CACHE/fftw`` (None where it is not private).  Wisdom depends on the
    rank count and the rank, so both are in the name."""
    from phagompi.core.kernels import cachedir  # noqa: PLC0415 (only for a measuring planner)

    d, why = cachedir.private(config.cache_dir() / "fftw")
    if why or cachedir.refusal(d):
        return None
    tag = f"{comm.Get_size()}.{comm.Get_rank()}"
    return {key: d / f"wisdom.{key}.{tag}" for key in ("F", "D")}


def load_wisdom(files):
    """Import the wisdom of ``files`` that exist (FFTW then plans from it: the same wisdom, the
    same plan); True where any was imported."""
    if not files:
        return False
    from mpi4py_fft.fftw import fftlib  # noqa: PLC0415

    return any(p.exists() and fftlib[key].import_wisdom(bytearray(str(p), "utf-8")) == 1
               for key, p in files.items() if key in fftlib)


def save_wisdom(files):
    """Export FFTW's accumulated wisdom into ``files`` (each written whole, then renamed)."""
    if not files:
        return
    from mpi4py_fft.fftw import fftlib  # noqa: PLC0415

    for key, p in files.items():
        if key in fftlib:
            tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
            if fftlib[key].export_wisdom(bytearray(str(tmp), "utf-8")) == 1:
                os.chmod(tmp, 0o600)
                os.replace(tmp, p)


def _fits(a, ref, ref_address=None):
    """Can FFTW run the plan made for ``ref`` on ``a`` (new-array execute)?  ``ref_address``:
    ``ref.ctypes.data`` where the caller holds it (reading an address costs microseconds)."""
    if not (isinstance(a, numpy.ndarray) and a.shape == ref.shape and a.dtype == ref.dtype
            and a.flags.c_contiguous):
        return False
    ref_address = ref.ctypes.data if ref_address is None else ref_address
    return (a.ctypes.data - ref_address) % ALIGN == 0


class PFFTShapes:
    """Shapes and slices of a PFFT plan (the interface the grid reads)."""

    def shape(self, forward_output=True):
        return self.pfft.shape(forward_output)

    def global_shape(self, forward_output=False):
        return self.pfft.global_shape(forward_output)

    def local_slice(self, forward_output=True):
        return self.pfft.local_slice(forward_output)

    def subcomm_sizes(self):
        sub = getattr(self.pfft, "subcomm", None)
        return (1, 1, 1) if sub is None else tuple(c.Get_size() for c in sub)

    def destroy(self):
        self.pfft.destroy()


def transfer_method():
    """How the grid's transforms redistribute between stages: ``$PHAGOMPI_TRANSFER``,
    ``packed`` (:class:`PackedTransfer`), ``alltoallw`` (mpi4py-fft's own) or ``auto`` (the
    default): the faster one measured with this MPI library, ``alltoallw`` under Open MPI,
    ``packed`` under any other (MPICH here; docs/benchmarks.md, Transposes)."""
    method = config.transfer()
    if method not in ("auto", "packed", "alltoallw"):
        raise ValueError(f"PHAGOMPI_TRANSFER = {method!r}: allowed values are 'auto' "
                         "(default), 'packed' or 'alltoallw'")
    if method == "auto":
        from mpi4py import MPI  # noqa: PLC0415

        method = "alltoallw" if MPI.get_vendor()[0] == "Open MPI" else "packed"
    return method


def plan_transfers(pfft, method):
    """The redistributions between the stages of ``pfft``, first to last: mpi4py-fft's own
    (``alltoallw``) or each wrapped in a :class:`PackedTransfer` that knows the stage arrays it
    will move (``packed``)."""
    if method != "packed":
        return list(pfft.transfer)
    st = pfft.xfftn
    return [PackedTransfer(t, like=(st[i].fwd.output_array, st[i + 1].fwd.input_array,
                                    st[i + 1].bck.output_array, st[i].bck.input_array))
            for i, t in enumerate(pfft.transfer)]


class FFTWEngine(PFFTShapes):
    """An unpadded PFFT plan run without mpi4py-fft's copies (module docstring)."""

    name = "fftw"

    def __init__(self, pfft, transfer=None, planner="FFTW_ESTIMATE", threads=1):
        self.pfft = pfft
        self.stages = list(pfft.xfftn)          # serial FFTs, first (real input) to last
        self.transfer = transfer or transfer_method()
        self.transfers = plan_transfers(pfft, self.transfer)   # the all-to-all between stages
        self.real_ref = self.stages[0].fwd.input_array
        self.spec_ref = self.stages[-1].fwd.output_array
        self._real_at, self._spec_at = self.real_ref.ctypes.data, self.spec_ref.ctypes.data
        self.scale = 1.0 / float(numpy.prod(pfft.global_shape(False)))
        # (FFTW_ESTIMATE only: a measuring planner's wisdom covers the PFFT plans alone)
        self._keep = (self._plan_preserving(threads)
                      if len(self.stages) == 1 and planner == "FFTW_ESTIMATE" else None)

    def _plan_preserving(self, threads):
        """One rank, one 3D plan: a backward transform that keeps its input, as two FFTW plans
        on the engine's arrays -- the complex transform along axis 0 out of place with
        FFTW_PRESERVE_INPUT into a held array, then the complex-to-real one over axes 1 and 2
        on that array -- instead of a copy that the 3D complex-to-real transform destroys.
        Where FFTW's own 3D plan makes the same 1D transforms in this order (64^3, 128^3 here;
        not 56 x 56 x 72) the bytes are the same; elsewhere, or where the plans cannot be made,
        None: the copy is made then."""
        from mpi4py_fft import fftw  # noqa: PLC0415 (CPU path only)

        flags = fftw.flag_dict
        estimate = flags["FFTW_ESTIMATE"]
        try:
            held = aligned_like(self.spec_ref, zero=True)
            spec_plan, real_plan = aligned_like(self.spec_ref), aligned_like(self.real_ref)
            first = fftw.ifftn(spec_plan, axes=(0,), threads=threads, output_array=held,
                               flags=(estimate, flags["FFTW_PRESERVE_INPUT"]))
            rest = fftw.irfftn(held, s=self.real_ref.shape[1:], axes=(1, 2), threads=threads,
                               output_array=real_plan,
                               flags=(estimate, flags["FFTW_DESTROY_INPUT"]))
        except Exception:  # noqa: BLE001 (no such plan: the copying path)
            return None
        # used only where they make FFTW's 3D plan's bytes: checked once on a random field
        # (a plan is a fixed sequence of operations; where FFTW's order differs, the bytes do)
        spec_plan[...] = numpy.random.default_rng(7).standard_normal(spec_plan.shape)
        spec_plan.imag = spec_plan.real[::-1]
        copy = aligned_like(self.spec_ref, zero=False)
        copy[...] = spec_plan
        want = aligned_like(self.real_ref, zero=False)
        self.stages[0].bck(copy, want, implicit=True)
        first(spec_plan, held, implicit=True, normalise_idft=False)
        rest(held, real_plan, implicit=True, normalise_idft=False)
        if not numpy.array_equal(want.view(numpy.uint8), real_plan.view(numpy.uint8)):
            return None
        return first, rest, held

    def empty(self, shape, dtype, zero=True):
        """A new array that FFTW can run on directly when it has a planned shape."""
        for ref in (self.real_ref, self.spec_ref):
            if tuple(shape) == ref.shape and numpy.dtype(dtype) == ref.dtype:
                return aligned_like(ref, zero)
        return staggered_empty(tuple(shape), dtype, zero)

    def forward(self, u, out, overwrite_input=False, mask=None):
        """out = (mask *) FFT(u) / N; ``u`` is destroyed only when ``overwrite_input``."""
        first, last = self.stages[0], self.stages[-1]
        src = u if overwrite_input and _fits(u, self.real_ref, self._real_at) else None
        if src is None:
            numpy.copyto(self.real_ref, u)
            src = self.real_ref
        direct = _fits(out, self.spec_ref, self._spec_at)
        dst = out if direct else self.spec_ref
        if len(self.stages) == 1:
            first.fwd(src, dst, implicit=True)
        else:
            first.fwd(src, first.fwd.output_array, implicit=True)
            for i, transfer in enumerate(self.transfers):
                stage = self.stages[i + 1]
                transfer.forward(self.stages[i].fwd.output_array, stage.fwd.input_array)
                target = dst if stage is last else stage.fwd.output_array
                stage.fwd(stage.fwd.input_array, target, implicit=True)
        factor = self.scale if mask is None else mask
        if direct:
            out *= factor
        else:
            numpy.multiply(dst, factor, out=out)
        return out

    def backward(self, u_hat, out, overwrite_input=False):
        """out = inverse FFT(u_hat), unscaled; ``u_hat`` is destroyed only when ``overwrite_input``."""
        first, last = self.stages[0], self.stages[-1]
        if (not overwrite_input and self._keep is not None
                and _fits(u_hat, self.spec_ref, self._spec_at)
                and _fits(out, self.real_ref, self._real_at)):
            along0, rest, held = self._keep       # no copy: the first plan keeps u_hat
            along0(u_hat, held, implicit=True, normalise_idft=False)
            rest(held, out, implicit=True, normalise_idft=False)
            return out
        src = u_hat if overwrite_input and _fits(u_hat, self.spec_ref, self._spec_at) else None
        if src is None:
            numpy.copyto(self.spec_ref, u_hat)
            src = self.spec_ref
        direct = _fits(out, self.real_ref, self._real_at)
        dst = out if direct else self.real_ref
        if len(self.stages) == 1:
            first.bck(src, dst, implicit=True)
        else:
            last.bck(src, last.bck.output_array, implicit=True)
            for i in reversed(range(len(self.transfers))):
                stage = self.stages[i]
                self.transfers[i].backward(self.stages[i + 1].bck.output_array,
                                           stage.bck.input_array)
                target = dst if stage is first else stage.bck.output_array
                stage.bck(stage.bck.input_array, target, implicit=True)
        if not direct:
            numpy.copyto(out, dst)
        return out


class PaddedEngine(PFFTShapes):
    """A 3/2-padded PFFT plan through mpi4py-fft's own calls (they truncate and pad), with
    the redistributions of ``$PHAGOMPI_TRANSFER``: for ``packed`` the plan's forward and
    backward are made again as mpi4py-fft makes them (``Transform`` of the serial stages, the
    redistributions and the two pencils) with the :class:`PackedTransfer` calls."""

    name = "fftw-padded"

    def __init__(self, pfft, transfer=None):
        self.pfft = pfft
        self.transfer = transfer or transfer_method()
        self.transfers = plan_transfers(pfft, self.transfer)
        if self.transfer == "packed" and self.transfers:
            from mpi4py_fft.mpifft import Transform  # noqa: PLC0415 (CPU path only)

            stages, pencils = pfft.xfftn, pfft.pencil
            pfft.forward = Transform([o.forward for o in stages],
                                     [t.forward for t in self.transfers], pencils)
            pfft.backward = Transform([o.backward for o in stages[::-1]],
                                      [t.backward for t in self.transfers[::-1]], pencils[::-1])

    def empty(self, shape, dtype, zero=True):
        return staggered_empty(tuple(shape), dtype, zero)

    def forward(self, u, out, overwrite_input=False, mask=None):
        if mask is not None:
            raise ValueError("the 3/2-padded transform takes no 2/3 mask")
        self.pfft.forward(u, out, normalize=True)
        return out

    def backward(self, u_hat, out, overwrite_input=False):
        self.pfft.backward(u_hat, out)
        return out


class SerialShapes:
    """Shapes and slices of a one-rank engine holding the whole box (``_shape`` real,
    ``_spec`` spectral): the interface the grid reads."""

    def shape(self, forward_output=True):
        return self._spec if forward_output else self._shape

    def global_shape(self, forward_output=False):
        return self.shape(forward_output)

    def local_slice(self, forward_output=True):
        return tuple(slice(0, n) for n in self.shape(forward_output))

    def subcomm_sizes(self):
        return (1, 1, 1)


class SerialEngine(SerialShapes):
    """One rank: ``xp.fft`` (numpy or cupy) on whole arrays; no 3/2 padding."""

    def __init__(self, xp, shape, real_dtype, padding=None):
        if padding is not None:
            raise ValueError(f"numerics.dealias = '3/2' needs mpi4py-fft; not available with "
                             f"{xp.__name__}.fft")
        self.xp = xp
        self.name = f"{xp.__name__}.fft"
        self._shape = tuple(shape)
        self._spec = (shape[0], shape[1], shape[2] // 2 + 1)
        self.scale = 1.0 / float(numpy.prod(shape))

    def empty(self, shape, dtype, zero=True):
        if self.xp is numpy:
            return staggered_empty(tuple(shape), dtype, zero)
        return (self.xp.zeros if zero else self.xp.empty)(shape, dtype=dtype)

    def forward(self, u, out, overwrite_input=False, mask=None):
        u_hat = self.xp.fft.rfftn(u, axes=(0, 1, 2))
        factor = self.scale if mask is None else mask
        self.xp.multiply(u_hat, factor, out=out)        # scale and copy in one pass
        return out

    def backward(self, u_hat, out, overwrite_input=False):
        u = self.xp.fft.irfftn(u_hat, s=self._shape, axes=(0, 1, 2), norm="forward")
        out[...] = u
        return out
