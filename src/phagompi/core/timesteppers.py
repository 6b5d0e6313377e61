"""Time integrators for du/dt = L u + N(u, t) with L diagonal in Fourier space.

The integrator knows only, per state component, the constant linear coefficient
``L(k) = -D |k|^2 - c`` (given as the pair ``(D, c)``) and a callable ``N(state, t)`` returning
spectral arrays; it knows neither the geometry nor the biology.

* ``paper``  -- the operator-split scheme of the paper's appendix A as we read it: an explicit
  Euler step of every non-linear term followed by the exact linear (diffusion) step,
  ``u <- exp(L dt) (u + dt N(u))``.  First order.
* ``etdrk2`` -- exponential time differencing Runge-Kutta 2 (Cox & Matthews 2002): the linear
  part exact, the rest second order.
* ``adaptive`` -- ETDRK2 with an embedded ETD-Euler error estimate and step-size control to
  ``time.tol``.
* ``sbdf2`` -- variable-step SBDF2 with the model's drift implicit, the same control
  (:mod:`phagompi.core.sbdf2`).
* ``hybrid`` -- ``adaptive`` until its step sits at its stability limit, then ``sbdf2``
  (:mod:`phagompi.core.hybrid`).

**A stiff global coupling, treated linearly implicitly.**  ``N`` returns its arrays (a list) or
an :class:`Rhs`: the arrays and a :class:`Coupling`, a part ``-g w(u) e(u)`` of one
component, with ``e(u) = Int u - I0`` a global scalar.  Linearised, it is the rank-one operator
``-g w 1^T``, whose eigenvalue ``-g Int w`` (49/s for the volume constraint of an r_c 14 cell at
mu 0.02) would cap an explicit step at about 0.04 s.  The integrators keep the rest explicit and
solve the scalar ``e`` implicitly at each stage (one division, :meth:`Integrator.solve_excess`
for every scheme; the integral of the update is known in closed form because the linear part
preserves the mean of a component whose coefficient ``c`` is 0, or scales it by the k = 0
factors where ``c > 0``, a stabilising decay: then ``Coupling.target`` gives I0):

* ``paper``: ``e' = (e + h S) / (1 + h g W)`` (linearly implicit Euler), ``S = Int N`` without
  the coupling, ``W = Int w``; then ``u' = E (u + h (N - g e' w))``.
* ``etdrk2`` / ``adaptive``: the predictor uses the implicit-Euler excess ``e*``, the corrector
  the trapezoidal one, ``e' = (e + h/2 (S0 - g W0 e + S1)) / (1 + h/2 g W1)``, with the
  explicit ``e`` in ``N(u)``: second order, A-stable in the coupled mode, and the steady
  states of the PDE stay fixed points.

The coupled component's update texts are its plain ones with each right-hand side ``n``
replaced by ``(n - g e w)`` (:func:`coupled`), plus the ETDRK2 corrector's implicit term.

One interface for all: ``integrator.step(state, t, N, dt=None)`` returns a :class:`StepResult`
``(state, error, accepted)``.  A fixed-step scheme always accepts (``error`` is nan: it makes no
estimate); the adaptive one returns the old state when it rejects the step and proposes the
next step size in ``dt_next`` either way; the error of a step is the ``norm`` it is given
(default :func:`relative_rms`).  A scheme is a class with its stages written as fused
element-wise update texts (``STAGE``, ``CORRECT``, ...), evaluated by ``grid.backend.evaluate``
(a numba loop, numexpr or a CUDA kernel), and ``_make(z)``, the factors of ``z = L dt`` it
needs; :meth:`Integrator.set_dt` caches them for the last few step sizes.  The adaptive
scheme, whose dt changes every step, makes them on the distinct values of k^2 only and
spreads them with one gather each (:meth:`Integrator.k2_table`): the same bits as on the
whole grid, without the transcendental functions per mode (docs/benchmarks.md).  ``arrays``: the
spectral arrays a step holds at its peak per state component (state, stages, right-hand
sides) and the real spectral-shaped factors per linear coefficient (what the memory estimate
counts).
"""

from __future__ import annotations

import math
import re

from phagompi.core.hybrid import Hybrid
from phagompi.core.sbdf2 import SBDF2
# the types every scheme shares, re-exported
from phagompi.core.stepping import (FAC_MAX, Coupling, Rhs, StepResult, as_rhs,  # noqa: F401
                                    relative_rms)


