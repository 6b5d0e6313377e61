"""The resolution monitor's measure, its calibration and the refined grid of a box.

:func:`spectral_tails`: for each evolved field, the fraction of its fluctuation energy (every
Fourier mode but k = 0, Hermitian pairs counted) outside the cube of modes
|m_i| <= TAIL_CUTOFF * the highest mode kept on each axis (N_i / 2; N_i / 3 with the 2/3 rule).
A field the grid resolves has its energy many decades below the Nyquist wavenumber; one whose
interfaces are too sharp for the grid piles energy there.  :func:`refined`: the grid of the
same box at least a factor finer, with a whole number of points on every axis.
"""

from __future__ import annotations

import functools
import math
import weakref

import numpy

from phagompi.core import comm as _comm

#: the energy above this fraction of the highest mode kept is a field's spectral tail
TAIL_CUTOFF = 2.0 / 3.0
#: the calibration (docs/convergence.md, "The resolution monitor, calibrated"): on every
#: calibration grid the space error of A was at most this times the run's worst spectral tail
TAIL_ERROR_FACTOR = 1.0
#: the default ``output.tail_threshold``: a run whose tails stay below it has a space error of
#: A within 1e-3 by that calibration
TAIL_THRESHOLD = 1e-3 / TAIL_ERROR_FACTOR

_WEIGHTS = weakref.WeakKeyDictionary()


def tail_weights(grid):
    """(band weights per axis, the last axis's weights, the first two axes' weights or None)
    of ``grid``'s local spectral pencil, on its backend; made once per grid.  The weights count
    the full box's modes each stored coefficient stands for (:meth:`Basis.spectral_weights`:
    2 for the pairs (m, -m) stored once, on the last axis and on mirrored ones); the bands
    carry them."""
    held = _WEIGHTS.get(grid)
    if held is None:
        bands, weights = [], []
        for axis in range(3):
            n, sl = grid.shape[axis], grid.spectral_slices[axis]
            m = grid.basis.modes(axis)
            top = n / 3.0 if grid.dealias == "2/3" else n / 2.0
            w = grid.basis.spectral_weights(axis)
            bands.append(numpy.ascontiguousarray(((numpy.abs(m) <= TAIL_CUTOFF * top) * w)[sl]))
            weights.append(numpy.ascontiguousarray(w[sl]))
        put = grid.backend.from_host
        held = (tuple(put(b) for b in bands), put(weights[2]),
                (put(weights[0]), put(weights[1])) if grid.basis.mirrored else None)
        _WEIGHTS[grid] = held
    return held


def spectral_tails(grid, groups):
    """The tail of each group of spectral fields (one field, or the components of a vector,
    whose energies add), all groups in one reduction; 0 for a constant field.  Two matrix-vector
    products per field (no full-size temporary but |u|^2)."""
    xp = grid.xp
    (b0, b1, b2), w, w01 = tail_weights(grid)
    owner = all(sl.start == 0 for sl in grid.spectral_slices)
    local = []
    for group in groups:
        total = band = 0.0
        for u in group:
            a = u.real * u.real
            a += u.imag * u.imag
            total += (float(xp.sum(a @ w)) if w01 is None
                      else float(w01[0] @ ((a @ w) @ w01[1])))
            band += float(b0 @ ((a @ b2) @ b1))
            if owner:
                zero = float(a[0, 0, 0])
                total -= zero
                band -= zero
        local += [total, band]
    sums = grid.comm.allreduce(local, op=_comm.sum_each) if grid.size > 1 else local
    return [max(total - band, 0.0) / total if total > 0 else 0.0
            for total, band in zip(sums[0::2], sums[1::2])]


def refined(shape, dx, factor=1.5):
    """(dx, shape) of the coarsest grid of the same box at least ``factor`` times finer per
    axis: n = k * (n0 / gcd(n0)) points (every axis a whole number of points at one spacing),
    k the smallest whole number with k >= factor * gcd(n0).  A ``factor`` below 1 gives the
    finest grid at least that much coarser (k <= factor * gcd, at least 1)."""
    n0 = [int(n) for n in shape]
    g = functools.reduce(math.gcd, n0)
    k = math.ceil(factor * g - 1e-9) if factor >= 1 else max(1, math.floor(factor * g + 1e-9))
    return g * float(dx) / k, [k * n // g for n in n0]
