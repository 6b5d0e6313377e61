"""When a callback of the time loop fires: one :class:`Schedule` type, four kinds.

* ``Schedule.steps(N)``: after every N-th step (Oceananigans' ``IterationInterval``);
* ``Schedule.time(T)``: every T of model time (``TimeInterval``).  With a fixed dt, T must be a
  multiple of dt and the schedule fires at the step whose time hits ``k T``; with adaptive
  steps, the steps land exactly on ``k T`` (unless ``land=False``: then it fires at the first
  step at or past each ``k T``);
* ``Schedule.wall(W)``: every W minutes of wall time since it last fired, decided collectively
  (every rank acts on the first rank whose clock is due, one reduction per step);
* ``Schedule.times([t1, t2, ...])``: at the first step at or past each listed time
  (``SpecifiedTimes``); adaptive steps land on them; no multiple of dt is required.

A schedule is bound to one simulation (:meth:`Schedule.bind`), where the fixed-dt check is
made; :meth:`Simulation.add_callback` binds a copy, so one Schedule object may be reused.
"""

from __future__ import annotations

import copy
import math
import time as _time

from phagompi.setup.scene import SceneError

TIMES_TOL = 1e-12    # s: a listed time counts as reached this close below it


class ScheduleError(SceneError):
    """A schedule that does not fit the run (one line, names the key)."""


def stride(every, dt, key="the interval"):
    """Steps of ``dt`` in ``every``; refused unless ``every`` is a multiple of ``dt``."""
    n = int(round(every / dt))
    if n < 1 or abs(n * dt - every) > 1e-9 * max(1.0, every):
        raise ScheduleError(f"{key} = {every:g}: must be a multiple of time.dt = {dt:g}")
    return n


def next_multiple(t, every):
    """The first multiple of ``every`` after ``t`` (a multiple within 1e-9 of t counts as t)."""
    return every * (int(t / every + 1e-9) + 1)


class Schedule:
    """Every N steps, every T of model time, every W minutes of wall time, or at given times."""

    def __init__(self, kind, value, key=None, land=True):
        if kind not in ("steps", "time", "wall", "times"):
            raise ValueError(f"schedule kind {kind!r}: steps, time, wall or times")
        self.kind, self.key, self.land = kind, key or f"the {kind} interval", land
        if kind == "times":
            self.value = sorted(float(v) for v in value)
        else:
            self.value = float(value) if kind != "steps" else int(value)
            if not self.value > 0:
                raise ScheduleError(f"{self.key} = {value}: must be > 0")
        self._stride = None
        self._last_wall = None
        self._next_index = 0
        self.wall_due = False

    @classmethod
    def steps(cls, n, key=None):
        return cls("steps", n, key)

    @classmethod
    def time(cls, every, key=None, land=True):
        return cls("time", every, key, land)

    @classmethod
    def wall(cls, minutes, key=None):
        return cls("wall", minutes, key)

    @classmethod
    def times(cls, values, key=None):
        return cls("times", values, key)

    def __repr__(self):
        return f"Schedule.{self.kind}({self.value!r})"

    def bind(self, sim):
        """A copy of this schedule, checked against and set up for ``sim``."""
        s = copy.copy(self)
        if s.kind == "time" and not sim.adaptive:
            s._stride = stride(s.value, sim.integrator.dt, s.key)
        if s.kind == "times":
            s._next_index = 0
        s._last_wall = _time.perf_counter()
        return s

    # ------------------------------------------------------------------ asked by the loop
    def start_wall_clock(self, t0):
        """The wall-time interval counts from ``t0`` (``time.perf_counter``: the run's start)."""
        self._last_wall = t0

    def next_time(self, t, eps):
        """The next model time after ``t`` an adaptive step must land on (inf: none)."""
        if self.kind == "time" and self.land:
            return next_multiple(t, self.value)
        if self.kind == "times":
            return next((v for v in self.value if v > t + eps), math.inf)
        return math.inf

    def wall_clock_due(self):
        """This rank's clock says due (the loop combines it over the ranks)."""
        return self.kind == "wall" and _time.perf_counter() - self._last_wall >= 60.0 * self.value

    def due(self, sim):
        """Due after the step that brought ``sim`` from ``sim.t_previous`` to ``sim.t``."""
        if self.kind == "steps":
            return sim.step % self.value == 0
        if self.kind == "time":
            if self._stride is not None:
                return sim.step % self._stride == 0
            return sim.t >= next_multiple(sim.t_previous, self.value) - sim.eps
        if self.kind == "wall":
            return self.wall_due
        return (self._next_index < len(self.value)
                and self.value[self._next_index] <= sim.t + TIMES_TOL)

    def fired(self, sim):
        """The action of this schedule ran at ``sim.t`` (whatever the reason)."""
        if self.kind == "wall":
            self._last_wall = _time.perf_counter()
            self.wall_due = False
        elif self.kind == "times":
            while (self._next_index < len(self.value)
                   and self.value[self._next_index] <= sim.t + TIMES_TOL):
                self._next_index += 1
