"""Leading-order interface profiles of the reduced model (paper, section 5 and appendix B).

Across the cell's interface (stretched normal coordinate u = Lambda zeta, scaled units) the
leading-order phase field and actin polarisation are

    rho0(u)  = 1/2 [1 - tanh(u / w)],                      w = sqrt(8 D_rho)
    Phi_p(u) = c Int exp(-|s| / l) cosh^-2((s - u) / w) ds,  l = sqrt(tau D_p),
               c = 1/8 sqrt(tau / (2 D_rho D_p)),

Phi_p being the bounded solution of D_p Phi_p'' - Phi_p / tau = rho0'(u) times -1 (derived in
docs/reduced-model.md).  The pushing term of the reduced equation needs one number per
parameter set,

    I_p = Int Phi_p(u) rho0'(u)^2 du,

which is computed here once (nested adaptive quadrature, error below 1e-12) and cached.
Note: the paper prints the integrand as p0 rho0^2; the solvability condition, whose other
terms all carry Int rho0'^2 du = 1 / (3 w), gives p0 (rho0')^2, and only with it does the
prefactor 6 = 3 a w (a = (2 D_rho)^-1/2) come out.  See docs/reduced-model.md.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy import integrate


def width(D_rho):
    """w = sqrt(8 D_rho): the tanh width of rho0 (scaled length units)."""
    return math.sqrt(8.0 * D_rho)


def rho0(u, D_rho):
    """rho0(u) = 1/2 [1 - tanh(u / w)]."""
    return 0.5 * (1.0 - np.tanh(np.asarray(u) / width(D_rho)))


def rho0_prime(u, D_rho):
    """d rho0 / du = -1 / (2 w) cosh^-2(u / w)."""
    w = width(D_rho)
    e = np.exp(-2.0 * np.abs(np.asarray(u, dtype=float)) / w)
    return -0.5 / w * 4.0 * e / (1.0 + e) ** 2


def _sech2(x):
    """cosh^-2 without overflow: 4 e^(-2|x|) / (1 + e^(-2|x|))^2."""
    e = math.exp(-2.0 * abs(x))
    return 4.0 * e / (1.0 + e) ** 2


def _kernel_integral(u, l, w):
    """Int exp(-|s|/l) sech^2((s - u)/w) ds, split at the kink s = 0."""
    f = lambda s: math.exp(-s / l) * (_sech2((s - u) / w) + _sech2((s + u) / w))  # noqa: E731
    val, _ = integrate.quad(f, 0.0, math.inf, epsabs=1e-14, epsrel=1e-13, limit=200)
    return val


def actin_profile(u, tau, D_rho, D_p):
    """Phi_p(u) of eq. (pfunc) (dimensionless); ``u`` scalar or array."""
    l, w = math.sqrt(tau * D_p), width(D_rho)
    c = 0.125 * math.sqrt(tau / (2.0 * D_rho * D_p))
    u = np.atleast_1d(np.asarray(u, dtype=float))
    out = np.array([c * _kernel_integral(x, l, w) for x in u.ravel()]).reshape(u.shape)
    return out if out.size > 1 else float(out[0])


@lru_cache(maxsize=64)
def pushing_integral(tau, D_rho, D_p):
    """I_p = Int Phi_p(u) rho0'(u)^2 du (the integral in the pushing term P).

    Written as c Int exp(-|s|/l) g(s) ds with the smooth g(s) = Int sech^2((s-u)/w) rho0'(u)^2 du,
    so that each adaptive quadrature sees a smooth integrand."""
    l, w = math.sqrt(tau * D_p), width(D_rho)
    c = 0.125 * math.sqrt(tau / (2.0 * D_rho * D_p))

    def g(s):
        f = lambda u: _sech2((s - u) / w) * (0.5 / w * _sech2(u / w)) ** 2  # noqa: E731
        val, _ = integrate.quad(f, -math.inf, math.inf, epsabs=1e-15, epsrel=1e-13, limit=200)
        return val

    outer = lambda s: math.exp(-s / l) * (g(s) + g(-s))  # noqa: E731
    val, _ = integrate.quad(outer, 0.0, math.inf, epsabs=1e-14, epsrel=1e-12, limit=200)
    return c * val
