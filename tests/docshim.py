"""What a command of a page's shell block does under tests/test_doc_commands.py.

Called by the block's shell as ``python docshim.py WORD ARGS...`` for every command the page
names (``phagompi``, ``.venv/bin/phagompi``, ``mpirun``, ``sbatch``, a script of benchmarks/,
...).  It always checks the command: a phagompi command line parses, its scene (or sweep) and
``--set`` keys resolve; a job script's arguments parse as the command it runs; a script or make
target the page names exists.  With ``PHAGOMPI_DOC_MODE=run`` it then runs it, with the agreed
substitution of tests/test_doc_commands.py (a run on its tiny grid, one rank).  A refusal exits
2 with one line naming the page's command.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(os.environ.get("PHAGOMPI_DOC_ROOT", Path(__file__).resolve().parents[1]))
RUN = os.environ.get("PHAGOMPI_DOC_MODE") == "run"

#: The agreed substitution for a ``run`` the test executes: the grid's spacing at least TINY_DX
#: (the box kept: n shrinks with it, even per axis) and the run at most TINY_T_END seconds.
TINY_DX = 1.6
TINY_T_END = 5.0

#: The job scripts and the command each runs with its arguments.
JOBS = {"jobs/run.slurm": "run", "jobs/long-run.slurm": "run", "jobs/sweep-array.slurm": "sweep"}


class Refused(Exception):
    pass


def strip_launcher(argv):
    """``mpirun -n N CMD...`` (also mpiexec, -np, srun, nice -n K) -> CMD..."""
    while argv and Path(argv[0]).name in ("mpirun", "mpiexec", "srun", "nice"):
        rest = argv[1:]
        while rest and rest[0].startswith("-"):
            takes = rest[0] in ("-n", "-np", "--ntasks") and len(rest) > 1
            rest = rest[2:] if takes else rest[1:]
        argv = rest
    return argv


def check_phagompi(argv):
    """argparse accepts ``argv`` and the scene/sweep keys of its --set items resolve; returns
    the parsed arguments."""
    from phagompi.commands import cli

    try:
        args = cli.build_parser().parse_args(argv)
    except SystemExit:
        raise Refused("refused by argparse") from None
    try:
        if args.command in ("run", "converge"):
            scene = args.scene
            if str(scene).endswith(".toml") and not Path(scene).is_file():
                scene = "demo"                  # a page's own file, made by a step not run here
            from phagompi.setup.scene import load_scene

            load_scene(scene, args.set)
        elif args.command == "sweep" and (args.sweep in _sweeps() or Path(args.sweep).is_file()):
            from phagompi.setup.scene import load_scene
            from phagompi.setup.sweep import load_sweep

            sweep = load_sweep(args.sweep, args.set)
            load_scene(sweep.base_source, sweep.cases[0].overrides)
        elif args.command == "reduced" and (not str(args.scene).endswith(".toml")
                                            or Path(args.scene).is_file()):
            from phagompi.reduced.scene import load_reduced_scene

            load_reduced_scene(args.scene, args.set)
    except ValueError as e:
        raise Refused(str(e)) from None
    return args


def _sweeps():
    from phagompi.setup.sweep import builtin_names

    return builtin_names()


def tiny(argv, args):
    """The agreed substitution of a ``run``: --set items appended for a grid at least TINY_DX
    apart over the same box, and a run of at most TINY_T_END s."""
    from phagompi.setup.scene import load_scene

    s = load_scene(args.scene, args.set)
    n, dx = s["grid"]["n"], s["grid"]["dx"]
    if dx >= TINY_DX and s["time"]["t_end"] <= TINY_T_END:
        return argv
    box = [k * dx for k in n]
    m = [max(8, 2 * math.ceil(b / TINY_DX / 2)) for b in box]
    new = max(dx, max(b / k for b, k in zip(box, m)))
    return [*argv, "--set", f"grid.n=[{','.join(map(str, m))}]", "--set", f"grid.dx={new:.6g}",
            "--set", f"time.t_end={min(s['time']['t_end'], TINY_T_END):g}"]


def phagompi(argv):
    args = check_phagompi(argv)
    if not RUN:
        return 0
    if args.command == "run":
        argv = tiny(argv, args)
    return subprocess.call([sys.executable, "-m", "phagompi.commands.cli", *argv])


def job(argv):
    """``sbatch [OPTIONS] jobs/X.slurm ARGS``: the script exists; its ARGS parse as its command."""
    rest = [a for a in argv if not a.startswith("-")]
    if not rest:
        raise Refused("sbatch without a job script")
    script, i = rest[0], argv.index(rest[0])
    if not (ROOT / script).is_file():
        raise Refused(f"{script}: no such job script")
    if script in JOBS:
        check_phagompi([JOBS[script], *argv[i + 1:]])
    return 0


def script(argv):
    """``bash X`` / ``python X`` / ``benchmarks/x.sh``: X exists (a ``-m`` module imports)."""
    words = [a for a in argv if not a.startswith("-") or a == "-m"]
    if Path(argv[0]).name.startswith("python") and len(argv) > 2 and argv[1] == "-m":
        if argv[2] == "phagompi.commands.cli":
            return phagompi(argv[3:])
        return 0
    path = words[1] if Path(argv[0]).name in ("bash", "sh") or "python" in argv[0] else argv[0]
    if not (ROOT / path).is_file():
        raise Refused(f"{path}: no such script in the repository")
    if RUN:
        raise Refused(f"{path}: a script; mark its block as a long example with its cost")
    return 0


def make(argv):
    targets = set(re.findall(r"^([\w-]+):", (ROOT / "Makefile").read_text(), re.M))
    for t in argv[1:]:
        if not t.startswith("-") and "=" not in t and t not in targets:
            raise Refused(f"make {t}: no such target in the Makefile")
    if RUN:
        raise Refused("make: mark its block as a long example with its cost")
    return 0


def main(argv):
    word, rest = argv[0], argv[1:]
    cmd = strip_launcher([word, *rest])
    if not cmd:
        return 0
    name = Path(cmd[0]).name
    if name == "phagompi":
        return phagompi(cmd[1:])
    if name == "sbatch":
        if RUN:
            raise Refused("sbatch: a cluster command; mark its block as a cluster example")
        return job(cmd[1:])
    if name == "make":
        return make(cmd)
    if name in ("bash", "sh") or name.startswith("python") or "/" in cmd[0]:
        return script(cmd)
    return 0                                    # module, export, ...: nothing to check here


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv[1:]))
    except Refused as e:
        print(f"doc command `{' '.join(sys.argv[1:])}`: {e}", file=sys.stderr)
        sys.exit(2)
