"""``phagompi converge``: the command line of :mod:`phagompi.runs.converge`."""

from __future__ import annotations


def cmd_converge(args):
    from phagompi.runs.converge import run_study

    return run_study(args.scene, args.set, args.dx, args.out, args.tol, plot=not args.no_plot)


def add_parser(sub):
    """The ``converge`` subcommand."""
    c = sub.add_parser("converge", help="run a scene at several grid spacings: the space error "
                                        "of A and P, the observed order, Richardson estimates")
    c.add_argument("scene", help="built-in scene name or scene file")
    c.add_argument("--dx", type=float, nargs="+", default=[0.8, 0.571, 0.4], metavar="DX",
                   help="grid spacings in micron (default 0.8 0.571 0.4); each is rounded to "
                        "the nearest one that keeps the box")
    c.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="scene overrides for every spacing (grid.n and grid.dx give the box)")
    c.add_argument("--out", default=None, help="output directory (default out/converge/NAME)")
    c.add_argument("--tol", type=float, default=None,
                   help="also print the coarsest dx whose estimated error is within TOL")
    c.add_argument("--no-plot", action="store_true", help="do not draw the figure")
    c.set_defaults(func=cmd_converge)
    return c
