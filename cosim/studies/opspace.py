"""Operational-space study: the paper's configuration and the ``opspace`` preset side by side
on every test (joint test, straight lines at T = 0.8 s (the tuning line), 1 s and 0.5 s, the
robustness plants with torque noise), with the frozen-loop margins and the offline bound.

The preset's values come from :data:`cosim.presets.PRESETS`; the tuning procedure is
:mod:`cosim.studies.opspace_tuning`, the margins :mod:`cosim.studies.opspace_margins`, the
bound :mod:`pycontroller.preview_bound`.
"""

from __future__ import annotations

import copy
import math
import pathlib
from functools import lru_cache
from typing import Any

import numpy as np

from cosim.presets import preset_values
from cosim.runner import RunRecord, RunSpec
from cosim.settings import Settings, make_settings
from cosim.studies.common import (
    Study,
    StudyResult,
    by_tag,
    figure,
    markdown_table,
    num,
    plot_signal,
    save,
    status_cell,
)
from cosim.studies.opspace_margins import (
    ROBUSTNESS_PLANTS,
    SPLIT_LOOPS,
    bank_pose_radii,
    loop_radii,
    margins,
    mismatch_split,
    worst_over,
)
from cosim.units import MM, MRAD

#: Span [s] of each line the offline bound covers, from the start, where the largest error
#: occurs: over 0.15 s the bound equals the one over 0.3 s to 3 digits (0.00735 and 0.0293 mm)
#: and its two LPs take 10 s instead of 93 s.
SPAN = 0.15

#: Configurations compared: name -> settings (the paper's = the defaults).
def configs() -> dict[str, dict[str, Any]]:
    """``paper`` (the defaults), ``opspace`` (the preset), ``opspace-adaptive`` (the preset
    with the identifying model bank) and ``opspace-robust`` (the preset whose frozen loop is
    stable on every robustness plant)."""
    return {"paper": {}, "opspace": preset_values("opspace"),
            "opspace-adaptive": preset_values("opspace-adaptive"),
            "opspace-robust": preset_values("opspace-robust")}


#: The robustness runs' reference: ``opspace-adaptive``'s law without its bank, designed on
#: each plant's own E and m (what a perfect identification would give the bank).
ORACLE = "opspace-adaptive's law on the plant's E, m"


def oracle_values() -> dict[str, Any]:
    """The settings of :data:`ORACLE` (its runs add the plant's scales to the design's)."""
    return {**preset_values("opspace-adaptive"), "model_bank": 0}


#: The test poses the robustness runs (joint test) visit.
JOINT_POSES = ("home", "joint end")

#: The tests: name -> settings. Targets of the preset in the comments.
TESTS: dict[str, dict[str, Any]] = {
    "joint": {"scenario": "joint"},                               # k2 <= 0.1 mrad
    "line T=0.8 s": {"scenario": "cartesian", "T": 0.8},          # the tuning line
    "line T=1 s": {"scenario": "cartesian", "T": 1.0},            # max e <= 0.3 mm
    "line T=0.5 s": {"scenario": "cartesian", "T": 0.5},          # max e <= 1.0 mm
}
#: Targets: test -> (figure of merit, bound).
TARGETS: dict[str, tuple[str, float]] = {
    "joint": ("k2", 1.0e-4), "line T=1 s": ("ee_error_max", 3.0e-4),
    "line T=0.5 s": ("ee_error_max", 1.0e-3),
}


#: Plants other than the design model's (1,2,2,1 / erls): name -> pairing settings. Both
#: configurations keep their design on the 1,2,2,1 / erls model.
PAIRED_PLANTS: dict[str, dict[str, Any]] = {
    "2,2,2,2 / erls": {"plant_elements": "2,2,2,2"},
    "4,4,4,4 / erls": {"plant_elements": "4,4,4,4"},
    "1,2,2,1 / consistent": {"plant_formulation": "consistent"},
    "4,4,4,4 / consistent": {"plant_elements": "4,4,4,4", "plant_formulation": "consistent"},
}
#: The tests run on each of :data:`PAIRED_PLANTS`.
PAIRED_TESTS = ("joint", "line T=1 s")


