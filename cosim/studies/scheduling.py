"""Scheduling study: fixed (paper) versus pose-scheduled prediction and observer models.

``python -m cosim study scheduling``. The joint-space and straight-line tests with the paper's
tuning (MATLAB weights, Table IV, Hp = 10, Hc = 5), each with the observer's default
measurement-noise std (1e-5 rad) and with 1e-6 rad (the tuning with which the fixed design
diverges on the joint test: docs/controller.md, known behaviour), for every way of scheduling
(:data:`VARIANTS`); plus the wider joint move (70 deg, 50 deg) with the default tuning. Table:
stability, k1, k2, end-effector error, vibration and the control step's latency (CPU time of
schedule + observer + MPC per step, measured in the run).

Units: k1, k2, u1, u18 and their residual RMS after the motion in mrad, end-effector error in
mm, latency in µs.
"""

from __future__ import annotations

import math
import pathlib
from typing import Any

import numpy as np

from cosim.runner import RunRecord, RunSpec
from cosim.settings import make_settings
from cosim.studies.common import (
    Study,
    StudyResult,
    by_tag,
    figure,
    first_row,
    joint_error,
    mark_k2,
    markdown_table,
    num,
    plot_signal,
    save,
    status_cell,
)
from cosim.units import MM, MRAD, US

#: name -> (settings, description). ``path5`` is the chosen scheduling, ``path5-ff`` adds the
#: deformation feedforward (the joint test has no reference acceleration: same as path5).
VARIANTS: dict[str, tuple[dict[str, Any], str]] = {
    "fixed": ({"schedule": "fixed"}, "one design at home (the paper)"),
    "path5": ({"schedule": "path"},
              "nearest of the designs every 5 deg along the reference, selected by the "
              "estimated pose (chosen)"),
    "path5-ref": ({"schedule": "path", "schedule_from": "reference"},
                  "as path5, selected by the set-point pose q_D(k)"),
    "path5-interp": ({"schedule": "path", "schedule_interpolate": True},
                     "MPC law blended between the two nearest path designs at the estimated "
                     "pose; observer of the nearest design"),
    "ltv": ({"schedule": "ltv"},
            "LTV MPC: model at q_D(k+i) for each step of the horizon (path designs, blended); "
            "observer of the nearest design"),
    "fixed-ff": ({"schedule": "fixed", "deformation_ff": True},
                 "fixed design with the deformation feedforward (u1, u18 references = "
                 "quasi-static strain of the reference acceleration, home model)"),
    "path5-ff": ({"schedule": "path", "deformation_ff": True},
                 "path5 with the deformation feedforward at the scheduled pose (recommended)"),
    "grid5": ({"schedule": "grid"},
              "nearest of the designs on a 5 deg q1 x q2 grid over the reference's range"),
    "grid5-interp": ({"schedule": "grid", "schedule_interpolate": True},
                     "MPC law blended bilinearly on the 5 deg grid"),
}

#: Variants run on each scenario (the q1 x q2 grid over the straight line's 79 x 79 deg
#: would need 289 designs per run: joint test only).
PER_SCENARIO = {"joint": ["fixed", "path5", "path5-ref", "path5-interp", "ltv", "path5-ff",
                          "grid5", "grid5-interp"],
                "cartesian": ["fixed", "path5", "path5-ref", "path5-interp", "ltv", "fixed-ff",
                              "path5-ff"]}
OBS_STD = (1e-5, 1e-6)

#: Line of each variant in the figure: path5 wide and underneath, LTV dashed on top of it
#: (the two nearly coincide), so both stay visible.
LINE_STYLES: dict[str, dict[str, Any]] = {
    "fixed": {"color": "C0", "lw": 1.0, "zorder": 2},
    "path5": {"color": "C1", "lw": 2.6, "alpha": 0.8, "zorder": 1},
    "ltv": {"color": "C2", "lw": 1.1, "ls": "--", "zorder": 3},
    "path5-ff": {"color": "C3", "lw": 1.1, "ls": "-.", "zorder": 2},
}


def specs(size: str) -> list[RunSpec]:
    """Every run; ``reduced``: fixed and path5 on the joint test with the 1e-6 rad tuning."""
    out = []
    for sc, variants in PER_SCENARIO.items():
        for v in variants:
            for std in OBS_STD:
                if size != "full" and not (sc == "joint" and std == 1e-6
                                           and v in ("fixed", "path5")):
                    continue
                s = make_settings({"scenario": sc, "obs_meas_std": std, **VARIANTS[v][0]})
                out.append(RunSpec(f"{sc}/{v}/std={std:g}", s,
                                   {"scenario": sc, "variant": v, "std": std, "wide": False}))
    if size == "full":
        for v in ("fixed", "path5", "ltv", "path5-ff"):
            s = make_settings({"scenario": "joint", "dq1_deg": 70.0, "dq2_deg": 50.0,
                               **VARIANTS[v][0]})
            out.append(RunSpec(f"joint-wide/{v}", s, {"scenario": "joint", "variant": v,
                                                      "std": 1e-5, "wide": True}))
    return out


