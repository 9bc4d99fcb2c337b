"""PNG plots of a run, showing what the paper's figures show (matplotlib, Agg backend).

Conventions shared by every figure of a run:

- the title names the figure, then what shaped the run (the preset and every setting that
  differs from the paper's configuration, :mod:`cosim.provenance`), then, for a run that
  stopped early, the failure with its time;
- every time axis marks the end of the reference motion (black dotted line) and, for a failed
  run, the time it was stopped (red dashed line), each labelled above the axes, outside the
  data;
- torques are drawn as held over each step (zero-order hold, as the FMU receives them);
- every panel of the joint error, the quantity k2 is taken over, shades the k2 window;
- a panel whose actual signal has isolated spikes far outside the planned one (the finite-
  difference accelerations at the start) gets robust limits (:func:`robust_limits`); the
  samples beyond them are drawn as triangles on the axis edge.
"""

from __future__ import annotations

import math
import pathlib
import re
import textwrap
from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.transforms as mtransforms  # noqa: E402
import numpy as np  # noqa: E402

from cosim.provenance import provenance  # noqa: E402
from cosim.result import RunResult  # noqa: E402
from cosim.units import MM, MRAD

DEG = 180.0 / np.pi
#: Colour of the failure marks.
STOP_COLOR = "C3"
#: Font size of the figure titles [pt].
TITLE_SIZE = 9

_FLOAT = re.compile(r"(?<![\w.])[-+]?\d+\.\d+(?:[eE][-+]?\d+)?(?![\w])")


def format_numbers(text: str, digits: int = 10) -> str:
    """``text`` with the binary floating-point noise removed from its decimal literals.

    Messages quote times as Python prints them (``0.9110000000000007``); each literal is
    rounded to ``digits`` significant digits and its trailing zeros dropped, which gives
    ``0.911`` and leaves a meaningful ``1.0093`` alone. Integers and exponents are kept.
    """
    def short(m: re.Match[str]) -> str:
        s = m.group(0)
        r = f"{float(s):.{digits}g}"
        return r if len(r) < len(s) else s

    return _FLOAT.sub(short, text)


def stop_time(res: RunResult) -> float:
    """Last recorded time [s] (where a failed run was stopped); NaN without rows."""
    return float(res.data[-1, 0]) if res.data.size else math.nan


def k2_window(res: RunResult) -> tuple[float, float]:
    """The run's k2 window (``k2_start``, ``k2_end``) [s]."""
    return res.settings.k2_start, res.settings.k2_end


def title_width(fig: plt.Figure, fontsize: float = TITLE_SIZE) -> int:
    """Characters of a ``fontsize`` title line that fit the figure's width (DejaVu Sans averages
    about 0.6 em per character)."""
    return max(40, int(fig.get_figwidth() * 72.0 / (0.6 * fontsize)))


def failure_text(res: RunResult, width: int, max_lines: int = 3) -> str:
    """``RUN FAILED (kind) at t = ... s: message``, numbers shortened, wrapped to ``width``
    characters and cut to ``max_lines`` lines (the whole message is in the run's JSON)."""
    text = (f"RUN FAILED ({res.failure or res.status}) at t = {stop_time(res):.3f} s: "
            + format_numbers(" ".join(res.message.split())))
    return textwrap.fill(text, width=width, max_lines=max_lines,
                         placeholder=" [...] (full message in the run's JSON)")


def settings_text(res: RunResult) -> str:
    """What shaped the run, for a title: the loop, the preset and every setting that differs
    from the paper's configuration (:func:`cosim.provenance.provenance`; without the settings
    the scenario ignores and those that do not change the numbers)."""
    return provenance(res.settings).text(detail=False)


def suptitle(fig: plt.Figure, heading: str, res: RunResult) -> None:
    """Figure title: ``heading``, the settings and (failed run) the failure, each wrapped."""
    w = title_width(fig)
    lines = [heading, textwrap.fill(settings_text(res), width=w, break_on_hyphens=False,
                                   break_long_words=False)]
    if not res.ok:
        lines.append(failure_text(res, w))
    fig.suptitle("\n".join(lines), fontsize=TITLE_SIZE,
                 color="k" if res.ok else STOP_COLOR)


