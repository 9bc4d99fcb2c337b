"""Joint-space studies (paper section 5): lookahead, control horizon, prediction horizon,
horizon map, robustness. All use the ``joint`` scenario (q1 +45 deg, q2 +30 deg in 0.5 s,
1 s test); k1, k2 as in the paper's Eq. 30 (rad); u1, u18 in rad."""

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
    growth,
    integer_axes,
    joint_error,
    mark_k2,
    markdown_table,
    num,
    one,
    plot_signal,
    save,
    series_styles,
    settings,
    status_cell,
)
from cosim.units import MRAD


def _diverged_note(records: list[RunRecord]) -> str:
    bad = [r for r in records if not r.ok]
    if not bad:
        return "every run completed"
    return (f"{len(bad)} of {len(records)} runs diverged (" +
            ", ".join(sorted({f"{r.spec.label} @ {r.t_end:.2f} s" for r in bad})[:6]) +
            (", ..." if len(bad) > 6 else "") + ")")


# --------------------------------------------------------------------------------- lookahead
def lookahead_specs(size: str) -> list[RunSpec]:
    """With and without lookahead, each configuration."""
    return [RunSpec(f"{c}/lookahead={la}", settings(c, scenario="joint", lookahead=la),
                    {"config": c, "lookahead": la})
            for c in configs_for(size) for la in (True, False)]


def lookahead_render(records: list[RunRecord], fig_dir: pathlib.Path, size: str) -> StudyResult:
    """Fig. 10 analogue: q1 and q2 errors with/without lookahead; table of k1, k2, peaks."""
    cfgs = sorted({r.spec.tags["config"] for r in records}, key=list(CONFIGS).index)
    fig, ax = figure(len(cfgs), 2, h=2.8)
    rows, data = [], []
    for i, c in enumerate(cfgs):
        for la in (True, False):
            r = one(records, config=c, lookahead=la)
            s = r.signals
            for j, q in enumerate(("q1", "q2")):
                plot_signal(ax[i, j], r, MRAD * (s[f"{q}D"] - s[f"true_{q}"]),
                            "lookahead" if la else "no lookahead")
            rows.append([c, "yes" if la else "no", status_cell(r), num(r.merit.get("k1", math.nan),
                         MRAD), num(r.value("k2"), MRAD), num(r.value("q1_error_max"), MRAD),
                         num(r.value("q2_error_max"), MRAD), num(r.value("peak_u1"), MRAD),
                         num(r.value("peak_u18"), MRAD)])
            late = s["t"] >= 0.9 - 1e-9
            data.append({"config": c, "lookahead": la, "ok": r.ok, "k1": r.value("k1"),
                         "k2": r.value("k2"), "q1_err": r.value("q1_error_max"),
                         "q2_err": r.value("q2_error_max"),
                         "q2_late": float(np.max(np.abs(s["q2D"] - s["true_q2"])[late]))
                         if r.ok and late.any() else math.nan})
        for j, q in enumerate(("q1", "q2")):
            ax[i, j].set_title(f"{q}D - {q} [mrad], {c} design")
            ax[i, j].set_xlabel("t [s]")
            ax[i, j].grid(alpha=0.3)
            mark_k2(ax[i, j], by_tag(records, config=c))
            ax[i, j].legend(fontsize=8)
    path = save(fig, fig_dir / "study_lookahead.png")
    table = markdown_table(["config", "lookahead", "status", "k1 [mrad]", "k2 [mrad]",
                            "max|e_q1| [mrad]", "max|e_q2| [mrad]", "peak|u1| [mrad]",
                            "peak|u18| [mrad]"], rows)
    parts = []
    for c in cfgs:
        on = next(d for d in data if d["config"] == c and d["lookahead"])
        off = next(d for d in data if d["config"] == c and not d["lookahead"])
        if math.isfinite(on["k1"]) and math.isfinite(off["k1"]):
            verdict = "lower: agrees" if on["k1"] < off["k1"] else "not lower: differs"
            parts.append(f"{c}: k1 {off['k1'] * MRAD:.2f} -> {on['k1'] * MRAD:.2f} mrad with "
                         f"lookahead ({verdict})")
        else:
            parts.append(f"{c}: a run diverged (see table)")
    fx = next((d for d in data if d["config"] == "fixed" and d["lookahead"]), None)
    sc = next((d for d in data if d["config"] == "scheduled" and d["lookahead"]), None)
    q_txt = ""
    if fx is not None:
        q_txt = (f" Over the whole test q2's largest error ({num(fx['q2_err'], MRAD)} mrad) is "
                 f"{'below' if fx['q2_err'] < fx['q1_err'] else 'above'} q1's "
                 f"({num(fx['q1_err'], MRAD)} mrad): the ramp-start transient of the faster "
                 "q1 ramp (45 deg vs 30 deg in 0.5 s) dominates")
        if sc is not None:
            q_txt += (f"; the paper's linearization effect shows at the end, where q2's error "
                      f"over 0.9-1 s is {num(fx['q2_late'], MRAD)} mrad with the home design "
                      f"vs {num(sc['q2_late'], MRAD)} mrad with the scheduled one")
        q_txt += "."
    ours = ("We find " + "; ".join(parts) + ". Lookahead lets the MPC start each ramp before "
            "the set-point moves, so the lag of the constant-speed ramp disappears; the "
            "remaining error is the transient at the ramp's velocity steps." + q_txt)
    return StudyResult(
        "lookahead", "Reference lookahead (paper 5.1, Fig. 10)", path, table, data,
        "The paper finds that reference lookahead removes most of the response delay on both "
        "joints (Fig. 10), q2 tracking being less accurate than q1 because of the linearization "
        "at home.", ours,
        [f"Figure: rows = configuration ({', '.join(cfgs)}); joint errors of the joint test."])


