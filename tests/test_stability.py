"""Hard cases for the time integrators, at a coarse grid (32^3 or 32x32x40, dx 0.8, t = 2 s).

For each: the adaptive scheme finishes with the volume within 1 % and rho in [-0.05, 1.05];
each fixed-dt scheme at dt = 0.1 (five times the step the explicit volume constraint allowed)
either matches the adaptive run (overlap and P within 3 %) or
stops with the clear instability message.
"""

import pytest

from phagompi.setup.build import build
from phagompi.physics.observables import Observables
from phagompi.setup.scene import load_scene
from phagompi.simulation.callbacks import standard_simulation
from phagompi.simulation.loop import Unstable
from phagompi.core.timesteppers import make_integrator

pytestmark = pytest.mark.mpi

BASE = ["grid.n=32", "grid.dx=0.8", "cell.radius=6", "particles.0.radius=2", "model.mu=0.1",
        "cell.center=[12.8,12.8,10.5]", "numerics.reference=none", "time.output_every=0.5",
        "model.static_relax_time=1.0"]

CASES = {
    "alpha10": ["model.alpha=10"],
    "kappa18": ["particles.0.kappa=18", "model.kappa=18"],
    "lambda50": ["model.lambda=50"],
    "stiff-mu": ["model.mu=1.0"],
    "beads-nearly-touching": ["particles.1.radius=2", "particles.1.theta=32"],
    "thin-spherocylinder": ["particles.0.shape=spherocylinder", "particles.0.length=6",
                            "particles.0.contact=side"],
    "large-bead": ["grid.n=[32,32,40]", "cell.center=[12.8,12.8,10.0]", "particles.0.radius=4.8"],
    "surface-tension": ["model.surface_tension_correction=true"],
}


def run(overrides, scheme, dt=0.1, tol=1e-4, t_end=2.0):
    scene = load_scene("demo", BASE + overrides + [f"time.scheme={scheme}", f"time.dt={dt}",
                                                    f"time.tol={tol}"])
    problem = build(scene)
    integ = make_integrator(scheme, problem.grid, problem.model.linear_coefficients(), dt, tol=tol)
    obs = Observables(problem, {i: 1.0 for i in range(len(scene["particles"]))})
    sim = standard_simulation(problem, integ, t_end, 0.5, obs)
    sim.run()
    return sim.callback("observables").rows, problem


@pytest.mark.parametrize("case", sorted(CASES))
def test_hard_case(case):
    rows, problem = run(CASES[case], "adaptive")
    V0 = problem.model.V0
    assert abs(rows[-1]["t"] - 2.0) < 1e-12
    for r in rows:
        assert abs(r["volume"] / V0 - 1) <= 0.01, (case, r["t"], r["volume"] / V0)
        assert -0.05 <= r["rho_min"] and r["rho_max"] <= 1.05, (case, r)
    ref = rows[-1]
    for scheme in ("paper", "etdrk2"):
        try:
            fixed, _ = run(CASES[case], scheme)
        except Unstable as exc:
            msg = str(exc)
            assert "unstable at t =" in msg and "try time.dt =" in msg
            continue
        last = fixed[-1]
        assert last["overlap"] == pytest.approx(ref["overlap"], rel=0.03), (case, scheme)
        assert last["P"] == pytest.approx(ref["P"], rel=0.03, abs=1e-3), (case, scheme)


def test_stiff_volume_constraint_blows_up_at_a_large_fixed_dt_with_a_clear_message():
    """The explicit constraint (the old scheme) at mu 1: 4 pi r_c^2 sqrt(2 D_rho) mu dt >> 2."""
    with pytest.raises(Unstable, match=r"unstable at t = .* try time\.dt = 0\.0125\); a stop is "
                       r"the model's only when a grid at least 1\.5x finer per axis"):
        run(["model.mu=1.0", "numerics.constraint=explicit"], "paper", dt=0.05)


@pytest.mark.parametrize("scheme", ["paper", "etdrk2"])
def test_stiff_volume_constraint_implicit_holds_the_volume_at_a_large_step(scheme):
    """The same case with the constraint implicit (the default) at twice that step."""
    rows, problem = run(["model.mu=1.0"], scheme, dt=0.1)
    for r in rows:
        assert abs(r["volume"] / problem.model.V0 - 1) <= 1e-3, (scheme, r["t"])
