"""The compiled element-wise loops give numexpr's results bit for bit, and step aside where
they do not apply."""

import numpy as np
import numexpr
import pytest

from phagompi.core.backend import get_backend
from phagompi.core.kernels import expressions, jit
from phagompi.physics import terms
from phagompi.core.timesteppers import ETDRK2, AdaptiveETDRK2, PaperScheme

pytestmark = pytest.mark.skipif(not jit.enabled(), reason="numba not installed or PHAGOMPI_JIT=0")

RHO_TERMS = ("double_well", "actin_ratcheting", "adhesion", "excluded_volume")
_TEMPS, _ACTIN = terms.actin_expressions(["actin_source", "actin_sink"], 1)
SPECTRAL = (PaperScheme.UPDATE, ETDRK2.STAGE, ETDRK2.CORRECT, AdaptiveETDRK2.ERROR,
            # the volume constraint's coupled updates (core/timesteppers.py)
            PaperScheme.UPDATE_COUPLED, ETDRK2.STAGE_COUPLED, ETDRK2.CORRECT_COUPLED,
            AdaptiveETDRK2.ERROR_COUPLED, AdaptiveETDRK2.ADD_ERROR)
PHYSICAL = tuple(terms.TERMS[n].parts[0] for n in RHO_TERMS) + (
    terms.rho_expression(RHO_TERMS), _TEMPS[0][1], _ACTIN[0], terms.DOUBLE_WELL_WEIGHT,
    "where(a > 0.5, sqrt(a) * b ** 3, exp(-b) / (1 + a ** 2))")
SCALARS = {"alpha", "dt", "delta", "g0", "gs", "g1"}


def _inputs(expr, rng):
    v = {}
    for n in expressions.variables(expr):
        if n in SCALARS:
            v[n] = 0.37
        elif expr in SPECTRAL and n in ("u", "nu", "ai", "n1i", "n0i", "w", "w0", "w1", "d"):
            v[n] = rng.normal(size=(12, 12, 7)) + 1j * rng.normal(size=(12, 12, 7))
        else:
            v[n] = rng.random((12, 12, 7))
    return v


@pytest.mark.parametrize("expr", SPECTRAL + PHYSICAL)
def test_loops_match_numexpr_bit_for_bit(expr, tmp_path, monkeypatch):
    monkeypatch.setenv("PHAGOMPI_CACHE", str(tmp_path))
    v = _inputs(expr, np.random.default_rng(3))
    got = jit.evaluate(expr, v)
    assert got is not None
    assert np.array_equal(got, numexpr.evaluate(expr, local_dict=v))
    out = np.empty_like(got)                       # into a given array, also in place
    assert jit.evaluate(expr, v, out=out) is out and np.array_equal(out, got)


def test_other_cases_fall_back(tmp_path, monkeypatch):
    monkeypatch.setenv("PHAGOMPI_CACHE", str(tmp_path))
    a = np.random.default_rng(0).random((8, 8, 8))
    assert jit.evaluate("a * b", {"a": a.astype(np.float32), "b": a}) is None       # mixed
    assert jit.evaluate("a * b", {"a": a[:, :, ::2], "b": a[:, :, ::2]}) is None   # strided
    assert jit.evaluate("a * b", {"a": a, "b": a[:4]}) is None                     # shapes differ
    assert jit.why_not(("a", "b"), {"a": a.astype(np.float32), "b": a}) == \
        "single and double precision mixed"
    assert jit.why_not(("a", "b"), {"a": a[:, :, ::2], "b": a}) == "a is not C-contiguous"
    assert jit.why_not(("a", "b"), {"a": a, "b": a[:4]}) == "the arrays' shapes differ"
    assert jit.why_not(("a", "b"), {"a": a, "b": a}) is None


def test_the_engine_is_chosen_once_and_each_fall_back_is_logged(monkeypatch, caplog):
    a = np.random.default_rng(0).random((8, 8, 8))
    be = get_backend("numpy")
    assert be.engine == "numba" and be.describe().startswith("numba (compiled loops, cache ")
    monkeypatch.setenv("PHAGOMPI_JIT", "0")
    assert be.engine == "numba"                       # chosen when the backend was made
    off = get_backend("numpy")
    assert off.engine == "numexpr" and "PHAGOMPI_JIT=0" in off.describe()
    monkeypatch.delenv("PHAGOMPI_JIT")
    strided = {"a": a[:, :, ::2], "b": a[:, :, ::2]}
    with caplog.at_level("WARNING", logger="phagompi.kernels"):
        for _ in range(3):
            got = be.evaluate("a * b + 1.25", strided)
    assert np.array_equal(got, numexpr.evaluate("a * b + 1.25", local_dict=strided))
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 1 and "a is not C-contiguous" in lines[0] and "numexpr" in lines[0]


