"""Where batches of runs execute: the ``dask.distributed`` client of :func:`cosim.runner.run_specs`.

- **Default**: a ``LocalCluster`` of worker processes on this machine, one thread each, one per
  core (or ``jobs``). It is started by the first batch of the process, reused by the later ones
  (of the same size) and closed when the process exits. Nothing to set up.
- **An existing cluster**: the address of its scheduler (``tcp://host:8786``), given by
  ``python -m cosim study|report --scheduler ADDRESS`` (:func:`use_scheduler`) or by the
  environment variable :data:`SCHEDULER_ENV`. Its workers need the installed package only (no
  shared file system): the FMU goes to each worker once, keyed by its SHA-256
  (:mod:`cosim.fmu_transfer`), and results come back to this process, which owns the run cache.
  ``docs/cosim.md`` shows how to start one (``dask scheduler``, ``dask worker``, SLURM).

A worker that dies while it computes a run loses that run; the scheduler gives it to another
worker, and after :data:`RETRIES` such retries reports it (``KilledWorker``). The embedded
cluster's scheduler is configured so; an external scheduler uses its own
``distributed.scheduler.allowed-failures`` (docs/cosim.md says how to set it to 1).

``distributed`` is imported inside the functions of this module only: importing ``cosim`` and
the single-run command (``python -m cosim run``) never load it.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from cosim.settings import SettingsError

if TYPE_CHECKING:
    from distributed import Client

#: Environment variable naming the scheduler of an existing cluster (``tcp://host:8786``).
SCHEDULER_ENV = "FFB_DASK_SCHEDULER"

#: Times a run is given to another worker after the worker computing it died.
RETRIES = 1

#: Dask settings of the embedded cluster: the retry rule, and less bookkeeping than Dask's
#: defaults (no statistical profiler sampling the runs' stacks every 10 ms, memory and system
#: monitors polled less often), which cut the CPU time of a batch by about a tenth here.
LOCAL_CONFIG: dict[str, Any] = {
    "distributed.scheduler.allowed-failures": RETRIES,
    "distributed.worker.profile.enabled": False,
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
}



class ClusterError(SettingsError):
    """The cluster cannot be used (scheduler unreachable, no workers): bad input, nothing ran."""


@dataclass
class _Connection:
    """The client in use, what it was made for, and the local cluster it owns (if any)."""

    key: tuple[str, Any]
    client: Client
    cluster: Any | None
    shipped: set[str]


_lock = threading.Lock()
_current: _Connection | None = None
_override: list[str | None] = []
_at_exit: list[bool] = []


def machine_workers() -> int:
    """Worker processes of the embedded cluster by default: the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def scheduler_address() -> str | None:
    """The external scheduler in effect: :func:`use_scheduler`, else ``$FFB_DASK_SCHEDULER``,
    else None (the embedded local cluster)."""
    if _override and _override[-1]:
        return _override[-1]
    env = os.environ.get(SCHEDULER_ENV, "").strip()
    return env or None


@contextlib.contextmanager
def use_scheduler(address: str | None) -> Iterator[None]:
    """Within the block, batches go to the scheduler at ``address`` (None: no change).

    Raises:
        ClusterError: ``address`` is empty or blank.
    """
    if address is not None and not address.strip():
        raise ClusterError("--scheduler needs an address such as tcp://127.0.0.1:8786")
    _override.append(address.strip() if address else None)
    try:
        yield
    finally:
        _override.pop()


@contextlib.contextmanager
def _workers_ignore_sigint() -> Iterator[None]:
    """Ignore SIGINT while the cluster's worker processes are started, so they inherit
    that: a Ctrl-C (sent to the whole process group) reaches this process alone, which closes
    the cluster, instead of every worker printing its traceback. SIGINT is also blocked
    meanwhile, so one that comes during the start is kept (the kernel queues a blocked
    signal even while it is ignored) and delivered once the handler is back."""
    import signal

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    handler = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, handler)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)


def _start_local(n: int) -> tuple[Client, Any]:
    import dask
    from distributed import Client, LocalCluster

    try:
        with dask.config.set(LOCAL_CONFIG), _workers_ignore_sigint():
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address="127.0.0.1:0")
    except Exception as exc:  # e.g. a script without a main guard: its workers re-run it
        raise ClusterError(f"the local Dask cluster of {n} worker(s) did not start ({exc}); a "
                           "script that runs batches must do so under `if __name__ == "
                           "'__main__':` (the worker processes import the main module)"
                           ) from exc
    try:
        client = Client(cluster, set_as_default=False)
    except BaseException:
        cluster.close()
        raise
    return client, cluster