# ---------------------------------------------------------------------------- control horizon
def control_horizon_specs(size: str) -> list[RunSpec]:
    """Hp = 10, Hc = 1..5 (reduced: 1 and 5)."""
    hcs = range(1, 6) if size == "full" else (1, 5)
    return [RunSpec(f"{c}/Hc={hc}", settings(c, scenario="joint", Hp=10, Hc=hc),
                    {"config": c, "Hc": hc}) for c in configs_for(size) for hc in hcs]


def _horizon_figure(records: list[RunRecord], key: str, fig_path: pathlib.Path,
                    fixed_text: str) -> tuple[pathlib.Path, list[str]]:
    cfgs = sorted({r.spec.tags["config"] for r in records}, key=list(CONFIGS).index)
    fig, ax = figure(len(cfgs), 3, w=13.0, h=2.9)
    for i, c in enumerate(cfgs):
        rs = sorted(by_tag(records, config=c), key=lambda r: r.spec.tags[key])
        vals = sorted({r.spec.tags[key] for r in records})  # same style per value in each row
        styles = dict(zip(vals, series_styles(len(vals), linestyles=False), strict=True))
        for r in rs:
            v = r.spec.tags[key]
            s = r.signals
            # runs that diverge or grow fill the panel with a band: under the decaying ones
            kw = {**styles[v], "lw": 0.9, "zorder": 2 if r.ok and growth(r) is None else 1}
            plot_signal(ax[i, 0], r, MRAD * joint_error(r), f"{key}={v}", **kw)
            plot_signal(ax[i, 1], r, MRAD * s["true_u1"], f"{key}={v}", **kw)
            plot_signal(ax[i, 2], r, MRAD * s["true_u18"], f"{key}={v}", **kw)
        for j, name in enumerate(("||qD - q|| [mrad]", "u1 [mrad]", "u18 [mrad]")):
            ax[i, j].set_title(f"{name}, {c} design, {fixed_text}", fontsize=9)
            ax[i, j].grid(alpha=0.3)
            ax[i, j].set_xlabel("t [s]")
        mark_k2(ax[i, 0], rs)
        ax[i, 0].legend(fontsize=6, ncol=2 if len(rs) <= 10 else 3)
    return save(fig, fig_path), cfgs


