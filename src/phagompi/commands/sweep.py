"""``phagompi sweep``: the command line of a sweep (docs/sweeps.md); the definition is
:mod:`phagompi.setup.sweep`'s, running it :mod:`phagompi.runs.sweep`'s."""

from __future__ import annotations

from mpi4py import MPI

from phagompi.io.sweepdir import SweepDirectory
from phagompi.setup.sweep import SweepError, builtin_names, load_sweep


def cmd_sweep(args):
    from phagompi.runs.sweep import dry_run, run_sweep, summary_only

    comm = MPI.COMM_WORLD
    sweep = load_sweep(args.sweep, args.set, out=args.out)
    if args.case is not None and not 0 <= args.case < len(sweep.cases):
        raise SweepError(f"--case {args.case}: must be in [0, {len(sweep.cases) - 1}] "
                         f"({len(sweep.cases)} cases)")
    if args.dry_run:
        if comm.Get_rank() == 0:
            print(dry_run(sweep, args.retry_failed, args.case), flush=True)
        return 0
    if args.summary_only:
        return summary_only(sweep, args.case, comm)
    if args.refine < 0:
        raise SweepError(f"--refine {args.refine}: must be >= 0")
    return run_sweep(sweep, comm, group_size=args.group_size, retry_failed=args.retry_failed,
                     case=args.case, refine=args.refine, table=args.table)


def add_parser(sub):
    """The ``sweep`` subcommand."""
    s = sub.add_parser("sweep", help="run a scene over a grid of parameters (a sweep file or a "
                                     f"built-in sweep: {', '.join(builtin_names())})")
    s.add_argument("sweep", help="sweep file (TOML) or built-in sweep name")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="vary.KEY=[..] or vary.KEY={start=,stop=,num=} (varied keys), KEY=VALUE "
                        "(a fixed scene key, e.g. grid.n=32), base=, out=, name=")
    s.add_argument("--out", default=None, help="output directory (default: the file's out, "
                                               "else out/sweeps/NAME)")
    s.add_argument("--group-size", type=int, default=1, metavar="G",
                   help="ranks per case: N ranks run N // G cases at a time (default 1)")
    s.add_argument("--case", type=int, default=None, metavar="I",
                   help="run only case I (0-based) on all ranks: one SLURM array task")
    s.add_argument("--dry-run", action="store_true", help="print the case table; run nothing")
    s.add_argument("--summary-only", action="store_true",
                   help=f"rewrite OUT/{SweepDirectory.SUMMARY} from the case directories; run "
                        "nothing")
    s.add_argument("--retry-failed", action="store_true",
                   help="run failed and unstable cases again from the start")
    s.add_argument("--refine", type=int, default=0, metavar="K",
                   help="up to K times, move a case whose resolution monitor warns (or that stops "
                        "unstable) onto the 1.5x finer grid of its box, from its last checkpoint "
                        "before the warning (default 0: off)")
    s.add_argument("--table", default=None, metavar="CSV",
                   help=f"a committed table of finished cases ({SweepDirectory.SUMMARY}'s columns): its rows "
                        "are skipped, and each case's row goes into it when the case finishes")
    s.set_defaults(func=cmd_sweep)
    return s
