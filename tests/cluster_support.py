"""Helpers of the tests that run batches on Dask: faults put into the workers' processes, and a
real ``dask scheduler`` with ``dask worker`` processes on 127.0.0.1."""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from typing import Any

import cloudpickle

cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import tests/

#: The ``dask`` command of this environment.
DASK = pathlib.Path(sys.executable).with_name("dask")


def _install_run(fault: Callable[..., Any] | None) -> bool:
    """On a worker: make ``cosim.runner.run`` ``fault`` (None: the master's run again)."""
    import cosim.master
    import cosim.runner

    cosim.runner.run = fault if fault is not None else cosim.master.run
    return True


@contextlib.contextmanager
def run_replaced_on_workers(client: Any, fault: Callable[..., Any]) -> Iterator[None]:
    """Within the block, every worker of ``client`` runs ``fault`` instead of the master's
    ``run`` (a fault of the worker's machine, where the pool's patches cannot reach)."""
    client.run(_install_run, fault)
    try:
        yield
    finally:
        client.run(_install_run, None)


def _stop(procs: list[subprocess.Popen[bytes]], timeout: float = 15.0) -> None:
    """SIGTERM each process group (a ``dask worker`` and its worker process), SIGKILL after
    ``timeout``."""
    for p in procs:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGTERM)
    deadline = time.monotonic() + timeout
    for p in procs:
        try:
            p.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(5)


@contextlib.contextmanager
def dask_cluster(base: pathlib.Path, n_workers: int = 2,
                 timeout: float = 90.0) -> Iterator[str]:
    """A ``dask scheduler`` on a free port of 127.0.0.1 and ``n_workers`` ``dask worker``
    processes (one thread each, each in its own directory), as a user starts them by hand.

    The scheduler retries a run whose worker died once (``allowed-failures`` 1, set by its
    environment). Yields the scheduler's address; stops everything on exit.

    Raises:
        TimeoutError: the scheduler or its workers were not up within ``timeout`` seconds.
    """
    base.mkdir(parents=True, exist_ok=True)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES"] = "1"
    info = base / "scheduler.json"
    procs: list[subprocess.Popen[bytes]] = []
    log = open(base / "cluster.log", "wb")  # noqa: SIM115 - closed below
    try:
        procs.append(subprocess.Popen(
            [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(info)], cwd=base, env=env, stdout=log,
            stderr=subprocess.STDOUT, start_new_session=True))
        deadline = time.monotonic() + timeout
        while not info.is_file() or not info.read_text().strip():
            if procs[0].poll() is not None or time.monotonic() > deadline:
                raise TimeoutError(f"no dask scheduler: see {base / 'cluster.log'}")
            time.sleep(0.1)
        time.sleep(0.2)  # (the file is written in one go; let it land)
        address = json.loads(info.read_text())["address"]
        for i in range(n_workers):
            wdir = base / f"worker{i}"
            wdir.mkdir(exist_ok=True)
            procs.append(subprocess.Popen(
                [str(DASK), "worker", address, "--nthreads", "1", "--nworkers", "1",
                 "--host", "127.0.0.1", "--no-dashboard", "--local-directory", str(wdir),
                 "--name", f"w{i}"], cwd=wdir, env=env, stdout=log,
                stderr=subprocess.STDOUT, start_new_session=True))
        from distributed import Client

        with Client(address, timeout=timeout, set_as_default=False) as c:
            c.wait_for_workers(n_workers, timeout=timeout)
        yield address
    finally:
        from cosim import cluster

        cluster.close()  # the runner's client to this scheduler, before the scheduler goes
        _stop(procs[1:])
        _stop(procs[:1])
        log.close()
