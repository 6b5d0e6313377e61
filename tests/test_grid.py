"""The distributed spectral core: transforms, derivatives, reductions, decompositions.

Every test here is marked ``mpi`` and runs twice in ``make test``: on 1 rank and on 2 ranks.
"""

import numpy as np
import pytest
from mpi4py import MPI

from phagompi.core.grid import Grid
from phagompi.core.operators import Operators

pytestmark = pytest.mark.mpi

SHAPE = (12, 16, 10)          # non-cubic on purpose
DX = (0.5, 0.3, 0.7)


def analytic(grid):
    """A band-limited field with its exact gradient and Laplacian (all modes below Nyquist)."""
    x, y, z = grid.coordinates()
    Lx, Ly, Lz = grid.lengths
    a, b, c = 2 * np.pi * 2 / Lx, 2 * np.pi * 3 / Ly, 2 * np.pi / Lz
    d = 2 * np.pi / Lx
    u = np.sin(a * x) * np.cos(b * y) + np.cos(c * z) * np.sin(d * x) + 0.3
    ux = a * np.cos(a * x) * np.cos(b * y) + d * np.cos(c * z) * np.cos(d * x)
    uy = -b * np.sin(a * x) * np.sin(b * y) + 0 * z
    uz = -c * np.sin(c * z) * np.sin(d * x) + 0 * y
    lap = -(a * a + b * b) * np.sin(a * x) * np.cos(b * y) - (c * c + d * d) * np.cos(c * z) * np.sin(d * x)
    return u, (ux, uy, uz), lap


def rel_err(grid, got, exact):
    return grid.norm_inf(got - exact) / grid.norm_inf(exact)


@pytest.mark.parametrize("decomposition", ["pencil", "slab"])
def test_gradient_and_laplacian_exact(decomposition):
    g = Grid(SHAPE, DX, decomposition=decomposition)
    ops = Operators(g)
    u, grad_exact, lap_exact = analytic(g)
    u_hat = g.forward(u)
    for got, exact in zip(ops.gradient(u_hat), grad_exact):
        assert rel_err(g, got, np.broadcast_to(exact, got.shape)) < 1e-12
    assert rel_err(g, ops.laplacian(u_hat), lap_exact) < 1e-12


def test_divergence_of_gradient_is_laplacian():
    g = Grid(SHAPE, DX)
    ops = Operators(g)
    u, grad_exact, lap_exact = analytic(g)
    v = [np.ascontiguousarray(np.broadcast_to(e, g.physical.shape)) for e in grad_exact]
    div = g.backward(ops.divergence(v))
    assert rel_err(g, div, lap_exact) < 1e-12


def test_helmholtz_solve_inverts_operator():
    g = Grid(SHAPE, DX)
    ops = Operators(g)
    u, _, lap = analytic(g)
    a, b = 2.5, 0.7
    rhs = a * u - b * lap
    sol = g.backward(ops.helmholtz_solve(g.forward(rhs), a, b))
    assert rel_err(g, sol, u) < 1e-12


def test_diffusion_propagator_decays_modes_exactly():
    g = Grid(SHAPE, DX)
    ops = Operators(g)
    x, y, z = g.coordinates()
    k = 2 * np.pi * 2 / g.lengths[1]
    u = np.cos(k * y) + 0 * x * z
    D, t = 0.5, 0.37
    got = g.backward(ops.diffusion_propagator(D, t) * g.forward(u))
    assert rel_err(g, got, np.exp(-D * k * k * t) * u) < 1e-13


@pytest.mark.parametrize("decomposition", ["pencil", "slab"])
@pytest.mark.parametrize("dtype,tol", [("float64", 1e-14), ("float32", 1e-6)])
def test_round_trip(decomposition, dtype, tol):
    g = Grid(SHAPE, DX, decomposition=decomposition, dtype=dtype)
    rng = np.random.default_rng(1)
    full = rng.standard_normal(SHAPE)
    u = g.local_part(full)
    assert u.dtype == np.dtype(dtype)
    back = g.backward(g.forward(u))
    assert back.dtype == np.dtype(dtype)
    assert rel_err(g, back, u) < tol