#: Length of a robustness run [s]: the joint test (ramps over 0.5 s) held to 3 s. At the
#: test's own 1 s the noise response of the slowest closed-loop modes (time constants
#: 0.9-1.7 s) is still building up, so a stable loop looks like a growing one, and a
#: saturated oscillation that the noise starts after 1.5-2.5 s is not seen (docs/controller.md).
ROBUST_DURATION = 3.0


def robust_settings(values: dict[str, Any], e_scale: float, m_scale: float, seed: int,
                    known: bool = False, duration: float = ROBUST_DURATION) -> Settings:
    """A robustness run of the configuration ``values``: the joint test held to ``duration``
    [s] on the plant with E and m scaled, torque noise PSD 1e-4 with ``seed``; ``known``: the
    design model built on the plant's own E and m (what a perfect identification would
    give)."""
    design = {"design_E_scale": e_scale, "design_m_scale": m_scale} if known else {}
    return make_settings({**values, "scenario": "joint", "duration": duration,
                          "plant_E_scale": e_scale, "plant_m_scale": m_scale,
                          "torque_noise": True, "torque_psd": 1e-4, "seed": seed, **design})


def opspace_specs(size: str) -> list[RunSpec]:
    """Every test for each configuration, and the robustness runs (joint test, each plant
    of :data:`ROBUSTNESS_PLANTS` with torque noise PSD 1e-4, seeds 0-3; reduced: T = 1 s
    and one robustness run per configuration), also for :data:`ORACLE` (designed on each
    plant's own E and m)."""
    tests = TESTS if size == "full" else {"line T=1 s": TESTS["line T=1 s"]}
    plants = ROBUSTNESS_PLANTS if size == "full" else {"E -20 %": ROBUSTNESS_PLANTS["E -20 %"]}
    seeds = range(4) if size == "full" else (0,)
    out = []
    for c, values in configs().items():
        for t, tv in tests.items():
            out.append(RunSpec(f"{c}/{t}", make_settings({**values, **tv}),
                               {"config": c, "test": t}))
        oracle = ((ORACLE, oracle_values(), True),) if c == "opspace-adaptive" else ()
        for name, vals, known in ((c, values, False), *oracle):
            for p, (e, m) in plants.items():
                for seed in seeds:
                    out.append(RunSpec(f"{name}/robust/{p}/{seed}",
                                       robust_settings(vals, e, m, seed, known),
                                       {"config": name, "test": "robust", "plant": p,
                                        "seed": seed}))
        for p, pv in (PAIRED_PLANTS if size == "full" else {}).items():
            for t in PAIRED_TESTS:
                out.append(RunSpec(f"{c}/paired/{p}/{t}", make_settings(
                    {**values, **TESTS[t], **pv}), {"config": c, "test": "paired",
                                                    "plant": p, "on": t}))
    return out


def bound_rows(size: str) -> tuple[list[list[str]], list[dict[str, Any]]]:
    """:func:`_bound_rows` of ``size``, computed once per process (its inputs are the code's
    own: the size says everything); a copy of the caller's."""
    return copy.deepcopy(_bound_memo(size))


@lru_cache(maxsize=2)
def _bound_memo(size: str) -> tuple[list[list[str]], list[dict[str, Any]]]:
    return _bound_rows(size)


