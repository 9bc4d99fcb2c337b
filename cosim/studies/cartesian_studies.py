"""Operational-space studies (paper section 6): motion time, deformation weights, time-law
order. All use the ``cartesian`` scenario (C along (-0.1, 0.46) -> (0.4, 0.46) m, test T + 0.2 s);
end-effector error e = ||C - C_D|| [m] (C with the elastic displacement), u1 in rad."""

from __future__ import annotations

import math
import pathlib

import numpy as np

from cosim.runner import RunRecord, RunSpec
from cosim.studies.common import (
    CONFIGS,
    Study,
    StudyResult,
    by_tag,
    configs_for,
    figure,
    markdown_table,
    num,
    plot_signal,
    save,
    settings,
    status_cell,
)
from cosim.units import MM, MRAD


def _cfgs(records: list[RunRecord]) -> list[str]:
    return sorted({r.spec.tags["config"] for r in records}, key=list(CONFIGS).index)


def _row(r: RunRecord, key: str) -> list[str]:
    return [r.spec.tags["config"], str(r.spec.tags[key]), status_cell(r),
            num(r.value("ee_error_max"), MM), num(r.value("ee_error_t_max"), 1.0, 3),
            num(r.value("ee_error_rms"), MM),
            num(r.value("path_error_max"), MM), num(r.value("k1"), MRAD),
            num(r.value("peak_u1"), MRAD), num(r.value("peak_u18"), MRAD),
            num(r.value("residual_rms_u1"), 1e6)]


HEADER = ["max e [mm]", "t of max e [s]", "RMS e [mm]", "max path err. [mm]", "k1 [mrad]",
          "peak|u1| [mrad]", "peak|u18| [mrad]", "resid. RMS u1 [µrad]"]


def _data(r: RunRecord, key: str) -> dict:
    return {"config": r.spec.tags["config"], key: r.spec.tags[key], "ok": r.ok,
            **{k: r.value(k) for k in ("ee_error_max", "ee_error_t_max", "ee_error_rms",
                                       "path_error_max", "k1",
                                       "peak_u1", "peak_u18", "residual_rms_u1")}}


def _monotone(vals: list[float], increasing: bool) -> bool:
    v = [x for x in vals if math.isfinite(x)]
    if len(v) < 2 or len(v) < len(vals):
        return False
    return all((b > a) if increasing else (b < a) for a, b in zip(v[:-1], v[1:], strict=True))


# ---------------------------------------------------------------------------- motion time T
def duration_specs(size: str) -> list[RunSpec]:
    """T = 1, 0.8, 0.6, 0.5 s (reduced: 1 and 0.5 s)."""
    Ts = (1.0, 0.8, 0.6, 0.5) if size == "full" else (1.0, 0.5)
    return [RunSpec(f"{c}/T={T}", settings(c, scenario="cartesian", T=T), {"config": c, "T": T})
            for c in configs_for(size) for T in Ts]


def duration_render(records: list[RunRecord], fig_dir: pathlib.Path,
                    size: str) -> StudyResult:
    """Fig. 21 analogue: e(t) against t/T for each T."""
    cfgs = _cfgs(records)
    fig, ax = figure(1, len(cfgs), w=11.0, h=3.6)
    rows, data = [], []
    for i, c in enumerate(cfgs):
        for r in sorted(by_tag(records, config=c), key=lambda r: -r.spec.tags["T"]):
            T = r.spec.tags["T"]
            rr = r
            s = rr.signals
            ax[0, i].plot(s["t"] / T, MM * s["ee_error"], label=f"T = {T} s" +
                          ("" if r.ok else " (diverged)"))
            rows.append(_row(r, "T"))
            data.append(_data(r, "T"))
        ax[0, i].set_title(f"end-effector error e [mm], {c} design", fontsize=9)
        ax[0, i].set_xlabel("t / T")
        ax[0, i].grid(alpha=0.3)
        ax[0, i].legend(fontsize=8)
    path = save(fig, fig_dir / "study_cartesian_duration.png")
    table = markdown_table(["config", "T [s]", "status"] + HEADER, rows)
    parts = []
    for c in cfgs:
        d = sorted((x for x in data if x["config"] == c), key=lambda x: -x["T"])
        e = [x["ee_error_max"] for x in d]
        mono = _monotone(e, increasing=True)
        parts.append(f"{c}: max e " + ", ".join(f"{num(x['ee_error_max'], MM)} mm at T = "
                                                 f"{x['T']} s" for x in d)
                     + (" (grows as T shrinks: agrees)" if mono else " (not monotone)"))
    one_s = [x for x in data if x["T"] == 1.0 and x["config"] == "fixed"]
    below = one_s and math.isfinite(one_s[0]["ee_error_max"]) and one_s[0]["ee_error_max"] < 6e-4
    ours = ("We find " + "; ".join(parts) + ". At T = 1 s the paper's configuration gives "
            f"{num(one_s[0]['ee_error_max'] if one_s else math.nan, MM)} mm "
            f"({'below' if below else 'at or above'} the paper's 0.6 mm); a shorter T raises "
            "the velocities and accelerations (∝ 1/T, 1/T²) that the linear MPC, tuned to damp "
            "vibration, follows with a lag.")
    return StudyResult(
        "cartesian-duration", "Straight line in a shorter time T (paper 6, Fig. 21)", path,
        table, data,
        "The paper finds the end-effector error below 0.6 mm for T = 1 s, largest mid-path, and "
        "growing when the task is executed in a shorter time because the MPC delays the faster "
        "path more.", ours, [f"Figure: panels = configuration ({', '.join(cfgs)}); 3rd-order "
                              "time law."])


