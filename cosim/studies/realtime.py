"""Real-time implementation study: the designs against an actuation delay and hardware sensors.

``python -m cosim study realtime``. The paper's design (one design at home), the scheduled one
(``schedule = path``), both on the joint test, and the operational-space MPC (``--preset
opspace``) on the straight line at T = 1 s, each uncompensated (``design_delay = 0``) and
compensated (``design_delay = actuation_delay``) over the actuation delays of :data:`DELAYS`;
the paper's design with the measured controller time as its delay in one paced run; encoders
of 2^16 and 2^12 counts per revolution and strain gauges with an ADC and an offset
(:data:`SENSORS`) on the paper's design and on the compensated operational-space design.

Table: status, k1, k2 (joint runs), max end-effector error (line), the run's frozen-loop
spectral radius with the delayed plant, and each design's delay margin
(:func:`pycontroller.margins.delay_margin`, computed in the client). The drives are ideal:
the current loop's lag is not modelled by the co-simulation.

Units: k1, k2 in mrad, end-effector error in mm, delays in samples of Ts.
"""

from __future__ import annotations

import math
import pathlib
from functools import lru_cache
from typing import Any

import numpy as np

from cosim.presets import preset_values
from cosim.runner import RunRecord, RunSpec
from cosim.settings import Settings, make_settings
from cosim.studies.common import (
    CONFIGS,
    Study,
    StudyResult,
    by_tag,
    figure,
    first_row,
    growth,
    markdown_table,
    num,
    save,
    status_cell,
)
from cosim.units import MM, MRAD

#: Actuation delays [samples of Ts].
DELAYS: tuple[float, ...] = (0.0, 0.1, 0.25, 0.5, 1.0)
#: Designs: name -> (settings, test settings, description).
DESIGNS: dict[str, tuple[dict[str, Any], dict[str, Any], str]] = {
    "paper": (CONFIGS["fixed"][0], {"scenario": "joint"}, "the paper's: one design at home"),
    "scheduled": (CONFIGS["scheduled"][0], {"scenario": "joint"},
                  "designs every 5 deg along the path, nearest to the estimated pose"),
    "opspace": (preset_values("opspace"), {"scenario": "cartesian", "T": 1.0},
                "operational-space MPC (`--preset opspace`), straight line T = 1 s"),
}
#: Hardware sensor sets: name -> settings. Gauges: 12-bit ADC over +-0.05 rad (LSB 24 µrad;
#: the paper's joint test reaches 12 mrad) and an offset of 1e-4 rad on both channels.
SENSORS: dict[str, dict[str, Any]] = {
    "ideal": {},
    "encoder 2^16": {"encoder_counts": 2 ** 16},
    "encoder 2^12": {"encoder_counts": 2 ** 12},
    "gauge 12 bit": {"gauge_adc_bits": 12, "gauge_range": 0.05},
    "gauge offset": {"gauge_offset": 1e-4},
}
#: The sensor runs: (design, compensated delay [samples]); the compensated operational-space
#: design at one sample is the one with the widest stable range (see the margins).
SENSOR_DESIGNS: tuple[tuple[str, float], ...] = (("paper", 0.0), ("opspace", 1.0))


def _settings(design: str, delay: float, compensated: bool, sensors: str = "ideal",
              **extra: Any) -> Settings:
    values, test, _ = DESIGNS[design]
    Ts = make_settings({}).Ts
    return make_settings({**values, **test, **SENSORS[sensors], **extra,
                          "actuation_delay": delay * Ts,
                          "design_delay": delay * Ts if compensated else 0.0})


def _grid(size: str) -> list[tuple[str, float, bool]]:
    """(design, delay [samples], compensated) of the delay runs (delay 0: one run)."""
    if size != "full":
        return [("paper", 0.0, False), ("paper", 0.25, False), ("paper", 0.25, True)]
    return [(d, x, c) for d in DESIGNS for x in DELAYS for c in ((False,) if x == 0 else
                                                               (False, True))]


def specs(size: str) -> list[RunSpec]:
    """The delay runs, the sensor runs and (full) the paced run with the measured delay;
    ``reduced``: the paper's design at 0 and 0.25 samples (uncompensated and compensated)."""
    out = []
    for d, x, c in _grid(size):
        out.append(RunSpec(f"{d}/delay={x:g}/{'comp' if c else 'plain'}", _settings(d, x, c),
                           {"design": d, "delay": x, "compensated": c, "sensors": "ideal"}))
    if size != "full":
        return out
    for d, x in SENSOR_DESIGNS:
        for sn in list(SENSORS)[1:]:
            out.append(RunSpec(f"{d}/delay={x:g}/{sn}", _settings(d, x, x > 0, sn),
                               {"design": d, "delay": x, "compensated": x > 0, "sensors": sn}))
    out.append(RunSpec("paper/measured", _settings("paper", 0.0, False, realtime=True,
                                                   actuation_delay_measured=True),
                       {"design": "paper", "delay": "measured", "compensated": False,
                        "sensors": "ideal"}))
    return out


