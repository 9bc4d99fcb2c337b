"""Batches on Dask: the reduced report's runs on the embedded cluster with 1, then 2, workers.

Each size starts its own local cluster (start-up: the worker processes and their imports,
timed apart), then computes every run of the reduced report from an empty cache. It prints
per size the batch's wall time, the CPU time of the workers and of this process, the load
average, and the scaling ratio (wall time on 1 worker / on 2). On a machine shared with other
jobs the ratio falls short of the number of workers by what the others take.

Run: ``python -m cosim.bench_cluster [--workers 1,2] [--size reduced|full]`` (part of
``make bench``).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from typing import Any

from fmu_build.numerics import one_blas_thread


def _warm() -> float:
    """On a worker: import what a run imports and compute the code version; its CPU time [s]."""
    from cosim import cache, runner  # noqa: F401 - the imports are the point

    cache.code_version()
    return time.process_time()


def _cpu() -> float:
    return time.process_time()


def batch_on(n_workers: int, size: str = "reduced") -> dict[str, Any]:
    """The report's runs at ``size`` from an empty cache on a fresh local cluster of
    ``n_workers`` worker processes.

    Returns:
        ``start_s`` (cluster up and workers warm), ``wall_s`` (the batch), ``worker_cpu_s`` and
        ``client_cpu_s`` (CPU time of the batch), ``runs``, ``ok``, ``errors``, ``load``
        (1-min load average before, after).
    """
    from cosim import cluster
    from cosim.runner import run_specs
    from cosim.studies import STUDIES

    specs = [sp for st in STUDIES.values() for sp in st.specs(size)]
    cluster.close()
    t0 = time.perf_counter()
    client = cluster.client(n_workers)
    client.wait_for_workers(n_workers, timeout=120)
    client.run(_warm)
    start = time.perf_counter() - t0
    load0 = os.getloadavg()[0]
    cpu0 = sum(client.run(_cpu).values())
    own0 = time.process_time()
    with tempfile.TemporaryDirectory(prefix="bench-cluster-") as d:
        t1 = time.perf_counter()
        records, stats = run_specs(specs, d, jobs=n_workers, progress=False)
        wall = time.perf_counter() - t1
    out = {"workers": n_workers, "start_s": start, "wall_s": wall,
           "worker_cpu_s": sum(client.run(_cpu).values()) - cpu0,
           "client_cpu_s": time.process_time() - own0, "runs": stats.computed,
           "ok": len({r.key for r in records if r.ok}), "errors": len(stats.errors),
           "load": (load0, os.getloadavg()[0])}
    cluster.close()
    return out


@one_blas_thread()
def main(argv: list[str] | None = None) -> int:
    """Print the batch figures per cluster size and the scaling ratio; 0 if no run errored."""
    ap = argparse.ArgumentParser(prog="python -m cosim.bench_cluster", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workers", default="1,2", help="cluster sizes, comma separated")
    ap.add_argument("--size", default="reduced", choices=("reduced", "full"))
    args = ap.parse_args(argv)
    sizes = [int(w) for w in args.workers.split(",") if w.strip()]
    print(f"the {args.size} report's runs on the embedded Dask cluster, from an empty cache; "
          f"{os.cpu_count()} CPUs", flush=True)
    res = []
    for n in sizes:
        r = batch_on(n, args.size)
        res.append(r)
        print(f"  {n} worker{'s' if n != 1 else ' '}: {r['runs']} runs in {r['wall_s']:.2f} s "
              f"(CPU: workers {r['worker_cpu_s']:.1f} s, client {r['client_cpu_s']:.1f} s); "
              f"start-up {r['start_s']:.1f} s; {r['ok']} ok, {r['errors']} errors; load "
              f"{r['load'][0]:.2f} -> {r['load'][1]:.2f}", flush=True)
    if len(res) >= 2 and res[-1]["wall_s"] > 0:
        a, b = res[0], res[-1]
        print(f"  scaling ratio (wall on {a['workers']} / on {b['workers']} workers): "
              f"{a['wall_s'] / b['wall_s']:.2f} (ideal {b['workers'] / a['workers']:g}); "
              f"CPU per run {a['worker_cpu_s'] / max(a['runs'], 1):.2f} s on "
              f"{a['workers']}, {b['worker_cpu_s'] / max(b['runs'], 1):.2f} s on "
              f"{b['workers']}")
    return 0 if all(r["errors"] == 0 for r in res) else 1


if __name__ == "__main__":
    raise SystemExit(main())
