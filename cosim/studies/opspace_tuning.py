"""The tuning procedure of the ``opspace`` preset (``python -m cosim.studies.opspace_tuning``).

It uses only the **T = 0.8 s line** and the **joint test** (plus linear models); the preset is
judged on other tests (T = 1 s and T = 0.5 s lines, the robustness runs with torque noise).

1. **Sample** ``--samples`` candidates (seeded, log-uniform in each range of :data:`SPACE`,
   uniform over :data:`CHOICES`): the end-effector weight, the torque and torque-increment
   weights, the deformation and joint weights (scale factors on the paper's), the observer's
   measurement std, the design model's damping factor, the horizons, the deformation
   feedforward on or off; MATLAB's weight
   convention, the fixed design at home, and the torque bounds of :data:`FIXED`.
2. **Linear screen** (no FMU, :func:`cosim.studies.opspace_margins.loop_radii`). Hard
   constraint: the frozen loop is stable (spectral radius < 1) on the nominal plant **and on
   each of the six robustness plants** (E, m +-20 % together and apart) at each of the four
   test poses (home, joint end, line start, line end): 28 loops. Score: the largest of the 28
   radii. The ``--keep`` lowest scores go on.
3. **Co-simulation** of each kept candidate on the T = 0.8 s line and the joint test.
   Constraint: the joint test completes with k2 <= 0.1 mrad. Objective: the smallest max
   end-effector error on the T = 0.8 s line. Candidates that miss the constraint are ranked
   after those that meet it, by k2.
4. **Refinement**, ``--rounds`` times: the ``--seeds`` best of the ranking so far are each
   perturbed ``--per-seed`` times (every continuous value times ``exp(N(0, SIGMA^2))``, the
   horizons and the switches kept); the first ``--keep`` of them (best seed first) that meet
   the screen's constraint are co-simulated as in step 3 and join the ranking. (Ranking
   them by the screen's score instead would favour the most sluggish loops.) ``--resume``
   continues the refinement from an earlier run's ``--out``.
5. The winner's values, rounded to 2 significant digits, are the preset
   (:data:`cosim.presets.PRESETS`) if the rounded values pass the screen too; the run prints
   them with every co-simulated candidate's figures.

``--noise-ratio r`` adds a second constraint to the screen (:func:`noise_ok`): the
unconstrained law's increment std under the robustness runs' torque noise at most ``r``
times the increment bound on every plant and pose. Without it the robust loops found
command increments several times that bound under the noise, and the noisy runs saturate
(docs/controller.md).

The screen's constraint is what makes the result robust; the co-simulation only chooses
among the robust candidates. The feasible set is small (about 1 in 200 broad samples): the
loops that stay stable when the plant's frequencies move by +-10 % (E or m alone) have high
deformation weights and a design model with several times the nominal damping
(``design_damping_scale``, docs/controller.md).
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

import numpy as np

from fmu_build.numerics import one_blas_thread

#: Search ranges (log-uniform): setting or scale -> (low, high).
SPACE: dict[str, tuple[float, float]] = {
    "w_ee": (3.0e2, 1.0e5),
    "w_dtau": (1.0, 1000.0),
    "w_tau": (1.0e-3, 1.0),
    "deformation_scale": (0.3, 50.0),   # x (w_u1, w_u18) = (3000, 2000)
    "joint_scale": (0.01, 1.0),         # x (w_q1, w_q2) = (4000, 7000)
    "obs_meas_std": (1.0e-6, 1.0e-2),
    "design_damping_scale": (1.0, 10.0),
}
#: Discrete choices (uniform). ``deformation_ff``: the references of u1, u18 are the
#: quasi-static strain of the reference acceleration instead of 0, so a high deformation
#: weight (which the robust loops need) does not hold the links back against the motion.
CHOICES: dict[str, tuple[Any, ...]] = {"Hp": (10, 20, 30), "Hc": (5, 10),
                                       "deformation_ff": (False, True)}
#: Fixed part of every candidate: actuator limits. The joint test's references have velocity
#: steps (infinite acceleration) at its ramp ends; with the end effector weighed, an unbounded
#: MPC answers them with tens of N m (the paper's configuration peaks at 0.9 N m), and the
#: runs leave the model's range. The bounds keep every move physical.
FIXED: dict[str, Any] = {"tau_max": 2.0, "dtau_max": 0.2}
#: The paper's deformation and joint weights, the bases of the two scale factors.
PAPER_WEIGHTS: dict[str, tuple[str, float]] = {
    "w_u1": ("deformation_scale", 3000.0), "w_u18": ("deformation_scale", 2000.0),
    "w_q1": ("joint_scale", 4000.0), "w_q2": ("joint_scale", 7000.0)}
#: The joint test's k2 bound of the constraint [rad].
K2_MAX = 1.0e-4
#: Standard deviation of the log-normal factor of the refinement's perturbations.
SIGMA = 0.4


def _candidate(x: dict[str, float], c: dict[str, Any]) -> dict[str, Any]:
    """Settings of a candidate from its continuous values ``x`` (scales included) and its
    horizons ``c``."""
    x = dict(x)
    scales = {k: x.pop(k) for k in ("deformation_scale", "joint_scale")}
    out = {**FIXED, **c, **x}
    out.update({w: base * scales[s] for w, (s, base) in PAPER_WEIGHTS.items()})
    out["Hc"] = min(out["Hc"], out["Hp"])
    return out


def sample(n: int, seed: int) -> list[dict[str, Any]]:
    """``n`` candidates (settings dicts) drawn from :data:`SPACE` with ``seed``."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        x = {k: float(np.exp(rng.uniform(math.log(a), math.log(b))))
             for k, (a, b) in SPACE.items()}
        c = {k: v[int(rng.integers(len(v)))] for k, v in CHOICES.items()}
        out.append(_candidate(x, c))
    return out


