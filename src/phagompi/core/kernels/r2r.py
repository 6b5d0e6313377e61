"""DCT-I and DST-I along one axis of a complex array, each by one complex FFT of half the
length, with compiled loops before and after it (numba).

FFTW's REDFT00 on a complex array (real and imaginary parts, two real lines each) saved
nothing on a mirrored stage (measured: 0.65 ms for a 29 x 29 x 37 complex array along axis 0,
against 0.29 ms for the full box's 56 x 56 x 37 complex FFT; why, a guess: it goes through a
real transform of 2n points).  The classic reduction (the ``cosft1``/``sinft`` of Numerical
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

# Each kernel is written once with the transform's index J, and made for axis 0 or 1 with its
# loops in memory order (the arrays C-contiguous: numba then knows the unit stride of the
# innermost index q): OUTER and INNER open the loops over J (to RANGE) and over p, the other
# one of the first two axes; IDX(e) indexes an array with J = e.
DCT_PRE = """import numba
@numba.njit(cache=True)
def kernel(x, z, first, s, c):
    n = z.shape[AXIS]
    first[...] = 0.0
    OUTER
        INNER
            for q in range(x.shape[2]):
                a = x[IDX(J)]
                b = x[IDX(n - J)]
                d = a - b
                z[IDX(J)] = 0.5 * (a + b) - s[J] * d
                first[p, q] += c[J] * d
"""

DST_PRE = """import numba
@numba.njit(cache=True)
def kernel(x, z, first, s, c):
    n = z.shape[AXIS]
    OUTER
        INNER
            for q in range(x.shape[2]):
                if J == 0:
                    z[IDX(J)] = 0.0
                else:
                    a = x[IDX(J)]
                    b = x[IDX(n - J)]
                    z[IDX(J)] = s[J] * (a + b) + 0.5 * (a - b)
"""

DCT_POST = """import numba
@numba.njit(cache=True)
def kernel(f, first, y):
    n = f.shape[AXIS]
    h = n // 2
    OUTER
        INNER
            for q in range(f.shape[2]):
                a = f[IDX(J)]
                b = f[IDX((n - J) % n)]
                y[IDX(2 * J)] = a + b
                if J == 0:
                    y[IDX(1)] = first[p, q]
                elif J < h:
                    first[p, q] += 1j * (a - b)
                    y[IDX(2 * J + 1)] = first[p, q]
"""

DST_POST = """import numba
@numba.njit(cache=True)
def kernel(f, first, y):
    n = f.shape[AXIS]
    h = n // 2
    OUTER
        INNER
            for q in range(f.shape[2]):
                a = f[IDX(J)]
                b = f[IDX((n - J) % n)]
                if J == 0:
                    y[IDX(0)] = 0.0
                    y[IDX(n)] = 0.0
                    first[p, q] = a
                    y[IDX(1)] = a
                elif J < h:
                    y[IDX(2 * J)] = 1j * (a - b)
                    first[p, q] += a + b
                    y[IDX(2 * J + 1)] = first[p, q]
"""

#: the range of J of each kernel (the pre kernels read x_0..x_n to make z_0..z_{n-1}; the
#: post kernels read F_k, F_{n-k} for k = 0..n/2)
_RANGE = {"pre": "n", "post": "h + 1"}


def _index(text, axis):
    """``text`` with every IDX(e) made the index of J = e along ``axis``."""
    out, at = [], 0
    while True:
        i = text.find("IDX(", at)
        if i < 0:
            return "".join(out) + text[at:]
        depth, j = 1, i + 4
        while depth:
            depth += {"(": 1, ")": -1}.get(text[j], 0)
            j += 1
        e = text[i + 4:j - 1]
        out += [text[at:i], f"{e}, p, q" if axis == 0 else f"p, {e}, q"]
        at = j


def kernel_text(template, stage, axis):
    """The kernel of ``template`` (pre or post ``stage``) for ``axis`` 0 or 1."""
    loop_j = f"for J in range({_RANGE[stage]}):"
    loop_p = "for p in range(first.shape[0]):"
    outer, inner = (loop_j, loop_p) if axis == 0 else (loop_p, loop_j)
    text = template.replace("AXIS", str(axis)).replace("OUTER", outer).replace("INNER", inner)
    return _index(text, axis)


class HalfLength:
    """DCT-I and DST-I along ``axis`` of complex arrays of ``shape`` (n + 1 points along it, n
    even), with the scratch arrays and the n-point FFTW plan held."""

    def __init__(self, shape, axis, dtype=numpy.complex128, threads=1):
        from mpi4py_fft import fftw  # noqa: PLC0415 (CPU path only)

        n = shape[axis] - 1
        if (n < 4 or n % 2 or axis not in (0, 1) or numpy.dtype(dtype) != numpy.complex128
                or not jit.enabled()):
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
        self.texts = {kind: (kernel_text(pre, "pre", axis), kernel_text(post, "post", axis))
                      for kind, pre, post in (("dct", DCT_PRE, DCT_POST),
                                              ("dst", DST_PRE, DST_POST))}

    def __call__(self, src, dst, odd):
        """dst = DCT-I (odd False) or DST-I (odd True) of ``src`` along the axis, unnormalised
        (``src`` may be ``dst``); False where a compiled loop failed (nothing usable written)."""
        kind = "dst" if odd else "dct"
        pre, post = self.texts[kind]
        if jit.run_fixed(f"{kind}-pre-{self.axis}", pre, (src, self.z, self.first, self.s, self.c),
                         "scipy's transforms instead") is jit.FAILED:
            return False
        self.plan(self.z, self.f, implicit=True)
        return jit.run_fixed(f"{kind}-post-{self.axis}", post, (self.f, self.first, dst),
                             "scipy's transforms instead") is not jit.FAILED
