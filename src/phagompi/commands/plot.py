"""``phagompi plot``: the command line of :mod:`phagompi.analysis.plotting` (rank 0 draws)."""

from __future__ import annotations

from phagompi.analysis.plotting import KINDS, make_plots
from phagompi.core.errors import InputError


def _view(text):
    try:
        elev, azim = (float(x) for x in text.split(","))
    except ValueError:
        raise InputError(f"--view {text!r}: expected ELEV,AZIM in degrees, e.g. 25,-60") from None
    return elev, azim


def cmd_plot(args):
    from mpi4py import MPI

    if MPI.COMM_WORLD.Get_rank() != 0:
        return 0                       # plotting is serial: rank 0 draws, the others wait out
    levels = None
    if args.sweep:
        from phagompi.setup.sweep import load_sweep

        levels = load_sweep(args.sweep).vary
    paths = make_plots(args.dirs, args.kind, args.out, tuple(args.format.split(",")), args.label,
                       args.reference, args.loglog, args.time, args.index, _view(args.view),
                       args.plane, args.dpi, levels)
    for p in paths:
        print(f"wrote {p}", flush=True)
    return 0


def add_parser(sub):
    """The ``plot`` subcommand of ``phagompi``."""
    p = sub.add_parser("plot", help="figures of run directories: A(t), P(t), Delta A(t), uptake "
                       "map, 3D picture, cross-section")
    p.add_argument("dirs", nargs="+", metavar="DIR",
                   help="run directories (or a sweep directory; for --kind uptake also a sweep "
                        "table, TABLE.csv)")
    p.add_argument("--kind", default="all", help=f"{', '.join(KINDS)} or all (default: all that apply)")
    p.add_argument("--out", default=None,
                   help="where to write (default: DIR/plots for one DIR, ./plots for several)")
    p.add_argument("--format", default="png", help="comma-separated: png, pdf, svg (default png)")
    p.add_argument("--dpi", type=int, default=170)
    p.add_argument("--label", default=None, metavar="KEY",
                   help="legend by this scene key (e.g. model.alpha) instead of the differing ones")
    p.add_argument("--reference", default=None, metavar="DIR", help="deltaA: the run to subtract")
    p.add_argument("--loglog", action="store_true", help="A: logarithmic axes")
    p.add_argument("--time", type=float, default=None, help="snapshot/section: nearest time, s")
    p.add_argument("--index", type=int, default=None,
                   help="snapshot/section: snapshot number k of snap_<k>.h5 (negative: from the end)")
    p.add_argument("--view", default="25,-60", metavar="ELEV,AZIM", help="snapshot: camera, degrees")
    p.add_argument("--sweep", default=None, metavar="SWEEP",
                   help="uptake: the sweep (built-in name or file) whose levels frame the map, so "
                        "cases with no row show as missing")
    p.add_argument("--plane", default="auto", help="section: auto (through the particle axis), xz, yz, xy")
    p.set_defaults(func=cmd_plot)
    return p
