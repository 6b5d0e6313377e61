"""The cost of a step (issue 24).

* The adaptive scheme makes its exponential factors on the distinct values of k^2 and spreads
  them with a gather: the same bits as the factors made on the whole grid (a dt one ulp away
  gives other bits, so the comparison can tell), made from a table much smaller than the grid,
  and a revisited dt is served from the cache without new work.
* ``bench step --scheme adaptive`` steps as a run does: the controller's dt, a new one nearly
  every step, and the right-hand sides counted.
"""

import math

import numpy as np
import pytest

from phagompi.core.grid import Grid
from phagompi.core.timesteppers import AdaptiveETDRK2, make_integrator

pytestmark = pytest.mark.mpi

LINEAR = [(1.0, 0.0), (0.1, 1.0 / 30.0), (0.1, 1.0 / 30.0), (0.1, 1.0 / 30.0)]


@pytest.mark.parametrize("shape, dx", [((16, 16, 16), 1.6), ((12, 10, 14), 0.8), ((9, 8, 7), 1.3)])
def test_tabulated_factors_are_the_direct_ones_bit_for_bit(shape, dx):
    grid = Grid(shape, dx)
    tab = make_integrator("adaptive", grid, LINEAR, 0.01)
    direct = make_integrator("etdrk2", grid, LINEAR, 0.01)
    assert tab.tabulate and not direct.tabulate
    for dt in (0.01, 1e-6, 0.0371, 0.7, 1.0):
        tab.set_dt(dt)
        direct.set_dt(dt)
        for coef in set(LINEAR):
            for a, b in zip(tab._factors[coef], direct._factors[coef]):
                assert a.shape == b.shape and a.dtype == b.dtype
                assert np.array_equal(a, b)
    # the comparison can fail: one ulp more of dt changes the factors
    direct.set_dt(math.nextafter(1.0, 2.0))
    tab.set_dt(1.0)
    assert not np.array_equal(tab._factors[LINEAR[1]][0], direct._factors[LINEAR[1]][0])


def test_the_factors_come_from_a_table_smaller_than_the_grid_and_the_cache_is_hit(monkeypatch):
    grid = Grid((16, 16, 16), 1.0)
    sizes = []
    orig = AdaptiveETDRK2._make

    def make(self, z):
        sizes.append(z.size)
        return orig(self, z)

    monkeypatch.setattr(AdaptiveETDRK2, "_make", make)
    integ = make_integrator("adaptive", grid, LINEAR, 0.01)
    values, index = integ.k2_table()
    assert sizes == [values.size] * 2                   # one table per distinct coefficient
    assert values.size < grid.k2.size / 4
    assert index.dtype == np.intp and index.shape == grid.k2.shape
    first = integ._factors
    integ.set_dt(0.02)
    integ.set_dt(0.01)                                  # revisited: from the cache
    assert len(sizes) == 4 and integ._factors is first


def test_the_adaptive_error_control_holds_with_tabulated_factors():
    """The demo at 16^3: every accepted step's error is within tol, a too large dt is
    rejected, and the same steps with factors made on the whole grid give the same bits."""
    from phagompi.setup.build import build
    from phagompi.setup.scene import load_scene

    scene = load_scene("demo", ["grid.n=16", "grid.dx=2.0", "cell.radius=8",
                                "particles.0.radius=3", "numerics.reference=none",
                                "model.static_relax_time=0.1"])
    runs = []
    for tabulate in (True, False):
        problem = build(scene)
        model = problem.model
        integ = make_integrator("adaptive", problem.grid, model.linear_coefficients(), 0.01,
                                tol=1e-4, norm=model.error_norm)
        integ.tabulate = tabulate
        integ._cache.clear()
        integ.set_dt(0.01)
        state, t, errs, verdicts = problem.state, 0.0, [], []
        for _ in range(6):
            dt = integ.dt_next
            new, err, ok = integ.step(state, t, model.nonlinear)
            errs.append(err)
            verdicts.append(ok)
            if ok:
                state, t = new, t + dt
        big = integ.step(state, t, model.nonlinear, dt=5.0)
        runs.append((errs, verdicts, state, big))
    (errs, verdicts, state, big), (errs2, _, state2, _) = runs
    assert all(e <= 1e-4 for e, ok in zip(errs, verdicts) if ok) and any(verdicts)
    assert not big.accepted and big.error > 1e-4
    assert errs == errs2 and all(np.array_equal(a, b) for a, b in zip(state, state2))


