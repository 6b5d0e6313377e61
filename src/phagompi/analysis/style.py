"""What every figure of :mod:`phagompi.analysis` shares: a new axes without pyplot, the names
of scene keys in labels, the formatting of values, the status words counted as success."""

from __future__ import annotations

SUCCESS = ("ok", "done")
NICE = {"model.alpha": r"$\alpha$", "model.beta": r"$\beta$", "model.kappa": r"$\kappa$",
        "cell.radius": r"$r_c$", "model.tau": r"$\tau$"}


def fmt_value(v):
    return f"{v:g}" if isinstance(v, float) else str(v)


def key_name(key, n_particles):
    if key in NICE:
        return NICE[key]
    parts = key.split(".")
    if parts[0] == "particles" and parts[2] == "radius":
        return r"$r_p$" if n_particles <= 1 else rf"$r_{{p,{int(parts[1]) + 1}}}$"
    return key


def new_axes(ax, projection=None, size=(6.0, 4.2)):
    if ax is not None:
        return ax.figure, ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    return fig, fig.add_subplot(projection=projection)