def connect_timeout() -> float:
    """Seconds to wait for an external scheduler to answer, and then for its first worker:
    Dask's ``distributed.comm.timeouts.connect`` (default 30 s; e.g.
    ``DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT=5s``)."""
    import dask
    from dask.utils import parse_timedelta

    return float(parse_timedelta(dask.config.get("distributed.comm.timeouts.connect"), "s"))


#: Longest wait for the scheduler's TCP port to accept a connection [s] (a refused port
#: answers at once; a host that drops the packets is given this long).
PROBE_TIMEOUT = 5.0


def check_reachable(address: str, wait: float = PROBE_TIMEOUT) -> None:
    """Refuse (:class:`ClusterError`) a scheduler whose TCP port does not accept a connection
    within ``wait`` [s], before a Dask client waits for it (its retries take the whole
    :func:`connect_timeout`)."""
    import socket

    from distributed.comm import get_address_host_port

    try:
        host, port = get_address_host_port(address)
    except (ValueError, NotImplementedError, TypeError):
        return  # not a TCP address: Dask's own timeout applies
    try:
        socket.create_connection((host, port), timeout=wait).close()
    except OSError as exc:
        raise ClusterError(f"cannot reach the Dask scheduler at {address}: "
                           f"{exc.strerror or exc} (start one with `dask scheduler`, see "
                           "docs/cosim.md)") from None


def _connect(address: str) -> Client:
    from distributed import Client

    wait = connect_timeout()
    check_reachable(address, min(wait, PROBE_TIMEOUT))
    try:
        client = Client(address, timeout=wait, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ClusterError(f"cannot reach the Dask scheduler at {address}: {exc} (start one "
                           "with `dask scheduler`, see docs/cosim.md)") from exc
    try:
        client.wait_for_workers(1, timeout=wait)
    except (TimeoutError, OSError) as exc:
        client.close()
        raise ClusterError(f"the Dask scheduler at {address} has no worker after {wait:g} s "
                           f"(start some with `dask worker {address}`)") from exc
    return client


def client(jobs: int | None = None) -> Client:
    """The client batches are submitted to (created on first use, then reused).

    Args:
        jobs: worker processes of the embedded local cluster (default :func:`machine_workers`);
            ignored when an external scheduler is in effect (:func:`scheduler_address`).

    Raises:
        ClusterError: the external scheduler cannot be reached or has no worker.
    """
    global _current
    address = scheduler_address()
    key: tuple[str, Any] = ("scheduler", address) if address else (
        "local", max(1, jobs or machine_workers()))
    with _lock:
        if _current is not None and _current.key == key and _current.client.status == "running":
            return _current.client
        _close_locked()
        if address:
            cl, owned = _connect(address), None
        else:
            cl, owned = _start_local(key[1])
        _current = _Connection(key, cl, owned, set())
        if not _at_exit:  # after distributed's own exit hooks: this one runs before them
            atexit.register(close)
            _at_exit.append(True)
        return cl


def shipped(cl: Client) -> set[str]:
    """SHA-256 of the FMUs already registered with ``cl``'s scheduler (by this process)."""
    with _lock:
        if _current is not None and _current.client is cl:
            return _current.shipped
    return set()


def worker_count(cl: Client) -> int:
    """Workers connected to ``cl``'s scheduler now."""
    return len(cl.nthreads())


def worker_pids(cl: Client) -> dict[str, int]:
    """Worker address -> process id (asked of each worker)."""
    return {addr: int(pid) for addr, pid in cl.run(os.getpid).items()}


def _close_locked() -> None:
    global _current
    conn, _current = _current, None
    if conn is None:
        return
    with contextlib.suppress(Exception):
        conn.client.close()
    if conn.cluster is not None:
        with contextlib.suppress(Exception):
            conn.cluster.close()


def close() -> None:
    """Close the client and the embedded cluster, if any (also done at exit)."""
    with _lock:
        _close_locked()


def close_interrupted() -> None:
    """Close after an interrupt (Ctrl-C) without Dask's log lines: the embedded cluster's
    worker processes are killed first (the runs they compute are abandoned; nothing of them
    is stored), so none of them reports its cancelled task."""
    import logging
    import signal

    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL)
    with _lock:
        cluster = _current.cluster if _current is not None else None
        if cluster is not None:
            for nanny in list(getattr(cluster, "workers", {}).values()):
                pid = getattr(getattr(nanny, "process", None), "pid", None)
                if pid:
                    with contextlib.suppress(OSError):
                        os.kill(pid, signal.SIGKILL)
        _close_locked()
