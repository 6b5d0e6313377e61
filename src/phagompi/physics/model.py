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

The linear parts (diffusion, and -p/tau) are handed to the time integrator as constant
coefficients; :meth:`PhagocytosisModel.nonlinear` returns the spectral coefficients of every
other term.  The model knows nothing of the integrator.

Cost of one right-hand side (one particle with actin, the common case): 7 backward transforms
(rho, grad rho, p) and 4 forward ones, 4 spectral passes to feed them (a copy of rho_hat and
of each p_hat, because FFTW's complex-to-real transform destroys its input, and i k rho_hat
per gradient component), and 5 fused element-wise passes (the rho terms, beta Psi n.grad rho,
and one per actin component), each written into a scratch array that its forward transform may
then destroy.  The work arrays are allocated once per model.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from phagompi.core.kernels.expressions import fused_sum
from phagompi.physics.static_fields import interface_width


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

    @classmethod
    def from_scene(cls, m):
        return cls(alpha=m["alpha"], mu=m["mu"], D_rho=m["D_rho"], D_p=m["D_p"], tau=m["tau"],
                   surface_tension_correction=m["surface_tension_correction"],
                   projector_eps=m["projector_eps"])


class PhagocytosisModel:
    """Right-hand side of eqs. (1)-(2) on one grid, for a set of static bodies.

    State: the list of spectral arrays ``[rho_hat]`` or ``[rho_hat, px_hat, py_hat, pz_hat]``
    (actin is not evolved when alpha and every beta vanish).
    """

    def __init__(self, grid, ops, params: Parameters, bodies, V0):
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
        self.active = []
        self.activate(0.0)

    # ---------------------------------------------------------------- set-up
    def linear_coefficients(self):
        """(D, c) per state component: the linear part D Lap u - c u, treated exactly."""
        p = self.params
        lin = [(p.D_rho, 0.0)]
        if self.evolve_actin:
            lin += [(p.D_p, 1.0 / p.tau)] * 3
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
        """Switch on the bodies whose appear_time has come; rebuild the summed body fields."""
        active = [b for b in self.bodies if b.appear_time <= t]
        if [id(b) for b in active] == [id(b) for b in self.active] and t > 0:
            return False
        self.active = active
        adh = [b for b in active if b.kappa > 0]
        self._adhesion = (tuple(sum(b.kappa * b.grad[i] for b in adh) for i in range(3))
                          if adh else None)
        exc = [b for b in active if b.lam > 0]
        self._excluded = sum(b.lam * b.Phi ** 2 for b in exc) if exc else None
        sinks = [b for b in active if b.actin_sink]
        self._sink = sum(b.Phi ** 2 for b in sinks) if sinks and self.evolve_actin else None
        src = [b for b in active if b.beta > 0]
        self._sources = [(b.beta * b.Psi, b.normal) for b in src]
        self._source_total = sum(c for c, _ in self._sources) if src else None
        return True

    # ---------------------------------------------------------------- the terms, named as in the paper
    # Each term is written once, as an element-wise expression (evaluated fused by the backend);
    # rho, delta, gx/gy/gz = grad rho, px/py/pz = p, ax/ay/az = sum_b kappa_b grad Phi_b,
    # X = sum_b lambda_b Phi_b^2.
    TERMS = {
        "double_well": "-rho * (1 - rho) * (delta - rho)",
        "actin_ratcheting": "-alpha * (px * gx + py * gy + pz * gz)",
        "adhesion": "-(ax * gx + ay * gy + az * gz)",
        "excluded_volume": "-rho * X",
    }

    def _vars(self, rho=None, grad_rho=None, p=None, delta=None):
        v = {"alpha": self.params.alpha}
        if rho is not None:
            v["rho"] = rho
        if delta is not None:
            v["delta"] = delta
        if grad_rho is not None:
            v.update(gx=grad_rho[0], gy=grad_rho[1], gz=grad_rho[2])
        if p is not None:
            v.update(px=p[0], py=p[1], pz=p[2])
        if self._adhesion is not None:
            v.update(ax=self._adhesion[0], ay=self._adhesion[1], az=self._adhesion[2])
        if self._excluded is not None:
            v["X"] = self._excluded
        return v

    def rho_expression(self):
        """The fused expression of every active rho term (what :meth:`nonlinear` evaluates)."""
        names = ["double_well"]
        if self.evolve_actin and self.params.alpha > 0:
            names.append("actin_ratcheting")
        if self._adhesion is not None:
            names.append("adhesion")
        if self._excluded is not None:
            names.append("excluded_volume")
        return fused_sum(tuple(self.TERMS[n] for n in names))

    def _term(self, name, **fields):
        return self.grid.backend.evaluate(self.TERMS[name], self._vars(**fields))

    def volume_constraint(self, rho):
        """delta[rho] = 1/2 + mu (Int rho - V0)."""
        return 0.5 + self.params.mu * (self.grid.integral(rho) - self.V0)

    def double_well(self, rho, delta):
        """-rho (1 - rho) (delta - rho)."""
        return self._term("double_well", rho=rho, delta=delta)

    def actin_ratcheting(self, p, grad_rho):
        """-alpha p . grad rho."""
        return self._term("actin_ratcheting", p=p, grad_rho=grad_rho)

    def adhesion(self, grad_rho):
        """-sum_b kappa_b grad Phi_b . grad rho."""
        return self._term("adhesion", grad_rho=grad_rho)

    def excluded_volume(self, rho):
        """-rho sum_b lambda_b Phi_b^2."""
        return self._term("excluded_volume", rho=rho)

    def surface_tension_correction(self, rho_hat, grad_rho):
        """+D_rho c |grad rho|, c = -div(grad rho / |grad rho|), in the equivalent form
        D_rho (n.H.n - Lap rho): H the Hessian of rho, n = grad rho / |grad rho|_eps.

        The two agree wherever grad rho != 0 (c |grad rho| = n.H.n - Lap rho for a unit n);
        this one never differentiates n, whose spectral divergence rang and blew up (measured,
        docs/model.md).  Where |grad rho| << eps, n -> 0 and the term tends to -D_rho Lap rho.
        """
        g, xp, ik = self.grid, self.xp, self.ops.ik
        mag2 = grad_rho[0] ** 2 + grad_rho[1] ** 2 + grad_rho[2] ** 2
        inv = 1.0 / xp.sqrt(mag2 + self._eps_rho ** 2)
        n = [gc * inv for gc in grad_rho]
        out = None
        for i in range(3):
            for j in range(i, 3):
                h = g.backward(ik[i] * ik[j] * rho_hat)
                w = n[i] * n[j] - 1.0 if i == j else 2.0 * n[i] * n[j]
                out = w * h if out is None else out + w * h
        return self.params.D_rho * out

    def actin_source_and_sink(self, grad_rho, p):
        """The three components of -sum_b beta_b Psi_b P_b(grad rho) - (sum_b Phi_b^2) p.

        P_b(g) = g - n_b (n_b . g): with s_b = beta_b Psi_b (n_b . g), component i is
        sum_b s_b n_b,i - B g_i - S p_i, B = sum_b beta_b Psi_b, S = sum_b Phi_b^2
        (-p/tau is in the linear part).  One fused pass per body and per component.
        """
        variables, exprs = self._actin_expressions(grad_rho, p, [None] * len(self._sources))
        be = self.grid.backend
        return [be.evaluate(e, variables) if e else self.grid.zeros() for e in exprs]

    def _actin_expressions(self, grad_rho, p, s_out):
        """(variables, the three component expressions or None where a component vanishes);
        computes each s_b into ``s_out[b]`` (a new array where that is None)."""
        be = self.grid.backend
        v = {"gx": grad_rho[0], "gy": grad_rho[1], "gz": grad_rho[2]}
        for b, (coef, n) in enumerate(self._sources):
            v[f"s{b}"] = be.evaluate("c * (nx * gx + ny * gy + nz * gz)",
                                     {"c": coef, "nx": n[0], "ny": n[1], "nz": n[2], **v},
                                     out=s_out[b])
        return self._component_expressions(v, p)

    def _component_expressions(self, v, p):
        """The three actin component expressions in s_b (computed elsewhere), n_b, B, S."""
        added = [[] for _ in range(3)]
        subtracted = [[] for _ in range(3)]
        for b, (coef, n) in enumerate(self._sources):
            for i in range(3):
                v[f"n{b}{i}"] = n[i]
                added[i].append(f"s{b} * n{b}{i}")
        if self._source_total is not None:
            v["B"] = self._source_total
            for i, gname in enumerate(("gx", "gy", "gz")):
                subtracted[i].append(f"B * {gname}")
        if self._sink is not None:
            v["S"] = self._sink
            for i, pname in enumerate(("px", "py", "pz")):
                v[pname] = p[i]
                subtracted[i].append(f"S * {pname}")
        exprs = []
        for i in range(3):
            if not added[i] and not subtracted[i]:
                exprs.append(None)
                continue
            text = " + ".join(added[i]) if added[i] else f"-{subtracted[i].pop(0)}"
            exprs.append(text + "".join(f" - {t}" for t in subtracted[i]))
        return v, exprs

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

    def _fused(self, rho, grad_rho, p, delta, scratch, out):
        """Every physical term in one compiled pass (CPU with numba: :func:`jit.evaluate_many`),
        the same expressions and operations as the passes below, so the same bits.  The results
        go to scratch and to rho, gx, gy (all read before any is written).  False: not done."""
        from phagompi.core.kernels import jit
        if (self.grid.backend.name != "numpy" or not self.evolve_actin
                or self.params.surface_tension_correction or not jit.enabled()):
            return False
        variables, exprs = self._actin_expressions_fused(grad_rho, p)
        variables.update(self._vars(rho, grad_rho, p, delta))
        temps = [(f"s{b}", f"c{b} * (n{b}0 * gx + n{b}1 * gy + n{b}2 * gz)")
                 for b in range(len(self._sources))]
        results = [self.rho_expression()] + [e or "0.0 * gx" for e in exprs]
        targets = [scratch, rho, grad_rho[0], grad_rho[1]]
        if not jit.evaluate_many(temps, results, variables, targets):
            return False
        for i, a in enumerate(targets):
            self.grid.forward(a, out[i], overwrite_input=True)
        return True

    def _actin_expressions_fused(self, grad_rho, p):
        """As :meth:`_actin_expressions`, with each s_b left to the fused loop (coefficient c_b)."""
        v = {"gx": grad_rho[0], "gy": grad_rho[1], "gz": grad_rho[2]}
        for b, (coef, _) in enumerate(self._sources):
            v[f"c{b}"] = coef
        return self._component_expressions(v, p)

    def nonlinear(self, state, t):
        """Spectral coefficients of every non-linear-constant term of eqs. (1)-(2).

        Returns new arrays; the physical work arrays are reused from call to call."""
        g = self.grid
        work = self._work()
        rho, grad_rho, p = self.fields(state, work)
        scratch = work[4 + 3 * self.evolve_actin]
        delta = self.volume_constraint(rho)
        out = [g.empty_spectral() for _ in state]
        if self._fused(rho, grad_rho, p, delta, scratch, out):
            return out
        g.backend.evaluate(self.rho_expression(), self._vars(rho, grad_rho, p, delta), out=scratch)
        if self.params.surface_tension_correction:
            scratch += self.surface_tension_correction(state[0], grad_rho)
        g.forward(scratch, out[0], overwrite_input=True)
        if self.evolve_actin:
            # rho is not needed any more: its array takes the first s_b
            s_out = [rho] + work[5 + 3 * self.evolve_actin:]
            variables, exprs = self._actin_expressions(grad_rho, p, s_out[:len(self._sources)])
            for i, expr in enumerate(exprs):
                if expr is None:
                    out[1 + i][...] = 0
                    continue
                g.backend.evaluate(expr, variables, out=scratch)
                g.forward(scratch, out[1 + i], overwrite_input=True)
        return out
