"""Spectral differential operators on a :class:`~phagompi.core.grid.Grid`, written once.

All operators act on spectral coefficients (the local pencil) and use only the grid's array
module, so they run unchanged on every backend and every decomposition.  Conventions:

* ``gradient`` uses ``i k`` with the Nyquist mode of each even axis set to zero (the
  derivative of a real field's Nyquist mode is not representable), ``laplacian`` uses ``-|k|^2``
  with the Nyquist modes kept; on mirrored axes the grid's derivative factors of the field's
  parity (:mod:`.basis`): the gradient of a scalar is a vector (component j odd in axis j),
  the divergence of such a vector a scalar;
* ``helmholtz_solve(rhs_hat, a, b)`` solves ``(a - b Laplacian) u = rhs`` exactly, the implicit
  step of every diffusion term (``a > 0`` or the mean mode is left as ``rhs/a``);
* ``diffusion_propagator(D, dt)`` is ``exp(-D |k|^2 dt)``, the exact diffusion step.
"""

from __future__ import annotations

from phagompi.core.basis import VECTOR
from phagompi.core.kernels import jit


class Operators:
    """Gradient, divergence, Laplacian and implicit solves for one grid."""

    def __init__(self, grid):
        self.grid = grid
        self.xp = grid.xp
        self._ik = grid.derivative_factors()
        # d_j of component j of a vector (its parity VECTOR[j])
        self._ik_div = tuple(grid.derivative_factors(VECTOR[j])[j] for j in range(3))

    @property
    def ik(self):
        """``(i kx, i ky, i kz)`` of the local spectral pencil, broadcastable, the Nyquist mode
        of each even axis zeroed: the spectral first derivatives (products of two are the
        Hessian's components)."""
        return self._ik

    # ---------------------------------------------------------------- spectral -> spectral
    def laplacian_hat(self, u_hat):
        """Spectral Laplacian ``-|k|^2 u_hat``."""
        return -self.grid.k2 * u_hat

    def helmholtz_solve(self, rhs_hat, a, b):
        """Solve ``(a - b Laplacian) u = rhs`` in spectral space; a, b scalars, a + b k^2 > 0."""
        return rhs_hat / (a + b * self.grid.k2)

    def diffusion_propagator(self, D, dt):
        """``exp(-D |k|^2 dt)``: the exact solution operator of ``du/dt = D Laplacian u``."""
        return self.xp.exp(-D * dt * self.grid.k2)

    # ---------------------------------------------------------------- with the physical grid
    def gradient(self, u_hat, out=None):
        """grad u on the physical layout: three real arrays (allocated unless ``out`` given).

        Each i k_j u_hat is formed in one reused spectral scratch array, which the backward
        transform then consumes (no copy)."""
        g = self.grid
        out = tuple(g.empty() for _ in range(3)) if out is None else out
        scratch = self._spectral_scratch()
        for o, ik, parity in zip(out, self.ik, VECTOR):
            self.xp.multiply(ik, u_hat, out=scratch)
            g.backward(scratch, o, overwrite_input=True, parity=parity)
        return out

    def values_and_gradient(self, u_hat, out, grad_out):
        """u and grad u on the physical layout, into ``out`` and the three ``grad_out``.

        With compiled loops (engine numba, complex128) the copy of ``u_hat`` that the
        complex-to-real transform consumes and the three i k_j u_hat are made in one pass
        (:func:`phagompi.core.kernels.jit.values_and_gradient`) into four held spectral arrays,
        then transformed: the same bits as :meth:`gradient` and a backward transform of a copy,
        three memory passes fewer.  Otherwise those, one by one."""
        g = self.grid
        held = self._four_scratch() if g.backend.engine == "numba" else None
        if held is not None and jit.values_and_gradient(u_hat, self.ik, held):
            g.backward(held[0], out, overwrite_input=True)
            for h, o, parity in zip(held[1:], grad_out, VECTOR):
                g.backward(h, o, overwrite_input=True, parity=parity)
            return out, tuple(grad_out)
        return g.backward(u_hat, out), self.gradient(u_hat, out=grad_out)

    def _four_scratch(self):
        if getattr(self, "_four", None) is None:
            self._four = tuple(self.grid.empty_spectral() for _ in range(4))
        return self._four

    def _spectral_scratch(self):
        if getattr(self, "_scratch", None) is None:
            self._scratch = self.grid.empty_spectral()
        return self._scratch

    def divergence(self, v):
        """Spectral div v of a vector given by three physical-layout arrays."""
        g = self.grid
        ikx, iky, ikz = self._ik_div
        return (ikx * g.forward(v[0], parity=VECTOR[0]) + iky * g.forward(v[1], parity=VECTOR[1])
                + ikz * g.forward(v[2], parity=VECTOR[2]))

    def laplacian(self, u_hat, out=None):
        """Laplacian of u on the physical layout."""
        return self.grid.backward(self.laplacian_hat(u_hat), out)
