"""The ``hybrid`` scheme (issue 24 item 3): when it switches (fake schemes whose rejections are
given), that it is ``adaptive`` bit for bit until its switch and takes fewer steps after it,
and restarts bit for bit on either side of the switch."""

import csv
import re

import numpy as np
import pytest
from mpi4py import MPI

from phagompi.core.hybrid import Hybrid
from phagompi.core.stepping import StepResult
from phagompi.runs.resume import resume_run
from phagompi.runs.run import run_scene
from test_checkpoint import final_state, shared_tmp


class Fake:
    """A scheme that rejects the trials numbered in ``reject`` (from 1), steps of 0.1."""

    name, max_ratio, stages = "fake", 2.0, 1

    def __init__(self, reject=(), fail=()):
        self.reject, self.fail = set(reject), set(fail)
        self.grid = self.linear = None
        self.tol, self.dt_max, self.dt_min = 1e-4, 1.0, 1e-8
        self.dt = self.dt_next = 0.1
        self.trials = self.accepted = self.rejected = self.products = self.failed_solves = 0
        self.h_old, self.restored, self.resets = None, None, 0

    def step(self, state, t, nonlinear, dt=None):
        self.trials += 1
        self.dt = 0.1 if dt is None else dt
        if self.trials in self.fail:
            self.failed_solves += 1
            return StepResult(state, np.inf, False)
        if self.trials in self.reject:
            self.rejected += 1
            return StepResult(state, 2e-4, False)
        self.accepted += 1
        self.h_old = self.dt
        return StepResult(state + 1, 1e-5, True)

    def restore(self, state_old, t_old, h_old, nonlinear):
        self.restored, self.h_old = (state_old, t_old, h_old), h_old

    def reset(self):
        self.resets += 1


def drive(hybrid, trials):
    state, t, log = 0, 0.0, []
    for _ in range(trials):
        r = hybrid.step(state, t, None)
        if r.accepted:
            state, t = r.state, t + hybrid.dt
        log.append(hybrid.phase)
    return state, log


def test_it_switches_after_three_rejections_within_its_window_and_back_for_good():
    splits = []
    # rejections at trials 5, 150, 160 (5 has left the window of 100 by then), 170: the switch
    # after the next accepted trial, 171
    first, second = Fake(reject=(5, 150, 160, 170)), Fake(fail=(3,))
    h = Hybrid(first, second, splits.append)
    first.dt_next = 0.5           # what the first proposes at the switch: more than 2 x 0.1
    state, log = drive(h, 172)
    assert log[:170] == ["explicit"] * 170 and log[170:] == ["implicit"] * 2
    assert splits == [False, True]
    # the step before the switch (the second has taken one step since): its state, time, step
    assert second.restored == (state - 2, pytest.approx(0.1 * (state - 2)), 0.1)
    assert second.dt_next == pytest.approx(0.2)        # at most max_ratio x the last step
    assert h.dt_next == pytest.approx(0.2) and h.max_ratio == 2.0 and h.implicit
    h.dt_next = 5.0                                     # what the loop may set: clamped too
    assert second.dt_next == pytest.approx(0.2)
    h.reset()
    assert second.resets == 1
    # the second's solve fails at its third trial: back to the first, which then rejects again
    # three times without a second switch
    first.reject |= {first.trials + k for k in (1, 2, 3)}
    _, log = drive(h, 10)
    assert log[1] == "explicit" and h.final and splits == [False, True, False]
    assert set(log[1:]) == {"explicit"} and h.describe() == (
        f"fake to t = {h.switches[0][0]:.6g} s, then fake to t = {h.switches[1][0]:.6g} s, "
        "then fake")
    # a checkpoint's attributes give the same switch state (a restart switches where it would)
    again = Hybrid(Fake(), Fake(), splits.append)
    again.take_attrs(h.checkpoint_attrs())
    assert (again.phase, again.final, again.trials, again.recent, again.switches) == \
        (h.phase, h.final, h.trials, h.recent, h.switches)
    with pytest.raises(ValueError, match="hybrid_phase"):
        again.take_attrs(dict(h.checkpoint_attrs(), hybrid_phase="both"))