def _phi_functions(xp, z):
    """phi1(z) = (e^z - 1)/z and phi2(z) = (e^z - 1 - z)/z^2 for real z <= 0, series near 0."""
    small = xp.abs(z) < 1e-3
    zs = xp.where(small, 1.0, z)
    em1 = xp.expm1(zs)
    phi1 = xp.where(small, 1.0 + z / 2.0 + z * z / 6.0, em1 / zs)
    phi2 = xp.where(small, 0.5 + z / 6.0 + z * z / 24.0, (em1 - zs) / (zs * zs))
    return phi1, phi2


def _scalar_factors(z):
    """(e^z, phi1(z), phi2(z)) of one real z < 0 (the k = 0 mode), series near 0."""
    if abs(z) < 1e-3:
        return math.exp(z), 1.0 + z / 2.0 + z * z / 6.0, 0.5 + z / 6.0 + z * z / 24.0
    em1 = math.expm1(z)
    return math.exp(z), em1 / z, (em1 - z) / (z * z)


def coupled(text, **parts):
    """``text`` with each right-hand side name ``n`` of ``parts`` (n -> (gain, w)) replaced by
    ``(n - gain * w)``: the update of the coupled component."""
    for name, (gain, w) in parts.items():
        text = re.sub(rf"\b{name}\b", f"({name} - {gain} * {w})", text)
    return text


FACTOR_CACHE = 4   # step sizes whose factors are kept (an adaptive run revisits a few)


class Integrator:
    """Base: caches the exponential factors of each linear coefficient for a few step sizes.

    Subclasses set ``name``, ``stages`` (right-hand sides per step), ``arrays``, their update
    texts, ``_make(z)`` and ``_advance(state, t, N)`` (one step of size ``self.dt``)."""

    name = "base"
    stages = 1
    adaptive = False
    arrays = (2, 1)     # (spectral arrays per component, factors per linear coefficient)
    tabulate = False    # factors from a table over the distinct k^2 (a scheme whose dt changes)

    def __init__(self, grid, linear, dt):
        self.grid, self.xp = grid, grid.xp
        self.linear = list(linear)
        self._cache = {}
        self._k2_table = None
        self.dt = None
        self.set_dt(dt)
        self.dt_next = self.dt     # the step the next call takes by default

    def set_dt(self, dt):
        """Use step size ``dt`` (its factors computed once, kept for FACTOR_CACHE sizes)."""
        self.dt = float(dt)
        factors = self._cache.get(self.dt)
        if factors is None:
            spare = {}
            if len(self._cache) >= FACTOR_CACHE:
                spare = self._cache.pop(next(iter(self._cache)))
            factors = {coef: self._factors_of(coef, spare.get(coef)) for coef in set(self.linear)}
            self._cache[self.dt] = factors
        self._factors = factors

    def _factors_of(self, coef, spare=None):
        """The factors of ``z = (-D k^2 - c) dt`` for the coefficient ``coef = (D, c)``: made
        on the grid directly, or (``tabulate``) on the distinct values of k^2 and spread by
        the grid's index of them -- the same operations on the same numbers, so the same bits,
        at a cost of one gather per factor instead of the transcendental functions per mode;
        the gathers write into ``spare`` (the factors of an evicted step size) where given."""
        if not self.tabulate:
            return self._make((-coef[0] * self.grid.k2 - coef[1]) * self.dt)
        values, index = self.k2_table()
        table = self._make((-coef[0] * values - coef[1]) * self.dt)
        if spare is None:
            return tuple(self.xp.take(f, index) for f in table)
        return tuple(self.xp.take(f, index, out=o) for f, o in zip(table, spare))

    def k2_table(self):
        """(the distinct values of the local k^2, the index of each mode into them, intp so
        that a gather converts nothing), made once: n^3 modes have at most about 3 (n/2)^2
        distinct |k|^2."""
        if self._k2_table is None:
            k2 = self.grid.k2
            values, index = self.xp.unique(k2, return_inverse=True)
            self._k2_table = (values, index.reshape(k2.shape).astype(self.xp.intp))
        return self._k2_table

    def _make(self, z):
        return (self.xp.exp(z),)

    def solve_excess(self, c0, c1=None):
        """The coupling's excess e' = Int u' - I0 after a step of ``dt``, solved implicitly:
        linearly implicit Euler from ``c0`` (the coupling at the start), or with ``c1`` (at the
        predictor) the trapezoidal rule.  The linear part keeps the mean of the coupled
        component (``c = 0``), or (``c > 0``, a stabilising decay) scales it by the k = 0
        factors, known in closed form; then ``Int u`` itself enters, through ``target``."""
        dt, g = self.dt, c0.gain
        c = self.linear[c0.index][1]
        if c == 0:
            if c1 is None:
                return (c0.excess + dt * c0.source) / (1.0 + dt * g * c0.weight)
            return ((c0.excess + 0.5 * dt * (c0.source - g * c0.weight * c0.excess + c1.source))
                    / (1.0 + 0.5 * dt * g * c1.weight))
        e0, p1, p2 = _scalar_factors(-c * dt)
        decay = e0 * c0.excess + (e0 - 1.0) * c0.target     # e^z Int u - I0
        if c1 is None:
            f = self._euler_weight(e0, p1)
            return (decay + dt * f * c0.source) / (1.0 + dt * f * g * c0.weight)
        return ((decay + dt * (p1 - p2) * (c0.source - g * c0.weight * c0.excess)
                 + dt * p2 * c1.source) / (1.0 + dt * p2 * g * c1.weight))

    @staticmethod
    def _euler_weight(e0, p1):
        """The k = 0 weight of dt N in the scheme's (first) stage: phi1(z) for the exponential
        schemes' ``e^z u + dt phi1 N``."""
        return p1

    def factors(self, i):
        return self._factors[self.linear[i]]

    def groups(self, skip=None):
        """The components' indices grouped by linear coefficient (so by factors), ``skip``
        left out: each group's updates run as one pass that reads the shared factors once."""
        out = {}
        for i, coef in enumerate(self.linear):
            if i != skip:
                out.setdefault(coef, []).append(i)
        return list(out.values())

    def step(self, state, t, nonlinear, dt=None):
        """One step from ``state`` at ``t`` (of ``dt``, default ``dt_next``): a StepResult."""
        if dt is not None and float(dt) != self.dt:
            self.set_dt(dt)
        return StepResult(self._advance(state, t, nonlinear))

    def _advance(self, state, t, nonlinear):
        raise NotImplementedError


