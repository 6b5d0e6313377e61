"""Shapes of the static bodies and their placement against the cell (lengths in microns).

Each shape gives the pixel-wise indicator ``inside(dx, dy, dz)`` (True inside), of the offsets
from its centre (minimum image in the periodic box, :meth:`Grid.offsets`), that
appendix A of the paper relaxes into a smooth static phase field, and its support distance
``extent(e)``: how far its surface reaches from its centre along the unit vector ``e``, used
to place it touching the cell.

Placement ("touching the cell at polar angle theta"): the contact direction is
``e = (sin t cos f, sin t sin f, cos t)`` from the cell centre (theta from +z, phi the azimuth);
``contact = tip | bottom`` puts the symmetry axis along ``e`` (prolate tip first, oblate flat
face first), ``side | rim`` puts it across ``e`` (along ``e_theta``).  The particle centre is at
``cell_center + (r_cell + gap + extent(e)) e``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy

POLE_CONTACTS = ("tip", "bottom")


def unit(v):
    v = numpy.asarray(v, dtype=float)
    return v / numpy.linalg.norm(v)


def direction(theta_deg, phi_deg):
    t, f = math.radians(theta_deg), math.radians(phi_deg)
    return numpy.array([math.sin(t) * math.cos(f), math.sin(t) * math.sin(f), math.cos(t)])


def theta_direction(theta_deg, phi_deg):
    t, f = math.radians(theta_deg), math.radians(phi_deg)
    return numpy.array([math.cos(t) * math.cos(f), math.cos(t) * math.sin(f), -math.sin(t)])


def _axial(dx, dy, dz, axis):
    """(s, q2): the offset's component along the unit ``axis`` and its squared distance from it."""
    s = dx * axis[0] + dy * axis[1] + dz * axis[2]
    return s, dx * dx + dy * dy + dz * dz - s * s


@dataclass
class Sphere:
    center: numpy.ndarray
    radius: float

    def inside(self, dx, dy, dz):
        return dx * dx + dy * dy + dz * dz <= self.radius ** 2

    def extent(self, e):
        return self.radius

    def bounding_radius(self):
        return self.radius

    @property
    def volume(self):
        return 4.0 / 3.0 * math.pi * self.radius ** 3


@dataclass
class Spheroid:
    """Rotational ellipsoid: equatorial semi-axis a, polar semi-axis c along ``axis``."""

    center: numpy.ndarray
    a: float
    c: float
    axis: numpy.ndarray

    def inside(self, dx, dy, dz):
        s, q2 = _axial(dx, dy, dz, self.axis)
        return q2 / self.a ** 2 + s * s / self.c ** 2 <= 1.0

    def extent(self, e):
        cos2 = float(numpy.dot(unit(e), self.axis)) ** 2
        return math.sqrt(self.a ** 2 * (1.0 - cos2) + self.c ** 2 * cos2)

    def bounding_radius(self):
        return max(self.a, self.c)

    @property
    def volume(self):
        return 4.0 / 3.0 * math.pi * self.a ** 2 * self.c


@dataclass
class Spherocylinder:
    """Cylinder of radius r and length L along ``axis``, capped by two half-spheres."""

    center: numpy.ndarray
    radius: float
    length: float
    axis: numpy.ndarray

    def inside(self, dx, dy, dz):
        s, q2 = _axial(dx, dy, dz, self.axis)
        h = 0.5 * self.length
        beyond = numpy.maximum(numpy.abs(s) - h, 0.0)   # axial distance past the cylinder part
        return q2 + beyond * beyond <= self.radius ** 2

    def extent(self, e):
        return self.radius + 0.5 * self.length * abs(float(numpy.dot(unit(e), self.axis)))

    def bounding_radius(self):
        return self.radius + 0.5 * self.length

    @property
    def volume(self):
        return math.pi * self.radius ** 2 * (self.length + 4.0 / 3.0 * self.radius)


@dataclass
class Substrate:
    """A flat slab ``0 <= z < height`` filling the bottom of the periodic box."""

    height: float
    center = numpy.zeros(3)

    def inside(self, dx, dy, dz):
        return (dz >= 0) & (dz < self.height)


def particle_shape(p, center):
    """The shape object of a resolved particle table placed at ``center``."""
    if p["shape"] == "sphere":
        return Sphere(center, p["radius"])
    axis = unit(p["axis"])
    if p["shape"] == "spheroid":
        a, c = p["semi_axes"]
        return Spheroid(center, a, c, axis)
    return Spherocylinder(center, p["radius"], p["length"], axis)


def place_particle(p, cell_center, cell_extent):
    """Resolve a particle's axis and centre (in place) and return its shape.

    ``cell_extent(e)`` is the distance from ``cell_center`` to the cell's surface along ``e``
    (the initial radius at t = 0, measured from rho for particles presented later).
    """
    e = direction(p["theta"], p["phi"])
    if p["axis"] is None:
        p["axis"] = list(e if p["contact"] in POLE_CONTACTS else theta_direction(p["theta"], p["phi"]))
    if p["center"] is None:
        probe = particle_shape(p, numpy.zeros(3))
        dist = cell_extent(e) + p["gap"] + probe.extent(e)
        p["center"] = list(numpy.asarray(cell_center, dtype=float) + dist * e)
    return particle_shape(p, numpy.asarray(p["center"], dtype=float))
