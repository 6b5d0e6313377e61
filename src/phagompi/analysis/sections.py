"""Pictures of a run's snapshots: the 3D picture (Fig. 1) and the cross-section through the
cell and its particles, with the snapshot readers they share."""

from __future__ import annotations

import math

import numpy

from phagompi.analysis.style import new_axes
from phagompi.core.errors import InputError
from phagompi.io.rundir import RunDirectory, snapshot_index
from phagompi.io.rundir import list_snapshots as snapshot_files


def load_scene(directory):
    """The run's resolved scene.toml as a dict ({} when absent)."""
    rundir = RunDirectory(directory)
    return rundir.read_scene() if rundir.scene_path.is_file() else {}


def list_snapshots(directory):
    """[(k, t, path)] of the run's snapshots/snap_<k>.h5, in order."""
    import h5py

    out = []
    for path in snapshot_files(RunDirectory(directory).snapshots):
        with h5py.File(path, "r") as f:
            out.append((snapshot_index(path), float(f.attrs["t"]), path))
    return out


def pick_snapshot(directory, time=None, index=None):
    """(k, t, path): snapshot number ``index`` (as in snap_<k>.h5; negative counts from the
    end), or the one nearest ``time``, or the last."""
    snaps = list_snapshots(directory)
    if not snaps:
        raise InputError(f"{directory}: no snapshots (run with --set output.snapshot_every=...)")
    if index is not None:
        if index < 0 and -index <= len(snaps):
            return snaps[index]
        hit = [s for s in snaps if s[0] == index]
        if not hit:
            raise InputError(f"{directory}: no snapshot {index} (there are {snaps[0][0]}..{snaps[-1][0]})")
        return hit[0]
    if time is not None:
        return min(snaps, key=lambda s: abs(s[1] - time))
    return snaps[-1]


def load_snapshot(directory, time=None, index=None, max_points=192 ** 3):
    """(t, fields, dx): rho, pabs, Phi_* as [x, y, z] arrays, read with a stride when the grid
    has more than ``max_points`` points; dx the (strided) spacing in microns."""
    import h5py

    k, t, path = pick_snapshot(directory, time, index)
    grid = load_scene(directory).get("grid")
    if not grid:
        raise InputError(f"{directory}: no {RunDirectory.SCENE} (needed for the grid spacing)")
    fields = {}
    with h5py.File(path, "r") as f:
        shape = f["rho"].shape
        s = max(1, math.ceil((numpy.prod(shape) / max_points) ** (1 / 3)))
        for name in ("rho", "pabs"):
            if name in f:
                fields[name] = f[name][::s, ::s, ::s].T
    static = path.parent / "static.h5"
    if static.is_file():
        with h5py.File(static, "r") as f:
            for name in f:
                if name.startswith("Phi_"):
                    fields[name] = f[name][::s, ::s, ::s].T
    return t, fields, [grid["dx"] * s] * 3


def plot_snapshot(directory, time=None, index=None, view=(25.0, -60.0), ax=None):
    """Shaded 3D picture of a snapshot: rho = 1/2 (cell), Phi = 1/2 (particles, substrate);
    returns the figure."""
    from phagompi.analysis import render3d

    t, fields, dx = load_snapshot(directory, time, index)
    fig, ax = new_axes(ax, projection="3d", size=(6.0, 5.5))
    cropped, origin, spacing, stride = render3d.prepare(fields, dx)
    cropped.pop("pabs", None)
    render3d.draw(ax, render3d.surfaces(cropped, origin, spacing), view)
    every = round(spacing[0] / load_scene(directory)["grid"]["dx"])
    note = f" (grid points strided by {every})" if every > 1 else ""
    ax.set_title(f"t = {t:g} s{note}")
    return fig


def _cell_centre(rho, dx):
    from phagompi.analysis.render3d import centre_shift

    shift = centre_shift(rho > 0.5)
    rolled = numpy.roll(rho > 0.5, shift, axis=(0, 1, 2))
    if not rolled.any():
        raise InputError("snapshot: rho is nowhere above 1/2 (no cell to cut through)")
    idx = numpy.argwhere(rolled).mean(axis=0)
    return (idx - shift) * numpy.asarray(dx)


