"""``hybrid``: the controlled explicit scheme while accuracy limits its step, the linearly
implicit one from when stability does.

A run of the model has two phases (docs/benchmarks.md, "`hybrid`"): early, the solution
changes fast and the step is limited by accuracy, where ETDRK2 (``adaptive``, the linear part
exact) is the more accurate per step; late, the step of any explicit scheme sits at the
stability limit of the stiff pointwise terms, where SBDF2 with the drift implicit (``sbdf2``)
takes steps several times longer at the same tol.  :class:`Hybrid` steps with the first until
its controller shows the limit, then with the second:

* **The switch.**  A controlled step limited by accuracy is seldom rejected (the controller's
  safety factor 0.9); one at its stability limit is rejected again and again (the estimate
  jumps where the step crosses the limit).  After ``rejections`` rejected trials of the first
  scheme within its last ``window`` trials, the next accepted step switches: the right-hand side
  is asked for its implicit part (``split(True)``), and the second scheme starts from the two
  states of that step (its :meth:`restore` of the state before: second order at once, no
  Euler start), with the first's proposed step (at most ``max_ratio`` times the last).
* **Back.**  A solve of the second that does not converge (it rejects the step, halved), or
  the same count of rejections of the second's trials (the switch did not lift the limit: with
  the explicit volume constraint, whose stiffness the second keeps explicit, it does not),
  hands the run back to the first for good (``split(False)``).
* **The second's tol** is the first's times ``SECOND_TOL`` (1/5): at the same estimate (both
  h^2/2 u'') SBDF2's error is the larger (that ETDRK2's exact linear part is why is a reading,
  not tested); measured on the
  Fig. 2 run's first 25 s, ``sbdf2`` at tol 1e-4 makes 2.6x the default's error in A and 9x in
  P, at 2e-5 0.5x and 1.8x; with it the hybrid's largest errors are the default's on the
  scenes tried (docs/benchmarks.md, "`hybrid`").
* Both keep their own controller state; ``dt_next``, ``accepted``, ``rejected`` and the rest
  are the active scheme's (counts: both added).  :meth:`checkpoint_attrs` and
  :meth:`take_attrs` carry the phase and the trials counted, so a restart switches where the
  uninterrupted run does (bit for bit).

The class knows neither geometry nor biology: it is given the two integrators (built on the
same grid and linear part, the second's tol ``SECOND_TOL`` times the first's) and ``split``,
a callable that makes the right-hand side leave out its implicit part (True) or keep it
(False).
"""

from __future__ import annotations

import json

REJECTIONS = 3     # rejected trials of the explicit scheme ...
WINDOW = 100       # ... within this many of its last trials: its step is at its stability limit


