"""Figures of run directories (A(t), P(t), Delta A(t), uptake map, 3D picture, cross-section);
the ``phagompi plot`` command is :mod:`phagompi.commands.plot`.

Every ``plot_*`` function can be called from Python: it draws into ``ax`` (or a new
:class:`matplotlib.figure.Figure`, no pyplot, so no display is needed) and returns the figure.
Only numpy, matplotlib and (for snapshots) h5py are imported; MPI is touched only by the
command, which plots on rank 0.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy

from phagompi.analysis.sections import (list_snapshots, load_scene, load_snapshot,  # noqa: F401
                                        pick_snapshot,
                                        plot_section, plot_snapshot, sample_section, section_plane)
from phagompi.analysis.style import fmt_value, key_name, new_axes
from phagompi.analysis.uptake import plot_uptake, uptake_table  # noqa: F401
from phagompi.core.errors import InputError
from phagompi.io.rundir import RunDirectory
from phagompi.io.sweepdir import SweepDirectory

KINDS = ("A", "P", "deltaA", "uptake", "snapshot", "section")


# ---------------------------------------------------------------- reading run directories

def load_observables(directory):
    """observables.csv of a run as {column: array}; ValueError when it is missing or empty."""
    rundir = RunDirectory(directory)
    columns = rundir.observables()
    if not len(next(iter(columns.values()))):
        raise InputError(f"{rundir.observables_path}: has no data rows")
    return columns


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
            raise InputError(f"--label {key}: no such key in the runs' {RunDirectory.SCENE}")
        keys = [full]
    else:
        keys = differing_keys(scenes) if all(scenes) and len(dirs) > 1 else []
    if keys and len(keys) <= 2:
        return [", ".join(f"{key_name(k, npart)} = {fmt_value(f.get(k))}" for k in keys) for f in flats]
    names = [s.get("name", "") for s in scenes]
    if all(names) and len(set(names)) == len(names):
        return names
    return [Path(d).resolve().name for d in dirs]


# ---------------------------------------------------------------- time series

def plot_A(dirs, ax=None, loglog=False, label=None, guide=True):
    """A(t) of each run (Fig. 2A), with a t^2 guide line; returns the figure."""
    fig, ax = new_axes(ax)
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
    fig, ax = new_axes(ax)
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
    fig, ax = new_axes(ax)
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

# ---------------------------------------------------------------- the command

def _kinds_for(dirs, kind, reference):
    if kind != "all":
        return [kind]
    kinds = []
    runs = [d for d in dirs if RunDirectory(d).is_run()]
    if runs:
        kinds += ["A", "P"] + (["deltaA"] if reference else [])
    if any(SweepDirectory.holds_summary(d) for d in dirs):
        kinds.append("uptake")
    if any(RunDirectory(d).has_snapshots() for d in dirs):
        kinds += ["snapshot", "section"]
    if not kinds:
        raise InputError(f"{', '.join(map(str, dirs))}: nothing to plot (no "
                         f"{RunDirectory.OBSERVABLES}, {SweepDirectory.SUMMARY} or snapshots)")
    return kinds


def make_plots(dirs, kind="all", out=None, formats=("png",), label=None, reference=None,
               loglog=False, time=None, index=None, view=(25.0, -60.0), plane="auto", dpi=170,
               levels=None):
    """Write the figures of ``kind`` for the run directories ``dirs`` (for ``uptake`` also a
    sweep table, a CSV file; ``levels``: the sweep's {key: values}, so cells without a row show
    as missing); returns the paths."""
    if kind not in KINDS + ("all",):
        raise InputError(f"--kind {kind!r}: unknown; choose one of {', '.join(KINDS + ('all',))}")
    bad = [f for f in formats if f not in ("png", "pdf", "svg")]
    if bad:
        raise InputError(f"--format {bad[0]!r}: choose png, pdf or svg")
    dirs = [Path(d) for d in dirs]
    tables = [d for d in dirs if d.is_file() and d.suffix == ".csv"]
    if tables and kind != "uptake":
        raise InputError(f"{tables[0]}: a table plots with --kind uptake only")
    missing = [d for d in dirs if not d.is_dir() and d not in tables]
    if missing:
        raise InputError(f"{missing[0]}: no such directory" if not missing[0].exists()
                         else f"{missing[0]}: neither a directory nor a sweep table (.csv)")
    if levels and kind != "uptake":
        raise InputError("--sweep: frames the uptake map only; give --kind uptake")
    default = dirs[0].parent / "plots" if dirs[0] in tables else dirs[0] / "plots"
    out = Path(out) if out else (default if len(dirs) == 1 else Path("plots"))
    kinds = _kinds_for(dirs, kind, reference)
    figures = []
    all_mode = kind == "all"
    for k in kinds:
        if k in ("A", "P", "deltaA"):
            runs = [d for d in dirs if RunDirectory(d).is_run()] if all_mode else dirs
            if k == "A":
                figures.append(("A-loglog" if loglog else "A", plot_A(runs, loglog=loglog, label=label)))
            elif k == "P":
                figures.append(("P", plot_P(runs, label=label)))
            else:
                figures.append(("deltaA", plot_deltaA(runs, reference, label=label)))
        elif k == "uptake":
            sweeps = [d for d in dirs if SweepDirectory.holds_summary(d)] if all_mode else dirs
            for d in sweeps:
                figures.append((_prefixed(d, "uptake", len(sweeps)), plot_uptake(d, levels=levels)))
        else:
            snapdirs = [d for d in dirs if RunDirectory(d).has_snapshots()] if all_mode else dirs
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
