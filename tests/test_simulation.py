"""The generic time loop (schedules, callbacks, signals) and the integrator interface, on a
toy problem du/dt = D Lap u + N(u) with no geometry and no biology."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from phagompi.core.grid import Grid
from phagompi.core.timesteppers import StepResult, _phi_functions, make_integrator
from phagompi.simulation.loop import Interrupted, Simulation
from phagompi.simulation.schedules import Schedule, ScheduleError


def toy(cubic=False):
    g = Grid(8, 1.0)
    x, _, _ = g.coordinates()
    u0 = 0.5 + 0.3 * np.cos(2 * math.pi * x / g.lengths[0]) + 0 * g.zeros()

    def nonlinear(state, t):
        if not cubic:
            return [g.zeros_spectral()]
        u = g.backward(state[0])
        return [g.forward(-u ** 3)]

    model = SimpleNamespace(nonlinear=nonlinear, names=["u"])
    return SimpleNamespace(grid=g, model=model, state=[g.forward(u0)]), [(0.1, 0.0)]


def recorder(times):
    return lambda sim: times.append((sim.t, sim.trigger))


def test_a_time_schedule_with_fixed_dt_fires_on_its_multiples_and_refuses_others():
    pr, lin = toy()
    integ = make_integrator("etdrk2", pr.grid, lin, 0.1)
    sim = Simulation(pr, integ, 1.0)
    seen = []
    sim.add_callback(Schedule.time(0.3, key="time.output_every"), recorder(seen), name="out",
                     initial=True, final=True)
    sim.run()
    assert [round(t, 12) for t, _ in seen] == [0.0, 0.3, 0.6, 0.9, 1.0]
    assert [w for _, w in seen] == ["initial", "out", "out", "out", "end of run"]
    with pytest.raises(ScheduleError, match=r"^time.output_every = 0.25: must be a multiple of "
                                            r"time.dt = 0.1$"):
        sim.add_callback(Schedule.time(0.25, key="time.output_every"), recorder([]))
    with pytest.raises(ScheduleError, match="time.t_end"):
        Simulation(pr, integ, 1.05)


def test_adaptive_steps_land_on_scheduled_and_listed_times():
    pr, lin = toy()
    integ = make_integrator("adaptive", pr.grid, lin, 0.01, tol=1e-3, dt_max=0.4)
    sim = Simulation(pr, integ, 1.0)
    out, before = [], []
    sim.add_callback(Schedule.time(0.3), recorder(out), name="out", final=True)
    sim.add_callback(Schedule.times([0.35]), recorder(before), name="appear", callsite="before_step")
    sim.run()
    assert [t for t, _ in out] == [0.3, 0.6, 0.8999999999999999, 1.0]   # 0.3 * 3, exactly
    assert before == [(0.35, "appear")]
    assert sim.step > 4 and integ.dt_next > 0.1     # no error on a linear problem: dt grew


def test_an_action_on_several_schedules_runs_once_per_step_and_closes_once():
    pr, lin = toy()
    sim = Simulation(pr, make_integrator("paper", pr.grid, lin, 0.1), 0.4)
    calls = []

    class Action:
        closed = 0

        def __call__(self, s):
            calls.append((s.step, s.trigger))

        def close(self):
            Action.closed += 1

    a = Action()
    sim.add_callback(Schedule.steps(2), a, name="every 2")
    sim.add_callback(Schedule.steps(1), a, name="every step")
    sim.run()
    assert calls == [(1, "every step"), (2, "every 2"), (3, "every step"), (4, "every 2")]
    assert Action.closed == 1


def test_a_signal_fires_the_on_signal_callbacks_and_stops_every_rank():
    pr, lin = toy()

    class Flag:
        def seen(self):
            return 15 if sim.step >= 2 else 0

        def name(self, s):
            return "SIGTERM"

    sim = Simulation(pr, make_integrator("paper", pr.grid, lin, 0.1), 1.0, signals=Flag())
    saved = []
    sim.add_callback(None, recorder(saved), name="checkpoint", final=True, on_signal=True)
    with pytest.raises(Interrupted, match="stopped by SIGTERM at t = 0.2 s"):
        sim.run()
    assert saved == [(0.2, "signal SIGTERM")]


def test_one_step_call_for_every_scheme():
    pr, lin = toy(cubic=True)
    for name in ("paper", "etdrk2", "adaptive"):
        integ = make_integrator(name, pr.grid, lin, 0.05, tol=0.1)
        res = integ.step(pr.state, 0.0, pr.model.nonlinear)
        assert isinstance(res, StepResult) and res.accepted
        assert (name == "adaptive") == math.isfinite(res.error)
    integ = make_integrator("adaptive", pr.grid, lin, 0.05, tol=1e-12)
    res = integ.step(pr.state, 0.0, pr.model.nonlinear)
    assert not res.accepted and res.state is pr.state and integ.dt_next < 0.05


def test_the_adaptive_step_through_the_fused_updates_is_the_plain_array_formula():
    """ETDRK2 in numpy array code (as the adaptive step was written before) gives the same
    bits as the fused STAGE / ERROR / CORRECT updates of grid.backend.evaluate."""
    pr, lin = toy(cubic=True)
    dt = 0.05
    integ = make_integrator("adaptive", pr.grid, lin, dt, tol=1.0)
    new, err, ok = integ.step(pr.state, 0.0, pr.model.nonlinear, dt)
    g, u = pr.grid, pr.state[0]
    z = (-lin[0][0] * g.k2 - lin[0][1]) * dt
    phi1, phi2 = _phi_functions(np, z)
    n0 = pr.model.nonlinear([u], 0.0)[0]
    a = np.exp(z) * u + dt * phi1 * n0
    corr = dt * phi2 * (pr.model.nonlinear([a], dt)[0] - n0)
    assert ok and np.array_equal(new[0], a + corr)
    assert err == (g.spectral_sum_squares(corr) / g.spectral_sum_squares(u)) ** 0.5


def test_the_adaptive_step_uses_the_error_norm_it_is_given():
    pr, lin = toy(cubic=True)
    seen = []

    def first_only(grid, differences, state):
        seen.append(len(state))
        return 0.0 if not seen[1:] else 1e9     # read no difference: accept, then reject

    integ = make_integrator("adaptive", pr.grid, lin, 0.05, tol=1e-3, norm=first_only)
    plain = make_integrator("adaptive", pr.grid, lin, 0.05, tol=1e3)
    ok = integ.step(pr.state, 0.0, pr.model.nonlinear)
    ref = plain.step(pr.state, 0.0, pr.model.nonlinear)
    # the norm read no difference, yet the correctors ran: the same new state
    assert ok.accepted and ok.error == 0.0 and np.array_equal(ok.state[0], ref.state[0])
    assert integ.dt_next == 0.05 * 1.5
    bad = integ.step(pr.state, 0.0, pr.model.nonlinear)
    assert not bad.accepted and bad.error == 1e9 and bad.state is pr.state


def test_a_right_hand_side_is_a_list_or_an_rhs():
    from phagompi.core.timesteppers import Rhs, as_rhs

    pr, lin = toy()
    arrays = [pr.grid.zeros_spectral()]
    assert as_rhs(arrays).arrays == arrays and as_rhs(arrays).coupling is None
    r = Rhs(arrays)
    assert as_rhs(r) is r
    integ = make_integrator("paper", pr.grid, lin, 0.1)
    with pytest.raises(TypeError, match="list of arrays or an Rhs"):
        integ.step(pr.state, 0.0, lambda s, t: pr.grid.zeros_spectral())


def test_rejected_steps_go_to_the_record_only(tmp_path, capsys):
    """Issue 22 item 6: a rejected adaptive step is a line of run.log, not of the console (the
    progress line counts them)."""
    from mpi4py import MPI

    from phagompi.io.rundir import Logger

    pr, lin = toy(cubic=True)
    integ = make_integrator("adaptive", pr.grid, lin, 1.0, tol=1e-4, dt_max=1.0)
    log = Logger(MPI.COMM_SELF, tmp_path / "run.log")
    sim = Simulation(pr, integ, 1.0, log=log)
    sim.run()
    assert sim.rejections > 0
    assert "rejected" not in capsys.readouterr().out
    kept = [line for line in (tmp_path / "run.log").read_text().splitlines() if "rejected" in line]
    assert len(kept) == sim.rejections and kept[0].startswith("rejected step at t = 0 s: dt = 1 s")
    seen = []                                     # a plain callable gets no record
    pr, lin = toy(cubic=True)
    Simulation(pr, make_integrator("adaptive", pr.grid, lin, 1.0, tol=1e-4), 1.0, log=seen.append).run()
    assert not any("rejected" in line for line in seen)


def test_rho_leaving_its_range_between_rows_stops_the_run():
    """Issue 22: rho blew up locally while the adaptive step collapsed, and no observables row
    (the range check before) came; rho's range is now checked every RANGE_EVERY steps too.
    Here u' = u^2 from max 0.8 passes 1.5 at t = 0.58 s and is non-finite after 1.25 s; no row
    before t = 100 s."""
    from phagompi.simulation.callbacks import RANGE_EVERY, add_standard_callbacks
    from phagompi.simulation.loop import Unstable

    pr, lin = toy()
    g = pr.grid
    pr.model.nonlinear = lambda state, t: [g.forward(g.backward(state[0]) ** 2)]
    pr.model.names, pr.pending = ["rho"], []
    sim = Simulation(pr, make_integrator("etdrk2", g, lin, 0.01), 10.0)
    add_standard_callbacks(sim, 100.0)
    with pytest.raises(Unstable, match=r"rho left \[-0.5, 1.5\]"):
        sim.run()
    assert sim.step == 2 * RANGE_EVERY and math.isclose(sim.t, 1.0)
