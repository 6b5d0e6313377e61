"""The resolution monitor (each field's spectral tail, on any rank count), the stop diagnosis
that blames the grid only when the tail says so, and the settled stop of a long run."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from phagompi.core.grid import Grid
from phagompi.core.resolution import refined, spectral_tails
from phagompi.core.timesteppers import make_integrator
from phagompi.runs.outputs import SettledStop
from phagompi.simulation.loop import Simulation
from phagompi.simulation.monitor import ResolutionMonitor
from phagompi.simulation.schedules import Schedule


def waves(g, terms, mean=0.0):
    """mean + sum of a cos(2 pi m x_axis / L + phase) for (axis, m, a, phase) in terms."""
    xyz = g.coordinates()
    u = mean + 0 * g.zeros()
    for axis, m, a, phase in terms:
        u = u + a * np.cos(2 * math.pi * m * xyz[axis] / g.lengths[axis] + phase)
    return u


@pytest.mark.mpi
def test_the_tail_is_the_energy_fraction_above_two_thirds_of_nyquist_on_every_axis():
    g = Grid((12, 14, 12), 1.0)       # Nyquist 6, 7, 6: the band keeps |m| <= 4, 4.67, 4
    cases = [  # (terms, expected tail): cos amplitudes a carry energy a^2 / 2
        ([(0, 1, 1.0, 0.0), (0, 5, 0.1, 0.3)], 0.01 / 1.01),
        ([(2, 2, 0.7, 0.1), (2, 5, 0.2, 0.0)], 0.04 / (0.49 + 0.04)),    # the rfft axis
        ([(1, 4, 0.5, 0.0), (1, 5, 0.5, 1.0), (2, 4, 1.0, 0.0)], 0.25 / 1.5),
        ([(0, 4, 1.0, 0.0), (1, 2, 1.0, 0.0), (2, 4, 1.0, 0.0)], 0.0),    # all inside the band
    ]
    tails = spectral_tails(g, [[g.forward(waves(g, terms, mean=0.5))] for terms, _ in cases])
    for tail, (_, want) in zip(tails, cases):
        assert tail == pytest.approx(want, rel=1e-12, abs=1e-15)
    # a vector: the components' energies add; a constant field has no fluctuation: 0
    u, v = (g.forward(waves(g, t)) for t in ([(0, 1, 1.0, 0)], [(0, 5, 1.0, 0)]))
    assert spectral_tails(g, [[u, v], [g.forward(0.3 + g.zeros())]]) == pytest.approx([0.5, 0.0])
    g.close()


def test_the_refined_grid_keeps_the_box_and_is_at_least_the_factor_finer():
    for shape, dx in (((48, 48, 56), 0.8), ((40, 40, 40), 0.8), ((56, 56, 72), 0.8), ((30, 30, 45), 1.0)):
        fdx, fn = refined(shape, dx)
        assert [n * fdx for n in fn] == pytest.approx([n * dx for n in shape], rel=1e-12)
        assert dx / fdx >= 1.5 - 1e-12 and all(isinstance(n, int) for n in fn)
    assert refined((48, 48, 56), 0.8) == (pytest.approx(0.8 * 8 / 12), [72, 72, 84])
    cdx, cn = refined((72, 72, 84), 0.8 * 8 / 12, 1 / 1.5)
    assert cn == [48, 48, 56] and cdx == pytest.approx(0.8)


def fake_sim(shape=(48, 48, 56), dx=0.8, adaptive=True):
    integ = SimpleNamespace(tol=1e-4, dt=0.05)
    sim = SimpleNamespace(grid=SimpleNamespace(shape=shape, dx=(dx,) * 3), t=16.27, step=812,
                          adaptive=adaptive, integrator=integ)
    sim.step_advice = lambda: Simulation.step_advice(sim)
    return sim


def test_the_diagnosis_blames_the_grid_only_when_the_last_good_tail_was_above_the_threshold():
    warned = []
    mon = ResolutionMonitor(output=None, threshold=1e-3, log=warned.append)
    mon.last = (16.0, {"rho": 2e-6, "p": 3.1e-2})
    text = mon.diagnose(fake_sim(), "rho")
    assert "under-resolves it" in text and "3.1e-02" in text and "t = 16 s" in text
    assert "--set grid.dx=0.533333 --set 'grid.n=[72,72,84]'" in text
    assert "suspect the step" not in text
    mon.last = (16.0, {"rho": 2e-6, "p": 4e-4})
    text = mon.diagnose(fake_sim(), "rho")
    assert "suspect the step" in text and "time.tol = 1e-05" in text
    assert "under-resolves" not in text
    assert "only when a grid at least 1.5x finer" in text       # never the model's on its own


def test_the_monitor_keeps_the_worst_tail_and_warns_once():
    rows = iter([{"t": 0.0, "tail_rho": 1e-6, "tail_p": 0.0},
                 {"t": 1.0, "tail_rho": 2e-6, "tail_p": 5e-3},
                 {"t": 2.0, "tail_rho": 2e-6, "tail_p": 8e-3},
                 {"t": 3.0, "tail_rho": 1e-6, "tail_p": 1e-4}])
    out = SimpleNamespace(latest=lambda sim: next(rows))
    warned = []
    mon = ResolutionMonitor(out, 1e-3, warned.append)
    sim = fake_sim()
    for t in (0.0, 1.0, 2.0, 3.0):
        sim.t = t
        mon(sim)
    assert len(warned) == 1 and "under-resolves p at t = 1 s" in warned[0]
    assert mon.worst == (8e-3, "p", 2.0)
    assert "ABOVE the threshold" in mon.summary() and "estimated at most 8.0e-03" in mon.summary()
    mon.seed([{"t": -1.0, "tail_rho": 0.5, "tail_p": math.nan}])     # a resume's earlier rows
    assert mon.worst == (0.5, "rho", -1.0)


def test_tail_stop_ends_the_run_at_the_first_crossing_only():
    rows = iter([{"t": 0.0, "tail_p": 1e-4}, {"t": 1.0, "tail_p": 5e-3},
                 {"t": 2.0, "tail_p": 8e-3}])
    out = SimpleNamespace(latest=lambda sim: next(rows))
    stops, said = [], []
    sim = fake_sim()
    sim.final = False
    sim.stop = lambda final=False: stops.append((sim.t, final))
    mon = ResolutionMonitor(out, 1e-3, said.append, stop=True)
    for t in (0.0, 1.0, 2.0):
        sim.t = t
        mon(sim)
    assert stops == [(1.0, True)] and mon.record()["tail_stop"] is True
    assert mon.record()["below_t"] == 0.0                # the last row within, before it
    assert "stopping at t = 1 s, before time.t_end (output.tail_stop)" in said[-1]
    off = ResolutionMonitor(SimpleNamespace(latest=lambda s: {"t": 0.0, "tail_p": 1.0}), 1e-3)
    off(sim)
    assert len(stops) == 1 and off.record()["tail_stop"] is False


def toy():
    g = Grid(8, 1.0)
    u0 = 0.5 + 0 * g.zeros()
    model = SimpleNamespace(nonlinear=lambda state, t: [g.zeros_spectral()], names=["u"])
    return SimpleNamespace(grid=g, model=model, state=[g.forward(u0)]), [(0.1, 0.0)]


def test_the_settled_stop_ends_the_run_once_the_error_bar_is_small_and_the_bar_is_honest():
    pr, lin = toy()
    sim = Simulation(pr, make_integrator("etdrk2", pr.grid, lin, 0.1), 400.0)
    a_inf, T = 0.8, 12.0
    rows = []

    class Rows:
        def __init__(self):
            self.rows = rows

        def __call__(self, sim):
            rows.append({"t": sim.t, "A": a_inf - 0.6 * math.exp(-sim.t / T)})

    ends = []
    sim.add_callback(Schedule.time(1.0), Rows(), name="observables", initial=True, final=True)
    stop = SettledStop(Rows(), 0.02, after=20.0)
    sim.add_callback(Schedule.time(5.0), stop, name="settled stop")
    sim.add_callback(None, lambda s: ends.append((s.t, s.trigger, s.final)), name="end", final=True)
    sim.run()
    t_stop, value, err, flag, _ = stop.result
    assert stop.settled and flag == "ok" and err <= 0.02
    assert sim.t == pytest.approx(t_stop) and 20.0 <= sim.t < 400.0
    assert abs(value - a_inf) <= err                  # the bar covers the true limit
    assert ends == [(sim.t, "end of run", True)]      # the end-of-run callbacks ran, once
    # before settle_after it is not tried; and off, it never stops the run
    assert "NOT settled" not in stop.summary() and "at t =" in stop.summary()
