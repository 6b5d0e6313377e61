"""Physics checks of eqs. (1)-(2): each compares against an analytic result, a conservation
law or an independent computation."""

import math

import numpy as np
import pytest
from mpi4py import MPI

from phagompi.setup.build import build
from phagompi.core.grid import Grid
from phagompi.physics.model import Parameters, PhagocytosisModel
from phagompi.physics.observables import Observables
from phagompi.core.operators import Operators
from phagompi.setup.scene import load_scene
from phagompi.simulation.callbacks import standard_simulation
from phagompi.physics.static_fields import interface_width, tanh_sphere
from phagompi.core.timesteppers import make_integrator

pytestmark = pytest.mark.mpi


def advance(model, state, scheme, dt, steps):
    integ = make_integrator(scheme, model.grid, model.linear_coefficients(), dt)
    t = 0.0
    for k in range(steps):
        state = integ.step(state, t, model.nonlinear).state
        t = (k + 1) * dt
    return state


def bare_model(grid, **kw):
    params = Parameters(**{"alpha": 0.0, "mu": 0.0, **kw})
    return PhagocytosisModel(grid, Operators(grid), params, [], V0=0.0)


def test_planar_tanh_front_is_stationary():
    """1/2 (1 - tanh(x / sqrt(8 D))) is the exact planar solution with delta = 1/2."""
    g = Grid((256, 4, 4), 0.25)   # fronts 16 widths apart: their interaction is ~1e-7
    x, _, _ = g.coordinates()
    L = g.lengths[0]
    w = interface_width(0.5)
    rho = 0.5 * (1 - np.tanh((np.abs(x - L / 2) - L / 4) / w)) + 0 * g.zeros()
    model = bare_model(g)
    out = g.backward(advance(model, [g.forward(rho)], "etdrk2", 0.01, 500)[0])
    assert g.norm_inf(out - rho) < 1e-5
    # a profile of the wrong width relaxes towards the tanh one
    wrong = 0.5 * (1 - np.tanh((np.abs(x - L / 2) - L / 4) / (1.6 * w))) + 0 * g.zeros()
    out = g.backward(advance(model, [g.forward(wrong)], "etdrk2", 0.01, 500)[0])
    assert g.norm_inf(out - rho) < 0.3 * g.norm_inf(wrong - rho)


def test_sphere_shrinks_by_mean_curvature():
    """Sharp-interface limit of the Allen-Cahn part: dR/dt = -2 D / R, so R^2 = R0^2 - 4 D t."""
    g = Grid(48, 0.5)
    D, R0, T = 0.5, 8.0, 10.0
    c = [0.5 * L for L in g.lengths]
    model = bare_model(g, D_rho=D)
    state = [g.forward(tanh_sphere(g, c, R0, D))]
    rho = g.backward(advance(model, state, "etdrk2", 0.02, int(T / 0.02))[0])
    # the diffuse profile adds pi^2 s^2 R to R^3 (Sommerfeld, s = w/2 = sqrt(2 D))
    V, s2 = g.integral(rho), 2 * D
    R = R0
    for _ in range(50):
        R = (3 * V / (4 * math.pi) - math.pi ** 2 * s2 * R) ** (1 / 3)
    expected = math.sqrt(R0 ** 2 - 4 * D * T)
    assert abs(R - expected) / (R0 - expected) < 0.05   # within 5 % of the distance moved


@pytest.mark.parametrize("scheme", ["paper", "etdrk2"])
def test_actin_modes_decay_exactly(scheme):
    """Far from any body, dp/dt = D_p Lap p - p / tau: each Fourier mode decays exactly."""
    g = Grid(16, 0.8)
    params = Parameters(alpha=1.0, mu=0.0)
    model = PhagocytosisModel(g, Operators(g), params, [], V0=0.0)
    assert model.evolve_actin
    x, y, z = g.coordinates()
    k = 2 * math.pi * 2 / g.lengths[1]
    px = np.cos(k * y) + 0 * x * z
    rho = g.zeros()
    state = [g.forward(rho), g.forward(px), g.zeros_spectral(), g.zeros_spectral()]
    T = 2.0
    out = advance(model, state, scheme, 0.1, 20)
    expected = math.exp(-(params.D_p * k * k + 1 / params.tau) * T) * px
    assert g.norm_inf(g.backward(out[1]) - expected) < 1e-12


def small_scene(*overrides):
    base = ["grid.n=32", "grid.dx=0.8", "cell.radius=5", "particles.0.radius=2",
            "time.dt=0.02", "time.output_every=0.5", "numerics.reference=none",
            "cell.center=[12.8,12.8,12.8]"]
    return load_scene("demo", base + list(overrides))


def run_observables(scene, comm=None, t_end=4.0):
    problem = build(scene, comm=comm)
    integ = make_integrator(scene["time"]["scheme"], problem.grid,
                            problem.model.linear_coefficients(), scene["time"]["dt"])
    obs = Observables(problem, {i: 1.0 for i in range(len(scene["particles"]))})
    sim = standard_simulation(problem, integ, t_end, scene["time"]["output_every"], obs)
    sim.run()
    return sim.callback("observables").rows, problem


def test_volume_constraint_holds_volume():
    # a small cell (r_c 5) needs a stiffer constraint than the default, made for r_c 14
    rows, problem = run_observables(small_scene("cell.center=[12.8,12.8,11.0]", "model.mu=0.1"))
    V0 = problem.model.V0
    assert max(abs(r["volume"] / V0 - 1) for r in rows) < 0.01
    assert rows[-1]["overlap"] > rows[0]["overlap"]     # the cell does engulf
    # without the constraint the same cell loses markedly more volume
    free, _ = run_observables(small_scene("cell.center=[12.8,12.8,11.0]", "model.mu=0"))
    assert abs(free[-1]["volume"] / V0 - 1) > 3 * abs(rows[-1]["volume"] / V0 - 1)


