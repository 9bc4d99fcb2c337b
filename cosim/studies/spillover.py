"""Spillover study: the controller designed on the paper's 1,2,2,1 / ERLS model against plants
with the modes it does not model.

``python -m cosim study spillover``. The paper's controller (one design at home) and the
scheduled one (designs along the path), both designed on the 1,2,2,1 mesh, on the joint and
straight-line tests against the plants 1,2,2,1, 2,2,2,2 and 4,4,4,4, each in the ERLS and the
energy-consistent formulation (``plant_elements``, ``plant_formulation``; the refined FMUs are
built once, ``cosim.plant_fmu``). A third, detuned controller (scheduled, unsquared weights,
observer measurement-noise std 3e-4 rad; ERLS plants only) shows what it takes to survive.

Table: stability, k1, k2, max end-effector error, the residual vibration after the motion and
the frozen-loop spectral radius: the controller's design (at home for the paper's controller,
at the final pose for the scheduled ones) on the linearization of the run's *plant* at the
test's final pose. Text: the sampled gain at the Nyquist frequency from torque to gauge of each
mesh, which says why.

Units: k1, k2 in mrad, residual RMS of u1, u18 in µrad, end-effector error in mm.
"""

from __future__ import annotations

import math
import pathlib
from typing import Any

import numpy as np