def _bound_rows(size: str) -> tuple[list[list[str]], list[dict[str, Any]]]:
    """The offline bound on the T = 1 s and 0.5 s lines over their first :data:`SPAN` (reduced:
    T = 1 s, 0.05 s): a lower bound of the whole motion's (the max over a part of the motion
    is at most the max over all of it), torques bounded by the paper's peak torque on that
    line (0.3 N m at T = 1 s, 1.2 N m at T = 0.5 s)."""
    from cosim import control
    from cosim.scenarios import build
    from cosim.trajectories import rigid_jacobians
    from pycontroller.prediction import discretize
    from pycontroller.preview_bound import preview_bound

    cases = ((1.0, SPAN, 0.3), (0.5, SPAN, 1.2)) if size == "full" else ((1.0, 0.05, 0.3),)
    rows, data = [], []
    for T, span, tau_max in cases:
        s = make_settings({"scenario": "cartesian", "T": T, "duration": span}, check_fmu=False)
        sc = build(s)
        N = sc.n_steps
        q_D = sc.q_D[:N + 1]
        poses = control.path_poses(q_D, math.radians(2.0))
        models = [discretize(control.linear_model_at(q), s.Ts) for q in poses]
        idx = np.array([int(np.argmin(np.linalg.norm(poses - q_D[k], axis=1)))
                        for k in range(N)])
        _, J = rigid_jacobians(q_D)
        lay = control.state_layout(s)
        b = preview_bound(models, idx, lay.join(q=q_D[0]), q_D, J, tau_max=tau_max)
        rows.append([f"T = {T:g} s", f"0-{span:g} s", f"{tau_max:g}", num(b.bound, MM, 3),
                     num(b.achieved, MM, 3)])
        data.append({"T": T, "span": span, "tau_max": tau_max, "bound": b.bound,
                     "achieved": b.achieved})
    return rows, data


#: Start [s] of "after the motion" in a robustness run (the joint test's ramps end at 0.5 s).
AFTER_MOTION = 0.6


def torques_after_motion(r: RunRecord) -> np.ndarray:
    """(k, 2) |tau1|, |tau2| [N m] of the steps at t >= :data:`AFTER_MOTION`."""
    s = r.signals
    return np.abs(np.column_stack([s["tau1"], s["tau2"]]))[s["t"] >= AFTER_MOTION]


def steps_at_bound(r: RunRecord, tau_max: float) -> int:
    """Steps after the motion (:data:`AFTER_MOTION`) with a torque at its bound: a loop held
    only by the bound (a bounded oscillation), not a stable one."""
    if not math.isfinite(tau_max):
        return 0
    return int(np.sum(np.any(torques_after_motion(r) >= tau_max * (1 - 1e-9), axis=1)))


