"""The run cache: one store of finished runs for single runs, batches and studies.

**Key** of a run (:func:`run_key`): SHA-256 (24 hex) of

- ``settings_hash(s)``: every setting that changes the numbers (``cosim.settings``);
- ``fmu_sha256(s.fmu)``: the content of the plant's FMU (``cosim.plant_fmu.resolve``: the file
  of the run's plant mesh, one of several FMUs; a byte-identical rebuild keeps the key);
- :func:`code_version`: the code that can change a result;
- :data:`SCHEMA`: the layout of an entry.

**Code version rule.** The SHA-256 of, in path order,

- every Python module of the packages ``cosim``, ``fmu_build`` and ``pycontroller`` that a run
  can import: the closure of the import statements (at module level and inside functions,
  parent packages included) reachable from the run's entry point :data:`RUN_ENTRY`, read from
  the source files themselves (:func:`run_modules`). A module outside that closure (plots,
  command line, the studies' tables and figures, the FMU packaging, the benches, the Modelica
  generator) is never executed by a run, so it cannot change a result;
- every C source and header (``.c``, ``.h``) under the three packages: the FMU's runtime and
  the model library are compiled from them;
- the versions of Python and of the numerical packages a run calls (:data:`NUMERIC_PACKAGES`).

No file list is kept by hand: a new module a run imports is hashed as soon as it is imported.

**Entries** (:class:`Entry`): one ``<key>.npz`` per run in the cache directory, written
atomically (temp file + ``os.replace``; :func:`remove_temporaries` deletes what an interrupted
writer left), holding ``doc`` (JSON: status, failure, message, figures of merit, meta, runner
info), ``columns`` and ``data`` (rows, columns). Only outcomes of the simulation are stored
(status ``ok`` or ``failed`` with a ``cosim.result.FAILURES`` kind); every entry is validated
field by field when it is read (:func:`read_entry`), and one that does not pass is a miss
(recomputed and overwritten).
"""

from __future__ import annotations

import ast
import functools
import hashlib
import json
import math
import os
import pathlib
import platform
import secrets
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any

import numpy as np

from cosim.fmu_plant import fmu_sha256
from cosim.processes import process_alive
from cosim.result import FAILURES, STATUSES, RunResult
from cosim.settings import ROOT, Settings, settings_hash
from cosim.trajectories import Array
from fmu_build.model.layout import layout_for

#: Default cache directory.
CACHE_DIR = ROOT / "build" / "run-cache"

#: Version of an entry's layout (bump when an entry stores something new).
SCHEMA = 3

#: Packages whose files make up the code of a run.
PACKAGES: tuple[str, ...] = ("cosim", "fmu_build", "pycontroller")

#: The module a run executes from (the runner's worker): the root of :func:`run_modules`.
RUN_ENTRY = "cosim.runner"

#: Third-party packages whose version is part of the code version (they compute the result).
NUMERIC_PACKAGES: tuple[str, ...] = ("numpy", "scipy", "casadi", "osqp", "filterpy", "fmpy")

#: Suffixes of the compiled sources hashed whatever imports them.
C_SUFFIXES: tuple[str, ...] = (".c", ".h")

#: Temporary files older than this [s] are removed whatever their writer's state.
STALE_TEMPORARY_SECONDS = 24 * 3600.0

_DOC_KEYS = {"schema", "key", "status", "failure", "message", "merit", "meta", "info",
             "complete"}


class CacheEntryError(ValueError):
    """A cache file that is not a valid entry (the reason is the message)."""


# --------------------------------------------------------------------------- code version --
def _modules(root: pathlib.Path) -> dict[str, pathlib.Path]:
    """Module name -> source file of every Python module of :data:`PACKAGES` under ``root``."""
    out: dict[str, pathlib.Path] = {}
    for pkg in PACKAGES:
        base = root / pkg
        for p in sorted(base.rglob("*.py")):
            rel = p.relative_to(root)
            if "__pycache__" in rel.parts:
                continue
            parts = list(rel.with_suffix("").parts)
            # a module is importable only if every directory above it is a package
            if any(not (root.joinpath(*parts[:i]) / "__init__.py").is_file()
                   for i in range(1, len(parts))):
                continue
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = p
    return out


