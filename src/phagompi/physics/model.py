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

Each term is written once, in :mod:`phagompi.physics.terms`; this module sums the body fields
the terms read, generates the texts of the active terms when the set of active bodies changes
(:meth:`PhagocytosisModel.activate`), and evaluates them.  The linear parts (diffusion, and
-p/tau) are handed to the time integrator as constant coefficients;
:meth:`PhagocytosisModel.nonlinear` returns the spectral coefficients of every other term.
The model knows nothing of the integrator.

Cost of one right-hand side (one particle with actin, the common case): 7 backward transforms
(rho, the three components of grad rho, p) and 4 forward ones (the rho terms, the three actin
components), a fifth forward one for w = rho (1 - rho) with the implicit volume constraint
(the default), plus 6 backward ones for the Hessian when the surface-tension correction is on;
7 spectral passes to feed them (a copy of rho_hat and of each p_hat, because FFTW's
complex-to-real transform destroys its input, and i k rho_hat per gradient component); one
reduction (delta, or the three integrals of the implicit constraint); and the element-wise passes, each written into a work array that its
forward transform may then destroy: one compiled loop for every term (engine numba), or
1 + (bodies with actin sources) + 3 passes (numexpr, CUDA: the rho terms, each s_b, the three
actin components).  The work arrays are allocated once per set of active bodies.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from phagompi.core.kernels import expressions, jit
from phagompi.core.timesteppers import Coupling, Rhs
from phagompi.physics import terms
from phagompi.physics.static_fields import interface_width

_log = logging.getLogger("phagompi.kernels")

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


@dataclass(frozen=True)
class Parameters:
    """Model coefficients (the paper's table 1 as defaults)."""

    alpha: float = 4.0
    mu: float = 0.02
    D_rho: float = 0.5
    D_p: float = 0.2
    tau: float = 10.0
    surface_tension_correction: bool = False
    projector_eps: float = 1e-3
    constraint: str = "implicit"    # how the integrator treats delta's mu (Int rho - V0)

    @classmethod
    def from_scene(cls, m, numerics=None):
        return cls(alpha=m["alpha"], mu=m["mu"], D_rho=m["D_rho"], D_p=m["D_p"], tau=m["tau"],
                   surface_tension_correction=m["surface_tension_correction"],
                   projector_eps=m["projector_eps"],
                   constraint=(numerics or {}).get("constraint", "implicit"))