def margin_poses(design: str) -> tuple[np.ndarray, np.ndarray]:
    """(design pose, plant pose) [rad] of a design's margin: the fixed design at its own pose
    on the plant there; the scheduled one at the joint test's final pose (the design in use
    at the end, as the run's frozen ρ)."""
    from cosim import control
    from cosim.scenarios import build

    s = _settings(design, 0.0, False)
    if s.schedule == "fixed":
        q = control.design_pose(s)
    else:
        sc = build(s)
        q = sc.q_D[sc.n_steps]
    return q, q


def margin(design: str, delay: float) -> Any:
    """:func:`pycontroller.margins.delay_margin` of ``design`` compensating ``delay``
    [samples] (0: uncompensated), on the nominal linear plant at :func:`margin_poses`;
    memoized per process, on one BLAS thread."""
    return _margin(design, float(delay))


@lru_cache(maxsize=64)
def _margin(design: str, delay: float) -> Any:
    from cosim import control
    from fmu_build.numerics import one_blas_thread
    from pycontroller import Controller
    from pycontroller.margins import delay_margin

    s = _settings(design, delay, delay > 0)
    qd, qp = margin_poses(design)
    with one_blas_thread():
        cs = control.controller_settings(s)
        ctrl = Controller(control.settings_design_at(s, qd), cs)
        return delay_margin(ctrl, control.plant_linear_at(s, qp))


def margins(size: str) -> dict[tuple[str, float], Any]:
    """(design, compensated delay [samples]) -> its delay margin, for every design delay the
    runs of ``size`` use (the offline work of the study)."""
    keys = {(d, x if c else 0.0) for d, x, c in _grid(size)}
    return {k: margin(*k) for k in sorted(keys)}


def frozen_rho(r: RunRecord) -> float:
    """The run's frozen-loop spectral radius with its delayed plant at the final pose: the
    design at home for a fixed design, at the final pose for a schedule."""
    key = "frozen_rho_end" if r.spec.settings.schedule == "fixed" else "rho_matched_end"
    v = r.info.get(key, math.nan)
    return float(v) if isinstance(v, int | float) else math.nan


def _margin_cell(m: Any) -> str:
    if m is None:
        return "—"
    if not m.stable:
        return f"unstable at its own (ρ {m.rho:.4f})"
    hi = "∞" if math.isinf(m.delay) else f"{m.delay / m.Ts:.3f}"
    return f"{m.low / m.Ts:.3f} – {hi}" if m.design > 0 else hi


def _merit(r: RunRecord) -> float:
    """The plotted figure of merit: k2 [mrad] on the joint test, max e [mm] on the line."""
    return (r.value("k2") * MRAD if r.spec.settings.scenario == "joint"
            else r.value("ee_error_max") * MM)


