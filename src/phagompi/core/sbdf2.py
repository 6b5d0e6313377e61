"""SBDF2: second-order semi-implicit backward differentiation, variable step, controlled, with
a part of the right-hand side implicit through a Krylov solve.

For ``du/dt = L u + J(u) + E(u)``, ``L = -D k^2 - c`` diagonal (per component, as for the
other schemes), ``J`` linear in the component it acts on (an :class:`Implicit`, which the
right-hand side's arrays ``E`` leave out) and the volume constraint's rank-one coupling
``-g w (Int u - I0)`` (a :class:`~phagompi.core.timesteppers.Coupling`), a step of ``h`` after
one of ``h_old`` (``om = h / h_old``; Wang & Ruuth 2008, J. Comput. Math. 26, 838) is

    gam u' - h (L u' + J*(u') - g w* (Int u' - I0)) = (1 + om) u - om^2/(1 + om) u_old
                                                      + h ((1 + om) E - om E_old),

with ``gam = (1 + 2 om)/(1 + om)`` (solved divided by it: ``c = h / gam``), and ``J*`` and
``w*`` made from J's coefficients and from w extrapolated linearly to the new time,
``(1 + om) x - om x_old`` (J is linear in them too: the model's drift is linear in the
velocity).  The first step after a start or a :meth:`SBDF2.reset` is IMEX Euler (om = 0).
Components without J or coupling are a diagonal solve; the one with them is solved for
``x = (1 + c D k^2 + c c0) u'`` on the physical grid by GMRES (:func:`~phagompi.core.krylov.
gmres`, right-preconditioned by that diffusion solve), from the linear extrapolation of the
last two states, its residual reduced by ``krylov_rtol``; a solve that does not converge in
its cycles rejects the step (halved).

**Error control as the default's.**  The estimate of a step is ``om/(1 + om) (u' - (u + om
(u - u_old)))``: the distance from the linear extrapolation, which for any step ratio is
``h^2/2 u''`` to leading order, the same quantity as the ``adaptive`` scheme's (ETDRK2 against
its embedded ETD Euler), in the same norm, against the same ``time.tol``, with the same
controller (``0.9 (tol/err)^(1/2)`` within [0.2, 1.5], no growth right after a rejection, at
most ``dt_max``; the growth cap is taken from the step proposed, where the time loop cut the
step to reach an output, and the step ratio stays below ``max_ratio``).  So the two take the same steps where accuracy limits them; where the
explicit scheme's stability limits its step (the late phase of a run: docs/benchmarks.md) this
one does not.  Its own truncation error is third order per step; the estimate is a bound of
the first-order kind, as the default's is.  Variable-step BDF2 is zero-stable for step ratios
below 1 + sqrt 2: ``max_ratio`` (2) is what the time loop keeps to (:class:`~phagompi.simulation.
loop.Simulation`).

A two-step method: the state of the step before is part of the integrator's state.
:meth:`history` gives what a checkpoint keeps (that state, its time and the step from it);
:meth:`restore` makes the rest again from it (its right-hand side: the same function of the
same numbers, so the same bits), so a run restarts bit for bit.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

from phagompi.core.krylov import gmres
from phagompi.core.stepping import FAC_MAX, StepResult, as_rhs, relative_rms

OMEGA_MAX = 2.0      # the largest step ratio h / h_old taken (zero-stable below 1 + sqrt 2)


class Implicit(NamedTuple):
    """The part ``J(u) = apply(coefficients, u_hat)`` (a physical array; it may be one held
    array reused from call to call) of component ``index`` that an Rhs's arrays leave out:
    linear in u and in ``coefficients`` (physical arrays made from the state)."""

    index: int
    coefficients: tuple
    apply: Callable


class _Point(NamedTuple):
    """What a step from ``state`` needs of it, made once (a rejected step retries it)."""

    state: list
    t: float
    explicit: list              # the right-hand side's arrays (spectral): E
    coefficients: tuple         # J's coefficients (physical)
    apply: Callable | None
    index: int | None           # the component with J or the coupling
    coupling: object            # Coupling or None
    w: object                   # the coupling's w, physical (None without it)
    target: float               # I0 = Int u - excess


class SBDF2:
    """Variable-step SBDF2 with its step controlled; see the module docstring."""

    name = "sbdf2"
    stages = 1           # right-hand sides per step (the Krylov products are counted apart)
    adaptive = True
    implicit = True      # its right-hand side leaves out the model's implicit part (Implicit)
    tabulate = False
    max_ratio = OMEGA_MAX
    # per component: state, the state before, E, E before, the update and the estimate;
    # factors: none cached (1 + c D k^2 is made per step)
    arrays = (6, 1)
    #: the restart of GMRES (real arrays beyond the model's: :meth:`real_arrays`)
    RESTART = 20

    def __init__(self, grid, linear, dt, tol=1e-4, dt_max=1.0, dt_min=1e-8, norm=None,
                 krylov_rtol=1e-2):
        self.grid, self.xp = grid, grid.xp
        self.linear = list(linear)
        self.tol, self.dt_max, self.dt_min = float(tol), float(dt_max), float(dt_min)
        self.norm = relative_rms if norm is None else norm
        self.krylov_rtol = float(krylov_rtol)
        self.dt = self.dt_next = self.dt_first = float(dt)
        self.accepted = self.rejected = 0
        self.products = self.solves = self.failed_solves = 0
        self._just_rejected = False
        self._old, self.h_old, self._here = None, None, None
        self._work = None

    @classmethod
    def real_arrays(cls):
        """Real arrays beyond the model's: the workspace of :meth:`_held` (the Krylov basis,
        solution and scratch, RESTART + 3; the right-hand side, guess and w*; J's coefficients
        extrapolated, 3) and, in the two points kept, J's coefficients (2 x 3) and w (2)."""
        return cls.RESTART + 3 + 3 + 3 + 6 + 2

    # ------------------------------------------------------------------ history
    def reset(self):
        """Forget the step before (the right-hand side changed: a body appeared): the next step
        is IMEX Euler, with no estimate, so no longer than the first step of a run (``dt``)."""
        self._old, self.h_old, self._here = None, None, None
        self.dt_next = min(self.dt_next, self.dt_first)

    def history(self):
        """(the state of the step before, its time, the step from it) or None (first step)."""
        if self._old is None:
            return None
        return self._old.state, self._old.t, self.h_old

    def restore(self, state_old, t_old, h_old, nonlinear):
        """Take up ``history()``'s values again (a restart): its right-hand side made anew."""
        self._old, self.h_old, self._here = self._point(state_old, t_old, nonlinear), h_old, None

    def _point(self, state, t, nonlinear):
        if self._here is not None and self._here.state is state:
            return self._here
        g = self.grid
        rhs = as_rhs(nonlinear(state, t), implicit=True)
        imp, cp = rhs.implicit, rhs.coupling
        if imp is not None and cp is not None and imp.index != cp.index:
            raise ValueError("sbdf2: the implicit part and the coupling act on different components")
        index = imp.index if imp is not None else (None if cp is None else cp.index)
        w = target = None
        if cp is not None:
            w = g.backward(cp.w)
            target = g.spectral_integrals(state[cp.index])[0] - cp.excess
        self._here = _Point(state, t, rhs.arrays, () if imp is None else tuple(imp.coefficients),
                            None if imp is None else imp.apply, index, cp, w, target)
        return self._here

    # ------------------------------------------------------------------ one step
    SOURCE = "s * (a * u - q * uo) + c * (a * e - b * eo)"    # the implicit component's
    UPDATE = f"({SOURCE}) / P"                                   # a diagonal component's
    ESTIMATE = "f * (n - (a * u - b * uo))"

    def step(self, state, t, nonlinear, dt=None):
        """One trial step of ``dt`` (default ``dt_next``) from ``state`` at ``t``: a
        StepResult; sets ``dt_next`` from its error (see the module docstring)."""
        proposed = self.dt_next          # what the controller proposed: dt may be cut from it
        h = proposed if dt is None else float(dt)
        self.dt = h
        g, xp, ev = self.grid, self.xp, self.grid.backend.evaluate
        here = self._point(state, t, nonlinear)
        old = self._old
        om = 0.0 if old is None else h / self.h_old
        gam = (1.0 + 2.0 * om) / (1.0 + om)
        c = h / gam
        names = {"s": 1.0 / gam, "a": 1.0 + om, "q": om * om / (1.0 + om), "b": om, "c": c}
        prev = old if old is not None else here      # om = 0: the terms of the step before vanish
        solve = {}
        for coef in set(self.linear):
            solve[coef] = 1.0 + c * (coef[0] * g.k2 + coef[1])
        new = []
        for k, (u, uo, e, eo) in enumerate(zip(state, prev.state, here.explicit, prev.explicit)):
            v = dict(names, u=u, uo=uo, e=e, eo=eo, P=solve[self.linear[k]])
            if k == here.index:
                new.append(ev(self.SOURCE, v, out=g.recycled_spectral()))
            else:
                new.append(ev(self.UPDATE, v, out=g.recycled_spectral()))
        if here.index is not None:
            done = self._implicit(here, prev, om, c, new, solve[self.linear[here.index]])
            if not done:
                self.failed_solves += 1
                self.rejected += 1
                self._just_rejected = True
                self.dt_next = 0.5 * h
                return StepResult(state, math.inf, False)
        if old is None:                   # no estimate without the step before: accepted
            self._accept(here, h, h)
            return StepResult(new, math.nan, True)
        f = om / (1.0 + om)

        def differences():
            for n, u, uo in zip(new, state, old.state):
                yield ev(self.ESTIMATE, dict(names, f=f, n=n, u=u, uo=uo),
                         out=g.recycled_spectral())

        err = float(self.norm(g, differences(), state))
        ratio = err / self.tol
        fac = math.inf if ratio == 0 else max(0.2, 0.9 * ratio ** -0.5)
        if ratio <= 1.0:
            # the growth cap relative to the step proposed (a step cut to reach an event
            # grows back to it at once), and the step ratio below max_ratio
            grow = min(h * fac, FAC_MAX * max(h, proposed), self.max_ratio * h)
            if self._just_rejected:
                grow = min(grow, h)
            self._accept(here, h, min(self.dt_max, grow))
            return StepResult(new, err, True)
        self._just_rejected = True
        self.dt_next = h * min(fac, 0.9)
        self.rejected += 1
        return StepResult(state, err, False)

    def _accept(self, here, h, dt_next):
        self._just_rejected = False
        self._old, self.h_old, self._here = here, h, None
        self.dt_next = dt_next
        self.accepted += 1

    def _held(self, n_coeffs):
        """The physical arrays a solve works in, made once: the Krylov workspace (basis,
        solution, scratch), the right-hand side and the guess, w* and J's coefficients
        extrapolated; and the spectral u' of a product."""
        if self._work is None or len(self._work["coeffs"]) != n_coeffs:
            g = self.grid
            self._work = {"krylov": [g.empty() for _ in range(self.RESTART + 3)],
                          "rhs": g.empty(), "x0": g.empty(), "cw": g.empty(),
                          "coeffs": [g.empty() for _ in range(n_coeffs)],
                          "u_hat": g.empty_spectral()}
        return self._work

    EXTRAPOLATE = "a * x - b * y"
    PRODUCT = {(False, False): "x", (True, False): "x - c * J", (False, True): "x + s * cw",
               (True, True): "x - c * J + s * cw"}

    def _implicit(self, here, prev, om, c, new, P):
        """Solve for the component with J and the coupling (its source in ``new``, replaced
        by its new value): GMRES on x = P u' (physical).  Returns False where it failed."""
        g, xp, ev = self.grid, self.xp, self.grid.backend.evaluate
        i = here.index
        ab = {"a": 1.0 + om, "b": om}
        held = self._held(len(here.coefficients))
        coeffs = [ev(self.EXTRAPOLATE, dict(ab, x=x, y=y), out=o)
                  for x, y, o in zip(here.coefficients, prev.coefficients, held["coeffs"])]
        rhs = g.backward(new[i], held["rhs"], overwrite_input=True)
        cw = None
        if here.coupling is not None:
            cw = ev("k * (a * x - b * y)", dict(ab, k=c * here.coupling.gain, x=here.w, y=prev.w),
                    out=held["cw"])
            rhs += here.target * cw
        apply, u_hat = here.apply, held["u_hat"]
        text = self.PRODUCT[apply is not None, cw is not None]

        def product(x, out):
            xp.divide(g.forward(x, u_hat), P, out=u_hat)
            v = {"x": x, "c": c}
            if cw is not None:
                v.update(s=g.spectral_integrals(u_hat)[0], cw=cw)
            if apply is not None:
                v["J"] = apply(coeffs, u_hat)
            return ev(text, v, out=out)

        guess = ev("(a * u - b * uo) * P", dict(ab, u=here.state[i], uo=prev.state[i], P=P),
                   out=g.recycled_spectral())
        x0 = g.backward(guess, held["x0"], overwrite_input=True)
        sol = gmres(product, rhs, x0, g.comm, xp, rtol=self.krylov_rtol, restart=self.RESTART,
                    work=held["krylov"], weights=g.point_weights)
        self.products += sol.products
        self.solves += 1
        if not sol.converged or not g.all_finite(sol.x):
            return False
        out = g.forward(sol.x, new[i], overwrite_input=True)
        out /= P
        return True
