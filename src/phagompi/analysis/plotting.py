"""Figures of run directories (A(t), P(t), Delta A(t), uptake map, 3D picture, cross-section);
the ``phagompi plot`` command is :mod:`phagompi.commands.plot`.

Every ``plot_*`` function can be called from Python: it draws into ``ax`` (or a new
:class:`matplotlib.figure.Figure`, no pyplot, so no display is needed) and returns the figure.
Only numpy, matplotlib and (for snapshots) h5py are imported; MPI is touched only by the
command, which plots on rank 0.
"""

from __future__ import annotations

import csv
import math
import tomllib
from pathlib import Path

import numpy

from phagompi.io.rundir import observables_arrays
from phagompi.core.errors import InputError

KINDS = ("A", "P", "deltaA", "uptake", "snapshot", "section")
SUCCESS = ("ok", "done")
NICE = {"model.alpha": r"$\alpha$", "model.beta": r"$\beta$", "model.kappa": r"$\kappa$",
        "cell.radius": r"$r_c$", "model.tau": r"$\tau$"}


# ---------------------------------------------------------------- reading run directories

def load_observables(directory):
    """observables.csv of a run as {column: array}; ValueError when it is missing or empty."""
    columns = observables_arrays(directory)
    if not len(next(iter(columns.values()))):
        raise InputError(f"{Path(directory) / 'observables.csv'}: has no data rows")
    return columns


def load_scene(directory):
    """The run's resolved scene.toml as a dict ({} when absent)."""
    path = Path(directory) / "scene.toml"
    return tomllib.loads(path.read_text()) if path.is_file() else {}


def _flat(scene):
    out = {}
    for section, value in scene.items():
        if section == "particles":
            for i, p in enumerate(value):
                out.update({f"particles.{i}.{k}": v for k, v in p.items()})
        elif isinstance(value, dict):
            out.update({f"{section}.{k}": v for k, v in value.items()})
    return out


def _derived(flat, key):
    """True for keys that the scene resolver fills from others (beta = 3 alpha, placements...)."""
    parts = key.split(".")
    if key == "model.beta":
        return flat.get(key) == 3 * flat.get("model.alpha", math.nan)
    if key == "substrate.lambda":
        return flat.get(key) == flat.get("model.lambda")
    if parts[0] == "particles":
        if parts[2] in ("kappa", "beta"):
            return flat.get(key) == flat.get(f"model.{parts[2]}")
        return parts[2] in ("center", "axis", "semi_axes")
    return False


IGNORED = ("output.", "time.progress_every", "numerics.backend", "numerics.decomposition")


def differing_keys(scenes):
    """Dotted scene keys whose values differ between the scenes, derived ones only when nothing
    else differs."""
    flats = [_flat(s) for s in scenes]
    keys = sorted(set().union(*flats)) if flats else []
    diff = [k for k in keys if not k.startswith(IGNORED)
            and len({repr(f.get(k)) for f in flats}) > 1]
    primary = [k for k in diff if not all(_derived(f, k) for f in flats)]
    return primary or diff


def _fmt(v):
    return f"{v:g}" if isinstance(v, float) else str(v)


def _key_name(key, n_particles):
    if key in NICE:
        return NICE[key]
    parts = key.split(".")
    if parts[0] == "particles" and parts[2] == "radius":
        return r"$r_p$" if n_particles <= 1 else rf"$r_{{p,{int(parts[1]) + 1}}}$"
    return key


def run_labels(dirs, key=None):
    """Legend labels: ``key = value`` for the given key (dotted, or its last part), else the
    keys that differ between the runs' scenes (at most two), else scene names, else dir names."""
    scenes = [load_scene(d) for d in dirs]
    flats = [_flat(s) for s in scenes]
    npart = max((len(s.get("particles", [])) for s in scenes), default=0)
    if key is not None:
        full = key if any(key in f for f in flats) else next(
            (k for f in flats for k in f if k.split(".")[-1] == key), None)
        if full is None:
            raise InputError(f"--label {key}: no such key in the runs' scene.toml")
        keys = [full]
    else:
        keys = differing_keys(scenes) if all(scenes) and len(dirs) > 1 else []
    if keys and len(keys) <= 2:
        return [", ".join(f"{_key_name(k, npart)} = {_fmt(f.get(k))}" for k in keys) for f in flats]
    names = [s.get("name", "") for s in scenes]
    if all(names) and len(set(names)) == len(names):
        return names
    return [Path(d).resolve().name for d in dirs]