# ---------------------------------------------------------------------- deformation weights
FACTORS = (1.0, 2.0, 5.0, 10.0)


def weights_specs(size: str) -> list[RunSpec]:
    """w_u1, w_u18 times 1, 2, 5, 10 (reduced: 1 and 10); T = 1 s."""
    fs = FACTORS if size == "full" else (1.0, 10.0)
    return [RunSpec(f"{c}/x{f:g}", settings(c, scenario="cartesian", w_u1=3000.0 * f,
                                            w_u18=2000.0 * f), {"config": c, "factor": f})
            for c in configs_for(size) for f in fs]


def weights_render(records: list[RunRecord], fig_dir: pathlib.Path, size: str) -> StudyResult:
    """Fig. 22 analogue: e(t), u1(t) and the trade-off max e vs peak |u1|."""
    cfgs = _cfgs(records)
    fig, ax = figure(len(cfgs), 3, w=13.0, h=3.0)
    rows, data = [], []
    for i, c in enumerate(cfgs):
        rs = sorted(by_tag(records, config=c), key=lambda r: r.spec.tags["factor"])
        for r in rs:
            f = r.spec.tags["factor"]
            plot_signal(ax[i, 0], r, MM * r.signals["ee_error"], f"x{f:g}")
            plot_signal(ax[i, 1], r, MRAD * r.signals["true_u1"], f"x{f:g}", lw=0.8)
            rows.append(_row(r, "factor"))
            data.append(_data(r, "factor"))
        d = [x for x in data if x["config"] == c]
        ax[i, 2].plot([MRAD * x["peak_u1"] for x in d], [MM * x["ee_error_max"] for x in d],
                      "o-")
        for x in d:
            ax[i, 2].annotate(f"x{x['factor']:g}", (MRAD * x["peak_u1"], MM * x["ee_error_max"]),
                              fontsize=8)
        for j, name in enumerate(("e [mm]", "u1 [mrad]")):
            ax[i, j].set_title(f"{name}, {c} design", fontsize=9)
            ax[i, j].set_xlabel("t [s]")
            ax[i, j].legend(fontsize=7)
            ax[i, j].grid(alpha=0.3)
        ax[i, 2].set_xlabel("peak |u1| [mrad]")
        ax[i, 2].set_ylabel("max e [mm]")
        ax[i, 2].set_title(f"trade-off, {c} design", fontsize=9)
        ax[i, 2].grid(alpha=0.3)
    path = save(fig, fig_dir / "study_deformation_weights.png")
    table = markdown_table(["config", "weight factor", "status"] + HEADER, rows)
    parts = []
    acc_all, peak_all = True, True
    for c in cfgs:
        d = sorted((x for x in data if x["config"] == c), key=lambda x: x["factor"])
        lo, hi = d[0], d[-1]
        acc = _monotone([x["ee_error_max"] for x in d], increasing=True)
        peak = hi["peak_u1"] < lo["peak_u1"]
        acc_all &= acc
        peak_all &= peak
        parts.append(f"{c}: x{lo['factor']:g} -> x{hi['factor']:g} moves max e "
                     f"{num(lo['ee_error_max'], MM)} -> {num(hi['ee_error_max'], MM)} mm "
                     f"({'rising at every step' if acc else 'not monotone'}), k1 "
                     f"{num(lo['k1'], MRAD)} -> {num(hi['k1'], MRAD)} mrad and peak|u1| "
                     f"{num(lo['peak_u1'], MRAD)} -> {num(hi['peak_u1'], MRAD)} mrad")
    verdict = ("The accuracy loss agrees with the paper" if acc_all else
               "The accuracy trend differs from the paper")
    peak_txt = ("and the vibration peak falls" if peak_all else
                "but the peak |u1| does not fall: in this test u1 is mostly the quasi-static "
                "bending under the crank's inertial load, which follows the path's "
                "acceleration; heavier strain weights remove the superposed oscillation (see "
                "the u1 traces during 0-0.4 s) by slowing the cranks, which then lag (k1) and "
                "decelerate harder near T, where the peak occurs")
    ours = ("We find " + "; ".join(parts) + f". {verdict} ({'x10 is x100 in the cost with '}"
            f"MATLAB's squared weights), {peak_txt}.")
    return StudyResult(
        "deformation-weights", "Deformation weights w_u1, w_u18 (paper 6, Fig. 22)", path,
        table, data,
        "The paper finds that raising the weights on the deformations clearly degrades the "
        "end-effector accuracy, so a trade-off between trajectory error and vibration "
        "reduction must be chosen.", ours,
        [f"Figure: rows = configuration ({', '.join(cfgs)}); T = 1 s, 3rd-order law; weights "
         "w_u1 = 3000 f, w_u18 = 2000 f."])


