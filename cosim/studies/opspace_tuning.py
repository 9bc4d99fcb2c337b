"""The tuning procedure of the ``opspace`` preset (``python -m cosim.studies.opspace_tuning``).

It uses only the **T = 0.8 s line** and the **joint test** (plus linear models); the preset is
judged on other tests (T = 1 s and T = 0.5 s lines, the robustness runs).

1. **Sample** ``--samples`` candidates (seeded, log-uniform in each range of :data:`SPACE`,
   uniform over :data:`CHOICES`): the end-effector weight, the torque and torque-increment
   weights, the deformation and joint weights (scale factors on the paper's), the observer's
   measurement std, the horizons; MATLAB's weight convention, the fixed design at home, and
   the torque bounds of :data:`FIXED`.
2. **Linear screen** (no FMU, :mod:`cosim.studies.opspace_margins`). Constraint: the frozen
   loop on the nominal plant is stable (spectral radius < 1) at the four test poses (home,
   joint end, line start, line end). Score: the largest spectral radius at home over the six
   robustness plants (E, m +-20 % together and apart). The ``--keep`` lowest scores among the
   candidates that meet the constraint go on.
3. **Co-simulation** of each kept candidate on the T = 0.8 s line and the joint test.
   Constraint: the joint test completes with k2 <= 0.1 mrad. Objective: the smallest max
   end-effector error on the T = 0.8 s line. Candidates that miss the constraint are ranked
   after those that meet it, by k2.
4. The winner's values, rounded to 2 significant digits, are the preset
   (:data:`cosim.presets.PRESETS`); the run prints them with every kept candidate's figures.
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

import numpy as np

#: Search ranges (log-uniform): setting or scale -> (low, high).
SPACE: dict[str, tuple[float, float]] = {
    "w_ee": (3.0e3, 1.0e5),
    "w_dtau": (1.0, 100.0),
    "w_tau": (0.01, 1.0),
    "deformation_scale": (0.3, 30.0),   # x (w_u1, w_u18) = (3000, 2000)
    "joint_scale": (0.03, 1.0),         # x (w_q1, w_q2) = (4000, 7000)
    "obs_meas_std": (1.0e-6, 1.0e-3),
}
#: Discrete choices (uniform).
CHOICES: dict[str, tuple[int, ...]] = {"Hp": (20, 30), "Hc": (5, 10)}
#: Fixed part of every candidate: actuator limits. The joint test's references have velocity
#: steps (infinite acceleration) at its ramp ends; with the end effector weighed, an unbounded
#: MPC answers them with tens of N m (the paper's configuration peaks at 0.9 N m), and the
#: runs leave the model's range. The bounds keep every move physical.
FIXED: dict[str, Any] = {"tau_max": 2.0, "dtau_max": 0.2}
#: The joint test's k2 bound of the constraint [rad].
K2_MAX = 1.0e-4


def sample(n: int, seed: int) -> list[dict[str, Any]]:
    """``n`` candidates (settings dicts) drawn from :data:`SPACE` with ``seed``."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        x = {k: float(np.exp(rng.uniform(math.log(a), math.log(b))))
             for k, (a, b) in SPACE.items()}
        d, j = x.pop("deformation_scale"), x.pop("joint_scale")
        c = {k: int(rng.choice(v)) for k, v in CHOICES.items()}
        out.append({**FIXED, **c, **x, "w_u1": 3000.0 * d, "w_u18": 2000.0 * d,
                    "w_q1": 4000.0 * j, "w_q2": 7000.0 * j})
    return out


def rounded(values: dict[str, Any], digits: int = 2) -> dict[str, Any]:
    """``values`` with every float rounded to ``digits`` significant digits."""
    return {k: (float(f"{v:.{digits}g}") if isinstance(v, float) else v)
            for k, v in values.items()}


def screen(cands: list[dict[str, Any]], keep: int) -> list[tuple[float, dict[str, Any]]]:
    """Step 2: ``(score, candidate)`` of the ``keep`` lowest scores among the candidates whose
    nominal loop is stable at every test pose."""
    from cosim.studies.opspace_margins import margins

    scored = []
    for c in cands:
        mg = margins(c, with_gain=False)
        if max(mg.nominal.values()) < 1.0:
            scored.append((max(mg.robust.values()), c))
    scored.sort(key=lambda sc: sc[0])
    return scored[:keep]


def cosimulate(kept: list[tuple[float, dict[str, Any]]], jobs: int = 2,
               cache_dir: str | None = "build/run-cache") -> list[dict[str, Any]]:
    """Step 3: the T = 0.8 s line and the joint test of each kept candidate, ranked."""
    from cosim.runner import RunSpec, run_specs
    from cosim.settings import make_settings

    specs = []
    for i, (_, c) in enumerate(kept):
        specs.append(RunSpec(f"{i}/line", make_settings({**c, "scenario": "cartesian",
                                                         "T": 0.8})))
        specs.append(RunSpec(f"{i}/joint", make_settings({**c, "scenario": "joint"})))
    recs, _ = run_specs(specs, cache_dir=cache_dir, jobs=jobs)
    rows = []
    for i, (score, c) in enumerate(kept):
        line, joint = recs[2 * i], recs[2 * i + 1]
        k2 = joint.value("k2") if joint.ok else math.inf
        ee = line.value("ee_error_max") if line.ok else math.inf
        rows.append({"values": c, "score": score, "ee_08": ee, "k2_joint": k2,
                     "feasible": bool(k2 <= K2_MAX)})
    rows.sort(key=lambda r: (not r["feasible"], r["ee_08"] if r["feasible"] else r["k2_joint"]))
    return rows


def main(argv: list[str] | None = None) -> int:
    """Run the procedure and print the ranked candidates and the chosen values."""
    ap = argparse.ArgumentParser(prog="python -m cosim.studies.opspace_tuning",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--keep", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=None, help="write the ranking as JSON here")
    args = ap.parse_args(argv)
    kept = screen(sample(args.samples, args.seed), args.keep)
    rows = cosimulate(kept, args.jobs)
    for r in rows:
        print(f"score {r['score']:.6f}  T=0.8 ee {r['ee_08'] * 1e3:.3f} mm  joint k2 "
              f"{r['k2_joint'] * 1e3:.3f} mrad  {'ok ' if r['feasible'] else 'k2!'} "
              f"{json.dumps(rounded(r['values']))}")
    print("chosen:", json.dumps(rounded(rows[0]["values"])))
    if args.out:
        import os
        import pathlib

        out = pathlib.Path(args.out)
        tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"samples": args.samples, "seed": args.seed,
                                   "keep": args.keep, "ranking": rows}, indent=1))
        tmp.replace(out)  # atomic
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
