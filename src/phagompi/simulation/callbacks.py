"""Actions for the time loop, and the callbacks every run of the model carries.

* :class:`CSVWriter`: rank 0 writes rows to a CSV file, flushed per row (a killed run keeps
  every row it wrote); on a resume it keeps the rows the checkpoint counts and appends.
* :class:`ObservablesOutput`: one row of observables per firing, kept in ``rows``, given to
  its writers, then checked (``checks``: callables ``row -> None or (field, what)``).
* :class:`FiniteCheck`: stops every rank with :class:`~phagompi.simulation.loop.Unstable`
  when a field is non-finite on any rank (one reduction).
* :func:`add_standard_callbacks` attaches the finite check (every step), the observables
  (every ``output_every``, at t = 0 and at t_end) with the rho-range check, the resolution
  monitor on the same rows (:mod:`phagompi.simulation.monitor`), and the presentation
  of particles at their appear times; :func:`standard_simulation` builds a Simulation with them.
"""

from __future__ import annotations

import csv
import math
import os

import numpy
from mpi4py import MPI

from phagompi.physics.observables import rho_out_of_range
from phagompi.setup.presentation import appear_times, present_particles
from phagompi.simulation.loop import Simulation
from phagompi.simulation.monitor import TAIL_THRESHOLD, ResolutionMonitor
from phagompi.simulation.schedules import Schedule


class CSVWriter:
    """Rank 0 writes rows to ``path``; each row is flushed as it is written.

    With ``keep_rows`` (a resume) the file keeps its header and its first ``keep_rows`` data
    rows, anything after them (written after the checkpoint, or the end-of-run row of an
    earlier run that is not on the output grid) is dropped, and rows are appended.
    """

    def __init__(self, path, columns, comm, keep_rows=None):
        self.columns, self.comm = columns, comm
        self._f = None
        if comm.Get_rank() == 0:
            if keep_rows is None:
                self._f = open(path, "w", newline="")
                self._w = csv.writer(self._f)
                self._w.writerow(columns)
            else:
                with open(path, newline="") as f:
                    lines = f.read().splitlines(keepends=True)
                head = lines[0].rstrip("\r\n").split(",") if lines else []
                if not head or not set(head) <= set(columns):
                    raise ValueError(f"{path}: its columns do not match this run; cannot append")
                if len(lines) - 1 < keep_rows:
                    raise ValueError(f"{path}: holds {len(lines) - 1} rows, the checkpoint "
                                     f"expects {keep_rows}; cannot append without losing rows")
                kept = lines[: keep_rows + 1]
                if head != list(columns):
                    # a run written before a column was added: its rows get nan there
                    old = list(csv.DictReader(kept))
                    kept = [",".join(columns) + "\n"] + [
                        ",".join(r.get(c) or "nan" for c in columns) + "\n" for r in old]
                tmp = str(path) + ".tmp"
                with open(tmp, "w", newline="") as f:
                    f.writelines(kept)
                os.replace(tmp, path)
                self._f = open(path, "a", newline="")
                self._w = csv.writer(self._f)
            self._f.flush()

    def write(self, row):
        if self._f is not None:
            self._w.writerow([_fmt(row.get(c, math.nan)) for c in self.columns])
            self._f.flush()

    def close(self):
        if self._f is not None:
            self._f.close()
            self._f = None


def _fmt(v):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return str(v)
    return str(v) if isinstance(v, int) else repr(float(v))


class ObservablesOutput:
    """Action: ``observables.compute(state, t)`` plus ``step``, kept, written, checked.

    ``rows_kept`` counts the rows on the output grid (the initial row and the scheduled ones,
    not an end-of-run row off the grid): what a checkpoint tells a resume to keep, so that a
    resumed run's file is the uninterrupted run's.
    """

    def __init__(self, observables, writers=(), checks=(), rows_kept=0):
        self.observables = observables
        self.writers, self.checks = list(writers), list(checks)
        self.rows = []
        self.rows_kept = int(rows_kept)
        self._latest = (None, None)

    def __call__(self, sim):
        row = self.latest(sim)
        self.rows.append(row)
        for w in self.writers:
            w.write(row)
        if sim.trigger != "end of run":
            self.rows_kept += 1
        for check in self.checks:
            bad = check(row)
            if bad is not None:
                where = locate_rho(sim) if bad[0] == "rho" else ""
                raise sim.unstable(bad[0], bad[1] + where)

    def latest(self, sim):
        """The row of the current step (computed once per step, whoever asks first)."""
        step, row = self._latest
        if step != sim.step or row is None:
            row = self.observables.compute(sim.problem.state, sim.t)
            row["step"] = sim.step
            self._latest = (sim.step, row)
        return row

    def close(self):
        for w in self.writers:
            w.close()