def _horizon_table(records: list[RunRecord], key: str) -> tuple[str, list[dict]]:
    rows, data = [], []
    for r in sorted(records, key=lambda r: (list(CONFIGS).index(r.spec.tags["config"]),
                                            r.spec.tags[key])):
        m = r.merit
        rows.append([r.spec.tags["config"], str(r.spec.tags[key]), status_cell(r),
                     num(m.get("k1", math.nan) if r.ok else math.nan, MRAD),
                     num(r.value("k2"), MRAD), num(r.value("peak_u1"), MRAD),
                     num(r.value("peak_u18"), MRAD), num(r.value("residual_rms_u1"), 1e6),
                     num(r.value("residual_rms_u18"), 1e6),
                     num(r.info.get("frozen_rho_end", math.nan), 1.0, 6),
                     num(r.info.get("rho_matched_end", math.nan), 1.0, 6)])
        data.append({"config": r.spec.tags["config"], key: r.spec.tags[key], "ok": r.ok,
                     "t_end": r.t_end, "rho_home_end": r.info.get("frozen_rho_end", math.nan),
                     "rho_matched_end": r.info.get("rho_matched_end", math.nan),
                     **{k: r.value(k) for k in ("k1", "k2", "peak_u1", "peak_u18",
                                                "residual_rms_u1", "residual_rms_u18")}})
    table = markdown_table(["config", key, "status", "k1 [mrad]", "k2 [mrad]",
                            "peak|u1| [mrad]", "peak|u18| [mrad]", "resid. RMS u1 [µrad]",
                            "resid. RMS u18 [µrad]", "ρ home design @ end",
                            "ρ matched design @ end"], rows)
    return table, data


def _trend(data: list[dict], key: str, metric: str, config: str) -> tuple[float, float, int]:
    """(metric at the smallest, at the largest ``key``, number of failed runs) of a config."""
    d = sorted((x for x in data if x["config"] == config), key=lambda x: x[key])
    return d[0][metric], d[-1][metric], sum(not x["ok"] for x in d)


def _divergence_reason(data: list[dict]) -> str:
    """Why the failed runs of ``data`` diverged, from their frozen-loop spectral radii."""
    bad = [x for x in data if not x["ok"]]
    if not bad:
        return "no run diverged"
    own = [x for x in bad if x["rho_matched_end"] > 1.0]
    home = [x for x in bad if x["config"] == "fixed" and x["rho_matched_end"] <= 1.0
            and x["rho_home_end"] > 1.0]
    parts = []
    if own:
        parts.append(f"{len(own)} of the {len(bad)} diverged runs have a tuning that is unstable "
                     "at the end pose even with the design taken there (ρ matched "
                     f"{min(x['rho_matched_end'] for x in own):.4f}-"
                     f"{max(x['rho_matched_end'] for x in own):.4f} > 1), so no schedule "
                     "can save them: the unconstrained move-blocked MPC with MATLAB-squared "
                     "weights has no stability guarantee for short horizons")
    if home:
        parts.append(f"{len(home)} are fixed-design runs whose tuning is stable at the end pose "
                     "but not with the home design there (ρ home design "
                     f"{min(x['rho_home_end'] for x in home):.4f}-"
                     f"{max(x['rho_home_end'] for x in home):.4f}), the effect of linearizing "
                     "once at home (docs/controller.md, known behaviour)")
    rest = len(bad) - len(own) - len(home)
    if rest:
        parts.append(f"{rest} diverged although both frozen loops are stable at the end pose "
                     "(an intermediate pose, or the nonlinear/constrained loop)")
    return "; ".join(parts)


def _describe_trend(data: list[dict], key: str, cfgs: list[str]) -> str:
    parts = []
    for c in cfgs:
        d = sorted((x for x in data if x["config"] == c), key=lambda x: x[key])
        lo, hi = d[0], d[-1]
        nfail = sum(not x["ok"] for x in d)
        txt = (f"{c}: from {key}={lo[key]} to {key}={hi[key]}, k1 {num(lo['k1'], MRAD)} -> "
               f"{num(hi['k1'], MRAD)} mrad, peak|u1| {num(lo['peak_u1'], MRAD)} -> "
               f"{num(hi['peak_u1'], MRAD)} mrad, residual RMS u1 "
               f"{num(lo['residual_rms_u1'], 1e6)} -> {num(hi['residual_rms_u1'], 1e6)} µrad")
        if nfail:
            txt += (f" ({nfail} diverged: " + ", ".join(
                f"{key}={x[key]} at {x['t_end']:.2f} s" for x in d if not x["ok"]) + ")")
        parts.append(txt)
    return "; ".join(parts)


