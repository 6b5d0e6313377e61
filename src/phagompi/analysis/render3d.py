"""3D pictures of a snapshot: shaded isosurfaces of the cell, the particles and the substrate.

Offscreen (matplotlib's Agg through :class:`matplotlib.figure.Figure`, no pyplot, no display).
The isosurfaces come from :func:`isosurface`, a vectorised marching-tetrahedra extraction in
numpy (each grid cube cut into six tetrahedra along its main diagonal, vertices linearly
interpolated on the edges), so no mesh library is needed.  All triangles go into one
``Poly3DCollection`` so that matplotlib depth-sorts the cell against the particle per triangle.
"""

from __future__ import annotations

import math

import numpy

from phagompi.core.errors import InputError

MAX_POINTS = 96 ** 3        # the picture's grid is strided down to at most about this many points

# the six tetrahedra of a unit cube sharing the diagonal (0,0,0)-(1,1,1), as corner offsets
_TETS = []
for _a, _b in ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)):
    _e1, _e2 = numpy.eye(3, dtype=int)[_a], numpy.eye(3, dtype=int)[_b]
    _TETS.append(numpy.array([[0, 0, 0], _e1, _e1 + _e2, [1, 1, 1]]))

# per inside-pattern of a tetrahedron's 4 corners: triangles as triples of corner pairs (edges)
_CASES = {}
for _code in range(1, 15):
    _ins = [v for v in range(4) if _code >> v & 1]
    _out = [v for v in range(4) if not _code >> v & 1]
    if len(_ins) in (1, 3):
        lone, rest = (_ins[0], _out) if len(_ins) == 1 else (_out[0], _ins)
        _CASES[_code] = [[(lone, rest[0]), (lone, rest[1]), (lone, rest[2])]]
    else:
        (a, b), (c, d) = _ins, _out
        _CASES[_code] = [[(a, c), (a, d), (b, d)], [(a, c), (b, d), (b, c)]]


def isosurface(field, level=0.5, spacing=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0)):
    """Triangles (k, 3, 3) of ``field == level`` for a [x, y, z] array, in physical coordinates.

    Each triangle is oriented with its normal (right-hand rule) pointing out of the region
    ``field > level``.  Not periodic: the surface stops at the array's faces."""
    f = numpy.asarray(field, dtype=float)
    nx, ny, nz = f.shape
    corners = [f[i:nx - 1 + i, j:ny - 1 + j, k:nz - 1 + k]
               for i in (0, 1) for j in (0, 1) for k in (0, 1)]
    above = sum((c > level).astype(numpy.int8) for c in corners)
    cubes = numpy.argwhere((above > 0) & (above < 8))         # cubes the surface crosses
    if not len(cubes):
        return numpy.zeros((0, 3, 3))
    tris = []
    for tet in _TETS:
        idx = cubes[:, None, :] + tet[None, :, :]               # (m, 4, 3) corner indices
        val = f[idx[..., 0], idx[..., 1], idx[..., 2]]          # (m, 4)
        code = ((val > level) * (1 << numpy.arange(4))).sum(axis=1)
        for c, triangles in _CASES.items():
            sel = code == c
            if not sel.any():
                continue
            p, v = idx[sel].astype(float), val[sel]
            inside = p[:, [q for q in range(4) if c >> q & 1]].mean(axis=1)
            for tri in triangles:
                pts = []
                for a, b in tri:
                    w = ((level - v[:, a]) / (v[:, b] - v[:, a]))[:, None]
                    pts.append(p[:, a] + w * (p[:, b] - p[:, a]))
                t = numpy.stack(pts, axis=1)                    # (s, 3, 3)
                normal = numpy.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
                flip = (normal * (t.mean(axis=1) - inside)).sum(axis=1) < 0
                t[flip] = t[flip][:, ::-1]
                tris.append(t)
    tris = numpy.concatenate(tris)
    return tris * numpy.asarray(spacing, float) + numpy.asarray(origin, float)


def centre_shift(mask):
    """Per axis, the roll (in points) that moves the periodic circular mean of ``mask`` to the
    middle of the box; a region straddling the periodic boundary comes out whole."""
    shifts = []
    for axis, n in enumerate(mask.shape):
        w = mask.sum(axis=tuple(a for a in range(3) if a != axis)).astype(float)
        ang = 2 * math.pi * numpy.arange(n) / n
        m = math.atan2((w * numpy.sin(ang)).sum(), (w * numpy.cos(ang)).sum()) * n / (2 * math.pi)
        shifts.append(int(round(n / 2 - m % n)))     # in (-n/2, n/2]: index i - shift is the
    return shifts                                    # original one, coordinates kept


