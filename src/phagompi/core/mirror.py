"""The transforms of a box with mirrored axes (:mod:`phagompi.core.basis`).

:class:`MirrorEngine` has the interface of the periodic engines of :mod:`phagompi.core.fft`
(``shape``, ``global_shape``, ``local_slice``, ``forward``, ``backward``, ``empty``) and one
argument more, the ``parity`` of the field.  It runs an mpi4py-fft ``PFFT`` plan of the kept
points (``collapse=False``: one serial stage per axis) stage by stage: FFTW's real-to-complex
transform along the periodic last axis, the plan's redistributions between the stages
(:func:`~phagompi.core.fft.plan_transfers`, the same as the periodic engine's), and along each
mirrored axis, in place of the plan's complex FFT, the real-to-real transform of the field's
parity on that axis (``scipy.fft``, applied to the real and imaginary parts): DCT-I on all the
kept points for an even field, DST-I on the points between the mirror planes for an odd one
(zero on the planes, and in the sine coefficients' slots m = 0 and N/2).  Both are their own
inverse up to the factor 2(N/2) = N, so the forward transform scales once by 1/N_full (the full
box's point count: the coefficients are the full box's, see :mod:`~phagompi.core.basis`) and
the backward transform is unscaled, as in the periodic engines.  A periodic axis other than the
last (the y axis of a one-plane box) keeps the plan's complex FFT.

Without mpi4py-fft (one rank), :class:`SerialMirrorEngine` does the same with ``numpy.fft``.
"""

from __future__ import annotations

import numpy
import scipy.fft

from phagompi.core.basis import MIRROR, SCALAR
from phagompi.core.fft import PFFTShapes, SerialShapes, plan_transfers, transfer_method
from phagompi.core.kernels.r2r import HalfLength
from phagompi.core.placement import aligned_like, staggered_empty


def _interior(axis):
    sl = [slice(None)] * 3
    sl[axis] = slice(1, -1)
    return tuple(sl)


def _planes(axis):
    first, last = [slice(None)] * 3, [slice(None)] * 3
    first[axis], last[axis] = 0, -1
    return tuple(first), tuple(last)


def half_length(shape, axis, dtype, threads=1):
    """The compiled half-length DCT-I/DST-I of ``axis`` for arrays of ``shape``
    (:class:`~phagompi.core.kernels.r2r.HalfLength`), or None where it does not apply."""
    try:
        return HalfLength(shape, axis, dtype, threads)
    except (ValueError, ImportError):
        return None


def real_to_real(src, dst, axis, odd, workers=1, fast=None):
    """dst = DCT-I (even) or DST-I between the planes (odd) of ``src`` along ``axis``,
    unnormalised; ``src`` and ``dst`` may be the same array.  ``fast``: a
    :func:`half_length` transform of these arrays, where there is one (else scipy's)."""
    if fast is not None and fast(src, dst, odd):
        return dst
    if odd:
        inner = _interior(axis)
        dst[inner] = scipy.fft.dst(src[inner], type=1, axis=axis, workers=workers)
        first, last = _planes(axis)
        dst[first] = 0
        dst[last] = 0
    else:
        dst[...] = scipy.fft.dct(src, type=1, axis=axis, workers=workers)
    return dst