def control_horizon_render(records: list[RunRecord], fig_dir: pathlib.Path,
                           size: str) -> StudyResult:
    """Fig. 11-12 analogue: joint error, u1, u18 for Hc = 1..5 at Hp = 10."""
    path, cfgs = _horizon_figure(records, "Hc", fig_dir / "study_control_horizon.png", "Hp=10")
    table, data = _horizon_table(records, "Hc")
    k1_lo, k1_hi, _ = _trend(data, "Hc", "k1", cfgs[-1])
    spread = (abs(k1_hi - k1_lo) / max(k1_lo, k1_hi)) if math.isfinite(k1_lo + k1_hi) else \
        math.nan
    damp = []
    for c in cfgs:
        lo_r, hi_r, _ = _trend(data, "Hc", "residual_rms_u1", c)
        lo_p, hi_p, _ = _trend(data, "Hc", "peak_u1", c)
        if math.isfinite(lo_r + hi_r + lo_p + hi_p):
            faster = "damps faster" if hi_r < lo_r else "does not damp faster"
            damp.append(f"{c}: the larger Hc {faster} ({'agrees' if hi_r < lo_r else 'differs'})"
                        " with a "
                        f"{'higher' if hi_p > lo_p else 'lower'} peak |u1| "
                        f"({'agrees' if hi_p > lo_p else 'differs'})")
    ours = ("We find " + _describe_trend(data, "Hc", cfgs) + ". The change of k1 over Hc is "
            f"{num(100 * spread, 1, 2)} % ({cfgs[-1]}): "
            + ("a limited effect, as in the paper" if spread < 0.3 else
               "larger than the paper's 'limited effect'")
            + "; " + "; ".join(damp) + "; " + _divergence_reason(data) + ".")
    return StudyResult(
        "control-horizon", "Control horizon Hc at Hp = 10 (paper 5.2, Fig. 11-12)", path,
        table, data,
        "The paper finds that Hc has a limited effect on joint tracking (slightly less accurate "
        "for low Hc) and mainly acts on vibration: higher Hc gives a higher vibration peak but "
        "faster damping, with little change beyond Hc = 5.", ours,
        [f"Figure: rows = configuration ({', '.join(cfgs)}); colour = Hc."])


# ------------------------------------------------------------------------- prediction horizon
def prediction_horizon_specs(size: str) -> list[RunSpec]:
    """Hc = 5, Hp = 5..20 (reduced: 8 and 15)."""
    hps = range(5, 21) if size == "full" else (8, 15)
    return [RunSpec(f"{c}/Hp={hp}", settings(c, scenario="joint", Hp=hp, Hc=5),
                    {"config": c, "Hp": hp}) for c in configs_for(size) for hp in hps]


def prediction_horizon_render(records: list[RunRecord], fig_dir: pathlib.Path,
                              size: str) -> StudyResult:
    """Fig. 13-14 analogue: joint error, u1, u18 for Hp = 5..20 at Hc = 5."""
    path, cfgs = _horizon_figure(records, "Hp", fig_dir / "study_prediction_horizon.png",
                                 "Hc=5")
    table, data = _horizon_table(records, "Hp")
    c = cfgs[-1]
    lo_k1, hi_k1, _ = _trend(data, "Hp", "k1", c)
    lo_r, hi_r, _ = _trend(data, "Hp", "residual_rms_u1", c)
    agree_track = math.isfinite(lo_k1 + hi_k1) and hi_k1 < lo_k1
    agree_damp = math.isfinite(lo_r + hi_r) and hi_r < lo_r
    ours = ("We find " + _describe_trend(data, "Hp", cfgs) + f". For the {c} design, a longer "
            f"Hp {'lowers' if agree_track else 'does not lower'} k1 and "
            f"{'lowers' if agree_damp else 'does not lower'} the residual vibration "
            f"({'agrees with' if agree_track and agree_damp else 'partly differs from'} the "
            "paper); " + _divergence_reason(data) + ".")
    return StudyResult(
        "prediction-horizon", "Prediction horizon Hp at Hc = 5 (paper 5.3, Fig. 13-14)", path,
        table, data,
        "The paper finds that Hp mainly sets the damping: with a shorter Hp the vibration of "
        "u1, u18 takes longer to decay, and joint tracking is more accurate with a longer Hp, "
        "with little gain beyond Hp = 20.", ours,
        [f"Figure: rows = configuration ({', '.join(cfgs)}); colour = Hp."])


# ------------------------------------------------------------------------------- horizon map
def horizon_map_cells(size: str, config: str) -> list[tuple[int, int]]:
    """(Hp, Hc) cells of the map for ``config`` at ``size`` (full: Hp = 3..20, Hc = 1..Hp)."""
    if size != "full":
        return [(3, 1), (6, 3)] if config == "fixed" else []
    return [(hp, hc) for hp in range(3, 21) for hc in range(1, hp + 1)]