def _axes(ax, projection=None, size=(6.0, 4.2)):
    if ax is not None:
        return ax.figure, ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    return fig, fig.add_subplot(projection=projection)


# ---------------------------------------------------------------- time series

def plot_A(dirs, ax=None, loglog=False, label=None, guide=True):
    """A(t) of each run (Fig. 2A), with a t^2 guide line; returns the figure."""
    fig, ax = _axes(ax)
    data = [load_observables(d) for d in dirs]
    for obs, lab in zip(data, run_labels(dirs, label)):
        t, a = obs["t"], obs["A"]
        keep = t > 0 if loglog else slice(None)
        ax.plot(t[keep], a[keep], label=lab)
    if guide:
        _t2_guide(ax, data, loglog)
    if loglog:
        ax.set_xscale("log")
        ax.set_yscale("log")
    else:
        ax.set_ylim(0, max(1.02, max(numpy.nanmax(o["A"]) for o in data) * 1.03))
        ax.set_xlim(left=0)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("A (relative contact area)")
    ax.legend(frameon=False)
    return fig


def _t2_guide(ax, data, loglog):
    """A dashed c t^2 through the fastest run's A at its half rise."""
    best = max(data, key=lambda o: numpy.nan_to_num(o["A"][-1], nan=-1.0))
    t, a = best["t"], best["A"]
    ok = numpy.isfinite(a) & (t > 0)
    if ok.sum() < 2:
        return
    t, a = t[ok], a[ok]
    half = a[0] + 0.5 * (a.max() - a[0])
    i = int(numpy.argmax(a >= half))
    ts = numpy.linspace(t[0], t[-1], 200) if not loglog else numpy.geomspace(t[0], t[-1], 200)
    g = a[i] * (ts / t[i]) ** 2
    keep = (g <= 1.05 * a.max()) & ((g >= 0.5 * a.min()) if loglog else True)
    ax.plot(ts[keep], g[keep], "k--", lw=1, label=r"$\propto t^2$")


def plot_P(dirs, ax=None, label=None):
    """P(t) of each run (Fig. 2B), its maximum marked; returns the figure."""
    fig, ax = _axes(ax)
    for d, lab in zip(dirs, run_labels(dirs, label)):
        obs = load_observables(d)
        t, p = obs["t"], obs["P"]
        (line,) = ax.plot(t, p, label=lab)
        if numpy.isfinite(p).any():
            i = int(numpy.nanargmax(p))
            ax.plot(t[i], p[i], "o", color=line.get_color(), ms=5)
            right = t[i] > 0.6 * t[-1]
            ax.annotate(f"max {p[i]:.3g} at {t[i]:g} s", (t[i], p[i]), textcoords="offset points",
                        xytext=(-4 if right else 4, 4), ha="right" if right else "left",
                        fontsize=8, color=line.get_color())
    ax.set_xlabel("t (s)")
    ax.set_ylabel("P (actin per cell volume)")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.legend(frameon=False)
    return fig


def delta_a(directory, reference):
    """{label suffix: (t, A_run - A_ref)}: A, and each A_i of a multi-particle run, minus the
    reference's A interpolated onto the run's times (within the reference's time range)."""
    run, ref = load_observables(directory), load_observables(reference)
    t = run["t"]
    keep = (t >= ref["t"][0]) & (t <= ref["t"][-1])
    base = numpy.interp(t[keep], ref["t"], ref["A"])
    cols = sorted((k for k in run if k.startswith("A_") and k[2:].isdigit()), key=lambda k: int(k[2:]))
    out = {"": (t[keep], run["A"][keep] - base)} if not cols else {}
    for k in cols:
        out[f", particle {k[2:]}"] = (t[keep], run[k][keep] - base)
    return out


def plot_deltaA(dirs, reference, ax=None, label=None):
    """Delta A(t) = A(t) - A_ref(t) of each run (Figs. 3B/C, 4A; per particle for several
    particles); returns the figure."""
    if reference is None:
        raise InputError("deltaA: needs --reference DIR (the run to subtract)")
    fig, ax = _axes(ax)
    ref_name = run_labels([reference])[0]
    for n, (d, lab) in enumerate(zip(dirs, run_labels(dirs, label))):
        for m, (suffix, (t, da)) in enumerate(delta_a(d, reference).items()):
            ax.plot(t, da, label=lab + suffix, color=f"C{n % 10}", ls=("-", "--", ":", "-.")[m % 4])
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(r"$\Delta A = A - A_\mathrm{ref}$")
    ax.set_title(f"reference: {ref_name}", fontsize=9)
    ax.legend(frameon=False)
    return fig


