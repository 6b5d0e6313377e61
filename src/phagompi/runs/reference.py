"""A_full: the cell-particle overlap at full engulfment, from the paper's reference run.

The paper normalises A(t) by the overlap ``Int Phi rho`` of a reference simulation with the
particle at the centre of the cell, same parameters.  The particle keeps the place it has in
the run, up to a shift by whole grid points to the box centre, and the cell is centred on it:
the reference's field is the run's moved by an index shift (``grid_shift``), so that both agree
by construction; with ``numerics.static_init = "pixel"`` a step function whose lattice points
on the surface fall in or out by round-off (a float recomputed centre gave the demo 221 voxels
against the run's 222, measured), and whose volume depends on where the particle sits relative
to the grid points (r_p 5: -1.43 % at the run's place and -0.16 % at the box centre at dx 0.8,
measured), so a reference at another place normalised the run by another particle.  A
particle presented later (``appear_time > 0``, place unknown before the run) is put at the
box centre.  Here the reference cell starts as the
tanh sphere ``rho_tanh(R_out)`` around the particle, with ``R_out^3 = r_c^3 + r_eq^3`` (cell
plus particle volume: the particle's excluded volume leaves the cell about its own volume), the
volume constraint's V0 is the engulfing cell's (that of ``rho_tanh(r_c)``), and the full model
runs on the scene's grid with ETDRK2 (whose fixed points are exactly the steady states of the
PDE, whatever its step) at ``numerics.reference_dt`` (default 0.02 s), through the
:class:`~phagompi.simulation.loop.Simulation` with one callback per window.
The overlap approaches its limit slowly and geometrically (measured: time constant about
30 s for r_c 7, r_p 3 at dx 0.8), so it is sampled every 5 s and the limit is extrapolated
(Aitken) from the last three samples; the run stops once that remainder is below 2 %, the
estimated error of the extrapolated limit (:func:`limit_error`) below A_FULL_TOL = 1e-4 of it
and t >= 20 s, or at ``numerics.reference_t_max`` (failing if the remainder is above 2 %,
with a warning if only the error is above 1e-4).  A_full is the extrapolated limit; its
estimated error is ``A_full_error`` of the result (run.log and the checkpoints carry it).

A reference that goes non-finite is run again with half the step (ETDRK2's fixed points do not
depend on the step, so a stable step gives the same A_full; the coarse sphere scene at dx 0.8
needed 0.02, now the default, instead of 0.05, measured), and a retried result is accepted only when
the next halving agrees with it to 1e-3 (a step at the edge of stability can settle in a
spurious state).  The blow-up time is found to the step (a finite check after every step); a
reference that blows up at the same model time at two step sizes (within ``SAME_TIME``) is not
a step-size problem, and the ladder stops there with :class:`BlowUp` (exit status 3) instead of
spending minutes on each further halving; its message names the 1.5x finer grid that tells the
grid's limit from the model's.  A reference that fails on its geometry (its scene
refused, the shell does not fit the box) is refused at once, at any step.  The reference must
itself be sound: a bulk (rho_max >= 0.8), a volume within 1 % of V0, and a steady overlap;
otherwise the scene is refused with the reason.  Results are cached on disk by every
parameter they depend on (``$PHAGOMPI_CACHE``, default ``~/.cache/phagompi``), so a sweep does
not repeat them; an entry is checked before use, a cache others could write is refused, and a
signal stops the reference with its state kept for the next run
(:mod:`phagompi.runs.afull_cache`).  While it runs it says what it computes and why, and
prints progress lines (at most one per 10 s of wall time) with its ETA and, for a fixed-dt run,
the estimated cost of the run it serves.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import time

import numpy

from phagompi import config
from phagompi.setup.build import build
from phagompi.setup.preflight import placed_bodies
from phagompi.physics.geometry import particle_shape, unit
from phagompi.setup.scene import SceneError
from phagompi.physics.static_fields import tanh_sphere
from phagompi.core.timesteppers import SCHEMES, make_integrator
from phagompi.core.resolution import refined
from phagompi.runs.afull_cache import CacheError, Partial, cache_refusal, cached_entry, store
from phagompi.simulation.callbacks import nonfinite_fields
from phagompi.simulation.loop import Simulation
from phagompi.simulation.schedules import Schedule
from phagompi.simulation.signals import stop_if_signalled
from phagompi.runs.reference_series import (MAX_CORRECTION, extrapolate, windows_left,
                                          limit_error, same_time)

WINDOW = 5.0           # s between overlap samples
T_MIN = 20.0           # s: no reference stops earlier
A_FULL_TOL = 1e-4      # accept once the limit's estimated error is below 1e-4 of it (and the
                       # extrapolated remainder below reference_series.MAX_CORRECTION)
MIN_RHO_MAX = 0.8     # r_p 11 in r_c 14 (Fig. 1B) has a shell of rho_max 0.87 at dx 0.8 (measured)
MAX_VOLUME_ERROR = 0.01
HALVINGS = 5           # a reference that goes non-finite is retried with dt/2, dt/4, ...
SANITY_HALVINGS = 2    # ... and one that fails a sanity check, at most twice
PROGRESS_WALL = 10.0   # s of wall time between the reference's progress lines


class NonFinite(SceneError):
    """The reference run blew up at its step size (at model time ``t``, field ``field``)."""

    def __init__(self, message, t=None, field=None):
        super().__init__(message)
        self.t, self.field = t, field


class SanityFailure(SceneError):
    """The reference ran to its end but its result is not sound (no bulk, volume, not steady):
    possibly the step's doing, so retried at half the step (at most SANITY_HALVINGS times)."""