def assert_same_observables(override_a, override_b):
    a, _ = run_observables(small_scene(override_a), t_end=2.0)
    b, _ = run_observables(small_scene(override_b), t_end=2.0)
    for ra, rb in zip(a, b):
        for key in ("overlap", "P", "volume"):
            assert ra[key] == pytest.approx(rb[key], rel=1e-10, abs=1e-12)


def test_rotation_by_90_degrees_gives_same_observables():
    """Particle at +z versus +x of a cell at the box centre (a grid point): the same physics."""
    assert_same_observables("particles.0.theta=0", "particles.0.theta=90")


def test_shift_by_whole_cells_gives_same_observables():
    assert_same_observables("cell.center=[12.8,12.8,11.2]", "cell.center=[14.4,11.2,12.0]")


@pytest.mark.mpi(min_size=2)
def test_two_ranks_equal_one_rank_for_the_model():
    scene = small_scene("cell.center=[12.8,12.8,11.0]")
    world, _ = run_observables(scene, comm=MPI.COMM_WORLD, t_end=2.0)
    serial, _ = run_observables(scene, comm=MPI.COMM_SELF, t_end=2.0)
    for rw, rs in zip(world, serial):
        for key in ("overlap", "P", "volume", "rho_max"):
            assert rw[key] == pytest.approx(rs[key], rel=1e-12, abs=1e-14)


def test_projector_normal_vanishes_away_from_the_body():
    scene = small_scene()
    problem = build(scene)
    g, body = problem.grid, problem.model.bodies[0]
    n2 = sum(c ** 2 for c in body.normal)
    grad2 = sum(c ** 2 for c in body.grad)
    assert g.max(n2) <= 1.0 + 1e-12
    far = grad2 < (1e-6 * g.max(np.sqrt(grad2))) ** 2
    assert g.sum(far.astype(float)) > 0
    assert g.max(np.where(far, n2, 0.0)) < 1e-6


def test_actin_is_tangential_to_the_particle_and_pushes_outward():
    """Actin made at the contact is tangential (n . p small) and points out of the cell."""
    rows, problem = run_observables(small_scene("cell.center=[12.8,12.8,11.0]"), t_end=1.0)
    g, model = problem.grid, problem.model
    rho, grad_rho, p = model.fields(problem.state)
    body = model.bodies[0]
    pmag = np.sqrt(sum(c ** 2 for c in p))
    strong = pmag > 0.5 * g.max(pmag)
    n_dot_p = np.abs(sum(n * c for n, c in zip(body.normal, p)))
    nn = np.sqrt(sum(n * n for n in body.normal))
    tangential = g.sum(np.where(strong, n_dot_p, 0.0)) / g.sum(np.where(strong, pmag * nn, 0.0))
    assert tangential < 0.2
    push = g.sum(np.where(strong, -(sum(a * b for a, b in zip(p, grad_rho))), 0.0))
    assert push > 0


def test_particle_presented_later_touches_the_cell():
    scene = small_scene("particles.0.appear_time=1.0", "cell.center=[12.8,12.8,11.0]")
    rows, problem = run_observables(scene, t_end=2.0)
    assert math.isnan(rows[0]["A"]) and rows[0]["overlap"] == 0.0
    after = [r for r in rows if r["t"] > 1.0]
    assert after[0]["overlap"] > 0.0
    center = np.array(scene["particles"][0]["center"])
    assert center[2] == pytest.approx(11.0 + 5.0 + 2.0, abs=1.0)


def test_surface_tension_correction_removes_curvature_shrinkage_of_a_sphere():
    """Without the correction an r = 7 sphere (mu = 0) shrinks by curvature (R^2 = R0^2 - 4 D t);
    with it the curvature motion is cancelled: the volume stays within 1 % over 8 s, rho in range."""
    g = Grid(32, 0.8)
    rho = tanh_sphere(g, [12.8] * 3, 7.0, 0.5)
    V0 = g.integral(rho)
    change = {}
    for st in (False, True):
        model = PhagocytosisModel(g, Operators(g), Parameters(alpha=0.0, mu=0.0,
                                  surface_tension_correction=st), [], V0=0.0)
        out = g.backward(advance(model, [g.forward(rho)], "paper", 0.01, 800)[0])
        change[st] = g.integral(out) / V0 - 1
        assert -0.01 < g.min(out) and g.max(out) < 1.01
    assert change[False] < -0.3
    assert abs(change[True]) < 0.01


def test_a_scene_computes_only_what_it_needs():
    """No actin arrays when alpha = beta = 0; Psi is Phi's own array unless D_psi is given."""
    plain = build(small_scene("model.alpha=0", "model.beta=0"))
    assert plain.model.names == ["rho"] and len(plain.state) == 1
    body = plain.model.bodies[0]
    assert body.Psi is body.Phi and body.normal is None       # no projector without beta
    own = build(small_scene("particles.0.D_psi=1.5")).model.bodies[0]
    assert own.Psi is not own.Phi
    # both hold the step function's volume (appendix A: relaxation at fixed volume), and the
    # larger D_psi gives a wider nucleation field: Psi reaches farther out than Phi
    g = plain.grid
    assert g.sum(own.Psi) == pytest.approx(g.sum(own.Phi), rel=1e-10)
    far = own.Phi < 1e-3
    assert g.sum(np.where(far, own.Psi, 0.0)) > 2 * g.sum(np.where(far, own.Phi, 0.0))