def horizon_map_specs(size: str) -> list[RunSpec]:
    """Hp = 3..20, Hc = 1..Hp for each configuration (207 cells each)."""
    return [RunSpec(f"{c}/Hp={hp},Hc={hc}", settings(c, scenario="joint", Hp=hp, Hc=hc),
                    {"config": c, "Hp": hp, "Hc": hc})
            for c in configs_for(size) for hp, hc in horizon_map_cells(size, c)]


def _argmin(cells: dict[tuple[int, int], float]) -> tuple[tuple[int, int] | None, float]:
    fin = {k: v for k, v in cells.items() if math.isfinite(v)}
    if not fin:
        return None, math.nan
    k = min(fin, key=lambda c: fin[c])
    return k, fin[k]


def _map_panel(fig: object, a: object, cells: dict[tuple[int, int], float], done: set,
               title: str, label: str, log: bool, mark_min: bool) -> None:
    """One Hp x Hc map; cells run but NaN (diverged) are hatched red."""
    import matplotlib.colors as mcolors
    from matplotlib.patches import Rectangle

    hps = sorted({hp for hp, _ in done})
    hp_ax = np.arange(min(hps), max(hps) + 1)
    hc_ax = np.arange(1, max(hps) + 1)
    Z = np.full((hc_ax.size, hp_ax.size), np.nan)
    for (hp, hc), v in cells.items():
        Z[hc - 1, hp - hp_ax[0]] = v
    fin = Z[np.isfinite(Z)]
    norm = (mcolors.LogNorm(vmin=fin.min(), vmax=fin.max()) if log and fin.size and
            fin.min() > 0 else None)
    im = a.pcolormesh(hp_ax, hc_ax, np.ma.masked_invalid(Z), shading="nearest",
                      cmap="viridis", norm=norm)
    for hp, hc in done:
        if not math.isfinite(cells.get((hp, hc), math.nan)):
            a.add_patch(Rectangle((hp - 0.5, hc - 0.5), 1, 1, fill=False, hatch="xxx",
                                  edgecolor="red", lw=0))
    if mark_min:
        best, _ = _argmin(cells)
        if best:
            a.plot(best[0], best[1], "r*", ms=12)
    fig.colorbar(im, ax=a, label=label)
    integer_axes(a)
    a.set_xlabel("Hp")
    a.set_ylabel("Hc")
    a.set_title(title, fontsize=9)