def prepare(fields, dx, max_points=MAX_POINTS, margin=3):
    """Roll the periodic [x, y, z] arrays in ``fields`` (``rho`` first) so that the cell sits in
    the middle, crop to the cell's and particles' region (rho or Phi > 1/2, plus ``margin``
    points) and stride down to at most ``max_points``.  Returns (cropped fields, origin in
    microns of the first kept point, spacing, stride); coordinates are minimum-image ones
    around the cell, so the cell's centre keeps its coordinates."""
    rho = fields["rho"]
    shift = centre_shift(rho > 0.5)
    rolled = {k: numpy.roll(v, shift, axis=(0, 1, 2)) for k, v in fields.items()}
    region = rolled["rho"] > 0.5
    for k, v in rolled.items():
        if k.startswith("Phi_particle"):
            region |= v > 0.5
    lo, hi = [], []
    for axis, n in enumerate(rho.shape):
        any_ = region.any(axis=tuple(a for a in range(3) if a != axis))
        where = numpy.flatnonzero(any_)
        lo.append(max(0, where[0] - margin) if len(where) else 0)
        hi.append(min(n, where[-1] + margin + 1) if len(where) else n)
    size = numpy.prod([h - l for l, h in zip(lo, hi)])
    stride = max(1, math.ceil((size / max_points) ** (1 / 3)))
    crop = tuple(slice(l, h, stride) for l, h in zip(lo, hi))
    out = {k: v[crop] for k, v in rolled.items()}
    origin = [(l - s) * d for l, s, d in zip(lo, shift, dx)]
    spacing = [d * stride for d in dx]
    return out, origin, spacing, stride


COLOURS = {"cell": (0.35, 0.60, 0.90, 1.0), "particle": (0.95, 0.55, 0.15, 1.0),
           "substrate": (0.95, 0.85, 0.30, 1.0)}


def trilinear(f, pts, periodic=True):
    """Trilinear interpolation of the array ``f`` at index-space points ``pts`` (..., 3);
    periodic, or clamped to the array when ``periodic`` is False."""
    n = numpy.array(f.shape)
    base = numpy.floor(pts).astype(int)
    if not periodic:
        base = numpy.clip(base, 0, n - 2)
    w = pts - base
    out = numpy.zeros(pts.shape[:-1])
    for c in numpy.ndindex(2, 2, 2):
        idx = (base + c) % n
        weight = numpy.prod(numpy.where(c, w, 1 - w), axis=-1)
        out += weight * f[idx[..., 0], idx[..., 1], idx[..., 2]]
    return out


def surface_normals(field, tris, spacing, origin):
    """Unit normals of ``tris`` from the field's gradient at their centroids, pointing out of
    ``field > level`` (smoother than the facets' own normals)."""
    pts = (tris.mean(axis=1) - numpy.asarray(origin)) / numpy.asarray(spacing)
    grad = numpy.stack([trilinear(g, pts, periodic=False)
                        for g in numpy.gradient(numpy.asarray(field, float), *spacing)], axis=-1)
    norm = numpy.linalg.norm(grad, axis=1, keepdims=True)
    return -grad / numpy.maximum(norm, 1e-300)


def surfaces(fields, origin, spacing):
    """{name: (triangles, normals)} of the rho, Phi_particle_* and Phi_substrate = 1/2
    isosurfaces of [x, y, z] arrays on a grid starting at ``origin`` (microns)."""
    out = {}
    for k, v in fields.items():
        if k == "rho" or k.startswith("Phi_"):
            t = isosurface(v, 0.5, spacing, origin)
            out["cell" if k == "rho" else k[4:]] = (t, surface_normals(v, t, spacing, origin))
    return out


def _direction(elev, azim):
    e, a = math.radians(elev), math.radians(azim)
    return numpy.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])


def shade(tris, normal, colours, view):
    """Per-face colours lit by a light above and to the left of the camera: ambient, Lambert
    and a little specular; faces turned away from the camera are dropped (opaque bodies)."""
    eye = _direction(*view)
    light = _direction(min(85.0, view[0] + 35.0), view[1] - 40.0)
    half = (eye + light) / numpy.linalg.norm(eye + light)
    facing = normal @ eye > -0.05
    diffuse = numpy.clip(normal @ light, 0.0, 1.0)
    spec = numpy.clip(normal @ half, 0.0, 1.0) ** 20
    rgb = colours[:, :3] * (0.35 + 0.65 * diffuse)[:, None] + 0.15 * spec[:, None]
    out = numpy.concatenate([numpy.clip(rgb, 0, 1), colours[:, 3:]], axis=1)
    return tris[facing], out[facing]


def draw(ax, surf, view=(25.0, -60.0)):
    """Draw the triangles of ``surf`` (from :func:`surfaces`) shaded into the 3D axes ``ax``;
    returns the triangles."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    tris, normals, colours = [], [], []
    for name, (t, n) in surf.items():
        if len(t):
            tris.append(t)
            normals.append(n)
            key = "substrate" if name == "substrate" else ("cell" if name == "cell" else "particle")
            colours.append(numpy.tile(COLOURS[key], (len(t), 1)))
    if not tris:
        raise InputError("snapshot: no isosurface at 1/2 in the fields (is rho all below 1/2?)")
    tris, colours = numpy.concatenate(tris), numpy.concatenate(colours)
    shown, faces = shade(tris, numpy.concatenate(normals), colours, view)
    # edges in the face colour close the hairline gaps that antialiasing leaves between faces
    ax.add_collection3d(Poly3DCollection(shown, facecolors=faces, edgecolors=faces, linewidths=0.3))
    lo, hi = tris.reshape(-1, 3).min(axis=0), tris.reshape(-1, 3).max(axis=0)
    for setter, a, b in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), lo, hi):
        setter(a, b)
    ax.set_box_aspect(tuple(numpy.maximum(hi - lo, 1e-9)))
    ax.view_init(elev=view[0], azim=view[1])
    from matplotlib.ticker import MaxNLocator

    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(5))
    ax.set_xlabel("x (µm)")
    ax.set_ylabel("y (µm)")
    ax.set_zlabel("z (µm)")
    return tris
