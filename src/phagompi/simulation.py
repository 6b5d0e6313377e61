"""A run: the time loop, output writers, progress, and the stop on instability.

The :class:`Simulation` advances a :class:`~phagompi.build.Problem` with an integrator to
``t_end`` (fixed dt; the step count sets the time, so output times are exact multiples), writes
one observables row every ``output_every`` (flushed at once: a killed run keeps every row it
wrote), presents particles at their appear_time, and stops on every rank with
:class:`Unstable` when a field becomes non-finite or leaves its physical range.
"""

from __future__ import annotations

import csv
import math
import time

from mpi4py import MPI

from .build import make_particle_body, measure_extent


class Unstable(RuntimeError):
    """The run blew up; the message names the time, the step, the field and a smaller dt."""


class CSVWriter:
    """Rank 0 appends rows to ``path``; each row is flushed as it is written."""

    def __init__(self, path, columns, comm):
        self.columns, self.comm = columns, comm
        self._f = None
        if comm.Get_rank() == 0:
            self._f = open(path, "w", newline="")
            self._w = csv.writer(self._f)
            self._w.writerow(columns)
            self._f.flush()

    def write(self, row):
        if self._f is not None:
            self._w.writerow([_fmt(row.get(c, math.nan)) for c in self.columns])
            self._f.flush()

    def close(self):
        if self._f is not None:
            self._f.close()


def _fmt(v):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return str(v)
    return str(v) if isinstance(v, int) else repr(float(v))


class Simulation:
    def __init__(self, problem, integrator, t_end, output_every, observables=None, writers=(),
                 progress_every=None, log=None):
        self.problem, self.integrator = problem, integrator
        self.grid = problem.grid
        self.t_end = float(t_end)
        dt = integrator.dt
        self.steps_total = int(round(self.t_end / dt))
        if abs(self.steps_total * dt - self.t_end) > 1e-9 * max(1.0, self.t_end):
            raise ValueError(f"time.t_end = {t_end}: must be a multiple of time.dt = {dt}")
        self.output_stride = max(1, int(round(output_every / dt)))
        self.progress_stride = (max(1, int(round(progress_every / dt))) if progress_every else None)
        self.observables = observables
        self.writers = list(writers)
        self.log = log or (lambda *a: None)
        self.step = 0
        self.t = 0.0
        self.rows = []
        self.rhs_evaluations = 0

    def _present_particles(self):
        pr = self.problem
        due = [i for i in pr.pending if pr.scene["particles"][i]["appear_time"] <= self.t + 1e-12]
        for i in due:
            p = pr.scene["particles"][i]
            from .geometry import direction
            e = direction(p["theta"], p["phi"])
            rho = self.grid.backward(pr.state[0])
            com, reach = measure_extent(self.grid, rho, e, radius=p["radius"])
            body = make_particle_body(pr.scene, self.grid, pr.ops, i, com, lambda _e, r=reach: r)
            pr.model.add_body(body)
            pr.pending.remove(i)
            self.log(f"t = {self.t:g} s: particle {i} presented at "
                     f"{[round(c, 2) for c in p['center']]} um")
        pr.model.activate(self.t)

    def record(self):
        if self.observables is None:
            return None
        row = self.observables.compute(self.problem.state, self.t)
        row["step"] = self.step
        self.rows.append(row)
        for w in self.writers:
            w.write(row)
        if not (-0.5 <= row["rho_min"] and row["rho_max"] <= 1.5):
            raise Unstable(self._unstable_message("rho", f"rho left [-0.5, 1.5] "
                                                         f"(min {row['rho_min']:.3g}, max {row['rho_max']:.3g})"))
        return row

    def _unstable_message(self, field, what):
        dt = self.integrator.dt
        return (f"unstable at t = {self.t:g} s (step {self.step}): {field}: {what}; "
                f"time.dt = {dt:g} is too large, try time.dt = {dt / 4:g}")

    def _check_finite(self):
        model = self.problem.model
        for name, s in zip(model.names, self.problem.state):
            if not self.grid.all_finite(s):
                raise Unstable(self._unstable_message(name, "non-finite values"))

    def run(self):
        pr, integ = self.problem, self.integrator
        nonlinear = self._counted(pr.model.nonlinear)
        self._present_particles()
        if self.step == 0:
            self.record()
        wall0 = time.perf_counter()
        step0 = self.step
        while self.step < self.steps_total:
            if pr.pending:
                self._present_particles()
            pr.state = integ.step(pr.state, self.t, nonlinear)
            self.step += 1
            self.t = self.step * integ.dt
            self._check_finite()
            if self.step % self.output_stride == 0 or self.step == self.steps_total:
                row = self.record()
                if self.progress_stride and row is not None and (
                        self.step % self.progress_stride == 0 or self.step == self.steps_total):
                    el = time.perf_counter() - wall0
                    rate = (self.step - step0) / el if el > 0 else float("nan")
                    eta = (self.steps_total - self.step) / rate if rate > 0 else float("nan")
                    self.log(f"t = {self.t:8.3f} s  A = {row['A']:.4f}  P = {row['P']:.4f}  "
                             f"V = {row['volume']:.1f}  {rate:6.1f} steps/s  ETA {eta:6.0f} s")
        for w in self.writers:
            w.close()
        return self.rows

    def _counted(self, f):
        def wrapped(state, t):
            self.rhs_evaluations += 1
            return f(state, t)
        return wrapped


def print0(*args):
    if MPI.COMM_WORLD.Get_rank() == 0:
        print(*args, flush=True)
