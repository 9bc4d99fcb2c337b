"""Runs do not depend on the BLAS thread count (fmu_build.numerics): a run in this process with
several BLAS threads forced on it is bit-identical to the same run on a Dask worker (one
thread, as the nanny starts it), and a run here on one thread to the same run on a worker with
several forced on it; each run records its numerical environment."""

from __future__ import annotations

import os
import pathlib
import sys
from typing import Any

import cloudpickle
import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from cosim import cache, cluster, control, runner
from cosim.runner import RunSpec, run_one, run_specs
from cosim.settings import DEFAULT_FMU, make_settings
from fmu_build.numerics import cpu_model, numerical_environment, one_blas_thread

cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import tests/

SHORT = {"scenario": "joint", "duration": 0.05, "frozen_check": False}

#: BLAS threads forced on a process: several even on a one-core machine (OpenBLAS then splits
#: its kernels into as many blocks all the same, which is what changes the order of the sums).
FORCED = max(2, os.cpu_count() or 1)


@pytest.fixture(scope="module", autouse=True)
def _fmu() -> None:
    if not DEFAULT_FMU.is_file():  # make test builds it first; build here when run alone
        from fmu_build.package.build import build

        build((1, 2, 2, 1), DEFAULT_FMU.parent, DEFAULT_FMU.parent.parent / "build")


def _blas_threads() -> list[int]:
    """Thread counts of the BLAS libraries loaded here (numpy's and scipy's loaded first)."""
    import numpy  # noqa: F401 - loads its BLAS
    import scipy.linalg  # noqa: F401 - likewise

    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


def _set_worker_threads(n: int) -> list[int]:
    """On a worker: set every BLAS library to ``n`` threads and forget the designs it has
    memoized (so that its next run builds them at that count); the new thread counts."""
    _blas_threads()
    threadpool_limits(n, user_api="blas")
    control.clear_caches()
    return _blas_threads()


def _bits(figures: dict[str, Any]) -> dict[str, str]:
    """Figures as their exact bits (NaN equal to NaN), without the measured times (the
    controller's latencies, the wall time: the machine's, not the model's)."""
    return {k: float(v).hex() if isinstance(v, int | float) else repr(v)
            for k, v in figures.items() if not k.startswith("latency") and k != "wall"}


def _here(s: Any, cache_dir: pathlib.Path) -> tuple[Any, cache.Entry]:
    """``s`` run in this process, its design built first outside the run (memoized, as a study
    or an earlier run of the process would); the result and its cache entry (diagnostics)."""
    control.clear_caches()
    control.fixed_design(s)
    res, cached = run_one(s, cache_dir)
    assert not cached and res.ok
    entry = cache.load(cache_dir, cache.run_key(s), None)
    assert entry is not None
    return res, entry


def _on_worker(s: Any, cache_dir: pathlib.Path) -> tuple[runner.RunRecord, cache.Entry]:
    recs, st = run_specs([RunSpec("w", s)], cache_dir, jobs=1, progress=False)
    assert st.errors == [] and st.computed == 1 and recs[0].ok
    entry = cache.load(cache_dir, recs[0].key, list(runner.COMPACT_COLUMNS))
    assert entry is not None
    return recs[0], entry


def _assert_identical(res: Any, entry: cache.Entry, rec: runner.RunRecord) -> None:
    """The in-process run (result and cache entry) and the worker's record: the same bits in
    every figure of merit, every kept signal and every loop diagnostic."""
    assert _bits(res.merit) == _bits(rec.merit)
    sig = res.signals()
    differ = [c for c in runner.COMPACT_COLUMNS
              if not np.array_equal(sig[c], rec.signals[c], equal_nan=True)]
    assert differ == [], f"signals differ between this process and the worker: {differ}"
    assert _bits(entry.info) == _bits(rec.info)


