"""The actions a run directory's run attaches besides the standard ones: the progress line and
the checkpointer (:mod:`phagompi.simulation.callbacks` holds the others)."""

from __future__ import annotations

import json
import math
import time

from phagompi.analysis.extrapolate import final_engulfment
from phagompi.io.checkpoint import write_checkpoint


def a_text(row):
    """``A = 0.1234`` where A is defined, else the overlap (no reference: A_full unknown)."""
    if math.isfinite(row["A"]):
        return f"A = {row['A']:.4f}"
    return f"overlap = {row['overlap']:.4g} um^3 (A: no reference)"


def tail_text(row):
    """``tail 3.1e-04 (p)``: the worst field's spectral tail (the resolution monitor)."""
    tails = {k[5:]: v for k, v in row.items() if k.startswith("tail_")}
    if not tails:
        return ""
    field = max(tails, key=lambda f: tails[f] if math.isfinite(tails[f]) else math.inf)
    return f"tail {tails[field]:.1e} ({field})"


class Progress:
    """Action: one progress line from the current observables row: t, A (or the overlap), P,
    V, the step rate and the ETA (fixed dt) or dt and the rejections (adaptive)."""

    def __init__(self, output):
        self.output = output

    def __call__(self, sim):
        row = self.output.latest(sim)
        el = time.perf_counter() - sim.wall_start
        rate = (sim.step - sim.step_start) / el if el > 0 else float("nan")
        head = (f"t = {sim.t:8.3f} s  {a_text(row)}  P = {row['P']:.4f}  V = {row['volume']:.1f}  "
                f"{tail_text(row)}  ")
        if sim.adaptive:
            sim.log(head + f"dt = {sim.integrator.dt_next:.3g}  {rate:6.1f} steps/s  "
                           f"{sim.rejections} rejected")
        else:
            eta = (sim.steps_total - sim.step) / rate if rate > 0 else float("nan")
            sim.log(head + f"{rate:6.1f} steps/s  ETA {eta:6.0f} s")


class Checkpointer:
    """Action: a checkpoint of the run in the run directory ``rundir`` (see
    :mod:`phagompi.io.checkpoint`), with what a resume needs besides the fields: A_full (and its
    estimated error), the rows of the observables to keep, the snapshot count, the step-size
    controller's next dt and a two-step scheme's step before."""

    def __init__(self, rundir, keep, full, output, snapshots, errors=None):
        self.rundir, self.keep, self.full, self.errors = rundir, keep, full, errors or {}
        self.output, self.snapshots = output, snapshots
        self.written = 0

    def __call__(self, sim):
        self.written += 1
        extra = {"a_full": json.dumps({str(k): v for k, v in self.full.items()}),
                 "a_full_error": json.dumps({str(k): v for k, v in self.errors.items()}),
                 "snapshots": self.snapshots.index if self.snapshots is not None else 0}
        if sim.adaptive:
            extra["dt_next"] = sim.integrator.dt_next      # the step-size controller's state
        extra.update(getattr(sim.integrator, "checkpoint_attrs", dict)())   # hybrid's phase
        history = getattr(sim.integrator, "history", lambda: None)()   # a two-step scheme's
        if history is not None:
            extra["history_t"], extra["history_h"] = history[1], history[2]
        path = write_checkpoint(self.rundir.checkpoints, sim, keep=self.keep, extra_attrs=extra,
                                observables_rows=self.output.rows_kept,
                                history=None if history is None else history[0])
        if sim.final and not sim.trigger.startswith("signal"):
            sim.log(f"checkpoint {path} (end of run, t = {sim.t:g} s)")
        else:
            sim.log(f"checkpoint {path} ({sim.trigger}, t = {sim.t:g} s, step {sim.step})")
        return path


#: flags of :func:`~phagompi.analysis.extrapolate.final_engulfment` a settled stop accepts
SETTLED_FLAGS = ("ok", "saturated")


class SettledStop:
    """Action: the settled stop of a long run (``time.settle_err`` > 0).  From
    ``time.settle_after`` on, every ``time.settle_every``, A(t -> inf) is extrapolated from the
    run's rows so far (:func:`~phagompi.analysis.extrapolate.final_engulfment`, the sweep's own
    estimate); once its flag is ``ok`` or ``saturated`` and its error bar is within
    ``settle_err``, the run stops there (after this step's callbacks: the end-of-run row and
    checkpoint are written as at t_end).  ``result``: (t, A_inf, err, flag, reason) of the
    last try; ``settled``: True once it stopped the run.  ``earlier``: a resumed run's rows
    before its checkpoint (:func:`~phagompi.runs.run.earlier_rows`)."""

    def __init__(self, output, err, after, earlier=()):
        self.output, self.err, self.after = output, float(err), float(after)
        self.earlier = list(earlier)        # a resumed run's rows before its checkpoint
        self.result = None
        self.settled = False

    def __call__(self, sim):
        if sim.t < self.after - sim.eps or sim.final or not self.err > 0:
            return
        rows = self.earlier + self.output.rows
        t = [r["t"] for r in rows]
        a = [r["A"] for r in rows]
        a_inf, err, flag, details = final_engulfment(t, a)
        self.result = (sim.t, a_inf, err, flag, details.get("reason", ""))
        if flag in SETTLED_FLAGS and err <= self.err:
            self.settled = True
            sim.log(f"settled at t = {sim.t:g} s: A_inf = {a_inf:.4f} +- {err:.2g} ({flag}; "
                    f"time.settle_err = {self.err:g}); stopping before time.t_end")
            sim.stop(final=True)

    def summary(self):
        """One line: settled (when and at what), or why not, with the run time reached."""
        if self.result is None:
            return (f"settled stop: not tried (the run ended before time.settle_after = "
                    f"{self.after:g} s)")
        t, a_inf, err, flag, reason = self.result
        if self.settled:
            return f"settled stop: at t = {t:g} s, A_inf = {a_inf:.4f} +- {err:.2g} ({flag})"
        return (f"settled stop: NOT settled by t = {t:g} s (A_inf = {a_inf:.4f} +- {err:.2g}, "
                f"{flag}: {reason}); raise time.t_end")
