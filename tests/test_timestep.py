"""The volume constraint treated linearly implicitly (issue 13).

* On a problem with a known answer -- du/dt = D Lap u - g w (Int u - I0) with w = 1 -- the
  excess e = Int u - I0 decays as exp(-g W t): `paper` converges to it at first order,
  `etdrk2` at second order, and both stay bounded and decaying at g W dt = 200, where an
  explicit treatment multiplies e by (1 - g W dt) per step.
* On the demo (r_c 10, mu 0.02: g W is about 25/s, so the explicit constraint is stable only
  to dt of about 0.08 s): at dt 0.1 the explicit treatment blows up, the implicit one holds the
  volume, and `etdrk2` converges at second order in the overlap, `paper` at first.
"""

import math

import numpy as np
import pytest

from phagompi.core.grid import Grid
from phagompi.core.timesteppers import Coupling, Rhs, make_integrator
from phagompi.physics.observables import Observables
from phagompi.setup.build import build
from phagompi.setup.scene import load_scene
from phagompi.simulation.callbacks import standard_simulation
from phagompi.simulation.loop import Unstable

pytestmark = pytest.mark.mpi


def _toy(g_gain, D=0.1):
    """A grid, the initial spectral state and the right-hand side of the toy problem."""
    grid = Grid((8, 8, 8), 1.0)
    x = grid.coordinates()
    u = 1.0 + 0.3 * np.cos(2 * math.pi * x[0] / 8.0) + 0.0 * x[1]
    u_hat = grid.forward(u)
    w_hat = grid.forward(np.ones(grid.physical.shape))
    I0 = grid.spectral_integrals(u_hat)[0] - 5.0         # e(0) = 5

    def N(state, t):
        integral, weight = grid.spectral_integrals(state[0], w_hat)
        return Rhs([grid.zeros_spectral()], Coupling(0, g_gain, w_hat, integral - I0, 0.0, weight))
    return grid, [u_hat], N, I0, [(D, 0.0)]


def _excess(grid, scheme, g_gain, dt, t_end):
    grid, state, N, I0, lin = _toy(g_gain)
    integ = make_integrator(scheme, grid, lin, dt)
    es = []
    for k in range(int(round(t_end / dt))):
        state = integ.step(state, k * dt, N).state
        es.append(grid.spectral_integrals(state[0])[0] - I0)
    return es


@pytest.mark.parametrize("scheme,order", [("paper", 1), ("etdrk2", 2)])
def test_coupling_converges_at_the_scheme_order(scheme, order):
    g_gain = 0.002                                  # g W = 0.002 * 512 = 1.024 / s
    W = 512.0
    exact = 5.0 * math.exp(-g_gain * W * 1.0)
    errs = [abs(_excess(None, scheme, g_gain, dt, 1.0)[-1] - exact) for dt in (0.1, 0.05, 0.025)]
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert all(abs(o - order) < 0.15 for o in orders), (scheme, errs, orders)


@pytest.mark.parametrize("scheme", ["paper", "etdrk2"])
def test_coupling_is_stable_far_beyond_the_explicit_limit(scheme):
    g_gain = 0.02                                   # g W dt = 0.02 * 512 * 20 = 204.8
    es = _excess(None, scheme, g_gain, 20.0, 400.0)
    mags = [abs(e) for e in es]
    above = [m for m in [5.0] + mags if m > 1e-8]      # down to round-off (Int over 512 um^3)
    assert all(b < a for a, b in zip(above, above[1:])), mags[:5]
    assert mags[-1] < 5.0 * 0.99 ** 20


DEMO = ["numerics.reference=none", "output.checkpoint_every=0", "time.output_every=0.5",
        "model.static_relax_time=1.0"]


