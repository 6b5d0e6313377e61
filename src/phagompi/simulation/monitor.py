"""The resolution monitor and the stop diagnosis.

Every observables row carries each evolved field's spectral tail (``tail_<field>``: the
fraction of its fluctuation energy above 2/3 of the Nyquist wavenumber,
:func:`~phagompi.core.resolution.spectral_tails`).  :class:`ResolutionMonitor` is an action on
the rows' schedule, attached after the observables: it keeps the worst tail of the run and the
tails of the last good row, warns once (one line) when a tail crosses ``output.tail_threshold``,
and gives the loop its stop diagnosis (:meth:`ResolutionMonitor.diagnose`).

The diagnosis of a stop (a field out of its range or non-finite): when the last good row's
tail was above the threshold the grid is blamed and the 1.5x finer grid of the same box named;
when it was below, the step is suspected (a smaller time.tol or time.dt named).  A stop is the
model's only when a grid at least 1.5 times finer per axis stops at the same model time: a run
cannot see that alone, so the message says which run would show it.
"""

from __future__ import annotations

import math

from phagompi.core.resolution import TAIL_ERROR_FACTOR, TAIL_THRESHOLD, refined

__all__ = ["TAIL_THRESHOLD", "ResolutionMonitor", "grid_advice"]

#: a finer grid "stops at the same model time" when its stop is within this fraction of t
SAME_TIME = 0.05


def grid_advice(shape, dx, factor=1.5):
    """``grid.dx = 0.533333 with grid.n = [72,72,84]``: the refined grid of the same box."""
    fdx, fn = refined(shape, dx, factor)
    return f"--set grid.dx={fdx:.6g} --set 'grid.n=[{','.join(map(str, fn))}]'"


class ResolutionMonitor:
    """Action: after each observables row, the worst spectral tail so far, the last good
    row's tails, one warning line when a tail first exceeds ``threshold``.

    ``output``: the :class:`~phagompi.simulation.callbacks.ObservablesOutput` whose rows it
    reads (the row of the current step).  ``log``: where the warning goes (the run's log).
    ``stop`` (``output.tail_stop``): the first row above the threshold also ends the run, as
    t_end would (its row and end-of-run checkpoint written)."""

    def __init__(self, output, threshold, log=None, stop=False):
        self.output = output
        self.threshold = float(threshold)
        self.stop = bool(stop)
        self.stopped = False                 # True once it ended the run
        self.log = log or (lambda *a: None)
        self.worst = (0.0, None, None)       # (tail, field, t) over the rows of this run
        self.last = None                     # (t, {field: tail}) of the last good row
        self.first_above = None              # (t, field, tail) of the first row above
        self.below_t = None                  # t of the last row within the threshold before it
        self.warned = False

    def seed(self, rows):
        """Count the worst tail of a resumed run's earlier rows (``{t, tail_<field>}``; the
        finite ones: a row written before the monitor has nan)."""
        for row in rows:
            tails = self.tails(row)
            for field, tail in tails.items():
                if math.isfinite(tail) and tail > self.worst[0]:
                    self.worst = (tail, field, row["t"])
                if math.isfinite(tail) and tail > self.threshold and self.first_above is None:
                    self.first_above = (row["t"], field, tail)
                    self.warned = True
            if self.first_above is None and all(t <= self.threshold for t in tails.values()):
                self.below_t = row["t"]

    def record(self):
        """The verdict as a dict (resolution.json): threshold, worst tail, first crossing."""
        tail, field, t = self.worst
        out = {"threshold": self.threshold, "worst_tail": tail, "worst_field": field,
               "worst_t": t, "above": bool(field is not None and not tail <= self.threshold),
               "tail_stop": self.stopped}
        if self.first_above is not None:
            out["first_above_t"], out["first_above_field"], out["first_above_tail"] = \
                self.first_above
            out["below_t"] = self.below_t
        return out

    @staticmethod
    def tails(row):
        """{field: tail} of an observables row."""
        return {k[5:]: float(v) for k, v in row.items() if k.startswith("tail_")}

    def __call__(self, sim):
        row = self.output.latest(sim)
        tails = self.tails(row)
        if not tails:
            return
        field = max(tails, key=lambda f: tails[f] if math.isfinite(tails[f]) else math.inf)
        tail = tails[field]
        self.last = (sim.t, tails)
        if not tail <= self.worst[0]:
            self.worst = (tail, field, sim.t)
        if not self.warned and tail <= self.threshold:
            self.below_t = sim.t
        if not self.warned and not tail <= self.threshold:
            self.warned = True
            self.first_above = (sim.t, field, tail)
            g = sim.grid
            self.log(f"warning: the grid under-resolves {field} at t = {sim.t:g} s: its spectral "
                     f"tail {tail:.1e} is above output.tail_threshold = {self.threshold:g}, so the "
                     f"space error of A may exceed 1e-3 (calibrated); a 1.5x finer grid of the "
                     f"same box: {grid_advice(g.shape, g.dx[0])} (phagompi resume DIR with the "
                     "same two settings continues this run on it)")
            if self.stop and not sim.final:
                self.stopped = True
                self.log(f"stopping at t = {sim.t:g} s, before time.t_end (output.tail_stop): "
                         "its end-of-run checkpoint is where a finer grid goes on")
                sim.stop(final=True)

    def summary(self, sim=None):
        """One line for the run's summary: the worst tail, the space-error estimate of A it
        gives by the calibration (at most TAIL_ERROR_FACTOR x the tail), and beside it the
        time error the integrator controls (``sim``: the finished simulation)."""
        tail, field, t = self.worst
        if field is None:
            return "resolution: no observables row"
        est = TAIL_ERROR_FACTOR * tail
        verdict = (f"space error of A estimated at most {est:.1e} (calibrated: "
                   f"{TAIL_ERROR_FACTOR:g} x the tail, docs/convergence.md)")
        if not tail <= self.threshold:
            verdict += ", ABOVE the threshold: refine the grid"
        time = ""
        if sim is not None:
            time = ("; time: each step's error within time.tol = "
                    f"{sim.integrator.tol:g}" if sim.adaptive else
                    f"; time: fixed time.dt = {sim.integrator.dt:g} s (its error not estimated)")
        return (f"resolution: worst spectral tail {tail:.1e} ({field}, t = {t:g} s), threshold "
                f"{self.threshold:g}: {verdict}{time}")

    def diagnose(self, sim, field):
        """The advice of a stop of ``field`` at the current step (the loop's diagnosis hook)."""
        g = sim.grid
        finer = grid_advice(g.shape, g.dx[0])
        model = (f"a stop is the model's only when a grid at least 1.5x finer per axis "
                 f"({finer}) stops at the same model time")
        if self.last is None:
            return f"no observables row before the stop (no tail known); {model}"
        t_row, tails = self.last
        worst = max(tails, key=lambda f: tails[f] if math.isfinite(tails[f]) else math.inf)
        where = ", ".join(f"{f} {v:.1e}" for f, v in tails.items())
        if not tails[worst] <= self.threshold:
            return (f"the spectral tail at the last good row (t = {t_row:g} s) was {where}, "
                    f"above output.tail_threshold = {self.threshold:g} ({worst}): the grid "
                    f"under-resolves it; refine the grid: {finer} (phagompi resume DIR with "
                    f"these settings goes on from the last good checkpoint); the other suspect "
                    f"is the step ({sim.step_advice()}); {model}")
        return (f"the spectral tail at the last good row (t = {t_row:g} s) was {where}, within "
                f"output.tail_threshold = {self.threshold:g}: the grid resolved the fields "
                f"there, so suspect the step first ({sim.step_advice()}); {model}")
