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
            AdaptiveETDRK2.ERROR_COUPLED)
PHYSICAL = tuple(terms.TERMS[n].parts[0] for n in RHO_TERMS) + (
    terms.rho_expression(RHO_TERMS), _TEMPS[0][1], _ACTIN[0], terms.DOUBLE_WELL_WEIGHT,
    "where(a > 0.5, sqrt(a) * b ** 3, exp(-b) / (1 + a ** 2))")
SCALARS = {"alpha", "dt", "delta", "g0", "gs", "g1"}


def _inputs(expr, rng):
    v = {}
    for n in expressions.variables(expr):
        if n in SCALARS:
            v[n] = 0.37
        elif expr in SPECTRAL and n in ("u", "nu", "ai", "n1i", "n0i", "w", "w0", "w1"):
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
