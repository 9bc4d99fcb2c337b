"""Choose the horizon and the model bank's settings of the ``opspace-adaptive`` preset.

The bank spans E x 0.78 - 1.28 (the robustness plants' frequencies and a margin). Its step
starts from the controller: the ``opspace`` design's frozen loop is stable from E x 1 to about
E x 1.1 but not at E x 0.95, and with a 60-step horizon just unstable there (radius 1.00009;
``python -m cosim.studies.bank_tuning --stability`` prints the preset's), so
neighbouring models 5 % apart (``model_bank_ratio`` 1.05, ``model_bank`` 5) or 2.5 % apart
(1.025, 10) are the candidates. Four settings are chosen here: the horizon (below), that ratio,
the forgetting time of the prediction-error scores (``model_bank_memory``) and the factor by
which the best model must predict better before the controller switches
(``model_bank_switch``). The prediction horizon ``Hp`` is chosen with them: with ``opspace``'s
30 steps the loop under torque noise can fall into a 13 Hz oscillation held by the torque
bounds after 1.5-3 s; a longer horizon sees the rate bound's consequence (docs/controller.md).

Procedure: every candidate of :data:`HORIZONS` x :data:`RATIOS` x :data:`MEMORIES` x
:data:`SWITCHES` runs the joint test (held to 3 s, as the robustness test) with torque noise
PSD 1e-4 on the held-out plants :data:`HELD_OUT_PLANTS` (E and m off by 10-15 %, none of the
robustness test's) with the held-out seeds :data:`SEEDS` (the test uses 0-3), and the tuning
tests without noise (the joint test and the T = 0.8 s line). The candidate chosen meets the
joint test's target (k2 <= 0.1 mrad) and has the most stable held-out runs (completed, not
growing, no torque at its bound after the motion), then the lowest torque peak after the
motion over those runs (the most headroom: these loops fail under the noise by an oscillation
held by the torque bounds, and a loop whose noisy runs come nearer the bounds is nearer to it),
then the smallest end-effector error on the tuning line, then the fewest switches on the tuning
tests. The robustness test's plants and seeds are not used.

    python -m cosim.studies.bank_tuning [--jobs N]
    python -m cosim.studies.bank_tuning --versus-known 0 20   # the bank vs known E, m
    python -m cosim.studies.bank_tuning --versus-known 0 10 --hold 6   # the same over 6 s
"""

from __future__ import annotations

import argparse
import itertools
import math
from typing import Any

from cosim.presets import preset_values
from cosim.runner import RunRecord, RunSpec, run_specs
from cosim.settings import make_settings
from cosim.studies.common import status_cell
from cosim.studies.opspace import (
    ROBUST_DURATION,
    robust_settings,
    steps_at_bound,
    torques_after_motion,
)
from fmu_build.numerics import one_blas_thread

#: Held-out plants: name -> (E scale, m scale); frequency factors sqrt(E/m) 0.92-1.11.
HELD_OUT_PLANTS: dict[str, tuple[float, float]] = {
    "E -15 %": (0.85, 1.0), "E +15 %": (1.15, 1.0), "m -15 %": (1.0, 0.85),
    "m +15 %": (1.0, 1.15), "E -10 %, m +10 %": (0.9, 1.1), "E +10 %, m -10 %": (1.1, 0.9),
}
#: Held-out noise seeds.
SEEDS = (100, 101, 102, 103)
#: Candidate ratios of neighbouring bank models (the bank covers E x 0.78 - 1.28 with each).
RATIOS = (1.05, 1.025)
#: Candidate forgetting times [s] and switch factors.
MEMORIES = (0.03, 0.05, 0.1, 0.2, 0.4)
SWITCHES = (1.1, 1.2, 1.5)
#: Candidate prediction horizons [steps] (Hc stays 10).
HORIZONS = (30, 60)
#: The joint test's target [rad]: a pair that misses it on the tuning test ranks last.
K2_TARGET = 1.0e-4
#: The preset whose bank settings are chosen (the rest of its values are kept).
PRESET = "opspace-adaptive"
TUNING_TESTS: dict[str, dict[str, Any]] = {"joint": {"scenario": "joint"},
                                           "line T=0.8 s": {"scenario": "cartesian", "T": 0.8}}


