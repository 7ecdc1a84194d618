"""Stopping a training run cleanly on Ctrl-C or kill."""

from __future__ import annotations

import signal
import threading


class StopRequest:
    """Ctrl-C (SIGINT) and kill (SIGTERM) ask the loop to stop after the step in progress, so the
    checkpoint it then saves is consistent (optimiser, scheduler and step counter agree)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.requested = False
        self._previous = {}
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._handle) for s in self.SIGNALS}

    def _handle(self, signum, frame):
        if self.requested:  # a second Ctrl-C: stop now
            raise KeyboardInterrupt
        self.requested = True

    def restore(self) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)