# ---------------------------------------------------------------- sweep summary

def _number(text):
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def uptake_table(summary):
    """From a sweep's summary.csv (or its directory): (xkey, xs, ykey, ys, value, flag, status),
    ``value[j, i]`` at ``ys[j], xs[i]``: A_inf, else A_final; ``flag``/``status`` as strings.
    The swept key ending in ``alpha`` goes on x; levels sort as numbers (or as text)."""
    path = Path(summary)
    path = path / "summary.csv" if path.is_dir() else path
    if not path.is_file():
        raise InputError(f"{summary}: no summary.csv (not a sweep directory)")
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        rows, cols = list(reader), reader.fieldnames or []
    if "case" not in cols or "status" not in cols:
        raise InputError(f"{path}: needs the columns case ... status")
    keys = cols[cols.index("case") + 1:cols.index("status")]
    if len(keys) not in (1, 2):
        raise InputError(f"{path}: uptake needs a sweep over one or two keys, it varies {len(keys)} "
                         f"({', '.join(keys)})")
    if len(keys) == 1:
        xkey, ykey = keys[0], None
    else:
        xkey, ykey = (keys[1], keys[0]) if keys[1].endswith("alpha") else (keys[0], keys[1])
    def level(key, r):
        return r[key] if key in text_keys else _number(r[key])

    text_keys = {k for k in keys if any(math.isnan(_number(r[k])) for r in rows)}
    xs = sorted({level(xkey, r) for r in rows})
    ys = sorted({level(ykey, r) for r in rows}) if ykey else [""]
    value = numpy.full((len(ys), len(xs)), math.nan)
    flag = numpy.full(value.shape, "", dtype=object)
    status = numpy.full(value.shape, "missing", dtype=object)
    for r in rows:
        i = xs.index(level(xkey, r))
        j = ys.index(level(ykey, r)) if ykey else 0
        v = _number(r.get("A_inf"))
        value[j, i] = v if math.isfinite(v) else _number(r.get("A_final"))
        flag[j, i], status[j, i] = r.get("A_inf_flag", ""), r["status"]
    return xkey, xs, ykey, ys, value, flag, status


def plot_uptake(summary, ax=None):
    """Heatmap of the final engulfment A_inf over two swept keys (Fig. 2C); cells whose A_inf
    flag is not ``ok`` hatched, failed cases grey; returns the figure."""
    xkey, xs, ykey, ys, value, flag, status = uptake_table(summary)
    fig, ax = _axes(ax, size=(6.0, 4.6))
    ok = numpy.isin(status.astype(str), SUCCESS) & numpy.isfinite(value)
    shown = numpy.ma.masked_where(~ok, value)
    ax.set_facecolor("0.75")
    mesh = ax.pcolormesh(numpy.arange(len(xs) + 1) - 0.5, numpy.arange(len(ys) + 1) - 0.5, shown,
                         cmap="viridis", vmin=0.0, vmax=max(1.0, float(numpy.nanmax(value, initial=0))))
    mesh.set_gid("uptake")
    for j in range(len(ys)):
        for i in range(len(xs)):
            if not ok[j, i]:
                ax.text(i, j, str(status[j, i]), ha="center", va="center", fontsize=7, color="0.2")
                continue
            if flag[j, i] not in ("ok", ""):
                ax.add_patch(_hatch(i, j))
            ax.text(i, j, f"{value[j, i]:.2f}", ha="center", va="center", fontsize=7,
                    bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.7})
    ax.set_xticks(range(len(xs)), [_fmt(x) for x in xs])
    ax.set_yticks(range(len(ys)), [_fmt(y) for y in ys])
    ax.set_xlabel(_axis_name(xkey))
    if ykey:
        ax.set_ylabel(_axis_name(ykey))
    fig.colorbar(mesh, ax=ax, label=r"$A(t\to\infty)$")
    if (flag[ok] != "ok").any() or not ok.all():
        ax.set_title("hatched: A_inf flag not ok (A_final where no A_inf); grey: failed",
                     fontsize=8)
    return fig


