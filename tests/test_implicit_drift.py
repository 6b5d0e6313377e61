"""The implicit-drift experiment of tools/stability_probe.py (docs/benchmarks.md, "The drift implicit, tried"):
its SBDF2 step, with rho's drift, excluded volume and volume constraint in one GMRES solve,
solves the model's equations, to second order in dt (against a fine `etdrk2` run), also with
steps of varying size, and the first-order variant is first order."""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import stability_probe as sp  # noqa: E402 (tools/ is not installed)

from phagompi.core.timesteppers import make_integrator  # noqa: E402
from test_sbdf2 import demo  # noqa: E402,F401 (the demo at 24^3 after 1 s: the same state)


def advance(pr, state, scheme, dt, t_span):
    m, g = pr.model, pr.grid
    steps = int(round(t_span / dt))
    if scheme == "etdrk2":
        integ = make_integrator("etdrk2", g, m.linear_coefficients(), dt)
        for k in range(steps):
            state = integ.step(state, 1.0 + k * dt, m.nonlinear).state
        return state, 0
    imex = sp.ImplicitDrift(g, m, dt, rtol=1e-10, order=2 if scheme == "sbdf2" else 1)
    for k in range(steps):
        new = imex.step(state, 1.0 + k * dt)
        imex.accept(state)
        state = new
    return state, imex.products


def test_sbdf2_drift_is_second_order_and_imex_euler_first(demo):
    pr, state = demo
    g = pr.grid
    ref, _ = advance(pr, state, "etdrk2", 0.00125, 0.4)
    change = np.abs(g.backward(ref[0] - state[0])).max()
    assert change > 1e-3                   # the state moves: the errors below mean something
    errors = {}
    for scheme in ("sbdf2", "imex"):
        for dt in (0.1, 0.05, 0.025):
            new, products = advance(pr, state, scheme, dt, 0.4)
            assert products > 0
            errors[scheme, dt] = max(np.abs(g.backward(a - b)).max() for a, b in zip(new, ref))
    for dt in (0.1, 0.05):
        second = errors["sbdf2", dt] / errors["sbdf2", dt / 2]
        first = errors["imex", dt] / errors["imex", dt / 2]
        assert 3.0 < second < 6.0, (dt, second, errors)
        assert 1.6 < first < 2.6, (dt, first, errors)
    assert errors["sbdf2", 0.025] < errors["imex", 0.025] / 5


def test_variable_steps_stay_second_order(demo):
    # steps alternating h and h/2 (omega 1/2 and 2, the variable-step coefficients), every
    # step halved: the error falls about 4x; told the wrong step before (every h step then
    # uses omega 1 instead of 2) it is far larger and falls at most first order
    pr, state = demo
    g = pr.grid
    ref, _ = advance(pr, state, "etdrk2", 0.00125, 0.3)

    def pattern(h, told=None):
        imex = sp.ImplicitDrift(g, pr.model, h, rtol=1e-10)
        s, t = state, 1.0
        for k in range(int(round(0.3 / (1.5 * h)))):
            for step in (h, h / 2):
                new = imex.step(s, t, step)
                imex.accept(s, told or step)
                s, t = new, t + step
        assert abs(t - 1.3) < 1e-12
        return max(np.abs(g.backward(a - b)).max() for a, b in zip(s, ref))

    e1, e2, e3 = pattern(0.1), pattern(0.05), pattern(0.025)
    assert 3.0 < e1 / e2 < 6.0 and 3.0 < e2 / e3 < 6.0, (e1, e2, e3)
    w2, w3 = pattern(0.05, told=0.05), pattern(0.025, told=0.025)
    assert w3 > 5 * e3 and w2 / w3 < 2.5, (w2, w3, e2, e3)
