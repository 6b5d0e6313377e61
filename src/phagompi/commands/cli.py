"""The ``phagompi`` command line.  Same command on one core and under ``mpirun -n N``."""

from __future__ import annotations

import argparse
import sys
import time

from mpi4py import MPI

from phagompi import config
from phagompi.commands import converge, plot, reduced, sweep
from phagompi.commands.stateless import interruptible
from phagompi.core.backend import DTYPES
from phagompi.core.basis import SYMMETRIES
from phagompi.core.comm import print0
from phagompi.core.fft import DECOMPOSITIONS
from phagompi.setup.scene import SECTIONS


def cmd_info(args):
    import h5py
    import mpi4py
    import numpy

    from phagompi import __version__
    from phagompi.core.grid import Grid

    comm = MPI.COMM_WORLD
    g = Grid(args.n, args.dx)
    print0(f"phagompi {__version__}")
    print0(f"python {sys.version.split()[0]}, numpy {numpy.__version__}, mpi4py {mpi4py.__version__}, "
            f"h5py {h5py.__version__} (parallel HDF5: {h5py.get_config().mpi})")
    print0(f"MPI: {MPI.Get_library_version().splitlines()[0].strip()}, {comm.Get_size()} rank(s)")
    print0(g.describe())
    blocks = comm.gather((g.real.offset, g.real.shape, g.spectral_slices), root=0)
    if comm.Get_rank() == 0:
        for r, (off, shape, spec) in enumerate(blocks):
            print(f"  rank {r}: real block {shape} at {off}, spectral "
                  f"{tuple((s.start, s.stop) for s in spec)}")
    return 0


@interruptible
def cmd_bench_fft(args, signals):
    from phagompi.runs.bench import time_transforms

    rows = time_transforms(args.n, repeat=args.repeat, dtypes=args.dtype,
                           decompositions=args.decomposition, signals=signals)
    print0(f"forward+backward real-to-complex transform, {MPI.COMM_WORLD.Get_size()} rank(s), "
            f"median of {args.repeat}")
    print0(f"{'n':>6} {'dtype':>8} {'decomp':>7} {'ms (median)':>12} {'ms (min)':>9}")
    for r in rows:
        print0(f"{r['n']:>6} {r['dtype']:>8} {r['decomposition']:>7} {r['median_ms']:12.1f} "
                f"{r['min_ms']:9.1f}")
    return 0


@interruptible
def cmd_bench_step(args, signals):
    from phagompi.runs.bench import time_steps

    rows = time_steps(args.n, steps=args.steps, scheme=args.scheme, dtypes=args.dtype,
                      threads=args.threads, decomposition=args.decomposition, signals=signals,
                      symmetry=args.symmetry)
    print0(f"one {args.scheme} step of the sphere scene (box 102.4 um, grid.symmetry "
           f"{args.symmetry}), median of {args.steps}; "
            "FFT floor = the step's own transforms run bare on the same grid; RSS = peak, max "
            "over ranks")
    print0(f"{'n':>5} {'ranks':>5} {'layout':>12} {'threads':>7} {'dtype':>8} {'ms/step':>9} "
            f"{'FFT floor':>9} {'ratio':>6} {'ms/RHS':>8} {'peak RSS MB':>11} {'transforms':>10}")
    for r in rows:
        print0(f"{r['n']:>5} {r['ranks']:>5} {r['layout']:>12} {r['threads']:>7} {r['dtype']:>8} "
                f"{r['step_ms']:9.1f} {r['floor_ms']:9.1f} {r['ratio']:6.2f} {r['rhs_ms']:8.2f} "
                f"{r['rss_mb']:11.0f} {r['backward']:>4}b+{r['forward']}f")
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

    from phagompi.runs.bench import time_checkpoint

    comm = MPI.COMM_WORLD
    d = comm.bcast(tempfile.mkdtemp(prefix="phagompi-bench-", dir=args.dir) if comm.Get_rank() == 0
                   else None, root=0)
    r = time_checkpoint(args.n, d, repeat=args.repeat)
    print0(f"checkpoint of the sphere scene at {r['n']}^3 on {r['ranks']} rank(s): write "
            f"{r['write_s']:.2f} s, read+verify {r['read_s']:.2f} s, {r['size_mb']:.0f} MB (median of "
            f"{args.repeat}, in {d})")
    if comm.Get_rank() == 0:
        import shutil
        shutil.rmtree(d, ignore_errors=True)
    return 0


def cmd_bench_wp(args):
    from phagompi.runs import workprecision as wp

    res = wp.study(quick=args.quick, log=print0)
    print0(wp.table(res))
    if MPI.COMM_WORLD.Get_rank() == 0:
        if args.json:
            wp.write_json(res, args.json)
            print(f"wrote {args.json}")
        if args.plot:
            wp.plot(res, args.plot)
            print(f"wrote {args.plot}")
    return 0


