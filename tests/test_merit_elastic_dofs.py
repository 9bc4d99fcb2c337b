"""Figures of merit taken over the elastic DOFs see every one of them, first and last included,
on the default mesh and on a refined model's columns.

Synthetic records on the recorder's own columns (``cosim.recorder.column_groups``): every u_i is
a 25 Hz sine of its own amplitude, its estimate off by a known fraction of that amplitude; the
worst relative observer error is the largest fraction, wherever it sits. The gauges' peaks are
read at the layout's gauge DOFs (u24 on 2,2,2,2), not at the default mesh's numbers.
"""

from __future__ import annotations

import numpy as np
import pytest

from cosim import merit
from cosim.recorder import column_groups
from fmu_build.model.layout import StateLayout, layout_for

TS = 1e-3
N = 300
#: Relative estimation error of every DOF but one, and of the one that carries the worst.
BASE, WORST = 0.05, 0.4


def record(lay: StateLayout, worst: int) -> dict[str, np.ndarray]:
    """Zero record on t = 0..N Ts with u_i = A_i sin(2 pi 25 t) and est_u_i = u_i + e_i A_i
    (e_i = WORST for the 1-based DOF ``worst``, BASE otherwise)."""
    d = {c: np.zeros(N + 1) for cols in column_groups(lay).values() for c in cols}
    t = np.arange(N + 1) * TS
    d["t"] = t
    for i in range(1, lay.n_u + 1):
        amp = 1e-3 * (1.0 + 0.1 * i)
        d[f"true_u{i}"] = amp * np.sin(2 * np.pi * 25.0 * t)
        d[f"est_u{i}"] = d[f"true_u{i}"] + (WORST if i == worst else BASE) * amp
    return d


@pytest.mark.parametrize("mesh", [(1, 2, 2, 1), (2, 2, 2, 2)])
@pytest.mark.parametrize("where", ["first", "last"])
def test_worst_relative_observer_error_includes_the_first_and_the_last_dof(
        mesh: tuple[int, ...], where: str) -> None:
    lay = layout_for(mesh)
    worst = 1 if where == "first" else lay.n_u
    d = record(lay, worst)
    out = merit.figures_of_merit(d, "observer", 0.5, (0.9, 1.0), TS, lay)
    # max|sin| over the samples is 1 exactly (t = 10 ms is a sample): the ratio is exact
    assert out["est_u_error_rel_worst"] == pytest.approx(WORST, rel=1e-12)
    # and a DOF whose column is NaN (a model DOF the plant lacks) is left out, not the worst
    d[f"true_u{worst}"][:] = np.nan
    out = merit.figures_of_merit(d, "observer", 0.5, (0.9, 1.0), TS, lay)
    assert out["est_u_error_rel_worst"] == pytest.approx(BASE, rel=1e-12)


def test_gauge_peaks_are_read_at_the_layouts_gauges() -> None:
    """On 2,2,2,2 the second gauge is u24: its peak is peak_u18 (the figure's name on every
    mesh), while a larger u18 (an interior DOF there) is not."""
    lay = layout_for((2, 2, 2, 2))
    assert lay.gauge_names == ("u1", "u24")
    d = record(lay, 1)
    d["true_u1"][:] = 0.0
    d["true_u1"][0], d["true_u1"][N] = 3e-3, -5e-3  # the peak on the last sample
    d["true_u24"][:] = 0.0
    d["true_u24"][0] = 7e-3  # the peak on the first sample
    d["true_u18"][:] = 9e-3
    out = merit.vibration(d, 0.1, lay)
    assert out["peak_u1"] == 5e-3 and out["peak_u18"] == 7e-3
