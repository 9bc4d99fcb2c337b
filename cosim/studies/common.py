"""Shared pieces of the studies: configurations, the study type, table and plot helpers."""

from __future__ import annotations

import math
import pathlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cosim.plant_integrator import SETTINGS as INTEGRATOR_SETTINGS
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
    #: The study chooses its plants and models itself (a pairing given to the report is not
    #: applied to it).
    own_pairing: bool = False
    #: Work of the renderer that needs none of the runs (e.g. an LP bound), memoized in the
    #: process: ``offline(size)``. The report and ``study`` start it in a background thread
    #: while the batch computes, so the renderer finds it done.
    offline: Callable[[str], object] | None = None


#: Settings that choose the plant (its mesh, equations and integrator) and the controller's
#: model: ``--set`` of ``study``/``report`` applies them to every run of the studies that do
#: not choose them themselves.
PAIRING_KEYS: tuple[str, ...] = ("plant_elements", "plant_formulation", "model_elements",
                                 *INTEGRATOR_SETTINGS)


def with_pairing(specs: list[RunSpec], pairing: dict[str, Any] | None) -> list[RunSpec]:
    """``specs`` with the pairing settings ``pairing`` (keys of :data:`PAIRING_KEYS`) applied."""
    from dataclasses import replace

    from cosim.settings import SettingsError

    if not pairing:
        return specs
    bad = [k for k in pairing if k not in PAIRING_KEYS]
    if bad:
        raise SettingsError(f"--set {bad[0]}: a study's runs only take the pairing settings "
                            f"{', '.join(PAIRING_KEYS)}")
    return [replace(sp, settings=make_settings(pairing, base=sp.settings)) for sp in specs]


#: Growth rule of a completed run: the windows' length as a fraction of the test, the ratio of
#: the signal's levels (rms, last window / the one before) above which the run counts as
#: growing, and the share of the signal's whole-run peak the last window's peak must reach to
#: count at all. The level is the rms, not the peak: under torque noise the peak over a window
#: is set by a few cycles and varies by half from one window to the next in a stationary run.
GROWTH_WINDOW = 0.2
GROWTH_RATIO = 1.5
GROWTH_FLOOR = 0.1


def motion_end_of(t: np.ndarray, q1D: np.ndarray, q2D: np.ndarray) -> float:
    """Time [s] after which the joint reference no longer moves (the start if it never does)."""
    moving = np.flatnonzero((np.abs(np.diff(q1D)) + np.abs(np.diff(q2D))) > 0.0)
    return float(t[moving[-1] + 1]) if moving.size else float(t[0]) if t.size else 0.0


def growth_windows(t: np.ndarray, motion_end: float,
                   window: float = GROWTH_WINDOW) -> tuple[np.ndarray, np.ndarray] | None:
    """(last, previous) boolean masks of ``t`` [s]: the last ``window`` of the record's length
    and the one before it, shortened to half of the time after ``motion_end`` if that is
    shorter (so both lie after the motion, where a stable loop decays). None if either window
    holds fewer than 2 samples."""
    if t.size < 4:
        return None
    t0, t1 = float(t[0]), float(t[-1])
    w = min(window * (t1 - t0), 0.5 * (t1 - max(motion_end, t0)))
    if w <= 0:
        return None
    last = (t > t1 - w) & (t <= t1)
    prev = (t > t1 - 2 * w) & (t <= t1 - w)
    return (last, prev) if last.sum() >= 2 and prev.sum() >= 2 else None


def envelope_growth(t: np.ndarray, y: np.ndarray, motion_end: float,
                    window: float = GROWTH_WINDOW) -> float:
    """Ratio of the rms of ``y`` over the last window (:func:`growth_windows`) to its rms over
    the one before; NaN without windows, ``inf`` if the earlier window is all zero and the last
    not."""
    win = growth_windows(t, motion_end, window)
    if win is None:
        return math.nan
    a, b = (float(np.sqrt(np.mean(np.square(y[m])))) for m in win)
    if b == 0.0:
        return math.inf if a > 0.0 else 1.0
    return a / b


def growth_signals(r: RunRecord) -> dict[str, np.ndarray]:
    """The signals the growth rule watches [rad]: joint error ||q_D - q|| and u1, u18."""
    s = r.signals
    return {"||q_D - q||": joint_error(r), "u1": s["true_u1"], "u18": s["true_u18"]}


