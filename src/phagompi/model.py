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
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .static_fields import interface_width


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
    normal: tuple | None = field(default=None, repr=False)
    grad: tuple | None = field(default=None, repr=False)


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
        if b.beta > 0:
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
        self._sink = sum(b.Phi ** 2 for b in active) if active and self.evolve_actin else None
        src = [b for b in active if b.beta > 0]
        self._sources = [(b.beta * b.Psi, b.normal) for b in src]
        self._source_total = sum(c for c, _ in self._sources) if src else None
        return True

    # ---------------------------------------------------------------- the terms, named as in the paper
    def volume_constraint(self, rho):
        """delta[rho] = 1/2 + mu (Int rho - V0)."""
        return 0.5 + self.params.mu * (self.grid.integral(rho) - self.V0)

    @staticmethod
    def double_well(rho, delta):
        """-rho (1 - rho) (delta - rho)."""
        return -rho * (1.0 - rho) * (delta - rho)

    def actin_ratcheting(self, p, grad_rho):
        """-alpha p . grad rho."""
        return -self.params.alpha * (p[0] * grad_rho[0] + p[1] * grad_rho[1] + p[2] * grad_rho[2])

    def adhesion(self, grad_rho):
        """-sum_b kappa_b grad Phi_b . grad rho."""
        a = self._adhesion
        return -(a[0] * grad_rho[0] + a[1] * grad_rho[1] + a[2] * grad_rho[2])

    def excluded_volume(self, rho):
        """-rho sum_b lambda_b Phi_b^2."""
        return -rho * self._excluded

    def surface_tension_correction(self, rho_hat, grad_rho):
        """+D_rho c |grad rho|, c = -div(grad rho / |grad rho|), in the equivalent form
        D_rho (n.H.n - Lap rho): H the Hessian of rho, n = grad rho / |grad rho|_eps.

        The two agree wherever grad rho != 0 (c |grad rho| = n.H.n - Lap rho for a unit n);
        this one never differentiates n, whose spectral divergence rang and blew up (measured,
        docs/model.md).  Where |grad rho| << eps, n -> 0 and the term tends to -D_rho Lap rho.
        """
        g, xp, ik = self.grid, self.xp, self.ops._ik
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

    def actin_source(self, grad_rho, i):
        """Component i of -sum_b beta_b Psi_b P_b(grad rho)."""
        out = -self._source_total * grad_rho[i]
        for coef, n in self._sources:
            ndotg = n[0] * grad_rho[0] + n[1] * grad_rho[1] + n[2] * grad_rho[2]
            out = out + coef * n[i] * ndotg
        return out

    def actin_sink(self, p_i):
        """-(sum_b Phi_b^2) p_i (no actin inside a body); -p/tau is in the linear part."""
        return -self._sink * p_i

    # ---------------------------------------------------------------- right-hand side
    def fields(self, state):
        """Physical rho, grad rho and p (p is None without actin) of a spectral state."""
        g = self.grid
        rho = g.backward(state[0])
        grad_rho = self.ops.gradient(state[0])
        p = [g.backward(s) for s in state[1:4]] if self.evolve_actin else None
        return rho, grad_rho, p

    def nonlinear(self, state, t):
        """Spectral coefficients of every non-linear-constant term of eqs. (1)-(2)."""
        g = self.grid
        rho, grad_rho, p = self.fields(state)
        n_rho = self.double_well(rho, self.volume_constraint(rho))
        if self.evolve_actin and self.params.alpha > 0:
            n_rho += self.actin_ratcheting(p, grad_rho)
        if self._adhesion is not None:
            n_rho += self.adhesion(grad_rho)
        if self._excluded is not None:
            n_rho += self.excluded_volume(rho)
        if self.params.surface_tension_correction:
            n_rho += self.surface_tension_correction(state[0], grad_rho)
        out = [g.forward(n_rho)]
        if self.evolve_actin:
            for i in range(3):
                n_p = self.grid.zeros()
                if self._source_total is not None:
                    n_p = self.actin_source(grad_rho, i)
                if self._sink is not None:
                    n_p = n_p + self.actin_sink(p[i])
                out.append(g.forward(n_p))
        return out
