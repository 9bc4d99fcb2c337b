"""BLAS/LAPACK on one thread for the numerical work, and the numerical environment of a run.

OpenBLAS's threaded kernels sum in another order than its single-threaded ones, so a result
depends on the thread count. Simulations, designs and benchmarks run inside
:func:`one_blas_thread` (through ``threadpoolctl``), so that they give the same bits in any
process (a Dask worker, started with one thread, or the client, with one per core by default).
docs/cosim.md, "Reproducibility", says what that covers.
"""

from __future__ import annotations

import contextlib
import os
import platform
import sys
import threading
from collections.abc import Iterator
from functools import lru_cache
from typing import Any

__all__ = ["blas_libraries", "cpu_model", "library_default_threads", "numerical_environment",
           "one_blas_thread"]


class _State:
    """The process's limit: how many :func:`one_blas_thread` blocks are open (in any thread),
    how many :func:`library_default_threads` blocks, and the libraries set to one thread with
    the thread count each had before (restored when the last block closes)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.depth = 0
        self.bypass = 0
        self.limited: dict[str, tuple[Any, int]] = {}
        self.libraries: list[Any] | None = None
        self.modules = -1  # len(sys.modules) at the last scan of the loaded libraries


_STATE = _State()


def _scan() -> list[Any]:
    """The BLAS libraries loaded in this process (threadpoolctl's controllers), after loading
    numpy's and scipy's (the wheels bundle one OpenBLAS each)."""
    import numpy  # noqa: F401 - the import loads its BLAS
    import scipy.linalg  # noqa: F401 - likewise
    from threadpoolctl import ThreadpoolController

    return list(ThreadpoolController().select(user_api="blas").lib_controllers)


def blas_libraries(rescan: bool = False) -> list[Any]:
    """threadpoolctl's controllers of the loaded BLAS libraries (``user_api == "blas"``).

    The scan runs once, and again on ``rescan`` when modules were imported since the last one
    (a shared library is loaded by the import of an extension module)."""
    st = _STATE
    if st.libraries is None or (rescan and len(sys.modules) != st.modules):
        st.libraries = _scan()
        st.modules = len(sys.modules)
    return st.libraries


def _set(lib: Any, n: int) -> None:
    """Set ``lib`` to ``n`` threads from whichever thread calls. threadpoolctl lets one thread
    only (the first to set a limit) change OpenBLAS's process-wide count and silently ignores
    the others (a Dask worker's task thread would then leave the count where its main thread
    put it); the lock of this module orders the calls, so the claim is released around each."""
    release = getattr(type(lib), "clear_controlling_thread", None)
    if release is not None:
        release(force=True)
    lib.set_num_threads(n)
    if release is not None:
        release(force=True)


def _apply(rescan: bool) -> None:
    """Bring the libraries to the state the open blocks ask for (with the lock held): one
    thread each while a :func:`one_blas_thread` block is open and no
    :func:`library_default_threads` block, else the thread counts they had before."""
    st = _STATE
    if st.depth > 0 and st.bypass == 0:
        for lib in blas_libraries(rescan):
            n = lib.num_threads
            if lib.filepath not in st.limited:
                st.limited[lib.filepath] = (lib, n)
            if n != 1:
                _set(lib, 1)
    else:
        for lib, n in st.limited.values():
            if n != 1:
                _set(lib, n)
        st.limited.clear()


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Within the block (or the decorated function), every loaded BLAS/LAPACK library runs
    on one thread; afterwards it has the thread count it had before.

    Re-entrant and shared by the threads of the process (the count is process-wide): the
    first block to open sets the limit, the last to close lifts it. A block opened inside
    another costs two lock acquisitions and one ``get_num_threads`` call per library, the
    outermost one the ``set_num_threads`` calls too (docs/cosim.md, "Reproducibility", has
    the figures). Also a decorator: ``@one_blas_thread()``."""
    st = _STATE
    with st.lock:
        st.depth += 1
        _apply(rescan=st.depth == 1)
    try:
        yield
    finally:
        with st.lock:
            st.depth -= 1
            if st.depth == 0:
                _apply(rescan=False)


@contextlib.contextmanager
def library_default_threads() -> Iterator[None]:
    """Within the block, BLAS runs at the thread count it has outside :func:`one_blas_thread`
    (the library's default, one per core, unless the process set another), even inside such
    a block: for benchmarks that compare the two. Not for results: a run computed here is not
    bit-identical to the same run elsewhere."""
    st = _STATE
    with st.lock:
        st.bypass += 1
        _apply(rescan=False)
    try:
        yield
    finally:
        with st.lock:
            st.bypass -= 1
            _apply(rescan=False)


@lru_cache(maxsize=1)
def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; else :func:`platform.processor`, else the
    machine type)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() == "model name" and value.strip():
                    return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def numerical_environment() -> dict[str, Any]:
    """What computes a run's numbers: numpy's and scipy's versions, the CPU model, the logical
    CPUs the process may use, and per loaded BLAS library its API (``openblas``, ``mkl``...),
    file name, version, threading layer, kernel architecture (the core type it detected) and
    the thread count in effect now (inside :func:`one_blas_thread`: 1). A new dict of JSON
    values."""
    import numpy
    import scipy

    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cpus = os.cpu_count() or 1
    blas = []
    for lib in blas_libraries():
        info = lib.info()
        blas.append({"internal_api": info.get("internal_api"),
                     "library": os.path.basename(str(info.get("filepath", ""))),
                     "version": info.get("version"),
                     "threading_layer": info.get("threading_layer"),
                     "architecture": info.get("architecture"),
                     "num_threads": int(info["num_threads"])})
    return {"numpy": numpy.__version__, "scipy": scipy.__version__, "cpu": cpu_model(),
            "cpus": cpus, "blas": blas}
