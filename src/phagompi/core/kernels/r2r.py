"""DCT-I and DST-I along one axis of a complex array, each by one complex FFT of half the
length, with compiled loops before and after it (numba).

FFTW's REDFT00 computes a DCT-I of n + 1 points through a real transform of 2n points, and on a
complex array it runs twice (real and imaginary parts): as much work per line as the full
box's complex FFT of 2n points, so a mirrored axis saved nothing on its own stage (measured:
0.65 ms for a 29 x 29 x 37 complex array along axis 0, against 0.29 ms for the full box's
56 x 56 x 37 complex FFT).  The classic reduction (the ``cosft1``/``sinft`` of Numerical
Recipes, 12.3) needs one real FFT of n points per real line; the two lines of a complex array
(real and imaginary parts) go through one complex FFT of n points together.  With
``a_j = x_j``, ``b_j = x_{n-j}``, ``s_j = sin(pi j / n)``, ``c_j = cos(pi j / n)`` (j = 0..n-1)
and ``F`` the n-point FFT of ``z``:

* DCT-I (``Y_k = x_0 + (-1)^k x_n + 2 sum_{j=1}^{n-1} x_j cos(pi j k / n)``):
  ``z_j = (a_j + b_j) / 2 - s_j (a_j - b_j)``; ``Y_{2k} = F_k + F_{n-k}``;
  ``Y_1 = x_0 - x_n + sum_{j>=1} c_j (a_j - b_j)``, ``Y_{2k+1} = Y_{2k-1} + i (F_k - F_{n-k})``;
* DST-I (``Y_k = 2 sum_{j=1}^{n-1} x_j sin(pi j k / n)``, ``x_0 = x_n = 0``):
  ``z_j = s_j (a_j + b_j) + (a_j - b_j) / 2``, ``z_0 = 0``; ``Y_{2k} = i (F_k - F_{n-k})``;
  ``Y_1 = F_0``, ``Y_{2k+1} = Y_{2k-1} + F_k + F_{n-k}``; ``Y_0 = Y_n = 0``.

Both are exact identities (``tests/test_mirror.py`` checks them against scipy's DCT-I and
DST-I to round-off).  n must be even; :class:`HalfLength` refuses other shapes (the caller then
uses scipy's transforms).
"""

from __future__ import annotations

import numpy

from phagompi.core.kernels import jit

DCT_PRE = """import numba
@numba.njit(cache=True)
def kernel(x, z, first, s, c):
    n = x.shape[0] - 1
    for p in range(x.shape[1]):
        for q in range(x.shape[2]):
            first[p, q] = x[0, p, q] - x[n, p, q]
    for j in range(n):
        sj = s[j]
        cj = c[j]
        for p in range(x.shape[1]):
            for q in range(x.shape[2]):
                a = x[j, p, q]
                b = x[n - j, p, q]
                d = a - b
                z[j, p, q] = 0.5 * (a + b) - sj * d
                if j > 0:
                    first[p, q] += cj * d
"""

DST_PRE = """import numba
@numba.njit(cache=True)
def kernel(x, z, first, s, c):
    n = x.shape[0] - 1
    for p in range(x.shape[1]):
        for q in range(x.shape[2]):
            z[0, p, q] = 0.0
    for j in range(1, n):
        sj = s[j]
        for p in range(x.shape[1]):
            for q in range(x.shape[2]):
                a = x[j, p, q]
                b = x[n - j, p, q]
                z[j, p, q] = sj * (a + b) + 0.5 * (a - b)
"""

DCT_POST = """import numba
@numba.njit(cache=True)
def kernel(f, first, y):
    n = f.shape[0]
    h = n // 2
    for k in range(h + 1):
        kk = (n - k) % n
        for p in range(f.shape[1]):
            for q in range(f.shape[2]):
                a = f[k, p, q]
                b = f[kk, p, q]
                y[2 * k, p, q] = a + b
                if k == 0:
                    y[1, p, q] = first[p, q]
                elif k < h:
                    first[p, q] += 1j * (a - b)
                    y[2 * k + 1, p, q] = first[p, q]
"""

DST_POST = """import numba
@numba.njit(cache=True)
def kernel(f, first, y):
    n = f.shape[0]
    h = n // 2
    for k in range(h + 1):
        kk = (n - k) % n
        for p in range(f.shape[1]):
            for q in range(f.shape[2]):
                a = f[k, p, q]
                b = f[kk, p, q]
                if k == 0:
                    y[0, p, q] = 0.0
                    y[n, p, q] = 0.0
                    first[p, q] = a
                    y[1, p, q] = a
                elif k < h:
                    y[2 * k, p, q] = 1j * (a - b)
                    first[p, q] += a + b
                    y[2 * k + 1, p, q] = first[p, q]
"""


def _front(a, axis):
    """``a`` viewed with ``axis`` first (the kernels run along axis 0)."""
    return a if axis == 0 else numpy.swapaxes(a, 0, axis)


class HalfLength:
    """DCT-I and DST-I along ``axis`` of complex arrays of ``shape`` (n + 1 points along it, n
    even), with the scratch arrays and the n-point FFTW plan held."""

    def __init__(self, shape, axis, dtype=numpy.complex128, threads=1):
        from mpi4py_fft import fftw  # noqa: PLC0415 (CPU path only)

        n = shape[axis] - 1
        if n < 4 or n % 2 or numpy.dtype(dtype) != numpy.complex128 or not jit.enabled():
            raise ValueError("no half-length transform for this shape, dtype or without numba")
        self.axis = axis
        zshape = list(shape)
        zshape[axis] = n
        self.z = fftw.aligned(tuple(zshape), dtype=numpy.complex128)
        self.f = fftw.aligned(tuple(zshape), dtype=numpy.complex128)
        self.plan = fftw.fftn(self.z, axes=(axis,), threads=threads, output_array=self.f,
                              flags=(fftw.flag_dict["FFTW_ESTIMATE"],
                                     fftw.flag_dict["FFTW_DESTROY_INPUT"]))
        rest = [m for a, m in enumerate(shape) if a != axis]
        self.first = numpy.empty(rest, dtype=numpy.complex128)
        j = numpy.arange(n, dtype=numpy.float64)
        self.s, self.c = numpy.sin(numpy.pi * j / n), numpy.cos(numpy.pi * j / n)

    def __call__(self, src, dst, odd):
        """dst = DCT-I (odd False) or DST-I (odd True) of ``src`` along the axis, unnormalised
        (``src`` may be ``dst``); False where a compiled loop failed (nothing usable written)."""
        x, z = _front(src, self.axis), _front(self.z, self.axis)
        kind = "dst" if odd else "dct"
        pre, post = (DST_PRE, DST_POST) if odd else (DCT_PRE, DCT_POST)
        if jit.run_fixed(f"{kind}-pre", pre, (x, z, self.first, self.s, self.c),
                         "scipy's transforms instead") is jit.FAILED:
            return False
        self.plan(self.z, self.f, implicit=True)
        return jit.run_fixed(f"{kind}-post", post, (_front(self.f, self.axis), self.first,
                                                _front(dst, self.axis)),
                             "scipy's transforms instead") is not jit.FAILED
