"""``make bench``: FMU speed, controller latency, and the whole loop's real-time factor.

Runs, in order: ``fmu_build.bench.main()`` (doStep cost and accuracy vs the Radau reference),
``pycontroller.bench.main()`` (observer + MPC latency on the linearized plant), then the
closed-loop co-simulation (``joint``, 1 s): as fast as possible with the default FMU settings,
interleaved with the same run at the tight reference integrator setting
(``integrator_tol = 1e-10``) so that their ratio shows the gain on a loaded machine; then paced
in real time at 1 kHz, under the normal scheduler and, where the machine permits it, under
``SCHED_FIFO``; then the same run on one BLAS thread (as every run computes) against the BLAS
library's default thread count. Every figure is printed next to its bound, with the machine's
load average.

Run: ``python -m cosim.bench [--quick] [--skip-parts] [--repeat N]`` (``--quick``: default FMU
setting only, 2000 controller steps).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from cosim.master import run
from cosim.result import RunResult
from cosim.settings import Settings, make_settings
from fmu_build.numerics import library_default_threads, one_blas_thread

TIGHT_REFERENCE = {"integrator_tol": 1e-10}
"""FMU parameters of the tight reference run (the accuracy the defaults are compared with)."""
LOOSE_PLANT = {"plant_integrator_tol": 1e-6}
"""Settings of a third, faster run with a looser plant integrator (docs/fmu.md, "Looser
settings in the closed loop": enough for the paper tuning's figures, not for every figure of
the report)."""
BOUND_RTF = 10.0
"""Real-time factor of the closed-loop joint test, as fast as possible (lower bound)."""
BOUND_FMU_STEP = 15e-6
"""Median FMU doStep inside the closed-loop joint test [s]."""
BOUND_MASTER = 15e-6
"""The master's own CPU time per step [s] (mean over the run)."""
BOUND_CONTROLLER = 25e-6
"""Median controller CPU time per step [s] (the controller bench's bound)."""
BOUND_FIGURES = 2e-3
"""Relative difference of k1, k2 and the max end-effector error from the tight reference."""
FIFO_PRIORITY = 10
"""SCHED_FIFO priority tried for the paced run (1-99; low: above every normal process only)."""


def _load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def _verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


@contextlib.contextmanager
def fifo_scheduling(priority: int = FIFO_PRIORITY) -> Iterator[str]:
    """Run the block under ``SCHED_FIFO`` at ``priority`` if the machine permits it; yields
    ``"SCHED_FIFO <priority>"`` or why it was refused (the block then runs as before). The
    previous policy is restored afterwards."""
    try:
        old_policy, old_param = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        yield f"SCHED_FIFO refused: {exc!r}"
        return
    try:
        yield f"SCHED_FIFO {priority}"
    finally:
        os.sched_setscheduler(0, old_policy, old_param)


def _figures(r: RunResult) -> dict[str, float]:
    """Loop figures of one as-fast-as-possible run [s or ratios]."""
    d = r.signals()
    fmu = d["t_fmu"][np.isfinite(d["t_fmu"])]
    ctrl = d["t_controller"][np.isfinite(d["t_controller"])]
    ctrl_cpu = d["t_controller_cpu"][np.isfinite(d["t_controller_cpu"])]
    m = r.meta
    return {"loop_seconds": m["loop_seconds"], "real_time_factor": m["real_time_factor"],
            "fmu_median": float(np.median(fmu)), "fmu_mean": float(fmu.mean()),
            "fmu_cpu_per_step": m["fmu_cpu_seconds"] / max(fmu.size, 1),
            "controller_median": float(np.median(ctrl)),
            "controller_cpu_median": float(np.median(ctrl_cpu)),
            "controller_cpu_p999": float(np.percentile(ctrl_cpu, 99.9)),
            "master_cpu_mean": m["master_cpu_per_step"],
            "master_cpu_median": m["master_cpu_median"],
            "master_wall_per_step": (m["loop_seconds"] - float(fmu.sum()) - float(ctrl.sum()))
            / max(m["n_steps"], 1),
            "k1": r.merit["k1"], "k2": r.merit["k2"], "ee_error_max": r.merit["ee_error_max"]}


def _best(runs: list[RunResult]) -> RunResult:
    return min(runs, key=lambda r: r.meta["loop_seconds"])


