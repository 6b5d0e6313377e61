"""A run: the time loop, output writers, progress, and the stop on instability.

The :class:`Simulation` advances a :class:`~phagompi.setup.build.Problem` with an integrator to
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

from phagompi.setup.build import make_particle_body, measure_extent
from phagompi.physics.geometry import direction


class Unstable(RuntimeError):
    """The run blew up; the message names the time, the step, the field and a smaller dt."""


class Interrupted(RuntimeError):
    """A signal (SIGTERM, SIGINT, SIGUSR1) stopped the run after it wrote a checkpoint."""


class CSVWriter:
    """Rank 0 writes rows to ``path``; each row is flushed as it is written.

    With ``keep_rows`` (a resume) the file keeps its header and its first ``keep_rows`` data
    rows, anything after them (written after the checkpoint) is dropped, and rows are appended.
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
                if not lines or lines[0].rstrip("\r\n").split(",") != list(columns):
                    raise ValueError(f"{path}: its columns do not match this run; cannot append")
                if len(lines) - 1 < keep_rows:
                    raise ValueError(f"{path}: holds {len(lines) - 1} rows, the checkpoint "
                                     f"expects {keep_rows}; cannot append without losing rows")
                tmp = str(path) + ".tmp"
                with open(tmp, "w", newline="") as f:
                    f.writelines(lines[: keep_rows + 1])
                import os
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
        self.adaptive = getattr(integrator, "adaptive", False)
        self.output_every = float(output_every)
        self.progress_every = progress_every
        if self.adaptive:
            self.steps_total = None
            self.output_stride = self.progress_stride = None
        else:
            self.steps_total = int(round(self.t_end / dt))
            if abs(self.steps_total * dt - self.t_end) > 1e-9 * max(1.0, self.t_end):
                raise ValueError(f"time.t_end = {t_end}: must be a multiple of time.dt = {dt}")
            self.output_stride = max(1, int(round(output_every / dt)))
            self.progress_stride = (max(1, int(round(progress_every / dt))) if progress_every else None)
        self.rejections = 0
        self.observables = observables
        self.writers = list(writers)
        self.log = log or (lambda *a: None)
        self.step = 0
        self.t = 0.0
        self.rows = []
        self.rows_written = 0        # data rows of the observables file up to this state
        self.rhs_evaluations = 0
        self.checkpointer = None     # callable(sim) -> path, see phagompi.commands.run
        self.checkpoint_stride = None
        self.checkpoint_every = None   # s (adaptive runs)
        self.checkpoint_wall = None  # seconds
        self.snapshots = None
        self.snapshot_stride = None
        self.signals = None          # phagompi.simulation.signals.SignalFlag
        self._last_ckpt_wall = time.perf_counter()

    def _present_particles(self):
        pr = self.problem
        due = [i for i in pr.pending if pr.scene["particles"][i]["appear_time"] <= self.t + 1e-12]
        for i in due:
            p = pr.scene["particles"][i]
            e = direction(p["theta"], p["phi"])
            rho = self.grid.backward(pr.state[0])
            com, reach = measure_extent(self.grid, rho, e, radius=p["radius"])
            body = make_particle_body(pr.scene, self.grid, pr.ops, i, com, lambda _e, r=reach: r,
                                      pr.static)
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
        self.rows_written += 1
        if not (-0.5 <= row["rho_min"] and row["rho_max"] <= 1.5):
            raise Unstable(self._unstable_message("rho", f"rho left [-0.5, 1.5] "
                                                         f"(min {row['rho_min']:.3g}, max {row['rho_max']:.3g})"))
        return row

    def _unstable_message(self, field, what):
        dt = self.integrator.dt
        if self.adaptive:
            return (f"unstable at t = {self.t:g} s (step {self.step}): {field}: {what}; "
                    f"lower time.tol (now {self.integrator.tol:g})")
        return (f"unstable at t = {self.t:g} s (step {self.step}): {field}: {what}; "
                f"time.dt = {dt:g} is too large, try time.dt = {dt / 4:g}")

    def _check_finite(self):
        """One reduction per step: a bit per field that is not finite on some rank."""
        model, xp = self.problem.model, self.grid.xp
        local = 0
        for k, s in enumerate(self.problem.state):
            if not bool(xp.all(xp.isfinite(s))):
                local |= 1 << k
        bad = self.grid.comm.allreduce(local, op=MPI.BOR)
        if bad:
            name = model.names[(bad & -bad).bit_length() - 1]
            raise Unstable(self._unstable_message(name, "non-finite values"))

    def run(self):
        pr, integ = self.problem, self.integrator
        nonlinear = self._counted(pr.model.nonlinear)
        self._present_particles()
        if self.step == 0:
            self.record()
        if self.adaptive:
            return self._run_adaptive(nonlinear)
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
            if self.snapshots is not None and self.step % self.snapshot_stride == 0:
                self.snapshots.write(self.t)
            self._control(bool(self.checkpoint_stride) and self.step % self.checkpoint_stride == 0,
                          self.step == self.steps_total)
        return self._finish()

    def _finish(self):
        if self.checkpointer is not None:
            path = self.checkpointer(self)
            self.log(f"checkpoint {path} (end of run, t = {self.t:g} s)")
        for w in self.writers:
            w.close()
        return self.rows

    def _run_adaptive(self, nonlinear):
        """Adaptive steps that land exactly on every output, snapshot, checkpoint and
        appear time; rejected steps are retried with a smaller dt and logged."""
        pr, integ = self.problem, self.integrator
        eps = 1e-9 * max(1.0, self.t_end)

        def next_multiple(every):
            if not every:
                return float("inf")
            return every * (int(self.t / every + 1e-9) + 1)

        appear = sorted(pr.scene["particles"][i]["appear_time"] for i in pr.pending)
        wall0, step0, t_prog = time.perf_counter(), self.step, self.t
        ck_every = self.checkpoint_every if self.checkpointer is not None else None
        snap_every = self.snapshots.every if self.snapshots is not None else None
        while self.t < self.t_end - eps:
            if pr.pending:
                self._present_particles()
            t_out, t_snap, t_ck = (next_multiple(self.output_every), next_multiple(snap_every),
                                   next_multiple(ck_every))
            t_event = min([self.t_end, t_out, t_snap, t_ck] + [a for a in appear if a > self.t + eps])
            while True:
                dt_try = integ.dt_next
                dt = min(dt_try, t_event - self.t)
                new, err, ok = integ.try_step(pr.state, self.t, nonlinear, dt)
                if ok:
                    if dt < dt_try:
                        # a step shortened to land on an event says little about the next one
                        integ.dt_next = dt_try
                    break
                self.rejections += 1
                self.log(f"rejected step at t = {self.t:.6g} s: dt = {dt:.3g} s, error {err:.3g} "
                         f"> time.tol; retrying with dt = {integ.dt_next:.3g} s")
                if integ.dt_next < integ.dt_min:
                    raise Unstable(f"adaptive step at t = {self.t:g} s fell below time.dt_min = "
                                   f"{integ.dt_min:g} s (error {err:.3g}); the model is too stiff here")
            pr.state = new
            self.step += 1
            self.t = t_event if abs(self.t + dt - t_event) <= eps else self.t + dt
            self._check_finite()
            hit = lambda te: abs(self.t - te) <= eps  # noqa: E731
            if hit(t_out) or hit(self.t_end):
                row = self.record()
                if (self.progress_every and row is not None
                        and (self.t - t_prog >= self.progress_every - eps or hit(self.t_end))):
                    t_prog = self.t
                    el = time.perf_counter() - wall0
                    self.log(f"t = {self.t:8.3f} s  A = {row['A']:.4f}  P = {row['P']:.4f}  "
                             f"V = {row['volume']:.1f}  dt = {integ.dt_next:.3g}  {(self.step - step0) / el:6.1f} "
                             f"steps/s  {self.rejections} rejected")
            if self.snapshots is not None and hit(t_snap):
                self.snapshots.write(self.t)
            self._control(hit(t_ck), hit(self.t_end))
        return self._finish()

    def _control(self, periodic=False, at_end=False):
        """Collective decisions after a step: a signal, a wall-clock or a periodic checkpoint."""
        if self.checkpointer is None:
            return
        signal_seen = self.signals.seen() if self.signals is not None else 0
        wall_due = int(self.checkpoint_wall is not None
                       and time.perf_counter() - self._last_ckpt_wall >= self.checkpoint_wall)
        # one reduction: every rank acts on what any rank saw
        signal_seen, wall_due = self.grid.comm.allreduce((signal_seen, wall_due),
                                                        op=_MAX_PAIR)
        if at_end and not signal_seen:
            return                                  # the end-of-run checkpoint follows
        if signal_seen or wall_due or periodic:
            path = self.checkpointer(self)
            self._last_ckpt_wall = time.perf_counter()
            why = ("signal " + self.signals.name(signal_seen) if signal_seen
                   else "wall-clock interval" if wall_due else "output.checkpoint_every")
            self.log(f"checkpoint {path} ({why}, t = {self.t:g} s, step {self.step})")
            if signal_seen:
                for w in self.writers:
                    w.close()
                raise Interrupted(f"stopped by {self.signals.name(signal_seen)} at t = {self.t:g} s "
                                  f"(step {self.step}); resume with: phagompi resume DIR")

    def _counted(self, f):
        def wrapped(state, t):
            self.rhs_evaluations += 1
            return f(state, t)
        return wrapped


def _MAX_PAIR(a, b):
    return (max(a[0], b[0]), max(a[1], b[1]))


def print0(*args):
    if MPI.COMM_WORLD.Get_rank() == 0:
        print(*args, flush=True)
