"""Signals for the commands that keep no state to resume from (``bench``, ``reduced-vs-3d``).

:func:`interruptible` installs a :class:`~phagompi.simulation.signals.SignalFlag` for the
command, hands it to the command (which passes it to its time loop or polls it between timed
pieces, collectively), and turns the :class:`~phagompi.simulation.loop.Interrupted` that follows
a SIGTERM, SIGINT or SIGUSR1 into one line and exit status 4, like a stopped run, so that no
rank is killed by the signal (no launcher banner) and nothing half-done is written.
"""

from __future__ import annotations

import functools
import sys

from phagompi.core.comm import print0
from phagompi.simulation.loop import Interrupted
from phagompi.simulation.signals import caught


def interruptible(command):
    """``command(args, signals)`` as ``cmd(args)``: exit status 4 and one line on a signal."""
    @functools.wraps(command)
    def cmd(args):
        with caught() as flag:
            try:
                return command(args, flag)
            except Interrupted as exc:
                print0(f"phagompi: {exc}: nothing written (this command keeps no state; run "
                       "it again)", file=sys.stderr)
                return 4
    return cmd
