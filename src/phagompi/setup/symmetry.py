"""Which mirror planes a scene has, and the check of ``grid.symmetry`` (run by
:func:`phagompi.setup.preflight.preflight`).

A mirrored axis (:mod:`phagompi.core.basis`) computes the fields on one side of the planes
``x = 0`` and ``x = L/2`` of the box, even or odd about them.  That is the full box's run only
when every body is its own mirror image about those planes: the cell and every particle
(placed at t = 0, or where it will be presented, with the cell's initial radius) centred on a
plane of the axis, and each body's shape symmetric about it (a sphere always; a spheroid or a
spherocylinder when its axis lies in the plane or along its normal).  The substrate is a slab
normal to z: symmetric about every such plane.  Each body's shape is tested on
:data:`SAMPLES` points around it against their mirror images.
"""

from __future__ import annotations

import copy

import numpy

from phagompi.core.basis import SYMMETRIES, symmetry_axes
from phagompi.physics.geometry import Sphere, place_particle
from phagompi.setup.geometry_checks import box_lengths, cell_center, half_extents
from phagompi.setup.scene import SceneError

#: points per body and axis at which the shape is compared with its mirror image
SAMPLES = 4096


def _off_plane(c, length):
    """Distance of the coordinate ``c`` from the nearest mirror plane 0 or L/2 (mod L)."""
    half = 0.5 * length
    r = float(c) % half
    return min(r, half - r)


def _shape_refusal(shape, axis):
    """Why ``shape`` (centred on a plane) is not its own mirror image about the plane of
    ``axis`` through its centre, or None."""
    rng = numpy.random.default_rng(1234 + axis)
    reach = 1.2 * half_extents(shape)[:, None]
    d = rng.uniform(-1.0, 1.0, (3, SAMPLES)) * reach
    m = d.copy()
    m[axis] = -m[axis]
    differ = int(numpy.count_nonzero(numpy.asarray(shape.inside(*d)) != shape.inside(*m)))
    return None if differ == 0 else (f"its shape is not symmetric about that plane ({differ} of "
                                     f"{SAMPLES} sampled points differ from their mirror images)")


def bodies(scene):
    """[(name, shape)] of the cell and of every particle where it is placed or presented."""
    lengths = box_lengths(scene)
    center = cell_center(scene, lengths)
    rc = scene["cell"]["radius"]
    out = [("the cell", Sphere(numpy.asarray(center, dtype=float), rc))]
    for i, p in enumerate(scene["particles"]):
        out.append((f"particles.{i}", place_particle(copy.deepcopy(p), center, lambda e: rc)))
    return out


def refusal(scene, axes):
    """Why the scene is not symmetric about the mirror planes of ``axes``, or None."""
    lengths = box_lengths(scene)
    for axis in axes:
        name = "xyz"[axis]
        for body, shape in bodies(scene):
            off = _off_plane(shape.center[axis], lengths[axis])
            if off > 1e-9 * lengths[axis]:
                return (f"{body} is centred at {name} = {float(shape.center[axis]):g} um, not on "
                        f"a mirror plane {name} = 0 or {lengths[axis] / 2:g} um")
            why = _shape_refusal(shape, axis)
            if why:
                return f"{body}: {why} ({name} = {float(shape.center[axis]):g} um)"
    return None


def symmetric_axes(scene):
    """The mirrored axes (of x and y) about whose planes the scene is symmetric."""
    return tuple(a for a in (0, 1) if refusal(scene, (a,)) is None)


#: from this actin strength on, ``auto`` takes the full box: full-box runs at alpha 7 (r_p 3)
#: and alpha 8 (r_p 5) break the mirror symmetry (an actin cap off the axis; docs/core.md)
BREAKS_FROM_ALPHA = 7.0


def resolve_auto(scene):
    """``grid.symmetry = "auto"`` made the mirror planes the scene has (both, one, or none;
    none where the numerics take no mirror box, or from alpha BREAKS_FROM_ALPHA on, where the
    state breaks the symmetry), in place; returns why, in one phrase."""
    nu = scene["numerics"]
    if nu["dealias"] == "3/2" or nu["backend"] != "numpy":
        axes, why = (), "3/2 padding and CuPy take no mirror box"
    elif scene["model"]["alpha"] >= BREAKS_FROM_ALPHA:
        axes, why = (), (f"the full box: from alpha {BREAKS_FROM_ALPHA:g} on the state breaks the "
                         "mirror symmetry (full-box runs at alpha 7, r_p 3 and alpha 8, r_p 5: "
                         "an actin cap off the axis)")
    else:
        axes = symmetric_axes(scene)
        broken = [refusal(scene, (a,)) for a in (0, 1) if a not in axes]
        why = ("every body is its own mirror image about " +
               " and ".join(f"{'xy'[a]} = 0, L/2" for a in axes) if axes else "")
        if broken:
            why += ("; " if why else "") + "; ".join(broken)
    scene["grid"]["symmetry"] = {v: k for k, v in SYMMETRIES.items()}[axes]
    return why


def check_symmetry(scene):
    """Refuse a ``grid.symmetry`` the scene breaks, or one the grid cannot take, in one line;
    ``auto`` is resolved first (:func:`resolve_auto`)."""
    if scene["grid"]["symmetry"] == "auto":
        resolve_auto(scene)
    name = scene["grid"]["symmetry"]
    axes = symmetry_axes(name)
    if not axes:
        return
    why = refusal(scene, axes)
    if why:
        raise SceneError(f"grid.symmetry = {name!r}: {why}; set grid.symmetry = 'none'")
    if scene["numerics"]["dealias"] == "3/2" or scene["numerics"]["backend"] != "numpy":
        raise SceneError(f"grid.symmetry = {name!r} runs on the CPU without 3/2 padding: set "
                         "grid.symmetry = 'none', or numerics.dealias = 'none' or '2/3' and "
                         "numerics.backend = 'numpy'")