def horizon_map_render(records: list[RunRecord], fig_dir: pathlib.Path,
                       size: str) -> StudyResult:
    """Fig. 15 analogue: k1 and k2 maps (diverged = hatched) and the end-pose frozen ρ."""
    cfgs = sorted({r.spec.tags["config"] for r in records}, key=list(CONFIGS).index)
    fig, ax = figure(len(cfgs), 3, w=16.0, h=4.2)
    rows, data = [], []
    for i, c in enumerate(cfgs):
        rs = by_tag(records, config=c)
        done = {(r.spec.tags["Hp"], r.spec.tags["Hc"]) for r in rs}
        for j, metric in enumerate(("k1", "k2")):
            cells = {(r.spec.tags["Hp"], r.spec.tags["Hc"]): r.value(metric) * MRAD for r in rs}
            what = (metric if metric == "k1" else
                    f"k2 (max ||qD - q|| over {rs[0].spec.settings.k2_start:g}-"
                    f"{rs[0].spec.settings.k2_end:g} s)")
            _map_panel(fig, ax[i, j], cells, done, f"{what}, {c} design (hatched: diverged, "
                       "*: smallest)", f"{metric} [mrad]", True, True)
            best, val = _argmin(cells)
            n_div = sum(1 for r in rs if not r.ok)
            rows.append([c, metric, str(len(rs)), str(n_div),
                         f"Hp={best[0]}, Hc={best[1]}" if best else "—", num(val),
                         "Hp=14, Hc>4" if metric == "k1" else "Hp=7"])
            data.append({"config": c, "metric": metric, "cells": len(rs), "diverged": n_div,
                         "argmin": best, "min": val / MRAD if best else math.nan})
        key = "frozen_rho_end" if c == "fixed" else "rho_matched_end"
        rho = {(r.spec.tags["Hp"], r.spec.tags["Hc"]): r.info.get(key, math.nan) for r in rs}
        _map_panel(fig, ax[i, 2], rho, done, f"frozen ρ at the end pose, {c} design "
                   f"({'home' if c == 'fixed' else 'end-pose'} design; > 1 unstable)", "ρ",
                   False, False)
        unstable = [r for r in rs if rho[(r.spec.tags["Hp"], r.spec.tags["Hc"])] > 1.0]
        data[-1]["rho_unstable"] = len(unstable)
        data[-1]["rho_unstable_diverged"] = sum(not r.ok for r in unstable)
        data[-1]["diverged_rho_stable"] = sum(
            not r.ok for r in rs if rho[(r.spec.tags["Hp"], r.spec.tags["Hc"])] <= 1.0)
        data[-1]["diverged_small_hp"] = sum(not r.ok for r in rs if r.spec.tags["Hp"] <= 8)
    path = save(fig, fig_dir / "study_horizon_map.png")
    table = markdown_table(["config", "index", "cells run", "diverged", "smallest at",
                            "smallest [mrad]", "paper's smallest"], rows)
    parts = []
    for d in data:
        if d["argmin"] is None:
            parts.append(f"{d['config']} {d['metric']}: no cell completed")
            continue
        hp, hc = d["argmin"]
        if d["metric"] == "k1":
            rel = (f"paper Hp = 14, Hc > 4: {'same Hp' if hp == 14 else f'Hp off by {hp - 14:+d}'}"
                   f", Hc {'inside' if hc > 4 else 'just below' if hc == 4 else 'outside'} "
                   "its range")
        else:
            rel = f"paper Hp = 7: {'agrees' if abs(hp - 7) <= 1 else f'Hp off by {hp - 7:+d}'}"
        parts.append(f"{d['config']} {d['metric']} is smallest at Hp = {hp}, Hc = {hc} "
                     f"({num(d['min'], MRAD)} mrad; {rel})")
    stab = []
    for d in data:
        if "rho_unstable" not in d:
            continue
        stab.append(f"{d['config']}: {d['diverged']}/{d['cells']} cells diverged, "
                    f"{d['diverged_small_hp']} of them with Hp <= 8; the end-pose frozen loop "
                    f"is unstable (ρ > 1) in {d['rho_unstable']} cells, of which "
                    f"{d['rho_unstable_diverged']} diverged within the 1 s test, and "
                    f"{d['diverged_rho_stable']} diverged cells have ρ <= 1 there")
    k1_hp = [d["argmin"][0] for d in data if d["metric"] == "k1" and d["argmin"]]
    k2_hp = [d["argmin"][0] for d in data if d["metric"] == "k2" and d["argmin"]]
    k1_txt = ("k1, set during the ramps near home, reproduces the paper's Hp = 14 optimum"
              if k1_hp and all(abs(h - 14) <= 2 for h in k1_hp) else
              "k1's optimum differs from the paper's too")
    k2_txt = ("our k2 optimum sits at a longer Hp than the paper's Hp = 7 (with a short Hp our "
              "loop still rings at 0.9-1 s: the residual vibration is large, see the "
              "prediction-horizon table)" if k2_hp and all(h > 8 for h in k2_hp) else
              "our k2 optimum is near the paper's" if k2_hp and all(abs(h - 7) <= 1
                                                                   for h in k2_hp) else
              "our k2 optimum differs from the paper's")
    ours = ("We find " + "; ".join(parts) + ". Stability shapes our map more than accuracy (" +
            "; ".join(stab) + "): a slightly unstable loop (ρ - 1 ~ 1e-3, e-folding over ~1 s) "
            f"survives the test but inflates k2; {k2_txt}, while {k1_txt}.")
    notes = [f"Figure: rows = configuration ({', '.join(cfgs)}); columns = k1, k2 (log colour "
             "scale), and the frozen-loop spectral radius at the end pose (fixed: home design; "
             "scheduled: the design at the end pose)."]
    if size == "full":
        notes.append("Grid: the paper's full grid, Hp = 3..20 and Hc = 1..Hp (207 cells) for "
                     "each configuration.")
    return StudyResult("horizon-map", "Horizon map: k1, k2 over Hp, Hc (paper 5.3, Fig. 15)",
                       path, table, data,
                       "The paper finds k1 smallest for Hp = 14 with Hc > 4, k1 highly "
                       "sensitive to Hp while Hc/Hp is large enough, and k2 smallest for "
                       "Hp = 7, Hc mattering less than Hp.", ours, notes)


