"""The global reductions of a :class:`~phagompi.core.grid.Grid` (sums, integrals, extremes,
norms, spectral integrals and Parseval's sums), each one ``allreduce`` over the grid's ranks,
over the full box's points and modes: on mirrored axes each kept point and coefficient is
weighted by the full box's points or modes it stands for (:mod:`phagompi.core.basis`)."""

from __future__ import annotations

import numpy

from phagompi.core import comm as _comm
from phagompi.core.kernels import jit


class Reductions:
    """Mixed into :class:`~phagompi.core.grid.Grid` (which provides ``comm``, ``xp``,
    ``backend``, ``basis``, the layouts and the weights made with its wavenumbers)."""

    def sum(self, a):
        """Global sum of a local array over the full box's points (float64 accumulation; on
        mirrored axes each kept point weighted by the points it stands for)."""
        if self.point_weights is not None:
            local = float(numpy.sum(numpy.sum(a, axis=2, dtype=numpy.float64) * self.point_weights))
        else:
            local = float(self.xp.sum(a, dtype=numpy.float64))
        return self.comm.allreduce(local, op=_comm.SUM)

    def integral(self, a, layout=None):
        """Global integral of a physical-layout array, micron^3 times its unit (of an even field
        on mirrored axes: an odd one integrates to zero)."""
        layout = self.physical if layout is None else layout
        return self.sum(a) * layout.cell_volume

    def mean(self, a, layout=None):
        layout = self.physical if layout is None else layout
        shape = self.basis.full_shape if self.basis.mirrored else layout.global_shape
        return self.sum(a) / (shape[0] * shape[1] * shape[2])

    def min(self, a):
        return self.comm.allreduce(float(self.xp.min(a)), op=_comm.MIN)

    def max(self, a):
        return self.comm.allreduce(float(self.xp.max(a)), op=_comm.MAX)

    def norm_inf(self, a):
        """max |a| over the whole box."""
        return self.comm.allreduce(float(self.xp.max(self.xp.abs(a))), op=_comm.MAX)

    def norm2(self, a, layout=None):
        """L2 norm sqrt(Int a^2 dV) over the box."""
        return self.integral(a * a, layout) ** 0.5

    def spectral_integrals(self, *u_hats):
        """The integrals over the box of the fields whose spectral coefficients are given
        (their mean, the k = 0 coefficient, times the box volume), in one reduction."""
        owner = all(sl.start == 0 for sl in self.spectral_slices)
        local = [float(u[0, 0, 0].real) if owner else 0.0 for u in u_hats]
        # one rank holds k = 0, the others add zeros: the sum is exact on any rank count
        total = self.comm.allreduce(local, op=_comm.sum_each) if self.size > 1 else local
        return [m * self.volume for m in total]

    def spectral_sum_squares(self, u_hat):
        """sum over all modes of |u_hat|^2 (= mean of u^2 by Parseval), Hermitian pairs counted.

        With compiled loops (engine numba, complex128) one pass of
        :func:`phagompi.core.kernels.jit.weighted_sum_squares` (the adaptive step makes five
        sums a step; in C order, so the same value as numpy's to round-off, not the same bits);
        otherwise the weighted squares ``w (re^2 + im^2)`` go into two real arrays kept for the
        next call and numpy sums them."""
        xp = self.xp
        if self.backend.engine == "numba" and not self.basis.mirrored:   # one compiled pass
            local = jit.weighted_sum_squares(u_hat, self.mode_weights_last)
            if local is not None:
                return self.comm.allreduce(local, op=_comm.SUM)
        re, im = u_hat.real, u_hat.imag
        held = getattr(self, "_squares", None)
        if held is None or held[0].shape != re.shape or held[0].dtype != re.dtype:
            held = self._squares = (xp.empty(re.shape, re.dtype), xp.empty(re.shape, re.dtype))
        a, b = held
        xp.multiply(re, re, out=a)
        xp.multiply(im, im, out=b)
        xp.add(a, b, out=a)
        xp.multiply(self.mode_weights, a, out=a)
        local = float(xp.sum(a, dtype=numpy.float64))
        return self.comm.allreduce(local, op=_comm.SUM)

    def all_finite(self, a):
        """True on every rank when ``a`` is finite on every rank."""
        ok = bool(self.xp.all(self.xp.isfinite(a)))
        return self.comm.allreduce(ok, op=_comm.LAND)

    def mirror_asymmetry(self, groups):
        """For each group of spectral fields (a scalar, or the components of a vector with
        their signs under the mirror), ``|u - M u| / |u|`` with ``M`` the mirror about the
        planes x = 0, L/2 of the box (the planes ``grid.symmetry = "x"`` imposes): in spectral
        space ``(M u)_m = s u_{-m}`` along axis 0, which every spectral pencil holds whole.
        All groups in one reduction; 0 where x is mirrored (the state is symmetric by
        construction) or the group is zero.  ``groups``: lists of (u_hat, sign)."""
        if 0 in self.basis.mirrored:
            return [0.0] * len(groups)
        n = self.shape[0]
        if self.spectral_slices[0] != slice(0, n):
            raise RuntimeError("the spectral pencil does not hold axis 0 whole")
        xp, w = self.xp, self.mode_weights
        flip = (-numpy.arange(n)) % n
        local = []
        for group in groups:
            diff = norm = 0.0
            for u, sign in group:
                d = u - sign * u[flip]
                diff += float(xp.sum(w * (d.real * d.real + d.imag * d.imag)))
                norm += float(xp.sum(w * (u.real * u.real + u.imag * u.imag)))
            local += [diff, norm]
        sums = self.comm.allreduce(local, op=_comm.sum_each) if self.size > 1 else local
        return [(d / s) ** 0.5 if s > 0 else 0.0 for d, s in zip(sums[0::2], sums[1::2])]
