"""What grew before a closed loop failed: tells a divergence the FMU gave up on from an FMU
failure of a run that was going well.

A closed loop that diverges often stops in the FMU (``fmi2Discard``: an elastic displacement
beyond the model's validity) before any stop bound of the master is reached, because the
bounds watch two gauges and the joints while the plant's other DOFs grow first.
:func:`growth` compares the peak of each watched signal over the last :data:`WINDOW` steps with
its peak over the steps before; a signal :data:`GROWTH` times larger is reported.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

#: Steps of each of the two windows compared (fewer when fewer rows were recorded).
WINDOW = 50
#: Peak over the last window / peak over the window before that counts as a divergence.
GROWTH = 2.0


def growth(t: NDArray[np.float64], signals: Mapping[str, tuple[NDArray[np.float64], str]]
           ) -> str | None:
    """The fastest-growing signal in words, or None if none grew :data:`GROWTH`-fold.

    Args:
        t: (n,) sample times [s] of the recorded rows.
        signals: name -> ((n,) values, unit), e.g. ``{"tau1": (tau1, "N m")}``.

    Returns:
        e.g. ``"|tau1| grew x3.05 in 0.05 s (peak 11.7 -> 35.7 N m)"``; None with fewer than
        four rows.
    """
    n = t.shape[0]
    w = min(WINDOW, n // 2)
    if w < 2:
        return None
    best: tuple[float, str] | None = None
    for name, (x, unit) in signals.items():
        before, after = np.abs(x[n - 2 * w:n - w]), np.abs(x[n - w:n])
        if not (np.all(np.isfinite(before)) and np.all(np.isfinite(after))):
            continue
        a, b = float(before.max()), float(after.max())
        if b <= 0.0 or b < GROWTH * a:
            continue
        ratio = b / a if a > 0 else math.inf
        if best is None or ratio > best[0]:
            span = float(t[n - 1] - t[n - w - 1])
            best = (ratio, f"|{name}| grew x{ratio:.3g} in {span:.3g} s (peak {a:.3g} -> "
                           f"{b:.3g} {unit})")
    return None if best is None else best[1]
