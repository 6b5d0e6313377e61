"""Static phase fields of the bodies (appendix A of the paper) and the cell's initial profile.

A body's field Phi starts (``numerics.static_init``, STATIC_INITS) as the pixel-wise step
function of its shape (``pixel``, the paper's) or as the continuum body (``smooth``, the
default: :func:`smooth_field`, whose volume is the body's and whose field moves with the body
by any fraction of a grid spacing), and is relaxed for a time ``t_relax`` (the paper: 2 s)
with the volume-conserving Allen-Cahn dynamics

    dPhi/dt = D_Phi Lap Phi - Phi (1 - Phi) (delta - Phi),

at fixed volume: delta = Int Phi^2 (1 - Phi) / Int Phi (1 - Phi) makes the reaction term
integrate to zero, and diffusion conserves the mean, so Int Phi stays the volume it starts
with exactly (a penalty mu (Int Phi - V) with the cell's mu = 0.02 let an r = 2 particle lose
17 % of its volume in 2 s: measured).  Diffusion exact in Fourier space, the rest explicit
(step ``dt``).  The result is then frozen.  Psi, the actin-nucleation field, is the same array
as Phi unless the scene gives the body its own D_psi: then the field is made again
with D_psi, which sets its decay length (interface width ~ sqrt(8 D_psi)).

:func:`relaxed_field` computes a body's field from its shape; the cache of relaxed fields and
the scene's keys are :mod:`phagompi.setup.static_cache`'s (setup imports this module, never
the other way).
"""

from __future__ import annotations

import math

import numpy

from phagompi.physics.terms import double_well

STATIC_INITS = ("smooth", "pixel")   # numerics.static_init: how a body's field starts
# ``smooth``: the heat kernel's factor at the Nyquist wavenumber at tau_0.  Measured (r_p 3 at
# dx 0.8, Int Phi rho of a probe cell, moved by 0 to 0.5 dx): 1e-6 gives a spread of 5e-6 but
# a field 1.9 % off the dx 0.2 one (the reaction left out for 1.79 s); 0.3: 2.6e-5 and 1e-4
SMOOTH_EPS = 0.3


def interface_width(D):
    """Width w of the planar profile 1/2 (1 - tanh(x / w)) of the Allen-Cahn term: sqrt(8 D)."""
    return math.sqrt(8.0 * D)


def relaxed_field(grid, ops, shape, D, init, t_relax, dt, shift=None, poll=None):
    """A body's static field: ``init`` (``numerics.static_init``) ``pixel``, appendix A's
    relaxed step function of ``shape`` (:func:`step_function`, :func:`relax_indicator`), or
    ``smooth``, the relaxed continuum body (:func:`smooth_field`); relaxed for ``t_relax`` in
    steps ``dt``.  ``shift``: whole grid points by which the body is moved from
    ``shape.center``; ``poll`` as for :func:`relax_indicator`."""
    if init == "pixel":
        return relax_indicator(grid, ops, step_function(grid, shape, shift), D, t_relax, dt, poll)
    return smooth_field(grid, ops, shape, D, t_relax, dt, shift, poll)


def step_function(grid, shape, shift=None):
    """The 0/1 step function of ``shape`` on the physical layout (periodic offsets), moved by
    ``shift`` whole grid points (as an index: the unmoved one rolled, bit for bit)."""
    inside = shape.inside(*grid.offsets(shape.center, shift=physical_shift(grid, shift)))
    return grid.xp.broadcast_to(inside, grid.physical.shape)


