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
rank layout and a later plan is the wisdom's (issue 24: at 256^3, 1 rank, MEASURE took 21 %
off a transform pair; at 128^3 nothing, hence off by default).

Every forward transform is normalised so that ``u_hat[0,0,0]`` is the mean of ``u``; backward
transforms are not scaled.
"""

from __future__ import annotations

import os

import numpy

from phagompi import config

ALIGN = 64   # bytes: at least every SIMD alignment FFTW checks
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


def aligned_like(ref, zero=True):
    """A new array of ``ref``'s shape and dtype at ``ref``'s address modulo :data:`ALIGN`."""
    nbytes = ref.nbytes
    raw = (numpy.zeros if zero else numpy.empty)(nbytes + ALIGN, dtype=numpy.uint8)
    shift = (ref.ctypes.data - raw.ctypes.data) % ALIGN
    return raw[shift:shift + nbytes].view(ref.dtype).reshape(ref.shape)


def _fits(a, ref, ref_address=None):
    """Can FFTW run the plan made for ``ref`` on ``a`` (new-array execute)?  ``ref_address``:
    ``ref.ctypes.data`` where the caller holds it (reading an address costs microseconds)."""
    if not (isinstance(a, numpy.ndarray) and a.shape == ref.shape and a.dtype == ref.dtype
            and a.flags.c_contiguous):
        return False
    ref_address = ref.ctypes.data if ref_address is None else ref_address
    return (a.ctypes.data - ref_address) % ALIGN == 0


class _PFFTShapes:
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


def _block(length, size, rank):
    """(start, count) of ``rank``'s part of ``length`` points in mpi4py-fft's block
    distribution over ``size`` ranks (the first ``length % size`` ranks hold one more)."""
    q, r = divmod(length, size)
    return rank * q + min(rank, r), q + (rank < r)


class _Direction:
    """One direction of a redistribution: the blocks ``src`` sends to each peer (along the
    axis ``src`` holds whole) and the blocks ``dst`` receives from each (along ``dst``'s whole
    axis), their counts and offsets in elements, and whether each side is contiguous (its
    split axis is the first one longer than 1): such a side is sent from, or received into,
    the array itself."""

    def __init__(self, shape_src, axis_src, shape_dst, axis_dst, size, rank, dtype):
        self.size, self.rank = size, rank
        self.src = self._blocks(shape_src, axis_src, size)
        self.dst = self._blocks(shape_dst, axis_dst, size)
        self.src_direct = all(n == 1 for n in shape_src[:axis_src])
        self.dst_direct = all(n == 1 for n in shape_dst[:axis_dst])
        counts = [c for _, c, _ in self.src]
        self.scounts = [0 if s == rank else c for s, c in enumerate(counts)]
        self.rcounts = [0 if s == rank else c for s, (_, c, _) in enumerate(self.dst)]
        # offsets in the arrays themselves (contiguous sides) and in the packing buffers,
        # whose every block starts on an ALIGN boundary
        self.sdispls = [o for _, _, o in self.src] if self.src_direct else None
        self.rdispls = [o for _, _, o in self.dst] if self.dst_direct else None
        itemsize = numpy.dtype(dtype).itemsize
        self.spacked = _offsets(self.scounts, ALIGN // itemsize)
        self.rpacked = _offsets(self.rcounts, ALIGN // itemsize)
        self.sbuf_size = self.spacked[-1] + self.scounts[-1]
        self.rbuf_size = self.rpacked[-1] + self.rcounts[-1]

    @staticmethod
    def _blocks(shape, axis, size):
        """Per peer: (the slices of its block along ``axis``, its size, its element offset
        when the block is contiguous)."""
        inner = int(numpy.prod(shape[axis + 1:], dtype=numpy.int64))
        out = []
        for s in range(size):
            start, n = _block(shape[axis], size, s)
            sl = [slice(None)] * len(shape)
            sl[axis] = slice(start, start + n)
            count = int(numpy.prod(shape[:axis], dtype=numpy.int64)) * n * inner
            out.append((tuple(sl), count, start * inner))
        return out


def _offsets(counts, unit):
    """Consecutive offsets of blocks of ``counts`` elements, each rounded up to ``unit``."""
    out, at = [], 0
    for c in counts:
        out.append(at)
        at += -(-int(c) // unit) * unit
    return out


class PackedTransfer:
    """mpi4py-fft's ``Transfer`` (one ``Alltoallw`` with subarray datatypes) done with
    contiguous blocks: the block that stays on this rank is copied straight from array to
    array; the others go by one ``Alltoallv`` of elements, sent from and received into the
    arrays themselves where their blocks are contiguous, else through one packing buffer each.
    A redistribution only moves values, so both give the same bytes (tested on 2 and 4 ranks
    with uneven blocks); on 2 ranks at 128^3 the Alltoallw took 2.7-3.6 ms here against
    0.45 ms for an Alltoall of the same bytes (docs/benchmarks.md, Transposes).

    Every message starts at the same address modulo :data:`ALIGN` on every rank: ``like``
    (the arrays the transfer will move, e.g. the plan's) gives that offset where all ranks
    agree on it, else it is 0; an array is sent from or received into directly only where its
    block starts there, and the packing buffers start there.  With MPICH's shared memory a
    4.3 MB message took 1.7 ms instead of 0.36-0.47 when the receiving address was 8 or 16
    bytes further from a 64-byte boundary than the sending one (measured here, the same
    bytes; equal offsets were fast in every case tried).

    ``forward(arrayA, arrayB)`` and ``backward(arrayB, arrayA)``, as the ``Transfer`` it wraps;
    arrays that are not C-contiguous of the planned shapes go to the ``Transfer``."""

    def __init__(self, transfer, like=()):
        from mpi4py.util.dtlib import from_numpy_dtype  # noqa: PLC0415 (CPU path only)

        t = self.transfer = transfer
        self.comm = t.comm
        size, rank = t.comm.Get_size(), t.comm.Get_rank()
        self.shapeA, self.shapeB = tuple(t.subshapeA), tuple(t.subshapeB)
        self.dtype = numpy.dtype(t.dtype)
        self.mpitype = from_numpy_dtype(self.dtype)
        self._fwd = _Direction(self.shapeA, t.axisA, self.shapeB, t.axisB, size, rank, t.dtype)
        self._bwd = _Direction(self.shapeB, t.axisB, self.shapeA, t.axisA, size, rank, t.dtype)
        self._buffers = {}
        self.last = None
        offsets = {a.ctypes.data % ALIGN for a in like}
        agreed = t.comm.allgather(offsets.pop() if len(offsets) == 1 else None)
        self.offset = agreed[0] if agreed[0] is not None and len(set(agreed)) == 1 else 0

    def _buffer(self, key, n):
        buf = self._buffers.get(key)
        if buf is None or buf.size < n:
            raw = numpy.empty(max(n, 1) * self.dtype.itemsize + 8192, numpy.uint8)
            shift = (self.offset - raw.ctypes.data) % 4096
            buf = raw[shift:shift + max(n, 1) * self.dtype.itemsize].view(self.dtype)
            self._buffers[key] = buf
        return buf

    def _aligned(self, x, direct, displs, counts):
        """Can the messages go from or to ``x`` itself: its blocks contiguous and each one
        that is sent starting at the agreed offset modulo ALIGN."""
        if not direct:
            return False
        at, size = x.ctypes.data, self.dtype.itemsize
        return all((at + o * size) % ALIGN == self.offset
                   for o, c in zip(displs, counts) if c)

    def forward(self, a, b):
        if not self._fits(a, self.shapeA) or not self._fits(b, self.shapeB):
            return self.transfer.forward(a, b)
        self._move(a, b, self._fwd)
        return b

    def backward(self, b, a):
        if not self._fits(b, self.shapeB) or not self._fits(a, self.shapeA):
            return self.transfer.backward(b, a)
        self._move(b, a, self._bwd)
        return a

    def _fits(self, x, shape):
        return (isinstance(x, numpy.ndarray) and x.shape == shape and x.dtype == self.dtype
                and x.flags.c_contiguous)

    def _move(self, src, dst, d):
        me = d.rank
        numpy.copyto(dst[d.dst[me][0]], src[d.src[me][0]])
        if d.size == 1:
            return
        send_direct = self._aligned(src, d.src_direct, d.sdispls, d.scounts)
        recv_direct = self._aligned(dst, d.dst_direct, d.rdispls, d.rcounts)
        self.last = (send_direct, recv_direct)     # the path taken (read by the tests)
        if send_direct:
            sbuf, sdispls = src.reshape(-1), d.sdispls
        else:
            sbuf, sdispls = self._buffer(("s", id(d)), d.sbuf_size), d.spacked
            for s, (sl, count, _) in enumerate(d.src):
                if s != me and count:
                    block = src[sl]
                    numpy.copyto(sbuf[sdispls[s]:sdispls[s] + count].reshape(block.shape),
                                 block)
        if recv_direct:
            rbuf, rdispls = dst.reshape(-1), d.rdispls
        else:
            rbuf, rdispls = self._buffer(("r", id(d)), d.rbuf_size), d.rpacked
        self.comm.Alltoallv([sbuf, (d.scounts, sdispls), self.mpitype],
                            [rbuf, (d.rcounts, rdispls), self.mpitype])
        if not recv_direct:
            for r, (sl, count, _) in enumerate(d.dst):
                if r != me and count:
                    block = dst[sl]
                    numpy.copyto(block, rbuf[rdispls[r]:rdispls[r] + count].reshape(block.shape))


def transfer_method():
    """How the grid's transforms redistribute between stages: ``$PHAGOMPI_TRANSFER``,
    ``packed`` (default, :class:`PackedTransfer`) or ``alltoallw`` (mpi4py-fft's own)."""
    method = config.transfer()
    if method not in ("packed", "alltoallw"):
        raise ValueError(f"PHAGOMPI_TRANSFER = {method!r}: allowed values are 'packed' "
                         "(default) or 'alltoallw'")
    return method


class FFTWEngine(_PFFTShapes):
    """An unpadded PFFT plan run without mpi4py-fft's copies (module docstring)."""

    name = "fftw"

    def __init__(self, pfft, transfer=None):
        self.pfft = pfft
        self.stages = list(pfft.xfftn)          # serial FFTs, first (real input) to last
        method = transfer or transfer_method()
        # the all-to-all between stages
        self.transfers = [
            PackedTransfer(t, like=(self.stages[i].fwd.output_array,
                                    self.stages[i + 1].fwd.input_array,
                                    self.stages[i + 1].bck.output_array,
                                    self.stages[i].bck.input_array))
            if method == "packed" else t for i, t in enumerate(pfft.transfer)]
        self.transfer = method
        self.real_ref = self.stages[0].fwd.input_array
        self.spec_ref = self.stages[-1].fwd.output_array
        self._real_at, self._spec_at = self.real_ref.ctypes.data, self.spec_ref.ctypes.data
        self.scale = 1.0 / float(numpy.prod(pfft.global_shape(False)))

    def empty(self, shape, dtype, zero=True):
        """A new array that FFTW can run on directly when it has a planned shape."""
        for ref in (self.real_ref, self.spec_ref):
            if tuple(shape) == ref.shape and numpy.dtype(dtype) == ref.dtype:
                return aligned_like(ref, zero)
        return (numpy.zeros if zero else numpy.empty)(shape, dtype=dtype)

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


class PaddedEngine(_PFFTShapes):
    """A 3/2-padded PFFT plan through mpi4py-fft's own calls (they truncate and pad)."""

    name = "fftw-padded"

    def __init__(self, pfft):
        self.pfft = pfft

    def empty(self, shape, dtype, zero=True):
        return (numpy.zeros if zero else numpy.empty)(shape, dtype=dtype)

    def forward(self, u, out, overwrite_input=False, mask=None):
        if mask is not None:
            raise ValueError("the 3/2-padded transform takes no 2/3 mask")
        self.pfft.forward(u, out, normalize=True)
        return out

    def backward(self, u_hat, out, overwrite_input=False):
        self.pfft.backward(u_hat, out)
        return out


class SerialEngine:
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

    def shape(self, forward_output=True):
        return self._spec if forward_output else self._shape

    def global_shape(self, forward_output=False):
        return self.shape(forward_output)

    def local_slice(self, forward_output=True):
        return tuple(slice(0, n) for n in self.shape(forward_output))

    def subcomm_sizes(self):
        return (1, 1, 1)

    def empty(self, shape, dtype, zero=True):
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
