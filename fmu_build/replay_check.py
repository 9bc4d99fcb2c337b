"""The FMU's accuracy on closed-loop inputs: a closed-loop run's torques replayed open loop.

The impulse test (``fmu_build.reference``) holds the input for long stretches and jumps it four
times. In the MPC loop the torque changes a little at every 1 ms step, and every change excites
the plant's 0.4-8 kHz modes again. A setting of the integrator can meet the impulse bar and
still be far less accurate on such inputs, which the closed-loop figures do not show (the
controller corrects the plant's drift). This check replays the torques that a closed-loop run
applied (``cosim``, paper tuning, FMU defaults) open loop, from home at rest, through the FMU
with given integrator settings and through scipy's Radau on the same generated equations, and
compares them with the impulse test's bar (:data:`fmu_build.reference.BAR`).

``python -m fmu_build.replay_check`` prints the errors of the default settings and of looser
tolerances. The Radau reference (about 1-3 minutes on one core) is cached under
``build/reference/``, keyed by the model sources and the torques.
"""

from __future__ import annotations

import argparse
import pathlib
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from fmu_build import interface as fv
from fmu_build.bench import DEFAULT_FMU, FmuRunner
from fmu_build.numerics import one_blas_thread
from fmu_build.reference import BAR, ROOT, Reference, compare, model_digest, solve_held

#: Communication step [s] of the replay (the closed loop's sampling time).
DT = 1e-3


def closed_loop_torques(case: dict[str, Any] | None = None) -> np.ndarray:
    """The torques (n, 2) [N m] a closed-loop run applied to the plant, one row per 1 ms step
    (``case``: cosim settings; default the joint test with the paper's tuning)."""
    from cosim.master import run
    from cosim.settings import make_settings

    res = run(make_settings({"scenario": "joint", **(case or {}), "frozen_check": False}))
    if res.status != "ok":
        raise RuntimeError(f"the closed-loop run did not complete: {res.status}")
    d = res.signals()
    return np.column_stack([d["tau1_applied"], d["tau2_applied"]]).astype(float)


def _check_torques(tau: np.ndarray) -> np.ndarray:
    tau = np.asarray(tau, dtype=float)
    if tau.ndim != 2 or tau.shape[1] != 2 or tau.shape[0] < 1:
        raise ValueError(f"torques must have shape (n, 2), got {tau.shape}")
    if not np.all(np.isfinite(tau)):
        raise ValueError("torques must be finite")
    return tau


def held_input_reference(tau: np.ndarray, elements: tuple[int, ...] = (1, 2, 2, 1),
                         formulation: str = "erls",
                         cache_dir: pathlib.Path | None = None) -> Reference:
    """Radau (rtol 1e-10, the impulse reference's tolerances) from home at rest with ``tau``
    (n, 2) [N m] held over each step of :data:`DT`: states on the grid (n + 1, n_x)."""
    from fmu_build.model.plant import Plant

    tau = _check_torques(tau)
    cache_dir = cache_dir or ROOT / "build" / "reference"
    digest = model_digest(pathlib.Path(__file__), repr((tuple(elements), formulation)).encode(),
                          np.ascontiguousarray(tau).tobytes())
    f = cache_dir / f"replay_{formulation}_{'_'.join(map(str, elements))}_{digest[:12]}.npz"
    if f.exists():
        d = np.load(f)
        return Reference(d["t"], d["x"], d["C"], float(d["seconds"]))
    plant = Plant(elements, formulation, compiled=True)
    n = tau.shape[0]
    t0 = time.perf_counter()
    xs = solve_held(plant, plant.state(), list(np.arange(n + 1) * DT),
                    lambda t: (float(tau[int(t / DT), 0]), float(tau[int(t / DT), 1])),
                    n * DT, DT)
    ref = Reference(np.arange(tau.shape[0] + 1) * DT, xs,
                    np.array([plant.end_effector(xi) for xi in xs]), time.perf_counter() - t0)
    cache_dir.mkdir(parents=True, exist_ok=True)
    tmp = f.with_suffix(".tmp.npz")
    np.savez(tmp, t=ref.t, x=ref.x, C=ref.C, seconds=ref.seconds)
    tmp.replace(f)
    return ref


def replay_errors(runner: FmuRunner, tau: np.ndarray, ref: Reference,
                  tol: float = fv.DEFAULT_TOL) -> tuple[dict[str, float], float]:
    """Errors of the FMU of ``runner`` (default integrator settings, ``integrator_tol`` =
    tol) driven by ``tau`` (n, 2) [N m] against ``ref``, in the units of :data:`BAR`, and the
    doStep loop's wall time per step [s]."""
    tau = _check_torques(tau)
    r = runner.run(tol=tol, t_end=tau.shape[0] * DT, dt=DT,
                   torque=lambda t: (float(tau[int(round(t / DT)), 0]),
                                     float(tau[int(round(t / DT)), 1])))
    return compare(ref, r.q, r.u1, r.utip, r.C), r.seconds / max(r.n_steps, 1)


@one_blas_thread()
def main(argv: Sequence[str] | None = None) -> int:
    """Print the replay errors of the FMU for each tolerance against the bar."""
    ap = argparse.ArgumentParser(prog="python -m fmu_build.replay_check", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fmu", type=pathlib.Path, default=DEFAULT_FMU)
    ap.add_argument("--tol", type=float, nargs="+", default=[fv.DEFAULT_TOL, 1e-7, 1e-6],
                    help="integrator_tol values to replay with (default: the FMU's default, "
                         "1e-7, 1e-6)")
    args = ap.parse_args(argv)
    if not args.fmu.exists():
        ap.error(f"{args.fmu} not found; build it with python -m fmu_build")
    if any(not (1e-14 <= t <= 1e-2) for t in args.tol):
        ap.error("--tol must lie in [1e-14, 1e-2] (the FMU's range)")
    tau = closed_loop_torques()
    print(f"replay: the joint test's torques ({tau.shape[0]} steps, paper tuning) open loop "
          f"from home at rest; reference Radau rtol 1e-10", flush=True)
    ref = held_input_reference(tau)
    print(f"  (reference computed in {ref.seconds:.0f} s)")
    print(f"{'integrator_tol':>14s} {'max|dq| rad':>12s} {'du1 %':>9s} {'dutip %':>9s} "
          f"{'dC um':>8s} {'bar':>4s} {'us/step':>8s}")
    default_ok = True
    runner = FmuRunner(args.fmu)
    try:
        rows = [(tol, *replay_errors(runner, tau, ref, tol)) for tol in args.tol]
    finally:
        runner.close()
    for tol, e, per_step in rows:
        ok = all(e[k] <= BAR[k] for k in BAR)
        if tol == fv.DEFAULT_TOL:
            default_ok = ok
        print(f"{tol:14.1e} {e['dq']:12.2e} {100 * e['du1_rel']:9.5f} {100 * e['dutip_rel']:9.5f} "
              f"{1e6 * e['dC']:8.3f} {'yes' if ok else 'no':>4s} {1e6 * per_step:8.0f}",
              flush=True)
    return 0 if default_ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
