"""The geometric checks of a resolved scene (run by :func:`phagompi.setup.preflight.preflight`):
the cell and the particles placed at t = 0 fit in the box, no two bodies interpenetrate, no
particle starts deep inside the cell, and the A_full reference's shell fits in the box.

Each refusal is one line naming the field (:class:`~phagompi.setup.scene.SceneError`).
"""

from __future__ import annotations

import copy
import math

import numpy

from phagompi.physics.geometry import Sphere, Spherocylinder, Spheroid, particle_shape, place_particle
from phagompi.physics.static_fields import interface_width
from phagompi.setup.scene import SceneError

# lattice points per axis at most when testing two shapes for a common point
OVERLAP_SAMPLES = 96


def box_lengths(scene):
    """The box lengths N * dx per axis, micron (as :class:`Grid` computes them)."""
    dx = float(scene["grid"]["dx"])
    return tuple(n * dx for n in scene["grid"]["n"])


def cell_center(scene, lengths):
    """cell.center, or the box centre; on a substrate, the cell starts resting on its surface."""
    c = scene["cell"]["center"]
    if c is not None:
        return numpy.asarray(c, dtype=float)
    c = [0.5 * L for L in lengths]
    if scene["substrate"]["enabled"]:
        c[2] = scene["substrate"]["height"] + scene["cell"]["radius"]
    return numpy.asarray(c, dtype=float)


def half_extents(shape):
    """How far ``shape`` reaches from its centre along x, y and z: its support along each axis
    (a spheroid's sqrt(a^2 (1 - n_i^2) + c^2 n_i^2), a spherocylinder's r + L |n_i| / 2)."""
    return numpy.array([shape.extent(e) for e in numpy.eye(3)])


def check_inside(lengths, name, center, half, margin):
    """Refuse a body reaching within ``margin`` of a face of the box (its field would wrap)."""
    center, half = numpy.asarray(center, dtype=float), numpy.asarray(half, dtype=float)
    for axis in range(3):
        lo, hi = center[axis] - half[axis] - margin, center[axis] + half[axis] + margin
        if lo < 0 or hi > lengths[axis]:
            reach = ", ".join(f"{h:.3g}" for h in half)
            raise SceneError(f"{name} (centre {_fmt(center)}, reach {reach} um along x, y, z) does "
                             f"not fit in the box {_fmt(lengths)} um with a margin of {margin:.2g} "
                             f"um; enlarge grid.n or move it")


def _fmt(values):
    return "[" + ", ".join(f"{v:.4g}" for v in values) + "]"


def cell_depth_limit(scene):
    """How deep a particle may start inside the cell's initial sphere: one interface width
    sqrt(8 D_rho) of the cell (2 um for table 1's D_rho = 0.5), where rho is still below 0.88:
    inside the diffuse boundary, not in the bulk."""
    return interface_width(scene["model"]["D_rho"])


def _shrunk(shape, by):
    """``shape`` with its surface moved inward by ``by`` (None when nothing is left)."""
    if isinstance(shape, Sphere):
        return Sphere(shape.center, shape.radius - by) if shape.radius > by else None
    if isinstance(shape, Spheroid):
        if min(shape.a, shape.c) <= by:
            return None
        return Spheroid(shape.center, shape.a - by, shape.c - by, shape.axis)
    if shape.radius <= by:
        return None
    return Spherocylinder(shape.center, shape.radius - by, shape.length, shape.axis)


def shapes_intersect(a, b, spacing):
    """Do the shapes ``a`` and ``b`` share a point of a lattice of about ``spacing`` (at most
    OVERLAP_SAMPLES per axis) over the intersection of their bounding boxes?"""
    ca, cb = numpy.asarray(a.center, float), numpy.asarray(b.center, float)
    lo = numpy.maximum(ca - half_extents(a), cb - half_extents(b))
    hi = numpy.minimum(ca + half_extents(a), cb + half_extents(b))
    if numpy.any(lo >= hi):
        return False
    axes = []
    for i in range(3):
        count = int(min(OVERLAP_SAMPLES, max(2, math.ceil((hi[i] - lo[i]) / spacing))))
        axes.append(lo[i] + (numpy.arange(count) + 0.5) * (hi[i] - lo[i]) / count)
    x, y, z = numpy.meshgrid(*axes, indexing="ij", sparse=True)
    both = a.inside(x - ca[0], y - ca[1], z - ca[2]) & b.inside(x - cb[0], y - cb[1], z - cb[2])
    return bool(numpy.any(both))