def specs() -> list[RunSpec]:
    """Every run of the procedure, tagged with its pair, test, plant and seed."""
    base = preset_values(PRESET)
    out = []
    for hp, ratio, mem, sw in itertools.product(HORIZONS, RATIOS, MEMORIES, SWITCHES):
        cand = {**base, "Hp": hp, "model_bank_ratio": ratio, "model_bank": bank_size(ratio),
                "model_bank_memory": mem, "model_bank_switch": sw}
        tag = {"Hp": hp, "ratio": ratio, "memory": mem, "switch": sw}
        for t, tv in TUNING_TESTS.items():
            out.append(RunSpec(f"{hp}/{ratio}/{mem}/{sw}/{t}", make_settings({**cand, **tv}),
                               {**tag, "test": t}))
        for p, (e, m) in HELD_OUT_PLANTS.items():
            for seed in SEEDS:
                out.append(RunSpec(f"{hp}/{ratio}/{mem}/{sw}/{p}/{seed}",
                                   robust_settings(cand, e, m, seed),
                                   {**tag, "test": "held-out", "plant": p, "seed": seed}))
    return out


def bank_size(ratio: float, span: float = 1.28) -> int:
    """Models on each side (``model_bank``) for the bank of ``ratio`` to reach E x ``span``
    and 1 / ``span``: 5 for 1.05, 10 for 1.025."""
    return round(math.log(span) / math.log(ratio))


def stable(r: RunRecord, tau_max: float) -> bool:
    """Completed, not growing, and no torque at its bound after the motion."""
    return r.ok and status_cell(r) == "ok" and steps_at_bound(r, tau_max) == 0


def rank(records: list[RunRecord]) -> list[dict[str, Any]]:
    """One row per candidate, best first (the order of the module's procedure)."""
    tau_max = float(preset_values(PRESET)["tau_max"])
    by_candidate: dict[tuple[Any, ...], list[RunRecord]] = {}
    for r in records:
        t = r.spec.tags
        by_candidate.setdefault((t["Hp"], t["ratio"], t["memory"], t["switch"]), []).append(r)
    rows = []
    for hp, ratio, mem, sw in itertools.product(HORIZONS, RATIOS, MEMORIES, SWITCHES):
        mine = by_candidate.get((hp, ratio, mem, sw), [])
        held = [r for r in mine if r.spec.tags["test"] == "held-out"]
        tests = {r.spec.tags["test"]: r for r in mine if r.spec.tags["test"] != "held-out"}
        line = tests["line T=0.8 s"]
        rows.append({"Hp": hp, "ratio": ratio, "size": bank_size(ratio), "memory": mem,
                     "switch": sw,
                     "stable": sum(stable(r, tau_max) for r in held), "runs": len(held),
                     "line_ee_max": line.value("ee_error_max"),
                     "joint_k2": tests["joint"].value("k2"),
                     "peak_after": max((float(torques_after_motion(r).max(initial=0.0))
                                        for r in held if r.ok), default=math.inf),
                     "tuning_switches": sum(int(r.info.get("design_swaps", 0))
                                            for r in tests.values())})

    def key(row: dict[str, Any]) -> tuple[float, ...]:
        e, k2 = row["line_ee_max"], row["joint_k2"]
        return (0 if k2 <= K2_TARGET else 1, -row["stable"], row["peak_after"],
                e if math.isfinite(e) else math.inf, row["tuning_switches"])

    return sorted(rows, key=key)


def stability(scales: tuple[float, ...] = (0.9, 0.95, 1.0, 1.05, 1.1)
              ) -> dict[float, float]:
    """Worst frozen-loop spectral radius of the preset's nominal design (its bank aside) over
    the four test poses against the nominal plant with E scaled: scale -> radius (< 1:
    stable)."""
    from cosim.studies.opspace import oracle_values
    from cosim.studies.opspace_margins import discrete_plant, fixed_controller, test_poses
    from pycontroller.margins import loop_radius

    s = make_settings(oracle_values(), check_fmu=False)
    ctrl = fixed_controller(s)
    return {e: max(loop_radius(ctrl, discrete_plant(q, e, 1.0, s.Ts))
                   for q in test_poses().values()) for e in scales}


