"""Whether a process still runs (for sweeping what dead processes left behind)."""

from __future__ import annotations

import os


def process_alive(pid: int) -> bool:
    """True when a process with id ``pid`` exists (also one of another user, which this
    process may not signal)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True