class MirrorEngine(PFFTShapes):
    """A PFFT plan of the kept points run stage by stage, the mirrored axes by parity."""

    name = "fftw+dct/dst"

    def __init__(self, pfft, basis, transfer=None, threads=1):
        self.pfft = pfft
        self.basis = basis
        self.stages = list(pfft.xfftn)            # first (real input, last axis) to last
        self.stage_axes = [int(s.axes[-1]) for s in self.stages]
        if len(self.stages) != 3 or self.stage_axes[0] != 2:
            raise RuntimeError(f"mirror transforms need one stage per axis, the last axis "
                               f"first; the plan has axes {self.stage_axes}")
        self.transfer = transfer or transfer_method()
        # one rank: the stages' arrays hold the whole box alike, a redistribution is a copy
        self.transfers = (plan_transfers(pfft, self.transfer) if max(self.subcomm_sizes()) > 1
                          else [])
        self.real_ref = self.stages[0].fwd.input_array
        self.spec_ref = self.stages[-1].fwd.output_array
        self.scale = 1.0 / float(numpy.prod(basis.full_shape))
        self.workers = int(threads)
        self.fast = {(i, d): half_length(getattr(self.stages[i], d).input_array.shape,
                                         self.stage_axes[i], self.stages[i].fwd.output_array.dtype,
                                         threads)
                     for i in (1, 2) for d in ("fwd", "bck")
                     if basis.kinds[self.stage_axes[i]] == MIRROR}

    def empty(self, shape, dtype, zero=True):
        for ref in (self.real_ref, self.spec_ref):
            if tuple(shape) == ref.shape and numpy.dtype(dtype) == ref.dtype:
                return aligned_like(ref, zero)
        return staggered_empty(tuple(shape), dtype, zero)

    def _run(self, i, src, dst, parity, forward):
        axis = self.stage_axes[i]
        if self.basis.kinds[axis] == MIRROR:
            fast = self.fast.get((i, "fwd" if forward else "bck"))
            return real_to_real(src, dst, axis, parity[axis], self.workers, fast)
        stage = self.stages[i].fwd if forward else self.stages[i].bck
        stage(src, dst, implicit=True)
        return dst

    def _move(self, i, forward):
        """The redistribution between stages i and i + 1 (a copy where the plan has none)."""
        st = self.stages
        if forward:
            src, dst = st[i].fwd.output_array, st[i + 1].fwd.input_array
        else:
            src, dst = st[i + 1].bck.output_array, st[i].bck.input_array
        if self.transfers:
            (self.transfers[i].forward if forward else self.transfers[i].backward)(src, dst)
        elif src is not dst:
            numpy.copyto(dst, src)

    def _direct(self, i):
        """Does stage i read the previous stage's array itself (one rank: the stages' arrays
        hold the same block, so the redistribution is a copy; a mirrored stage reads and writes
        any array)?"""
        return not self.transfers and self.basis.kinds[self.stage_axes[i]] == MIRROR

    def forward(self, u, out, overwrite_input=False, mask=None, parity=SCALAR):
        """out = (mask *) transform(u) / N_full; ``u`` is kept."""
        st = self.stages
        numpy.copyto(self.real_ref, u)
        st[0].fwd(self.real_ref, st[0].fwd.output_array, implicit=True)
        prev = st[0].fwd.output_array
        for i in (1, 2):
            if self._direct(i):
                src = prev
            else:
                self._move(i - 1, True)
                src = st[i].fwd.input_array
            last = i == 2 and self._direct(2) and out.shape == prev.shape and out.dtype == prev.dtype
            prev = self._run(i, src, out if last else st[i].fwd.output_array, parity, True)
        factor = self.scale if mask is None else mask
        if prev is out:
            out *= factor
        else:
            numpy.multiply(prev, factor, out=out)
        return out

    def backward(self, u_hat, out, overwrite_input=False, parity=SCALAR):
        """out = inverse transform(u_hat), unscaled; ``u_hat`` is kept."""
        st = self.stages
        prev = self._run(2, u_hat, st[2].bck.output_array, parity, False)
        if self._direct(1):          # straight into the last stage's input
            self._run(1, prev, st[0].bck.input_array, parity, False)
        else:
            self._move(1, False)
            self._run(1, st[1].bck.input_array, st[1].bck.output_array, parity, False)
            self._move(0, False)
        st[0].bck(st[0].bck.input_array, self.real_ref, implicit=True)
        numpy.copyto(out, self.real_ref)
        return out


class SerialMirrorEngine(SerialShapes):
    """One rank without mpi4py-fft: numpy's real FFT along the last axis, the mirrored axes by
    parity, numpy's complex FFT along a periodic first or second axis."""

    name = "numpy.fft+dct/dst"

    def __init__(self, basis, real_dtype):
        self.basis = basis
        self._shape = basis.shape
        self._spec = basis.spectral_shape
        self.scale = 1.0 / float(numpy.prod(basis.full_shape))

    def empty(self, shape, dtype, zero=True):
        return staggered_empty(tuple(shape), dtype, zero)

    def forward(self, u, out, overwrite_input=False, mask=None, parity=SCALAR):
        a = numpy.fft.rfft(u, axis=2)
        for axis in (1, 0):
            if self.basis.kinds[axis] == MIRROR:
                real_to_real(a, a, axis, parity[axis])
            else:
                a = numpy.fft.fft(a, axis=axis)
        numpy.multiply(a, self.scale if mask is None else mask, out=out)
        return out

    def backward(self, u_hat, out, overwrite_input=False, parity=SCALAR):
        a = numpy.array(u_hat)
        for axis in (0, 1):
            if self.basis.kinds[axis] == MIRROR:
                real_to_real(a, a, axis, parity[axis])
            else:
                a = numpy.fft.ifft(a, axis=axis, norm="forward")
        out[...] = numpy.fft.irfft(a, n=self._shape[2], axis=2, norm="forward")
        return out