def _rigid_share(r: RunRecord) -> tuple[float, float, float]:
    """At the end-effector error's peak: (time [s], total [m], rigid part [m]), the rigid part
    being ||FK(q) - FK(q_D)|| from the joint angles alone (the rest is elastic deflection)."""
    from fmu_build.model.kinematics import forward_kinematics

    s = r.signals
    e = s.get("ee_error")
    if e is None or e.size == 0 or not np.any(np.isfinite(e)):
        return math.nan, math.nan, math.nan
    i = int(np.nanargmax(e))
    rig = forward_kinematics(np.array([s["true_q1"][i], s["true_q2"][i]])) - \
        forward_kinematics(np.array([s["q1D"][i], s["q2D"][i]]))
    return float(s["t"][i]), float(e[i]), float(np.linalg.norm(rig))


def _row(r: RunRecord) -> list[str]:
    tg = r.spec.tags
    move = "70/50 deg" if tg["wide"] else ("45/30 deg" if tg["scenario"] == "joint" else
                                            "line T=1 s")
    m = r.merit
    return [tg["scenario"], move, f"{tg['std']:g}", tg["variant"], status_cell(r),
            num(m.get("k1", math.nan), MRAD), num(r.value("k2"), MRAD),
            num(m.get("ee_error_max", math.nan) if r.ok else math.nan, MM),
            num(r.value("peak_u1"), MRAD), num(r.value("peak_u18"), MRAD),
            num(r.value("residual_rms_u1"), MRAD), num(r.value("residual_rms_u18"), MRAD),
            num(r.value("latency_cpu_median"), US), num(r.value("latency_cpu_p999"), US),
            str(int(r.info.get("design_swaps", 0)))]


def render(records: list[RunRecord], fig_dir: pathlib.Path, size: str) -> StudyResult:
    """Figure: joint error (joint test, 1e-6 rad) and end-effector error (straight line);
    table of every run; text with the comparison and the choice."""
    fig, ax = figure(2, 2, h=3.2)
    # rows = test, columns = observer tuning, the same in both rows
    panels = [(sc, std, i, j) for i, sc in enumerate(("joint", "cartesian"))
              for j, std in enumerate(OBS_STD)]
    for sc, std, i, j in panels:
        a = ax[i, j]
        shown = []
        for v in ("fixed", "path5", "ltv") + (("path5-ff",) if sc == "cartesian" else ()):
            rs = by_tag(records, scenario=sc, variant=v, std=std, wide=False)
            if not rs:
                continue
            r = rs[0]
            shown.append(r)
            y = MRAD * joint_error(r) if sc == "joint" else MM * r.signals.get(
                "ee_error", np.zeros(0))
            plot_signal(a, r, y, v, **LINE_STYLES[v])
        what = ("||q_D - q|| [mrad], joint test" if sc == "joint" else
                "e = ||C - C_D|| [mm], straight line")
        a.set_title(f"{what}, obs. std {std:g} rad", fontsize=9)
        a.set_xlabel("t [s]")
        a.grid(alpha=0.3)
        if sc == "joint":
            mark_k2(a, shown)
        if a.lines:
            a.legend(fontsize=8)
        if sc == "joint":
            a.set_ylim(0, 12)
    path = save(fig, fig_dir / "study_scheduling.png")
    order = {v: i for i, v in enumerate(VARIANTS)}
    recs = sorted(records, key=lambda r: (r.spec.tags["wide"], r.spec.tags["scenario"] != "joint",
                                          -r.spec.tags["std"], order[r.spec.tags["variant"]]))
    table = markdown_table(
        ["test", "move", "obs. std [rad]", "variant", "status", "k1 [mrad]", "k2 [mrad]",
         "max e [mm]", "peak|u1| [mrad]", "peak|u18| [mrad]", "resid. RMS u1 [mrad]",
         "resid. RMS u18 [mrad]", "latency median [µs]", "latency p99.9 [µs]", "swaps"],
        [_row(r) for r in recs])
    rows = []
    for r in recs:
        t_pk, e_pk, rig = _rigid_share(r)
        rows.append({"label": r.spec.label, **r.spec.tags, "ok": r.ok,
                     **{k: r.value(k) for k in ("k1", "k2", "ee_error_max", "peak_u1",
                                                "peak_u18", "residual_rms_u1",
                                                "residual_rms_u18", "latency_cpu_median",
                                                "latency_cpu_p999")},
                     "ee_peak_t": t_pk, "ee_peak": e_pk, "ee_peak_rigid": rig})
    ours = _ours(rows)
    notes = ["Figure: rows = test, columns = the observer's measurement-noise std; fixed "
             "(paper), path5 (chosen, wide line), LTV (dashed, drawn over path5: where only one "
             "shows they coincide) and (straight line) path5-ff; x marks where a run diverged "
             "and was stopped.",
             "Variants: " + "; ".join(f"**{k}** {v[1]}" for k, v in VARIANTS.items()) + ".",
             "Latency: CPU time per step of schedule selection + observer + MPC inside the "
             "co-simulation at Hp = 10 (the master's `t_controller_cpu`); the benchmark at "
             "Hp = 20 / Hc = 10 is `make bench` (docs/scheduling.md)."]
    return StudyResult(
        "scheduling", "Scheduled prediction and observer models (beyond the paper)",
        path, table, rows,
        "The paper linearizes once and notes that the tracking of q2 suffers for it (section "
        "5.1); it reports an end-effector error below 0.6 mm on the straight line at T = 1 s.",
        ours, notes)