def nonfinite_fields(grid, state):
    """One reduction: a bit per field of ``state`` that is not finite on some rank (0: all
    finite).  A field is tested by its sum (one read pass, no temporary): a nan or an inf
    anywhere makes the sum nan or inf, and a sum that overflows from finite values (|u| near
    1e308 / modes) marks a blown-up field as well."""
    local = 0
    for k, s in enumerate(state):
        with numpy.errstate(invalid="ignore", over="ignore"):   # inf - inf: the nan we look for
            total = complex(s.sum())
        if not (math.isfinite(total.real) and math.isfinite(total.imag)):
            local |= 1 << k
    return grid.comm.allreduce(local, op=MPI.BOR)


class FiniteCheck:
    """Action: :func:`nonfinite_fields` after a step; stops the run naming the first bad field."""

    def __init__(self, names):
        self.names = list(names)

    def __call__(self, sim):
        bad = nonfinite_fields(sim.grid, sim.problem.state)
        if bad:
            raise sim.unstable(self.names[(bad & -bad).bit_length() - 1], "non-finite values")


#: steps between rho's range checks (one inverse transform each), besides those of the rows
RANGE_EVERY = 50


def extreme_point(grid, u, centre=0.5):
    """`` at (x, y, z) um (rho = 4.35)``: where |u - centre| is largest over the box (its
    coordinates on the physical layout), found with one gather of a value and a point per rank;
    for the stop message only."""
    xp = grid.xp
    dev = xp.abs(u - centre)
    i = int(xp.argmax(dev))
    idx = numpy.unravel_index(i, dev.shape)
    lay = grid.physical
    point = tuple((lay.offset[a] + int(idx[a])) * lay.dx[a] for a in range(3))
    value = float(u[idx])
    best = max(grid.comm.allgather((abs(value - centre), point, value)))
    _, (x, y, z), v = best
    return f" at ({x:.4g}, {y:.4g}, {z:.4g}) um (value {v:.4g})"


def locate_rho(sim):
    """Where rho is furthest from 1/2 now (a stop message's "where")."""
    return extreme_point(sim.grid, sim.grid.backward(sim.problem.state[0]))


class RangeCheck:
    """Action: rho's range (:func:`rho_out_of_range`) after a step, between the observables
    rows: an adaptive step that collapses while rho blows up locally reaches no row (measured,
    alpha 8, r_p 5 without a reference: the step fell from 0.1 s to 4e-5 s at t = 170
    s, 4485 steps in 0.17 s, rho near 2e16 at the bead surface, still finite)."""

    def __call__(self, sim):
        g = sim.grid
        rho = g.backward(sim.problem.state[0])
        bad = rho_out_of_range({"rho_min": g.min(rho), "rho_max": g.max(rho)})
        if bad is not None:
            raise sim.unstable(bad[0], bad[1] + extreme_point(g, rho))


def add_standard_callbacks(sim, output_every, observables=None, writers=(), rows_kept=0):
    """Attach the callbacks of every run of the model to ``sim``; returns the observables
    output (None without ``observables``).

    In order: the finite check after every step; rho's range every RANGE_EVERY steps; one
    observables row every ``output_every``
    (``time.output_every``), at t = 0 of a fresh run and after the last step, stopping on a rho
    outside its range; and, before the steps, the particles presented at their appear times."""
    problem = sim.problem
    sim.add_callback(Schedule.steps(1), FiniteCheck(problem.model.names), name="finite check")
    sim.add_callback(Schedule.steps(RANGE_EVERY), RangeCheck(), name="range check")
    output = None
    if observables is not None:
        output = ObservablesOutput(observables, writers, [rho_out_of_range], rows_kept)
        sim.add_callback(Schedule.time(output_every, key="time.output_every"), output,
                         name="observables", initial=True, final=True)
        out = (getattr(problem, "scene", None) or {}).get("output", {})
        monitor = ResolutionMonitor(output, out.get("tail_threshold", TAIL_THRESHOLD), sim.log,
                                    stop=out.get("tail_stop", False))
        sim.add_callback(Schedule.time(output_every, key="time.output_every"), monitor,
                         name="resolution monitor", initial=True, final=True)
        sim.diagnosis = monitor.diagnose
    if problem.pending:
        sim.add_callback(Schedule.times(appear_times(problem), key="particles.appear_time"),
                         present, name="particle presentation", callsite="before_step")
    return output


def present(sim):
    """Action: the particles due presented; a two-step integrator forgets the step before
    (the right-hand side has changed at this time: its next step is a one-step one)."""
    if present_particles(sim.problem, sim.t, sim.log) and hasattr(sim.integrator, "reset"):
        sim.integrator.reset()


def standard_simulation(problem, integrator, t_end, output_every, observables=None, writers=(),
                        log=None, **kw):
    """A :class:`Simulation` with :func:`add_standard_callbacks`; ``sim.callback("observables")``
    holds the rows after ``run()``."""
    sim = Simulation(problem, integrator, t_end, log=log, **kw)
    add_standard_callbacks(sim, output_every, observables, writers)
    return sim
