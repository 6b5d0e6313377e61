"""The uptake diagram of a sweep (Fig. 2C): its table from summary.csv and its heatmap."""

from __future__ import annotations

import math

import numpy

from phagompi.core.errors import InputError
from phagompi.analysis.style import SUCCESS, fmt_value, key_name, new_axes
from phagompi.io.sweepdir import SweepDirectory


def _number(text):
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def uptake_table(summary, levels=None):
    """From a sweep's summary.csv, its directory or a committed table of finished cases:
    (xkey, xs, ykey, ys, value, flag, status), ``value[j, i]`` at ``ys[j], xs[i]``: A_inf, else
    A_final; ``flag``/``status`` as strings.  The swept key ending in ``alpha`` goes on x;
    levels sort as numbers (or as text).  ``levels`` ({key: values}, e.g. the sweep's ``vary``)
    adds the levels no row has, so a partly filled table shows its missing cells."""
    rows, keys = SweepDirectory.read_summary(summary)
    if len(keys) not in (1, 2):
        raise InputError(f"{summary}: uptake needs a sweep over one or two keys, it varies {len(keys)} "
                         f"({', '.join(keys)})")
    if len(keys) == 1:
        xkey, ykey = keys[0], None
    else:
        xkey, ykey = (keys[1], keys[0]) if keys[1].endswith("alpha") else (keys[0], keys[1])
    def level(key, r):
        return r[key] if key in text_keys else _number(r[key])

    text_keys = {k for k in keys if any(math.isnan(_number(r[k])) for r in rows)}
    levels = levels or {}
    missing = sorted(set(levels) - set(keys))
    if missing:
        raise InputError(f"{summary}: the sweep varies {missing[0]}, which the table does not")
    def extra(key):
        return [v if key in text_keys else float(v) for v in levels.get(key, ())]

    xs = sorted({level(xkey, r) for r in rows} | set(extra(xkey)))
    ys = sorted({level(ykey, r) for r in rows} | set(extra(ykey))) if ykey else [""]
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


def plot_uptake(summary, ax=None, levels=None):
    """Heatmap of the final engulfment A_inf over two swept keys (Fig. 2C); cells whose A_inf
    flag is not ``ok`` hatched, failed or missing cases grey with their status; ``levels``: see
    :func:`uptake_table`; returns the figure."""
    xkey, xs, ykey, ys, value, flag, status = uptake_table(summary, levels)
    fig, ax = new_axes(ax, size=(6.0, 4.6))
    ok = numpy.isin(status.astype(str), SUCCESS) & numpy.isfinite(value)
    shown = numpy.ma.masked_where(~ok, value)
    ax.set_facecolor("0.75")
    mesh = ax.pcolormesh(numpy.arange(len(xs) + 1) - 0.5, numpy.arange(len(ys) + 1) - 0.5, shown,
                         cmap="viridis", vmin=0.0, vmax=max(1.0, float(numpy.nanmax(value, initial=0))))
    mesh.set_gid("uptake")
    for j in range(len(ys)):
        for i in range(len(xs)):
            if not ok[j, i]:
                if status[j, i] != "missing":          # a missing cell stays grey and empty
                    ax.text(i, j, str(status[j, i]), ha="center", va="center", fontsize=6,
                            color="0.2")
                continue
            if flag[j, i] not in ("ok", ""):
                ax.add_patch(_hatch(i, j))
            ax.text(i, j, f"{value[j, i]:.2f}", ha="center", va="center", fontsize=7,
                    bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.7})
    ax.set_xticks(range(len(xs)), [fmt_value(x) for x in xs])
    ax.set_yticks(range(len(ys)), [fmt_value(y) for y in ys])
    ax.set_xlabel(_axis_name(xkey))
    if ykey:
        ax.set_ylabel(_axis_name(ykey))
    fig.colorbar(mesh, ax=ax, label=r"$A(t\to\infty)$")
    if (flag[ok] != "ok").any() or not ok.all():
        done = int(ok.sum())
        ax.set_title(f"{done} of {ok.size} cells; hatched: A_inf flag not ok (A_final where no "
                     f"A_inf); grey: no row yet, or its status", fontsize=8)
    return fig


def _hatch(i, j):
    from matplotlib.patches import Rectangle

    return Rectangle((i - 0.5, j - 0.5), 1, 1, fill=False, hatch="///", edgecolor="0.9", lw=0)


def _axis_name(key):
    unit = " (µm/s)" if key.endswith("alpha") else (" (µm)" if key.endswith("radius") else "")
    return f"{key_name(key, 1)}{unit}  [{key}]"
