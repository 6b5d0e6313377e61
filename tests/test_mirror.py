"""Mirrored axes (core/basis.py, core/mirror.py) against the full periodic box.

A random field on the kept points (zero on the mirror planes where odd), unfolded to the full
box, is a symmetric field of the full box with content up to its Nyquist modes: the mirror
grid's transforms, derivatives, reductions and spectral sums of it must be the full box's, to
round-off, for every parity, one plane or two, on any rank count.  Each comparison counts the
points it compared.  Marked ``mpi``: runs on 1 rank and on 2 ranks in ``make test``.
"""

import numpy as np
import pytest

from phagompi.core.basis import SCALAR, VECTOR, Basis, flip
from phagompi.core.grid import Grid
from phagompi.core.operators import Operators
from phagompi.core.resolution import spectral_tails

pytestmark = pytest.mark.mpi

SHAPE, DX = (12, 16, 10), (0.7, 0.9, 1.1)
PARITIES = [SCALAR, *VECTOR, (1, 1, 0)]


def symmetric(basis, parity, seed):
    """(kept points, the full box's array) of a random field of ``parity``."""
    rng = np.random.default_rng(seed)
    q = rng.standard_normal(basis.shape)
    for a in basis.mirrored:
        if parity[a]:
            sl = [slice(None)] * 3
            for end in (0, -1):
                sl[a] = end
                q[tuple(sl)] = 0.0
    return q, basis.unfold(q, parity)


def compare(grid, full_grid, local_mirror, local_full, parity):
    """Max relative difference of the two (gathered) fields on the kept points, and count."""
    a = grid.gather(local_mirror)
    b = full_grid.gather(local_full)
    if grid.rank != 0:
        return 0.0, 1
    np.testing.assert_array_equal(grid.basis.unfold(grid.basis.restrict(b), parity), b)
    return float(np.max(np.abs(grid.basis.unfold(a, parity) - b)) / np.max(np.abs(b))), b.size


def test_unfold_and_weights():
    basis = Basis(SHAPE, DX, "xy")
    assert basis.shape == (7, 9, 10) and basis.fold == 4
    q, full = symmetric(basis, (1, 0, 0), 1)
    assert full.shape == SHAPE
    np.testing.assert_array_equal(full[1:6], -full[:6:-1][:5])     # odd about x = 0
    np.testing.assert_array_equal(basis.restrict(full), q)
    for a in (0, 1):
        assert basis.real_weights(a).sum() == SHAPE[a]
    assert basis.spectral_weights(0).sum() == SHAPE[0]
    with pytest.raises(ValueError, match="even number of points"):
        Basis((11, 16, 10), DX, "x")
    with pytest.raises(ValueError, match="allowed values"):
        Basis(SHAPE, DX, "z")


@pytest.mark.parametrize("symmetry", ["x", "y", "xy"])
def test_transforms_and_derivatives_are_the_full_box_s(symmetry):
    full, grid = Grid(SHAPE, DX), Grid(SHAPE, DX, symmetry=symmetry)
    ops_full, ops = Operators(full), Operators(grid)
    compared = 0
    for i, parity in enumerate(PARITIES):
        q, f = symmetric(grid.basis, parity, 10 + i)
        u, F = grid.local_part(q), full.local_part(f)
        u_hat, F_hat = grid.forward(u, parity=parity), full.forward(F)
        err, n = compare(grid, full, grid.backward(u_hat, parity=parity), F, parity)
        assert err < 1e-13
        compared += n
        for a in range(3):        # d/dx_a: the parity flips along a
            d = grid.backward(grid.derivative_factors(parity)[a] * u_hat, parity=flip(parity, a))
            D = full.backward(full.derivative_factors()[a] * F_hat)
            err, n = compare(grid, full, d, D, flip(parity, a))
            assert err < 1e-12, (parity, a, err)
            compared += n
        lap = compare(grid, full, grid.backward(-grid.k2 * u_hat, parity=parity),
                      full.backward(-full.k2 * F_hat), parity)[0]
        assert lap < 1e-12
        # reductions over the full box's points (of even fields: the integral of an odd one
        # is zero, its extremes come in pairs), and Parseval's sum of any field
        even = all(parity[a] == 0 for a in grid.basis.mirrored)
        if even:
            assert grid.integral(u) == pytest.approx(full.integral(F), rel=1e-12)
            assert grid.max(u) == full.max(F) and grid.min(u) == full.min(F)
        assert grid.mean(u * u) == pytest.approx(full.mean(F * F), rel=1e-12)
        assert grid.norm_inf(u) == full.norm_inf(F)
        assert grid.spectral_sum_squares(u_hat) == pytest.approx(full.spectral_sum_squares(F_hat),
                                                                 rel=1e-12)
    if grid.rank == 0:
        assert compared == 5 * 4 * int(np.prod(SHAPE))
    # gradient and divergence as the operators give them (scalar in, vector, scalar out)
    q, f = symmetric(grid.basis, SCALAR, 99)
    u_hat, F_hat = grid.forward(grid.local_part(q)), full.forward(full.local_part(f))
    g, G = ops.gradient(u_hat), ops_full.gradient(F_hat)
    for a in range(3):
        assert compare(grid, full, g[a], G[a], VECTOR[a])[0] < 1e-12
    div = compare(grid, full, grid.backward(ops.divergence(g)),
                  full.backward(ops_full.divergence(G)), SCALAR)[0]
    assert div < 1e-12
    tails = spectral_tails(grid, [[u_hat]])[0]
    assert tails == pytest.approx(spectral_tails(full, [[F_hat]])[0], rel=1e-10)
    assert grid.spectral_integrals(u_hat)[0] == pytest.approx(full.spectral_integrals(F_hat)[0],
                                                              rel=1e-12)
    full.close()
    grid.close()