def _imports(path: pathlib.Path, module: str, is_package: bool) -> set[str]:
    """Absolute names of every module an import statement of ``path`` names (all scopes)."""
    tree = ast.parse(path.read_bytes(), filename=str(path))
    here = module if is_package else module.rpartition(".")[0]
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = here.split(".")
                base_parts = base_parts[:len(base_parts) - (node.level - 1)]
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            names.add(base)
            names.update(f"{base}.{a.name}" for a in node.names)  # submodules, if any
        elif isinstance(node, ast.Call) and _is_import_module(node.func):
            names.add(f"{here}.*")  # loads modules by name: any module of its package
    return names


def _is_import_module(f: ast.expr) -> bool:
    return ((isinstance(f, ast.Attribute) and f.attr == "import_module")
            or (isinstance(f, ast.Name) and f.id == "import_module"))


def run_modules(root: pathlib.Path = ROOT, entry: str = RUN_ENTRY) -> dict[str, pathlib.Path]:
    """Every module of :data:`PACKAGES` a run can execute: the import closure of ``entry``.

    Static: the import statements of each reachable source file, in every scope, and the
    parent packages of each module (``import a.b.c`` runs ``a`` and ``a.b`` first). A module
    that loads modules by name (``importlib.import_module``, e.g. the formulation registry)
    brings in every module of its package.

    Returns:
        module name -> source file, sorted by name.
    """
    known = _modules(root)
    todo, seen = [entry], set()
    while todo:
        name = todo.pop()
        if name in seen or name not in known:
            continue
        seen.add(name)
        parts = name.split(".")
        todo += [".".join(parts[:i]) for i in range(1, len(parts))]
        path = known[name]
        for imp in _imports(path, name, path.name == "__init__.py"):
            if imp.split(".")[0] not in PACKAGES:
                continue
            if imp.endswith(".*"):  # a registry: every module of that package may run
                todo += [m for m in known if m.startswith(imp[:-1])]
            else:
                todo.append(imp)
    return {n: known[n] for n in sorted(seen)}


def code_files(root: pathlib.Path = ROOT) -> list[pathlib.Path]:
    """The files of the code version: :func:`run_modules` and every C source/header."""
    files = set(run_modules(root).values())
    for pkg in PACKAGES:
        files.update(p for p in (root / pkg).rglob("*") if p.suffix in C_SUFFIXES
                     and p.is_file() and "__pycache__" not in p.parts)
    return sorted(files, key=lambda p: p.relative_to(root).as_posix())


def compute_code_version(root: pathlib.Path = ROOT) -> str:
    """Code version (16 hex) of the tree at ``root``; see the module docstring for the rule."""
    h = hashlib.sha256()
    for p in code_files(root):
        rel = p.relative_to(root).as_posix().encode()
        data = p.read_bytes()
        h.update(b"%d:%s%d:" % (len(rel), rel, len(data)))
        h.update(data)
    h.update(f"python {platform.python_version()}".encode())
    for name in NUMERIC_PACKAGES:
        try:
            v = metadata.version(name)
        except metadata.PackageNotFoundError:
            v = "absent"
        h.update(f"|{name} {v}".encode())
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """Code version of this checkout (computed once per process: the code a process runs is
    the code it imported)."""
    return compute_code_version(ROOT)


def run_key(s: Settings, code: str | None = None) -> str:
    """Cache key (24 hex) of a run: settings hash + FMU content + code version + schema.

    Args:
        s: the run's settings. code: code version (default: :func:`code_version`).
    """
    from cosim.plant_fmu import resolve

    s = resolve(s)  # the plant's FMU file (found or built), whose content is in the key
    blob = (f"{settings_hash(s)}|{fmu_sha256(s.fmu)}|{code or code_version()}|{SCHEMA}"
            .encode())
    return hashlib.sha256(blob).hexdigest()[:24]