#: Font size of the event labels above the axes [pt], and the gap between their rows [pt].
EVENT_SIZE, EVENT_ROW = 7.0, 9.0


def _vline_label(ax: plt.Axes, x: float, text: str, color: str, row: int,
                 ha: str | None = None) -> None:
    """``text`` above the axes' top edge at data x (row 0 just above it, row 1 above that):
    outside the data, so it never covers a curve or a legend inside the axes. ``ha``: the
    alignment on ``x``; by default centred, or flush with the nearer side near an edge."""
    if ha is None:
        x0, x1 = ax.get_xlim()
        f = (x - x0) / (x1 - x0) if x1 != x0 else 0.5
        ha = "left" if f < 0.15 else "right" if f > 0.85 else "center"
    tr = mtransforms.blended_transform_factory(ax.transData, ax.transAxes)
    ax.annotate(text, (x, 1.0), xycoords=tr, xytext=(0.0, 1.5 + row * EVENT_ROW),
                textcoords="offset points", ha=ha, va="bottom", fontsize=EVENT_SIZE,
                color=color, annotation_clip=False)


def mark_events(ax: plt.Axes, res: RunResult, motion_end: bool = True) -> None:
    """Mark the end of the reference motion (dotted) and a failed run's stop (dashed, red) on a
    time axis [s], each labelled above the axes (:func:`_vline_label`; the stop's label one row
    higher, ending at its line). Call after the data is drawn."""
    t_stop = stop_time(res)
    me = res.meta.get("motion_end")
    row = 0
    if motion_end and me is not None and me < t_stop:
        ax.axvline(me, color="k", lw=0.7, ls=":")
        _vline_label(ax, me, f"end of motion ({me:g} s)", "k", row)
        row += 1
    if not res.ok and math.isfinite(t_stop):
        ax.axvline(t_stop, color=STOP_COLOR, lw=1.0, ls="--")
        _vline_label(ax, t_stop, f"stopped: {res.failure or res.status} at {t_stop:.3f} s",
                     STOP_COLOR, row, "right")


#: Colour of the k2 window's span.
K2_COLOR = "0.88"


def mark_k2_window(ax: plt.Axes, window: tuple[float, float], t_end: float) -> bool:
    """Shade the k2 window (paper Eq. 30: ``window`` = (k2_start, k2_end) [s]) on a time axis
    of a signal recorded up to ``t_end`` [s], labelled for the legend; returns False (nothing
    drawn) if the window starts after ``t_end``. The x-limits are kept."""
    start, end = window
    if not (math.isfinite(t_end) and start < t_end):
        return False
    lim = ax.get_xlim()
    ax.axvspan(start, min(end, t_end), color=K2_COLOR, zorder=0, lw=0,
               label=f"k2 window ({start:g}-{end:g} s)")
    ax.set_xlim(*lim)
    return True


def headroom(ax: plt.Axes, fraction: float = 0.3) -> None:
    """Raise the top y-limit by ``fraction`` of the range: room for a legend above data that
    fills the panel."""
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi + fraction * (hi - lo))


def step_torque(ax: plt.Axes, t: np.ndarray, tau: np.ndarray, **kw: object) -> None:
    """Draw a torque held over each step (zero-order hold: ``tau[k]`` on ``[t[k], t[k+1])``)."""
    ax.step(t, tau, where="post", **kw)