def test_bench_times_the_adaptive_step_as_a_run_does():
    from phagompi.runs.bench import time_steps

    row, = time_steps([16], steps=4, scheme="adaptive", repeat_floor=1)
    assert row["scheme"] == "adaptive"
    assert row["rhs_ms"] > 0 and row["floor_rhs_ms"] == pytest.approx(row["floor_ms"] / 2)
    # the controller grew dt from 1e-3 (by up to 1.5x a step): the steps were not at a fixed dt
    assert 1.2e-3 < row["dt_last"] <= 1e-3 * 1.5 ** 5
    fixed, = time_steps([16], steps=2, scheme="etdrk2", repeat_floor=1)
    assert fixed["dt_last"] == 1e-3
    # every scheme, and the quarter box: the same transforms a step, on 1/4 of the points
    for scheme in ("sbdf2", "hybrid"):
        other, = time_steps([16], steps=2, scheme=scheme, repeat_floor=1)
        assert other["scheme"] == scheme and other["rhs_ms"] > 0
    quarter, = time_steps([16], steps=2, scheme="etdrk2", repeat_floor=1, symmetry="xy")
    assert quarter["symmetry"] == "xy" and quarter["dt_last"] == 1e-3
    assert (quarter["backward"], quarter["forward"]) == (fixed["backward"], fixed["forward"])


def test_bench_times_the_floor_between_parts_of_the_steps(monkeypatch):
    """time_steps runs its steps in CHUNKS parts and times the floor after each (one warm-up
    first, not counted): the floor's median and the step's come from the same stretches of
    time.  Every step is run once, and the peak RSS is read before the floor's arrays exist."""
    from phagompi.runs import bench

    log, real_each, real_once = [], bench.time_each_step, bench.FloorTimer.once

    def each(problem, integ, steps, step0=0, **kw):
        log.append(("steps", step0, steps))
        return real_each(problem, integ, steps, step0=step0, **kw)

    def once(self):
        log.append("floor")
        return real_once(self)

    monkeypatch.setattr(bench, "time_each_step", each)
    monkeypatch.setattr(bench.FloorTimer, "once", once)
    row, = bench.time_steps([16], steps=6, scheme="etdrk2", repeat_floor=4)
    parts = [e for e in log if e != "floor"]
    assert [p[2] for p in parts] == [1, 2, 1, 2] and sum(p[2] for p in parts) == 6
    assert [p[1] for p in parts] == [0, 1, 3, 4]                    # consecutive steps
    assert log == [parts[0], "floor", "floor", parts[1], "floor", parts[2], "floor",
                   parts[3], "floor"]
    assert row["rhs_ms"] > 0 and row["floor_ms"] > 0 and row["dt_last"] == 1e-3


def test_w_is_an_output_of_the_fused_loop_with_the_same_bits(monkeypatch):
    """With the implicit constraint, w = rho (1 - rho) comes out of the fused loop (no pass of
    its own) and its transform w_hat is numexpr's separate pass bit for bit."""
    from phagompi.core import backend
    from phagompi.physics import terms
    from phagompi.setup.build import build
    from phagompi.setup.scene import load_scene

    def rhs():
        pr = build(load_scene("demo", ["grid.n=24", "grid.dx=1.6", "cell.radius=8",
                                       "particles.0.radius=3", "numerics.reference=none",
                                       "model.static_relax_time=0.1"]))
        texts = []
        orig = backend.Backend.evaluate

        def evaluate(self, text, v, out=None):
            texts.append(text)
            return orig(self, text, v, out=out)

        monkeypatch.setattr(backend.Backend, "evaluate", evaluate)
        n = pr.model.nonlinear(pr.state, 0.0)
        monkeypatch.setattr(backend.Backend, "evaluate", orig)
        return pr.model, n, texts

    model, fused, texts = rhs()
    assert model._loop is not None and model._loop.results[-1] == terms.DOUBLE_WELL_WEIGHT
    assert terms.DOUBLE_WELL_WEIGHT not in texts
    monkeypatch.setenv("PHAGOMPI_JIT", "0")
    _, plain, texts = rhs()
    assert terms.DOUBLE_WELL_WEIGHT in texts
    assert np.array_equal(fused.coupling.w, plain.coupling.w)
    assert all(getattr(fused.coupling, k) == getattr(plain.coupling, k)
        for k in ("index", "gain", "excess", "source", "weight"))
    assert all(np.array_equal(a, b) for a, b in zip(fused.arrays, plain.arrays))