class BlowUp(SceneError):
    """The reference blows up at the same model time at two step sizes: not the step; the grid
    or the model fails there (only a grid at least 1.5 times finer that stops at the same time
    makes it the model's); ``phagompi`` exits with status 3 (:attr:`exit_status`)."""

    exit_status = 3


def cache_dir():
    return config.cache_dir()


def reference_scene(scene, index):
    """The reference scene of particle ``index``: that particle alone, with the cell centred on
    it, the run's body moved by whole grid points to the box centre.

    The particle keeps the run's centre and gets ``grid_shift``, the whole grid points by which
    the build moves its field (an index shift: the run's field rolled, bit for bit for the
    step function); the cell is centred on the moved centre."""
    _, shapes = placed_bodies(scene)
    p = copy.deepcopy(scene["particles"][index])
    ref = copy.deepcopy(scene)
    ref["substrate"]["enabled"] = False
    n, dx = ref["grid"]["n"], ref["grid"]["dx"]
    box_centre = [0.5 * ni * dx for ni in n]
    # with 3/2 dealiasing the shift must be whole points of the padded grid too: even
    step = 2 if ref["numerics"]["dealias"] == "3/2" else 1
    if index in shapes:
        centre = [float(c) for c in shapes[index].center]
        shift = [step * int(round((b - c) / (dx * step))) for c, b in zip(centre, box_centre)]
        axis = list(shapes[index].axis) if hasattr(shapes[index], "axis") else p["axis"]
    else:                                       # presented later: its place is not known yet
        centre, shift = box_centre, [0, 0, 0]
        axis = p["axis"]
    ref["cell"]["center"] = [c + s * dx for c, s in zip(centre, shift)]
    p["center"] = list(centre)
    p["grid_shift"] = shift
    p["axis"] = [float(a) + 0.0 for a in unit(axis)] if axis is not None else [0.0, 0.0, 1.0]
    p.update(appear_time=0.0, theta=0.0, phi=0.0, gap=0.0, contact="tip")
    ref["particles"] = [p]
    return ref


