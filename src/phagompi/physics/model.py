"""The phase-field model of phagocytosis: eqs. (1)-(2) of Winkler et al. (2023).

    d rho/dt = D_rho Lap rho - rho (1 - rho) (delta[rho] - rho) - alpha p.grad rho
               - sum_b kappa_b grad Phi_b . grad rho - rho sum_b lambda_b Phi_b^2
               [+ D_rho c |grad rho|,  c = -div(grad rho / |grad rho|)]            (1)
    d p/dt   = D_p Lap p - sum_b beta_b Psi_b P_b(grad rho) - p / tau - (sum_b Phi_b^2) p  (2)

    delta[rho] = 1/2 + mu (Int rho d^3r - V0),   P_b = I - n_b n_b,
    n_b = grad Phi_b / sqrt(|grad Phi_b|^2 + eps_b^2).

Units: microns and seconds.  Every static body b (each particle, the substrate) brings its
own Phi_b, Psi_b, kappa_b, beta_b, lambda_b and its own projector; the body terms are summed,
so one particle gives eqs. (1)-(2) exactly.  The regularisation eps_b = projector_eps *
max|grad Phi_b| makes n_b vanish smoothly where grad Phi_b does, instead of carrying unit
vectors of round-off noise far from the body.

Each term is written once, in :mod:`phagompi.physics.terms`, with the rule saying when it is
on and the binding of the body fields it reads; when the set of active bodies changes
(:meth:`PhagocytosisModel.activate`) this module applies those rules, generates the texts of
the terms that are on, gives their names values (the bindings, and its :class:`WorkArrays`),
and evaluates them.  The linear parts (diffusion, and -p/tau) are handed to the time
integrator as constant coefficients; :meth:`PhagocytosisModel.nonlinear` returns the spectral
coefficients of every other term, with the volume constraint's coupling when the integrator
treats it implicitly.  :func:`held_arrays` counts the real arrays all this holds, for the
memory estimate.  The model knows nothing of the integrator.

Cost of one right-hand side (one particle with actin, the common case): 7 backward transforms
(rho, the three components of grad rho, p) and 4 forward ones (the rho terms, the three actin
components), a fifth forward one for w = rho (1 - rho) with the implicit volume constraint
(the default; an output of the fused loop, else a pass of its own), plus 6 backward ones for
the Hessian when the surface-tension correction is on; 7 spectral passes to feed them (a copy
of rho_hat and of each p_hat, because FFTW's complex-to-real transform destroys its input, and i k rho_hat per gradient component); one
reduction (delta, or the three integrals of the implicit constraint); and the element-wise
passes, each written into a work array that its forward transform may then destroy: one compiled loop for every term (engine numba), or
1 + (bodies with actin sources) + 3 passes (numexpr, CUDA: the rho terms, each s_b, the three
actin components).  The work arrays are allocated once per set of active bodies.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from phagompi.core.basis import SCALAR, VECTOR
from phagompi.core.kernels import expressions, jit
from phagompi.core.sbdf2 import Implicit
from phagompi.core.timesteppers import Coupling, Rhs, relative_rms
from phagompi.physics import terms
from phagompi.physics.parameters import Parameters
from phagompi.physics.static_fields import interface_width

__all__ = ["Body", "Parameters", "PhagocytosisModel", "WorkArrays", "held_arrays"]

_log = logging.getLogger("phagompi.kernels")

#: real arrays :meth:`PhagocytosisModel.drift` holds (u, grad u, J(u))
DRIFT_ARRAYS = 5

#: the parity of each state component (rho, p_x, p_y, p_z) on mirrored axes
STATE_PARITY = (SCALAR, *VECTOR)

#: how the integrator may treat the volume constraint (``numerics.constraint``)
CONSTRAINTS = ("implicit", "explicit")


@dataclass
class Body:
    """One static body with its phase fields and coefficients (arrays on the physical layout)."""

    name: str
    kind: str                   # "particle" or "substrate"
    Phi: object
    Psi: object                 # the same array as Phi unless the scene gives its own D_psi
    kappa: float
    beta: float
    lam: float
    appear_time: float = 0.0
    index: int | None = None    # particle index
    normal: tuple | None = field(default=None, repr=False)   # given, or made from grad Phi
    grad: tuple | None = field(default=None, repr=False)
    actin_sink: bool = True     # False drops its -Phi^2 p (the reduced model's comparison run)


def body_arrays(body, own_psi=False):
    """Real arrays a body holds once the model has prepared it (:meth:`PhagocytosisModel.
    add_body`): Phi (and Psi when ``own_psi``), grad Phi, and the normal of an actin source."""
    return 1 + own_psi + 3 + (3 if body.beta > 0 and body.normal is None else 0)


class WorkArrays:
    """The physical work arrays of one right-hand side, by what they hold: rho, grad rho, p
    (empty without actin), a scratch array the forward transforms may destroy, and one more
    per actin source beyond the first (each s_b of the separate passes: s_0 takes rho's)."""

    def __init__(self, grid, evolve_actin, sources):
        self.rho = grid.empty()
        self.grad = tuple(grid.empty() for _ in range(3))
        self.p = tuple(grid.empty() for _ in range(3)) if evolve_actin else ()
        self.scratch = grid.empty()
        self.extra = [grid.empty() for _ in range(max(0, sources - 1))]

    @staticmethod
    def count(evolve_actin, sources):
        return 5 + 3 * evolve_actin + max(0, sources - 1)

    def fits(self, evolve_actin, sources):
        return len(self.p) == 3 * evolve_actin and len(self.extra) >= max(0, sources - 1)

    def temporaries(self, sources):
        """Where each s_b goes: rho's array (free once the rho terms are done), then the extras."""
        return ([self.rho] + self.extra)[:sources]


def held_arrays(params, bodies, evolve_actin, own_psi=0):
    """Real arrays the model of ``bodies`` (all of them active, the peak) holds: the bodies'
    fields (``own_psi`` of them with a Psi of their own), the bindings of the terms that are
    on (:func:`terms.held_arrays`) and the work arrays.  What the memory estimate counts."""
    setting = terms.Setting(params, evolve_actin, tuple(bodies))
    sources = len(terms.ACTIN_SOURCE.selected(bodies)) if terms.ACTIN_SOURCE.is_on(setting) else 0
    return (sum(body_arrays(b) for b in bodies) + own_psi + terms.held_arrays(setting)
            + WorkArrays.count(evolve_actin, sources))


class PhagocytosisModel:
    """Right-hand side of eqs. (1)-(2) on one grid, for a set of static bodies.

    State: the list of spectral arrays ``[rho_hat]`` or ``[rho_hat, px_hat, py_hat, pz_hat]``
    (actin is not evolved when alpha and every beta vanish).  ``constraint``: how the
    integrator treats the volume constraint (``numerics.constraint``: ``"implicit"``, the
    default, or ``"explicit"``).  ``log``: where the one line saying which engine evaluates
    the terms goes (default: the ``phagompi.kernels`` logger).
    """

    def __init__(self, grid, ops, params: Parameters, bodies, V0, constraint="implicit",
                 log=None):
        if constraint not in CONSTRAINTS:
            raise ValueError(f"numerics.constraint = {constraint!r}: allowed values are "
                             f"{', '.join(CONSTRAINTS)}")
        self.grid, self.ops, self.xp = grid, ops, grid.xp
        self.params = params
        self.constraint = constraint
        self.bodies = list(bodies)
        self.V0 = float(V0)
        self.evolve_actin = params.alpha > 0 or any(b.beta > 0 for b in self.bodies)
        self.names = ["rho", "px", "py", "pz"] if self.evolve_actin else ["rho"]
        for b in self.bodies:
            self._prepare_body(b)
        g = 1.0 / (2.0 * interface_width(params.D_rho))  # max slope of the planar profile
        self._eps_rho = params.projector_eps * g
        # the one choice of engine: the backend's; the fused loop where it is numba
        self.engine = grid.backend.engine
        self._fuse = (self.engine == "numba" and self.evolve_actin
                      and not params.surface_tension_correction)
        line = f"kernels: {grid.backend.describe()}"
        asked = grid.backend.why in ("", "PHAGOMPI_JIT=0")   # else a library is missing: warn
        (log or (_log.info if asked else _log.warning))(
            line + ("; the right-hand side in one fused loop" if self._fuse else ""))
        self.active = []
        self._work = None
        self.implicit_drift = False     # rho's drift handed to the integrator (split_drift)
        self._drift_work = None
        self.activate(0.0)

    # ---------------------------------------------------------------- set-up
    def linear_coefficients(self):
        """(D, c) per state component: the linear part D Lap u - c u, treated exactly."""
        lin = [terms.linear_coefficients(self.params, "rho")]
        if self.evolve_actin:
            lin += [terms.linear_coefficients(self.params, "p")] * 3
        return lin

    def error_norm(self, grid, differences, state):
        """The adaptive integrator's error of a step: each field's RMS error relative to the
        RMS of rho (:func:`~phagompi.core.timesteppers.relative_rms`)."""
        return relative_rms(grid, differences, state)

    def _prepare_body(self, b):
        grid, xp = self.grid, self.xp
        b.grad = self.ops.gradient(grid.forward(b.Phi))
        if b.beta > 0 and b.normal is None:
            mag2 = b.grad[0] ** 2 + b.grad[1] ** 2 + b.grad[2] ** 2
            eps = self.params.projector_eps * grid.max(xp.sqrt(mag2))
            inv = 1.0 / xp.sqrt(mag2 + eps * eps)
            b.normal = tuple(xp.multiply(gc, inv, out=grid.empty()) for gc in b.grad)

    def add_body(self, body):
        """Add a body presented later (its appear_time); it joins at the next :meth:`activate`."""
        self._prepare_body(body)
        self.bodies.append(body)
        if body.beta > 0 and not self.evolve_actin:
            raise ValueError("a body with beta > 0 cannot join a run that does not evolve actin")

    def activate(self, t):
        """Switch on the bodies whose appear_time has come; bind the terms that are then on
        (each by its own rule, :func:`terms.activate`) and generate their texts."""
        active = [b for b in self.bodies if b.appear_time <= t]
        if [id(b) for b in active] == [id(b) for b in self.active] and t > 0:
            return False
        self.active = active
        self._bind(active)
        return True

    def split_drift(self, on=True):
        """Leave rho's drift, the terms with an implicit share (:attr:`terms.Term.implicit`:
        ratcheting, adhesion, excluded volume), J(rho) = -(alpha p + a) . grad rho - lamPhi2 rho,
        out of :meth:`nonlinear`'s arrays and hand it over as an
        :class:`~phagompi.core.sbdf2.Implicit` part (for ``sbdf2``), or (``on`` False) put it
        back."""
        if bool(on) != self.implicit_drift:
            self.implicit_drift = bool(on)
            self._bind(self.active)

    def _bind(self, active):
        """Bind the terms on for the bodies ``active`` and generate their texts."""
        setting = terms.Setting(self.params, self.evolve_actin, tuple(active))
        self.active_terms, bound, selected = terms.activate(setting)
        # the fields the bindings make go into the grid's own arrays (each in its own cache
        # slot: at 256^3 the fused loop ran 8x slower with them all at one page offset),
        # one at a time; the bodies' normals are made there already (borrowed, not copied);
        # a field bound to two names (one source's beta Psi and the sum) stays one array
        borrowed = {id(n) for b in active for n in (b.normal or ())}
        adopted = {}            # id -> (the value, held so that its id stays its own; the copy)
        for name, value in bound.items():
            if getattr(value, "ndim", 0) == 3 and id(value) not in borrowed:
                if id(value) not in adopted:
                    adopted[id(value)] = (value, self.grid.adopt(value))
                bound[name] = adopted[id(value)][1]
        sources = len(selected.get("actin_source", ()))
        pointwise = [n for n in self.active_terms if not terms.TERMS[n].spectral]
        split = [n for n in pointwise if self.implicit_drift and terms.TERMS[n].implicit]
        self._rho_text = terms.rho_expression(
            [n for n in pointwise if terms.TERMS[n].equation == "rho" and n not in split])
        self._velocity_texts, self._drift_text = terms.drift_expressions(split)
        self._temps, self._actin_texts = ([], [None] * 3)
        if self.evolve_actin:
            self._temps, self._actin_texts = terms.actin_expressions(
                [n for n in pointwise if terms.TERMS[n].equation == "p"], sources)

        # the values of the names the texts read: the work arrays, the bound body fields
        if self._work is None or not self._work.fits(self.evolve_actin, sources):
            self._work = WorkArrays(self.grid, self.evolve_actin, sources)
        work = self._work
        v = {"alpha": self.params.alpha, "delta": 0.5, "rho": work.rho}
        v.update(zip(("gx", "gy", "gz"), work.grad))
        v.update(zip(("px", "py", "pz"), work.p))
        v.update(bound)
        v.update((name, s) for (name, _), s in zip(self._temps, work.temporaries(sources)))
        self._variables = v
        self._check_contract()
        self._loop = None
        if self._fuse:
            # with the implicit constraint, w = rho (1 - rho) is the loop's fifth output
            self._loop = jit.FusedLoop(self._temps, [self._rho_text] + [
                e or "0.0 * gx" for e in self._actin_texts]
                + [terms.DOUBLE_WELL_WEIGHT] * self.implicit_constraint)

    def _check_contract(self):
        """Every name the generated texts read has a value (the registry's contract)."""
        local = {n for n, _ in self._temps}
        for text in self.expressions().values():
            missing = [n for n in expressions.variables(text)
                       if n not in self._variables and n not in local]
            if missing:
                raise KeyError(f"{text!r}: no value for {', '.join(missing)}")

    def expressions(self):
        """The element-wise texts :meth:`nonlinear` evaluates, by what they compute: ``rho``
        (every element-wise rho term, summed), each temporary ``s_b``, and the actin
        components ``px``, ``py``, ``pz`` that have a term."""
        out = {"rho": self._rho_text}
        out.update(self._temps)
        out.update((n, e) for n, e in zip(("px", "py", "pz"), self._actin_texts) if e)
        return out

    def volume_constraint(self, rho):
        """delta[rho] = 1/2 + mu (Int rho - V0)."""
        return 0.5 + self.params.mu * (self.grid.integral(rho) - self.V0)

    @property
    def implicit_constraint(self):
        """True when the integrator treats the volume constraint (``constraint = "implicit"``,
        mu > 0): the right-hand side then holds the terms at delta = 1/2 and a
        :class:`~phagompi.core.timesteppers.Coupling` with the stiff rank-one rest
        -mu w (Int rho - V0), w = rho (1 - rho)."""
        return self.constraint == "implicit" and self.params.mu > 0

    def actin_source_and_sink(self, grad_rho, p):
        """The three components of -sum_b beta_b Psi_b P_b(grad rho) - (sum_b Phi_b^2) p
        (:data:`terms.ACTIN_SOURCE`, :data:`terms.ACTIN_SINK`; -p/tau is in the linear part),
        in new arrays."""
        v = dict(self._variables)
        v.update(zip(("gx", "gy", "gz"), grad_rho))
        v.update(zip(("px", "py", "pz"), p))
        self._temporaries(v, [None] * len(self._temps))
        be = self.grid.backend
        return [be.evaluate(e, v) if e else self.grid.zeros() for e in self._actin_texts]

    def _temporaries(self, v, s_out):
        """Each s_b into ``s_out[b]`` (a new array where None): one pass per body."""
        for (name, text), s in zip(self._temps, s_out):
            v[name] = self.grid.backend.evaluate(text, v, out=s)

    # ---------------------------------------------------------------- right-hand side
    def fields(self, state, work=None):
        """Physical rho, grad rho and p (p is None without actin) of a spectral state, into
        ``work`` (:class:`WorkArrays`; new arrays where None)."""
        g = self.grid
        if work is None:
            work = WorkArrays(g, self.evolve_actin, 0)
        rho, grad_rho = self.ops.values_and_gradient(state[0], work.rho, work.grad)
        p = ([g.backward(s, b, parity=c) for s, b, c in zip(state[1:4], work.p, VECTOR)]
             if self.evolve_actin else None)
        return rho, grad_rho, p

    def _fused(self, scratch, out):
        """Every element-wise term in one compiled loop (:class:`jit.FusedLoop`): the same
        texts as the separate passes, so the same bits.  The results go to scratch and to rho,
        gx, gy, and w (the implicit constraint's) to gz (all read before any is written).
        Returns w_hat (None without the implicit constraint), or False: not done (logged
        once)."""
        v = self._variables
        targets = [scratch, v["rho"], v["gx"], v["gy"]] + [v["gz"]] * self.implicit_constraint
        if not self._loop(v, targets):
            _log.warning("kernels: the fused loop does not apply (%s); separate passes instead",
                        self._loop.refused)
            self._loop = None
            return False
        for i, a in enumerate(targets[:4]):
            self.grid.forward(a, out[i], overwrite_input=True, parity=STATE_PARITY[i])
        if self.implicit_constraint:
            return self.grid.forward(targets[4], self.grid.recycled_spectral(),
                                     overwrite_input=True)
        return None

    def nonlinear(self, state, t):
        """Spectral coefficients of every non-linear-constant term of eqs. (1)-(2): an
        :class:`~phagompi.core.timesteppers.Rhs` (with the volume constraint's coupling when
        it is implicit).

        Returns new arrays; the physical work arrays are reused from call to call."""
        g = self.grid
        rho, grad_rho, p = self.fields(state, self._work)
        scratch = self._work.scratch
        v = self._variables
        out = [g.recycled_spectral() for _ in state]   # arrays of earlier steps, where free
        # delta = 1/2 with the implicit constraint: the rest goes to the integrator as the
        # Coupling, with w = rho (1 - rho) (from the fused loop, or a pass of its own first)
        v["delta"] = 0.5 if self.implicit_constraint else self.volume_constraint(rho)
        w_hat = False if self._loop is None else self._fused(scratch, out)
        if w_hat is False:
            if self.implicit_constraint:    # before rho's array is reused
                w_hat = g.forward(g.backend.evaluate(terms.DOUBLE_WELL_WEIGHT, v, out=scratch),
                                  g.recycled_spectral(), overwrite_input=True)
            self._separate_passes(state, grad_rho, scratch, out)
        coupling = None
        if self.implicit_constraint:
            integral, source, weight = g.spectral_integrals(state[0], out[0], w_hat)
            coupling = Coupling(0, self.params.mu, w_hat, integral - self.V0, source, weight)
        implicit = None
        if self._drift_text is not None:      # split_drift: the velocity from this state's p
            vel = tuple(g.backend.evaluate(text, v) for text in self._velocity_texts or ())
            implicit = Implicit(0, vel, self.drift)
        return Rhs(out, coupling, implicit)

    def drift(self, velocity, u_hat):
        """J(u) = -v . grad u - lamPhi2 u on the physical grid (the implicit share of rho's
        drift terms, :func:`terms.drift_expressions`) for the velocity ``velocity`` (three
        physical arrays, or none), into an array held for the next call."""
        if self._drift_work is None:
            self._drift_work = [self.grid.empty() for _ in range(DRIFT_ARRAYS)]
        d = self._drift_work
        u, grad = self.ops.values_and_gradient(u_hat, d[0], d[1:4])
        v = dict(self._variables, rho=u, gx=grad[0], gy=grad[1], gz=grad[2])
        v.update(zip(("vx", "vy", "vz"), velocity))
        return self.grid.backend.evaluate(self._drift_text, v, out=d[4])

    def _separate_passes(self, state, grad_rho, scratch, out):
        """The element-wise terms pass by pass (numexpr, CUDA, or where the fused loop does
        not apply), each into ``scratch`` and then transformed into ``out``."""
        g, v = self.grid, self._variables
        g.backend.evaluate(self._rho_text, v, out=scratch)
        if self.params.surface_tension_correction:
            scratch += terms.surface_tension_correction(g, state[0], grad_rho,
                                                        self._eps_rho, self.params.D_rho)
        g.forward(scratch, out[0], overwrite_input=True)
        if self.evolve_actin:
            self._temporaries(v, [v[n] for n, _ in self._temps])
            for i, text in enumerate(self._actin_texts):
                if text is None:
                    out[1 + i][...] = 0
                    continue
                g.backend.evaluate(text, v, out=scratch)
                g.forward(scratch, out[1 + i], overwrite_input=True, parity=VECTOR[i])