# -------------------------------------------------------------------------------- robustness
PLANTS: dict[str, tuple[float, float, bool]] = {
    # name: (E scale, mass-per-length scale, torque noise)
    "nominal": (1.0, 1.0, False),
    "nominal+noise": (1.0, 1.0, True),
    "-20%": (0.8, 0.8, False),
    "-20%+noise": (0.8, 0.8, True),
    "-10%": (0.9, 0.9, False),
    "-10%+noise": (0.9, 0.9, True),
    "+20%": (1.2, 1.2, False),
    "+20%+noise": (1.2, 1.2, True),
    "E-20% only": (0.8, 1.0, False),
    "m-20% only": (1.0, 0.8, False),
}


def robustness_specs(size: str) -> list[RunSpec]:
    """Plants (E and m scaled together, optional torque noise PSD 1e-4), noise seeds 0..3.

    The paper's plants are nominal, -20 % + noise and +20 % + noise; the noiseless mismatched
    plants and the nominal plant with noise separate the two effects, and -10 % brackets the
    stability margin of the lighter plant."""
    seeds = range(4) if size == "full" else (0,)
    plants = list(PLANTS) if size == "full" else ["nominal", "+20%+noise"]
    out = []
    for c in configs_for(size):
        for p in plants:
            e_scale, m_scale, noise = PLANTS[p]
            for seed in (seeds if noise else (0,)):
                out.append(RunSpec(f"{c}/{p}/seed={seed}", settings(
                    c, scenario="joint", plant_E_scale=e_scale, plant_m_scale=m_scale,
                    torque_noise=noise, torque_psd=1e-4, seed=seed),
                    {"config": c, "plant": p, "seed": seed}))
    return out


def _spread(vals: list[float], scale: float) -> str:
    v = np.array([x for x in vals if math.isfinite(x)])
    if v.size == 0:
        return "—"
    if v.size == 1:
        return num(v[0], scale)
    return f"{np.mean(v) * scale:.3g} [{v.min() * scale:.3g}, {v.max() * scale:.3g}]"