def scene_rows():
    """One row per built-in scene: name, grid, dx, t_end, scheme and description, as resolved
    (the schema's defaults filled in)."""
    from phagompi.setup.scene import builtin_names, load_scene

    rows = []
    for name in builtin_names():
        s = load_scene(name)
        n = s["grid"]["n"]
        grid = f"{n[0]}^3" if len(set(n)) == 1 else "x".join(str(v) for v in n)
        rows.append((name, grid, f"{s['grid']['dx']:g}", f"{s['time']['t_end']:g}",
                     s["time"]["scheme"], s["description"]))
    return rows


def cmd_scenes(args):
    print0(f"{'scene':16s} {'grid':>7s} {'dx um':>6s} {'t_end s':>7s} {'scheme':9s} description")
    for name, grid, dx, t_end, scheme, desc in scene_rows():
        print0(f"{name:16s} {grid:>7s} {dx:>6s} {t_end:>7s} {scheme:9s} {desc}")
    print0("the box is n x dx; a 256^3 scene on a smaller grid of the same box: "
           "--set 'grid.n=[128,128,128]' --set grid.dx=0.8")
    return 0


def cmd_run(args):
    from phagompi import api

    return api.run(args.scene, args.out, overrides=_sets(args), overwrite=args.overwrite).status


def cmd_resume(args):
    from phagompi import api

    return api.resume(args.directory, overrides=_sets(args), checkpoint=args.checkpoint).status


def _sets(args):
    """The --set overrides, with --threads as numerics.threads."""
    return args.set + ([f"numerics.threads={args.threads}"] if args.threads is not None else [])


def cmd_inspect(args):
    from phagompi.io.inspect import describe_file

    print0("\n".join(describe_file(f) for f in args.files))
    return 0


#: The paths each command takes, checked before it runs (:func:`check_paths`): ``file`` a file
#: to read, ``dir`` a directory to read, ``table`` a directory or a sweep table (a .csv file),
#: ``out`` a directory to write (made where missing).
#: Scene, sweep and reduced-scene files are checked where they are read (setup/scene.py).
PATHS = {"run": (("out", "out"),), "resume": (("directory", "dir"), ("checkpoint", "file")),
         "inspect": (("files", "file"),),
         "plot": (("dirs", "table"), ("reference", "dir"), ("out", "out")),
         "sweep": (("out", "out"),), "reduced": (("out", "out"),), "reduced-vs-3d": (("out", "out"),)}


def check_paths(args):
    """One line (InputError) for the first path of ``args`` that cannot serve: a file that is
    missing, a directory or unreadable; a directory that is missing, a file or unreadable; an
    output directory that is a file, or below one."""
    import os
    from pathlib import Path

    from phagompi.core.errors import InputError

    for attr, kind in PATHS.get(args.command, ()):
        value = getattr(args, attr, None)
        for text in ([] if value is None else value if isinstance(value, list) else [value]):
            p, flag = Path(text), "--" + attr + " " if attr in ("out", "checkpoint", "reference") else ""
            name = f"{flag}{text}"
            if kind == "out":
                above = next((q for q in [p, *p.parents] if q.exists()), None)
                where = "" if above == p else f"{above} "
                if above is not None and not above.is_dir():
                    raise InputError(f"{name}: {where}is a file, not a directory")
                if above is not None and not os.access(above, os.W_OK | os.X_OK):
                    raise InputError(f"{name}: {where}cannot be written (permission denied)")
                continue
            if not p.exists():
                raise InputError(f"{name}: does not exist")
            if kind == "file" and p.is_dir():
                raise InputError(f"{name}: is a directory, not a file")
            if kind == "dir" and not p.is_dir():
                raise InputError(f"{name}: is a file, not a directory")
            if kind == "table" and not p.is_dir() and p.suffix != ".csv":
                raise InputError(f"{name}: is a file, neither a directory nor a sweep table (.csv)")
            if not os.access(p, os.R_OK | (os.X_OK if p.is_dir() else 0)):
                raise InputError(f"{name}: cannot be read (permission denied)")


def check_cache(args):
    """The cache refusals (InputError, one line) before a command that runs the model writes
    anything: the kernel cache where compiled loops are on, the A_full cache for run and sweep."""
    if args.command not in ("run", "resume", "sweep", "reduced-vs-3d", "bench"):
        return
    from phagompi import config
    from phagompi.core.errors import InputError
    from phagompi.core.kernels import jit
    from phagompi.runs import afull_cache

    why = jit.cache_refusal() if jit.enabled() else None
    if why is None and args.command in ("run", "sweep"):
        why = afull_cache.cache_refusal(config.cache_dir() / "a_full.json")
    if why:
        hint = "" if "PHAGOMPI_CACHE" in why else (": it holds code that runs; set PHAGOMPI_CACHE "
                                                    "to a directory of your own")
        raise InputError(why + hint)


