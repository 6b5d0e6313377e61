"""The ``phagompi`` command line.  Same command on one core and under ``mpirun -n N``."""

from __future__ import annotations

import argparse
import sys
import time

from mpi4py import MPI


def _print0(*args, **kw):
    if MPI.COMM_WORLD.Get_rank() == 0:
        print(*args, **kw, flush=True)


def cmd_info(args):
    import h5py
    import mpi4py
    import numpy

    from phagompi import __version__
    from phagompi.core.grid import Grid

    comm = MPI.COMM_WORLD
    g = Grid(args.n, args.dx)
    _print0(f"phagompi {__version__}")
    _print0(f"python {sys.version.split()[0]}, numpy {numpy.__version__}, mpi4py {mpi4py.__version__}, "
            f"h5py {h5py.__version__} (parallel HDF5: {h5py.get_config().mpi})")
    _print0(f"MPI: {MPI.Get_library_version().splitlines()[0].strip()}, {comm.Get_size()} rank(s)")
    _print0(g.describe())
    blocks = comm.gather((g.real.offset, g.real.shape, g.spectral_slices), root=0)
    if comm.Get_rank() == 0:
        for r, (off, shape, spec) in enumerate(blocks):
            print(f"  rank {r}: real block {shape} at {off}, spectral "
                  f"{tuple((s.start, s.stop) for s in spec)}")
    return 0


def cmd_bench_fft(args):
    from phagompi.commands.bench import time_transforms

    rows = time_transforms(args.n, repeat=args.repeat, dtypes=args.dtype,
                           decompositions=args.decomposition)
    _print0(f"forward+backward real-to-complex transform, {MPI.COMM_WORLD.Get_size()} rank(s), "
            f"median of {args.repeat}")
    _print0(f"{'n':>6} {'dtype':>8} {'decomp':>7} {'ms (median)':>12} {'ms (min)':>9}")
    for r in rows:
        _print0(f"{r['n']:>6} {r['dtype']:>8} {r['decomposition']:>7} {r['median_ms']:12.1f} "
                f"{r['min_ms']:9.1f}")
    return 0