def test_kernels_are_cached_on_disk(tmp_path, monkeypatch):
    monkeypatch.setenv("PHAGOMPI_CACHE", str(tmp_path))
    a = np.ones((4, 4, 4))
    jit.evaluate("a * b + 2.5", {"a": a, "b": a})
    files = list((tmp_path / "kernels").glob("k_*.py"))
    assert len(files) == 1 and "a * b + 2.5" in files[0].read_text()


@pytest.mark.parametrize("scene,overrides", [
    ("demo", []),
    ("two-beads-90", ["grid.n=48", "grid.dx=0.8", "particles.0.radius=3", "particles.1.radius=3", "cell.radius=9"]),
])
def test_fused_right_hand_side_is_bit_for_bit_the_unfused_one(scene, overrides, monkeypatch):
    """Three paper steps and one right-hand side, all terms in one compiled loop against
    numexpr's separate passes: identical arrays (one bead, and two beads with two sources)."""
    from phagompi.setup.build import build
    from phagompi.setup.scene import load_scene
    from phagompi.core.timesteppers import make_integrator

    def trajectory():
        pr = build(load_scene(scene, overrides))
        integ = make_integrator("paper", pr.grid, pr.model.linear_coefficients(), 0.01)
        st = pr.state
        for _ in range(3):
            st = integ.step(st, 0.0, pr.model.nonlinear).state
        return [a.copy() for a in pr.model.nonlinear(st, 0.0).arrays]

    fused = trajectory()
    monkeypatch.setenv("PHAGOMPI_JIT", "0")
    plain = trajectory()
    monkeypatch.delenv("PHAGOMPI_JIT")
    assert all(np.array_equal(a, b) for a, b in zip(fused, plain))
    assert np.max(np.abs(fused[1])) > 0          # the actin source is there


@pytest.mark.parametrize("expr", SPECTRAL + PHYSICAL)
def test_single_precision_loops_stay_single_and_match_numexpr(expr, tmp_path, monkeypatch):
    monkeypatch.setenv("PHAGOMPI_CACHE", str(tmp_path))
    v = {k: (x.astype(np.complex64 if np.iscomplexobj(x) else np.float32) if isinstance(x, np.ndarray)
             else x) for k, x in _inputs(expr, np.random.default_rng(4)).items()}
    got = jit.evaluate(expr, v)
    ref = numexpr.evaluate(expr, local_dict=v)
    assert got.dtype in (np.float32, np.complex64)
    exact = numexpr.evaluate(expr, local_dict={k: (x.astype(np.complex128 if np.iscomplexobj(x)
                                                             else np.float64)
                                                   if isinstance(x, np.ndarray) else x)
                                               for k, x in v.items()})
    scale = np.max(np.abs(exact))
    assert np.max(np.abs(got - exact)) < 1e-5 * scale       # single-precision round-off
    assert np.max(np.abs(got - ref)) < 1e-5 * scale


def _bytes_differ(a, b):
    return int(np.count_nonzero(a.view(np.uint8) != b.view(np.uint8)))


def test_values_and_gradient_is_the_copy_and_numpys_products_byte_for_byte(tmp_path, monkeypatch):
    """One loop writes u and i k_j u (Operators.values_and_gradient); numpy's copy and complex
    multiplies give every byte the same, with signed zeros, infinities, nan and the zeroed
    Nyquist factors among the inputs (where a different formula or an FMA would show); float32
    and mismatched shapes are refused and leave the outputs untouched."""
    monkeypatch.setenv("PHAGOMPI_CACHE", str(tmp_path))
    rng = np.random.default_rng(5)
    shape = (12, 10, 7)
    u = rng.normal(size=shape) + 1j * rng.normal(size=shape)
    u.flat[:6] = [-0.0, complex(-0.0, 0.0), np.inf, complex(1, -np.inf), np.nan, complex(-0.0, 3)]
    k = [rng.normal(size=n) for n in shape]
    for kk in k:
        kk[-1] = 0.0                                     # a zeroed Nyquist factor on each axis
    k[0][1] = -0.0
    ik = tuple(1j * kk.reshape([-1 if a == ax else 1 for a in range(3)]) for ax, kk in enumerate(k))
    outs = [np.full(shape, np.nan + 0j) for _ in range(4)]
    assert jit.values_and_gradient(u, ik, outs)
    with np.errstate(invalid="ignore"):            # inf * 0: the nan both must give
        want = [u.copy()] + [np.multiply(f, u) for f in ik]
    compared = sum(w.size for w in want)
    assert compared == 4 * u.size and sum(_bytes_differ(o, w) for o, w in zip(outs, want)) == 0
    small = [np.zeros(shape, np.complex64) for _ in range(4)]
    assert not jit.values_and_gradient(u.astype(np.complex64), tuple(f.astype(np.complex64) for f in ik), small)
    assert all(not s.any() for s in small)
    assert not jit.values_and_gradient(u, ik, [np.zeros((12, 10, 6), complex)] * 4)