from cosim.runner import RunRecord, RunSpec
from cosim.settings import FORMULATIONS, make_settings
from cosim.studies.common import (
    CONFIGS,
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
from cosim.units import MM, MRAD, URAD

#: Plant meshes (the first is the design model's).
PLANTS: tuple[str, ...] = ("1,2,2,1", "2,2,2,2", "4,4,4,4")
#: The design model's mesh.
MODEL = PLANTS[0]
#: Controllers: name -> (settings, description).
CONTROLLERS: dict[str, tuple[dict[str, Any], str]] = {
    "paper": (CONFIGS["fixed"][0], CONFIGS["fixed"][1]),
    "scheduled": (CONFIGS["scheduled"][0], CONFIGS["scheduled"][1]),
    "detuned": ({**CONFIGS["scheduled"][0], "weight_convention": "unsquared",
                 "obs_meas_std": 3e-4},
                "scheduled, weights unsquared and observer measurement-noise std 3e-4 rad "
                "(slower observer, lower loop gain)"),
}
SCENARIOS = ("joint", "cartesian")


def specs(size: str) -> list[RunSpec]:
    """Every run (the detuned controller on the ERLS plants only); ``reduced``: the paper's
    controller on the joint test, ERLS, plants 1,2,2,1 and 2,2,2,2."""
    out = []
    for sc in SCENARIOS:
        for ctl, (values, _) in CONTROLLERS.items():
            for form in FORMULATIONS if ctl != "detuned" else FORMULATIONS[:1]:
                for mesh in PLANTS:
                    if size != "full" and not (sc == "joint" and ctl == "paper"
                                               and form == FORMULATIONS[0]
                                               and mesh in PLANTS[:2]):
                        continue
                    s = make_settings({"scenario": sc, **values, "model_elements": MODEL,
                                       "plant_elements": mesh, "plant_formulation": form})
                    out.append(RunSpec(f"{sc}/{ctl}/{form}/{mesh}", s,
                                       {"scenario": sc, "controller": ctl, "formulation": form,
                                        "plant": mesh}))
    return out


def frozen_rho(r: RunRecord) -> float:
    """Frozen-loop spectral radius at the final pose on the run's plant: the design in use
    there (home for the fixed design, the final pose for a schedule)."""
    key = "frozen_rho_end" if r.spec.settings.schedule == "fixed" else "rho_matched_end"
    v = r.info.get(key, math.nan)
    return float(v) if isinstance(v, int | float) else math.nan


def nyquist_gains(meshes: tuple[str, ...] = PLANTS, Ts: float = 1e-3) -> dict[str, float]:
    """|G(z = -1)| [rad/(N m)] from tau1 to gauge 1 of the ZOH-sampled linearization at home,
    per mesh: how much the sampled plant responds at the Nyquist frequency, where the design
    model (1,2,2,1) has almost nothing."""
    from cosim import control
    from cosim.settings import parse_mesh
    from pycontroller.prediction import discretize

    out = {}
    for m in meshes:
        lin = control.linear_model_at(np.array(control.design_pose(make_settings({}))),
                                      parse_mesh(m))
        d = discretize(lin, Ts)
        g = d.C @ np.linalg.solve(-np.eye(d.A.shape[0]) - d.A, d.B)
        out[m] = float(abs(g[0, 0]))
    return out


def dominant_eigenvalues(meshes: tuple[str, ...] = PLANTS) -> dict[str, complex]:
    """The eigenvalue of largest modulus of the paper's frozen loop (design at home on the
    model mesh, plant linearized at home on each mesh)."""
    from cosim import control
    from cosim.settings import parse_mesh
    from pycontroller import Controller
    from pycontroller.closed_loop import closed_loop_matrix
    from pycontroller.prediction import discretize

    s = make_settings({"model_elements": MODEL})
    cs = control.controller_settings(s)
    q = control.design_pose(s)
    ctrl = Controller(control.design_at(q, cs, parse_mesh(MODEL)), cs)
    out = {}
    for m in meshes:
        ev = np.linalg.eigvals(closed_loop_matrix(
            ctrl, discretize(control.linear_model_at(q, parse_mesh(m)), s.Ts)))
        out[m] = complex(ev[int(np.argmax(np.abs(ev)))])
    return out


def _row(r: RunRecord) -> list[str]:
    tg = r.spec.tags
    m = r.merit
    return [tg["scenario"], tg["controller"], tg["formulation"], tg["plant"], status_cell(r),
            num(m.get("k1", math.nan) if r.ok else math.nan, MRAD), num(r.value("k2"), MRAD),
            num(r.value("ee_error_max"), MM), num(r.value("residual_rms_u1"), URAD),
            num(r.value("residual_rms_u18"), URAD), num(frozen_rho(r), 1.0, 5)]


def render(records: list[RunRecord], fig_dir: pathlib.Path, size: str) -> StudyResult:
    """Figure: joint error (joint test) and end-effector error (straight line) of each
    controller on the three ERLS plants; table of every run; the verdict in words."""
    fig, ax = figure(2, len(CONTROLLERS), h=3.0)
    for i, sc in enumerate(SCENARIOS):
        for j, ctl in enumerate(CONTROLLERS):
            a = ax[i, j]
            shown = []
            for k, mesh in enumerate(PLANTS):
                rs = by_tag(records, scenario=sc, controller=ctl, plant=mesh,
                            formulation=FORMULATIONS[0])
                if not rs:
                    continue
                r = rs[0]
                shown.append(r)
                y = MRAD * joint_error(r) if sc == "joint" else MM * r.signals.get(
                    "ee_error", np.zeros(0))
                plot_signal(a, r, y, f"plant {mesh}", color=f"C{k}", lw=1.0)
            what = "||q_D - q|| [mrad]" if sc == "joint" else "e = ||C - C_D|| [mm]"
            a.set_title(f"{ctl}, {sc} test: {what}", fontsize=9)
            a.set_xlabel("t [s]")
            a.grid(alpha=0.3)
            if sc == "joint":
                mark_k2(a, shown)
            if a.lines:
                a.legend(fontsize=8)
    path = save(fig, fig_dir / "study_spillover.png")
    order = {c: i for i, c in enumerate(CONTROLLERS)}
    recs = sorted(records, key=lambda r: (r.spec.tags["scenario"] != "joint",
                                          order[r.spec.tags["controller"]],
                                          r.spec.tags["formulation"],
                                          PLANTS.index(r.spec.tags["plant"])))
    table = markdown_table(
        ["test", "controller", "plant equations", "plant mesh", "status", "k1 [mrad]",
         "k2 [mrad]", "max e [mm]", "resid. RMS u1 [µrad]", "resid. RMS u18 [µrad]",
         "frozen ρ at end"], [_row(r) for r in recs])
    rows = [{"label": r.spec.label, **r.spec.tags, "ok": r.ok, "t_end": r.t_end,
             "frozen_rho": frozen_rho(r), "wall": r.info.get("wall", math.nan),
             **{k: r.value(k) for k in ("k1", "k2", "ee_error_max", "residual_rms_u1",
                                        "residual_rms_u18")}} for r in recs]
    gains = nyquist_gains()
    eig = dominant_eigenvalues()
    notes = ["Figure: columns = controller, rows = test; ERLS plants 1,2,2,1 (the design "
             "model's mesh), 2,2,2,2 and 4,4,4,4; x marks where a run diverged and was "
             "stopped.",
             "Controllers: " + "; ".join(f"**{k}** {v[1]}" for k, v in CONTROLLERS.items())
             + f". Every design is on the {MODEL} mesh with the ERLS linearization; u1 and u18 "
             "are read at the tips of links 1 and 4 on every plant mesh.",
             "Frozen ρ: spectral radius of the unconstrained loop of the design in use at the "
             "final pose (home for the paper's, the final pose for the scheduled ones) with the "
             "plant's own linearization there (> 1: unstable)."]
    return StudyResult("spillover", "Spillover: the 1,2,2,1 design against refined and "
                       "energy-consistent plants (beyond the paper)", path, table, rows,
                       "The paper designs and tests its controller on the same 1,2,2,1 ERLS "
                       "model; it does not test it on a plant with more modes.",
                       _ours(rows, gains, eig), notes)


def _fate(r: dict | None) -> str:
    if r is None:
        return "not run"
    return ("completes" if r["ok"] else f"diverges at {r['t_end'] * 1e3:.0f} ms") + \
        f" (ρ {r['frozen_rho']:.3f})"


def _ours(rows: list[dict], gains: dict[str, float], eig: dict[str, complex]) -> str:
    """The verdict in words, from the measured rows."""
    parts = []
    for ctl in CONTROLLERS:
        fates = []
        for mesh in PLANTS[1:]:
            for form in FORMULATIONS:
                r = first_row(rows, scenario="joint", controller=ctl, plant=mesh, formulation=form)
                if r is not None:
                    fates.append(f"{mesh}/{form} {_fate(r)}")
        parts.append(f"Joint test, {ctl} controller on the refined plants: " + "; ".join(fates)
                     + ".")
    refined = [r for r in rows if r["controller"] == "paper" and r["plant"] != MODEL]
    surv = [r for r in refined if r["ok"]]
    parts.append("**The paper's design does not survive spillover**." if not surv else
                 f"The paper's design completes {len(surv)} of its {len(refined)} "
                 "refined-plant runs")
    ratio = {m: gains[m] / gains[MODEL] for m in PLANTS[1:]} if gains.get(MODEL) else {}
    parts.append(
        "Why: the 1,2,2,1 model has almost no response at the Nyquist frequency (500 Hz at "
        f"Ts = 1 ms): |G(z = -1)| from tau1 to u1 is {gains.get(MODEL, math.nan):.3g} rad/(N m), "
        "against " + ", ".join(f"{gains[m]:.3g} on {m} ({ratio[m]:.0f} times more)"
                               for m in PLANTS[1:] if m in ratio)
        + ". The refined meshes' modes above 500 Hz alias onto the Nyquist frequency, where "
        "the paper's tuning (squared weights, an observer that trusts the gauges to 1e-5 rad) "
        "has a high loop gain. The dominant eigenvalue of its frozen loop at home is "
        + ", ".join(f"{eig[m].real:.3f}{eig[m].imag:+.3f}j on {m}" for m in PLANTS)
        + (": on the refined plants a real eigenvalue below -1, the torque alternating sign "
           "every step and growing." if all(eig[m].real < -1 and abs(eig[m].imag) < 1e-9
                                             for m in PLANTS[1:]) else "."))
    pairs = [(first_row(rows, scenario=sc, controller=c, plant=m, formulation=FORMULATIONS[0]),
              first_row(rows, scenario=sc, controller=c, plant=m, formulation=f))
             for sc in SCENARIOS for c in CONTROLLERS for m in PLANTS for f in FORMULATIONS[1:]]
    same = all(a["ok"] == b["ok"] for a, b in pairs if a and b)
    parts.append("The consistent formulation gives the same outcome as ERLS in every case "
                 "(the linearization at rest is the same; the energy drift of ERLS is too "
                 "slow to matter in 1 s)." if same else
                 "The consistent formulation changes the outcome of some runs (see the table).")
    det = [r for r in rows if r["controller"] == "detuned"]
    if det:
        ok = sum(r["ok"] for r in det)
        m0 = first_row(rows, scenario="cartesian", controller="detuned", plant=MODEL,
                  formulation=FORMULATIONS[0])
        m1 = first_row(rows, scenario="cartesian", controller="detuned", plant=PLANTS[1],
                  formulation=FORMULATIONS[0])
        bad = [r for r in det if not r["ok"]]
        line = f"The detuned controller completes {ok} of its {len(det)} runs"
        if m0 and m1 and m0["ok"] and m1["ok"]:
            line += (f"; on the straight line its max end-effector error is "
                     f"{m0['ee_error_max'] * MM:.3f} mm on the design mesh and "
                     f"{m1['ee_error_max'] * MM:.3f} mm on 2,2,2,2 (the paper's 0.602 mm on "
                     "its own plant)")
        line += (". " + "; ".join(f"It diverges on the {r['scenario']} test against "
                                  f"{r['plant']} at {r['t_end']:.2f} s (frozen ρ "
                                  f"{r['frozen_rho']:.3f})" for r in bad) + "." if bad else ".")
        parts.append(line + " A lower loop gain at high frequency (a slower observer, "
                     "unsquared weights) is what it takes to survive the modes the design "
                     "model lacks, at the price of accuracy" + (", and on the finest plant it "
                                                                 "is not yet enough." if bad
                                                                 else "."))
    return " ".join(parts)


#: The study, registered in ``cosim.studies.STUDIES``.
STUDIES = [Study("spillover", "Spillover: refined and consistent plants", "beyond", specs,
                 render, own_pairing=True)]
