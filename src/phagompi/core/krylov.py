"""Restarted GMRES on the grid's own inner products (one reduction per orthogonalisation).

Solves ``A x = b`` for an operator given only as ``apply(v)`` on local physical arrays, the
inner product being the global sum over every rank (``grid.comm``): the same iteration on
any decomposition, to round-off, and the same bits on the same ranks.  Orthogonalisation is
classical Gram-Schmidt done twice (CGS2: as stable as the modified one, with two reductions
of all the inner products at once instead of one per basis vector), the small least-squares
problem by Givens rotations (Saad & Schultz 1986; Saad, *Iterative methods for sparse linear
systems*, 2003, sec. 6.5).  Preconditioning is the caller's: it hands an operator that is
already preconditioned (the SBDF2 scheme solves for ``x = P u`` with the diffusion solve ``P``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy

from phagompi.core.comm import sum_each


class Solve(NamedTuple):
    """What :func:`gmres` gives: the solution, the operator products it made, whether the
    residual reached ``rtol`` times the first one, and the final ratio of the two."""

    x: object
    products: int
    converged: bool
    ratio: float


def inner_products(comm, xp, vectors, w, weights=None):
    """[<v, w> for v in vectors], summed over every rank in one reduction; ``weights`` (over
    the first two axes, or None): how many points of the full vector each local one stands for
    (a grid's ``point_weights``)."""
    if weights is None:
        local = [float(xp.vdot(v, w)) for v in vectors]
    else:
        local = [float(xp.einsum("ijk,ijk,ij->", v, w, weights)) for v in vectors]
    if comm.Get_size() > 1:
        return comm.allreduce(local, op=sum_each)
    return local


def gmres(apply, b, x0, comm, xp, rtol=1e-2, restart=20, cycles=3, work=None, weights=None):
    """Restarted GMRES(``restart``) for ``apply(x) = b`` from ``x0`` (not written): stops when
    the residual is ``rtol`` times that of ``x0`` or after ``cycles`` restarts.

    ``apply(v, out)`` writes the product into ``out`` (and returns it); ``comm``: the
    communicator whose ranks hold the parts of the vectors; ``xp``: their array module;
    ``weights``: those of the inner products (:func:`inner_products`);
    ``work``: ``restart + 3`` arrays shaped like ``b``, kept by the caller from solve to solve
    (made here where None): the basis, the solution (the returned ``x`` is one of them) and a
    scratch array, so that a solve allocates nothing of the grid's size.  Converged within a
    cycle, the verdict is GMRES's own residual (the true one in exact arithmetic; no product
    spent to recompute it); at a restart the residual is recomputed from the solution (one
    product)."""
    work = work if work is not None else [xp.empty_like(b) for _ in range(restart + 3)]
    basis, x, tmp = work[:restart + 1], work[restart + 1], work[restart + 2]
    x[...] = x0

    def residual():              # r = b - A x, into the first basis vector; its norm
        r = apply(x, basis[0])
        xp.subtract(b, r, out=r)
        return math.sqrt(inner_products(comm, xp, [r], r, weights)[0])

    beta = residual()
    products = 1
    beta0, target = beta, rtol * beta
    if beta == 0.0:
        return Solve(x, products, True, 0.0)
    for _ in range(cycles):
        basis[0] /= beta
        hess = numpy.zeros((restart + 1, restart))
        cs, sn = numpy.zeros(restart), numpy.zeros(restart)
        g = numpy.zeros(restart + 1)
        g[0] = beta
        k = 0
        for j in range(restart):
            w = apply(basis[j], basis[j + 1])
            products += 1
            h = numpy.zeros(j + 2)
            for _twice in range(2):                  # CGS2: project out the basis twice
                dots = inner_products(comm, xp, basis[:j + 1], w, weights)
                for i, (v, d) in enumerate(zip(basis, dots)):
                    w -= xp.multiply(v, d, out=tmp)
                    h[i] += d
            h[j + 1] = nrm = math.sqrt(inner_products(comm, xp, [w], w, weights)[0])
            for i in range(j):                       # the rotations so far, on the new column
                h[i], h[i + 1] = cs[i] * h[i] + sn[i] * h[i + 1], -sn[i] * h[i] + cs[i] * h[i + 1]
            den = math.hypot(h[j], h[j + 1])
            cs[j], sn[j] = (1.0, 0.0) if den == 0.0 else (h[j] / den, h[j + 1] / den)
            h[j], h[j + 1] = den, 0.0
            g[j], g[j + 1] = cs[j] * g[j], -sn[j] * g[j]
            hess[: j + 2, j] = h
            k = j + 1
            if abs(g[j + 1]) <= target or hess[j, j] == 0.0:
                break
            if nrm == 0.0:                           # an invariant subspace: exact solution
                break
            w /= nrm
        y = numpy.linalg.solve(numpy.triu(hess[:k, :k]), g[:k]) if k else numpy.zeros(0)
        for yi, v in zip(y, basis):
            x += xp.multiply(v, yi, out=tmp)
        if abs(g[k]) <= target:          # converged within the cycle: GMRES's own residual
            return Solve(x, products, True, abs(g[k]) / beta0)
        beta = residual()
        products += 1
        if beta <= target:
            return Solve(x, products, True, beta / beta0)
    return Solve(x, products, False, beta / beta0)
