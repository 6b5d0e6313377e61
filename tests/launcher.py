"""Starting ``mpiexec`` from a test, and telling the program's output from the launcher's.

* :func:`mpirun` is the launcher of the MPI this venv was built against (tools/setup.sh writes it
  into the venv as ``.venv/bin/mpiexec``); :func:`mpirun_env` the variables it needs: Open MPI's
  mpirun refuses root and more ranks than cores without them, and on SIGTERM or SIGINT it
  forwards SIGTERM to the ranks but kills them ``odls_base_sigkill_timeout`` seconds later
  (default 1 s, too short for a checkpoint), and itself returns 1 about twice that time after
  the signal, however soon the ranks exit (measured with Open MPI 4.1.4, docs/setup.md).
  MPICH ignores all of these.  :func:`stop_status` is what the launcher returns after a
  signal stopped phagompi (status 4).
* :func:`launcher_blocks` splits Open MPI's own notices out of a captured stream: after a rank
  exits with a non-zero status its mpirun prints a block framed by dashed rules ("Primary job
  terminated normally, but 1 process returned a non-zero exit code ...", "mpirun detected that
  one or more processes exited with non-zero status ..."). Only ``mpirun --quiet``
  (``OMPI_MCA_orte_execute_quiet=1``) removes them, and it also removes the launcher's own
  errors (measured: too few slots, a rank killed by SIGSEGV: nothing printed), so phagompi does
  not set it; a test checks the program's lines and the launcher's separately.
"""

import os
import signal
import sys
from pathlib import Path

from mpi4py import MPI

OPEN_MPI = "Open MPI" in MPI.Get_library_version()
# SIGKILL this many seconds after Open MPI's mpirun forwards SIGTERM (its default: 1 s)
SIGKILL_TIMEOUT_S = "5"
RULE = "-" * 20
OPEN_MPI_NOTICES = ("exited with non-zero status", "returned\na non-zero exit code",
                    "non-zero exit code", "MPI_ABORT was invoked")


def stop_status(signum, ranks):
    """``(exit status, seconds)``: what the launcher returns after phagompi stopped on
    ``signum`` with status 4, and how long after the signal at most: 10 s for phagompi, plus,
    under Open MPI, twice its SIGKILL timeout, which its mpirun waits out whenever a rank exits
    with a non-zero status or calls MPI_Abort (measured: 2.7 s with the timeout 2 s, 18.7 s
    with 10 s, however soon the ranks exit); on SIGTERM or SIGINT it returns 1, not 4."""
    if ranks == 1 or not OPEN_MPI:
        return 4, 10.0
    linger = 2 * float(mpirun_env()["OMPI_MCA_odls_base_sigkill_timeout"])
    return (1 if signum in (signal.SIGTERM, signal.SIGINT) else 4), 10.0 + linger


def mpirun(n, *args):
    """``mpiexec -n N ARGS`` with the venv's launcher (``mpirun`` from PATH where it has none)."""
    launcher = Path(sys.executable).parent / "mpiexec"
    return [str(launcher) if launcher.exists() else "mpirun", "-n", str(n), *args]


def mpirun_env(**extra):
    env = dict(os.environ)
    env.setdefault("OMPI_MCA_rmaps_base_oversubscribe", "1")
    env.setdefault("OMPI_MCA_odls_base_sigkill_timeout", SIGKILL_TIMEOUT_S)
    if os.geteuid() == 0:
        env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
        env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    env.update(extra)
    return env


def launcher_blocks(text):
    """``(program_lines, notices)``: the non-blank lines outside Open MPI's dashed blocks, and
    the text of each block. A block between two rules that is not one of Open MPI's notices is
    kept as program output (so that a test cannot hide a program's own framed text)."""
    lines, notices, block = [], [], None
    for line in text.splitlines():
        if line.startswith(RULE) and set(line.strip()) == {"-"}:
            if block is None:
                block = []
                continue
            body = "\n".join(block)
            if any(n in body for n in OPEN_MPI_NOTICES):
                notices.append(body)
            else:
                lines += [ln for ln in block if ln.strip()]
            block = None
        elif block is not None:
            block.append(line)
        elif line.strip():
            lines.append(line)
    if block is not None:                                   # an unclosed rule: all program text
        lines += [ln for ln in block if ln.strip()]
    return lines, notices