THREADS_HELP = ("FFTW and numexpr threads per rank (= --set numerics.threads=T; default "
                "$PHAGOMPI_THREADS, else 1)")


def build_parser():
    from phagompi.setup.scene import RESUMABLE_TEXT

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
    f.add_argument("--dtype", nargs="+", default=["float64"], choices=list(DTYPES))
    f.add_argument("--decomposition", nargs="+", default=["pencil"], choices=list(DECOMPOSITIONS))
    f.set_defaults(func=cmd_bench_fft)

    st = bsub.add_parser("step", help="time one model step against its FFT floor")
    st.add_argument("--n", type=int, nargs="+", default=[64])
    st.add_argument("--steps", type=int, default=10)
    st.add_argument("--scheme", default="paper", choices=list(SECTIONS["time"]["scheme"][2]),
                    help="adaptive, sbdf2, hybrid: dt chosen by the controller, as in a run")
    st.add_argument("--symmetry", default="none", choices=list(SYMMETRIES),
                    help="grid.symmetry: the half (x, y) or quarter (xy) box")
    st.add_argument("--dtype", nargs="+", default=["float64"], choices=list(DTYPES))
    st.add_argument("--threads", type=int, default=1,
                    help="FFTW and numexpr threads per rank (default 1)")
    st.add_argument("--decomposition", default="pencil", choices=list(DECOMPOSITIONS))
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

    r = sub.add_parser("run", help="run a scene (a TOML file or a built-in name; default: demo)")
    r.add_argument("scene", nargs="?", default=None)
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key, e.g. --set grid.n=64 --set particles.0.radius=3")
    r.add_argument("--out", default=None, help="output directory (default: out/SCENE_NAME)")
    r.add_argument("--overwrite", action="store_true",
                   help="replace the outputs of an earlier run in --out")
    r.add_argument("--threads", type=int, default=None, metavar="T", help=THREADS_HELP)
    r.set_defaults(func=cmd_run)

    rs = sub.add_parser("resume", help="continue a run from its newest valid checkpoint")
    rs.add_argument("directory")
    rs.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help=f"{RESUMABLE_TEXT} only; and grid.n with grid.dx for another grid of "
                         "the same box (the state resampled spectrally)")
    rs.add_argument("--checkpoint", default=None, help="a named checkpoint file instead")
    rs.add_argument("--threads", type=int, default=None, metavar="T", help=THREADS_HELP)
    rs.set_defaults(func=cmd_resume)

    ins = sub.add_parser("inspect", help="what checkpoint or snapshot files hold")
    ins.add_argument("files", nargs="+", metavar="FILE",
                     help="one or more checkpoint or snapshot files, e.g. OUT/checkpoints/ckpt_*.h5")
    ins.set_defaults(func=cmd_inspect)

    sc = sub.add_parser("scenes", help="list the built-in scenes: grid, dx, t_end, scheme")
    sc.set_defaults(func=cmd_scenes)
    for command in (plot, reduced, sweep, converge):
        command.add_parser(sub)
    return p


def main(argv=None):
    from phagompi.core.errors import InputError

    args = build_parser().parse_args(argv)
    comm = MPI.COMM_WORLD
    try:
        check_paths(args)
        check_cache(args)
        status = args.func(args)
        if status == 4 and comm.Get_size() > 1 and not config.plain_exit():
            # stopped by a signal, checkpoint written and files closed.  MPICH's mpirun, having
            # forwarded the signal, reports 0 for a plain exit; MPI_Abort hands the status to it
            # and to Open MPI's mpirun alike (both measured; each prints an abort notice).
            # srun returns 137 after an MPI_Abort (it kills the step) but the ranks' own status
            # after a plain exit: jobs/launch.sh sets PHAGOMPI_PLAIN_EXIT=1 for srun.
            print0(f"phagompi: exit status {status} (stopped by a signal), handed to the "
                   "launcher through MPI_Abort", file=sys.stderr)
            sys.stdout.flush()
            sys.stderr.flush()
            comm.Barrier()
            # rank 0 alone aborts, a moment after the barrier, so that the launcher has forwarded
            # every rank's last lines (an abort by another rank first could drop rank 0's; seen
            # once in the 2-rank SIGTERM test under load); the other ranks wait to be ended
            if comm.Get_rank() == 0:
                time.sleep(0.5)
                comm.Abort(status)
            time.sleep(60)
            comm.Abort(status)
        return status
    except InputError as exc:
        # the project's own bad-input errors (raised alike on every rank): one line naming the
        # field or file, exit status 2 (3 for a reference the model itself cannot run, whose
        # class says so).  Any other exception is a bug: its traceback shows.
        print0(f"phagompi: error: {exc}", file=sys.stderr)
        return getattr(exc, "exit_status", 2)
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