def growth(r: RunRecord, ratio: float = GROWTH_RATIO,
           floor: float = GROWTH_FLOOR) -> tuple[str, float] | None:
    """``(signal, envelope ratio)`` of the fastest-growing watched signal of a completed run if
    it grows (:func:`envelope_growth` above ``ratio``, with the last window's peak at least
    ``floor`` times the signal's whole-run peak), else None."""
    s = r.signals
    if not r.ok or s.get("t") is None or s["t"].size < 4:
        return None
    t = s["t"]
    me = motion_end_of(t, s["q1D"], s["q2D"])
    worst: tuple[str, float] | None = None
    win = growth_windows(t, me)
    if win is None:
        return None
    for name, y in growth_signals(r).items():
        g = envelope_growth(t, y, me)
        tail, peak = float(np.max(np.abs(y[win[0]]))), float(np.max(np.abs(y)))
        if math.isfinite(g) and g > ratio and tail >= floor * peak and (
                worst is None or g > worst[1]):
            worst = (name, g)
    return worst


def status_cell(r: RunRecord) -> str:
    """``ok``, ``bounded but growing`` (a completed run whose error or vibration is still
    growing at the end, :func:`growth`), or ``diverged @ t`` (the time the run was stopped)."""
    if r.ok:
        g = growth(r)
        if g is None:
            return "ok"
        return f"*bounded but growing* ({g[0]} x{g[1]:.1f})"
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


def first_row(rows: list[dict], **tags: Any) -> dict | None:
    """The first of a study's table rows (dicts) whose items include ``tags``, or None."""
    m = [r for r in rows if all(r.get(k) == v for k, v in tags.items())]
    return m[0] if m else None


def one(records: list[RunRecord], **tags: Any) -> RunRecord:
    """The single record matching ``tags``."""
    m = by_tag(records, **tags)
    if len(m) != 1:
        raise KeyError(f"{len(m)} records match {tags}")
    return m[0]


def plot_signal(ax: Any, r: RunRecord, y: np.ndarray, label: str, **kw: Any) -> None:
    """Plot ``y`` against the record's time; a failed run ends with an ``x`` at its stop and is
    labelled ``(diverged)``, a completed run whose watched signals still grow (:func:`growth`)
    is labelled ``(<signal> growing)``."""
    t = r.signals.get("t", np.zeros(0))
    n = min(t.size, y.size)
    if n == 0:
        return
    g = growth(r) if r.ok else None
    suffix = " (diverged)" if not r.ok else f" ({g[0]} growing)" if g else ""
    (line,) = ax.plot(t[:n], y[:n], label=label + suffix, **kw)
    if not r.ok:
        ax.plot(t[n - 1], y[n - 1], "x", color=line.get_color(), ms=8)


def mark_k2(ax: Any, records: list[RunRecord]) -> None:
    """Shade the k2 window of ``records`` (joint errors against time; the window of the first
    record's settings, up to the longest record; :func:`cosim.plots.mark_k2_window`). Call
    before the legend."""
    from cosim.plots import mark_k2_window

    if records:
        s = records[0].spec.settings
        mark_k2_window(ax, (s.k2_start, s.k2_end), max(r.t_end for r in records))


#: Distinct line styles cycled with the qualitative colours of :func:`series_styles`.
LINESTYLES = ("-", "--", "-.", ":")


def series_styles(n: int, linestyles: bool = True) -> list[dict[str, Any]]:
    """Plot keywords for ``n`` ordered series: up to 10 get distinct qualitative colours
    (``tab10``), with cycled line styles if ``linestyles`` (leave them off for signals that
    oscillate faster than a dash), so neighbours never look alike; more get a sequential
    colour map (``viridis``), where neighbours are meant to be close."""
    import matplotlib

    if n <= 10:
        cols = matplotlib.colormaps["tab10"].colors
        return [{"color": cols[i], "ls": LINESTYLES[i % len(LINESTYLES)] if linestyles else "-"}
                for i in range(n)]
    cmap = matplotlib.colormaps["viridis"]
    return [{"color": cmap(i / max(1, n - 1)), "ls": "-"} for i in range(n)]


def integer_axes(ax: Any, x: bool = True, y: bool = True) -> None:
    """Only integer ticks on the chosen axes (horizons are counts of samples)."""
    from matplotlib.ticker import MaxNLocator

    if x:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    if y:
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))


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