def loop_bench(repeat: int = 3, settings: Settings | None = None) -> dict[str, Any]:
    """Closed-loop ``joint`` runs: ``repeat`` triples (defaults, tight reference, looser plant
    :data:`LOOSE_PLANT`) interleaved, the fastest of each kept; then paced runs (normal
    scheduler, and ``SCHED_FIFO`` where permitted).

    Returns:
        ``{"default": figures, "tight": figures, "loose": figures, "status": ..., "paced":
        [(label, pacing figures of :func:`cosim.master.pacing_figures`), ...]}``.
    """
    fast = settings if settings is not None else make_settings(
        {"scenario": "joint", "frozen_check": False})
    default, tight, loose = [], [], []
    for _ in range(repeat):
        default.append(run(fast))
        tight.append(run(fast, plant_overrides=TIGHT_REFERENCE))
        loose.append(run(fast.replace(**LOOSE_PLANT)))
    best_d, best_t = _best(default), _best(tight)
    paced = [("normal scheduler", run(fast.replace(realtime=True)).meta["pacing"])]
    with fifo_scheduling() as label:
        if label.startswith("SCHED_FIFO "):
            paced.append((label, run(fast.replace(realtime=True)).meta["pacing"]))
        else:
            paced.append((label, None))
    status = "ok" if all(r.status == "ok" for r in default + tight + loose) else "failed"
    return {"status": status, "steps": best_d.meta["n_steps"], "default": _figures(best_d),
            "tight": _figures(best_t), "loose": _figures(_best(loose)), "paced": paced}


def blas_bench(repeat: int = 3, settings: Settings | None = None) -> dict[str, Any]:
    """The closed-loop ``joint`` run on one BLAS thread (as every run computes) against the
    same run at the BLAS library's default thread count
    (:func:`fmu_build.numerics.library_default_threads`): ``repeat`` interleaved pairs, each
    run with the per-process caches emptied first (so that its setup builds the design); each
    figure is the smallest of its kind's runs (the one least disturbed by other processes).

    Returns:
        ``{"one": ..., "default": ...}``, each with ``threads`` (the BLAS threads in effect),
        ``controller_cpu_median``, ``controller_median`` (per step [s]), ``loop_seconds``
        (the 1 s run's loop) and ``setup_seconds`` (controller and FMU set up [s]); ``same``:
        whether the two kinds gave bit-identical k1 and k2.
    """
    from cosim import control

    fast = settings if settings is not None else make_settings(
        {"scenario": "joint", "frozen_check": False})
    runs: dict[str, list[RunResult]] = {"one": [], "default": []}
    for _ in range(repeat):
        control.clear_caches()
        runs["one"].append(run(fast))
        control.clear_caches()
        with library_default_threads():
            runs["default"].append(run(fast))
    out: dict[str, Any] = {}
    for kind, rs in runs.items():
        figs = [_figures(r) for r in rs]
        out[kind] = {"threads": max(lib["num_threads"] for lib in rs[0].meta["numerics"]["blas"]),
                     **{k: min(f[k] for f in figs) for k in (
                         "controller_cpu_median", "controller_median", "loop_seconds")},
                     "setup_seconds": min(r.meta["setup_seconds"] for r in rs)}
    a, b = runs["one"][0], runs["default"][0]
    out["same"] = a.merit["k1"] == b.merit["k1"] and a.merit["k2"] == b.merit["k2"]
    return out


def print_blas(r: dict[str, Any]) -> None:
    """Print :func:`blas_bench`'s figures: one thread, the default, and their ratio."""
    one, dft = r["one"], r["default"]
    print(f"BLAS threads: {one['threads']} (every run) | library default ({dft['threads']}) | "
          f"ratio default / one")
    for name, key, fmt in (("controller CPU median per step", "controller_cpu_median", _us),
                           ("controller wall median per step", "controller_median", _us),
                           ("loop wall time, 1 s simulated", "loop_seconds",
                            lambda x: f"{x:7.3f} s "),
                           ("setup (design built afresh)", "setup_seconds",
                            lambda x: f"{x:7.3f} s ")):
        ratio = dft[key] / one[key] if one[key] else math.nan
        print(f"  {name:<38s} {fmt(one[key])} | {fmt(dft[key])} | {ratio:5.2f}")
    print(f"  k1, k2 bit-identical across the two: {'yes' if r['same'] else 'no'}")


def _us(x: float) -> str:
    return f"{x * 1e6:7.1f} us"


