"""Shared pieces of the studies: configurations, the study type, table and plot helpers."""

from __future__ import annotations

import math
import pathlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cosim.runner import RunRecord, RunSpec
from cosim.settings import Settings, make_settings

#: Controller configurations every study can be run with: name -> (settings, description).
CONFIGS: dict[str, tuple[dict[str, Any], str]] = {
    "fixed": ({}, "paper: one design linearized at home (MATLAB weight convention, Table IV)"),
    "scheduled": ({"schedule": "path"},
                  "scheduled: designs every 5 deg along the reference, nearest to the estimated "
                  "pose (cosim `schedule=path`), same tuning"),
}

#: Study sizes: ``full`` for the report, ``reduced`` for ``make test`` (few points per study).
SIZES = ("full", "reduced")


def settings(config: str, **values: Any) -> Settings:
    """Validated settings of ``config`` (see :data:`CONFIGS`) with ``values`` on top."""
    v = dict(CONFIGS[config][0])
    v.update(values)
    return make_settings(v)


def configs_for(size: str) -> list[str]:
    """Configurations run at ``size``: both for the report, the paper's only when reduced."""
    return list(CONFIGS) if size == "full" else ["fixed"]


@dataclass
class StudyResult:
    """What a study contributes to the report.

    Attributes:
        name, title: study name and heading. figure: PNG path. table: Markdown table.
        rows: the table's data (one dict per row) for tests and JSON. paper, ours: the two
        sentences. notes: extra lines (configuration of the figure, grid sizing...).
    """

    name: str
    title: str
    figure: pathlib.Path
    table: str
    rows: list[dict[str, Any]]
    paper: str
    ours: str
    notes: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Study:
    """A study: its run list for a size and its renderer (records -> figure, table, text)."""

    name: str
    title: str
    section: str
    specs: Callable[[str], list[RunSpec]]
    render: Callable[[list[RunRecord], pathlib.Path, str], StudyResult]


def status_cell(r: RunRecord) -> str:
    """``ok`` or ``diverged @ t`` (the time the run was stopped)."""
    if r.ok:
        return "ok"
    if r.status == "error":
        return "error"
    return f"**{r.failure or 'failed'} @ {r.t_end:.3f} s**"


def num(x: float, scale: float = 1.0, digits: int = 3) -> str:
    """``x * scale`` with ``digits`` significant digits; ``—`` for NaN."""
    if x is None or not math.isfinite(x):
        return "—"
    return f"{x * scale:.{digits}g}"


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    """A GitHub Markdown table (``|`` inside a cell, as in ``peak|u1|``, is escaped)."""
    def esc(cells: list[str]) -> str:
        return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"

    out = [esc(header), "|" + "---|" * len(header)]
    out += [esc(r) for r in rows]
    return "\n".join(out)


def by_tag(records: list[RunRecord], **tags: Any) -> list[RunRecord]:
    """Records whose tags match every ``tags`` item."""
    return [r for r in records if all(r.spec.tags.get(k) == v for k, v in tags.items())]


def one(records: list[RunRecord], **tags: Any) -> RunRecord:
    """The single record matching ``tags``."""
    m = by_tag(records, **tags)
    if len(m) != 1:
        raise KeyError(f"{len(m)} records match {tags}")
    return m[0]


def plot_signal(ax: Any, r: RunRecord, y: np.ndarray, label: str, **kw: Any) -> None:
    """Plot ``y`` against the record's time; a failed run ends with an ``x`` at its stop."""
    t = r.signals.get("t", np.zeros(0))
    n = min(t.size, y.size)
    if n == 0:
        return
    (line,) = ax.plot(t[:n], y[:n], label=label + ("" if r.ok else " (diverged)"), **kw)
    if not r.ok:
        ax.plot(t[n - 1], y[n - 1], "x", color=line.get_color(), ms=8)


def joint_error(r: RunRecord) -> np.ndarray:
    """(rows,) ``||q_D - q||`` [rad]."""
    s = r.signals
    return np.hypot(s["q1D"] - s["true_q1"], s["q2D"] - s["true_q2"])


def finite_min(values: list[float]) -> float:
    """Smallest finite value (NaN if none)."""
    v = [x for x in values if math.isfinite(x)]
    return min(v) if v else math.nan


def save(fig: Any, path: pathlib.Path) -> pathlib.Path:
    """Save a matplotlib figure (PNG, 110 dpi) and close it."""
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figure(nrows: int, ncols: int, w: float = 11.0, h: float = 3.0) -> tuple[Any, Any]:
    """A matplotlib figure (Agg) with ``nrows x ncols`` axes, always a 2-D array."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(nrows, ncols, figsize=(w, h * nrows), squeeze=False,
                             constrained_layout=True)
    return fig, axes
