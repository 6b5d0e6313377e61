"""Signals that schedulers send before walltime (SIGTERM, SIGINT, SIGUSR1), caught as a flag.

The handler only records the signal; the time loop agrees on it collectively after the next
step (:meth:`phagompi.simulation.loop.Simulation._control`), writes a checkpoint and stops with
exit status 4, so that no rank leaves the loop alone.

The signal must reach the ranks.  ``srun`` and MPICH's ``mpirun`` forward SIGTERM and SIGUSR1
to them; Open MPI's ``mpirun`` forwards SIGUSR1 and SIGUSR2, and answers SIGTERM and SIGINT by
sending the ranks SIGTERM and then SIGKILL ``odls_base_sigkill_timeout`` seconds later (default
1 s, too short for a checkpoint; ``jobs/launch.sh`` and the Makefile set it longer; measured with
Open MPI 4.1.4, docs/setup.md).

Commands that step no :class:`~phagompi.simulation.loop.Simulation` of their own between
checkpoints (benchmarks) poll the flag with :func:`stop_if_signalled` between timed pieces.

Flags nest (a sweep's flag around each run's): a flag installed over another takes over a
signal the outer one had already seen, and hands its own back to it on restore.
"""

from __future__ import annotations

import signal
from contextlib import contextmanager

from phagompi.core.comm import MAX
from phagompi.simulation.loop import Interrupted

CAUGHT = (signal.SIGTERM, signal.SIGINT, signal.SIGUSR1)


class SignalFlag:
    def __init__(self):
        self._seen = 0
        self._previous = {}

    def install(self):
        for s in CAUGHT:
            self._previous[s] = signal.signal(s, self._handler)
            outer = getattr(self._previous[s], "__self__", None)
            if isinstance(outer, SignalFlag) and outer._seen and not self._seen:
                self._seen = outer._seen
        return self

    def _handler(self, signum, frame):
        self._seen = int(signum)

    def seen(self):
        return self._seen

    @staticmethod
    def name(signum):
        try:
            return signal.Signals(signum).name
        except ValueError:
            return f"signal {signum}"

    def restore(self):
        for s, h in self._previous.items():
            signal.signal(s, h)
            outer = getattr(h, "__self__", None)
            if isinstance(outer, SignalFlag) and self._seen and not outer._seen:
                outer._seen = self._seen
        self._previous.clear()


@contextmanager
def caught():
    """A :class:`SignalFlag` installed for the ``with`` block, restored after it."""
    flag = SignalFlag().install()
    try:
        yield flag
    finally:
        flag.restore()


def stop_if_signalled(flag, comm):
    """Collective: raise :class:`~phagompi.simulation.loop.Interrupted` on every rank of ``comm``
    when any of them has seen a signal (one small allreduce; ``flag`` None: no check)."""
    if flag is None:
        return
    seen = comm.allreduce(flag.seen(), op=MAX)
    if seen:
        raise Interrupted(f"stopped by {flag.name(seen)}")