def opspace_render(records: list[RunRecord], fig_dir: pathlib.Path,
                   size: str) -> StudyResult:
    """Figure: end-effector error on the lines and u1 on the joint test, both
    configurations; tables: the tests, the robustness runs, the margins, the bound."""
    cfgs = list(configs())
    tests = [t for t in TESTS if by_tag(records, test=t)]
    fig, ax = figure(1, max(2, len(tests)), h=3.0)
    rows, data = [], []
    for j, t in enumerate(tests):
        a = ax[0, j]
        for c in cfgs:
            r = by_tag(records, config=c, test=t)[0]
            if t == "joint":
                g = r.signals["true_u1"] if "true_u1" in r.signals else np.zeros(0)
                plot_signal(a, r, MRAD * g, c, lw=0.8)
                a.set_ylabel("u1 [mrad]")
            else:
                plot_signal(a, r, MM * r.signals["ee_error"], c, lw=0.8)
                a.set_ylabel("|C - C_D| [mm]")
            target = TARGETS.get(t)
            met = "—"
            if target is not None and r.ok:
                met = "yes" if r.value(target[0]) <= target[1] else "no"
            rows.append([c, t, status_cell(r), num(r.value("ee_error_max"), MM),
                         num(r.value("ee_error_t_max"), 1.0, 3), num(r.value("k1"), MRAD),
                         num(r.value("k2"), MRAD),
                         num(max(r.value("peak_tau1"), r.value("peak_tau2")), 1.0),
                         num(r.value("latency_cpu_p999"), 1e6), met])
            data.append({"config": c, "test": t, "ok": r.ok,
                         **{k: r.value(k) for k in ("ee_error_max", "k1", "k2",
                                                   "latency_cpu_p999")}})
        a.set_title(t, fontsize=9)
        a.set_xlabel("t [s]")
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    path = save(fig, fig_dir / "study_opspace.png")
    table = markdown_table(["config", "test", "status", "max e [mm]", "t of max e [s]",
                            "k1 [mrad]", "k2 [mrad]", "peak torque [N m]",
                            "controller CPU p99.9 [µs]", "target met"], rows)
    rob_rows = []
    for c, values in {**configs(), ORACLE: oracle_values()}.items():
        tau_max = float(values.get("tau_max", math.inf))
        for p in ROBUSTNESS_PLANTS:
            rs = by_tag(records, config=c, test="robust", plant=p)
            if not rs:
                continue
            done = [r for r in rs if r.ok and status_cell(r) == "ok"]
            held = [steps_at_bound(r, tau_max) for r in done]
            stable = [r for r, h in zip(done, held, strict=True) if h == 0]
            k2 = [r.value("k2") for r in rs if r.ok]
            rob_rows.append([c, p, f"{len(done)}/{len(rs)}", f"{len(stable)}/{len(rs)}",
                             str(max(held)) if held else "—",
                             num(max(k2), MRAD) if k2 else "—",
                             ", ".join(f"{r.t_end:.3f}" for r in rs if not r.ok) or "—"])
            data.append({"config": c, "test": "robust", "plant": p, "runs": len(rs),
                         "completed": len(done), "ok": len(stable)})
    rob = markdown_table(["config", "plant (torque noise PSD 1e-4)",
                          "completed, not growing", "stable (no torque at its bound after "
                          "the motion)", "most steps at the bound after the motion",
                          "worst k2 [mrad]", "stopped at [s]"], rob_rows)
    pair_rows = []
    for c in cfgs:
        for p in PAIRED_PLANTS:
            for t in PAIRED_TESTS:
                rs = by_tag(records, config=c, test="paired", plant=p, on=t)
                if not rs:
                    continue
                r = rs[0]
                pair_rows.append([c, p, t, status_cell(r), num(r.value("ee_error_max"), MM),
                                  num(r.value("k1"), MRAD), num(r.value("k2"), MRAD),
                                  num(r.value("residual_rms_u1"), 1e6)])
                data.append({"config": c, "test": "paired", "plant": p, "on": t, "ok": r.ok,
                             "stable": r.ok and status_cell(r) == "ok"})
    pair = markdown_table(["config", "plant", "test", "status", "max e [mm]", "k1 [mrad]",
                           "k2 [mrad]", "resid. RMS u1 [µrad]"], pair_rows)
    mar_rows = []
    for c, values in configs().items():
        mg = margins(values, with_gain=size == "full")
        for pose, rho in mg.nominal.items():
            lo, hi = mg.gain[pose]
            mar_rows.append([c, pose, f"{rho:.6f}",
                             "unstable" if rho >= 1 else f"{lo:.3g} – {hi:.3g}"])
        worst = max(mg.robust, key=mg.robust.get)
        mar_rows.append([c, f"home, worst robustness plant ({worst})",
                         f"{mg.robust[worst]:.6f}", "—"])
        data.append({"config": c, "test": "margins", "nominal": mg.nominal,
                     "gain": mg.gain, "robust": mg.robust})
    mar = markdown_table(["config", "plant at", "frozen-loop spectral radius",
                          "stable plant-gain factors"], mar_rows)
    split_rows = []
    for c, values in configs().items():
        radii = loop_radii(values)
        off = {k: v for k, v in radii.items() if k[0] != "nominal"}
        (wp, wpose) = max(off, key=off.get)
        split_rows.append([c, f"worst of the 6 plants x 4 test poses: {wp}, {wpose}",
                           SPLIT_LOOPS["as run"], f"{off[(wp, wpose)]:.6f}", "—"])
        worst = max(ROBUSTNESS_PLANTS, key=lambda p: radii[(p, "home")])
        e, m = ROBUSTNESS_PLANTS[worst]
        for loop, (z, f) in mismatch_split(values, e, m).items():
            split_rows.append([c, f"{worst} at home", f"{loop}: {SPLIT_LOOPS[loop]}",
                               f"{z:.6f}", f"{f:.1f}"])
        data.append({"config": c, "test": "loop radii",
                     "radii": {f"{p} / {q}": v for (p, q), v in radii.items()}})
    split = markdown_table(["config", "plant, pose", "loop (what is on the design model)",
                            "largest |z|", "its frequency [Hz]"], split_rows)
    bank_rows = []
    for c, values in configs().items():
        if not values.get("model_bank"):
            continue
        per_pose = bank_pose_radii(values)
        radii_b, radii_j = worst_over(per_pose), worst_over(per_pose, JOINT_POSES)
        for p, by_scale in radii_b.items():
            rs = by_tag(records, config=c, test="robust", plant=p) if p != "nominal" else []
            ended = [float(r.info["bank_final_E_scale"]) for r in rs
                     if isinstance(r.info.get("bank_final_E_scale"), int | float)]
            stable_e = [e for e, rho in by_scale.items() if rho < 1.0]
            bank_rows.append([c, p, ", ".join(f"{e:.3f}" for e in stable_e) or "none",
                              ", ".join(f"{e:.3f}" for e in ended) or "—",
                              ", ".join(f"{radii_j[p][e]:.5f}" for e in ended) or "—",
                              ", ".join(f"{by_scale[e]:.5f}" for e in ended) or "—"])
            data.append({"config": c, "test": "bank", "plant": p,
                         "radii": {f"{e:.4f}": v for e, v in by_scale.items()},
                         "radii_joint_poses": {f"{e:.4f}": v for e, v in radii_j[p].items()},
                         "ended": ended})
    bank = markdown_table(["config", "plant", "bank designs (E scale) with a stable frozen "
                           "loop at all 4 test poses", "design each robustness run ended "
                           "with (seeds 0-3)", "its radius at the joint test's poses (home, "
                           "joint end)", "its worst radius over the 4 test poses"], bank_rows)
    b_rows, b_data = bound_rows(size)
    data += [{"test": "bound", **d} for d in b_data]
    bnd = markdown_table(["line", "span", "torque bound [N m]", "bound [mm]",
                          "LP solution's max e [mm]"], b_rows)
    tables = "\n\n".join([table, "Robustness (joint test):", rob,
                          "Refined-mesh and energy-consistent plants (both designs on the "
                          "1,2,2,1 / erls model):", pair,
                          "Frozen-loop margins (linear, design at home):", mar,
                          "Robust stability of the frozen loop, and which part of the "
                          "controller fails on the worst robustness plant (observer and law "
                          "each also designed on the plant's own model):", split,
                          "The adaptive preset's model bank: which designs stabilize each "
                          "plant (frozen loop, worst of the 4 test poses), and the one the "
                          "identification chose:", bank,
                          "Offline optimal-control bound (linearized plant, path known):",
                          bnd])
    by = {(d["config"], d["test"]): d for d in data if "ee_error_max" in d}

    def fig_of(c: str, t: str, k: str, scale: float) -> str:
        d = by.get((c, t))
        return num(d[k], scale) if d else "—"

    rob_ok = {c: (sum(d["ok"] for d in data if d.get("test") == "robust" and d["config"] == c),
                  sum(d["runs"] for d in data if d.get("test") == "robust" and d["config"] == c))
              for c in [*cfgs, ORACLE]}
    paired = {c: (sum(d["stable"] for d in data if d.get("test") == "paired"
                      and d["config"] == c),
                  sum(1 for d in data if d.get("test") == "paired" and d["config"] == c))
              for c in cfgs}
    hp = configs()["opspace"].get("Hp", 10)
    ada = configs()["opspace-adaptive"]
    hp_a, n_a, r_a = ada["Hp"], ada["model_bank"], ada["model_bank_ratio"]
    ours = (f"The preset weighs C − C_D over Hp = {hp} steps. On the T = 1 s line its max "
            f"end-effector error is {fig_of('opspace', 'line T=1 s', 'ee_error_max', MM)} mm "
            f"against {fig_of('paper', 'line T=1 s', 'ee_error_max', MM)} mm for the paper's "
            f"configuration; at T = 0.5 s {fig_of('opspace', 'line T=0.5 s', 'ee_error_max', MM)}"
            f" mm against {fig_of('paper', 'line T=0.5 s', 'ee_error_max', MM)} mm; joint-test "
            f"k2 {fig_of('opspace', 'joint', 'k2', MRAD)} mrad against "
            f"{fig_of('paper', 'joint', 'k2', MRAD)} mrad. Robustness runs stable: "
            f"{rob_ok['opspace'][0]}/{rob_ok['opspace'][1]} (paper: {rob_ok['paper'][0]}/"
            f"{rob_ok['paper'][1]}); on the refined-mesh and consistent plants "
            f"{paired['opspace'][0]}/{paired['opspace'][1]} runs complete without growing "
            f"(paper: {paired['paper'][0]}/{paired['paper'][1]}). The preset's robustness "
            "runs that are not stable end in an oscillation held by the torque bounds or "
            "diverge; on E or m alone its frozen loop is unstable (margins table). The "
            "offline bound with torques no larger than the paper's peak is a few µm: the "
            "targets are not out of reach on the linearized plant; what limits the preset is "
            "robustness to the plant mismatch. The opspace-robust preset, tuned by the same "
            "procedure with a frozen loop stable on every robustness plant at every test pose "
            "as a hard constraint, has "
            f"{rob_ok['opspace-robust'][0]}/{rob_ok['opspace-robust'][1]} robustness runs "
            "stable, at the price of the tracking: max end-effector error "
            f"{fig_of('opspace-robust', 'line T=1 s', 'ee_error_max', MM)} mm at T = 1 s and "
            f"{fig_of('opspace-robust', 'line T=0.5 s', 'ee_error_max', MM)} mm at T = 0.5 s, "
            f"joint-test k2 {fig_of('opspace-robust', 'joint', 'k2', MRAD)} mrad. The "
            f"opspace-adaptive preset has the opspace weights with Hp = {hp_a} and adds a bank "
            f"of {2 * n_a + 1} designs on models with E scaled by {r_a:g}^i (i = -{n_a}..{n_a}); "
            "it takes the design whose "
            "predictor matches the measured outputs best (pycontroller.model_bank, settings "
            "chosen on held-out plants and seeds by cosim.studies.bank_tuning, which also "
            "chose the longer horizon: with 30 steps the noisy loop can fall into an "
            "oscillation held by the torque bounds after 1.5-3 s). Robustness "
            f"runs stable: {rob_ok['opspace-adaptive'][0]}/{rob_ok['opspace-adaptive'][1]}; "
            f"max end-effector error "
            f"{fig_of('opspace-adaptive', 'line T=1 s', 'ee_error_max', MM)} mm at T = 1 s and "
            f"{fig_of('opspace-adaptive', 'line T=0.5 s', 'ee_error_max', MM)} mm at "
            f"T = 0.5 s, joint-test k2 {fig_of('opspace-adaptive', 'joint', 'k2', MRAD)} "
            "mrad; on the refined-mesh and consistent plants "
            f"{paired['opspace-adaptive'][0]}/{paired['opspace-adaptive'][1]}. With a perfect "
            "identification (its law designed on each plant's own E and m, no bank) "
            f"{rob_ok[ORACLE][0]}/{rob_ok[ORACLE][1]} robustness runs are stable.")
    return StudyResult(
        "opspace", "Operational-space MPC: the end effector in the cost (beyond the paper)",
        path, tables, data,
        "The paper weighs the two strain-gauge rotations and the crank angles only, and "
        "reports < 0.6 mm on the T = 1 s line.", ours,
        ["Figure: end-effector error |C − C_D| on the lines and u1 on the joint test, paper's "
         "configuration and the opspace preset (`--preset opspace`).",
         f"Robustness runs: joint test held to {ROBUST_DURATION:g} s, torque noise PSD 1e-4, "
         "seeds 0-3 (reduced: seed 0); a run counts as stable when it completes, is not still "
         "growing at its end, and no torque sits at its bound after the motion "
         f"(t >= {AFTER_MOTION:g} s)."])


STUDIES: list[Study] = [
    Study("opspace", "Operational-space MPC", "beyond", opspace_specs, opspace_render,
          offline=bound_rows),
]

__all__ = ["STUDIES"]