# ------------------------------------------------------------------------- time-law order
def order_specs(size: str) -> list[RunSpec]:
    """3rd, 5th, 7th order time laws (reduced: 3 and 7); T = 1 s."""
    orders = (3, 5, 7) if size == "full" else (3, 7)
    return [RunSpec(f"{c}/order={o}", settings(c, scenario="cartesian", order=o),
                    {"config": c, "order": o}) for c in configs_for(size) for o in orders]


def _peak(*xs: np.ndarray) -> float:
    """Largest finite |x| over the arrays (NaN if none)."""
    v = np.abs(np.concatenate(xs))
    v = v[np.isfinite(v)]
    return float(v.max()) if v.size else math.nan


def _accel(r: RunRecord, j: int) -> np.ndarray:
    s = r.signals
    return np.gradient(s[f"true_qd{j}"], s["t"]) if s["t"].size > 2 else np.zeros(0)


def order_render(records: list[RunRecord], fig_dir: pathlib.Path, size: str) -> StudyResult:
    """Fig. 23-24 analogue: e(t); reference and actual joint velocities and accelerations."""
    from matplotlib.lines import Line2D

    cfgs = _cfgs(records)
    fig, ax = figure(len(cfgs), 3, w=13.0, h=3.2)
    rows, data = [], []
    for i, c in enumerate(cfgs):
        colours = []
        for r in sorted(by_tag(records, config=c), key=lambda r: r.spec.tags["order"]):
            o = r.spec.tags["order"]
            s = r.signals
            (ln,) = ax[i, 0].plot(s["t"], MM * s["ee_error"], label=f"order {o}")
            col = ln.get_color()
            colours.append((o, col))
            for j in (1, 2):
                ls = "-" if j == 1 else "--"
                ax[i, 1].plot(s["t"], s[f"qd{j}D"], ls, color=col, lw=1.4)
                ax[i, 1].plot(s["t"], s[f"true_qd{j}"], ls, color=col, lw=0.4, alpha=0.6)
                ax[i, 2].plot(s["t"], s[f"qdd{j}D"], ls, color=col, lw=1.4)
                ax[i, 2].plot(s["t"], _accel(r, j), ls, color=col, lw=0.4, alpha=0.5)
            peak_v = _peak(s["qd1D"], s["qd2D"])
            peak_a = _peak(s["qdd1D"], s["qdd2D"])
            rows.append(_row(r, "order") + [num(peak_v), num(peak_a)])
            data.append({**_data(r, "order"), "peak_qd_ref": peak_v, "peak_qdd_ref": peak_a})
        lim = 2.0 * max(_peak(r.signals["qdd1D"], r.signals["qdd2D"])
                        for r in by_tag(records, config=c))
        if math.isfinite(lim) and lim > 0:
            ax[i, 2].set_ylim(-lim, lim)
            n_out = sum(int(np.sum(np.abs(_accel(r, j)) > lim))
                        for r in by_tag(records, config=c) for j in (1, 2))
            if n_out:
                ax[i, 2].text(0.01, 0.02, f"actual clipped at ±{lim:.3g} rad/s² "
                              f"(2x the reference peak): {n_out} samples beyond",
                              transform=ax[i, 2].transAxes, fontsize=7,
                              bbox={"fc": "white", "ec": "none", "alpha": 0.8})
        for j, name in enumerate(("e [mm]", "joint velocity [rad/s]",
                                  "joint acceleration [rad/s²]")):
            ax[i, j].set_title(f"{name}, {c} design", fontsize=9)
            ax[i, j].set_xlabel("t [s]")
            ax[i, j].grid(alpha=0.3)
        ax[i, 0].legend(fontsize=7)
        # one key for both joint panels: colour = order, style = joint, width = ref./actual
        key = [Line2D([], [], color=col, lw=1.4, label=f"order {o}") for o, col in colours]
        key += [Line2D([], [], color="k", ls="-", lw=1.0, label="q1 (solid)"),
                Line2D([], [], color="k", ls="--", lw=1.0, label="q2 (dashed)"),
                Line2D([], [], color="0.3", lw=1.6, label="reference (thick)"),
                Line2D([], [], color="0.3", lw=0.5, label="actual (thin)")]
        ax[i, 1].legend(handles=key, fontsize=6, ncol=2, loc="lower right")
    path = save(fig, fig_dir / "study_interpolation_order.png")
    table = markdown_table(["config", "order", "status"] + HEADER +
                           ["peak ref. q' [rad/s]", "peak ref. q'' [rad/s²]"], rows)
    parts = []
    for c in cfgs:
        d = sorted((x for x in data if x["config"] == c), key=lambda x: x["order"])
        worse = _monotone([x["ee_error_max"] for x in d], increasing=True)
        rms_worse = _monotone([x["ee_error_rms"] for x in d], increasing=True)
        parts.append(f"{c}: max e " + ", ".join(f"{num(x['ee_error_max'], MM)}" for x in d)
                     + " mm, RMS e " + ", ".join(f"{num(x['ee_error_rms'], MM)}" for x in d)
                     + " mm, residual RMS u1 " + ", ".join(f"{num(x['residual_rms_u1'], 1e6)}"
                                                          for x in d)
                     + " µrad for orders " + "/".join(str(x["order"]) for x in d)
                     + (" (max e grows with the order: agrees)" if worse else
                        " (max e does not grow with the order: differs"
                        + ("; the RMS error does grow: agrees" if rms_worse else "") + ")"))
    d0 = sorted((x for x in data if x["config"] == cfgs[0]), key=lambda x: x["order"])
    smooth_wins = d0[0]["ee_error_max"] > min(x["ee_error_max"] for x in d0[1:]) and \
        d0[0]["ee_error_t_max"] < 0.1
    ours = ("We find " + "; ".join(parts) + f". The peak reference velocity rises from "
            f"{num(d0[0]['peak_qd_ref'])} to {num(d0[-1]['peak_qd_ref'])} rad/s and the peak "
            f"acceleration from {num(d0[0]['peak_qdd_ref'])} to {num(d0[-1]['peak_qdd_ref'])} "
            "rad/s² (the paper's explanation: a larger average lag)" + (
                ", but the 3rd-order law also steps its acceleration at t = 0 and T, and the "
                "vibration this excites dominates its maximum error (reached at t = "
                f"{d0[0]['ee_error_t_max']:.3f} s, right after the start) and its residual "
                "vibration on our plant, so the smoother laws win on those." if smooth_wins
                else "."))
    return StudyResult(
        "interpolation-order", "Time-law order 3/5/7 (paper 6, Fig. 23-24)", path, table, data,
        "The paper finds that raising the order of the interpolating polynomial worsens the "
        "end-effector tracking, since the peak velocities and accelerations grow and require "
        "a heavier control action that delays the path.", ours,
        [f"Figure: rows = configuration ({', '.join(cfgs)}); T = 1 s. Actual accelerations "
         "are finite differences of the plant's crank velocities; the scheduled runs show a "
         "high-frequency ripple in them (and in u1) that the fixed design does not, with "
         "only ~24 design swaps per run."])


STUDIES: list[Study] = [
    Study("cartesian-duration", "Motion time", "6", duration_specs, duration_render),
    Study("deformation-weights", "Deformation weights", "6", weights_specs, weights_render),
    Study("interpolation-order", "Time-law order", "6", order_specs, order_render),
]
