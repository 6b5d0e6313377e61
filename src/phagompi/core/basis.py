"""The basis of each axis of the box: what the transforms, the wavenumbers, the derivatives,
the parities and the integration weights are, asked of one object by every layer.

An axis is ``periodic`` (Fourier modes; the points ``x_i = i dx``, ``i = 0..N-1``) or
``mirror``: the fields are mirror-symmetric about the planes ``x = 0`` and ``x = L/2`` of the
periodic box (its points 0 and N/2), so that only the points ``i = 0..N/2`` are kept (a half
of the axis, both mirror planes included) and each field is even or odd about the planes:

* an even field is a cosine series, its coefficients those of DCT-I on the N/2 + 1 points
  (``a_m``, ``m = 0..N/2``);
* an odd field vanishes on the planes and is a sine series, DST-I on the N/2 - 1 points between
  them (``s_m``, ``m = 1..N/2-1``), stored at its m with ``s_0 = s_{N/2} = 0`` so that every
  field of the grid has one spectral shape.

Both are the periodic box's Fourier coefficients of the unfolded field, exactly: ``u_hat_m =
u_hat_-m = a_m`` for an even field and ``u_hat_+-m = -+i s_m`` for an odd one (with the same 1/N
of the periodic transform), so a run on the mirror axes is the full box's run of a symmetric
state, to round-off.  A derivative flips the parity of its axis: ``d/dx`` takes ``a_m`` to the
sine coefficients ``-k_m a_m`` and ``s_m`` to the cosine coefficients ``+k_m s_m`` (on a periodic
axis both are ``i k_m``); the Laplacian keeps it.  The parity of a field is three flags, one per
axis (0 even, 1 odd; a periodic axis ignores its flag): :data:`SCALAR`, the components of
:data:`VECTOR` (component j odd in axis j: the gradient of a scalar), :func:`flip`.

The last axis is always periodic (the real-to-complex transform runs along it).
"""

from __future__ import annotations

import math

import numpy

PERIODIC, MIRROR = "periodic", "mirror"
#: ``grid.symmetry``: the mirrored axes by name
SYMMETRIES = {"none": (), "x": (0,), "y": (1,), "xy": (0, 1)}
#: the parity of a scalar (rho, Phi, Psi) and of each component of a vector (p, grad rho)
SCALAR = (0, 0, 0)
VECTOR = ((1, 0, 0), (0, 1, 0), (0, 0, 1))


def flip(parity, *axes):
    """``parity`` with each of ``axes`` flipped (the parity of a derivative along them)."""
    return tuple(p ^ (1 if a in axes else 0) for a, p in enumerate(parity))


def symmetry_axes(symmetry):
    """The mirrored axes of a ``grid.symmetry`` name (or of a tuple of axes)."""
    if isinstance(symmetry, str):
        if symmetry not in SYMMETRIES:
            raise ValueError(f"grid.symmetry = {symmetry!r}: allowed values are "
                             f"{', '.join(SYMMETRIES)}")
        return SYMMETRIES[symmetry]
    axes = tuple(sorted(set(int(a) for a in symmetry)))
    if any(a not in (0, 1) for a in axes):
        raise ValueError(f"grid.symmetry = {symmetry!r}: only the axes x and y can be mirrored")
    return axes