def placed_bodies(scene):
    """(cell centre, {particle index: shape}) of the particles whose place is known before the
    run (present at t = 0, or given a centre); computed on a copy, the scene is left as it is."""
    lengths = box_lengths(scene)
    center = cell_center(scene, lengths)
    rc = scene["cell"]["radius"]
    shapes = {}
    for i, p in enumerate(scene["particles"]):
        if p["appear_time"] > 0 and p["center"] is None:
            continue
        shapes[i] = place_particle(copy.deepcopy(p), center, lambda e: rc)
    return center, shapes


def check_geometry(scene):
    """Box fit of the cell and the placed particles; overlaps of bodies and the cell depth."""
    lengths = box_lengths(scene)
    m = scene["model"]
    center, shapes = placed_bodies(scene)
    rc = scene["cell"]["radius"]
    check_inside(lengths, "the cell", center, [rc] * 3, interface_width(m["D_rho"]))
    for i, shape in shapes.items():
        check_inside(lengths, f"particles.{i}", shape.center, half_extents(shape),
                     interface_width(m["D_phi"]))
    dx = float(scene["grid"]["dx"])
    spacing = 0.25 * dx
    items = sorted(shapes.items())
    for k, (i, a) in enumerate(items):
        for j, b in items[k + 1:]:
            sa, sb = _shrunk(a, 0.25 * dx), _shrunk(b, 0.25 * dx)
            if sa is not None and sb is not None and shapes_intersect(sa, sb, spacing):
                raise SceneError(f"particles.{i} and particles.{j} overlap (centres "
                                 f"{_fmt(a.center)} and {_fmt(b.center)} um); move them apart")
    s = scene["substrate"]
    if s["enabled"]:
        for i, a in items:
            bottom = a.center[2] - half_extents(a)[2]
            if bottom < s["height"] - 0.5 * dx:
                raise SceneError(f"particles.{i} reaches into the substrate (lowest point z = "
                                 f"{bottom:.3g} um, substrate.height = {s['height']:g} um); "
                                 "raise it")
    depth = cell_depth_limit(scene)
    core = Sphere(center, rc - depth) if rc > depth else None
    for i, a in items:
        if scene["particles"][i]["appear_time"] > 0 or core is None:
            continue
        if shapes_intersect(core, a, min(spacing, 0.1 * rc)):
            raise SceneError(f"particles.{i} starts inside the cell, deeper than {depth:.3g} um "
                             f"below its surface (centre {_fmt(a.center)} um, cell radius {rc:g} "
                             f"um at {_fmt(center)}); raise particles.{i}.gap or move it")


def check_reference_fits(scene):
    """The A_full reference puts each particle at the box centre inside a shell of the cell's
    volume plus the particle's, radius (r_c^3 + r_eq^3)^(1/3); it needs 2 um to the box faces."""
    if scene["numerics"]["reference"] != "auto":
        return
    lengths = box_lengths(scene)
    rc = scene["cell"]["radius"]
    for i, p in enumerate(scene["particles"]):
        probe = dict(p, axis=p["axis"] if p["axis"] is not None else [0.0, 0.0, 1.0])
        r_eq = (3.0 * particle_shape(probe, numpy.zeros(3)).volume / (4.0 * math.pi)) ** (1 / 3)
        r_out = (rc ** 3 + r_eq ** 3) ** (1.0 / 3.0)
        if r_out + 2.0 > 0.5 * min(lengths):
            raise SceneError(f"reference run for A_full of particles.{i}: the engulfing shell "
                             f"(radius {r_out:.3g} um) does not fit in the box {_fmt(lengths)} um; "
                             "enlarge grid.n")
