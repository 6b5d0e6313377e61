"""Cosine collocation on theta in [0, pi] for axisymmetric shapes r = R(theta).

R_theta = 0 at both poles makes R an even, 2 pi-periodic function of theta, so it is expanded
as R(theta) = sum_{k=0..N} a_k cos(k theta) on the N + 1 nodes theta_j = j pi / N (poles
included).  Derivatives are exact for the interpolant, which converges spectrally for smooth
shapes (measured order in docs/reduced-model.md).  The actin pushing of the reduced model
sharpens the rim of the cup into a near-corner (its curvature regularisation, 2 a D_rho H, is
a thousand times weaker than the pushing at the Fig. 5 parameters), so the time derivative is
passed through an exponential filter sigma_k = exp(-36 (k/N)^16), which leaves the resolved
modes untouched (sigma = 0.9995 at k = N/2) and damps the Gibbs oscillations of the corner.  Because the matrices are small (N <= 512)
they are dense: one matrix product per derivative, and R may carry extra columns (several
states at once, for the implicit solver's finite-difference Jacobian).
"""

from __future__ import annotations

import numpy as np


class CosineBasis:
    """Nodes, differentiation matrices and quadrature weights of degree ``n``."""

    def __init__(self, n: int, filter_order: int = 16, filter_strength: float = 36.0):
        if n < 4:
            raise ValueError(f"numerics.n must be >= 4, got {n}")
        self.n = n
        k = np.arange(n + 1)
        self.theta = np.pi * k / n
        th = self.theta[:, None]
        C = np.cos(th * k)                            # values of cos(k theta_j)
        self.to_coef = np.linalg.inv(C)               # nodal values -> a_k
        self.d1 = (-k * np.sin(th * k)) @ self.to_coef            # d/dtheta
        self.d2 = (-(k ** 2) * np.cos(th * k)) @ self.to_coef     # d^2/dtheta^2
        # (dR/dtheta) / sin(theta), exact at the poles: sin(k t)/sin(t) = U_{k-1}(cos t)
        U = np.empty((n + 1, n + 1))
        U[:, 0] = 0.0
        interior = (self.theta > 0) & (self.theta < np.pi)
        for kk in range(1, n + 1):
            U[interior, kk] = np.sin(kk * self.theta[interior]) / np.sin(self.theta[interior])
            U[0, kk] = kk
            U[-1, kk] = kk * (-1) ** (kk - 1)
        self.d1_over_sin = (-k * U) @ self.to_coef
        # Int_0^pi f(theta) sin(theta) d theta of the interpolant (Clenshaw-Curtis)
        mom = np.where(k == 1, 0.0, (1.0 + np.cos(np.pi * k)) / np.where(k == 1, 1.0, 1.0 - k ** 2))
        self.w_sin = mom @ self.to_coef
        # exponential filter sigma_k = exp(-strength (k/n)^order) (None: no filter)
        self.filter = None
        if filter_order:
            sigma = np.exp(-filter_strength * (k / n) ** filter_order)
            self.filter = (C * sigma) @ self.to_coef

    def coefficients(self, values):
        return self.to_coef @ values

    def evaluate(self, values, theta):
        """The interpolant of nodal ``values`` at arbitrary ``theta`` (1D array)."""
        a = self.to_coef @ values
        return np.cos(np.outer(theta, np.arange(self.n + 1))) @ a

    def integral_sin(self, values):
        """Int_0^pi f sin(theta) d theta."""
        return self.w_sin @ values