def render(records: list[RunRecord], fig_dir: pathlib.Path, size: str) -> StudyResult:
    """Figure: per design, its figure of merit against the delay (uncompensated, compensated),
    diverged runs marked at the top, the uncompensated margin as a line; table of every run."""
    mg = margins(size)
    designs = [d for d in DESIGNS if by_tag(records, design=d)]
    fig, ax = figure(1, len(designs), w=4.4 * len(designs) + 1.0, h=4.0)
    for j, d in enumerate(designs):
        a = ax[0, j]
        ideal = [r for r in by_tag(records, design=d, sensors="ideal")
                 if isinstance(r.spec.tags["delay"], float)]
        joint = DESIGNS[d][1]["scenario"] == "joint"
        done = [_merit(r) for r in ideal if r.ok] or [1.0]
        top = max(done) * (3.0 if joint else 1.1)
        for c, style, lab in ((False, {"color": "C0", "marker": "o", "zorder": 3},
                               "uncompensated"),
                              (True, {"color": "C1", "marker": "s", "ls": "--"},
                               "compensated (design_delay = delay)")):
            rs = sorted([r for r in ideal if r.spec.tags["compensated"] == c
                         or r.spec.tags["delay"] == 0.0], key=lambda r: r.spec.tags["delay"])
            ok = [r for r in rs if r.ok]
            a.plot([r.spec.tags["delay"] for r in ok], [_merit(r) for r in ok], label=lab,
                   **style)
            grow = [r for r in ok if growth(r) is not None]
            if grow:
                a.plot([r.spec.tags["delay"] for r in grow], [_merit(r) for r in grow], "o",
                       mfc="none", mec="C3", ms=13, mew=1.5, label="completes, still growing")
            bad = [r for r in rs if not r.ok]
            if bad:
                a.plot([r.spec.tags["delay"] for r in bad], [top] * len(bad), "x",
                       color=style["color"], ms=10, mew=2,
                       label=f"{lab}: diverged" if c else "diverged")
        m0 = mg.get((d, 0.0))
        if m0 is not None and math.isfinite(m0.delay):
            a.axvline(m0.samples, color="C0", ls=":", lw=1.2)
            a.axvspan(m0.samples, max(DELAYS) * 1.05, color="C3", alpha=0.07)
            a.text(m0.samples, 0.03, f" margin {m0.samples:.3f} Ts", color="C0", fontsize=8,
                   transform=a.get_xaxis_transform())
        if joint:
            a.set_yscale("log")
        a.set_xlabel("actuation delay [samples of Ts = 1 ms]")
        a.set_ylabel("k2 [mrad]" if joint else "max e [mm]")
        test = "joint test" if joint else "line T = 1 s"
        a.set_title(f"{d}: {test}", fontsize=9)
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=7, loc="best")
    path = save(fig, fig_dir / "study_realtime.png")

    def order(r: RunRecord) -> tuple[Any, ...]:
        t = r.spec.tags
        dl = t["delay"] if isinstance(t["delay"], float) else 9.0
        return (list(DESIGNS).index(t["design"]), t["sensors"] != "ideal",
                list(SENSORS).index(t["sensors"]), dl, t["compensated"])

    recs = sorted(records, key=order)
    rows, cells = [], []
    for r in recs:
        t = r.spec.tags
        dl = t["delay"]
        m = mg.get((t["design"], dl if t["compensated"] else 0.0)) if isinstance(
            dl, float) else mg.get((t["design"], 0.0))
        row = {"label": r.spec.label, **t, "ok": r.ok, "t_end": r.t_end,
               "growing": r.ok and growth(r) is not None,
               "scenario": r.spec.settings.scenario,
               **{f"delay_{q}": r.info.get(f"actuation_delay_{q}", math.nan)
                  for q in ("median", "p99", "max")},
               "frozen_rho": frozen_rho(r),
               "margin": m.samples if m is not None else math.nan,
               "margin_low": m.low / m.Ts if m is not None else math.nan,
               **{k: r.value(k) for k in ("k1", "k2", "ee_error_max")}}
        rows.append(row)
        joint = r.spec.settings.scenario == "joint"
        cells.append([t["design"], "yes" if t["compensated"] else "no",
                      dl if isinstance(dl, str) else f"{dl:g}", t["sensors"], status_cell(r),
                      num(r.value("k1") if joint else math.nan, MRAD),
                      num(r.value("k2") if joint else math.nan, MRAD),
                      num(math.nan if joint else r.value("ee_error_max"), MM),
                      num(frozen_rho(r), 1.0, 6), _margin_cell(m)])
    table = markdown_table(["design", "compensated", "delay [Ts]", "sensors", "status",
                            "k1 [mrad]", "k2 [mrad]", "max e [mm]", "frozen ρ at end",
                            "stable delays [Ts]"], cells)
    notes = [
        "Figure: one panel per design; its figure of merit (k2 on the joint test, the max "
        "end-effector error on the line) against the actuation delay, uncompensated and "
        "compensated (the design model includes the delay); x at the top: the run diverged. "
        "Dotted line: the uncompensated design's delay margin (shaded beyond).",
        "Designs: " + "; ".join(f"**{k}** {v[2]}" for k, v in DESIGNS.items()) + ".",
        "Stable delays: the plant delays [samples] with a stable frozen loop "
        "(`pycontroller.margins.delay_margin`, to 0.01 Ts): up to the margin for an "
        "uncompensated design, the range around its own delay for a compensated one; on the "
        "nominal linear plant at the design's pose (home; the scheduled design at the joint "
        "test's final pose). Frozen ρ: the run's loop at its final pose with the delayed "
        "plant (the measured run: the median measured delay).",
        "Sensors: " + "; ".join(f"**{k}** " + (", ".join(f"{a} = {b:g}" for a, b in v.items())
                                                or "none") for k, v in SENSORS.items())
        + "; the sensor runs use the paper's design without delay and the operational-space "
        "design compensated for one sample. The drives are ideal: the current loop's lag is "
        "not modelled by the co-simulation (no setting), so it is left out.",
    ]
    if size == "full":
        notes.append("The `measured` run is paced (`realtime = true`): each step's torque "
                     "acts after that step's measured controller time. It is never cached and "
                     "measures the machine it runs on (here a shared 2-core machine), not the "
                     "model.")
    return StudyResult("realtime", "Real-time implementation: actuation delay and hardware "
                       "sensors (beyond the paper)", path, table, rows,
                       "The paper's controller acts at the sampling instant with ideal sensors; "
                       "its last paragraph reports a real-time implementation held up by the "
                       "hardware, with strain gauges and rotary encoders as the sensors.",
                       _ours(rows), notes)


