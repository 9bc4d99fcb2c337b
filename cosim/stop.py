"""Stopping a run cleanly: SIGINT and SIGTERM become a request the master checks once per step.

The command line installs the handlers around a run (``with stop.on_signals():``); the master
(``cosim.master.run(..., stop=stop)``) then ends the run at its next step with status
``"interrupted"`` and keeps the rows recorded so far, so the partial record can be written.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator


class StopRequest:
    """A request to stop a run at its next step; :func:`run` checks it once per step.

    ``with stop.on_signals():`` makes SIGINT and SIGTERM set it (in the main thread); a second
    signal raises ``KeyboardInterrupt``, for a user who does not want to wait for the files.
    """

    def __init__(self) -> None:
        self.signal_name: str | None = None

    def __bool__(self) -> bool:
        return self.signal_name is not None

    def set(self, reason: str = "request") -> None:
        """Ask the run to stop (``reason`` is reported, e.g. ``"SIGINT"``)."""
        self.signal_name = reason

    def _handler(self, signum: int, frame: object) -> None:
        if self.signal_name is not None:
            raise KeyboardInterrupt
        self.set(signal.Signals(signum).name)

    @contextlib.contextmanager
    def on_signals(self, signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)
                   ) -> Iterator[StopRequest]:
        """Handle ``signals`` by setting this request while the block runs."""
        if threading.current_thread() is not threading.main_thread():
            yield self  # handlers can only be installed by the main thread
            return
        old = {s: signal.signal(s, self._handler) for s in signals}
        try:
            yield self
        finally:
            for s, h in old.items():
                signal.signal(s, h)