def _demo(scheme, dt, extra=(), t_end=3.0):
    scene = load_scene("demo", DEMO + list(extra) + [f"time.scheme={scheme}", f"time.dt={dt}"])
    problem = build(scene)
    integ = make_integrator(scheme, problem.grid, problem.model.linear_coefficients(), dt)
    obs = Observables(problem, {0: 1.0})
    sim = standard_simulation(problem, integ, t_end, 0.5, obs)
    sim.run()
    return sim.callback("observables").rows, problem.model.V0


def test_explicit_constraint_blows_up_at_dt_0_1_where_the_implicit_one_holds():
    with pytest.raises(Unstable):
        _demo("paper", 0.1, ["numerics.constraint=explicit"], t_end=6.0)
    rows, V0 = _demo("paper", 0.1, t_end=6.0)
    assert max(abs(r["volume"] / V0 - 1) for r in rows) < 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("scheme,order,dts", [("paper", 1, (0.1, 0.05, 0.025, 0.00625)),
                                              ("etdrk2", 2, (0.05, 0.025, 0.0125, 0.003125))])
def test_implicit_constraint_converges_at_the_scheme_order_on_the_demo(scheme, order, dts):
    runs = [_demo(scheme, dt, t_end=2.0)[0] for dt in dts]
    ref = runs[-1]
    errs = [max(abs(a["overlap"] - b["overlap"]) for a, b in zip(r, ref)) for r in runs[:-1]]
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(len(errs) - 1)]
    # pre-asymptotic: the observed order approaches the scheme's from above (2.36, 2.22 for
    # etdrk2, measured); first order would fail the etdrk2 case, second order the paper case
    assert all(order - 0.3 < o < order + 0.5 for o in orders), (scheme, errs, orders)


def _stabilised_toy(g_gain, S):
    """The toy problem with the constant S moved into the linear part: L - S, N + S u (the
    same equation); the coupling then needs Int u itself (its ``target``)."""
    grid, state, N, I0, lin = _toy(g_gain)

    def stabilised(state, t):
        n = N(state, t)
        c = n.coupling
        return Rhs([S * state[0]], c._replace(source=S * (c.excess + I0), target=I0))
    return grid, state, stabilised, I0, [(lin[0][0], S)]


@pytest.mark.parametrize("scheme", ["paper", "etdrk2", "adaptive"])
def test_a_decaying_coupled_component_solves_its_excess_exactly(scheme):
    """With c > 0 on the coupled component, the scalar solve's e' is the integral of the
    update it enters (the k = 0 factors in closed form): Int u' - I0 = e' to round-off."""
    grid, state, N, I0, lin = _stabilised_toy(0.002, 3.0)
    integ = make_integrator(scheme, grid, lin, 0.2, tol=1e3)   # adaptive: accept all
    solved = []
    real = integ.solve_excess
    integ.solve_excess = lambda c0, c1=None: solved.append(real(c0, c1)) or solved[-1]
    for k in range(5):
        state = integ.step(state, 0.2 * k, N, dt=0.2).state
        e = grid.spectral_integrals(state[0])[0] - I0
        assert abs(e - solved[-1]) < 1e-10 * I0, (k, e, solved[-1])
    assert abs(solved[-1]) > 0.1      # still far from 0: the check compared real numbers


@pytest.mark.parametrize("scheme,order", [("paper", 1), ("etdrk2", 2)])
def test_a_stabilised_coupling_converges_to_the_same_solution(scheme, order):
    """L - S, N + S u is the same equation: the excess converges to exp(-g W t) at the
    scheme's order with S = 3 as without it."""
    g_gain, W = 0.002, 512.0
    exact = 5.0 * math.exp(-g_gain * W * 1.0)
    errs = []
    for dt in (0.1, 0.05, 0.025):
        grid, state, N, I0, lin = _stabilised_toy(g_gain, 3.0)
        integ = make_integrator(scheme, grid, lin, dt)
        for k in range(int(round(1.0 / dt))):
            state = integ.step(state, k * dt, N).state
        errs.append(abs(grid.spectral_integrals(state[0])[0] - I0 - exact))
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert all(abs(o - order) < 0.2 for o in orders), (scheme, errs, orders)