def physical_shift(grid, shift):
    """``shift`` (points of the grid) in points of the physical layout (padded with 3/2)."""
    if shift is None or not any(shift):
        return None
    out = []
    for s, n, pn in zip(shift, grid.shape, grid.physical.global_shape):
        if (int(s) * pn) % n:
            raise ValueError(f"a shift by {list(shift)} grid points is no whole number of points "
                             f"of the padded grid {list(grid.physical.global_shape)}")
        out.append(int(s) * pn // n)
    return out


def relax_indicator(grid, ops, indicator, D, t_relax, dt, poll=None):
    """Relax a 0/1 indicator (physical layout) as in appendix A; returns the smooth field.

    The reaction is the cell's double well (:func:`phagompi.physics.terms.double_well`), with
    the delta that holds the volume exactly (module docstring).  ``poll`` (a collective callable
    or None) is called after every relaxation step; it may raise to stop the relaxation (a
    signal: minutes of steps at 256^3)."""
    xp = grid.xp
    phi = xp.asarray(indicator, dtype=grid.real_dtype)
    phi_hat = grid.forward(phi)
    steps = int(round(t_relax / dt)) if t_relax > 0 else 0
    if steps == 0:
        return phi
    return _relax(grid, ops, phi, phi_hat, D, t_relax, steps, poll)


def prediffusion_time(grid, D, t_relax):
    """tau_0 of ``smooth``: how long the continuum body is diffused before the relaxation
    takes over, min(t_relax, ln(1/SMOOTH_EPS) dx^2 / (pi^2 D)): the heat kernel damps the
    grid's Nyquist modes to SMOOTH_EPS (0.156 s at dx 0.8, D 0.5)."""
    dx = max(grid.physical.dx)
    return min(t_relax, math.log(1.0 / SMOOTH_EPS) * dx * dx / (math.pi ** 2 * D))


def smooth_field(grid, ops, shape, D, t_relax, dt, shift=None, poll=None):
    """The ``smooth`` static field of ``shape`` (module docstring): its continuum indicator's
    Fourier coefficients on the grid's modes, diffused exactly for tau_0, then relaxed for
    t_relax - tau_0 like :func:`relax_indicator` (``poll`` as there).  ``shift``: whole grid
    points by which the body is moved from ``shape.center`` (the A_full reference)."""
    k = [grid.backend.to_host(kk).astype(numpy.float64) for kk in grid.k]
    center = numpy.asarray(shape.center, dtype=float)
    if shift is not None:
        center = center + numpy.asarray(shift, dtype=float) * numpy.asarray(grid.dx)
    if hasattr(shape, "height"):             # the substrate: a slab per box
        f = shape.fourier(*k, grid.lengths)
    else:
        f = shape.fourier(*k)
    tau0 = prediffusion_time(grid, D, t_relax)
    k2 = k[0] ** 2 + k[1] ** 2 + k[2] ** 2
    phase = numpy.exp(-1j * (k[0] * center[0] + k[1] * center[1] + k[2] * center[2]))
    coef = f * phase * numpy.exp(-D * tau0 * k2) / grid.volume
    for axis, n in enumerate(grid.shape):    # the Nyquist modes: a real field has none
        if n % 2 == 0:
            m = numpy.rint(k[axis] * grid.lengths[axis] / (2.0 * math.pi))
            coef = numpy.where(numpy.abs(m) == n // 2, 0.0, coef)
    phi_hat = grid.backend.from_host(numpy.ascontiguousarray(coef, dtype=grid.complex_dtype))
    phi = grid.backward(phi_hat)
    phi_hat = grid.forward(phi)              # the forward transform's own mask (2/3)
    left = t_relax - tau0
    steps = int(round(left / dt)) if left > 0 else 0
    if steps == 0:
        return grid.backward(phi_hat, phi)
    return _relax(grid, ops, phi, phi_hat, D, left, steps, poll)


def _relax(grid, ops, phi, phi_hat, D, t_relax, steps, poll=None):
    """``steps`` steps of the volume-exact relaxation over ``t_relax``; ``phi`` is scratch;
    ``poll()`` after each step where given."""
    h = t_relax / steps
    prop = ops.diffusion_propagator(D, h)
    for _ in range(steps):
        grid.backward(phi_hat, phi)
        w = phi * (1.0 - phi)
        denom = grid.sum(w)
        delta = grid.sum(w * phi) / denom if denom > 0 else 0.5
        reaction = double_well(phi, delta)
        phi_hat = prop * (phi_hat + h * grid.forward(reaction))
        if poll is not None:
            poll()
    return grid.backward(phi_hat, phi)


def tanh_sphere(grid, center, radius, D_rho):
    """The cell's initial phase field: 1/2 (1 - tanh((r - R) / sqrt(8 D_rho))), r the periodic
    (minimum-image) distance to ``center``."""
    xp = grid.xp
    dx, dy, dz = grid.offsets(center)
    r = xp.sqrt(dx * dx + dy * dy + dz * dz)
    return 0.5 * (1.0 - xp.tanh((r - radius) / interface_width(D_rho)))