def print_loop(r: dict[str, Any]) -> bool:
    """Print the loop figures with their bounds; True if every bound is met."""
    d, t = r["default"], r["tight"]
    tol = TIGHT_REFERENCE["integrator_tol"]
    print(f"status {r['status']}, {int(r['steps'])} steps; columns: defaults | tight reference "
          f"(integrator_tol = {tol:g}) | ratio reference / defaults")
    checks = []

    def line(name: str, key: str, fmt, bound: str = "", ok: bool | None = None) -> None:  # noqa: ANN001
        ratio = t[key] / d[key] if d[key] else math.nan
        verdict = "" if ok is None else f"  ({bound}: {_verdict(ok)})"
        if ok is not None:
            checks.append(ok)
        print(f"  {name:<38s} {fmt(d[key])} | {fmt(t[key])} | {ratio:5.2f}{verdict}")

    line("loop wall time, 1 s simulated", "loop_seconds", lambda x: f"{x:7.3f} s ")
    line("real-time factor", "real_time_factor", lambda x: f"{x:7.2f}   ",
         f">= {BOUND_RTF:g}", d["real_time_factor"] >= BOUND_RTF)
    line("FMU doStep median (wall)", "fmu_median", _us, f"<= {BOUND_FMU_STEP * 1e6:g} us",
         d["fmu_median"] <= BOUND_FMU_STEP)
    line("FMU calls, CPU per step (mean)", "fmu_cpu_per_step", _us)
    line("controller CPU median", "controller_cpu_median", _us,
         f"<= {BOUND_CONTROLLER * 1e6:g} us", d["controller_cpu_median"] <= BOUND_CONTROLLER)
    line("controller CPU p99.9", "controller_cpu_p999", _us)
    line("master own CPU per step (mean)", "master_cpu_mean", _us,
         f"<= {BOUND_MASTER * 1e6:g} us", d["master_cpu_mean"] <= BOUND_MASTER)
    line("master own CPU per step (median)", "master_cpu_median", _us)
    line("master, wall (loop - FMU - controller)", "master_wall_per_step", _us)
    for key, unit, scale in (("k1", "mrad", 1e3), ("k2", "mrad", 1e3),
                             ("ee_error_max", "mm", 1e3)):
        rel = abs(d[key] - t[key]) / abs(t[key]) if t[key] else math.nan
        ok = rel <= BOUND_FIGURES
        checks.append(ok)
        print(f"  {key + ' [' + unit + ']':<38s} {d[key] * scale:9.4f} | {t[key] * scale:9.4f} | "
              f"difference {rel:.2%} (<= {BOUND_FIGURES:.1%}: {_verdict(ok)})")
    lo = r["loose"]
    rels = ", ".join(f"{k} {(lo[k] - t[k]) / t[k]:+.3%}" for k in ("k1", "k2", "ee_error_max"))
    print(f"  looser plant ({', '.join(f'{k} = {v:g}' for k, v in LOOSE_PLANT.items())}; not "
          f"the default): real-time factor {lo['real_time_factor']:.2f} (>= {BOUND_RTF:g}: "
          f"{_verdict(lo['real_time_factor'] >= BOUND_RTF)}), FMU doStep median "
          f"{_us(lo['fmu_median'])}; vs tight reference: {rels}")
    for label, p in r["paced"]:
        if p is None:
            print(f"paced at 1 kHz, {label}")
            continue
        print(f"paced at 1 kHz, {label} (policy in the loop: {p['policy']}, gc off): deadline "
              f"misses {p['deadline_misses']}/{p['steps']}; lateness of the step starts: "
              f"median {_us(p['lateness_median'])}, p99 {_us(p['lateness_p99'])}, "
              f"p99.9 {_us(p['lateness_p999'])}, max {_us(p['lateness_max'])}")
    return all(checks)


@one_blas_thread()
def main(argv: list[str] | None = None) -> int:
    """Run the three benchmarks; 0 if every part ran and met its own target, else 1."""
    ap = argparse.ArgumentParser(prog="python -m cosim.bench", description=__doc__)
    ap.add_argument("--quick", action="store_true", help="shorter FMU and controller benches")
    ap.add_argument("--skip-parts", action="store_true",
                    help="only the closed-loop timing (skip the FMU and controller benches)")
    ap.add_argument("--repeat", type=int, default=3,
                    help="interleaved pairs of closed-loop runs (the fastest of each is kept)")
    args = ap.parse_args(argv)
    codes = []
    if not args.skip_parts:
        from fmu_build.bench import main as fmu_bench
        from pycontroller.bench import main as ctrl_bench

        parts = (("1/3 FMU (fmu_build.bench)", fmu_bench, ["--quick"] if args.quick else []),
                 ("2/3 controller (pycontroller.bench)", ctrl_bench,
                  ["--steps", "2000"] if args.quick else []))
        for title, fn, argv_part in parts:
            print("=" * 30, title, "=" * 30, flush=True)
            t0 = time.perf_counter()
            try:
                codes.append(int(fn(argv_part) or 0))
            except Exception as exc:  # a part's failure must not hide the other figures
                print(f"!! {title} failed: {exc!r}")
                codes.append(1)
            print(f"({title}: {time.perf_counter() - t0:.1f} s, exit code {codes[-1]})")
    print("=" * 30, "3/3 closed loop (cosim, joint scenario, 1 s)", "=" * 30, flush=True)
    print(f"load average before: {_load()} on {os.cpu_count()} CPUs (wall-clock figures include "
          f"preemption by other processes; the CPU figures do not)", flush=True)
    r = loop_bench(args.repeat)
    ok = print_loop(r)
    print(f"load average after: {_load()}")
    print(f"closed-loop bounds: {_verdict(ok)}")
    codes.append(0 if r["status"] == "ok" and ok else 1)
    print_blas(blas_bench(args.repeat))
    from cosim.bench_cluster import main as cluster_bench

    print("=" * 30, "batches on Dask, 1 and 2 workers (cosim.bench_cluster)", "=" * 30,
          flush=True)
    codes.append(cluster_bench([]))
    return 0 if all(c == 0 for c in codes) else 1


if __name__ == "__main__":
    raise SystemExit(main())
