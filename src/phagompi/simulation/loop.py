"""The time loop: a :class:`Simulation` advances a problem to ``t_end`` and calls (schedule,
action) callbacks; it knows neither the physics nor the outputs.

Usage::

    sim = Simulation(problem, integrator, t_end, log=print)
    sim.add_callback(Schedule.steps(1), check_finite, name="finite check")
    sim.add_callback(Schedule.time(0.5, key="time.output_every"), writer, name="observables",
                     initial=True, final=True)
    sim.run()

``problem`` holds ``state`` (the spectral fields, replaced after every step), ``model``
(``nonlinear(state, t)``, the right-hand side N) and ``grid`` (its ``comm``).  With a fixed dt
the step count sets the time (``t = step dt``, so scheduled times are exact multiples; t_end
must be a multiple of dt); with an adaptive integrator the steps land exactly on every time a
callback's schedule names (outputs, snapshots, checkpoints, particle appear times) and on
t_end (a multistep integrator, one with a ``max_ratio``, in equal steps to each such time, its
controller's proposals kept); a rejected step is retried with the
integrator's smaller ``dt_next`` and recorded (one line in the log's record only, see
:class:`Simulation`; the progress line counts them).

An action is a callable ``action(sim)``.  After each step the loop fires, in the order they
were added, every after-step callback whose schedule is due; an action attached with several
schedules runs once per step.  ``sim.trigger`` tells the action why it runs: the callback's
name, ``"initial"``, ``"end of run"`` or ``"signal SIGTERM"``.  Callbacks with
``callsite="before_step"`` are checked before every step instead (and at the start, also of a
resumed run).  ``initial=True``: also at the start of a fresh run (step 0); ``final=True``:
also after the last step even off its schedule; ``on_signal=True``: also when a signal stops
the run.  A signal (``signals``, see :mod:`phagompi.simulation.signals`) and the wall-clock
schedules are decided collectively after each step, in one reduction, so that no rank leaves
the loop alone; after a signal the loop fires the on-signal callbacks and raises
:class:`Interrupted`.  An action may raise :class:`Unstable` (``sim.unstable(field, what)``
writes the message, with the diagnosis of :attr:`Simulation.diagnosis` where one is set) or call :meth:`Simulation.stop`.  At the end (normal, interrupted or
unstable) every action with a ``close()`` method is closed.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable

from phagompi.core.comm import max_each
from phagompi.simulation.schedules import Schedule, ScheduleError, stride


class Unstable(RuntimeError):
    """The run blew up; the message names the time, the step, the field and a smaller dt."""


class Interrupted(RuntimeError):
    """A signal (SIGTERM, SIGINT, SIGUSR1) stopped the run after its on-signal callbacks."""


@dataclass
class Callback:
    schedule: Schedule | None        # None: only at its initial / final / signal moments
    action: Callable[[Any], Any]
    name: str
    callsite: str = "after_step"     # or "before_step"
    initial: bool = False
    final: bool = False
    on_signal: bool = False


class Simulation:
    """Advance ``problem.state`` with ``integrator`` from ``(t0, step0)`` to ``t_end``.

    ``log`` is a callable taking one string (rank 0 prints; default silent); where it has a
    ``quiet`` method, that takes the lines kept for the record only (run.log: each rejected
    adaptive step), which a plain callable does not get.  ``signals`` an object with
    ``seen()`` (a signal number or 0) and ``name(signum)``, or None.
    Read-only for callbacks: ``t``, ``t_previous``, ``step``, ``t_end``, ``adaptive``,
    ``steps_total`` (fixed dt), ``rhs_evaluations``, ``rejections``, ``eps`` (the time
    tolerance), ``wall_start`` and ``step_start`` (where this run began), ``trigger`` (why
    the running action fires) and ``final`` (True during the callbacks of the last step).
    """

    CALLSITES = ("after_step", "before_step")

    def __init__(self, problem, integrator, t_end, *, log=None, signals=None, t0=0.0, step0=0):
        self.problem, self.integrator = problem, integrator
        self.grid = problem.grid
        self.t_end = float(t_end)
        self.adaptive = bool(getattr(integrator, "adaptive", False))
        self.log = log or (lambda *a: None)
        self.record = getattr(log, "quiet", None) or (lambda *a: None)
        self.signals = signals
        self.t, self.t_previous, self.step = float(t0), float(t0), int(step0)
        self.eps = 1e-9 * max(1.0, self.t_end)
        self.steps_total = None if self.adaptive else stride(self.t_end, integrator.dt, "time.t_end")
        if self.steps_total is None and self.t_end <= 0:
            raise ScheduleError(f"time.t_end = {t_end:g}: must be > 0")
        self.rhs_evaluations = 0
        self.rejections = 0
        self.trigger = None
        self.final = False
        #: the stop diagnosis: a callable ``(sim, field) -> str`` or None (see :meth:`unstable`)
        self.diagnosis = None
        self.wall_start = self.step_start = None
        self._callbacks = []
        self._running = False
        self._stop_final = False

    # ------------------------------------------------------------------ building
    def add_callback(self, schedule, action, name=None, *, callsite="after_step", initial=False,
                     final=False, on_signal=False):
        """Attach ``action(sim)`` on ``schedule`` (a :class:`Schedule`, or None for only the
        initial/final/signal moments).  Returns the bound :class:`Callback`."""
        if callsite not in self.CALLSITES:
            raise ValueError(f"callsite {callsite!r}: one of {', '.join(self.CALLSITES)}")
        bound = schedule.bind(self) if schedule is not None else None
        cb = Callback(bound, action, name or getattr(action, "__name__", type(action).__name__),
                      callsite, initial, final, on_signal)
        self._callbacks.append(cb)
        return cb

    def callback(self, name):
        """The action attached under ``name``."""
        for cb in self._callbacks:
            if cb.name == name:
                return cb.action
        raise KeyError(name)

    def stop(self, final=False):
        """End the run after the callbacks of the current step; with ``final`` this step is the
        run's last as t_end's would be: the callbacks attached with ``final=True`` that did not
        run at it then run (their trigger ``"end of run"``), and ``final`` reads True."""
        self._running = False
        self._stop_final = bool(final)

    def unstable(self, field, what):
        """The :class:`Unstable` error for ``field`` (``what``: what is wrong, and where), with
        the advice of :attr:`diagnosis` where the run has one (a callable ``(sim, field) ->
        str``: the resolution monitor's), else the step's advice and the rule that tells the
        grid's and the step's limits from the model's own blow-up."""
        head = f"unstable at t = {self.t:g} s (step {self.step}): {field}: {what}; "
        if self.diagnosis is not None:
            return Unstable(head + self.diagnosis(self, field))
        return Unstable(head + self.step_advice() + "; a stop is the model's only when a grid "
                        "at least 1.5x finer per axis stops at the same model time")

    def step_advice(self):
        """``lower time.tol (now 1e-4), try time.tol = 1e-5`` (or time.dt for a fixed step)."""
        if self.adaptive:
            tol = self.integrator.tol
            return f"lower time.tol (now {tol:g}), try time.tol = {tol / 10:g}"
        dt = self.integrator.dt
        return f"time.dt = {dt:g} may be too large, try time.dt = {dt / 4:g}"

    # ------------------------------------------------------------------ running
    def done(self):
        if self.adaptive:
            return self.t >= self.t_end - self.eps
        return self.step >= self.steps_total

    def run(self):
        """Run to t_end (or to :meth:`stop`); returns this simulation."""
        nonlinear = self._counted(self.problem.model.nonlinear)
        self.wall_start, self.step_start = time.perf_counter(), self.step
        for cb in self._callbacks:
            if cb.schedule is not None:
                cb.schedule.start_wall_clock(self.wall_start)
        self._running = True
        try:
            self._fire_before()
            if self.step == 0:
                self._fire([(cb, "initial") for cb in self._after() if cb.initial])
            while self._running and not self.done():
                self._take_step(nonlinear)
                self.final = self.done()
                signal_seen = self._decide()
                ran = self._fire([(cb, cb.name if on else "end of run") for cb in self._after()
                                  for on in [cb.schedule is not None and cb.schedule.due(self)]
                                  if on or (self.final and cb.final)])
                if not self._running and self._stop_final and not self.final:
                    self.final = True        # stopped for good here: this step ends the run
                    ran = self._fire([(cb, "end of run") for cb in self._after() if cb.final],
                                     skip=ran)
                if signal_seen:
                    why = "signal " + self.signals.name(signal_seen)
                    self._fire([(cb, why) for cb in self._after() if cb.on_signal], skip=ran)
                    raise Interrupted(f"stopped by {self.signals.name(signal_seen)} at "
                                      f"t = {self.t:g} s (step {self.step})")
                if self._running and not self.final:
                    self._fire_before()
        finally:
            self._running = False
            self._close()
        return self

    def _after(self):
        return [cb for cb in self._callbacks if cb.callsite == "after_step"]

    def _fire_before(self):
        self._fire([(cb, cb.name) for cb in self._callbacks if cb.callsite == "before_step"
                    and cb.schedule is not None and cb.schedule.due(self)])

    def _fire(self, pairs, skip=()):
        """Run the action of each (callback, trigger) once (an action due through several
        callbacks runs for the first); every schedule of an action that ran is told so.
        Returns the ids of the actions run."""
        ran = set(skip)
        for cb, trigger in pairs:
            if id(cb.action) in ran:
                continue
            ran.add(id(cb.action))
            self.trigger = trigger
            cb.action(self)
            for other in self._callbacks:
                if other.action is cb.action and other.schedule is not None:
                    other.schedule.fired(self)
        self.trigger = None
        return ran

    def _decide(self):
        """One reduction per step for every collective decision: a signal seen by any rank,
        and each wall-clock schedule due on any rank.  Returns the signal (0: none)."""
        walls = [cb.schedule for cb in self._callbacks
                 if cb.schedule is not None and cb.schedule.kind == "wall"]
        if self.signals is None and not walls:
            return 0
        local = (self.signals.seen() if self.signals is not None else 0,
                 *(int(s.wall_clock_due()) for s in walls))
        agreed = self.grid.comm.allreduce(local, op=max_each)
        for s, due in zip(walls, agreed[1:]):
            s.wall_due = bool(due)
        return agreed[0]

    def _take_step(self, nonlinear):
        pr, integ = self.problem, self.integrator
        self.t_previous = self.t
        if not self.adaptive:
            pr.state = integ.step(pr.state, self.t, nonlinear).state
            self.step += 1
            self.t = self.step * integ.dt
            return
        t_event = min([self.t_end] + [cb.schedule.next_time(self.t, self.eps)
                                      for cb in self._callbacks if cb.schedule is not None])
        ratio = getattr(integ, "max_ratio", None)
        while True:
            dt_try = integ.dt_next
            dt = min(dt_try, t_event - self.t)
            if ratio is not None and dt < t_event - self.t:
                # a multistep scheme: equal steps to the event, not a short last one (the
                # step ratio of its next step must stay below its max_ratio)
                dt = (t_event - self.t) / math.ceil((t_event - self.t) / dt_try)
            new, err, ok = integ.step(pr.state, self.t, nonlinear, dt)
            if ok:
                if dt < dt_try and ratio is None:
                    # a step shortened to land on an event says little about the next one
                    # (a multistep scheme's equal steps do: its controller's proposal stands)
                    integ.dt_next = dt_try
                break
            self.rejections += 1
            self.record(f"rejected step at t = {self.t:.6g} s: dt = {dt:.3g} s, error {err:.3g} "
                     f"> time.tol; retrying with dt = {integ.dt_next:.3g} s")
            if integ.dt_next < integ.dt_min:
                raise self.unstable("the step", f"the adaptive step fell below time.dt_min = "
                                    f"{integ.dt_min:g} s (error {err:.3g})")
        pr.state = new
        self.step += 1
        self.t = t_event if abs(self.t + dt - t_event) <= self.eps else self.t + dt

    def _close(self):
        closed = set()
        for cb in self._callbacks:
            close = getattr(cb.action, "close", None)
            if close is not None and id(cb.action) not in closed:
                closed.add(id(cb.action))
                close()

    def _counted(self, f):
        def wrapped(state, t):
            self.rhs_evaluations += 1
            return f(state, t)
        return wrapped
