"""Shapes of the static bodies and their placement against the cell (lengths in microns).

Each shape gives the pixel-wise indicator ``inside(dx, dy, dz)`` (True inside), of the offsets
from its centre (minimum image in the periodic box, :meth:`Grid.offsets`), that
appendix A of the paper relaxes into a smooth static phase field, and its support distance
``extent(e)``: how far its surface reaches from its centre along the unit vector ``e``, used
to place it touching the cell.

Each shape also gives ``fourier(kx, ky, kz)``: the Fourier transform ``Int_body exp(-i k.x) dx``
of its continuum indicator about its centre (sphere and spheroid in closed form, the
spherocylinder's caps by Gauss-Legendre quadrature), from which the ``smooth`` static fields
start (:mod:`phagompi.physics.static_fields`).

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
from scipy.special import j1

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


def _ball(q):
    """3 j1(q) / q: the Fourier transform of the unit ball over its volume (1 at q = 0)."""
    q = numpy.asarray(q, dtype=float)
    small = q < 1e-2
    qs = numpy.where(small, 1.0, q)
    exact = 3.0 * (numpy.sin(qs) - qs * numpy.cos(qs)) / qs ** 3
    q2 = q * q
    return numpy.where(small, 1.0 - q2 / 10.0 + q2 * q2 / 280.0, exact)


def _disc(q):
    """2 J1(q) / q: the Fourier transform of the unit disc over its area (1 at q = 0)."""
    q = numpy.asarray(q, dtype=float)
    small = q < 1e-4
    qs = numpy.where(small, 1.0, q)
    return numpy.where(small, 1.0 - q * q / 8.0, 2.0 * j1(qs) / qs)


def _k_axial(kx, ky, kz, axis):
    """(k_par, k_perp) of the wavevector relative to the unit ``axis``."""
    kp = kx * axis[0] + ky * axis[1] + kz * axis[2]
    return kp, numpy.sqrt(numpy.maximum(kx * kx + ky * ky + kz * kz - kp * kp, 0.0))


CAP_NODES = 48   # Gauss-Legendre nodes over a spherocylinder cap (integrand analytic in s)


@dataclass
class Sphere:
    center: numpy.ndarray
    radius: float

    def inside(self, dx, dy, dz):
        return dx * dx + dy * dy + dz * dz <= self.radius ** 2

    def extent(self, e):
        return self.radius

    def fourier(self, kx, ky, kz):
        return self.volume * _ball(numpy.sqrt(kx * kx + ky * ky + kz * kz) * self.radius)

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

    def fourier(self, kx, ky, kz):
        kp, kq = _k_axial(kx, ky, kz, self.axis)      # the unit ball under x = A y
        return self.volume * _ball(numpy.sqrt((self.a * kq) ** 2 + (self.c * kp) ** 2))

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

    def fourier(self, kx, ky, kz):
        """The cylinder in closed form, plus the two half-ball caps (mirror images, so their
        sum is real): 2 Int_0^r pi rho(s)^2 disc(k_perp rho) cos(k_par (L/2 + s)) ds."""
        kp, kq = _k_axial(kx, ky, kz, self.axis)
        r, h = self.radius, 0.5 * self.length
        out = math.pi * r * r * self.length * _disc(kq * r) * numpy.sinc(kp * h / math.pi)
        nodes, weights = numpy.polynomial.legendre.leggauss(CAP_NODES)
        for x, w in zip(nodes, weights):
            s = 0.5 * r * (x + 1.0)
            rho2 = r * r - s * s
            out = out + (w * r * math.pi * rho2) * _disc(kq * math.sqrt(rho2)) * numpy.cos(kp * (h + s))
        return out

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

    def fourier(self, kx, ky, kz, lengths):
        """Of the slab 0 <= z < height (about z = 0), per box: nonzero only at kx = ky = 0."""
        h = self.height
        kzs = numpy.where(kz == 0, 1.0, kz)
        f = numpy.where(kz == 0, h, (1.0 - numpy.exp(-1j * kzs * h)) / (1j * kzs))
        return numpy.where((kx == 0) & (ky == 0), lengths[0] * lengths[1] * f, 0.0)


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