def test_pencil_slab_and_numpy_fft_agree():
    """Derivatives of a random field: pencil, slab and numpy.fft on the gathered field agree."""
    rng = np.random.default_rng(7)
    full = rng.standard_normal(SHAPE)
    results = {}
    for dec in ("pencil", "slab"):
        g = Grid(SHAPE, DX, decomposition=dec)
        gx = Operators(g).gradient(g.forward(g.local_part(full)))[0]
        results[dec] = g.gather(gx)
    if MPI.COMM_WORLD.Get_rank() == 0:
        m = np.fft.fftfreq(SHAPE[0], 1.0 / SHAPE[0])
        m[np.abs(m) == SHAPE[0] // 2] = 0
        k = 2 * np.pi * m / (SHAPE[0] * DX[0])
        ref = np.fft.ifft(1j * k[:, None, None] * np.fft.fft(full, axis=0), axis=0).real
        scale = np.abs(ref).max()
        assert np.abs(results["pencil"] - ref).max() / scale < 1e-13
        assert np.abs(results["slab"] - ref).max() / scale < 1e-13


def test_reductions_match_serial_and_analytic():
    g = Grid(SHAPE, DX)
    rng = np.random.default_rng(3)
    full = rng.uniform(-2.0, 5.0, SHAPE)
    u = g.local_part(full)
    assert g.sum(u) == pytest.approx(full.sum(), rel=1e-14)
    assert g.min(u) == full.min() and g.max(u) == full.max()
    assert g.norm_inf(u) == np.abs(full).max()
    assert g.integral(u) == pytest.approx(full.sum() * np.prod(DX), rel=1e-14)
    assert g.norm2(u) == pytest.approx(np.sqrt((full ** 2).sum() * np.prod(DX)), rel=1e-13)
    # analytic: Int (1 + sin) over whole periods is the box volume
    x, y, z = g.coordinates()
    w = 1.0 + np.sin(2 * np.pi * x / g.lengths[0]) + 0 * y * z
    assert g.integral(w) == pytest.approx(g.volume, rel=1e-13)
    # Parseval: mean of u^2 equals the sum of |u_hat|^2 over all modes
    assert g.spectral_sum_squares(g.forward(u)) == pytest.approx(g.mean(u * u), rel=1e-12)
    assert g.all_finite(u)


def test_non_finite_is_seen_by_every_rank():
    g = Grid(SHAPE, DX)
    u = g.zeros()
    if g.rank == g.size - 1:
        u.flat[0] = np.nan
    assert not g.all_finite(u)


@pytest.mark.mpi(min_size=2)
def test_two_ranks_equal_one_rank():
    """The same field on COMM_WORLD (2 ranks) and on COMM_SELF (1 rank) agrees to round-off."""
    rng = np.random.default_rng(11)
    full = rng.standard_normal(SHAPE)
    world = Grid(SHAPE, DX)
    ops = Operators(world)
    u_hat = world.forward(world.local_part(full))
    lap_world = world.gather(ops.laplacian(u_hat))
    integral_world = world.integral(world.local_part(full) ** 2)
    serial = Grid(SHAPE, DX, comm=MPI.COMM_SELF)
    lap_serial = Operators(serial).laplacian(serial.forward(full))
    assert integral_world == pytest.approx(serial.integral(full ** 2), rel=1e-14)
    if world.rank == 0:
        assert np.abs(lap_world - lap_serial).max() / np.abs(lap_serial).max() < 1e-13


def _modes(grid, amps, layout=None):
    """Field sum of cos/sin modes, (mx, my, mz, amplitude) in integer mode numbers."""
    x, y, z = grid.coordinates(layout)
    L = grid.lengths
    u = 0 * x * y * z
    for mx, my, mz, amp in amps:
        u = u + amp * np.cos(2 * np.pi * (mx * x / L[0] + my * y / L[1] + mz * z / L[2]))
    return u


def test_three_halves_padding_removes_aliasing():
    """With 3/2 padding, the product of two fields with modes up to N/2-1 is exact."""
    n = 12
    g = Grid(n, 0.5, dealias="3/2")
    none = Grid(n, 0.5)
    u_modes = [(5, 0, 0, 1.0), (0, 4, 1, 0.5)]
    v_modes = [(4, 0, 0, 1.0), (0, 5, 2, 0.25)]
    # exact product = 1/2 sum of cos(sum) + cos(difference); keep the resolvable ones
    exact = []
    for a in u_modes:
        for b in v_modes:
            for s in (1, -1):
                m = (a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2])
                if all(abs(mi) < n // 2 for mi in m):
                    exact.append((*m, 0.5 * a[3] * b[3]))

    def product_hat(grid):
        uh, vh = grid.forward(_modes(grid, u_modes)), grid.forward(_modes(grid, v_modes))
        return grid.forward(grid.backward(uh) * grid.backward(vh))

    err_pad = g.norm_inf(product_hat(g) - g.forward_real(_modes(g, exact, g.real)))
    err_none = none.norm_inf(product_hat(none) - none.forward(_modes(none, exact)))
    assert err_pad < 1e-14
    assert err_none > 0.1          # without padding the (5+4) mode aliases onto -3


def test_two_thirds_rule_truncates():
    n = 12
    g = Grid(n, 0.5, dealias="2/3")
    u = _modes(g, [(3, 0, 0, 1.0), (4, 0, 0, 1.0), (0, 1, 2, 0.5)])
    back = g.backward(g.forward(u))
    kept = _modes(g, [(3, 0, 0, 1.0), (0, 1, 2, 0.5)])  # |m| < n/3 = 4 is kept
    assert g.norm_inf(back - kept) < 1e-14


@pytest.mark.parametrize("kwargs,field", [
    (dict(shape=3, dx=0.5), "grid.n"),
    (dict(shape=(8, 8), dx=0.5), "grid.n"),
    (dict(shape=8, dx=-1.0), "grid.dx"),
    (dict(shape=8, dx=0.5, dtype="float16"), "numerics.dtype"),
    (dict(shape=8, dx=0.5, dealias="1/2"), "numerics.dealias"),
    (dict(shape=8, dx=0.5, decomposition="cube"), "numerics.decomposition"),
    (dict(shape=8, dx=0.5, backend="jax"), "numerics.backend"),
])
def test_bad_arguments_name_the_field(kwargs, field):
    with pytest.raises((ValueError, RuntimeError), match=field.replace(".", r"\.")):
        Grid(**kwargs)


def _random_like(a, rng):
    out = rng.standard_normal(a.shape).astype(a.dtype)
    if np.iscomplexobj(a):
        out = out + 1j * rng.standard_normal(a.shape).astype(a.real.dtype)
    return out


def _offset_copy(a, offset):
    """A C-contiguous copy of ``a`` whose address is ``offset`` bytes past a 64-byte boundary."""
    raw = np.empty(a.nbytes + 128, np.uint8)
    shift = (offset - raw.ctypes.data) % 64
    out = raw[shift:shift + a.nbytes].view(a.dtype).reshape(a.shape)
    out[...] = a
    return out


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("shape", [(13, 7, 11), (20, 18, 14)])        # uneven blocks
@pytest.mark.parametrize("decomposition", ["pencil", "slab"])
@pytest.mark.parametrize("collapse", [True, False])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_packed_transfer_moves_the_bytes_of_alltoallw(shape, decomposition, collapse, dtype):
    """PackedTransfer against mpi4py-fft's Alltoallw Transfer, forward and backward, every
    element of every rank compared as bytes, into destinations filled with nan first (a block
    not written differs); once on the plan's arrays (sent from and received into directly where
    contiguous and aligned) and once on copies 16 bytes off the agreed offset (every block
    packed)."""
    from phagompi.core.fft import make_pfft
    from phagompi.core.transfer import PackedTransfer

    comm = MPI.COMM_WORLD
    pfft = make_pfft(comm, shape, dtype, decomposition, "FFTW_ESTIMATE", None, collapse=collapse)
    rng = np.random.default_rng(comm.Get_rank())
    compared = differ = 0
    paths = set()
    for k, t in enumerate(pfft.transfer):
        a_plan = pfft.forward._xfftn[k].output_array
        b_plan = pfft.forward._xfftn[k + 1].input_array
        packed = PackedTransfer(t, like=(a_plan, b_plan))
        for off in (None, (packed.offset + 16) % 64):
            a = a_plan if off is None else _offset_copy(a_plan, off)
            b = b_plan if off is None else _offset_copy(b_plan, off)
            a[...] = _random_like(a, rng)
            want_b, got_b = np.full_like(b, np.nan), b
            got_b[...] = np.nan
            t.forward(a, want_b)
            packed.forward(a, got_b)
            paths.add(packed.last)
            want_a, got_a = np.full_like(a, np.nan), np.full_like(a, np.nan)
            t.backward(want_b, want_a)
            packed.backward(want_b, got_a)
            paths.add(packed.last)
            for x, y in ((want_b, got_b), (want_a, got_a), (want_a, a)):
                compared += x.size
                differ += int(np.count_nonzero(x.view(np.uint8) != y.view(np.uint8)))
    compared, differ = comm.allreduce(compared), comm.allreduce(differ)
    pfft.destroy()
    assert len(pfft.transfer) >= 1 and compared > 0
    assert differ == 0, f"{differ} of {compared} elements differ"
    assert (False, False) in paths            # the packing path was taken at least once


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("decomposition", ["pencil", "slab"])
@pytest.mark.parametrize("dealias", ["none", "3/2"])
def test_the_grid_transforms_the_same_bits_with_either_transfer(decomposition, dealias,
                                                                 monkeypatch):
    """The Grid's forward and backward transforms with PHAGOMPI_TRANSFER=packed (default) and
    =alltoallw, unpadded and 3/2-padded: the same bytes on every rank."""
    out = {}
    for method in ("packed", "alltoallw"):
        monkeypatch.setenv("PHAGOMPI_TRANSFER", method)
        g = Grid((20, 18, 14), 0.8, decomposition=decomposition, dealias=dealias)
        engine = g._fft_pad if dealias == "3/2" else g._fft
        assert engine.transfer == method and len(engine.transfers) >= 1
        u = g.empty()
        u[...] = np.random.default_rng(3 + g.rank).standard_normal(u.shape)
        u_hat = g.forward(u.copy())
        out[method] = (u_hat.copy(), g.backward(u_hat.copy()).copy())
        if method == "packed":      # the packed calls ran (not the Alltoallw they fall back to)
            assert any(getattr(t, "last", None) is not None for t in engine.transfers)
        g.close()
    n = 0
    for x, y in zip(out["packed"], out["alltoallw"]):
        n += x.size
        assert np.array_equal(x.view(np.uint8), y.view(np.uint8))
    assert MPI.COMM_WORLD.allreduce(n) > 0


def test_a_bad_transfer_method_is_named(monkeypatch):
    monkeypatch.setenv("PHAGOMPI_TRANSFER", "alltoall")
    with pytest.raises(ValueError, match="PHAGOMPI_TRANSFER = 'alltoall'"):
        Grid((8, 8, 8), 0.8)


@pytest.mark.parametrize("vendor, method", [("MPICH", "packed"), ("Open MPI", "alltoallw"),
                                            ("Intel MPI", "packed")])
def test_auto_takes_the_faster_transfer_measured_with_the_mpi_library(vendor, method,
                                                                      monkeypatch):
    """The default (auto): Open MPI's Alltoallw was the faster at 128^3 on 2 ranks here, MPICH's
    the slower (docs/benchmarks.md, Transposes); set by hand, a method stays what it is."""
    from phagompi.core.fft import transfer_method

    monkeypatch.setattr(MPI, "get_vendor", lambda: (vendor, (1, 0, 0)))
    monkeypatch.delenv("PHAGOMPI_TRANSFER", raising=False)
    assert transfer_method() == method
    for fixed in ("packed", "alltoallw"):
        monkeypatch.setenv("PHAGOMPI_TRANSFER", fixed)
        assert transfer_method() == fixed


@pytest.mark.parametrize("shape,kept", [((64, 64, 64), True), ((32, 32, 32), True),
                                        ((56, 56, 72), False), ((48, 48, 48), False)])
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_a_backward_transform_that_keeps_its_input_gives_the_copys_bytes(shape, kept, dtype):
    """One rank: the backward transform of an input the caller keeps runs as two FFTW plans
    that leave it unchanged (no copy) where they make the 3D plan's bytes, checked at plan
    time; the copying path elsewhere.  Every byte of the result the same as the 3D plan's on a
    copy, the input unchanged; 56 x 56 x 72 and 48^3 are sizes where FFTW's 3D order differs
    (so the check can fail: the 3D plan is kept there)."""
    if MPI.COMM_WORLD.Get_size() > 1:
        pytest.skip("one rank: a single 3D plan")
    from mpi4py_fft import fftw

    g = Grid(shape, 0.8, comm=MPI.COMM_SELF, dtype=dtype)
    engine = g._fft
    # independently: the two plans by hand against the 3D plan, on another field
    fl, est = fftw.flag_dict, fftw.flag_dict["FFTW_ESTIMATE"]
    a = fftw.aligned(engine.spec_ref.shape, dtype=engine.spec_ref.dtype)
    mid = fftw.aligned(a.shape, dtype=a.dtype)
    r = fftw.aligned(engine.real_ref.shape, dtype=engine.real_ref.dtype)
    one = fftw.ifftn(a, axes=(0,), output_array=mid, flags=(est, fl["FFTW_PRESERVE_INPUT"]))
    two = fftw.irfftn(mid, s=shape[1:], axes=(1, 2), output_array=r,
                      flags=(est, fl["FFTW_DESTROY_INPUT"]))
    a[...] = np.random.default_rng(9).standard_normal(a.shape) * (1 + 1j)
    want3 = g.backward(a.copy(), overwrite_input=True).copy()
    one(a, mid, implicit=True, normalise_idft=False)
    two(mid, r, implicit=True, normalise_idft=False)
    same_order = np.array_equal(r.view(np.uint8), want3.view(np.uint8))
    assert (engine._keep is not None) == same_order
    if dtype == "float64":              # on the development machine (FFTW 3.3.10, AVX2)
        assert same_order == kept
    u = g.forward(np.random.default_rng(3).standard_normal(shape).astype(dtype))
    before = u.copy()
    got = g.backward(u)
    want = g.backward(u.copy(), overwrite_input=True)        # the 3D plan on a copy
    assert np.array_equal(u.view(np.uint8), before.view(np.uint8))
    assert got.size == np.prod(shape)
    assert int(np.count_nonzero(got.view(np.uint8) != want.view(np.uint8))) == 0
    g.close()