class PaperScheme(Integrator):
    """u <- exp(L dt) (u + dt N(u)): explicit Euler + exact diffusion (Lie splitting)."""

    name = "paper"
    UPDATE = "E * (u + dt * nu)"
    UPDATE_COUPLED = coupled(UPDATE, nu=("g1", "w"))

    @staticmethod
    def _euler_weight(e0, p1):
        return e0        # E (u + dt N): the factor multiplies N too

    def _advance(self, state, t, nonlinear):
        n = as_rhs(nonlinear(state, t))
        ev, dt, c = self.grid.backend.evaluate, self.dt, n.coupling
        if c is not None:
            e1 = self.solve_excess(c)
        out = []
        for i, (u, nu) in enumerate(zip(state, n.arrays)):
            v = {"E": self.factors(i)[0], "u": u, "dt": dt, "nu": nu}
            if c is not None and i == c.index:
                v.update(g1=c.gain * e1, w=c.w)
                out.append(ev(self.UPDATE_COUPLED, v, out=nu))
            else:
                out.append(ev(self.UPDATE, v, out=nu))
        return out


class ETDRK2(Integrator):
    """Cox-Matthews ETD2RK: a = e^{z} u + dt phi1 N(u); u' = a + dt phi2 (N(a) - N(u)).

    With a :class:`Coupling` on component i (see the module docstring), the predictor of that
    component uses the implicit-Euler excess e*, the corrector the trapezoidal e', and
    ``u'_i = a_i + dt phi2 (N1 - N0) + dt phi1 (g e* - g e) w0`` with ``N0 = n0 - g e w0`` and
    ``N1 = n1 - g e' w1``: the same as ``e^z u + dt (phi1 - phi2) N0 + dt phi2 N1``."""

    name = "etdrk2"
    stages = 2
    arrays = (4, 3)
    STAGE = "e * u + dt * phi1 * nu"
    ERROR = "dt * phi2 * (n1i - n0i)"    # the corrector's increment (the adaptive error)
    CORRECT = "ai + " + ERROR
    STAGE_COUPLED = coupled(STAGE, nu=("gs", "w0"))
    # the implicit predictor's share: dt phi1 (g e* - g e) w0
    ERROR_COUPLED = coupled(ERROR, n1i=("g1", "w1"), n0i=("g0", "w0")) + " + dt * phi1 * (gs - g0) * w0"
    CORRECT_COUPLED = "ai + " + ERROR_COUPLED

    def _make(self, z):
        phi1, phi2 = _phi_functions(self.xp, z)
        return (self.xp.exp(z), phi1, phi2)

    def _stages(self, state, t, nonlinear):
        """(a, N(u), N(a), the coupling's scalars or None): the predictor and both right-hand
        sides."""
        dt, ev = self.dt, self.grid.backend.evaluate
        n0 = as_rhs(nonlinear(state, t))
        c0 = n0.coupling
        if c0 is not None:
            e_star = self.solve_excess(c0)
        a = [None] * len(state)
        if c0 is not None:
            i = c0.index
            e, phi1, _ = self.factors(i)
            v = {"e": e, "u": state[i], "dt": dt, "phi1": phi1, "nu": n0.arrays[i],
                 "gs": c0.gain * e_star, "w0": c0.w}
            a[i] = ev(self.STAGE_COUPLED, v, out=self.grid.recycled_spectral())
        for group in self.groups(None if c0 is None else c0.index):
            e, phi1, _ = self.factors(group[0])
            a_group = [self.grid.recycled_spectral() for _ in group]
            self.grid.backend.evaluate_each(
                self.STAGE, {"e": e, "dt": dt, "phi1": phi1},
                [{"u": state[i], "nu": n0.arrays[i]} for i in group], a_group)
            for i, ai in zip(group, a_group):
                a[i] = ai
        n1 = as_rhs(nonlinear(a, t + dt))
        scalars = None
        if c0 is not None:
            c1 = n1.coupling
            g = c0.gain
            e_new = self.solve_excess(c0, c1)
            scalars = {"index": c0.index, "g0": g * c0.excess, "gs": g * e_star,
                       "g1": g * e_new, "w0": c0.w, "w1": c1.w}
        return a, n0.arrays, n1.arrays, scalars

    def _correct_vars(self, i, ai, n0i, n1i, scalars):
        """(update text, variables) of the corrector of component i."""
        v = {"ai": ai, "dt": self.dt, "phi2": self.factors(i)[2], "n1i": n1i, "n0i": n0i}
        if scalars is not None and i == scalars["index"]:
            v.update(phi1=self.factors(i)[1], **{k: scalars[k] for k in ("g0", "gs", "g1", "w0", "w1")})
            return self.CORRECT_COUPLED, v
        return self.CORRECT, v

    def _correct(self, i, ai, n0i, n1i, scalars=None):
        text, v = self._correct_vars(i, ai, n0i, n1i, scalars)
        return self.grid.backend.evaluate(text, v, out=n1i)

    def _advance(self, state, t, nonlinear):
        a, n0, n1, sc = self._stages(state, t, nonlinear)
        coupled = None if sc is None else sc["index"]
        if coupled is not None:
            self._correct(coupled, a[coupled], n0[coupled], n1[coupled], sc)
        for group in self.groups(coupled):     # the corrector written over N(a)
            self.grid.backend.evaluate_each(
                self.CORRECT, {"dt": self.dt, "phi2": self.factors(group[0])[2]},
                [{"ai": a[i], "n1i": n1[i], "n0i": n0[i]} for i in group], [n1[i] for i in group])
        return list(n1)


