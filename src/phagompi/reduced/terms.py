"""The terms of the reduced interface equation (paper, eq. (eveqmain); appendix B):

    a Lambda dR/dt = -2 a D_rho H - V~ + P - K,        a = (2 D_rho)^(-1/2),

for the cell's interface r = R(theta, t) around the origin, touching a bead of radius r0 whose
centre is at d z^, d = R0 + r0.  Scaled units throughout (lengths R ~ 1, slow time
t~ = eps^2 t; see docs/reduced-model.md).  Every function takes the nodal R and its theta
derivatives (arrays of shape (n+1,) or (n+1, m)) and returns nodal values.
"""

from __future__ import annotations

import numpy as np


def Lambda(R, R_t):
    """Lambda = (1 + R_theta^2 / R^2)^(-1/2): cosine of the angle between the normal and r^."""
    return 1.0 / np.sqrt(1.0 + (R_t / R) ** 2)


def mean_curvature(R, R_t, R_tt, R_t_cot):
    """H = 1/2 div n^ of r = R(theta), n^ outward (H = 1/R for a sphere).

    H = (k1 + k2) / 2 with the meridian curvature k1 = (R^2 + 2 R_t^2 - R R_tt) / (R^2 + R_t^2)^(3/2)
    and the azimuthal one k2 = Lambda (1 - R_t cot(theta) / R) / R (``R_t_cot`` = R_t cot theta,
    whose pole limit is R_tt)."""
    s2 = R * R + R_t * R_t
    k1 = (s2 + R_t * R_t - R * R_tt) / s2 ** 1.5
    k2 = Lambda(R, R_t) * (1.0 - R_t_cot / R) / R
    return 0.5 * (k1 + k2)


def reduced_volume(integral_sin_R3):
    """V = 1/2 Int_0^pi R^3 sin(theta) d theta (= R^3 for a sphere; the volume is 4 pi V / 3)."""
    return 0.5 * integral_sin_R3


def volume_term(V, V0, mu_tilde):
    """V~ = mu~ (V - V0)."""
    return mu_tilde * (V - V0)


class BeadGeometry:
    """G(R, theta) = |R r^ - d z^| - r0, the distance of the interface point from the bead
    surface (negative inside), and the unit vector m^ = grad G from the bead centre, in the
    (r^, theta^) components at the point."""

    def __init__(self, R0, r0):
        self.R0, self.r0, self.d = float(R0), float(r0), float(R0) + float(r0)

    def __call__(self, R, theta):
        th = theta if np.ndim(R) == 1 else theta[:, None]
        cos, sin = np.cos(th), np.sin(th)
        xr = R - self.d * cos                 # (X - c) . r^
        xt = self.d * sin                     # (X - c) . theta^
        dist = np.sqrt(xr * xr + xt * xt)
        return dist - self.r0, xr / dist, xt / dist

    def engulfed_angle(self, R, theta):
        """Bead polar angle chi of each point, measured from the bead pole facing the cell."""
        _, m_r, m_t = self(R, theta)
        th = theta if np.ndim(R) == 1 else theta[:, None]
        # -z^ . m^ with z^ = cos r^ - sin theta^
        return np.arccos(np.clip(-(np.cos(th) * m_r - np.sin(th) * m_t), -1.0, 1.0))


def static_fields_at_interface(G, D_rho, tau, D_p):
    """Phi = exp(-G^2 / D_rho), Psi = exp(-G^2 / (tau D_p)) (eqs. (Phi), (Psi), scaled units)."""
    return np.exp(-G * G / D_rho), np.exp(-G * G / (tau * D_p))


def projector_coefficients(R, R_t, Psi, m_r, m_t):
    """lambda_p, lambda_q: the r^ and -theta^ components of Psi P(v), P = I - m^ m^, v = r^ -
    (R_theta / R) theta^ (the unnormalised cell normal), so that p0 = beta lambda_p Lambda Phi_p
    and q0 = -beta lambda_q Lambda Phi_p (derivation: docs/reduced-model.md)."""
    s = R_t / R
    m_dot_v = m_r - s * m_t
    lam_p = Psi * (1.0 - m_dot_v * m_r)
    lam_q = Psi * (s + m_dot_v * m_t)
    return lam_p, lam_q


def actin_pushing(beta, alpha_tilde, Lam, lam_p, lam_q, R, R_t, I_p):
    """P = 6 beta alpha~ Lambda^2 (lambda_p + lambda_q R_theta / R) I_p."""
    return 6.0 * beta * alpha_tilde * Lam ** 2 * (lam_p + lam_q * R_t / R) * I_p


def adhesion(kappa, D_rho, Lam, G, Phi, m_r, m_t, R, R_t):
    """K = 2 a kappa Lambda / D_rho G exp(-G^2/D_rho) (dG/dR - G_theta R_theta / R^2), with
    dG/dR = m_r and G_theta / R = m_theta."""
    a = 1.0 / np.sqrt(2.0 * D_rho)
    return 2.0 * a * kappa * Lam / D_rho * G * Phi * (m_r - m_t * R_t / R)
