"""Pictures of a reduced-model run: the cell surface with the bead in 3D (as the paper's
Fig. 5B) and the cross-sections at the chosen stages (Fig. 5C).  Offscreen (Agg)."""

from __future__ import annotations

import numpy as np


def pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _profile(result, R, samples=721):
    th = np.linspace(0.0, np.pi, samples)
    return th, result.model.basis.evaluate(R, th)


def bead_circle(result):
    g = result.model.bead
    a = np.linspace(0.0, 2.0 * np.pi, 361)
    return g.r0 * np.sin(a), g.d + g.r0 * np.cos(a)


def cross_sections(result, stages, path):
    """Fig. 5C: the meridian section x-z of the cell at each stage with the bead (green)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.2, 5.2), constrained_layout=True)
    cmap = plt.get_cmap("viridis")
    for i, (label, t, R) in enumerate(stages):
        th, Rf = _profile(result, R)
        x, z = Rf * np.sin(th), Rf * np.cos(th)
        color = cmap(i / max(1, len(stages) - 1) * 0.85)
        ax.plot(np.concatenate([-x[::-1], x]), np.concatenate([z[::-1], z]), color=color,
                lw=1.8, label=f"{label}: t = {t:.3g}")
    bx, bz = bead_circle(result)
    ax.fill(bx, bz, color="tab:green", alpha=0.6, lw=0, label="bead")
    ax.set_aspect("equal")
    ax.set_xlabel("x (scaled length)")
    ax.set_ylabel("z (scaled length)")
    ax.set_title("reduced model: cross-sections (cf. Fig. 5C)")
    ax.legend(loc="lower left", fontsize=8)
    fig.savefig(path, dpi=160)
    plt.close(fig)
    return path


def surfaces(result, stages, path, view=(18.0, -60.0)):
    """Fig. 5B: the cell surface r = R(theta) revolved about z, gridded, with the bead."""
    plt = pyplot()
    fig = plt.figure(figsize=(3.2 * len(stages), 3.8))
    phi = np.linspace(0.0, 2.0 * np.pi, 49)
    g = result.model.bead
    u, v = np.meshgrid(np.linspace(0, np.pi, 25), phi)
    prof = [_profile(result, R, samples=181) for _, _, R in stages]
    half = max(float(np.max(Rf * np.sin(th))) for th, Rf in prof)
    z_lo = min(float(np.min(Rf * np.cos(th))) for th, Rf in prof)
    z_hi = max(max(float(np.max(Rf * np.cos(th))) for th, Rf in prof), g.d + g.r0)
    for i, (label, t, R) in enumerate(stages):
        ax = fig.add_subplot(1, len(stages), i + 1, projection="3d")
        th, Rf = _profile(result, R, samples=121)
        T, P = np.meshgrid(th, phi)
        RR = np.broadcast_to(Rf, T.shape)
        ax.plot_surface(RR * np.sin(T) * np.cos(P), RR * np.sin(T) * np.sin(P), RR * np.cos(T),
                        color="lightsteelblue", edgecolor="midnightblue", linewidth=0.2,
                        rstride=2, cstride=3, alpha=0.55, shade=True)
        ax.plot_surface(g.r0 * np.sin(u) * np.cos(v), g.r0 * np.sin(u) * np.sin(v),
                        g.d + g.r0 * np.cos(u), color="tab:green", linewidth=0, shade=True)
        ax.set_xlim(-half, half)
        ax.set_ylim(-half, half)
        ax.set_zlim(z_lo, z_hi)
        ax.set_box_aspect((2 * half, 2 * half, z_hi - z_lo), zoom=1.25)
        ax.view_init(*view)
        ax.set_title(f"{label}\nt = {t:.3g}", fontsize=10)
        ax.set_axis_off()
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.9, wspace=0)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