class Basis:
    """The bases of the three axes of a box of ``shape`` points (the full periodic box)
    spaced ``dx``, with the axes ``mirrored`` (0 and/or 1).

    Global, rank-independent description; :meth:`local` gives the arrays of one spectral
    pencil and one real block."""

    def __init__(self, shape, dx, mirrored=()):
        self.full_shape = tuple(int(n) for n in shape)
        self.dx = tuple(float(h) for h in dx)
        self.lengths = tuple(n * h for n, h in zip(self.full_shape, self.dx))
        self.mirrored = symmetry_axes(mirrored)
        for a in self.mirrored:
            if self.full_shape[a] % 2:
                raise ValueError(f"grid.n = {list(self.full_shape)}: a mirrored axis needs an "
                                 f"even number of points (axis {'xyz'[a]} has "
                                 f"{self.full_shape[a]})")
        self.kinds = tuple(MIRROR if a in self.mirrored else PERIODIC for a in range(3))
        #: the points kept per axis (the real arrays' global shape)
        self.shape = tuple(n // 2 + 1 if k == MIRROR else n
                           for n, k in zip(self.full_shape, self.kinds))
        #: the global spectral shape
        self.spectral_shape = (self.shape[0], self.shape[1], self.full_shape[2] // 2 + 1)
        #: the full box's points per kept point (the volume each one stands for, in cells)
        self.fold = 2 ** len(self.mirrored)

    @property
    def name(self):
        return {axes: name for name, axes in SYMMETRIES.items()}[self.mirrored]

    def describe(self):
        """'none', or the mirror planes in words."""
        if not self.mirrored:
            return "none (the full periodic box)"
        planes = " and ".join(f"{'xyz'[a]} = 0, {self.lengths[a] / 2:g}" for a in self.mirrored)
        return f"{self.name}: mirror planes {planes} (1/{self.fold} of the box computed)"

    # ---------------------------------------------------------------- modes and wavenumbers
    def modes(self, axis):
        """The integer mode numbers m of the global spectral axis."""
        n = self.full_shape[axis]
        if self.kinds[axis] == MIRROR:
            return numpy.arange(n // 2 + 1, dtype=numpy.float64)
        if axis == 2:
            return numpy.arange(n // 2 + 1, dtype=numpy.float64)
        return numpy.fft.fftfreq(n, 1.0 / n)

    def wavenumbers(self, axis):
        """(k, k with the Nyquist mode zeroed), 1/micron, of the global spectral axis."""
        n, m = self.full_shape[axis], self.modes(axis)
        k = 2.0 * math.pi / self.lengths[axis] * m
        k_odd = k.copy()
        if n % 2 == 0:
            k_odd[numpy.abs(m) == n // 2] = 0.0   # odd derivatives of the Nyquist mode vanish
        return k, k_odd

    def derivative_sign(self, axis, parity):
        """The factor by which ``k_odd`` of ``axis`` multiplies the coefficients of a field of
        ``parity`` for its derivative: ``1j`` on a periodic axis, ``-1`` (cosine to sine) or
        ``+1`` (sine to cosine) on a mirrored one."""
        if self.kinds[axis] == PERIODIC:
            return 1j
        return 1.0 if parity[axis] else -1.0

    def dealias_mask(self, axis):
        """The 2/3 rule's kept modes of the global spectral axis."""
        return numpy.abs(self.modes(axis)) < self.full_shape[axis] / 3.0

    # ---------------------------------------------------------------- weights
    def spectral_weights(self, axis):
        """Per global spectral index: how many modes of the full box's Fourier series it
        stands for in a sum of squares (Parseval): 2 for the pairs (m, -m) that the last axis
        and the mirrored axes store once, 1 for m = 0 and the Nyquist mode."""
        n = self.full_shape[axis]
        if self.kinds[axis] == PERIODIC and axis != 2:
            return numpy.ones(n)
        w = numpy.full(n // 2 + 1, 2.0)
        w[0] = 1.0
        if n % 2 == 0:
            w[-1] = 1.0
        return w

    def real_weights(self, axis):
        """Per global real index: how many points of the full box it stands for (1 on the
        mirror planes, 2 between them; 1 on a periodic axis)."""
        if self.kinds[axis] == PERIODIC:
            return numpy.ones(self.shape[axis])
        w = numpy.full(self.shape[axis], 2.0)
        w[0] = w[-1] = 1.0
        return w

    # ---------------------------------------------------------------- folding
    def unfold(self, a, parity=SCALAR):
        """The full box's array of a global array ``a`` of the kept points (host arrays)."""
        out = numpy.asarray(a)
        for axis in self.mirrored:
            n = self.full_shape[axis]
            inner = numpy.take(out, numpy.arange(n // 2 - 1, 0, -1), axis=axis)
            out = numpy.concatenate([out, -inner if parity[axis] else inner], axis=axis)
        return out

    def images(self, slices, block, parity=SCALAR):
        """The full box's parts of a rank's ``block`` of kept points at global ``slices``: for
        each subset of the mirrored axes (the same number on every rank, an empty part where
        the block has no point between the planes), the full box's slices and the block's
        points mirrored across those axes (i -> N - i for 0 < i < N/2, negated where the field
        is odd), the block itself first."""
        subsets = [()]
        for a in self.mirrored:
            subsets += [s + (a,) for s in subsets]
        out = []
        for subset in subsets:
            piece, target, sign = block, list(slices), 1.0
            for a in subset:
                n, lo, hi = self.full_shape[a], slices[a].start, slices[a].stop
                ilo, ihi = max(lo, 1), max(min(hi, n // 2), max(lo, 1))
                take = [slice(None)] * 3
                take[a] = (slice(ihi - 1 - lo, ilo - 1 - lo if ilo > lo else None, -1)
                           if ihi > ilo else slice(0, 0))
                piece = piece[tuple(take)]
                target[a] = slice(n - ihi + 1, n - ilo + 1) if ihi > ilo else slice(0, 0)
                sign = -sign if parity[a] else sign
            out.append((tuple(target), numpy.ascontiguousarray(sign * piece if sign < 0 else piece)))
        return out

    def restrict(self, full):
        """The kept points of a full box's global array (the inverse of :meth:`unfold` for a
        symmetric field)."""
        sl = tuple(slice(0, n) for n in self.shape)
        return numpy.ascontiguousarray(numpy.asarray(full)[sl])
