"""``make bench``: FMU speed, controller latency, and the whole loop's real-time factor.

Runs, in order: ``fmu_build.bench.main()`` (doStep cost and accuracy vs the Radau reference),
``pycontroller.bench.main()`` (observer + MPC latency on the linearized plant), then a short
closed-loop co-simulation (``joint``, 1 s, as fast as possible and paced in real time) and prints
its figures and the ratios between the parts: FMU doStep and controller step as fractions of Ts,
real-time factor of the whole loop, deadline misses when paced at 1 kHz.

Run: ``python -m cosim.bench [--quick]`` (``--quick``: default FMU setting only, 2000 controller
steps).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from cosim.master import run
from cosim.settings import make_settings


def loop_bench(repeat: int = 3) -> dict[str, float]:
    """Closed-loop ``joint`` runs: best-of-``repeat`` as fast as possible, then one paced run.

    Returns:
        figures [s or ratios]: loop seconds, real-time factor, FMU and controller medians,
        paced-run deadline misses.
    """
    fast = make_settings({"scenario": "joint", "frozen_check": False})
    runs = [run(fast) for _ in range(repeat)]
    best = min(runs, key=lambda r: r.meta["loop_seconds"])
    d = best.signals()
    paced = run(fast.replace(realtime=True))
    pd = paced.signals()
    ctrl = d["t_controller"][np.isfinite(d["t_controller"])]
    fmu = d["t_fmu"][np.isfinite(d["t_fmu"])]
    return {
        "status": best.status,
        "steps": float(best.meta["n_steps"]),
        "loop_seconds": best.meta["loop_seconds"],
        "real_time_factor": best.meta["real_time_factor"],
        "fmu_median": float(np.median(fmu)),
        "controller_median": float(np.median(ctrl)),
        "controller_p999": float(np.percentile(ctrl, 99.9)),
        "controller_cpu_p999": float(np.nanpercentile(d["t_controller_cpu"], 99.9)),
        "other_per_step": (best.meta["loop_seconds"] - float(fmu.sum()) - float(ctrl.sum()))
        / best.meta["n_steps"],
        "fmu_mean": float(fmu.mean()),
        "controller_mean": float(ctrl.mean()),
        "paced_loop_seconds": paced.meta["loop_seconds"],
        "paced_misses": float(paced.meta["deadline_misses"]),
        "paced_miss_fraction": paced.meta["deadline_misses"] / paced.meta["n_steps"],
        "paced_controller_p999": float(np.percentile(
            pd["t_controller"][np.isfinite(pd["t_controller"])], 99.9)),
        "k1": best.merit["k1"],
    }


def main(argv: list[str] | None = None) -> int:
    """Run the three benchmarks; 0 if every part ran and met its own target, else 1."""
    ap = argparse.ArgumentParser(prog="python -m cosim.bench", description=__doc__)
    ap.add_argument("--quick", action="store_true", help="shorter FMU and controller benches")
    ap.add_argument("--skip-parts", action="store_true",
                    help="only the closed-loop timing (skip the FMU and controller benches)")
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
    print(f"load average: {' '.join(f'{v:.2f}' for v in os.getloadavg())} on {os.cpu_count()}"
          " CPUs (wall-clock tails include preemption by other processes)")
    r = loop_bench()
    Ts = 1e-3
    print(f"status {r['status']}, {int(r['steps'])} steps, k1 = {r['k1'] * 1e3:.3f} mrad")
    print(f"as fast as possible: {r['loop_seconds']:.3f} s for 1 s simulated -> real-time "
          f"factor {r['real_time_factor']:.2f}")
    print(f"  per step: FMU doStep median {r['fmu_median'] * 1e6:.1f} us "
          f"({r['fmu_median'] / Ts:.0%} of Ts), controller median "
          f"{r['controller_median'] * 1e6:.1f} us ({r['controller_median'] / Ts:.0%} of Ts)")
    print(f"  per step, means: FMU {r['fmu_mean'] * 1e6:.1f} us, controller "
          f"{r['controller_mean'] * 1e6:.1f} us, master (reading 46 variables, checks, "
          f"recording) {r['other_per_step'] * 1e6:.1f} us")
    print(f"  controller p99.9: wall {r['controller_p999'] * 1e6:.1f} us, CPU "
          f"{r['controller_cpu_p999'] * 1e6:.1f} us; ratio FMU / controller (medians) "
          f"{r['fmu_median'] / r['controller_median']:.1f}")
    print(f"paced at 1 kHz: {r['paced_loop_seconds']:.3f} s wall, deadline misses "
          f"{int(r['paced_misses'])} ({r['paced_miss_fraction']:.1%} of steps)")
    codes.append(0 if r["status"] == "ok" else 1)
    from cosim.bench_cluster import main as cluster_bench

    print("=" * 30, "batches on Dask, 1 and 2 workers (cosim.bench_cluster)", "=" * 30,
          flush=True)
    codes.append(cluster_bench([]))
    return 0 if all(c == 0 for c in codes) else 1


if __name__ == "__main__":
    raise SystemExit(main())