class AdaptiveETDRK2(ETDRK2):
    """ETDRK2 with its embedded first-order (ETD Euler) solution as error estimate.

    The difference of the two is ``E = dt phi2 (N(a) - N(u))`` (``ERROR``), available at no
    extra right-hand side; with a coupling, the difference of the corrector and the predictor
    (whose coupled mode is implicit Euler, so the estimate stays bounded where an explicit
    Euler's would not).  The error of a step is ``norm(grid, differences, state)`` of the
    components' E_i (default :func:`relative_rms`, ``max_i RMS(E_i) / RMS(state[0])``); a
    step is accepted when it is <= ``tol`` (a norm must not write into the differences).  The next
    step is ``dt * clip(0.9 (tol/err)^(1/2), 0.2, 1.5)`` (no growth right after a rejection),
    at most ``dt_max``.
    """

    name = "adaptive"
    adaptive = True
    ADD_ERROR = "ai + d"     # = CORRECT, given d = ERROR (the product binds first)
    tabulate = True      # a new dt every step: its factors from the k^2 table (k2_table)
    arrays = (6, 12)     # the factors of the last FACTOR_CACHE step sizes

    def __init__(self, grid, linear, dt, tol=1e-4, dt_max=1.0, dt_min=1e-8, norm=None):
        self.tol, self.dt_max, self.dt_min = float(tol), float(dt_max), float(dt_min)
        self.norm = relative_rms if norm is None else norm
        super().__init__(grid, linear, dt)
        self.accepted = self.rejected = 0
        self._just_rejected = False

    def step(self, state, t, nonlinear, dt=None):
        """One trial step of ``dt`` (default ``dt_next``); sets ``dt_next`` from its error."""
        self.set_dt(self.dt_next if dt is None else dt)
        dt, ev = self.dt, self.grid.backend.evaluate
        a, n0, n1, sc = self._stages(state, t, nonlinear)
        new = []

        def differences():
            # each E_i before its corrector overwrites n1i: one difference alive at a time
            for i, (ai, n0i, n1i) in enumerate(zip(a, n0, n1)):
                text, v = self._correct_vars(i, ai, n0i, n1i, sc)
                plain = text is self.CORRECT
                d = ev(self.ERROR if plain else self.ERROR_COUPLED, v,
                       out=self.grid.recycled_spectral())
                yield d
                # CORRECT is ai + (ERROR): from the difference itself, the same bits, one pass
                # reading two arrays instead of four (not the coupled text: its sum associates
                # as (ai + x) + y)
                new.append(ev(self.ADD_ERROR, {"ai": ai, "d": d}, out=n1i) if plain
                           else ev(text, v, out=n1i))

        pending = differences()
        err = float(self.norm(self.grid, pending, state))
        for _ in pending:             # a norm that stopped early: the correctors still run
            pass
        ratio = err / self.tol
        fac = FAC_MAX if ratio == 0 else min(FAC_MAX, max(0.2, 0.9 * ratio ** -0.5))
        if ratio <= 1.0:
            if self._just_rejected:
                fac = min(fac, 1.0)
            self._just_rejected = False
            self.dt_next = min(self.dt_max, dt * fac)
            self.accepted += 1
            return StepResult(new, err, True)
        self._just_rejected = True
        self.dt_next = dt * min(fac, 0.9)
        self.rejected += 1
        return StepResult(state, err, False)


