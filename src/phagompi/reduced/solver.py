"""The reduced model on the cosine basis, integrated in time by an implicit stiff solver.

dR/dt = [-2 a D_rho H - V~ + P - K] / (a Lambda) (module ``terms``) on the nodes of
:class:`CosineBasis`; the curvature term makes it stiff (eigenvalues ~ D_rho k^2 / R^2), so
the default integrator is scipy's variable-order BDF with its finite-difference Jacobian
(one vectorised right-hand-side call per Jacobian).  The run stops, with the reason, when the
shape leaves the model's range of validity (see :data:`LIMITS`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from phagompi.reduced import terms
from phagompi.reduced.basis import CosineBasis
from phagompi.reduced.profiles import pushing_integral


@dataclass(frozen=True)
class ReducedParameters:
    """Scaled parameters of the reduced model (appendix B)."""

    R0: float = 5.0
    r0: float = 1.0
    epsilon: float = 0.1          # only to report the unscaled alpha = eps alpha~ and times
    beta: float = 25.0
    alpha_tilde: float = 50.0
    mu_tilde: float = 8.0
    kappa: float = 12.0
    D_rho: float = 0.5
    D_p: float = 0.2
    tau: float = 10.0

    @property
    def a(self):
        return 1.0 / math.sqrt(2.0 * self.D_rho)

    @property
    def V0(self):
        return self.R0 ** 3          # 1/2 Int R0^3 sin = R0^3


@dataclass(frozen=True)
class Limits:
    """Where the reduced model stops describing the shape.

    lambda_min: Lambda = cos(normal, r^) below this means the interface is about to fold over
    radial rays (it stops being single-valued in theta).  penetration: G below -penetration
    sqrt(D_rho) means the cell runs into the bead.  R_min_fraction: R below this fraction of R0
    means the shape collapses onto the origin."""

    lambda_min: float = 0.1
    penetration: float = 2.0
    R_min_fraction: float = 0.1


class ReducedModel:
    def __init__(self, params: ReducedParameters, n: int = 384, limits: Limits = Limits(),
                 filter_order: int = 16):
        self.p, self.limits = params, limits
        self.basis = CosineBasis(n, filter_order=filter_order)
        self.bead = terms.BeadGeometry(params.R0, params.r0)
        self.I_p = pushing_integral(params.tau, params.D_rho, params.D_p)
        self.rhs_calls = 0

    # ------------------------------------------------------------------ pieces
    def derivatives(self, R):
        b = self.basis
        R_t, R_tt = b.d1 @ R, b.d2 @ R
        cos = np.cos(b.theta) if R.ndim == 1 else np.cos(b.theta)[:, None]
        return R_t, R_tt, cos * (b.d1_over_sin @ R)

    def volume(self, R):
        return terms.reduced_volume(self.basis.integral_sin(R ** 3))

    def terms(self, R):
        """Every term of the equation at the nodes, as a dict (for output and tests)."""
        p = self.p
        R_t, R_tt, R_t_cot = self.derivatives(R)
        Lam = terms.Lambda(R, R_t)
        H = terms.mean_curvature(R, R_t, R_tt, R_t_cot)
        V = self.volume(R)
        G, m_r, m_t = self.bead(R, self.basis.theta)
        Phi, Psi = terms.static_fields_at_interface(G, p.D_rho, p.tau, p.D_p)
        lam_p, lam_q = terms.projector_coefficients(R, R_t, Psi, m_r, m_t)
        return {
            "Lambda": Lam, "H": H, "G": G, "lambda_p": lam_p, "lambda_q": lam_q,
            "curvature": -2.0 * p.a * p.D_rho * H,
            "volume": -terms.volume_term(V, p.V0, p.mu_tilde) * np.ones_like(R),
            "pushing": terms.actin_pushing(p.beta, p.alpha_tilde, Lam, lam_p, lam_q, R, R_t,
                                           self.I_p),
            "adhesion": -terms.adhesion(p.kappa, p.D_rho, Lam, G, Phi, m_r, m_t, R, R_t),
        }

    def rhs(self, t, R):
        """dR/dt at the nodes; R of shape (n+1,) or (n+1, m)."""
        self.rhs_calls += 1
        T = self.terms(R)
        dR = (T["curvature"] + T["volume"] + T["pushing"] + T["adhesion"]) / (self.p.a * T["Lambda"])
        return dR if self.basis.filter is None else self.basis.filter @ dR

    # ------------------------------------------------------------------ range of validity
    def range_violations(self, R):
        """(name, margin) pairs; a negative margin means the shape left the model's range."""
        R_t, _, _ = self.derivatives(R)
        G, _, _ = self.bead(R, self.basis.theta)
        lim, p = self.limits, self.p
        return [("interface no longer single-valued in theta (Lambda -> 0)",
                 float(terms.Lambda(R, R_t).min() - lim.lambda_min)),
                ("cell runs into the bead (G << 0)",
                 float(G.min() + lim.penetration * math.sqrt(p.D_rho))),
                ("cell collapses onto the origin (R -> 0)",
                 float(R.min() - lim.R_min_fraction * p.R0))]

    # ------------------------------------------------------------------ time integration
    def solve(self, t_end, output_times, method="BDF", rtol=1e-8, atol=1e-10, R_init=None):
        """Integrate from R(theta, 0) = R0 (or ``R_init``); returns a :class:`ReducedResult`."""
        n1 = self.basis.n + 1
        R_init = np.full(n1, self.p.R0) if R_init is None else np.asarray(R_init, float)
        events = []
        for i in range(3):
            ev = (lambda t, R, i=i: self.range_violations(R)[i][1])  # noqa: E731
            ev.terminal = True
            ev.direction = -1
            events.append(ev)
        output_times = np.asarray(sorted(set(float(x) for x in output_times) | {0.0}))
        output_times = output_times[output_times <= t_end]
        t0 = time.perf_counter()
        sol = solve_ivp(self.rhs, (0.0, t_end), R_init, method=method, t_eval=output_times,
                        rtol=rtol, atol=atol, vectorized=True, events=events, dense_output=True)
        wall = time.perf_counter() - t0
        stop = "t_end reached"
        if sol.status == -1:
            stop = f"integrator failed: {sol.message}"
        elif sol.status == 1:
            names = [v[0] for v in self.range_violations(sol.y[:, -1])]
            which = [i for i, te in enumerate(sol.t_events) if len(te)]
            stop = f"left the model's range at t = {sol.t_events[which[0]][0]:.6g}: {names[which[0]]}"
        t_out, R_out = sol.t, sol.y.T
        t_stop = t_out[-1] if len(t_out) else 0.0
        if sol.status == 1:       # keep the last valid shape: the state where it left the range
            t_stop = sol.t_events[which[0]][0]
            t_out = np.append(t_out, t_stop)
            R_out = np.vstack([R_out, sol.y_events[which[0]][0]])
        return ReducedResult(self, t_out, R_out, stop=stop, ok=sol.status == 0, t_stop=t_stop,
                             wall_s=wall, nfev=sol.nfev, njev=sol.njev, dense=sol.sol)