def cmd_bench_step(args):
    from phagompi.commands.bench import time_steps

    rows = time_steps(args.n, steps=args.steps, scheme=args.scheme, dtypes=args.dtype,
                      threads=args.threads, decomposition=args.decomposition)
    _print0(f"one {args.scheme} step of the sphere scene (box 102.4 um), median of {args.steps}; "
            "FFT floor = the step's own transforms run bare on the same grid; RSS = peak, max "
            "over ranks")
    _print0(f"{'n':>5} {'ranks':>5} {'layout':>12} {'threads':>7} {'dtype':>8} {'ms/step':>9} "
            f"{'FFT floor':>9} {'ratio':>6} {'peak RSS MB':>11} {'transforms':>10}")
    for r in rows:
        _print0(f"{r['n']:>5} {r['ranks']:>5} {r['layout']:>12} {r['threads']:>7} {r['dtype']:>8} "
                f"{r['step_ms']:9.1f} {r['floor_ms']:9.1f} {r['ratio']:6.2f} {r['rss_mb']:11.0f} "
                f"{r['backward']:>4}b+{r['forward']}f")
    if args.csv and MPI.COMM_WORLD.Get_rank() == 0:
        import csv
        import os

        new = not os.path.exists(args.csv)
        with open(args.csv, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            if new:
                w.writeheader()
            w.writerows(rows)
    return 0


def cmd_bench_checkpoint(args):
    import tempfile

    from phagompi.commands.bench import time_checkpoint

    comm = MPI.COMM_WORLD
    d = comm.bcast(tempfile.mkdtemp(prefix="phagompi-bench-", dir=args.dir) if comm.Get_rank() == 0
                   else None, root=0)
    r = time_checkpoint(args.n, d, repeat=args.repeat)
    _print0(f"checkpoint of the sphere scene at {r['n']}^3 on {r['ranks']} rank(s): write "
            f"{r['write_s']:.2f} s, read+verify {r['read_s']:.2f} s, {r['size_mb']:.0f} MB (median of "
            f"{args.repeat}, in {d})")
    if comm.Get_rank() == 0:
        import shutil
        shutil.rmtree(d, ignore_errors=True)
    return 0


def cmd_bench_wp(args):
    from phagompi.commands import workprecision as wp

    res = wp.study(quick=args.quick, log=_print0)
    _print0(wp.table(res))
    if MPI.COMM_WORLD.Get_rank() == 0:
        if args.json:
            wp.write_json(res, args.json)
            print(f"wrote {args.json}")
        if args.plot:
            wp.plot(res, args.plot)
            print(f"wrote {args.plot}")
    return 0


def cmd_check_core(args):
    """Until the model lands: an honest check of the distributed core (diffusion of a mode)."""
    import numpy as np

    from phagompi.core.grid import Grid
    from phagompi.core.operators import Operators

    g = Grid(args.n, 0.8)
    ops = Operators(g)
    x, y, z = g.coordinates()
    L = g.lengths
    u = 1.0 + np.cos(2 * np.pi * x / L[0]) * np.cos(2 * np.pi * 2 * y / L[1]) + 0 * z
    k2 = (2 * np.pi / L[0]) ** 2 + (2 * np.pi * 2 / L[1]) ** 2
    D, dt, steps = 0.5, 0.05, 40
    prop = ops.diffusion_propagator(D, dt)
    u_hat = g.forward(u)
    t0 = time.perf_counter()
    for _ in range(steps):
        u_hat *= prop
    t = dt * steps
    got = g.backward(u_hat)
    exact = 1.0 + np.exp(-D * k2 * t) * (u - 1.0)
    _print0(g.describe())
    _print0(f"diffusion D={D} of a cos mode to t={t}: max error {g.norm_inf(got - exact):.2e}, "
            f"Int u = {g.integral(got):.6f} (box volume {g.volume:.6f}), "
            f"{(time.perf_counter() - t0) * 1e3:.1f} ms")
    return 0


def cmd_scenes(args):
    import tomllib

    from phagompi.setup.scene import builtin_names, builtin_text

    for name in builtin_names():
        desc = tomllib.loads(builtin_text(name)).get("description", "")
        _print0(f"{name:16s} {desc}")
    return 0


def cmd_run(args):
    from phagompi.commands.run import run_scene

    return run_scene(args.scene, args.set, args.out, overwrite=args.overwrite)


def cmd_resume(args):
    from phagompi.commands.run import resume_run

    return resume_run(args.directory, args.set, checkpoint=args.checkpoint)


def cmd_inspect(args):
    from phagompi.io.inspect import describe_file

    _print0(describe_file(args.file))
    return 0


def build_parser():
    p = argparse.ArgumentParser(prog="phagompi", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("info", help="versions, MPI library and the decomposition of a grid")
    s.add_argument("--n", type=int, nargs="+", default=[32])
    s.add_argument("--dx", type=float, default=0.8)
    s.set_defaults(func=cmd_info)

    b = sub.add_parser("bench", help="benchmarks")
    bsub = b.add_subparsers(dest="bench", required=True)
    f = bsub.add_parser("fft", help="time a forward+backward transform")
    f.add_argument("--n", type=int, nargs="+", default=[128])
    f.add_argument("--repeat", type=int, default=5)
    f.add_argument("--dtype", nargs="+", default=["float64"], choices=["float64", "float32"])
    f.add_argument("--decomposition", nargs="+", default=["pencil"], choices=["pencil", "slab"])
    f.set_defaults(func=cmd_bench_fft)

    st = bsub.add_parser("step", help="time one model step against its FFT floor")
    st.add_argument("--n", type=int, nargs="+", default=[64])
    st.add_argument("--steps", type=int, default=10)
    st.add_argument("--scheme", default="paper", choices=["paper", "etdrk2"])
    st.add_argument("--dtype", nargs="+", default=["float64"], choices=["float64", "float32"])
    st.add_argument("--threads", type=int, default=1,
                    help="FFTW and numexpr threads per rank (default 1)")
    st.add_argument("--decomposition", default="pencil", choices=["pencil", "slab"])
    st.add_argument("--csv", default=None, help="append the rows to this CSV file")
    st.set_defaults(func=cmd_bench_step)

    ck = bsub.add_parser("checkpoint", help="time a checkpoint write and read")
    ck.add_argument("--n", type=int, default=128)
    ck.add_argument("--repeat", type=int, default=3)
    ck.add_argument("--dir", default=None, help="where to write (default: the system temp dir)")
    ck.set_defaults(func=cmd_bench_checkpoint)

    w = bsub.add_parser("wp", help="work-precision study of the time schemes")
    w.add_argument("--quick", action="store_true", help="a few cases on the coarse grid only")
    w.add_argument("--json", default=None)
    w.add_argument("--plot", default=None, help="PNG path")
    w.set_defaults(func=cmd_bench_wp)

    d = sub.add_parser("check-core", help="diffusion of a cosine mode against its exact solution")
    d.add_argument("--n", type=int, default=32)
    d.set_defaults(func=cmd_check_core)

    r = sub.add_parser("run", help="run a scene (a TOML file or a built-in name; default: demo)")
    r.add_argument("scene", nargs="?", default=None)
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key, e.g. --set grid.n=64 --set particles.0.radius=3")
    r.add_argument("--out", default=None, help="output directory (default: out/SCENE_NAME)")
    r.add_argument("--overwrite", action="store_true",
                   help="replace the outputs of an earlier run in --out")
    r.set_defaults(func=cmd_run)

    rs = sub.add_parser("resume", help="continue a run from its newest valid checkpoint")
    rs.add_argument("directory")
    rs.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="time.t_end, time.progress_every or output.* only")
    rs.add_argument("--checkpoint", default=None, help="a named checkpoint file instead")
    rs.set_defaults(func=cmd_resume)

    ins = sub.add_parser("inspect", help="what a checkpoint or snapshot file holds")
    ins.add_argument("file")
    ins.set_defaults(func=cmd_inspect)

    sc = sub.add_parser("scenes", help="list the built-in scenes")
    sc.set_defaults(func=cmd_scenes)
    from phagompi.analysis.plotting import add_parser as _add_plot; _add_plot(sub)
    from phagompi.reduced.run import add_parser as _add_reduced; _add_reduced(sub)
    from phagompi.reduced.compare3d import add_parser as _add_vs3d; _add_vs3d(sub)
    from phagompi.commands.sweep import add_parser as _add_sweep; _add_sweep(sub)
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    comm = MPI.COMM_WORLD
    try:
        status = args.func(args)
        if status == 4 and comm.Get_size() > 1:
            # stopped by a signal, checkpoint written and files closed.  MPICH's mpirun, having
            # forwarded the signal, reports 0 for a plain exit; MPI_Abort hands it the status.
            sys.stdout.flush()
            sys.stderr.flush()
            comm.Barrier()
            comm.Abort(status)
        return status
    except (ValueError, OSError) as exc:
        # bad input (raised alike on every rank): one line naming the field, exit status 2
        _print0(f"phagompi: error: {exc}", file=sys.stderr)
        return 2
    except BaseException:
        if comm.Get_size() > 1:
            # one rank alone must not leave the others waiting in a collective
            import traceback
            traceback.print_exc()
            sys.stderr.write(f"[rank {comm.Get_rank()}] aborting the MPI job\n")
            sys.stderr.flush()
            comm.Abort(1)
        raise


if __name__ == "__main__":
    sys.exit(main())
