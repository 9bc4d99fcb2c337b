"""The FMU files of a batch on every Dask worker, without a shared file system.

The client reads each FMU of a batch once, checks its bytes against the SHA-256 the runs were
keyed with, and registers one worker plugin per FMU (:class:`FmuFile`, named by the hash). The
scheduler keeps it and gives it to every worker, the ones that join later included (a worker
restarted by its nanny gets it again), and skips a plugin it already has: each FMU travels to a
worker once per worker process, whatever the number of batches and runs. On the worker, the
plugin checks the hash of the bytes it received, writes them into the worker's own scratch
directory (temp file + rename), reads the file back and checks the hash again. A run then asks
for its FMU by hash (:func:`local_path`).

The same way, :class:`CodeVersion` computes the worker's code version (``cosim.cache``) once
when the worker joins, in the worker's event-loop thread: the runs compare it with the
client's (:func:`worker_code_version`) without parsing the sources again in the task's thread.
(CPython 3.11 converts syntax trees with one recursion counter per interpreter: the task's
thread parsing while another thread of the worker converts a tree too, e.g. ``dask.config``
reading a value with ``ast.literal_eval``, can make ``ast.parse`` fail with ``SystemError: AST
constructor recursion depth mismatch``. It did so here for a run on a just-restarted worker.)

This module imports ``distributed`` (a worker plugin subclasses its ``WorkerPlugin``); only
:mod:`cosim.runner` and the workers import it, inside functions.
"""

from __future__ import annotations

import hashlib
import os
import pathlib
import secrets
from typing import Any

from distributed import WorkerPlugin, get_worker

#: Sub-directory of a worker's local directory holding the FMU files.
SUBDIR = "ffb-fmu"


class FmuTransferError(RuntimeError):
    """An FMU file is not on this worker, or its bytes are not those of its hash."""


def plugin_name(sha256: str) -> str:
    """Name of the worker plugin carrying the FMU of content hash ``sha256``."""
    return f"ffb-fmu-{sha256}"


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _file_sha256(path: pathlib.Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class FmuFile(WorkerPlugin):
    """One FMU file (its bytes and SHA-256), written into each worker's scratch directory.

    Args:
        sha256: the hex SHA-256 of ``data``. data: the FMU file's bytes.

    After :meth:`setup` on a worker, :attr:`path` is the local file and the bytes are dropped.
    """

    idempotent = True  # the scheduler keeps the first registration of a name

    def __init__(self, sha256: str, data: bytes) -> None:
        if _sha256(data) != sha256:
            raise FmuTransferError(f"the FMU's bytes do not have the SHA-256 {sha256[:12]}")
        self.sha256 = sha256
        self.name = plugin_name(sha256)
        self.data = data
        self.path: str | None = None

    def setup(self, worker: Any) -> None:
        """Write the FMU into ``worker.local_directory`` and check it (hash of the bytes and of
        the written file).

        Raises:
            FmuTransferError: the bytes or the written file do not match the hash.
        """
        if _sha256(self.data) != self.sha256:
            raise FmuTransferError(f"the FMU {self.sha256[:12]} arrived damaged")
        d = pathlib.Path(worker.local_directory) / SUBDIR
        d.mkdir(parents=True, exist_ok=True)
        final = d / f"{self.sha256}.fmu"
        if not (final.is_file() and _file_sha256(final) == self.sha256):
            tmp = d / f".{self.sha256}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
            try:
                tmp.write_bytes(self.data)
                os.replace(tmp, final)
            finally:
                tmp.unlink(missing_ok=True)
            if _file_sha256(final) != self.sha256:
                raise FmuTransferError(f"{final} does not read back with its SHA-256")
        self.path = str(final)
        self.data = b""  # the file holds them now

    def teardown(self, worker: Any) -> None:
        """Remove the worker's copy."""
        if self.path is not None:
            pathlib.Path(self.path).unlink(missing_ok=True)
            self.path = None


#: Name of the :class:`CodeVersion` plugin.
CODE_PLUGIN = "ffb-code-version"


class CodeVersion(WorkerPlugin):
    """The worker's code version (:func:`cosim.cache.code_version`), computed at set-up."""

    idempotent = True
    name = CODE_PLUGIN

    def __init__(self) -> None:
        self.version: str | None = None

    def setup(self, worker: Any) -> None:
        """Compute the code version of the package this worker imports."""
        from cosim import cache

        self.version = cache.code_version()


def worker_code_version() -> str:
    """Code version of the worker running this task (from :class:`CodeVersion` when it is set
    up, else computed here)."""
    from cosim import cache

    v = getattr(get_worker().plugins.get(CODE_PLUGIN), "version", None)
    return v if isinstance(v, str) else cache.code_version()


def ship(client: Any, fmus: dict[str, str], done: set[str]) -> dict[str, str]:
    """Register the FMU files ``fmus`` (SHA-256 -> client-side path) with the scheduler, and
    :class:`CodeVersion` the first time.

    Args:
        client: a ``distributed.Client``. done: plugin hashes (and :data:`CODE_PLUGIN`) already
            registered by this client (updated).

    Returns:
        SHA-256 -> error message for each FMU that could not be shipped (its runs cannot run:
        the file changed since it was hashed, or a worker refused it); the others are on every
        worker.
    """
    errors: dict[str, str] = {}
    if CODE_PLUGIN not in done:
        client.register_plugin(CodeVersion())
        done.add(CODE_PLUGIN)
    for sha, path in fmus.items():
        if sha in done:
            continue
        try:
            data = pathlib.Path(path).read_bytes()
        except OSError as exc:
            errors[sha] = f"cannot read the FMU {path}: {exc}"
            continue
        if _sha256(data) != sha:
            errors[sha] = "the FMU changed since the batch started; run it again"
            continue
        try:
            client.register_plugin(FmuFile(sha, data))
        except Exception as exc:  # a worker's setup failed (disk full, damaged transfer)
            errors[sha] = f"the FMU {path} could not be put on the workers: {exc!r}"
            continue
        done.add(sha)
    return errors


def local_path(sha256: str) -> str:
    """The FMU of hash ``sha256`` on the worker running this task.

    Raises:
        FmuTransferError: not registered or not set up on this worker.
    """
    plugin = get_worker().plugins.get(plugin_name(sha256))
    path = getattr(plugin, "path", None)
    if path is None:
        raise FmuTransferError(f"the FMU {sha256[:12]} is not on this worker")
    return str(path)