# --------------------------------------------------------------------------------- entries --
@dataclass(frozen=True)
class Entry:
    """One cached run.

    Attributes:
        key: cache key. status: ``"ok"`` or ``"failed"``. failure: failure kind or None.
        message: the run's message. merit: figures of merit. meta: the run's ``meta``
            (JSON values). info: what the runner adds (loop diagnostics, wall time [s]).
        columns: stored signal names (``t`` first). data: (rows, columns) float64.
        complete: True if every recorded column is stored (enough to rebuild a RunResult).
    """

    key: str
    status: str
    failure: str | None
    message: str
    merit: dict[str, float]
    meta: dict[str, Any]
    info: dict[str, Any]
    columns: tuple[str, ...]
    data: Array
    complete: bool = field(default=False)

    @property
    def t_end(self) -> float:
        """Last recorded time [s] (NaN if nothing was recorded)."""
        return float(self.data[-1, 0]) if self.data.shape[0] else math.nan

    def signals(self) -> dict[str, Array]:
        """Column name -> (rows,) array."""
        return {c: self.data[:, i] for i, c in enumerate(self.columns)}

    def result(self, s: Settings) -> RunResult:
        """The :class:`RunResult` of a complete entry (``s``: the settings it was keyed by)."""
        if not self.complete:
            raise ValueError(f"entry {self.key} holds only some columns")
        return RunResult(s, self.status, self.failure, self.message, list(self.columns),
                         self.data, dict(self.merit), dict(self.meta),
                         layout_for(tuple(self.meta["mesh"])))

    @classmethod
    def of(cls, key: str, res: RunResult, info: dict[str, Any],
           columns: Sequence[str] | None = None,
           sources: Sequence[str] | None = None) -> Entry:
        """Entry of a finished run; ``columns`` (default: all) selects the stored signals,
        each stored under its name and taken from the recorded column of the same position in
        ``sources`` (default: the same names)."""
        if res.status not in STATUSES:
            raise ValueError(f"status {res.status!r} is not an outcome of the simulation")
        cols = list(res.columns) if columns is None else list(columns)
        src = cols if sources is None else list(sources)
        if len(src) != len(cols):
            raise ValueError("one source column per stored column")
        missing = [c for c in src if c not in res.columns]
        if missing:
            raise ValueError(f"the run recorded no column {missing[0]!r}")
        idx = [res.columns.index(c) for c in src]
        doc = json.loads(json.dumps({"merit": res.merit, "meta": res.meta, "info": info},
                                    default=_json_default))
        return cls(key, res.status, res.failure, res.message, doc["merit"], doc["meta"],
                   doc["info"], tuple(cols), np.array(res.data[:, idx], dtype=np.float64),
                   cols == list(res.columns) and src == cols)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f"{type(o).__name__} is not a JSON value")


def entry_path(cache_dir: pathlib.Path, key: str) -> pathlib.Path:
    """File of the entry ``key``."""
    return pathlib.Path(cache_dir) / f"{key}.npz"