def perturb(c: dict[str, Any], n: int, rng: np.random.Generator) -> list[dict[str, Any]]:
    """``n`` neighbours of candidate ``c``: every float setting but the fixed ones times
    ``exp(N(0, SIGMA^2))`` (clipped to :data:`SPACE` where it has a range), the horizons
    kept."""
    out = []
    for _ in range(n):
        d = dict(c)
        for k, v in c.items():
            if isinstance(v, float) and k not in FIXED:
                d[k] = float(v * np.exp(SIGMA * rng.standard_normal()))
                if k in SPACE:
                    d[k] = float(np.clip(d[k], *SPACE[k]))
        out.append(d)
    return out


def rounded(values: dict[str, Any], digits: int = 2) -> dict[str, Any]:
    """``values`` with every float rounded to ``digits`` significant digits."""
    return {k: (float(f"{v:.{digits}g}") if isinstance(v, float) else v)
            for k, v in values.items()}


def score(c: dict[str, Any]) -> float:
    """The screen's score of ``c``: the largest frozen-loop spectral radius over the nominal
    and the robustness plants at the test poses (< 1: the constraint is met; for a candidate
    that misses it, the first radius >= 1 found)."""
    from cosim.studies.opspace_margins import loop_radii

    return max(loop_radii(c, stop_at=1.0).values())


def noise_ok(c: dict[str, Any], ratio: float | None) -> bool:
    """Whether ``c``'s unconstrained law, under the robustness runs' torque noise (PSD 1e-4),
    commands increments with std at most ``ratio`` times its increment bound on every plant
    at every test pose (:func:`cosim.studies.opspace_margins.increment_std`); always true
    for ``ratio`` None."""
    if ratio is None:
        return True
    from cosim.studies.opspace_margins import increment_std

    return max(increment_std(c).values()) <= ratio * float(c["dtau_max"])


def screen(cands: list[dict[str, Any]], keep: int, by_score: bool = True,
           noise_ratio: float | None = None) -> list[tuple[float, dict[str, Any]]]:
    """Step 2: ``(score, candidate)`` of the candidates whose frozen loop is stable on every
    plant at every test pose (and, with ``noise_ratio``, :func:`noise_ok`): the ``keep``
    lowest scores, or (``by_score`` False) the first ``keep`` in the order given."""
    scored = []
    for c in cands:
        try:
            sc = score(c)
        except (ValueError, np.linalg.LinAlgError):  # no stabilizing observer gain
            continue
        if sc < 1.0 and noise_ok(c, noise_ratio):
            scored.append((sc, c))
            if not by_score and len(scored) == keep:
                break
    if by_score:
        scored.sort(key=lambda sc: sc[0])
    return scored[:keep]