class ReducedResult:
    """R(theta, t) at the output times (``R[i]`` at ``t[i]``) with derived measures."""

    def __init__(self, model, t, R, stop, ok, t_stop, wall_s, nfev, njev, dense):
        self.model, self.t, self.R = model, np.asarray(t), np.asarray(R)
        self.stop, self.ok, self.t_stop, self.wall_s = stop, ok, float(t_stop), wall_s
        self.nfev, self.njev, self.dense = nfev, njev, dense

    @property
    def theta(self):
        return self.model.basis.theta

    def contact(self, R, samples=2001):
        """Engulfed bead angle chi (rad) and cap fraction A = (1 - cos chi) / 2.

        The cell is in contact with the bead where its interface is within the bead's Phi >= 1/2
        band, G <= sqrt(D_rho ln 2), or inside the bead (G < 0); chi is the largest bead polar angle (from the pole facing the cell) of the
        contact set connected to theta = 0, sampled on ``samples`` angles of the interpolant."""
        b, m = self.model.basis, self.model
        th = np.linspace(0.0, np.pi, samples)
        Rf = b.evaluate(R, th)
        G, _, _ = m.bead(Rf, th)
        inside = G <= math.sqrt(m.p.D_rho * math.log(2.0))      # Phi >= 1/2, or inside the bead
        if not inside[0]:
            return 0.0, 0.0
        last = np.argmin(inside) - 1 if not inside.all() else samples - 1
        chi = float(m.bead.engulfed_angle(Rf[: last + 1], th[: last + 1]).max())
        return chi, 0.5 * (1.0 - math.cos(chi))

    def table(self):
        """Rows (t, chi_deg, A_cap, volume_rel, R_min, R_max, Lambda_min) per output time."""
        rows = []
        for t, R in zip(self.t, self.R):
            chi, A = self.contact(R)
            R_t, _, _ = self.model.derivatives(R)
            rows.append({"t": float(t), "chi_deg": math.degrees(chi), "A_cap": A,
                         "volume_rel": self.model.volume(R) / self.model.p.V0 - 1.0,
                         "R_min": float(R.min()), "R_max": float(R.max()),
                         "Lambda_min": float(terms.Lambda(R, R_t).min())})
        return rows
