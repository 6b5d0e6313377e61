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


# ---------------------------------------------------------------------------- activation, binding
def _body(kappa=0.0, beta=0.0, lam=0.0, sink=True, rng=np.random.default_rng(5)):
    from phagompi.physics.model import Body

    phi = rng.random((4, 4, 4))
    return Body("b", "particle", phi, phi, kappa, beta, lam, actin_sink=sink,
                grad=tuple(rng.random((4, 4, 4)) for _ in range(3)),
                normal=tuple(rng.random((4, 4, 4)) for _ in range(3)))


@pytest.mark.parametrize("alpha,stc,bodies,on", [
    (0.0, False, [], ["double_well"]),
    (0.0, False, [dict(lam=10.0)], ["double_well", "excluded_volume"]),
    (4.0, False, [dict(lam=10.0)], ["double_well", "actin_ratcheting", "excluded_volume",
                                    "actin_sink"]),
    (4.0, True, [dict(kappa=1.0, sink=False)], ["double_well", "actin_ratcheting", "adhesion",
                                                "surface_tension_correction"]),
    (4.0, False, [dict(beta=3.0), dict(kappa=2.0)], ["double_well", "actin_ratcheting",
                                                     "adhesion", "actin_source", "actin_sink"]),
])
def test_each_term_is_on_by_its_own_rule(alpha, stc, bodies, on):
    bs = tuple(_body(**b) for b in bodies)
    actin = alpha > 0 or any(b.beta > 0 for b in bs)
    setting = terms.Setting(Parameters(alpha=alpha, surface_tension_correction=stc), actin, bs)
    names, values, selected = terms.activate(setting)
    assert names == on
    for name in names:
        t = terms.TERMS[name]
        assert sorted(values.keys() & set(t.bound_names(len(selected[name])))) == \
            sorted(t.bound_names(len(selected[name])))


def test_the_bindings_sum_the_selected_bodies():
    a, b, c = _body(kappa=2.0, lam=1.0), _body(kappa=3.0, beta=1.5), _body(lam=4.0, sink=False)
    setting = terms.Setting(Parameters(), True, (a, b, c))
    _, v, selected = terms.activate(setting)
    assert [x is y for x, y in zip(selected["adhesion"], (a, b))] == [True, True]
    assert np.array_equal(v["ay"], 2.0 * a.grad[1] + 3.0 * b.grad[1])
    assert np.array_equal(v["lamPhi2"], 1.0 * a.Phi ** 2 + 4.0 * c.Phi ** 2)
    assert np.array_equal(v["Phi2"], a.Phi ** 2 + b.Phi ** 2)            # c has no sink
    assert np.array_equal(v["betaPsi0"], 1.5 * b.Psi) and v["n0z"] is b.normal[2]
    assert np.array_equal(v["betaPsi"], v["betaPsi0"])


def test_the_memory_count_is_what_the_bindings_allocate():
    """terms.held_arrays counts the arrays of ``makes``: with three sources and two adhesive
    bodies 3 (a_i) + 1 (lamPhi2) + 3 + 1 (beta Psi per source, their sum) + 1 (Phi^2)."""
    bs = (_body(kappa=1.0, beta=1.0, lam=1.0), _body(kappa=1.0, beta=2.0), _body(beta=3.0))
    setting = terms.Setting(Parameters(), True, bs)
    _, v, _ = terms.activate(setting)
    body_arrays = {id(a) for b in bs for a in (b.Phi, b.Psi, *b.grad, *b.normal)}
    made = [k for k, a in v.items() if id(a) not in body_arrays]
    assert terms.held_arrays(setting) == len(made) == 3 + 1 + 3 + 1 + 1
    assert terms.held_arrays(terms.Setting(Parameters(alpha=0.0), False, ())) == 0


def test_a_binding_must_give_what_it_declares():
    bad = terms.Term("bad", "rho", "a term whose binding forgets its field",
                     parts=("-rho * lamPhi2",), reads=("rho", "lamPhi2"),
                     bodies=lambda b: b.lam > 0, makes=("lamPhi2",), bind=lambda bs: {})
    with pytest.raises(KeyError, match="declares"):
        bad.values([_body(lam=1.0)])
    with pytest.raises(ValueError, match="binds"):
        terms.Term("worse", "rho", "binds a name it does not read", parts=("-rho",),
                   reads=("rho",), makes=("lamPhi2",), bind=lambda bs: {})
    with pytest.raises(ValueError, match="bind missing"):
        terms.Term("worst", "rho", "declares a binding without one", parts=("-rho * lamPhi2",),
                   reads=("rho", "lamPhi2"), makes=("lamPhi2",))


def test_a_bad_constraint_is_refused():
    from phagompi.core.grid import Grid
    from phagompi.core.operators import Operators
    from phagompi.physics.model import PhagocytosisModel

    g = Grid(8, 0.5)
    with pytest.raises(ValueError, match="numerics.constraint = 'semi'"):
        PhagocytosisModel(g, Operators(g), Parameters(alpha=0.0), [], V0=0.0, constraint="semi")
    m = PhagocytosisModel(g, Operators(g), Parameters(alpha=0.0), [], V0=0.0, constraint="explicit")
    assert not m.implicit_constraint