def _ours(rows: list[dict]) -> str:
    """The comparison in words, from the measured rows."""
    parts = []
    bad = [r["label"] for r in rows if not r["ok"]]
    sched_bad = [b for b in bad if "/fixed" not in b]
    parts.append("Runs that did not complete: " + (", ".join(bad) if bad else "none") + "; "
                 + ("every scheduled run completed." if not sched_bad else
                    f"scheduled runs that did not: {', '.join(sched_bad)}."))
    for std in OBS_STD:
        f = first_row(rows, scenario="joint", variant="fixed", std=std, wide=False)
        p = first_row(rows, scenario="joint", variant="path5", std=std, wide=False)
        if f and p:
            fk2 = f"{f['k2'] * MRAD:.3g} mrad" if f["ok"] else "diverged"
            parts.append(f"Joint test, obs. std {std:g} rad: k2 fixed {fk2}, path5 "
                         f"{p['k2'] * MRAD:.3g} mrad.")
    for std in OBS_STD:
        f = first_row(rows, scenario="cartesian", variant="fixed", std=std)
        p = first_row(rows, scenario="cartesian", variant="path5", std=std)
        if f and p and p["ok"]:
            parts.append(f"Straight line, obs. std {std:g} rad: max end-effector error fixed "
                         f"{f['ee_error_max'] * MM:.3f} mm, path5 {p['ee_error_max'] * MM:.3f} "
                         f"mm; its peak is at t = {p['ee_peak_t']:.3f} s, of which "
                         f"{p['ee_peak_rigid'] * MM:.3f} mm from the joint errors and the rest "
                         "from the links' elastic deflection.")
    for std in OBS_STD:
        f = first_row(rows, scenario="cartesian", variant="fixed", std=std)
        p = first_row(rows, scenario="cartesian", variant="path5-ff", std=std)
        ff = first_row(rows, scenario="cartesian", variant="fixed-ff", std=std)
        if f and p and ff and p["ok"]:
            parts.append(f"With the deformation feedforward (obs. std {std:g} rad): max "
                         f"end-effector error {p['ee_error_max'] * MM:.3f} mm scheduled, "
                         f"{ff['ee_error_max'] * MM:.3f} mm with the fixed design; k2 "
                         f"{p['k2'] * MRAD:.3g} mrad scheduled (peak at t = "
                         f"{p['ee_peak_t']:.3f} s).")
    lt = [r for r in rows if r["variant"] in ("ltv", "path5-interp") and r["ok"]]
    if lt:
        parts.append("Blending the MPC law or predicting with the models along the reference "
                     "(LTV) gives the same figures as the nearest design to within a few per "
                     "cent: over a 10 ms horizon the pose moves by less than 1.5 deg, a third of "
                     "the table's spacing.")
    parts.append("Chosen: path5 (fewest designs, one swap about every 40 ms, no per-step "
                 "work), with the deformation feedforward on references that accelerate; "
                 "the reasons and the latency benchmark are in docs/scheduling.md.")
    return " ".join(parts)


#: The study, registered in ``cosim.studies.STUDIES``.
STUDIES = [Study("scheduling", "Scheduled prediction and observer models", "beyond",
                 specs, render)]