def _require(cond: bool, why: str) -> None:
    if not cond:
        raise CacheEntryError(why)


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def read_entry(path: pathlib.Path, key: str, columns: Iterable[str] | None = ()) -> Entry:
    """Read and validate the entry file ``path`` of ``key``.

    Args:
        columns: signals the caller needs (None: every recorded column, i.e. a complete
            entry).

    Raises:
        CacheEntryError: unreadable file, or any field missing, of the wrong type or shape, or
            inconsistent with another (the message says which).
    """
    try:
        with np.load(path, allow_pickle=False) as z:
            names = set(z.files)
            _require(names == {"doc", "columns", "data"}, f"arrays {sorted(names)}")
            doc_arr, cols_arr, data = z["doc"], z["columns"], z["data"]
    except CacheEntryError:
        raise
    except Exception as exc:  # not a readable npz (truncated, not a zip, pickled objects)
        raise CacheEntryError(f"unreadable: {exc!r}") from exc
    _require(doc_arr.shape == () and doc_arr.dtype.kind == "U", "doc is not one string")
    try:
        doc = json.loads(str(doc_arr))
    except json.JSONDecodeError as exc:
        raise CacheEntryError(f"doc is not JSON: {exc}") from exc
    _require(isinstance(doc, dict) and set(doc) == _DOC_KEYS,
             f"doc keys {sorted(doc) if isinstance(doc, dict) else type(doc).__name__}")
    _require(doc["schema"] == SCHEMA, f"schema {doc['schema']!r}, expected {SCHEMA}")
    _require(doc["key"] == key, f"stored under key {doc['key']!r}")
    _require(doc["status"] in STATUSES, f"status {doc['status']!r}")
    if doc["status"] == "ok":
        _require(doc["failure"] is None, "a completed run with a failure kind")
    else:
        _require(doc["failure"] in FAILURES, f"failure {doc['failure']!r}")
    _require(isinstance(doc["message"], str), "message is not a string")
    _require(isinstance(doc["complete"], bool), "complete is not a boolean")
    merit, meta, info = doc["merit"], doc["meta"], doc["info"]
    _require(isinstance(merit, dict) and all(isinstance(k, str) and _number(v)
                                             for k, v in merit.items()),
             "figures of merit are not numbers")
    _require(isinstance(info, dict), "info is not an object")
    _require(isinstance(meta, dict), "meta is not an object")
    n_steps = meta.get("n_steps")
    _require(isinstance(n_steps, int) and not isinstance(n_steps, bool) and n_steps >= 0,
             f"meta.n_steps {n_steps!r}")
    mesh = meta.get("mesh")
    _require(isinstance(mesh, list) and len(mesh) == 4
             and all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in mesh),
             f"meta.mesh {mesh!r}")
    _require(cols_arr.ndim == 1 and cols_arr.dtype.kind == "U" and cols_arr.size >= 1,
             "columns is not a list of names")
    cols = tuple(str(c) for c in cols_arr)
    _require(cols[0] == "t" and len(set(cols)) == len(cols), "columns: t first, unique")
    _require(data.ndim == 2 and data.dtype == np.float64 and data.shape[1] == len(cols),
             f"data of shape {data.shape} and type {data.dtype} for {len(cols)} columns")
    rows = data.shape[0]
    if doc["status"] == "ok":
        _require(rows == n_steps + 1, f"{rows} rows for a completed run of {n_steps} steps")
    else:
        _require(rows <= n_steps + 1, f"{rows} rows for a run of {n_steps} steps")
    t = data[:, 0]
    _require(bool(np.all(np.isfinite(t))) and bool(np.all(np.diff(t) > 0)),
             "time column not finite and increasing")
    if columns is None:
        _require(doc["complete"], "only some columns stored")
    else:
        missing = [c for c in columns if c not in cols]
        _require(not missing, f"no column {missing[0]!r}" if missing else "")
    return Entry(key, doc["status"], doc["failure"], doc["message"], merit, meta, info, cols,
                 data, doc["complete"])


def load(cache_dir: pathlib.Path, key: str, columns: Iterable[str] | None = ()) -> Entry | None:
    """The valid entry ``key`` with ``columns`` (see :func:`read_entry`), or None (absent or
    invalid: the caller recomputes it and :func:`store` replaces the file)."""
    p = entry_path(cache_dir, key)
    if not p.is_file():
        return None
    try:
        return read_entry(p, key, columns)
    except CacheEntryError:
        return None


def store(cache_dir: pathlib.Path, entry: Entry) -> pathlib.Path:
    """Write ``entry`` atomically (temp file in the same directory + ``os.replace``); the temp
    file is removed if the write fails. Returns the entry's path."""
    cache_dir = pathlib.Path(cache_dir)
    cache_dir.mkdir(parents=True, exist_ok=True)
    doc = {"schema": SCHEMA, "key": entry.key, "status": entry.status,
           "failure": entry.failure, "message": entry.message, "merit": entry.merit,
           "meta": entry.meta, "info": entry.info, "complete": entry.complete}
    final = entry_path(cache_dir, entry.key)
    tmp = cache_dir / f".{entry.key}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    try:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, doc=np.array(json.dumps(doc, default=_json_default)),
                                columns=np.array(entry.columns, dtype=str),
                                data=np.asarray(entry.data, dtype=np.float64))
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, final)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return final


def remove_temporaries(cache_dir: pathlib.Path) -> list[pathlib.Path]:
    """Delete the temp files of writers that are gone (or older than
    :data:`STALE_TEMPORARY_SECONDS`); a live writer's file is left alone. Returns the removed."""
    removed = []
    d = pathlib.Path(cache_dir)
    if not d.is_dir():
        return removed
    now = time.time()
    for p in d.glob(".*.tmp"):
        parts = p.name.split(".")  # "", key, pid, token, "tmp"
        try:
            pid = int(parts[2])
            age = now - p.stat().st_mtime
        except (IndexError, ValueError, FileNotFoundError):
            pid, age = -1, math.inf
        if pid <= 0 or not process_alive(pid) or age > STALE_TEMPORARY_SECONDS:
            p.unlink(missing_ok=True)
            removed.append(p)
    return removed