@pytest.mark.parametrize("bad, field", [(math.nan, 0), (math.inf, 2), (-math.inf, 3), (None, None)])
def test_the_finite_check_by_sums_finds_one_bad_mode(bad, field):
    from phagompi.simulation.callbacks import nonfinite_fields

    grid = Grid((8, 8, 8), 1.0)
    rng = np.random.default_rng(grid.rank)
    state = [grid.forward(rng.standard_normal(grid.physical.shape)) for _ in range(4)]
    if bad is not None and grid.rank == grid.size - 1:
        state[field][1, 2, 1] = complex(0.0, bad) if field == 2 else bad
    got = nonfinite_fields(grid, state)
    assert got == (0 if bad is None else 1 << field)
    if bad is not None and field == 3:        # +inf and -inf in one field: the sum is nan
        state[3][0, 1, 1] = math.inf
        assert nonfinite_fields(grid, state) == 1 << 3


def _shared_cache(tmp_path, monkeypatch):
    from mpi4py import MPI

    d = MPI.COMM_WORLD.bcast(str(tmp_path), root=0)
    monkeypatch.setenv("PHAGOMPI_CACHE", d)
    return d


def _small_demo(*sets):
    from phagompi.setup.scene import load_scene

    return load_scene("demo", ["grid.n=16", "grid.dx=2.0", "cell.radius=8", "particles.0.radius=3",
                               "numerics.reference=none", "model.static_relax_time=0.3", *sets])


def test_the_relaxed_static_fields_are_cached_with_their_bits(tmp_path, monkeypatch):
    from phagompi.physics import static_fields
    from phagompi.setup import build as build_module

    _shared_cache(tmp_path, monkeypatch)
    first = build_module.build(_small_demo())
    relaxed = []
    orig = static_fields.smooth_field
    monkeypatch.setattr(static_fields, "smooth_field",
                        lambda *a, **k: relaxed.append(1) or orig(*a, **k))
    second = build_module.build(_small_demo())
    assert relaxed == []                                     # served from the cache
    for a, b in zip(first.model.bodies, second.model.bodies):
        assert np.array_equal(a.Phi, b.Phi) and a.Phi is not b.Phi
        # in an array laid out as the grid's own: numpy.load's is not aligned for FFTW and the
        # compiled loops (a run with the cached fields stepped 8 % slower before this)
        ref = second.grid.empty()
        assert b.Phi.flags.c_contiguous and b.Phi.shape == ref.shape
        assert (b.Phi.ctypes.data - ref.ctypes.data) % 64 == 0      # FFTW's new-array rule
    other = build_module.build(_small_demo("model.static_relax_time=0.2"))   # another key
    assert relaxed == [1]
    assert not np.array_equal(other.model.bodies[0].Phi, first.model.bodies[0].Phi)


@pytest.mark.parametrize("damage", ["bytes", "parameters"])
def test_a_damaged_static_field_is_refused_on_every_rank_and_made_again(tmp_path, monkeypatch,
                                                                         caplog, damage):
    import json

    from mpi4py import MPI

    from phagompi.physics import static_fields
    from phagompi.setup import build as build_module

    d = _shared_cache(tmp_path, monkeypatch)
    first = build_module.build(_small_demo())
    comm = MPI.COMM_WORLD
    if comm.Get_rank() == comm.Get_size() - 1:          # one rank's part only
        from pathlib import Path
        if damage == "bytes":
            npy = sorted(Path(d, "static").glob(f"*.{comm.Get_size()}.{comm.Get_rank()}.npy"))[0]
            raw = bytearray(npy.read_bytes())
            raw[-3] ^= 0x40
            npy.write_bytes(bytes(raw))
        else:
            meta = sorted(Path(d, "static").glob(f"*.{comm.Get_size()}.{comm.Get_rank()}.json"))[0]
            head = json.loads(meta.read_text())
            head["parameters"]["D"] = 123.0
            meta.write_text(json.dumps(head))
    comm.Barrier()
    relaxed = []
    orig = static_fields.smooth_field
    monkeypatch.setattr(static_fields, "smooth_field",
                        lambda *a, **k: relaxed.append(1) or orig(*a, **k))
    with caplog.at_level("WARNING", logger="phagompi.static_cache"):
        again = build_module.build(_small_demo())
    assert relaxed == [1]                                   # every rank computed it again
    if comm.Get_rank() == comm.Get_size() - 1:
        assert ("damaged" if damage == "bytes" else "foreign") in caplog.text
    assert np.array_equal(again.model.bodies[0].Phi, first.model.bodies[0].Phi)
    relaxed.clear()
    build_module.build(_small_demo())                       # the entry was replaced
    assert relaxed == []