class Hybrid:
    """``first`` (explicit, controlled) until its step sits at its stability limit, then
    ``second`` (with an implicit part: :class:`~phagompi.core.sbdf2.SBDF2`); see the module."""

    name = "hybrid"
    adaptive = True
    tabulate = True           # the first's factors from the k^2 table
    # ``arrays`` and ``real_arrays`` (what the memory estimate counts) are the two schemes'
    # larger: set where both are known (:mod:`phagompi.core.timesteppers`)
    PHASES = ("explicit", "implicit")
    SECOND_TOL = 0.2          # the second's tol / the first's (module docstring)

    def __init__(self, first, second, split, rejections=REJECTIONS, window=WINDOW):
        self.first, self.second, self.split = first, second, split
        self.rejections, self.window = int(rejections), int(window)
        self.phase = "explicit"
        self.trials = 0           # the active scheme's trials since it took over
        self.recent = []          # the trials (numbers) of its rejections in the window
        self.final = False        # handed back (a failed solve, or the second at its limit): for good
        self.switches = []        # (t, phase) of each switch
        self.grid, self.linear = first.grid, first.linear
        self.tol, self.dt_max, self.dt_min = first.tol, first.dt_max, first.dt_min
        split(False)

    # ------------------------------------------------------------------ the active scheme
    @property
    def active(self):
        return self.second if self.phase == "implicit" else self.first

    @property
    def implicit(self):
        """True while the right-hand side leaves out its implicit part (the second's phase)."""
        return self.phase == "implicit"

    @property
    def max_ratio(self):
        return self.second.max_ratio if self.phase == "implicit" else None

    @property
    def dt(self):
        return self.active.dt

    @property
    def dt_next(self):
        return self.active.dt_next

    @dt_next.setter
    def dt_next(self, value):
        if self.phase == "implicit" and self.second.h_old is not None:
            value = min(value, self.second.max_ratio * self.second.h_old)
        self.active.dt_next = value

    @property
    def stages(self):
        return self.active.stages

    @property
    def accepted(self):
        return self.first.accepted + self.second.accepted

    @property
    def rejected(self):
        return self.first.rejected + self.second.rejected

    @property
    def products(self):
        return self.second.products

    @property
    def failed_solves(self):
        return self.second.failed_solves

    # ------------------------------------------------------------------ stepping
    def step(self, state, t, nonlinear, dt=None):
        """One trial step of the active scheme (a StepResult); switches after it where due."""
        if self.phase == "implicit":
            failed = self.second.failed_solves
            res = self.second.step(state, t, nonlinear, dt)
            if self.second.failed_solves > failed or self._at_limit(res):
                self._to_explicit(t)
            return res
        res = self.first.step(state, t, nonlinear, dt)
        if self._at_limit(res) and res.accepted and not self.final:
            self._to_implicit(state, t, self.first.dt, nonlinear)
        return res

    def _at_limit(self, res):
        """Count the active scheme's trial: True once ``rejections`` of its last ``window``
        trials were rejected (its step at a stability limit)."""
        self.trials += 1
        if not res.accepted:
            self.recent.append(self.trials)
        self.recent = [n for n in self.recent if n > self.trials - self.window]
        return len(self.recent) >= self.rejections

    def _to_implicit(self, state_old, t_old, h, nonlinear):
        self.trials, self.recent = 0, []
        self.restore(state_old, t_old, h, nonlinear)
        self.second.dt_next = min(self.first.dt_next, self.second.max_ratio * h)
        self.switches.append((t_old + h, self.phase))

    def _to_explicit(self, t):
        self.phase, self.final = "explicit", True
        self.split(False)
        self.first.dt_next = self.second.dt_next
        self.trials, self.recent = 0, []
        self.switches.append((t, self.phase))

    def reset(self):
        """A body appeared: the second forgets its step before (the first keeps nothing)."""
        self.second.reset()

    # ------------------------------------------------------------------ restarts
    def history(self):
        return self.second.history() if self.phase == "implicit" else None

    def restore(self, state_old, t_old, h_old, nonlinear):
        """The second's step before (a restart in its phase: :meth:`take_attrs` first)."""
        self.phase = "implicit"
        self.split(True)
        self.second.restore(state_old, t_old, h_old, nonlinear)

    def checkpoint_attrs(self):
        """What a checkpoint keeps of the switch (scalars and one JSON text)."""
        return {"hybrid_phase": self.phase, "hybrid_final": int(self.final),
                "hybrid_trials": self.trials, "hybrid_recent": json.dumps(self.recent),
                "hybrid_switches": json.dumps(self.switches)}

    def take_attrs(self, header):
        """Take up :meth:`checkpoint_attrs`' values (a checkpoint without them: the start)."""
        if "hybrid_phase" not in header:
            return
        phase = str(header["hybrid_phase"])
        if phase not in self.PHASES:
            raise ValueError(f"hybrid_phase = {phase!r}: one of {', '.join(self.PHASES)}")
        self.final = bool(int(header["hybrid_final"]))
        self.trials = int(header["hybrid_trials"])
        self.recent = [int(n) for n in json.loads(header["hybrid_recent"])]
        self.switches = [(float(t), str(p)) for t, p in json.loads(header["hybrid_switches"])]
        self.phase = phase
        self.split(phase == "implicit")

    def describe(self):
        """``adaptive to t = 24.64 s, then sbdf2`` (the phases so far)."""
        names = {"explicit": self.first.name, "implicit": self.second.name}
        text = names["explicit"]
        for t, phase in self.switches:
            text += f" to t = {t:.6g} s, then {names[phase]}"
        return text
