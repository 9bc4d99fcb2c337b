"""FMU files unpacked once per process: the model description and the extracted directory.

A batch runs hundreds of runs of the same FMU in one worker process; reading the model
description and extracting the archive cost 25-70 ms a run. :func:`acquire` does both once per
FMU *content* (its SHA-256, :func:`cosim.fmu_plant.fmu_sha256`: a rebuilt FMU is a new entry)
and hands every instance the same directory; the instances only load the binary from it.

What is shared is immutable: :class:`Unpacked` holds the directory's path and the facts the
plant needs from the model description (names, value references, units), as tuples. The
directory is removed when the process exits (or by :func:`clear`); its name carries the pid
(``cosim_fmu_P<pid>-*`` in the temporary directory), so the first extraction of a process also
removes the directories of processes that are gone (killed before their exit hooks ran). An
FMU that cannot be read or extracted is never cached, and its files are removed at once;
:func:`discard` drops an entry whose binary does not load.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import pathlib
import shutil
import tempfile
import threading
from dataclasses import dataclass

from cosim.processes import process_alive
from cosim.result import ENVIRONMENT_ERRORS

#: Prefix of the extraction directories (``<prefix><pid>-<random>``) in the temporary
#: directory (the capital P: no name ``tempfile`` makes for another prefix starts so).
PREFIX = "cosim_fmu_P"


class UnpackError(RuntimeError):
    """The FMU's model description cannot be read (``read``) or the archive cannot be
    extracted (``load``); ``stage`` says which."""

    def __init__(self, stage: str, message: str) -> None:
        super().__init__(message)
        self.stage = stage


@dataclass(frozen=True)
class Variable:
    """One model variable: name, value reference, unit ("" when none)."""

    name: str
    value_reference: int
    unit: str


@dataclass(frozen=True)
class Unpacked:
    """One FMU as the plant instantiates it.

    Attributes:
        sha256: content hash of the FMU file. directory: the extracted archive.
        guid, generated: GUID and generation date of the model description.
        model_identifier: the co-simulation model identifier, None without that interface.
        variables: every model variable, in the order of the model description.
    """

    sha256: str
    directory: str
    guid: str
    generated: str | None
    model_identifier: str | None
    variables: tuple[Variable, ...]


_lock = threading.Lock()
_cache: dict[str, Unpacked] = {}
_swept: list[bool] = []


def acquire(path: str | os.PathLike[str], sha256: str) -> Unpacked:
    """The unpacked FMU of content ``sha256`` at ``path`` (read and extracted on first use).

    Raises:
        UnpackError: the model description cannot be read, or the archive not extracted
            (fmpy refuses members with absolute or parent paths); nothing is left on disk.
        The environment's errors (``cosim.result.ENVIRONMENT_ERRORS``) propagate.
    """
    with _lock:
        got = _cache.get(sha256)
        if got is not None and os.path.isdir(got.directory):
            return got
        if not _swept:
            _sweep_dead()
            _swept.append(True)
        got = _unpack(str(path), sha256)
        if not _cache:
            atexit.register(clear)
        _cache[sha256] = got
        return got


def discard(sha256: str) -> None:
    """Forget the FMU ``sha256`` and remove its directory (its binary did not load)."""
    with _lock:
        got = _cache.pop(sha256, None)
    if got is not None:
        shutil.rmtree(got.directory, ignore_errors=True)


def clear() -> None:
    """Remove every directory of this process (run at exit)."""
    with _lock:
        dirs = [u.directory for u in _cache.values()]
        _cache.clear()
    for d in dirs:
        shutil.rmtree(d, ignore_errors=True)


def _unpack(path: str, sha256: str) -> Unpacked:
    from fmpy import extract, read_model_description

    try:
        md = read_model_description(path)
    except ENVIRONMENT_ERRORS:
        raise
    except Exception as exc:  # fmpy raises plain exceptions for bad archives
        raise UnpackError("read", f"cannot read {path}: {exc}") from exc
    variables = tuple(Variable(v.name, int(v.valueReference), v.unit or "")
                      for v in md.modelVariables)
    cs = md.coSimulation
    d = tempfile.mkdtemp(prefix=f"{PREFIX}{os.getpid()}-")
    try:
        extract(path, d)
    except BaseException as exc:
        shutil.rmtree(d, ignore_errors=True)
        if isinstance(exc, ENVIRONMENT_ERRORS) or not isinstance(exc, Exception):
            raise
        raise UnpackError("load", f"cannot load {path}: {exc}") from exc
    return Unpacked(sha256, d, md.guid, md.generationDateAndTime,
                    cs.modelIdentifier if cs is not None else None, variables)


def _sweep_dead() -> None:
    """Remove the extraction directories of processes that no longer run."""
    root = pathlib.Path(tempfile.gettempdir())
    with contextlib.suppress(OSError):
        for p in root.glob(f"{PREFIX}*-*"):
            pid = p.name[len(PREFIX):].split("-", 1)[0]
            if pid.isdigit() and int(pid) != os.getpid() and not process_alive(int(pid)):
                shutil.rmtree(p, ignore_errors=True)

