"""Plot logic that can be checked without running the loop: number and failure formatting,
event marks, robust axis limits, integer horizon ticks, distinct series styles, and the
"bounded but growing" rule of the study tables, on synthetic signals."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from cosim.master import RunResult  # noqa: E402
from cosim.plots import (  # noqa: E402
    failure_text,
    format_numbers,
    mark_clipped,
    mark_events,
    robust_limits,
    settings_text,
    suptitle,
)
from cosim.runner import RunRecord, RunSpec  # noqa: E402
from cosim.settings import Settings, make_settings  # noqa: E402
from cosim.studies.common import (  # noqa: E402
    envelope_growth,
    growth,
    motion_end_of,
    series_styles,
    status_cell,
)

FMU_LOG = ("FMU doStep at t = 0.9110 s returned fmi2Discard: integration failed between "
           "t = 0.9110000000000007 and 0.9120000000000007: an elastic displacement exceeds 1 m "
           "or 1 rad at t + 0 (h = 0.00025), status 2")


def _result(scenario: str, status: str = "ok", t_end: float = 1.0,
            message: str = "") -> RunResult:
    s = make_settings({"scenario": scenario}, check_fmu=False)
    t = np.arange(0.0, t_end + 1e-9, 1e-3)
    data = np.stack([t, np.sin(2 * np.pi * 5 * t)], axis=1)
    return RunResult(s, status, None if status == "ok" else "fmu", message, ["t", "y"], data,
                     {}, {"motion_end": 0.5})


def test_format_numbers_shortens_float_noise_only() -> None:
    out = format_numbers(FMU_LOG)
    assert "0.9110000000000007" not in out and "between t = 0.911 and 0.912:" in out
    assert "t = 0.9110 s" not in out and "t = 0.911 s" in out  # same value, shorter
    # integers, short decimals and exponents are left as they are
    assert "1 m or 1 rad" in out and "h = 0.00025" in out and "status 2" in out
    assert format_numbers("std 1e-05 rad, rho 1.0093") == "std 1e-05 rad, rho 1.0093"
    assert format_numbers("-2.5000000001, 0.30000000000000004") == "-2.5, 0.3"
    assert format_numbers("x = 12.3456789") == "x = 12.3456789"  # real digits are kept


def test_failure_text_is_wrapped_to_the_figure_and_states_the_stop_time() -> None:
    res = _result("joint", "failed", 0.9110000000000007, FMU_LOG * 3)
    txt = failure_text(res, width=80, max_lines=3)
    lines = txt.splitlines()
    assert len(lines) <= 3 and all(len(ln) <= 80 for ln in lines)
    assert lines[0].startswith("RUN FAILED (fmu) at t = 0.911 s:")
    assert lines[-1].endswith("(full message in the run's JSON)")  # cut, and says where it is
    assert "0.9110000000000007" not in txt


def test_observer_title_shows_no_mpc_settings() -> None:
    obs, joint = settings_text(_result("observer")), settings_text(_result("joint"))
    assert "open loop" in obs and "Hp=" not in obs and "lookahead" not in obs
    assert "closed loop (observer + MPC)" in joint and "the paper's configuration" in joint


def test_failed_run_marks_stop_and_motion_end_with_labels() -> None:
    res = _result("joint", "failed", 0.911, FMU_LOG)
    fig, ax = plt.subplots(figsize=(8, 3), layout="constrained")
    ax.plot(res.data[:, 0], res.data[:, 1])
    mark_events(ax, res)
    suptitle(fig, "Motor torques", res)
    texts = [t.get_text() for t in ax.texts]
    assert any(t.startswith("end of motion (0.5 s)") for t in texts)
    assert any(t == "stopped: fmu at 0.911 s" for t in texts)
    vlines = [ln for ln in ax.lines if ln.get_transform() != ax.transData]
    assert sorted(float(ln.get_xdata()[0]) for ln in vlines) == pytest.approx([0.5, 0.911])
    title = fig._suptitle.get_text()
    assert "RUN FAILED (fmu) at t = 0.911 s" in title and "0.9110000000000007" not in title
    fig.canvas.draw()  # the wrapped title fits the figure's width
    bb = fig._suptitle.get_window_extent()
    assert bb.x0 >= 0 and bb.x1 <= fig.bbox.x1
    plt.close(fig)


def test_motion_end_is_marked_only_before_a_stop() -> None:
    res = _result("joint", "failed", 0.3, "stopped")  # stopped before the motion ended
    fig, ax = plt.subplots()
    mark_events(ax, res)
    assert [t.get_text() for t in ax.texts] == ["stopped: fmu at 0.300 s"]
    plt.close(fig)


def test_robust_limits_ignore_isolated_spikes_but_keep_the_planned_signal() -> None:
    t = np.linspace(0.0, 1.2, 1201)
    planned = 5.0 * np.sin(2 * np.pi * t)
    actual = planned + 0.2 * np.sin(2 * np.pi * 40 * t)
    spiky = actual.copy()
    spiky[:6] = [60.0, -70.0, 40.0, -30.0, 20.0, -15.0]  # finite-difference start-up spikes
    (lo, hi), clipped = robust_limits([planned], [spiky])
    assert clipped and -7.0 < lo < -5.0 and 5.0 < hi < 7.0
    fig, ax = plt.subplots()
    assert mark_clipped(ax, t, spiky, (lo, hi), "C0") == 6
    plt.close(fig)
    (lo, hi), clipped = robust_limits([planned], [actual])  # no outliers: everything shown
    assert not clipped and lo <= actual.min() and hi >= actual.max()
    (lo, hi), _ = robust_limits([10.0 * planned], [spiky])  # the planned is never cut
    assert lo <= -50.0 and hi >= 50.0


def test_horizon_map_has_integer_ticks() -> None:
    from cosim.studies.joint_studies import _map_panel

    cells = {(3, 1): 2.0, (6, 3): 5.0, (4, 2): math.nan}
    fig, ax = plt.subplots()
    _map_panel(fig, ax, cells, set(cells), "k1", "k1 [mrad]", True, True)
    fig.canvas.draw()
    for axis, (a, b) in ((ax.get_xticks(), ax.get_xlim()), (ax.get_yticks(), ax.get_ylim())):
        shown = [v for v in axis if a - 1e-9 <= v <= b + 1e-9]
        assert len(shown) >= 2 and all(float(v).is_integer() for v in shown), shown
    plt.close(fig)


def test_series_styles_are_distinct_for_few_values() -> None:
    st = series_styles(5, linestyles=False)
    assert len({tuple(np.round(s["color"], 3)) for s in st}) == 5
    many = series_styles(16)
    assert len(many) == 16 and many[0]["color"] != many[-1]["color"]


# ------------------------------------------------------------------ bounded but growing
T = np.arange(0.0, 1.0 + 1e-9, 1e-3)  # a joint test: the reference stops moving at 0.5 s


def _osc(envelope: np.ndarray) -> np.ndarray:
    return envelope * np.sin(2 * np.pi * 50.0 * T)  # whole cycles in every 0.1 s window


def _record(u1: np.ndarray, status: str = "ok") -> RunRecord:
    q1D = np.minimum(T, 0.5)
    zero = np.zeros_like(T)
    sig = {"t": T, "q1D": q1D, "q2D": zero, "true_q1": q1D, "true_q2": zero,
           "true_u1": u1, "true_u18": zero}
    s = make_settings({"scenario": "joint"}, check_fmu=False)
    return RunRecord(RunSpec("synthetic", s, {}), "key", status, None, "", float(T[-1]), {},
                     sig, {}, False)


def test_envelope_growth_of_growing_decaying_and_steady_oscillations() -> None:
    me = motion_end_of(T, np.minimum(T, 0.5), np.zeros_like(T))
    assert me == pytest.approx(0.5)
    tau = 0.14  # e-folding time [s]: a frozen loop with rho = 1.007 at Ts = 1 ms
    g = envelope_growth(T, _osc(np.exp(T / tau)), me)
    assert g == pytest.approx(math.exp(0.2 / tau), rel=0.05)  # 0.2 s windows
    assert envelope_growth(T, _osc(np.exp(-T / tau)), me) < 1.0
    assert envelope_growth(T, _osc(np.ones_like(T)), me) == pytest.approx(1.0, abs=0.01)
    # a straight line's test: 0.2 s after the motion, so the windows are its two halves
    t = np.arange(0.0, 1.2 + 1e-9, 1e-3)
    y = np.where(t > 1.1, 3.0, 1.0) * np.sin(2 * np.pi * 50.0 * t)
    y[t < 1.0] = 100.0  # the motion itself never enters the windows
    assert envelope_growth(t, y, 1.0) == pytest.approx(3.0, rel=0.01)


def test_a_burst_of_a_few_cycles_is_not_growth() -> None:
    """Under torque noise a window's peak is set by a few cycles: a steady vibration with one
    burst of 3 cycles at twice its amplitude in the last window has a peak ratio of 2 but is
    not growing; the rms ratio stays near 1 (3 of the window's 10 cycles, rms x sqrt(1.9))."""
    env = np.ones_like(T)
    env[(T > 0.90) & (T <= 0.96)] = 2.0   # 3 cycles at 50 Hz
    y = _osc(env)
    assert envelope_growth(T, y, 0.5) == pytest.approx(np.sqrt((7 + 3 * 4) / 10), rel=0.01)
    assert growth(_record(0.02 * y)) is None


def test_growing_run_is_bounded_but_growing_and_others_are_not() -> None:
    grow = _record(0.02 * _osc(np.exp((T - 1.0) / 0.14)))
    g = growth(grow)
    assert g is not None and g[0] == "u1" and g[1] > 3.0
    assert status_cell(grow).startswith("*bounded but growing* (u1 x4")
    decay = _record(0.02 * _osc(np.exp(-T / 0.1)))
    assert growth(decay) is None and status_cell(decay) == "ok"
    # growing but negligible against the run's peak (a residual well below the transient)
    tiny = 0.02 * _osc(np.exp(-T / 0.05)) + 1e-6 * _osc(np.exp(T / 0.14))
    assert growth(_record(tiny)) is None
    failed = _record(0.02 * _osc(np.exp((T - 1.0) / 0.14)), status="failed")
    assert growth(failed) is None and status_cell(failed).startswith("**")


# ------------------------------------------------------------- the figures of short runs
EVENT_PREFIXES = ("end of motion", "stopped:")


@pytest.fixture(scope="module")
def short_runs() -> dict[str, RunResult]:
    """Short real runs of each scenario, with the motion ending and the k2 window inside them,
    and the joint run cut at 0.1 s as a failed run (stopped inside its k2 window)."""
    from cosim.master import run

    joint = run(make_settings({"scenario": "joint", "duration": 0.12, "dq1_deg": 5.0,
                               "dq2_deg": 3.0, "ramp_time": 0.06, "k2_start": 0.08,
                               "k2_end": 0.12}))
    cut = joint.data[joint.data[:, 0] <= 0.1 + 1e-9]
    failed = RunResult(joint.settings, "failed", "diverged", "closed loop diverged at "
                       "t = 0.1 s (cut by the test)", joint.columns, cut, joint.merit,
                       joint.meta, joint.layout)
    return {
        "joint": joint, "joint_failed": failed,
        "cartesian": run(make_settings({"scenario": "cartesian", "T": 0.3, "duration": 0.35,
                                        "Cf_x": 0.0, "k2_start": 0.25, "k2_end": 0.35})),
        "observer": run(make_settings({"scenario": "observer", "duration": 0.06})),
    }


def _figures(monkeypatch, make) -> list[plt.Figure]:
    """The figures ``make()`` saves, drawn and kept open (cosim.plots._save replaced)."""
    import cosim.plots as plots

    figs: list[plt.Figure] = []

    def keep(fig: plt.Figure, path):
        fig.canvas.draw()
        figs.append(fig)
        return path

    monkeypatch.setattr(plots, "_save", keep)
    make()
    return figs


def _same(line, y: np.ndarray) -> bool:
    yd = np.asarray(line.get_ydata(), dtype=float)
    return yd.shape == y.shape and bool(np.allclose(yd, y, equal_nan=True))


def _run_figures(monkeypatch, tmp_path, res: RunResult) -> list[plt.Figure]:
    from cosim.plots import plot_run

    return _figures(monkeypatch, lambda: plot_run(res, tmp_path, "r"))


@pytest.mark.slow
def test_torques_are_drawn_as_held_steps_in_every_figure(short_runs, monkeypatch,
                                                         tmp_path) -> None:
    assert all(r.ok for n, r in short_runs.items() if n != "joint_failed")
    for name, res in short_runs.items():
        d = res.signals()
        found = 0
        for fig in _run_figures(monkeypatch, tmp_path, res):
            for ax in fig.axes:
                for ln in ax.lines:
                    if _same(ln, d["tau1"]) or _same(ln, d["tau2"]):
                        assert ln.get_drawstyle() == "steps-post", (name, ln.get_label())
                        found += 1
            plt.close(fig)
        # tau1 and tau2 in the torque figure (the straight line's figures show no torque)
        assert found == (0 if res.settings.scenario == "cartesian" else 2), name


def _k2_spans(ax) -> list:
    return [p for p in ax.patches if str(p.get_label()).startswith("k2 window")]


def _joint_error_axes(fig, d: dict[str, np.ndarray]) -> list:
    from cosim.units import MRAD

    errs = [(d[f"{q}D"] - d[f"true_{q}"]) * MRAD for q in ("q1", "q2")]
    return [ax for ax in fig.axes if any(_same(ln, e) for ln in ax.lines for e in errs)]


@pytest.mark.slow
def test_the_k2_window_is_shaded_on_every_joint_error_panel(short_runs, monkeypatch,
                                                            tmp_path) -> None:
    from cosim.plots import plot_lookahead

    for name in ("joint", "joint_failed"):
        res = short_runs[name]
        s, d = res.settings, res.signals()
        figs = _run_figures(monkeypatch, tmp_path, res)
        figs += _figures(monkeypatch, lambda r=res: plot_lookahead(r, r, tmp_path / "c.png"))
        panels = [ax for fig in figs for ax in _joint_error_axes(fig, d)]
        assert len(panels) == 4  # two in the positions figure, two in the comparison
        t_end = float(d["t"][-1])
        for ax in panels:
            (span,) = _k2_spans(ax)
            x0, x1 = span.get_x(), span.get_x() + span.get_width()  # data x (a Rectangle)
            assert x0 == pytest.approx(s.k2_start)
            assert x1 == pytest.approx(min(s.k2_end, t_end))
            assert ax.get_xlim()[1] < s.k2_end + 0.05 * t_end or t_end >= s.k2_end
            assert any(t.get_text().startswith("k2 window") for t in ax.get_legend().texts)
        for fig in figs:
            plt.close(fig)


def _overlap(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


@pytest.mark.slow
def test_event_labels_cover_no_curve_legend_title_or_other_label(short_runs, monkeypatch,
                                                                 tmp_path) -> None:
    """Each "end of motion" / "stopped" label lies outside every axes (curves are clipped to
    their axes) and overlaps no legend, title or other label of its figure."""
    from cosim.plots import plot_lookahead

    n = 0
    for res in short_runs.values():
        figs = _run_figures(monkeypatch, tmp_path, res)
        if res.settings.scenario == "joint":
            figs += _figures(monkeypatch, lambda r=res: plot_lookahead(r, r, tmp_path / "c.png"))
        for fig in figs:
            r = fig.canvas.get_renderer()
            labels = [t for ax in fig.axes for t in ax.texts
                      if t.get_text().startswith(EVENT_PREFIXES)]
            legends = [ax.get_legend() for ax in fig.axes if ax.get_legend()] + fig.legends
            others = [fig._suptitle] + [ax.title for ax in fig.axes if ax.get_title()]
            for i, lab in enumerate(labels):
                bb = lab.get_window_extent(r)
                for ax in fig.axes:
                    assert not _overlap(bb, ax.get_window_extent(r)), lab.get_text()
                for other in legends + others:
                    assert not _overlap(bb, other.get_window_extent(r)), lab.get_text()
                for lab2 in labels[i + 1:]:
                    assert not _overlap(bb, lab2.get_window_extent(r)), lab.get_text()
                assert fig.bbox.x0 <= bb.x0 and bb.x1 <= fig.bbox.x1
                n += 1
            plt.close(fig)
    assert n >= 20  # every time axis of the closed-loop figures, and the failed run's stops


def test_the_lookahead_comparison_is_titled_with_its_settings(short_runs, monkeypatch,
                                                              tmp_path) -> None:
    from cosim.plots import plot_lookahead

    res = short_runs["joint"]
    (fig,) = _figures(monkeypatch, lambda: plot_lookahead(res, res, tmp_path / "c.png"))
    title = " ".join(fig._suptitle.get_text().split())
    assert ("settings that differ from the paper's: duration=0.12, dq1_deg=5, dq2_deg=3, "
            "ramp_time=0.06, k2_start=0.08, k2_end=0.12") in title
    assert "lookahead=false" in title
    plt.close(fig)


def _tagged(u1_scale: float, **tags: object) -> RunRecord:
    r = _record(u1_scale * _osc(np.exp(-T / 0.1)))
    r.signals["true_q1"] = r.signals["q1D"] - 1e-3 * _osc(np.exp(-T / 0.2))  # a joint error
    return RunRecord(RunSpec("synthetic", r.spec.settings, tags), "key", "ok", None, "",
                     r.t_end, {}, r.signals, {}, False)


def test_study_figures_of_the_joint_error_shade_the_k2_window(monkeypatch, tmp_path) -> None:
    """The lookahead study's and the horizon studies' joint-error panels shade the k2 window
    of their runs' settings; the panels of u1, u18 do not."""
    import cosim.studies.joint_studies as js

    figs: list[plt.Figure] = []

    def keep(fig: plt.Figure, path):
        figs.append(fig)
        return path

    monkeypatch.setattr(js, "save", keep)
    js.lookahead_render([_tagged(0.01, config="fixed", lookahead=la) for la in (True, False)],
                        tmp_path, "reduced")
    js._horizon_figure([_tagged(0.01 * hc, config="fixed", Hc=hc) for hc in (1, 5)], "Hc",
                       tmp_path / "h.png", "Hp=10")
    look, horizon = figs
    s = Settings()
    for ax in (*look.axes, horizon.axes[0]):
        (span,) = [p for p in ax.patches if str(p.get_label()).startswith("k2 window")]
        assert (span.get_x(), span.get_x() + span.get_width()) == pytest.approx(
            (s.k2_start, s.k2_end))
        assert "k2 window (0.9-1 s)" in [t.get_text() for t in ax.get_legend().texts]
    for ax in horizon.axes[1:]:
        assert not ax.patches  # u1, u18: no k2 there
    for fig in figs:
        plt.close(fig)
