"""Signals that schedulers send before walltime (SIGTERM, SIGINT, SIGUSR1), caught as a flag.

The handler only records the signal; the time loop agrees on it collectively after the next
step (:meth:`phagompi.simulation.Simulation._control`), writes a checkpoint and stops with
exit status 4, so that no rank leaves the loop alone.
"""

from __future__ import annotations

import signal

CAUGHT = (signal.SIGTERM, signal.SIGINT, signal.SIGUSR1)


class SignalFlag:
    def __init__(self):
        self._seen = 0
        self._previous = {}

    def install(self):
        for s in CAUGHT:
            self._previous[s] = signal.signal(s, self._handler)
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
        self._previous.clear()