def cache_key(ref):
    p = ref["particles"][0]
    # the full box's key without grid.symmetry (the entries made before it existed)
    grid = {k: v for k, v in ref["grid"].items() if k != "symmetry" or v != "none"}
    parts = {
        "grid": grid, "model": ref["model"], "cell_radius": ref["cell"]["radius"],
        "numerics": {k: ref["numerics"][k] for k in ("dtype", "dealias", "reference_t_max",
                                                      "reference_dt", "static_init")},
        "particle": {k: p[k] for k in ("shape", "radius", "semi_axes", "length", "axis", "kappa",
                                       "beta", "D_psi")},
        # a field depends on the centre relative to the grid points ...
        "grid_offset": grid_offset(p["center"], ref["grid"]["dx"]),
        # ... and the step function on the exact centre (lattice points on its surface)
        "center": [repr(float(c)) for c in p["center"]] if ref["numerics"]["static_init"] == "pixel"
        else None,
        "version": 7,
    }
    text = json.dumps(parts, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest(), json.loads(text)


def grid_offset(center, dx):
    """The centre's offset from the nearest grid point, in grid spacings (in [-1/2, 1/2], to
    1e-6): particles with equal offsets have the same step function up to a shift by whole
    grid points."""
    out = []
    for c in center:
        f = c / dx - round(c / dx)
        f = round(f, 6)
        out.append(0.0 if f == 0 else (0.5 if abs(f) == 0.5 else f))
    return out


def a_full(scene, index, comm, log=None, use_cache=True, signals=None):
    """Overlap of the reference run for particle ``index``; dict with value and diagnostics.
    ``signals`` (a :class:`~phagompi.simulation.signals.SignalFlag`, or None): a signal stops
    the reference after its step with :class:`~phagompi.simulation.loop.Interrupted`, its state
    kept for the next run (:class:`~phagompi.runs.afull_cache.Partial`)."""
    log = log or (lambda *a: None)
    ref = reference_scene(scene, index)
    key, parts = cache_key(ref)
    path = cache_dir() / "a_full.json"
    if use_cache:
        why = comm.bcast(cache_refusal(path) if comm.Get_rank() == 0 else None, root=0)
        if why:
            raise CacheError(why)
        entry = comm.bcast(cached_entry(path, key, parts, log) if comm.Get_rank() == 0 else None,
                           root=0)
        if entry is not None:
            log(f"A_full of particle {index}: {entry['A_full']:.6g}, {error_text(entry)} "
                f"(cached, {path})")
            return entry
    t = scene["time"]
    log(f"A_full of particle {index}: computing the overlap at full engulfment, by which A(t) is "
        f"normalised (paper): the particle alone at the centre of a cell of the same volume, "
        f"ETDRK2 at dt {ref['numerics']['reference_dt']:g} s until the overlap is steady "
        f"(t >= {T_MIN:g} s, at most {ref['numerics']['reference_t_max']:g} s); "
        + (f"the result is cached in {path} for later runs" if use_cache else "not cached"))
    main_rhs = None
    if not SCHEMES[t["scheme"]].adaptive:
        main_rhs = round(t["t_end"] / t["dt"]) * SCHEMES[t["scheme"]].stages
    entry = _run_with_retries(ref, comm, log, main_rhs, signals)
    entry["reference_dt"] = ref["numerics"]["reference_dt"]
    if use_cache and comm.Get_rank() == 0:
        store(path, key, dict(entry, parameters=parts), log)
    return entry


def _run_with_retries(ref, comm, log, main_rhs=None, signals=None):
    """run_reference at numerics.reference_dt; where that blows up, at dt/2, dt/4, ...

    A step too large for stability can also settle, finite, in a spurious state (measured: the
    demo's reference at dt 0.1 ends with a 3.3 % volume error and an overlap 8 % off the one
    that dt 0.05 and 0.025 agree on to 1e-8).  So after a retry a result counts only when the
    next halving agrees with it to 1e-3.  A failed sanity check is retried at half the step
    too, at most SANITY_HALVINGS times, then reported as the scene's.  Any other SceneError
    (the geometry: the reference scene refused, the shell does not fit) is the scene's at once.
    Two blow-ups at the same model time (:func:`same_time`) stop the ladder with
    :class:`BlowUp`."""
    requested = ref["numerics"]["reference_dt"]
    retried, previous, failed_checks, blown = False, None, 0, None
    for _ in range(HALVINGS + 1):
        dt = ref["numerics"]["reference_dt"]
        try:
            entry = run_reference(ref, comm, log, main_rhs, signals=signals)
        except NonFinite as exc:
            reason = str(exc)
            if blown is not None and same_time(blown[1], exc.t, blown[0]):
                g = ref["grid"]
                fdx, fn = refined(g["n"], g["dx"])
                raise BlowUp(f"reference run for A_full goes non-finite at the same model time at "
                             f"reference_dt {blown[0]:g} (t = {blown[1]:.4g} s) and {dt:g} (t = "
                             f"{exc.t:.4g} s): not a step-size limit; the grid's or the model's: "
                             "it is the model's only when a grid at least 1.5x finer per axis "
                             f"stops at the same model time: try --set grid.dx={fdx:.6g} --set "
                             f"'grid.n=[{','.join(map(str, fn))}]'") from None
            if exc.t is not None:
                blown = (dt, exc.t)
        except SanityFailure as exc:
            # a failed sanity check can be the step's doing too (measured: r_p 3 at dx 0.8 ends
            # 1.53 % off V0 at dt 0.05); after SANITY_HALVINGS of them it is the scene's
            failed_checks += 1
            if failed_checks > SANITY_HALVINGS:
                raise
            reason = str(exc)
        else:
            if not retried:
                return entry
            if previous is not None and \
                    abs(entry["A_full"] - previous["A_full"]) <= 1e-3 * abs(entry["A_full"]):
                log(f"A_full reference: dt {2 * dt:g} and {dt:g} agree "
                    f"({previous['A_full']:.6g}, {entry['A_full']:.6g})")
                return entry
            previous, reason = entry, "checking it at half the step"
        retried = True
        ref["numerics"]["reference_dt"] = 0.5 * dt
        log(f"{reason}: retrying with reference_dt {0.5 * dt:g}")
    raise SceneError(f"reference run for A_full: no sound result from reference_dt {requested:g} "
                     f"down to {ref['numerics']['reference_dt'] * 2:g}; reduce "
                     "numerics.reference_dt or refine grid.dx")


class _Windows:
    """The reference's action every WINDOW: finite check, overlap sample, extrapolation, the
    stop once converged, and a progress line with the ETA (at most one per PROGRESS_WALL s)."""

    def __init__(self, grid, body, t_max, log, label, main_rhs):
        self.grid, self.body, self.t_max, self.log, self.label = grid, body, t_max, log, label
        self.main_rhs = main_rhs
        self.overlaps, self.limits, self.rho = [], [], None
        self.value, self.correction, self.error = math.nan, math.inf, math.inf
        self._printed = -math.inf

    def __call__(self, sim):
        g, t = self.grid, sim.t
        if not g.all_finite(sim.problem.state[0]):
            raise NonFinite(f"reference run for A_full went non-finite at t = {t:g} s", t, "rho")
        self.rho = g.backward(sim.problem.state[0])
        self.overlaps.append(g.integral(self.body.Phi * self.rho))
        self.value, self.correction = extrapolate(self.overlaps)
        # every window's limit from the overlaps alone, so that a reference resumed from its
        # kept overlaps (Partial) has the same history as an uninterrupted one
        self.limits = [v if math.isfinite(c) else math.nan
                       for v, c in (extrapolate(self.overlaps[:k])
                                    for k in range(1, len(self.overlaps) + 1))]
        self.error = limit_error(self.limits)
        done = (t >= T_MIN and abs(self.correction) <= MAX_CORRECTION * abs(self.value)
                and self.error <= A_FULL_TOL * abs(self.value))
        if done:
            sim.stop()
        now = time.perf_counter()
        if not done and (len(self.overlaps) == 1 or now - self._printed >= PROGRESS_WALL):
            self._printed = now
            self.log(self._progress(sim, now - sim.wall_start))

    def _progress(self, sim, wall):
        t = sim.t
        per_s = wall / t                       # wall seconds per second of model time
        left = windows_left(self.overlaps)
        if left is None:
            eta = f"at most {per_s * (self.t_max - t):.0f} s (not converging yet)"
        else:
            t_more = min(max(left * WINDOW, T_MIN - t), self.t_max - t)
            eta = f"about {per_s * t_more:.0f} s"
        line = (f"  {self.label}: t = {t:g} s, overlap {self.overlaps[-1]:.6g}, extrapolated "
                f"{self.value:.6g}; ETA {eta}")
        if self.main_rhs:
            per_rhs = wall / max(sim.rhs_evaluations, 1)
            line += f", then about {per_rhs * self.main_rhs:.0f} s for the run itself"
        return line


class _BlowUpCheck:
    """The reference's finite check after every step (one reduction): the blow-up time to the
    step, which tells a model blow-up from a step-size one (:func:`same_time`)."""

    def __init__(self, names):
        self.names = list(names)

    def __call__(self, sim):
        bad = nonfinite_fields(sim.grid, sim.problem.state)
        if bad:
            field = self.names[(bad & -bad).bit_length() - 1]
            raise NonFinite(f"reference run for A_full went non-finite at t = {sim.t:.6g} s "
                            f"({field})", sim.t, field)


def error_text(entry):
    """``error +- 0.0012 (1.6e-05 relative)``: A_full's estimated extrapolation error."""
    err = entry.get("A_full_error", math.inf)
    return f"error +- {err:.2g} ({err / abs(entry['A_full']):.2g} relative)"


def run_reference(ref, comm, log, main_rhs=None, signals=None):
    """One reference run at ``numerics.reference_dt``; ``main_rhs``: the right-hand sides of
    the run it serves (for the ETA of both), or None; ``signals``: as for :func:`a_full` (also
    polled while the reference's static fields relax)."""
    problem = build(ref, comm=comm,
                    poll=None if signals is None else lambda: stop_if_signalled(signals, comm))
    grid, model = problem.grid, problem.model
    p = ref["particles"][0]
    rc = ref["cell"]["radius"]
    shape = particle_shape(p, numpy.asarray(p["center"]))
    r_eq = (3.0 * shape.volume / (4.0 * math.pi)) ** (1.0 / 3.0)
    r_out = (rc ** 3 + r_eq ** 3) ** (1.0 / 3.0)
    if r_out + 2.0 > 0.5 * min(grid.lengths):
        raise SceneError(f"reference run for A_full: the engulfing shell (radius {r_out:.3g} um) does "
                         f"not fit in the box {list(grid.lengths)} um; enlarge grid.n")
    body = model.bodies[0]
    V0 = grid.integral(tanh_sphere(grid, problem.cell_center, rc, ref["model"]["D_rho"]))
    # the particle already excluded: the shell starts near V0, not V0 plus
    # the particle's volume, whose excess mu E made delta = 1/2 + mu E about 850 for r_p 10 at
    # mu 0.2 (non-finite within 0.1 s at every step tried)
    rho = tanh_sphere(grid, problem.cell_center, r_out, ref["model"]["D_rho"]) * (1.0 - body.Phi)
    model.V0 = V0
    problem.state[0] = grid.forward(rho)
    dt = ref["numerics"]["reference_dt"]
    integ = make_integrator("etdrk2", grid, model.linear_coefficients(), dt)
    per_window = max(1, int(round(WINDOW / dt)))
    t_max = ref["numerics"]["reference_t_max"]
    windows = 1                               # whole windows, the last one reaching t_max
    while windows * per_window * dt < t_max:
        windows += 1
    action = _Windows(grid, body, t_max, log, f"A_full reference (dt {dt:g})", main_rhs)
    kept = Partial(cache_dir() / "partial" / cache_key(ref)[0], grid.comm, log)
    start = kept.restore(problem.state, action.overlaps)
    sim = Simulation(problem, integ, windows * per_window * dt, signals=signals, **start)
    sim.add_callback(Schedule.steps(per_window), action, name="reference window")
    sim.add_callback(Schedule.steps(1), _BlowUpCheck(model.names), name="reference finite check")
    sim.add_callback(None, lambda s: kept.save(s, action.overlaps), name="keep the reference",
                     on_signal=True)
    try:
        sim.run()
    except NonFinite:
        kept.drop()
        raise
    kept.drop()
    overlaps, rho, value, correction, t = (action.overlaps, action.rho, action.value,
                                           action.correction, sim.t)
    rho_max = grid.max(rho)
    vol_err = abs(grid.integral(rho) - V0) / V0
    entry = {"A_full": value, "overlap_last": overlaps[-1], "t": t, "rho_max": rho_max,
             "volume_error": vol_err, "extrapolation": correction,
             "A_full_error": action.error}
    log(f"A_full reference: overlap {overlaps[-1]:.6g} at t = {t:g} s, extrapolated {value:.6g} "
        f"({100 * correction / value:+.2f} %), {error_text(entry)}, rho_max {rho_max:.3f}, "
        f"volume error {100 * vol_err:.2f} %, {time.perf_counter() - sim.wall_start:.1f} s wall")
    if not action.error <= A_FULL_TOL * abs(value):
        log(f"warning: A_full's extrapolation error is above {A_FULL_TOL:g} of it at "
            f"numerics.reference_t_max = {t_max:g} s: raise it for a more accurate A")
    if rho_max < MIN_RHO_MAX:
        raise SanityFailure(f"reference run for A_full: the cell around the particle has no bulk "
                         f"(rho_max {rho_max:.3f} < {MIN_RHO_MAX}); the shell is thinner than the "
                         f"interface: use a larger cell.radius, a smaller particle or a finer grid.dx")
    if vol_err > MAX_VOLUME_ERROR:
        raise SanityFailure(f"reference run for A_full: volume off by {100 * vol_err:.2f} % "
                         f"(> {100 * MAX_VOLUME_ERROR:g} %); raise model.mu")
    if not abs(correction) <= MAX_CORRECTION * abs(value):
        raise SanityFailure(f"reference run for A_full: no steady state by t = {t:g} s (the overlap "
                         f"would still change by {100 * correction / value:+.2f} %); raise "
                         "numerics.reference_t_max")
    return entry