def versus_known(seeds: range, jobs: int | None, cache_dir: str,
                 hold: float = ROBUST_DURATION) -> dict[str, dict[str, int]]:
    """Stable runs with ``seeds`` on the nominal plant (a control: its frozen loops are stable)
    and on the robustness test's plants, per plant, of :data:`PRESET`, of its law designed on
    each plant's own E and m (a perfect identification) and of ``opspace`` (the law the bank
    started from), each run held to ``hold`` [s]: ``config -> {plant: stable runs}``."""
    from cosim.studies.opspace import ORACLE, oracle_values
    from cosim.studies.opspace_margins import ROBUSTNESS_PLANTS

    configs = {PRESET: (preset_values(PRESET), False), ORACLE: (oracle_values(), True),
               "opspace": (preset_values("opspace"), False)}
    plants = {"nominal": (1.0, 1.0), **ROBUSTNESS_PLANTS}
    specs = [RunSpec(f"{c}/{p}/{seed}", robust_settings(v, e, m, seed, known, hold),
                     {"config": c, "plant": p})
             for c, (v, known) in configs.items()
             for p, (e, m) in plants.items() for seed in seeds]
    records, _ = run_specs(specs, cache_dir=cache_dir, jobs=jobs, desc="bank vs known E, m")
    tau_max = {c: float(v["tau_max"]) for c, (v, _k) in configs.items()}
    return {c: {p: sum(stable(r, tau_max[c]) for r in records
                       if r.spec.tags == {"config": c, "plant": p})
                for p in plants} for c in configs}


@one_blas_thread()
def main(argv: list[str] | None = None) -> int:
    """Run the procedure (or the stability scan) and print the result."""
    ap = argparse.ArgumentParser(prog="python -m cosim.studies.bank_tuning",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=None, help="worker processes (default: cores)")
    ap.add_argument("--cache", default="build/run-cache", help="run cache directory")
    ap.add_argument("--stability", action="store_true",
                    help="print the preset's nominal design's frozen-loop radius against E errors")
    ap.add_argument("--versus-known", nargs=2, type=int, metavar=("FIRST", "END"),
                    help="stable runs of the preset, of its law designed on each plant's own "
                         "E and m, and of opspace, on the nominal and the robustness plants "
                         "over seeds FIRST..END-1")
    ap.add_argument("--hold", type=float, default=ROBUST_DURATION, metavar="SECONDS",
                    help=f"length of each --versus-known run (default {ROBUST_DURATION:g} s, "
                         "the robustness test's; at least 1 s)")
    args = ap.parse_args(argv)
    if args.versus_known:
        first, end = args.versus_known
        if not 0 <= first < end:
            ap.error(f"--versus-known needs 0 <= FIRST < END, got {first} {end}")
        if not (math.isfinite(args.hold) and args.hold >= 1.0):
            ap.error(f"--hold must be at least 1 s (the joint test's motion), got {args.hold}")
        counts = versus_known(range(first, end), args.jobs, args.cache, args.hold)
        for c, by_plant in counts.items():
            robust = {p: n for p, n in by_plant.items() if p != "nominal"}
            cells = ", ".join(f"{p}: {n}" for p, n in robust.items())
            print(f"{c}: {sum(robust.values())}/{(end - first) * len(robust)} robustness runs "
                  f"stable ({cells}); nominal plant {by_plant['nominal']}/{end - first}")
        return 0
    if args.stability:
        for e, rho in stability().items():
            print(f"E x {e:.2f}: worst frozen-loop radius {rho:.5f}"
                  f"{'' if rho < 1 else '  (unstable)'}")
        return 0
    records, _ = run_specs(specs(), cache_dir=args.cache, jobs=args.jobs, desc="bank tuning")
    rows = rank(records)
    print(f"{'Hp':>3} {'ratio':>6} {'models':>6} {'memory [s]':>10} {'switch':>6} {'stable':>8} "
          f"{'peak |tau| after [N m]':>22} {'line max e [mm]':>16} {'joint k2 [mrad]':>16} "
          f"{'switches':>8}")
    for r in rows:
        print(f"{r['Hp']:>3} {r['ratio']:>6g} {2 * r['size'] + 1:>6} {r['memory']:>10g} "
              f"{r['switch']:>6g} "
              f"{r['stable']:>4}/{r['runs']:<3} {r['peak_after']:>22.3f} "
              f"{1e3 * r['line_ee_max']:>16.4f} {1e3 * r['joint_k2']:>16.4f} "
              f"{r['tuning_switches']:>8}")
    best = rows[0]
    print(f"chosen: Hp = {best['Hp']}, model_bank = {best['size']}, "
          f"model_bank_ratio = {best['ratio']:g}, model_bank_memory = {best['memory']:g}, "
          f"model_bank_switch = {best['switch']:g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