def test_a_wrong_parity_is_not_the_full_box_s():
    """The check above can fail: an even field transformed as odd loses its planes' values."""
    full, grid = Grid(SHAPE, DX), Grid(SHAPE, DX, symmetry="xy")
    q, f = symmetric(grid.basis, SCALAR, 5)
    back = grid.backward(grid.forward(grid.local_part(q), parity=(1, 0, 0)), parity=(1, 0, 0))
    err, _ = compare(grid, full, back, full.local_part(f), SCALAR)
    if grid.rank == 0:
        assert err > 0.1
    with pytest.raises(ValueError, match="3/2 padding"):
        Grid(SHAPE, DX, dealias="3/2", symmetry="x")
    full.close()
    grid.close()


@pytest.mark.parametrize("axis", [0, 1])
def test_the_half_length_transforms_are_scipy_s(axis):
    """The compiled DCT-I and DST-I (one FFT of n points each) against scipy's, to round-off,
    on a random complex array; a grid with numba uses them on every mirrored stage."""
    scipy_fft = pytest.importorskip("scipy.fft")
    from phagompi.core.kernels import jit
    from phagompi.core.kernels.r2r import HalfLength

    if not jit.enabled():
        pytest.skip(jit.why_disabled())
    shape = [11, 13, 6]
    shape[axis] = 17                                 # n = 16 intervals
    rng = np.random.default_rng(axis)
    x = rng.standard_normal(shape) + 1j * rng.standard_normal(shape)
    fast = HalfLength(tuple(shape), axis)
    y = np.empty_like(x)
    assert fast(x, y, odd=False)
    ref = scipy_fft.dct(x, type=1, axis=axis)
    assert np.max(np.abs(y - ref)) < 1e-13 * np.max(np.abs(ref))
    inner = [slice(None)] * 3
    inner[axis] = slice(1, -1)
    inner = tuple(inner)
    odd = np.zeros_like(x)
    odd[inner] = x[inner]
    assert fast(odd, odd, odd=True)                 # in place
    ref = scipy_fft.dst(x[inner], type=1, axis=axis)
    assert np.max(np.abs(odd[inner] - ref)) < 1e-13 * np.max(np.abs(ref))
    ends = [slice(None)] * 3
    ends[axis] = [0, -1]
    assert not np.any(odd[tuple(ends)])
    with pytest.raises(ValueError):
        HalfLength((12, 13, 6), 0)                  # n = 11: odd
    grid = Grid(SHAPE, DX, symmetry="xy")
    assert grid._fft.fast and all(f is not None for f in grid._fft.fast.values())
    grid.close()


@pytest.mark.parametrize("symmetry", ["x", "xy"])
def test_the_images_of_every_rank_s_block_fill_the_full_box(symmetry):
    """Basis.images over a decomposition into uneven blocks (one block holding only a plane)
    writes every point of the full box once, with the unfolded field's values."""
    basis = Basis(SHAPE, DX, symmetry)
    q, full = symmetric(basis, (1, 0, 0), 3)
    cuts = {0: [0, 1, 4, 6, 7], 1: [0, 5, 9] if symmetry == "xy" else [0, 9, 16], 2: [0, 10]}
    made, written = np.zeros(SHAPE), np.zeros(SHAPE, dtype=int)
    for i in range(len(cuts[0]) - 1):
        for j in range(len(cuts[1]) - 1):
            sl = (slice(cuts[0][i], cuts[0][i + 1]), slice(cuts[1][j], cuts[1][j + 1]),
                  slice(0, SHAPE[2]))
            parts = basis.images(sl, q[sl], (1, 0, 0))
            assert len(parts) == 2 ** len(basis.mirrored)
            for target, piece in parts:
                made[target] = piece
                written[target] += 1
    assert np.all(written == 1) and np.array_equal(made, full)