def cosimulate(kept: list[tuple[float, dict[str, Any]]], jobs: int = 1,
               cache_dir: str | None = "build/run-cache") -> list[dict[str, Any]]:
    """Step 3: the T = 0.8 s line and the joint test of each kept candidate, ranked."""
    from cosim.runner import RunSpec, run_specs
    from cosim.settings import make_settings

    specs = []
    for i, (_, c) in enumerate(kept):
        specs.append(RunSpec(f"{i}/line", make_settings({**c, "scenario": "cartesian",
                                                         "T": 0.8})))
        specs.append(RunSpec(f"{i}/joint", make_settings({**c, "scenario": "joint"})))
    recs, _ = run_specs(specs, cache_dir=cache_dir, jobs=jobs) if specs else ([], None)
    rows = []
    for i, (sc, c) in enumerate(kept):
        line, joint = recs[2 * i], recs[2 * i + 1]
        k2 = joint.value("k2") if joint.ok else math.inf
        ee = line.value("ee_error_max") if line.ok else math.inf
        rows.append({"values": c, "score": sc, "ee_08": ee, "k2_joint": k2,
                     "feasible": bool(k2 <= K2_MAX)})
    return rank(rows)


def rank(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """``rows`` sorted: those meeting the k2 constraint first, by the T = 0.8 s error; then
    the others by k2."""
    return sorted(rows, key=lambda r: (not r["feasible"],
                                       r["ee_08"] if r["feasible"] else r["k2_joint"]))


def tune(samples: int, keep: int, seed: int, rounds: int, seeds: int, per_seed: int,
         jobs: int = 1, log: Any = None,
         start: list[dict[str, Any]] | None = None,
         on_round: Any = None, noise_ratio: float | None = None) -> list[dict[str, Any]]:
    """Steps 1-4; the ranking of every co-simulated candidate (best first). ``log``: a
    callable taking one line of progress (default: none). ``start``: a ranking of an earlier
    run (its ``ranking``): steps 1-3 are skipped and the refinement continues from it.
    ``on_round``: called with the ranking after step 3 and after every round (a checkpoint).
    ``noise_ratio``: the screen's second constraint (:func:`noise_ok`; None: off)."""
    rng = np.random.default_rng(seed + 1 + (len(start) if start else 0))
    say = log or (lambda _line: None)
    if start is None:
        kept = screen(sample(samples, seed), keep, noise_ratio=noise_ratio)
        say(f"screen: {len(kept)} of {samples} samples stable on every plant and pose")
        rows = cosimulate(kept, jobs)
    else:
        rows = rank(start)
    if on_round is not None:
        on_round(rows)
    for r in range(rounds):
        best = rows[:seeds]
        cands = [d for row in best for d in perturb(row["values"], per_seed, rng)]
        kept = screen(cands, keep, by_score=False, noise_ratio=noise_ratio)
        rows = rank(rows + cosimulate(kept, jobs))
        top = rows[0] if rows else None
        say(f"round {r + 1}: {len(kept)} of {len(cands)} neighbours stable; best "
            + (f"T=0.8 ee {top['ee_08'] * 1e3:.3f} mm, k2 {top['k2_joint'] * 1e3:.4f} mrad"
               if top else "none"))
        if on_round is not None:
            on_round(rows)
    return rows


@one_blas_thread()
def main(argv: list[str] | None = None) -> int:
    """Run the procedure and print the ranked candidates and the chosen values."""
    ap = argparse.ArgumentParser(prog="python -m cosim.studies.opspace_tuning",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--keep", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--per-seed", type=int, default=40)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", default=None, help="write the ranking as JSON here")
    ap.add_argument("--noise-ratio", type=float, default=None,
                    help="also require the law's increment std under the torque noise <= "
                         "this times the increment bound on every plant and pose")
    ap.add_argument("--resume", default=None,
                    help="continue the refinement from the ranking of an earlier --out")
    args = ap.parse_args(argv)
    import os
    import pathlib

    start = None
    if args.resume:
        start = json.loads(pathlib.Path(args.resume).read_text())["ranking"]

    def write(rows: list[dict[str, Any]]) -> None:
        if not args.out:
            return
        out = pathlib.Path(args.out)
        tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"args": vars(args), "ranking": rows}, indent=1))
        tmp.replace(out)  # atomic

    rows = tune(args.samples, args.keep, args.seed, args.rounds, args.seeds, args.per_seed,
                args.jobs, log=lambda line: print(line, flush=True), start=start,
                on_round=write, noise_ratio=args.noise_ratio)
    for r in rows:
        print(f"score {r['score']:.6f}  T=0.8 ee {r['ee_08'] * 1e3:.3f} mm  joint k2 "
              f"{r['k2_joint'] * 1e3:.4f} mrad  {'ok ' if r['feasible'] else 'k2!'} "
              f"{json.dumps(rounded(r['values']))}")
    if rows:
        chosen = rounded(rows[0]["values"])
        print("chosen:", json.dumps(chosen), f"(rounded: screen score {score(chosen):.6f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
