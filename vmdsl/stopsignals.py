"""SIGINT (Ctrl-C) and SIGTERM as requests: a run notices the request at its next check,
stops, and saves what it has; while its files are written, more signals are held off, so a
second Ctrl-C cannot cut a file in half. SIGKILL cannot be caught: a killed run leaves its
folder marked ``INCOMPLETE`` (see :mod:`vmdsl.outputs`), never a truncated final file.

    with StopRequests() as stop:
        for k in range(n):
            if stop.reason:
                break
            ...
        stop.saving()          # from here on signals only print a note
        write_outputs(...)
"""

from __future__ import annotations

import signal
import sys
import threading
from typing import TextIO

SIGNALS = (signal.SIGINT, signal.SIGTERM)
SAVING_NOTE = ("vmdsl: saving the run's files first; they are complete in a moment "
               "(SIGKILL abandons them and leaves the folder marked INCOMPLETE)")


def signal_name(signum: int) -> str:
    return "Ctrl-C (SIGINT)" if signum == signal.SIGINT else "SIGTERM"


class StopRequests:
    """While active (in the main thread; elsewhere signals cannot arrive), SIGINT and SIGTERM
    set :attr:`reason` to the signal's name instead of raising. After :meth:`saving`, or from
    the start with ``saving=True``, a signal only writes :data:`SAVING_NOTE` to ``stream``
    (once). The previous handlers come back on exit."""

    def __init__(self, stream: TextIO | None = sys.stderr, *, saving: bool = False):
        self.stream = stream
        self.reason: str | None = None
        self._saving = saving
        self._noted = False
        self._previous: dict = {}

    def __enter__(self) -> "StopRequests":
        if threading.current_thread() is threading.main_thread():
            for sig in SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)
        self._previous = {}

    def saving(self) -> None:
        """From now on the files are being written: signals are held off."""
        self._saving = True

    def _handle(self, signum, frame) -> None:
        if self._saving or self.reason is not None:
            if not self._noted and self.stream is not None:
                self._noted = True
                try:
                    print(SAVING_NOTE, file=self.stream, flush=True)
                except (OSError, ValueError):
                    pass
        if self.reason is None:
            self.reason = signal_name(signum)


def holding_signals(stream: TextIO | None = sys.stderr) -> StopRequests:
    """A context in which SIGINT and SIGTERM are held off (noted, not raised): for the few
    seconds a run's files are written."""
    return StopRequests(stream, saving=True)
