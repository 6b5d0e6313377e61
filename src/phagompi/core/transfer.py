"""The redistribution between the stages of a distributed transform:
:class:`PackedTransfer`, mpi4py-fft's ``Transfer`` done with contiguous blocks (what
:class:`~phagompi.core.fft.FFTWEngine` uses under MPICH; ``PHAGOMPI_TRANSFER`` chooses, see
:func:`~phagompi.core.fft.transfer_method`)."""

from __future__ import annotations

import numpy

ALIGN = 64   # bytes: at least every SIMD alignment FFTW checks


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