def test_the_model_fields_in_one_pass_are_the_plain_ones_byte_for_byte(monkeypatch):
    """The model's physical rho and grad rho through values_and_gradient (numba engine) and
    through a backward transform of a copy and Operators.gradient (numexpr engine): every byte
    the same, on the demo's initial state."""
    from phagompi.setup.build import build
    from phagompi.setup.scene import load_scene

    done, real = [], jit.values_and_gradient
    monkeypatch.setattr(jit, "values_and_gradient", lambda *a: done.append(real(*a)) or done[-1])

    def fields():
        pr = build(load_scene("demo", []))
        state = [s.copy() for s in pr.state]
        rho, grad, _ = pr.model.fields(state)
        assert all(np.array_equal(s, t) for s, t in zip(state, pr.state))    # input kept
        return pr.grid.backend.engine, [rho.copy()] + [g.copy() for g in grad]

    engine, fused = fields()
    assert done == [True]                               # the one-pass loop made these
    monkeypatch.setenv("PHAGOMPI_JIT", "0")
    plain_engine, plain = fields()
    assert (engine, plain_engine) == ("numba", "numexpr") and done == [True]
    assert sum(_bytes_differ(a, b) for a, b in zip(fused, plain)) == 0
    assert np.abs(fused[1]).max() > 0.1                 # a gradient that is not zero


@pytest.mark.parametrize("expr,each,shared", [
    (ETDRK2.STAGE, ("u", "nu"), ("e", "phi1", "dt")),
    (ETDRK2.CORRECT, ("ai", "n1i", "n0i"), ("phi2", "dt")),
])
def test_updates_of_several_components_in_one_pass_are_each_ones_bits(expr, each, shared,
                                                                     tmp_path, monkeypatch):
    """Backend.evaluate_each (one compiled loop over three components that share their factors,
    the integrators' p updates) against evaluate per component: every byte the same, also
    written over one of its inputs; and it was one loop (the backend made one)."""
    monkeypatch.setenv("PHAGOMPI_CACHE", str(tmp_path))
    rng = np.random.default_rng(11)
    be = get_backend("numpy")
    assert be.engine == "numba"
    cplx = lambda: rng.normal(size=(12, 12, 7)) + 1j * rng.normal(size=(12, 12, 7))  # noqa: E731
    sh = {n: (0.37 if n == "dt" else rng.random((12, 12, 7))) for n in shared}
    per = [{n: cplx() for n in each} for _ in range(3)]
    want = [be.evaluate(expr, {**sh, **e}, out=np.empty((12, 12, 7), complex)) for e in per]
    got = be.evaluate_each(expr, sh, per, [np.empty((12, 12, 7), complex) for _ in per])
    assert sum(int(np.count_nonzero(a.view(np.uint8) != b.view(np.uint8)))
               for a, b in zip(got, want)) == 0
    assert len(be._loops) == 1
    inplace = be.evaluate_each(expr, sh, per, [e[each[0]] for e in per])   # over an input
    assert all(np.array_equal(a.view(np.uint8), b.view(np.uint8)) for a, b in zip(inplace, want))


@pytest.mark.parametrize("engine", ["numba", "numexpr"])
def test_the_adaptive_corrector_from_its_difference_is_the_corrector(engine, tmp_path, monkeypatch):
    """AdaptiveETDRK2 forms an uncoupled component's new value as ai + d from the difference d
    (ERROR) it has just made: every byte the same as CORRECT, with signed zeros, inf and nan
    among the inputs."""
    monkeypatch.setenv("PHAGOMPI_CACHE", str(tmp_path))
    monkeypatch.setenv("PHAGOMPI_JIT", "1" if engine == "numba" else "0")
    be = get_backend("numpy")
    assert be.engine == engine
    rng = np.random.default_rng(2)
    shape = (12, 12, 7)
    v = {n: rng.normal(size=shape) + 1j * rng.normal(size=shape) for n in ("ai", "n1i", "n0i")}
    v["ai"].flat[:4] = [-0.0, np.inf, np.nan, complex(-0.0, -0.0)]
    v["n1i"].flat[4:6] = [-np.inf, complex(0.0, -0.0)]
    v["phi2"], v["dt"] = rng.random(shape), 0.37
    with np.errstate(invalid="ignore"):
        want = be.evaluate(AdaptiveETDRK2.CORRECT, v, out=np.empty(shape, complex))
        d = be.evaluate(AdaptiveETDRK2.ERROR, v, out=np.empty(shape, complex))
        got = be.evaluate(AdaptiveETDRK2.ADD_ERROR, {"ai": v["ai"], "d": d}, out=np.empty(shape, complex))
    assert int(np.count_nonzero(got.view(np.uint8) != want.view(np.uint8))) == 0