def test_a_second_scheme_at_its_own_limit_hands_back_for_good():
    # the switch did not lift the limit (the explicit volume constraint: sbdf2 keeps it
    # explicit): three rejections of the second's trials within its window hand the run back
    splits = []
    h = Hybrid(Fake(reject=(2, 3, 4)), Fake(reject=(10, 40, 60)), splits.append)
    _, log = drive(h, 70)
    assert log.index("implicit") == 4 and log.index("explicit", 5) == 4 + 60
    assert h.final and splits == [False, True, False] and set(log[65:]) == {"explicit"}


def test_spread_rejections_do_not_switch():
    h = Hybrid(Fake(reject=(10, 120, 230, 340)), Fake(), lambda on: None)
    _, log = drive(h, 400)
    assert set(log) == {"explicit"}


# the demo at its own grid (dx 0.8): adaptive rejects at 10.3, 13.0 and 14.1 s (the step at
# its stability limit, about 0.13 s), so the hybrid switches at 14.27 s
DEMO = ["numerics.reference=none", "time.progress_every=100", "output.checkpoint_every=1",
        "output.checkpoint_wall=0"]


def rows(directory):
    return list(csv.DictReader(open(directory / "observables.csv")))


def switch_time(directory):
    done = (directory / "run.log").read_text()
    return float(re.search(r"adaptive to t = ([0-9.]+) s, then sbdf2", done).group(1))


def test_hybrid_is_adaptive_until_its_switch_then_takes_longer_steps(tmp_path):
    if MPI.COMM_WORLD.size > 1:
        pytest.skip("one rank")
    for scheme in ("adaptive", "hybrid"):
        assert run_scene("demo", DEMO + [f"time.scheme={scheme}", "time.t_end=30",
                                         "time.output_every=1"],
                         tmp_path / scheme) == 0
    ts = switch_time(tmp_path / "hybrid")
    assert 5.0 < ts < 17.0
    a, h = rows(tmp_path / "adaptive"), rows(tmp_path / "hybrid")
    assert [r["t"] for r in a] == [r["t"] for r in h]
    before = [(x, y) for x, y in zip(a, h) if float(x["t"]) <= ts]
    after = [(x, y) for x, y in zip(a, h) if float(x["t"]) > ts + 1]
    assert len(before) >= 10 and len(after) >= 4
    assert all(x == y for x, y in before)                 # the same bits, every column
    assert any(x["overlap"] != y["overlap"] for x, y in after)   # a comparison that can differ
    for x, y in after:                                    # and the two within their tol
        assert abs(float(x["overlap"]) - float(y["overlap"])) < 1e-3 * float(x["overlap"])
    def steps_after(rs):
        later = [int(r["step"]) for r in rs if float(r["t"]) > ts]
        return later[-1] - later[0]
    # sbdf2 at tol / 5 where adaptive sits at its stability limit: measured 82 against 119
    assert steps_after(h) < 0.8 * steps_after(a), (steps_after(h), steps_after(a))


@pytest.mark.mpi
def test_hybrid_restarts_bit_for_bit_before_and_after_its_switch(tmp_path_factory):
    # 12 s: one rejection in the window, not yet switched (a resume that forgot it would switch
    # at the next three); 16 s: switched, sbdf2's step before in the checkpoint
    comm = MPI.COMM_WORLD
    base = shared_tmp(tmp_path_factory, "hybrid-bitwise")
    scene = DEMO + ["time.scheme=hybrid"]
    assert run_scene("demo", scene + ["time.t_end=18"], base / "whole") == 0
    for cut in (12, 16):
        assert run_scene("demo", scene + [f"time.t_end={cut}"], base / f"at{cut}") == 0
        comm.Barrier()
        assert resume_run(base / f"at{cut}", ["time.t_end=18"]) == 0
        comm.Barrier()
    a, ha = final_state(base / "whole")
    assert ha["hybrid_phase"] == "implicit"
    for cut in (12, 16):
        b, hb = final_state(base / f"at{cut}")
        for k in a:
            assert np.array_equal(a[k], b[k]), (cut, k)
        assert rows(base / "whole") == rows(base / f"at{cut}")
        assert switch_time(base / f"at{cut}") == switch_time(base / "whole")
        assert hb["step"] == ha["step"] and hb["dt_next"] == ha["dt_next"]