def section_plane(directory, fields, dx, plane="auto"):
    """(point, h, v, h_name, mid): the plane through the first particle's centre (else the
    cell's) spanned by the unit vectors h and v (z, or y for ``xy``), and the point midway
    between the cell's and the particle's centres (minimum image) to centre the picture on.
    ``auto``: h along the horizontal part of cell centre -> particle centre (x, or y, when that
    is within dx/2 of it); or ``xz``, ``yz``, ``xy``."""
    cell = _cell_centre(fields["rho"], dx)
    parts = load_scene(directory).get("particles", [])
    point = numpy.asarray(parts[0]["center"], float) if parts else cell
    lengths = numpy.array(fields["rho"].shape) * numpy.asarray(dx)
    d = (point - cell + lengths / 2) % lengths - lengths / 2        # minimum image
    mid = point - d / 2
    z = numpy.array([0, 0, 1.0])
    axes = {"xz": ([1.0, 0, 0], z, "x"), "yz": ([0, 1.0, 0], z, "y"), "xy": ([1.0, 0, 0], [0, 1.0, 0], "x")}
    if plane in axes:
        h, v, name = axes[plane]
        return point, numpy.array(h), numpy.array(v), name, mid
    if plane != "auto":
        raise InputError(f"--plane {plane!r}: choose auto, xz, yz or xy")
    hor = numpy.array([d[0], d[1], 0.0])
    if abs(d[1]) < 0.5 * dx[1]:                  # snap to the grid's planes within dx/2
        return point, numpy.array([1.0, 0, 0]), z, "x", mid
    if abs(d[0]) < 0.5 * dx[0]:
        return point, numpy.array([0, 1.0, 0]), z, "y", mid
    h = hor / numpy.linalg.norm(hor)
    return point, h, z, f"s along ({h[0]:.2f}, {h[1]:.2f}, 0)", mid


def sample_section(fields, dx, point, h, v, mid=None):
    """(s, w, {name: 2D array [w, s]}): the fields on the plane point + s h + w v (periodic),
    s and w at spacing dx over one box length each, centred on the projection of ``mid``
    (default ``point``)."""
    from phagompi.analysis.render3d import trilinear

    dx = numpy.asarray(dx, float)
    n = numpy.array(fields["rho"].shape)
    lh, lv = float(numpy.abs(h) @ (n * dx)), float(numpy.abs(v) @ (n * dx))
    off = numpy.zeros(3) if mid is None else numpy.asarray(mid, float) - point
    d = float(dx[0])
    s = off @ h + numpy.arange(-lh / 2, lh / 2, d)
    w = off @ v + numpy.arange(-lv / 2, lv / 2, d)
    S, W = numpy.meshgrid(s, w)
    pts = (point + S[..., None] * h + W[..., None] * v) / dx
    return s, w, {k: trilinear(f, pts) for k, f in fields.items()}


def plot_section(directory, time=None, index=None, plane="auto", fig=None):
    """Cross-section through the particle axis: rho and |p| in colour, the cell (rho = 1/2)
    and particle (Phi = 1/2) outlines; returns the figure."""
    t, fields, dx = load_snapshot(directory, time, index)
    point, h, v, hname, mid = section_plane(directory, fields, dx, plane)
    s, w, cut = sample_section(fields, dx, point, h, v, mid)
    hc = s + float(point @ h)
    vc = w + float(point @ v)
    if fig is None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(10.0, 4.4), layout="constrained")
    panels = [("rho", r"$\rho$", "viridis")] + ([("pabs", "|p|", "cividis")] if "pabs" in cut else [])
    vname = "z" if v[2] == 1 else "y"
    for n, (key, title, cmap) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), n + 1)
        im = ax.pcolormesh(hc, vc, cut[key], cmap=cmap, shading="auto",
                           vmin=0.0 if key == "pabs" else None)
        fig.colorbar(im, ax=ax, label=title, shrink=0.9)
        cs = ax.contour(hc, vc, cut["rho"], levels=[0.5], colors="white", linewidths=1.2)
        cs.set_gid("cell")
        for k, f in cut.items():
            if k.startswith("Phi_") and numpy.nanmax(f) > 0.5 > numpy.nanmin(f):
                sub = k == "Phi_substrate"
                cp = ax.contour(hc, vc, f, levels=[0.5], colors="gold" if sub else "orange",
                                linewidths=1.2, linestyles="-." if sub else "--")
                cp.set_gid(k[4:])
        ax.set_aspect("equal")
        ax.set_xlabel(f"{hname} (µm)")
        ax.set_ylabel(f"{vname} (µm)")
        ax.set_title(f"{title}, t = {t:g} s", fontsize=10)
    return fig