# hybrid holds both: per component the larger of their arrays, and sbdf2's solve
Hybrid.arrays = tuple(max(a, b) for a, b in zip(AdaptiveETDRK2.arrays, SBDF2.arrays))
Hybrid.real_arrays = SBDF2.real_arrays

SCHEMES = {"paper": PaperScheme, "etdrk2": ETDRK2, "adaptive": AdaptiveETDRK2, "sbdf2": SBDF2,
           "hybrid": Hybrid}


def make_integrator(name, grid, linear, dt, tol=1e-4, dt_max=1.0, dt_min=1e-8, norm=None,
                    krylov_rtol=1e-2, split=None):
    """The integrator ``name`` of :data:`SCHEMES`; ``tol``, ``dt_max``, ``dt_min`` and the
    error ``norm`` (default :func:`relative_rms`) are the adaptive ones' (``krylov_rtol``:
    sbdf2's; ``split``: hybrid's, the callable that makes the right-hand side leave out its
    implicit part or keep it, e.g. the model's ``split_drift``)."""
    try:
        cls = SCHEMES[name]
    except KeyError:
        raise ValueError(f"time.scheme = {name!r}: allowed values are {', '.join(SCHEMES)}") from None
    if cls is Hybrid:
        if split is None:
            raise ValueError("time.scheme = 'hybrid': make_integrator needs split= (the "
                             "right-hand side's implicit part on request)")
        kw = dict(dt_max=dt_max, dt_min=dt_min, norm=norm)
        return Hybrid(make_integrator("adaptive", grid, linear, dt, tol=tol, **kw),
                      make_integrator("sbdf2", grid, linear, dt, krylov_rtol=krylov_rtol,
                                      tol=tol * Hybrid.SECOND_TOL, **kw),
                      split)
    if getattr(cls, "implicit", False):
        return cls(grid, linear, dt, tol=tol, dt_max=dt_max, dt_min=dt_min, norm=norm,
                   krylov_rtol=krylov_rtol)
    if cls.adaptive:
        return cls(grid, linear, dt, tol=tol, dt_max=dt_max, dt_min=dt_min, norm=norm)
    return cls(grid, linear, dt)
