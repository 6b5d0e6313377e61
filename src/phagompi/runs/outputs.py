"""The actions a run directory's run attaches besides the standard ones: the progress line and
the checkpointer (:mod:`phagompi.simulation.callbacks` holds the others)."""

from __future__ import annotations

import json
import math
import time

from phagompi.io.checkpoint import write_checkpoint


def a_text(row):
    """``A = 0.1234`` where A is defined, else the overlap (no reference: A_full unknown)."""
    if math.isfinite(row["A"]):
        return f"A = {row['A']:.4f}"
    return f"overlap = {row['overlap']:.4g} um^3 (A: no reference)"


class Progress:
    """Action: one progress line from the current observables row: t, A (or the overlap), P,
    V, the step rate and the ETA (fixed dt) or dt and the rejections (adaptive)."""

    def __init__(self, output):
        self.output = output

    def __call__(self, sim):
        row = self.output.latest(sim)
        el = time.perf_counter() - sim.wall_start
        rate = (sim.step - sim.step_start) / el if el > 0 else float("nan")
        head = f"t = {sim.t:8.3f} s  {a_text(row)}  P = {row['P']:.4f}  V = {row['volume']:.1f}  "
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