def acted_torque(t: np.ndarray, t_switch: np.ndarray, held: np.ndarray,
                 applied: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The torque as it acted, as a polyline: over step k ``held[k]`` on
    ``[t[k], t_switch[k])`` then ``applied[k]`` up to ``t[k+1]`` (the record's actuation
    columns, :func:`cosim.master.actuation_columns`); all (n,) arrays, the last row's step
    ending one period after it. Returns ``(times, values)``, (4 n,) each."""
    dt = np.diff(t)
    t_end = t + np.append(dt, dt[-1] if dt.size else 0.0)
    times = np.column_stack([t, t_switch, t_switch, t_end]).ravel()
    values = np.column_stack([held, held, applied, applied]).ravel()
    return times, values


def robust_limits(whole: Sequence[np.ndarray], robust: Sequence[np.ndarray],
                  pct: float = 1.0, spread: float = 1.25,
                  pad: float = 0.08) -> tuple[tuple[float, float], bool]:
    """y-limits showing every ``whole`` array entirely and ``robust`` up to its outliers.

    The ``robust`` arrays' range is taken between their ``pct`` and ``100 - pct`` percentiles;
    if their full range is wider than ``spread`` times that (isolated spikes), the limits stop
    there, otherwise the full range is kept. ``pad`` is the margin as a fraction of the range.

    Returns:
        ((low, high), clipped): clipped is True if some ``robust`` values lie outside.
    """
    w = np.concatenate([np.ravel(a) for a in whole]) if whole else np.zeros(0)
    r = np.concatenate([np.ravel(a) for a in robust]) if robust else np.zeros(0)
    w, r = w[np.isfinite(w)], r[np.isfinite(r)]
    if r.size == 0 and w.size == 0:
        return (-1.0, 1.0), False
    lo_full = min(w.min(initial=np.inf), r.min(initial=np.inf))
    hi_full = max(w.max(initial=-np.inf), r.max(initial=-np.inf))
    lo, hi = lo_full, hi_full
    if r.size:
        p_lo, p_hi = np.percentile(r, [pct, 100.0 - pct])
        lo_r = min(w.min(initial=np.inf), p_lo)
        hi_r = max(w.max(initial=-np.inf), p_hi)
        if (hi_full - lo_full) > spread * (hi_r - lo_r):
            lo, hi = lo_r, hi_r
    span = hi - lo if hi > lo else max(abs(hi), 1.0)
    lo, hi = lo - pad * span, hi + pad * span
    clipped = bool(r.size and (r.min() < lo or r.max() > hi))
    return (float(lo), float(hi)), clipped


def mark_clipped(ax: plt.Axes, t: np.ndarray, y: np.ndarray, lim: tuple[float, float],
                 color: str, label: str | None = "beyond the axis (clipped)") -> int:
    """Draw the samples of ``y`` outside ``lim`` as triangles on the axis edge; returns their
    number."""
    lo, hi = lim
    n = 0
    for mask, edge, marker in ((y > hi, hi, "^"), (y < lo, lo, "v")):
        if mask.any():
            ax.plot(t[mask], np.full(int(mask.sum()), edge), marker, color=color, ms=4,
                    ls="none", clip_on=False, zorder=5, label=label if n == 0 else None)
            n += int(mask.sum())
    return n


def _save(fig: plt.Figure, path: pathlib.Path) -> pathlib.Path:
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _torque_plot(res: RunResult, out: pathlib.Path, name: str, title: str,
                 t_scale: float = 1.0, xlim: tuple[float, float] | None = None
                 ) -> pathlib.Path:
    d = res.signals()
    t = d["t"] * t_scale
    fig, ax = plt.subplots(figsize=(8, 3.6), layout="constrained")
    delayed = "t_switch" in d and bool(np.any(d["t_switch"] != d["t"]))  # an actuation delay
    for k in ("tau1", "tau2"):
        step_torque(ax, t, d[k], label=f"{k} ({'commanded, ' if delayed else ''}held over "
                                       "each step)")
    if delayed:
        for k, color in (("tau1", "C0"), ("tau2", "C1")):
            ax.plot(*acted_torque(t, d["t_switch"] * t_scale, d[f"{k}_held"],
                                  d[f"{k}_applied"]), color=color, ls="--", lw=0.9,
                    label=f"{k} as it acted (actuation delay)")
    if xlim is not None:
        ax.set_xlim(*xlim)
    ax.set(xlabel="t [ms]" if t_scale != 1.0 else "t [s]", ylabel="torque [N m]")
    if t_scale == 1.0:
        mark_events(ax, res, motion_end=res.settings.scenario != "observer")
    suptitle(fig, title, res)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, out / f"{name}_torques.png")


#: Zoom windows of the observer's u8 panel [s]: the impulses, and the end of the test.
U8_ZOOM = 0.1


def plot_observer(res: RunResult, out: pathlib.Path, name: str) -> dict[str, pathlib.Path]:
    """Fig. 2 (torques) and Figs. 3-5 (true vs estimated q1, q2, u8; and the errors)."""
    d = res.signals()
    t = d["t"]
    files = {"png_torques": _torque_plot(res, out, name, "Impulsive torques (paper Fig. 2)",
                                         t_scale=1e3, xlim=(0, 60))}
    fig, axs = plt.subplot_mosaic([["q1", "e_q1"], ["q2", "e_q2"], ["u8", "e_u8"],
                                   ["z0", "z1"]], figsize=(11, 10), layout="constrained")
    units = res.meta.get("fmu", {}).get("dof_units") or []
    u8_angle = len(units) >= 8 and units[7] == "rad"
    u8_unit = "mrad" if u8_angle else "mm"
    for col in ("q1", "q2", "u8"):
        tr, es = d[f"true_{col}"], d[f"est_{col}"]
        if col == "u8":
            y_tr, y_es, ylabel = tr * 1e3, es * 1e3, f"u8 [{u8_unit}]"
        else:  # joint angles: change from the start pose, in the unit of the errors
            q0 = tr[0]
            y_tr, y_es = (tr - q0) * MRAD, (es - q0) * MRAD
            ylabel = f"{col} - {col}(0) [mrad]\n({col}(0) = {q0:.4f} rad)"
        a = axs[col]
        a.plot(t, y_tr, lw=1.0, label="true (FMU)")
        a.plot(t, y_es, "--", lw=1.0, label="estimated")
        a.set_ylabel(ylabel)
        if col == "u8":  # a band of oscillation over the whole panel: the legend above it
            headroom(a)
            a.legend(fontsize=8, loc="upper right", ncol=2)
        else:
            a.legend(fontsize=8, loc="best")
        a.grid(alpha=0.3)
        e = axs[f"e_{col}"]
        e.plot(t, (tr - es) * 1e3, color="C3", lw=1.0)
        e.set_ylabel(f"{col} error (true - est.) [{u8_unit if col == 'u8' else 'mrad'}]")
        e.grid(alpha=0.3)
        if not res.ok:
            mark_events(a, res, motion_end=False)
            mark_events(e, res, motion_end=False)
    for k in ("q1", "q2", "e_q1", "e_q2"):
        axs[k].sharex(axs["u8"])
        axs[k].tick_params(labelbottom=False)
    axs["u8"].set_xlabel("t [s]")
    axs["e_u8"].set_xlabel("t [s]")
    axs["e_u8"].sharex(axs["u8"])
    # u8 oscillates at ~50 Hz for the whole second: a solid band at full scale, so two zooms
    t_end = float(t[-1])
    windows = (("A", 0.0, min(U8_ZOOM, t_end)), ("B", max(0.0, t_end - U8_ZOOM), t_end))
    for key, (tag, t0, t1) in zip(("z0", "z1"), windows, strict=True):
        axs["u8"].axvspan(t0, t1, color="0.85", zorder=0)
        axs["u8"].text((t0 + t1) / 2, 0.03, tag, transform=mtransforms.blended_transform_factory(
            axs["u8"].transData, axs["u8"].transAxes), ha="center", fontsize=8)
        m = (t >= t0 - 1e-12) & (t <= t1 + 1e-12)
        z = axs[key]
        z.plot(t[m] * 1e3, d["true_u8"][m] * 1e3, ".-", ms=2.5, lw=1.0, label="true (FMU)")
        z.plot(t[m] * 1e3, d["est_u8"][m] * 1e3, "--", lw=1.0, label="estimated")
        z.set(xlabel="t [ms]", ylabel=f"u8 [{u8_unit}]",
              title=f"zoom {tag}: u8, {t0 * 1e3:.0f}-{t1 * 1e3:.0f} ms (grey band above)")
        z.title.set_fontsize(9)
        headroom(z)
        z.legend(fontsize=8, loc="upper right", ncol=2)
        z.grid(alpha=0.3)
    suptitle(fig, "Observer: true vs estimated (paper Figs. 3-5)", res)
    files["png_states"] = _save(fig, out / f"{name}_states.png")
    # "the likeness holds also for all the other nodal displacements" (paper 3.2): every u_i
    early = t <= 0.1 + 1e-9
    rel_all, rel_early = [], []
    n_u = sum(1 for c in d if c.startswith("true_u") and c[6:].isdigit())
    for i in range(1, n_u + 1):
        tr, es = d[f"true_u{i}"], d[f"est_u{i}"]
        rel_all.append(np.max(np.abs(tr - es)) / max(np.max(np.abs(tr)), 1e-30))
        rel_early.append(np.max(np.abs(tr - es)[early]) / max(np.max(np.abs(tr[early])), 1e-30))
    fig, ax = plt.subplots(figsize=(9, 3.8), layout="constrained")
    x = np.arange(1, n_u + 1)
    ax.bar(x - 0.2, np.array(rel_early) * 100, width=0.4, label="first 0.1 s")
    ax.bar(x + 0.2, np.array(rel_all) * 100, width=0.4, label=f"whole run ({t[-1]:.1f} s)")
    ax.set_xticks(x)
    ax.set(xlabel="elastic DOF i (numbering: docs/model.md)",
           ylabel="max |u_i - u_i^| / max |u_i| [%]")
    suptitle(fig, "Observer error of every nodal displacement, relative to its peak", res)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    files["png_all_dofs"] = _save(fig, out / f"{name}_all_dofs.png")
    return files


def plot_joint(res: RunResult, out: pathlib.Path, name: str) -> dict[str, pathlib.Path]:
    """Fig. 8 (q vs q_D; u1, u18) and Fig. 9 (torques)."""
    d = res.signals()
    t = d["t"]
    files = {}
    fig, axs = plt.subplots(2, 2, figsize=(11, 7), sharex=True, layout="constrained")
    for j, q in enumerate(("q1", "q2")):
        axs[0, j].plot(t, d[f"{q}D"] * DEG, "k--", label=f"{q}D")
        axs[0, j].plot(t, d[f"true_{q}"] * DEG, label=q)
        axs[0, j].set_ylabel(f"{q} [deg]")
        axs[0, j].grid(alpha=0.3)
        axs[1, j].plot(t, (d[f"{q}D"] - d[f"true_{q}"]) * MRAD, color="C3")
        axs[1, j].set_ylabel(f"{q}D - {q} [mrad]")
        axs[1, j].set_xlabel("t [s]")
        axs[1, j].grid(alpha=0.3)
        mark_events(axs[0, j], res)
        mark_events(axs[1, j], res)
        axs[0, j].legend(fontsize=8, loc="best")
        if mark_k2_window(axs[1, j], k2_window(res), stop_time(res)):
            axs[1, j].legend(fontsize=8, loc="best")
    suptitle(fig, "Joint-space tracking (paper Fig. 8a, 10)", res)
    files["png_positions"] = _save(fig, out / f"{name}_positions.png")
    files["png_deformation"] = _plot_deformation(res, out, name, "paper Fig. 8b")
    files["png_torques"] = _torque_plot(res, out, name, "Motor torques (paper Fig. 9)")
    return files


def _plot_deformation(res: RunResult, out: pathlib.Path, name: str, ref: str) -> pathlib.Path:
    d = res.signals()
    t = d["t"]
    fig, axs = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True, layout="constrained")
    for i, u in enumerate(("u1", "u18")):
        axs[i].plot(t, d[f"true_{u}"] * MRAD, label="true (FMU)")
        axs[i].plot(t, d[f"est_{u}"] * MRAD, "--", lw=0.8, label="estimated (observer)")
        axs[i].set_ylabel(f"{u} [mrad]")
        axs[i].grid(alpha=0.3)
        mark_events(axs[i], res)
    axs[1].set_xlabel("t [s]")
    # one legend below the panels (the same two styles in both; the data fills each panel)
    fig.legend(*axs[0].get_legend_handles_labels(), loc="outside lower center", ncol=2,
               fontsize=8, frameon=False)
    suptitle(fig, f"Strain-gauge rotations u1, u18 ({ref})", res)
    return _save(fig, out / f"{name}_deformation.png")


def _path_frame(res: RunResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Start point, unit direction and unit left normal of the desired straight segment [m]
    (from the settings, so a run stopped early keeps the frame of its whole path)."""
    s = res.settings
    p0, p1 = np.array([s.C0_x, s.C0_y]), np.array([s.Cf_x, s.Cf_y])
    u = p1 - p0
    n = float(np.linalg.norm(u))
    u = u / n if n > 0 else np.array([1.0, 0.0])
    return p0, u, np.array([-u[1], u[0]])


def _group_close(points: np.ndarray, tol: float) -> list[list[int]]:
    """Indices of ``points`` (n, 2) grouped so that each group lies within ``tol`` of its
    first member (for one label per group instead of labels printed over each other)."""
    groups: list[list[int]] = []
    for i, p in enumerate(points):
        for g in groups:
            if np.linalg.norm(p - points[g[0]]) < tol:
                g.append(i)
                break
        else:
            groups.append([i])
    return groups


def _times(ts: list[float]) -> str:
    return "t = " + ", ".join(f"{x:.2f}" for x in ts) + " s"


def plot_path(res: RunResult, out: pathlib.Path, name: str) -> pathlib.Path:
    """Fig. 17: the mechanism at three instants with the desired and actual paths, and the path
    in the segment's frame with the deviation magnified (sub-mm against a 0.5 m motion)."""
    d = res.signals()
    t = d["t"]
    fig, (ax, dev) = plt.subplots(2, 1, figsize=(8, 8.5), height_ratios=(2.2, 1),
                                  layout="constrained")
    ax.plot(d["xCD"] * MM, d["yCD"] * MM, "k--", lw=1.0, label="desired C_D", zorder=3)
    ax.plot(d["xC"] * MM, d["yC"] * MM, lw=1.4, label="C (FMU, elastic)", zorder=4)
    poses = [0, len(t) // 2, len(t) - 1]
    shades = ("0.7", "0.5", "0.3")
    try:
        from fmu_build.model.kinematics import joint_positions

        tips = []
        for n, (k, grey) in enumerate(zip(poses, shades, strict=True)):
            jp = joint_positions(np.array([d["true_q1"][k], d["true_q2"][k]]))
            pts = np.array([jp[p] for p in "ABCDE"]) * MM
            tips.append(pts[2])
            ax.plot(pts[:, 0], pts[:, 1], "o-", color=grey, lw=1, ms=3, zorder=2,
                    label="mechanism (rigid links) at the marked t" if n == 0 else None)
            if n == 0:
                for p, (x, y) in zip("ABCDE", pts, strict=True):
                    if p in "AE":
                        ax.annotate(f"{p} (motor)", (x, y), xytext=(0, -12),
                                    textcoords="offset points", ha="center", fontsize=7,
                                    color="0.3")
        for g in _group_close(np.array(tips), 40.0):
            ax.annotate(_times([t[poses[i]] for i in g]), tips[g[0]], xytext=(0, 8),
                        textcoords="offset points", ha="center", fontsize=8, color="0.2")
    except Exception:  # a failed run may end at an unassemblable pose
        pass
    if not res.ok:
        ax.plot(d["xC"][-1] * MM, d["yC"][-1] * MM, "x", color=STOP_COLOR, ms=9, mew=2,
                zorder=5, label=f"C where the run stopped ({stop_time(res):.3f} s)")
    ax.set_aspect("equal")
    ax.set(xlabel="x [mm]", ylabel="y [mm]",
           title="the mechanism and the end-effector path, drawn to scale")
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo - 0.25 * (hi - lo), hi + 0.05 * (hi - lo))  # room for the legend below
    ax.legend(fontsize=8, loc="lower center")
    ax.grid(alpha=0.3)
    # the same paths in the segment's frame: along (mm) vs perpendicular deviation (magnified)
    p0, u, nrm = _path_frame(res)
    cd = np.stack([d["xCD"], d["yCD"]], axis=1) - p0
    c = np.stack([d["xC"], d["yC"]], axis=1) - p0
    along, across = c @ u * MM, c @ nrm * MM
    dev.plot(cd @ u * MM, cd @ nrm * MM, "k--", lw=1.0, label="desired C_D")
    dev.plot(along, across, lw=1.2, label="C (FMU, elastic)")
    for k, grey in zip(poses, shades, strict=True):
        dev.plot(along[k], across[k], "o", color=grey, ms=5, mec="k", mew=0.5)
    span = max(float(np.ptp(along)), 1e-9)
    for g in _group_close(np.stack([along[poses], across[poses] * 0.0], axis=1), 0.05 * span):
        dev.annotate(_times([t[poses[i]] for i in g]), (along[poses[g[0]]],
                     across[poses[g[0]]]), xytext=(4, 6), textcoords="offset points",
                     fontsize=7, color="0.2",
                     bbox={"fc": "white", "ec": "none", "alpha": 0.7, "pad": 0.5})
    if not res.ok:
        dev.plot(along[-1], across[-1], "x", color=STOP_COLOR, ms=9, mew=2, zorder=5,
                 label=f"stopped at {stop_time(res):.3f} s")
    dev.set(xlabel="distance along the desired segment [mm]",
            ylabel="deviation across it [mm]\n(+: left of the motion)",
            title="the same paths with the deviation across the segment magnified "
                  "(different axis scales)")
    dev.title.set_fontsize(9)
    dev.legend(fontsize=8, loc="best")
    dev.grid(alpha=0.3)
    suptitle(fig, "End-effector path (paper Fig. 17)", res)
    return _save(fig, out / f"{name}_path.png")


def plot_cartesian(res: RunResult, out: pathlib.Path, name: str) -> dict[str, pathlib.Path]:
    """Fig. 17 (path), 18 (joint pos/vel/acc), 20 (u1, u18), 21 (end-effector error)."""
    d = res.signals()
    t = d["t"]
    files = {"png_path": plot_path(res, out, name)}
    fig, axs = plt.subplots(3, 2, figsize=(11, 8.5), sharex=True, layout="constrained")
    qd_true = {q: d[f"true_qd{j + 1}"] for j, q in enumerate(("q1", "q2"))}
    for j, q in enumerate(("q1", "q2")):
        acc = np.gradient(qd_true[q], t) if t.size > 2 else np.zeros_like(t)
        rows = ((d[f"{q}D"] * DEG, d[f"true_{q}"] * DEG, "deg"),
                (d[f"qd{j + 1}D"] * DEG, qd_true[q] * DEG, "deg/s"),
                (d[f"qdd{j + 1}D"] * DEG, acc * DEG, "deg/s^2"))
        for i, (ref, act, unit) in enumerate(rows):
            a = axs[i, j]
            a.plot(t, ref, "k--", label="planned")
            a.plot(t, act, lw=0.9, color="C0", label="actual")
            lim, clipped = robust_limits([ref], [act])
            a.set_ylim(*lim)
            a.set_ylabel(f"{['', 'd/dt ', 'd2/dt2 '][i]}{q} [{unit}]")
            a.grid(alpha=0.3)
            mark_events(a, res)
            if clipped:
                n = mark_clipped(a, t, act, lim, "C0", label=None)
                (h,) = a.plot([], [], "^", color="C0", ms=4, ls="none",
                              label=f"actual beyond the axis\n({n} sample{'s' if n > 1 else ''}, "
                                    "clipped)")
                a.legend(handles=[h], fontsize=7, loc="best")
            elif i == 0:
                a.legend(fontsize=8, loc="best")
        axs[2, j].set_xlabel("t [s]")
    suptitle(fig, "Planned and actual joint motion (paper Fig. 18, 24); actual acceleration "
             "= finite difference of the crank velocity", res)
    files["png_joints"] = _save(fig, out / f"{name}_joints.png")
    files["png_deformation"] = _plot_deformation(res, out, name, "paper Fig. 20")
    fig, ax = plt.subplots(figsize=(8, 3.8), layout="constrained")
    ax.plot(t, d["ee_error"] * MM, label="||C - C_D|| (tracking)")
    ax.plot(t, d["path_error"] * MM, label="distance to the segment (path)")
    ax.axhline(0.6, color="k", ls=":", lw=0.8, label="paper: 0.6 mm")
    mark_events(ax, res)
    ax.set(xlabel="t [s]", ylabel="error [mm]")
    suptitle(fig, "End-effector error (paper Fig. 21)", res)
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    files["png_ee_error"] = _save(fig, out / f"{name}_ee_error.png")
    return files


def plot_run(res: RunResult, out: pathlib.Path, name: str) -> dict[str, pathlib.Path]:
    """The plots of ``res``'s scenario; returns kind -> path."""
    sc = res.settings.scenario
    if sc == "observer":
        return plot_observer(res, out, name)
    if sc == "joint":
        return plot_joint(res, out, name)
    return plot_cartesian(res, out, name)


def plot_lookahead(with_la: RunResult, without: RunResult, path: pathlib.Path) -> pathlib.Path:
    """Fig. 10: q1 and q2 tracking with and without reference lookahead; the title says what
    shaped the runs (the run with lookahead's settings; the other differs in ``lookahead``)."""
    fig, axs = plt.subplots(2, 2, figsize=(11, 7), sharex=True, layout="constrained")
    for j, q in enumerate(("q1", "q2")):
        for res, label, style in ((with_la, "lookahead", "-"), (without, "no lookahead", "-.")):
            d = res.signals()
            axs[0, j].plot(d["t"], d[f"true_{q}"] * DEG, style, label=label)
            axs[1, j].plot(d["t"], (d[f"{q}D"] - d[f"true_{q}"]) * MRAD, style, label=label)
        d = with_la.signals()
        axs[0, j].plot(d["t"], d[f"{q}D"] * DEG, "k--", lw=0.8, label=f"{q}D")
        axs[0, j].set_ylabel(f"{q} [deg]")
        axs[1, j].set_ylabel(f"{q}D - {q} [mrad]")
        axs[1, j].set_xlabel("t [s]")
        mark_k2_window(axs[1, j], k2_window(with_la),
                       max(stop_time(with_la), stop_time(without)))
        for a in axs[:, j]:
            mark_events(a, with_la)
            a.grid(alpha=0.3)
            a.legend(fontsize=8, loc="best")
    w = title_width(fig)
    lines = ["Reference tracking with and without lookahead (paper Fig. 10)",
             textwrap.fill(f"{settings_text(with_la)}; compared with the same run with "
                           "lookahead=false", width=w, break_on_hyphens=False,
                           break_long_words=False)]
    for res, label in ((with_la, "with lookahead"), (without, "without lookahead")):
        if not res.ok:
            lines.append(failure_text(res, w, max_lines=2).replace("RUN FAILED",
                                                                   f"RUN {label} FAILED", 1))
    ok = with_la.ok and without.ok
    fig.suptitle("\n".join(lines), fontsize=TITLE_SIZE, color="k" if ok else STOP_COLOR)
    return _save(fig, path)