class PhagocytosisModel:
    """Right-hand side of eqs. (1)-(2) on one grid, for a set of static bodies.

    State: the list of spectral arrays ``[rho_hat]`` or ``[rho_hat, px_hat, py_hat, pz_hat]``
    (actin is not evolved when alpha and every beta vanish).  ``log``: where the one line
    saying which engine evaluates the terms goes (default: the ``phagompi.kernels`` logger).
    """

    def __init__(self, grid, ops, params: Parameters, bodies, V0, log=None):
        self.grid, self.ops, self.xp = grid, ops, grid.xp
        self.params = params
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
        self.activate(0.0)

    # ---------------------------------------------------------------- set-up
    def linear_coefficients(self):
        """(D, c) per state component: the linear part D Lap u - c u, treated exactly."""
        lin = [terms.linear_coefficients(self.params, "rho")]
        if self.evolve_actin:
            lin += [terms.linear_coefficients(self.params, "p")] * 3
        return lin

    def _prepare_body(self, b):
        grid, xp = self.grid, self.xp
        b.grad = self.ops.gradient(grid.forward(b.Phi))
        if b.beta > 0 and b.normal is None:
            mag2 = b.grad[0] ** 2 + b.grad[1] ** 2 + b.grad[2] ** 2
            eps = self.params.projector_eps * grid.max(xp.sqrt(mag2))
            inv = 1.0 / xp.sqrt(mag2 + eps * eps)
            b.normal = tuple(gc * inv for gc in b.grad)

    def add_body(self, body):
        """Add a body presented later (its appear_time); it joins at the next :meth:`activate`."""
        self._prepare_body(body)
        self.bodies.append(body)
        if body.beta > 0 and not self.evolve_actin:
            raise ValueError("a body with beta > 0 cannot join a run that does not evolve actin")

    def activate(self, t):
        """Switch on the bodies whose appear_time has come; rebuild the summed body fields and
        the expressions of the active terms."""
        active = [b for b in self.bodies if b.appear_time <= t]
        if [id(b) for b in active] == [id(b) for b in self.active] and t > 0:
            return False
        self.active = active
        adh = [b for b in active if b.kappa > 0]
        adhesion = (tuple(sum(b.kappa * b.grad[i] for b in adh) for i in range(3))
                    if adh else None)
        exc = [b for b in active if b.lam > 0]
        excluded = sum(b.lam * b.Phi ** 2 for b in exc) if exc else None
        sinks = [b for b in active if b.actin_sink]
        sink = sum(b.Phi ** 2 for b in sinks) if sinks and self.evolve_actin else None
        src = [b for b in active if b.beta > 0]
        self._sources = [(b.beta * b.Psi, b.normal) for b in src]
        source_total = sum(c for c, _ in self._sources) if src else None

        # the active terms, and the texts generated from them (once per activation)
        rho_terms = ["double_well"]
        if self.evolve_actin and self.params.alpha > 0:
            rho_terms.append("actin_ratcheting")
        if adhesion is not None:
            rho_terms.append("adhesion")
        if excluded is not None:
            rho_terms.append("excluded_volume")
        p_terms = (["actin_source"] if src else []) + (["actin_sink"] if sink is not None else [])
        self.active_terms = rho_terms + (["surface_tension_correction"]
                                         if self.params.surface_tension_correction else [])
        self.active_terms += p_terms
        self._rho_text = terms.rho_expression(rho_terms)
        self._temps, self._actin_texts = ([], [None] * 3)
        if self.evolve_actin:
            self._temps, self._actin_texts = terms.actin_expressions(p_terms, len(src))

        # the values of the names the texts read: the work arrays and the summed body fields
        work = self._work()
        v = {"alpha": self.params.alpha, "delta": 0.5, "rho": work[0]}
        v.update(zip(("gx", "gy", "gz"), work[1:4]))
        if self.evolve_actin:
            v.update(zip(("px", "py", "pz"), work[4:7]))
        if adhesion is not None:
            v.update(zip(("ax", "ay", "az"), adhesion))
        if excluded is not None:
            v["lamPhi2"] = excluded
        # rho's array is free once the rho terms are done: it takes the first s_b
        s_out = [work[0]] + work[5 + 3 * self.evolve_actin:]
        for b, (coef, n) in enumerate(self._sources):
            v[f"betaPsi{b}"], v[f"s{b}"] = coef, s_out[b]
            v.update(zip((f"n{b}x", f"n{b}y", f"n{b}z"), n))
        if source_total is not None:
            v["betaPsi"] = source_total
        if sink is not None:
            v["Phi2"] = sink
        self._variables = v
        self._check_contract()
        self._loop = None
        if self._fuse:
            self._loop = jit.FusedLoop(self._temps, [self._rho_text] + [
                e or "0.0 * gx" for e in self._actin_texts])
        return True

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

    def rho_expression(self):
        """The fused expression of every active element-wise rho term."""
        return self._rho_text

    def volume_constraint(self, rho):
        """delta[rho] = 1/2 + mu (Int rho - V0)."""
        return 0.5 + self.params.mu * (self.grid.integral(rho) - self.V0)

    @property
    def implicit_constraint(self):
        """True when the integrator treats the volume constraint (``constraint = "implicit"``,
        mu > 0): the right-hand side then holds the terms at delta = 1/2 and a
        :class:`~phagompi.core.timesteppers.Coupling` with the stiff rank-one rest
        -mu w (Int rho - V0), w = rho (1 - rho)."""
        return self.params.constraint == "implicit" and self.params.mu > 0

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
    def fields(self, state, buffers=None):
        """Physical rho, grad rho and p (p is None without actin) of a spectral state."""
        g = self.grid
        if buffers is None:
            buffers = [g.empty() for _ in range(4 + 3 * self.evolve_actin)]
        rho = g.backward(state[0], buffers[0])
        grad_rho = self.ops.gradient(state[0], out=tuple(buffers[1:4]))
        p = ([g.backward(s, b) for s, b in zip(state[1:4], buffers[4:7])]
             if self.evolve_actin else None)
        return rho, grad_rho, p

    def _work(self):
        """The physical work arrays: rho, grad rho, p, a scratch one, one per extra source."""
        need = 5 + 3 * self.evolve_actin + max(0, len(self._sources) - 1)
        work = getattr(self, "_buffers", None)
        if work is None or len(work) < need:
            work = self._buffers = [self.grid.empty() for _ in range(need)]
        return work

    def _fused(self, scratch, out):
        """Every element-wise term in one compiled loop (:class:`jit.FusedLoop`): the same
        texts as the separate passes, so the same bits.  The results go to scratch and to rho,
        gx, gy (all read before any is written).  False: not done (logged once)."""
        v = self._variables
        targets = [scratch, v["rho"], v["gx"], v["gy"]]
        if not self._loop(v, targets):
            _log.warning("kernels: the fused loop does not apply (%s); separate passes instead",
                        self._loop.refused)
            self._loop = None
            return False
        for i, a in enumerate(targets):
            self.grid.forward(a, out[i], overwrite_input=True)
        return True

    def nonlinear(self, state, t):
        """Spectral coefficients of every non-linear-constant term of eqs. (1)-(2).

        Returns new arrays; the physical work arrays are reused from call to call."""
        g = self.grid
        work = self._work()
        rho, grad_rho, p = self.fields(state, work)
        scratch = work[4 + 3 * self.evolve_actin]
        v = self._variables
        out = [g.empty_spectral() for _ in state]
        if self.implicit_constraint:
            # w = rho (1 - rho) before rho's array is reused; delta = 1/2, the rest goes to
            # the integrator as the Coupling
            v["delta"] = 0.5
            w_hat = g.forward(g.backend.evaluate(terms.DOUBLE_WELL_WEIGHT, v, out=scratch),
                              overwrite_input=True)
            out = Rhs(out)
        else:
            v["delta"] = self.volume_constraint(rho)
        if not (self._loop is not None and self._fused(scratch, out)):
            self._separate_passes(state, grad_rho, scratch, out)
        if self.implicit_constraint:
            integral, source, weight = g.spectral_integrals(state[0], out[0], w_hat)
            out.coupling = Coupling(0, self.params.mu, w_hat, integral - self.V0, source, weight)
        return out

    def _separate_passes(self, state, grad_rho, scratch, out):
        """The element-wise terms pass by pass (numexpr, CUDA, or where the fused loop does
        not apply), each into ``scratch`` and then transformed into ``out``."""
        g, v = self.grid, self._variables
        g.backend.evaluate(self._rho_text, v, out=scratch)
        if self.params.surface_tension_correction:
            scratch += terms.surface_tension_correction(g, self.ops.ik, state[0], grad_rho,
                                                        self._eps_rho, self.params.D_rho)
        g.forward(scratch, out[0], overwrite_input=True)
        if self.evolve_actin:
            self._temporaries(v, [v[n] for n, _ in self._temps])
            for i, text in enumerate(self._actin_texts):
                if text is None:
                    out[1 + i][...] = 0
                    continue
                g.backend.evaluate(text, v, out=scratch)
                g.forward(scratch, out[1 + i], overwrite_input=True)
