"""Static phase fields of the bodies (appendix A of the paper) and the cell's initial profile.

A body's field Phi starts as the pixel-wise step function of its shape and is relaxed for a
time ``t_relax`` (the paper: 2 s) with the volume-conserving Allen-Cahn dynamics

    dPhi/dt = D_Phi Lap Phi - Phi (1 - Phi) (delta - Phi),

at fixed volume: delta = Int Phi^2 (1 - Phi) / Int Phi (1 - Phi) makes the reaction term
integrate to zero, and diffusion conserves the mean, so Int Phi stays the volume of the step
function exactly (a penalty mu (Int Phi - V) with the cell's mu = 0.02 let an r = 2 particle
lose 17 % of its volume in 2 s: measured).  Diffusion exact in Fourier space, the rest explicit
(step ``dt``).  The result is then frozen.  Psi, the actin-nucleation field, is the same array
as Phi unless the scene gives the body its own D_psi: then the step function is relaxed again
with D_psi, which sets its decay length (interface width ~ sqrt(8 D_psi)).
"""

from __future__ import annotations

import math

from phagompi.physics.terms import double_well


def interface_width(D):
    """Width w of the planar profile 1/2 (1 - tanh(x / w)) of the Allen-Cahn term: sqrt(8 D)."""
    return math.sqrt(8.0 * D)


def relax_indicator(grid, ops, indicator, D, t_relax, dt):
    """Relax a 0/1 indicator (physical layout) as in appendix A; returns the smooth field.

    The reaction is the cell's double well (:func:`phagompi.physics.terms.double_well`), with
    the delta that holds the volume exactly (module docstring)."""
    xp = grid.xp
    phi = xp.asarray(indicator, dtype=grid.real_dtype)
    phi_hat = grid.forward(phi)
    steps = int(round(t_relax / dt)) if t_relax > 0 else 0
    if steps == 0:
        return phi
    h = t_relax / steps
    prop = ops.diffusion_propagator(D, h)
    for _ in range(steps):
        grid.backward(phi_hat, phi)
        w = phi * (1.0 - phi)
        denom = grid.sum(w)
        delta = grid.sum(w * phi) / denom if denom > 0 else 0.5
        reaction = double_well(phi, delta)
        phi_hat = prop * (phi_hat + h * grid.forward(reaction))
    return grid.backward(phi_hat, phi)


def tanh_sphere(grid, center, radius, D_rho):
    """The cell's initial phase field: 1/2 (1 - tanh((r - R) / sqrt(8 D_rho))), r the periodic
    (minimum-image) distance to ``center``."""
    xp = grid.xp
    dx, dy, dz = grid.offsets(center)
    r = xp.sqrt(dx * dx + dy * dy + dz * dz)
    return 0.5 * (1.0 - xp.tanh((r - radius) / interface_width(D_rho)))