def test_fftw_wisdom_is_kept_and_the_same_wisdom_gives_the_same_plan(tmp_path, monkeypatch):
    from mpi4py import MPI
    from mpi4py_fft.fftw import forget_wisdom

    from phagompi.core import fft

    _shared_cache(tmp_path, monkeypatch)
    assert Grid((8, 8, 8), 1.0).planner == "FFTW_ESTIMATE"          # the default
    assert fft.wisdom_files(MPI.COMM_WORLD)["D"].exists() is False  # estimate keeps none
    monkeypatch.setenv("PHAGOMPI_PLANNER", "FFTW_MEASURE")
    forget_wisdom()
    first = Grid((16, 12, 10), 1.0)
    assert first.planner == "FFTW_MEASURE"
    files = fft.wisdom_files(MPI.COMM_WORLD)
    assert files["D"].exists() and files["D"].stat().st_size > 0
    rng = np.random.default_rng(first.rank)
    u = rng.standard_normal(first.physical.shape)
    results = []
    for _ in range(2):
        forget_wisdom()                       # a new process: only the saved wisdom
        g = Grid((16, 12, 10), 1.0)
        assert fft.load_wisdom(files)
        u_hat = g.forward(u.copy())
        results.append((u_hat, g.backward(u_hat.copy())))
    (a, b), (c, d) = results
    assert np.array_equal(a, c) and np.array_equal(b, d)
    assert np.allclose(b, u, atol=1e-12)
    monkeypatch.setenv("PHAGOMPI_PLANNER", "FFTW_FAST")
    with pytest.raises(ValueError, match="PHAGOMPI_PLANNER = 'FFTW_FAST': allowed values"):
        Grid((8, 8, 8), 1.0)


@pytest.mark.parametrize("dtype", ["float64", "float32"])
@pytest.mark.parametrize("shape", [(12, 10, 8), (8, 6, 7)], ids=["even", "odd"])
def test_the_sum_of_squares_is_the_formula(dtype, shape):
    """The adaptive step's five sums of squares a step: with compiled loops (float64) one pass
    of jit.weighted_sum_squares, within 1e-14 of the correctly rounded sum (math.fsum) of the
    weighted squares, no held arrays; otherwise numpy in held arrays, bit for bit the formula."""
    grid = Grid(shape, 1.0, dtype=dtype)
    rng = np.random.default_rng(grid.rank)
    compiled = grid.backend.engine == "numba" and dtype == "float64"
    for _ in range(2):                         # the held arrays reused
        u_hat = grid.forward(rng.standard_normal(grid.physical.shape).astype(grid.real_dtype))
        squares = grid.mode_weights * (u_hat.real ** 2 + u_hat.imag ** 2)
        if compiled:
            exact = grid.comm.allreduce(math.fsum(squares.astype(np.float64).ravel()))
            assert grid.spectral_sum_squares(u_hat) == pytest.approx(exact, rel=1e-14, abs=0)
        else:
            local = float(np.sum(squares, dtype=np.float64))
            assert grid.spectral_sum_squares(u_hat) == grid.comm.allreduce(local)
    if compiled:
        assert getattr(grid, "_squares", None) is None
    else:
        assert grid._squares[0].dtype == grid.real_dtype


def test_a_static_field_cache_that_cannot_be_written_costs_only_a_log_line(tmp_path, monkeypatch,
                                                                           caplog):
    from phagompi.setup import build as build_module
    from phagompi.setup import static_cache

    _shared_cache(tmp_path, monkeypatch)

    def full(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(static_cache, "_store", full)
    with caplog.at_level("WARNING", logger="phagompi.static_cache"):
        problem = build_module.build(_small_demo())
    assert "not written" in caplog.text and "No space left" in caplog.text
    # the global maximum: on 4 ranks a rank's block may hold no point inside the bead
    assert problem.grid.max(problem.model.bodies[0].Phi) > 0.5