def _hatch(i, j):
    from matplotlib.patches import Rectangle

    return Rectangle((i - 0.5, j - 0.5), 1, 1, fill=False, hatch="///", edgecolor="0.9", lw=0)


def _axis_name(key):
    unit = " (µm/s)" if key.endswith("alpha") else (" (µm)" if key.endswith("radius") else "")
    return f"{_key_name(key, 1)}{unit}  [{key}]"


# ---------------------------------------------------------------- snapshots

def list_snapshots(directory):
    """[(k, t, path)] of the run's snapshots/snap_<k>.h5, in order."""
    import h5py

    out = []
    for path in sorted((Path(directory) / "snapshots").glob("snap_*.h5")):
        with h5py.File(path, "r") as f:
            out.append((int(path.stem[5:]), float(f.attrs["t"]), path))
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
        raise InputError(f"{directory}: no scene.toml (needed for the grid spacing)")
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
    fig, ax = _axes(ax, projection="3d", size=(6.0, 5.5))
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


# ---------------------------------------------------------------- the command

def _kinds_for(dirs, kind, reference):
    if kind != "all":
        return [kind]
    kinds = []
    runs = [d for d in dirs if (Path(d) / "observables.csv").is_file()]
    if runs:
        kinds += ["A", "P"] + (["deltaA"] if reference else [])
    if any((Path(d) / "summary.csv").is_file() for d in dirs):
        kinds.append("uptake")
    if any((Path(d) / "snapshots").is_dir() and any((Path(d) / "snapshots").glob("snap_*.h5"))
           for d in dirs):
        kinds += ["snapshot", "section"]
    if not kinds:
        raise InputError(f"{', '.join(map(str, dirs))}: nothing to plot (no observables.csv, "
                         "summary.csv or snapshots)")
    return kinds


def make_plots(dirs, kind="all", out=None, formats=("png",), label=None, reference=None,
               loglog=False, time=None, index=None, view=(25.0, -60.0), plane="auto", dpi=170):
    """Write the figures of ``kind`` for the run directories ``dirs``; returns the paths."""
    if kind not in KINDS + ("all",):
        raise InputError(f"--kind {kind!r}: unknown; choose one of {', '.join(KINDS + ('all',))}")
    bad = [f for f in formats if f not in ("png", "pdf", "svg")]
    if bad:
        raise InputError(f"--format {bad[0]!r}: choose png, pdf or svg")
    dirs = [Path(d) for d in dirs]
    missing = [d for d in dirs if not d.is_dir()]
    if missing:
        raise InputError(f"{missing[0]}: no such directory")
    out = Path(out) if out else (dirs[0] / "plots" if len(dirs) == 1 else Path("plots"))
    kinds = _kinds_for(dirs, kind, reference)
    figures = []
    all_mode = kind == "all"
    for k in kinds:
        if k in ("A", "P", "deltaA"):
            runs = [d for d in dirs if (d / "observables.csv").is_file()] if all_mode else dirs
            if k == "A":
                figures.append(("A-loglog" if loglog else "A", plot_A(runs, loglog=loglog, label=label)))
            elif k == "P":
                figures.append(("P", plot_P(runs, label=label)))
            else:
                figures.append(("deltaA", plot_deltaA(runs, reference, label=label)))
        elif k == "uptake":
            sweeps = [d for d in dirs if (d / "summary.csv").is_file()] if all_mode else dirs
            for d in sweeps:
                figures.append((_prefixed(d, "uptake", len(sweeps)), plot_uptake(d)))
        else:
            snapdirs = [d for d in dirs if any((d / "snapshots").glob("snap_*.h5"))] if all_mode else dirs
            for d in snapdirs:
                _, t, _ = pick_snapshot(d, time, index)
                name = _prefixed(d, f"{k}-t{t:06.1f}", len(snapdirs))
                fig = (plot_snapshot(d, time, index, view) if k == "snapshot"
                       else plot_section(d, time, index, plane))
                figures.append((name, fig))
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, fig in figures:
        for fmt in formats:
            path = out / f"{name}.{fmt}"
            fig.savefig(path, dpi=dpi)
            paths.append(path)
    return paths


def _prefixed(directory, name, count):
    return f"{Path(directory).resolve().name}-{name}" if count > 1 else name