def _assert_environment(meta: dict[str, Any]) -> None:
    """The numerical environment a run recorded: this machine's, one thread in effect."""
    import scipy

    env = meta["numerics"]
    assert env["numpy"] == np.__version__ and env["scipy"] == scipy.__version__
    assert env["cpu"] == cpu_model() and env["cpu"].strip()
    assert env["cpus"] >= 1
    loaded = {os.path.basename(lib["filepath"]) for lib in threadpool_info()
              if lib["user_api"] == "blas"}
    assert {b["library"] for b in env["blas"]} == loaded
    for b in env["blas"]:
        assert b["num_threads"] == 1, b
        assert b["internal_api"] and b["version"], b


def test_cpu_model_is_the_one_proc_cpuinfo_names() -> None:
    path = pathlib.Path("/proc/cpuinfo")
    if not path.is_file():
        pytest.skip("this machine has no /proc/cpuinfo (not Linux): nothing independent to "
                    "compare the fallback with")
    names = [line.split(":", 1)[1].strip() for line in path.read_text().splitlines()
             if line.split(":", 1)[0].strip() == "model name"]
    assert names and cpu_model() == names[0]


def test_the_limit_holds_inside_and_is_lifted_after() -> None:
    """Inside a block (and a nested one) every BLAS library runs on one thread; after it, the
    count forced before is back; the environment reads the count in effect."""
    with threadpool_limits(FORCED, user_api="blas"):
        if set(_blas_threads()) != {FORCED}:
            pytest.skip(f"this machine's BLAS refuses {FORCED} threads ({_blas_threads()}): "
                        "a single-threaded build, nothing depends on the count")
        with one_blas_thread():
            assert set(_blas_threads()) == {1}
            with one_blas_thread():
                assert set(_blas_threads()) == {1}
            assert set(_blas_threads()) == {1}
            assert {b["num_threads"] for b in numerical_environment()["blas"]} == {1}
        assert set(_blas_threads()) == {FORCED}
        assert {b["num_threads"] for b in numerical_environment()["blas"]} == {FORCED}


@pytest.mark.cluster
@pytest.mark.slow
def test_a_run_here_with_several_blas_threads_equals_the_run_on_a_worker(
        tmp_path: pathlib.Path) -> None:
    """Several BLAS threads forced on this process, the worker as Dask starts it (one thread);
    then this process on one thread and the worker with several forced on it: every run is
    bit-identical to the others, and each recorded one thread in effect (without the limit
    the pairs differ where threaded kernels sum in another order: docs/cosim.md)."""
    s = make_settings(SHORT)
    with threadpool_limits(FORCED, user_api="blas"):
        if set(_blas_threads()) != {FORCED}:
            pytest.skip(f"this machine's BLAS refuses {FORCED} threads ({_blas_threads()}): "
                        "a single-threaded build, nothing depends on the count")
        res, entry = _here(s, tmp_path / "here")
        assert set(_blas_threads()) == {FORCED}  # the limit did not outlive the run
    rec, w_entry = _on_worker(s, tmp_path / "worker")
    _assert_identical(res, entry, rec)
    _assert_environment(res.meta)
    _assert_environment(w_entry.meta)

    cl = cluster.client(1)  # the worker of the run above
    before = list(cl.run(_blas_threads).values())[0]
    try:
        assert set(next(iter(cl.run(_set_worker_threads, FORCED).values()))) == {FORCED}
        with threadpool_limits(1, user_api="blas"):
            res1, entry1 = _here(s, tmp_path / "here-one")
        rec1, w_entry1 = _on_worker(s, tmp_path / "worker-forced")
        assert set(next(iter(cl.run(_blas_threads).values()))) == {FORCED}  # still forced
    finally:
        cl.run(_set_worker_threads, min(before) if before else 1)
    _assert_identical(res1, entry1, rec1)
    _assert_identical(res, entry, rec1)
    assert {b["num_threads"] for b in w_entry1.meta["numerics"]["blas"]} == {1}