def _fate(r: dict | None) -> str:
    if r is None:
        return "not run"
    if not r["ok"]:
        return f"diverges at {r['t_end']:.3f} s"
    return "completes but still grows" if r["growing"] else "holds"


def _ours(rows: list[dict]) -> str:
    """The verdict in words, from the measured rows."""
    parts = []
    p0 = first_row(rows, design="paper", delay=0.0, sensors="ideal")
    if p0 is not None:
        parts.append(f"The paper's design has a delay margin of **{p0['margin']:.3f} "
                     f"samples** ({p0['margin']:.3f} ms at Ts = 1 ms) on the linear plant at "
                     "home.")
    for d in DESIGNS:
        plain = [r for r in rows if r["design"] == d and r["sensors"] == "ideal"
                 and isinstance(r["delay"], float) and r["delay"] > 0 and not r["compensated"]]
        comp = [r for r in rows if r["design"] == d and r["sensors"] == "ideal"
                and isinstance(r["delay"], float) and r["delay"] > 0 and r["compensated"]]
        if not plain and not comp:
            continue
        line = f"{d}: uncompensated " + ", ".join(f"{r['delay']:g} Ts {_fate(r)}"
                                                  for r in plain)
        if comp:
            line += "; compensated " + ", ".join(f"{r['delay']:g} Ts {_fate(r)}"
                                                 for r in comp)
        parts.append(line + ".")
    unst = [r for r in rows if r["ok"] and r["frozen_rho"] > 1.0 and r["sensors"] == "ideal"
            and isinstance(r["delay"], float) and r["delay"] > 0]
    if unst:
        parts.append("Completed although the frozen loop at the final pose is unstable: "
                     + ", ".join(
            f"{r['design']} {'compensated' if r['compensated'] else 'uncompensated'} at "
            f"{r['delay']:g} Ts (ρ {r['frozen_rho']:.4f})" for r in unst)
            + ": completing this test is no proof of stability; the linear check at the end "
            "pose (unconstrained, no bounds) says it has no margin there.")
    pc = [r for r in rows if r["design"] == "paper" and r["compensated"] and not r["ok"]
          and r["sensors"] == "ideal"]
    if pc:
        parts.append("The paper's compensated design fails at " + ", ".join(
            f"{r['delay']:g} Ts (frozen ρ at the joint test's end {r['frozen_rho']:.4f})"
            for r in pc) + ": designed at home it is stable there with the delay, not at the "
            "end pose; the scheduled design, compensated at the pose in use, holds.")
    one = [r for r in rows if r["sensors"] == "ideal" and r["delay"] == 1.0 and r["compensated"]]
    held = [r["design"] for r in one if r["ok"] and not r["growing"]]
    if one:
        parts.append(
            "So a rig that writes the torque a sample late (the common embedded timing) "
            "cannot run the paper's controller as designed: it needs a design that includes "
            "the delay; " + (f"of the compensated designs, {' and '.join(held)} hold at "
                             "one sample" if held else "none of the compensated designs holds at "
                             "one sample") + ". A compensated design is stable only near the "
                     "delay it assumes (the stable ranges in the table), so the delay must be "
                     "known and constant: a fixed one-sample output latency, not a variable "
                     "computation time.")
    sens = [r for r in rows if r["sensors"] != "ideal"]
    if sens:
        parts.append("Sensors: " + "; ".join(
            f"{r['design']}{' (comp. 1 Ts)' if r['compensated'] else ''} with {r['sensors']} "
            + (_fate(r) if not r["ok"] else
               (f"k2 {r['k2'] * MRAD:.3g} mrad" if r["scenario"] == "joint"
                else f"max e {r['ee_error_max'] * MM:.3g} mm")) for r in sens) + ".")
    meas = first_row(rows, delay="measured")
    if meas is not None:
        med, p99 = meas["delay_median"], meas["delay_p99"]
        parts.append(f"With the measured controller time as the delay (one paced run: median "
                     f"{med / 1e-3:.3f} Ts, p99 {p99 / 1e-3:.3f} Ts on this machine) the "
                     f"paper's design {_fate(meas)} (frozen ρ at the median delay "
                     f"{meas['frozen_rho']:.4f})." + (
                         f" Its margin of {meas['margin']:.3f} Ts lies between the median and "
                         "the tail of its own computation time, so the "
                         "outcome of a paced run depends on the machine's load, run to run."
                         if med < meas["margin"] * 1e-3 < p99 else ""))
    return " ".join(parts)


#: The study, registered in ``cosim.studies.STUDIES``.
STUDIES = [Study("realtime", "Real-time implementation", "beyond", specs, render,
                 offline=margins)]