def robustness_render(records: list[RunRecord], fig_dir: pathlib.Path,
                      size: str) -> StudyResult:
    """Fig. 16 analogue: u1, u18 of nominal vs perturbed noisy plants (seed 0); spread table."""
    cfgs = sorted({r.spec.tags["config"] for r in records}, key=list(CONFIGS).index)
    fig, ax = figure(len(cfgs), 2, h=2.8)
    rows, data = [], []
    for i, c in enumerate(cfgs):
        for p in PLANTS:
            rs = by_tag(records, config=c, plant=p)
            if not rs:
                continue
            r0 = one(rs, seed=0)
            if p in ("nominal", "-20%+noise", "+20%+noise"):
                for j, u in enumerate(("u1", "u18")):
                    plot_signal(ax[i, j], r0, MRAD * r0.signals[f"true_{u}"], p, lw=0.8)
            ok = [r for r in rs if r.ok]
            rho0 = r0.info.get("rho_start_plant", math.nan)
            rows.append([c, p, str(len(rs)), f"{len(ok)}/{len(rs)}", num(rho0, 1.0, 5),
                         (f"{np.mean([r.t_end for r in rs if not r.ok]):.3f}"
                          if len(ok) < len(rs) else "—"),
                         _spread([r.value("k1") for r in rs], MRAD),
                         _spread([r.value("k2") for r in rs], MRAD),
                         _spread([r.value("peak_u1") for r in rs], MRAD),
                         _spread([r.value("peak_u18") for r in rs], MRAD),
                         _spread([r.value("residual_rms_u1") for r in rs], 1e6),
                         _spread([r.value("residual_rms_u18") for r in rs], 1e6)])
            data.append({"config": c, "plant": p, "runs": len(rs), "ok": len(ok), "rho0": rho0,
                         **{k: float(np.nanmean([r.value(k) for r in rs])) if ok else math.nan
                            for k in ("k1", "k2", "peak_u1", "residual_rms_u1")}})
        for j, u in enumerate(("u1", "u18")):
            ax[i, j].set_title(f"{u} [mrad], {c} design (noise seed 0)", fontsize=9)
            ax[i, j].set_xlabel("t [s]")
            ax[i, j].grid(alpha=0.3)
            ax[i, j].legend(fontsize=7)
    path = save(fig, fig_dir / "study_robustness.png")
    table = markdown_table(["config", "plant", "runs", "completed", "ρ at home (plant)",
                            "mean stop [s]", "k1 [mrad]", "k2 [mrad]",
                            "peak|u1| [mrad]", "peak|u18| [mrad]", "resid. RMS u1 [µrad]",
                            "resid. RMS u18 [µrad]"], rows)
    parts = []
    for c in cfgs:
        d = {x["plant"]: x for x in data if x["config"] == c}
        nom = d.get("nominal")
        if nom is None:
            continue
        failed = [p for p, x in d.items() if x["ok"] < x["runs"]]
        ok_noisy = [x for p, x in d.items() if "noise" in p and x["ok"] == x["runs"]]
        k1_worst = max((x["k1"] for x in ok_noisy), default=math.nan)
        r_worst = max((x["residual_rms_u1"] for x in ok_noisy), default=math.nan)
        txt = (f"{c}: k1 {num(nom['k1'], MRAD)} mrad nominal vs up to {num(k1_worst, MRAD)} "
               f"mrad on the noisy plants that stay stable, residual RMS u1 "
               f"{num(nom['residual_rms_u1'], 1e6)} -> up to {num(r_worst, 1e6)} µrad")
        if failed:
            txt += ("; diverged: " + ", ".join(
                f"{p} ({d[p]['runs'] - d[p]['ok']}/{d[p]['runs']}, frozen ρ at home with that "
                f"plant {num(d[p]['rho0'], 1.0, 4)})" for p in failed))
        parts.append(txt)
    def rho_of(p: str) -> float:
        v = [x["rho0"] for x in data if x["plant"] == p]
        return v[0] if v else math.nan

    light_unstable = rho_of("-20%") > 1.0
    reason = ("The lighter plant (-20 % E and m) is unstable with the nominal controller from "
              f"the start in both configurations (frozen ρ at home {num(rho_of('-20%'), 1, 4)}"
              f", vs {num(rho_of('-10%'), 1, 4)} at -10 % and {num(rho_of('+20%'), 1, 4)} at "
              f"+20 %; E alone -20 %: {num(rho_of('E-20% only'), 1, 4)}, m alone -20 %: "
              f"{num(rho_of('m-20% only'), 1, 4)}): a softer or lighter plant than the model "
              "is beyond the margin of our high-gain loop (MATLAB-squared weights, torque-"
              "offset disturbance model, observer tuned on the nominal model), while a stiffer "
              "and heavier one is not; the paper reports both perturbed plants stable, so its "
              "loop had more margin (its observer tuning and disturbance model are not fully "
              "specified). " if light_unstable else "")
    late = sorted({x["plant"] for x in data if x["config"] == "fixed" and x["ok"] < x["runs"]
                   and x["rho0"] <= 1.0})
    saved = [p for p in late if any(x["plant"] == p and x["config"] == "scheduled"
                                    and x["ok"] == x["runs"] for x in data)]
    if late:
        reason += (f"The {', '.join(late)} plant(s) are stable at home (ρ < 1) yet the fixed "
                   "design diverges later in the move, where the home design is already "
                   "marginal on the nominal plant (ρ home design @ end > 1 in the horizon "
                   "tables)" + (f"; the scheduled design keeps {', '.join(saved)} stable. "
                                if saved else ". "))
    ours = ("We find " + "; ".join(parts) + ". " + reason + "Where the loop is stable, the "
            "heavier plant and the noise (σ = 0.316 N·m per sample) raise k1 and the vibration "
            "only moderately, as in the paper (ranges: mean [min, max] over 4 noise seeds).")
    return StudyResult(
        "robustness", "Robustness to plant mismatch and torque noise (paper 5.4, Fig. 16)",
        path, table, data,
        "The paper finds the loop robust: with E and m both -20 % or +20 % and torque noise of "
        "PSD 1e-4 on each motor, stability is kept, joint tracking degrades imperceptibly and "
        "the extra vibration comes from the noise.", ours,
        [f"Figure: rows = configuration ({', '.join(cfgs)}); joint test; plants drawn with "
         "noise seed 0. Noisy plants: 4 seeds (0-3) in the report, 1 in the reduced run."])


STUDIES: list[Study] = [
    Study("lookahead", "Reference lookahead", "5.1", lookahead_specs, lookahead_render),
    Study("control-horizon", "Control horizon", "5.2", control_horizon_specs,
          control_horizon_render),
    Study("prediction-horizon", "Prediction horizon", "5.3", prediction_horizon_specs,
          prediction_horizon_render),
    Study("horizon-map", "Horizon map", "5.3", horizon_map_specs, horizon_map_render),
    Study("robustness", "Robustness", "5.4", robustness_specs, robustness_render),
]

__all__ = ["STUDIES"]
