"""Ctrl-C (SIGINT) and SIGTERM (batch schedulers) as a request to stop a training loop.

The loop checks :attr:`StopRequest.requested` between two steps and stops there, so what it
writes on the way out (a checkpoint, the policy) never holds a half-applied update.
"""

from __future__ import annotations

import signal
import threading


class StopRequest:
    """A flag SIGINT and SIGTERM set while installed (on the main thread only: elsewhere the
    signals keep their handlers and the flag stays False)."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict = {}

    def install(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._on_signal)
        return self

    def restore(self) -> None:
        """Put back the handlers :meth:`install` replaced."""
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def _on_signal(self, signum, frame) -> None:
        self.requested = True
