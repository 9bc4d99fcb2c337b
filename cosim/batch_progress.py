"""One progress bar over a whole batch of runs (stderr, tqdm): done/total and ETA.

The total counts every distinct run of the batch; the runs served from the cache are done from
the start, so the bar of a half-cached report starts half full. The rate, and so the estimate
of the time left, counts only the runs computed since the start (tqdm's ``initial``), smoothed.
The text after the bar gives the workers in use and how many runs failed or produced no
result so far, e.g. ``report: 37%|███▋      | 190/506 [00:41<01:09, 4.6run/s, 2 workers,
3 failed]``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

#: Seconds between two questions to the cluster about its number of workers.
WORKERS_POLL_SECONDS = 1.0


class BatchProgress:
    """The bar of one batch (a no-op when ``enabled`` is False).

    Args:
        total: distinct runs of the batch. done: of them, already done (from the cache).
        desc: label. workers: returns the number of workers connected now (asked at most
            every :data:`WORKERS_POLL_SECONDS`, and only when the bar is shown).
        enabled: show the bar.
    """

    def __init__(self, total: int, done: int, desc: str, workers: Callable[[], int],
                 enabled: bool = True) -> None:
        self.failed = 0
        self.errors = 0
        self._ask = workers
        self._asked = -float("inf")
        self.workers = 0
        self._bar: Any = None
        if enabled:
            from tqdm import tqdm

            self._poll()
            self._bar = tqdm(total=total, initial=done, desc=desc, unit="run", smoothing=0.1,
                             dynamic_ncols=True)
            self._postfix()

    def _poll(self) -> None:
        now = time.monotonic()
        if now - self._asked >= WORKERS_POLL_SECONDS:
            self._asked = now
            self.workers = self._ask()

    def _postfix(self) -> None:
        parts = [f"{self.workers} worker{'s' if self.workers != 1 else ''}"]
        if self.failed:
            parts.append(f"{self.failed} failed")
        if self.errors:
            parts.append(f"{self.errors} without result")
        self._bar.set_postfix_str(", ".join(parts), refresh=False)

    def update(self, status: str) -> None:
        """One more run finished with ``status`` (``ok``, ``failed`` or ``error``)."""
        if status == "failed":
            self.failed += 1
        elif status == "error":
            self.errors += 1
        if self._bar is not None:
            self._poll()
            self._postfix()
            self._bar.update(1)

    def close(self) -> None:
        """Remove the bar's resources (the final line stays)."""
        if self._bar is not None:
            self._bar.close()
