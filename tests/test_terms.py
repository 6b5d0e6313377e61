"""The registry of eqs. (1)-(2) (phagompi.physics.terms): its texts compute the paper's terms,
written here independently with numpy, and its contract (declared names) is enforced."""

import numexpr
import numpy as np
import pytest

from phagompi.core.kernels import expressions
from phagompi.physics import terms
from phagompi.physics.model import Parameters

RHO = ("double_well", "actin_ratcheting", "adhesion", "excluded_volume")


def _fields(rng, shape=(6, 5, 4), bodies=2):
    f = {"rho": rng.random(shape), "g": rng.standard_normal((3,) + shape),
         "p": rng.standard_normal((3,) + shape), "a": rng.standard_normal((3,) + shape),
         "lamPhi2": rng.random(shape), "Phi2": rng.random(shape),
         "betaPsi_b": rng.random((bodies,) + shape),
         "n_b": rng.standard_normal((bodies, 3) + shape)}
    v = {"rho": f["rho"], "delta": 0.43, "alpha": 3.0, "lamPhi2": f["lamPhi2"], "Phi2": f["Phi2"],
         "betaPsi": f["betaPsi_b"].sum(axis=0)}
    for k, c in enumerate("xyz"):
        v["g" + c], v["p" + c], v["a" + c] = f["g"][k], f["p"][k], f["a"][k]
        for b in range(bodies):
            v[f"n{b}{c}"] = f["n_b"][b, k]
    for b in range(bodies):
        v[f"betaPsi{b}"] = f["betaPsi_b"][b]
    return f, v


def test_rho_terms_are_eq_1():
    f, v = _fields(np.random.default_rng(1))
    rho, g, p, a = f["rho"], f["g"], f["p"], f["a"]
    paper = (-rho * (1 - rho) * (v["delta"] - rho) - v["alpha"] * np.einsum("i...,i...", p, g)
             - np.einsum("i...,i...", a, g) - rho * f["lamPhi2"])
    got = numexpr.evaluate(terms.rho_expression(RHO), local_dict=v)
    assert np.allclose(got, paper, rtol=1e-13, atol=1e-13)
    assert np.array_equal(numexpr.evaluate(terms.rho_expression(["double_well"]), local_dict=v),
                          terms.double_well(rho, v["delta"]))


def test_actin_terms_are_eq_2_with_the_projector_of_each_body():
    """-sum_b beta_b Psi_b (I - n_b n_b) grad rho - Phi2 p, component by component."""
    f, v = _fields(np.random.default_rng(2))
    temps, exprs = terms.actin_expressions(["actin_source", "actin_sink"], 2)
    assert [n for n, _ in temps] == ["s0", "s1"]
    for name, text in temps:
        v[name] = numexpr.evaluate(text, local_dict=v)
    g, n = f["g"], f["n_b"]
    for k, text in enumerate(exprs):
        paper = -f["Phi2"] * f["p"][k]
        for b in range(2):
            ng = np.einsum("i...,i...", n[b], g)
            paper -= f["betaPsi_b"][b] * (g[k] - n[b, k] * ng)
        assert np.allclose(numexpr.evaluate(text, local_dict=v), paper, rtol=1e-12, atol=1e-12)
    # without sources only the sink, without either nothing
    assert terms.actin_expressions(["actin_sink"], 0) == ([], ["(-Phi2 * px)", "(-Phi2 * py)",
                                                               "(-Phi2 * pz)"])
    assert terms.actin_expressions([], 0) == ([], [None, None, None])


def test_linear_parts():
    prm = Parameters(D_rho=0.7, D_p=0.3, tau=8.0)
    assert terms.linear_coefficients(prm, "rho") == (0.7, 0.0)
    assert terms.linear_coefficients(prm, "p") == (0.3, 1.0 / 8.0)


def test_every_name_is_declared_and_undeclared_names_are_refused():
    for t in terms.TERMS.values():
        assert t.doc.strip() and set(t.variables) == set(t.reads)
        assert all(r in terms.VARIABLES for r in t.reads)
    with pytest.raises(ValueError, match="undeclared"):
        terms.Term("bad", "rho", "x", parts=("-rho * Q",), reads=("rho",))
    with pytest.raises(KeyError):
        terms.Term("bad", "rho", "x", parts=("-rho",), reads=("no_such_name",))
    with pytest.raises(ValueError, match="element-wise"):
        terms.rho_expression(["double_well", "actin_sink"])


def test_the_model_supplies_every_name_its_texts_read():
    from phagompi.setup.build import build
    from phagompi.setup.scene import load_scene

    pr = build(load_scene("two-beads-90", ["grid.n=24", "grid.dx=1.2", "cell.radius=7",
                                           "particles.0.radius=2", "particles.1.radius=2",
                                           "numerics.reference=none",
                                           "model.static_relax_time=0.1"]))
    m = pr.model
    assert m.active_terms == ["double_well", "actin_ratcheting", "adhesion", "excluded_volume",
                              "actin_source",
                              "actin_sink"]
    texts = m.expressions()
    assert set(texts) == {"rho", "s0", "s1", "px", "py", "pz"}
    for text in texts.values():
        assert all(n in m._variables for n in expressions.variables(text))


def test_each_fall_back_of_the_engine_is_said(monkeypatch, caplog):
    """numba missing: numexpr, said why; numexpr missing too: plain numpy, with a warning."""
    from phagompi.core import backend
    from phagompi.core.grid import Grid
    from phagompi.core.kernels import jit
    from phagompi.core.operators import Operators
    from phagompi.physics.model import PhagocytosisModel

    monkeypatch.setattr(jit, "_HAVE_NUMBA", False)
    be = backend.get_backend("numpy")
    assert (be.engine, be.why) == ("numexpr", "numba is not installed")
    monkeypatch.setattr(backend, "_numexpr", None)
    g = Grid(8, 0.5)
    assert g.backend.engine == "eval" and "numexpr is not installed" in g.backend.describe()
    a = np.random.default_rng(0).random((4, 4))
    assert np.array_equal(g.backend.evaluate("a * (1 - a)", {"a": a}), a * (1 - a))
    with caplog.at_level("INFO", logger="phagompi.kernels"):
        PhagocytosisModel(g, Operators(g), Parameters(alpha=0.0, mu=0.0), [], V0=0.0)
    [record] = caplog.records
    assert record.levelname == "WARNING" and record.getMessage().startswith("kernels: eval (")
