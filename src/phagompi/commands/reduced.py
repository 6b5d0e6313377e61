"""``phagompi reduced`` and ``phagompi reduced-vs-3d``: the command lines of :mod:`phagompi.reduced`."""

from __future__ import annotations

from phagompi.commands.stateless import interruptible
from phagompi.core.comm import COMM_WORLD, print0
from phagompi.setup.scene import SceneError
from phagompi.simulation.signals import stop_if_signalled


def add_parser(sub):
    """Both subcommands."""
    add_reduced(sub)
    add_reduced_vs_3d(sub)


def add_reduced(sub):
    r = sub.add_parser("reduced", help="solve the reduced 1D model R(theta, t) (built-in: fig5)")
    r.add_argument("scene", nargs="?", default="fig5")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key, e.g. --set model.beta=20 --set numerics.n=256")
    r.add_argument("--out", default=None, help="output directory (default: out/reduced/SCENE)")
    r.add_argument("--overwrite", action="store_true")
    r.add_argument("--no-figures", action="store_true")
    r.set_defaults(func=cmd_reduced)


def cmd_reduced(args):
    from phagompi.reduced.run import run_reduced

    if COMM_WORLD.Get_size() > 1:
        raise SceneError("phagompi reduced runs on one core: start it without mpirun")
    result, _ = run_reduced(args.scene, args.set, args.out, args.overwrite,
                            figures=not args.no_figures)
    return 0 if result.ok or "range" in result.stop else 3


def add_reduced_vs_3d(sub):
    c = sub.add_parser("reduced-vs-3d", help="the reduced model against the 3D model with the "
                       "same epsilon-modified fields (runs under mpirun too)")
    c.add_argument("scene", nargs="?", default="fig5")
    c.add_argument("--epsilon", type=float, default=0.5, help="cell radius R0/eps in microns")
    c.add_argument("--dx", type=float, default=0.5, help="3D grid spacing, micron")
    c.add_argument("--dt", type=float, default=1e-5, help="3D time step, s (ETDRK2)")
    c.add_argument("--times", default="2e-5,5e-5,1e-4", help="scaled times t~ to compare")
    c.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    c.add_argument("--out", default=None, help="default: out/reduced-vs-3d/SCENE-epsEPS")
    c.add_argument("--p-from-zero", action="store_true",
                   help="start the 3D actin at p = 0 instead of its quasi-static profile")
    c.set_defaults(func=cmd_reduced_vs_3d)


@interruptible
def cmd_reduced_vs_3d(args, signals):
    from phagompi.reduced.compare3d import compare, write_outputs
    from phagompi.reduced.run import solve_scene
    from phagompi.reduced.scene import load_reduced_scene

    if not 0 < args.epsilon <= 1:
        raise SceneError(f"--epsilon {args.epsilon:g}: must be in (0, 1]")
    try:
        times = [float(x) for x in args.times.split(",")]
    except ValueError:
        raise SceneError(f"--times {args.times!r}: expected comma-separated numbers") from None
    if any(t < 0 for t in times):
        raise SceneError("--times: every time must be >= 0")
    scene = load_reduced_scene(args.scene, args.set)
    comm = COMM_WORLD
    log = print0
    result = solve_scene(scene)
    stop_if_signalled(signals, comm)
    log(f"reduced model: {result.stop} ({result.wall_s:.2f} s); 3D at eps = {args.epsilon:g}: "
        f"cell radius {scene['geometry']['R0'] / args.epsilon:g} um, dx {args.dx:g}, dt {args.dt:g}")
    rows, theta, shapes = compare(scene, args.epsilon, args.dx, args.dt, times, comm, log, result,
                                  quasi_static_p=not args.p_from_zero, signals=signals)
    if comm.Get_rank() == 0:
        out = args.out or f"out/reduced-vs-3d/{scene['name']}-eps{args.epsilon:g}"
        for p in write_outputs(out, rows, theta, shapes, result, args.epsilon):
            log(f"  wrote {p}")
    return 0
