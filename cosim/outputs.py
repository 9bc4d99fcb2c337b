"""Files of a run: CSV of every signal (time first), JSON (settings, versions, figures of merit,
status), PNG plots, and the one-screen text summary.

What a run records is protected:

- :class:`Reservation` checks ``--out`` and the name before a run starts and holds an exclusive
  lock on ``<out>/.<name>.lock`` (``flock``) until the files are written: a second run into
  the same record is refused instead of mixing its rows with the first one's.
- :func:`write_run` writes every file into a hidden staging directory inside ``<out>`` and
  renames each into place (an atomic step on one file system), the JSON last. A run killed
  while writing leaves the previous complete files, or a new CSV that its old JSON does not
  describe; it never leaves a half-written file under a record's name.
- The JSON holds the CSV's row count and SHA-256; :func:`read_csv` refuses a CSV that does not
  match them (truncated, replaced, or without its JSON).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import math
import os
import pathlib
import re
import shutil
import tempfile
import textwrap
import warnings
from collections.abc import Iterable
from typing import Any

import numpy as np

from cosim.provenance import provenance
from cosim.recorder import column_groups
from cosim.result import RunResult
from cosim.settings import to_dict

#: A record's name: a plain file-name stem (letters, digits, ``_ - .``, not starting with
#: ``.``), so ``<out>/<name>.csv`` stays inside ``<out>``.
NAME_PATTERN = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]{0,99}")


class OutputError(RuntimeError):
    """The output directory or the record's name cannot take a run's files; or a record on
    disk is incomplete or inconsistent."""


def check_name(name: str) -> str:
    """``name`` if it is a plain file-name stem (see :data:`NAME_PATTERN`), else
    :class:`OutputError`."""
    if not NAME_PATTERN.fullmatch(name) or ".." in name:
        raise OutputError(f"--name {name!r} is not a plain file name (letters, digits, '_', "
                          "'-', '.'; no '/', no '..', not starting with '.'); the record's "
                          "files must stay inside --out")
    return name


def check_dir(path: str | pathlib.Path, option: str) -> pathlib.Path:
    """``path`` as a path if it is, or can be created as, a writable directory; else
    :class:`OutputError` naming the command-line ``option`` (e.g. ``--cache``). Nothing is
    created."""
    if not str(path).strip():
        raise OutputError(f"{option} is empty: give a directory (e.g. {option} .)")
    p = pathlib.Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(f"{option} {p} exists and is not a directory")
    existing = p
    while not existing.exists():
        if existing.parent == existing:
            break
        existing = existing.parent
    if not existing.is_dir():
        raise OutputError(f"{option} {p}: {existing} is not a directory")
    if not os.access(existing, os.W_OK | os.X_OK):
        what = "is not writable" if existing == p else f"cannot be created ({existing} is not " \
                                                      "writable)"
        raise OutputError(f"{option} {p} {what}")
    return p


def check_out_dir(out: str | pathlib.Path) -> pathlib.Path:
    """``out`` as a path if it is, or can be created as, a writable directory; else
    :class:`OutputError`. Nothing is created."""
    return check_dir(out, "--out")


def check_out_file(path: str | pathlib.Path, option: str) -> pathlib.Path:
    """``path`` as a path if a file can be written there (not a directory; its directory
    exists or can be created, writable); else :class:`OutputError`. Nothing is created."""
    if not str(path).strip():
        raise OutputError(f"{option} is empty: give a file name")
    p = pathlib.Path(path)
    if p.is_dir():
        raise OutputError(f"{option} {p} is a directory, not a file")
    if p.exists() and not os.access(p, os.W_OK):
        raise OutputError(f"{option} {p} is not writable")
    check_dir(p.parent, f"{option} {p}: directory")
    return p


class Reservation:
    """The exclusive right to write the records ``names`` into ``out``, from before the run
    until the files are written; use as a context manager.

    Checks ``out`` and the names (:func:`check_out_dir`, :func:`check_name`), creates ``out``,
    takes an ``flock`` on ``<out>/.<name>.lock`` for each name (released by the kernel if the
    process dies) and removes staging directories that killed writers of these names left.

    Raises:
        OutputError: a bad directory or name, or another process holds one of the locks.
    """

    def __init__(self, out: str | pathlib.Path, names: Iterable[str]) -> None:
        self.out = check_out_dir(out)
        self.names = [check_name(n) for n in names]
        self._locks: list[tuple[pathlib.Path, int]] = []
        # the directories this reservation creates, deepest first: removed on release if
        # nothing was written into them (a refused or interrupted run leaves no empty --out)
        self._created = [d for d in (self.out, *self.out.parents) if not d.exists()]
        try:
            self.out.mkdir(parents=True, exist_ok=True)
            for n in self.names:
                self._locks.append(self._lock(self.out / f".{n}.lock", n))
                for stale in self.out.glob(f".{n}.partial-*"):
                    shutil.rmtree(stale, ignore_errors=True)
        except OSError as exc:
            self.release()
            raise OutputError(f"--out {self.out}: {exc.strerror or exc}") from None
        except OutputError:
            self.release()
            raise

    def _lock(self, path: pathlib.Path, name: str) -> tuple[pathlib.Path, int]:
        for _ in range(5):  # the holder may unlink the file between our open and flock
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.read(fd, 32).decode("ascii", "replace").strip() or "?"
                os.close(fd)
                raise OutputError(f"another run (pid {holder}) is writing {name!r} into "
                                  f"{self.out}; wait for it, or choose another --name or "
                                  "--out") from None
            try:
                same = os.fstat(fd).st_ino == os.stat(path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode())
                return path, fd
            os.close(fd)
        raise OutputError(f"cannot lock {path}: it keeps being replaced")

    def release(self) -> None:
        """Remove the lock files and drop the locks (idempotent)."""
        while self._locks:
            path, fd = self._locks.pop()
            with contextlib.suppress(OSError):
                path.unlink()  # while still holding the lock: nobody else owns this file
            os.close(fd)
        while self._created:
            with contextlib.suppress(OSError):  # (not empty: something was written)
                self._created[0].rmdir()
            self._created.pop(0)

    def __enter__(self) -> Reservation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, float | np.floating):
        f = float(v)
        return f if math.isfinite(f) else str(f)
    return v


def _sha256(path: pathlib.Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _fsync(path: pathlib.Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_csv(res: RunResult, path: pathlib.Path) -> dict[str, Any]:
    """Every recorded signal, one row per sample, ``t`` first; NaN where not defined.

    Writes ``path`` in place (:func:`write_run` gives it a staging path). Returns what the
    JSON keeps to check the file: ``{"file", "rows", "columns", "sha256"}``.
    """
    np.savetxt(path, res.data, delimiter=",", header=",".join(res.columns), comments="",
               fmt="%.10g")
    return {"file": path.name, "rows": int(res.data.shape[0]), "columns": len(res.columns),
            "sha256": _sha256(path)}


def write_json(res: RunResult, path: pathlib.Path, files: list[str],
               csv: dict[str, Any] | None = None) -> None:
    """Settings, what shaped the run (``shaped_by``: :func:`cosim.provenance.provenance`),
    versions, figures of merit, status, the column groups and (``csv``) the CSV's row count
    and checksum. Writes ``path`` in place."""
    doc = {
        "scenario": res.settings.scenario,
        "status": res.status,
        "failure": res.failure,
        "message": res.message,
        "settings": to_dict(res.settings),
        "shaped_by": provenance(res.settings).to_json(),
        "settings_hash": res.meta.get("settings_hash"),
        "figures_of_merit": res.merit,
        "meta": {k: v for k, v in res.meta.items() if k not in ("settings",)},
        "columns": res.columns,
        "column_groups": column_groups(res.layout),
        "units": {"angles": "rad", "rates": "rad/s", "lengths": "m", "torques": "N m",
                  "times": "s"},
        "files": files,
        "csv": csv,
    }
    path.write_text(json.dumps(_jsonable(doc), indent=1))


def _previous_files(json_path: pathlib.Path) -> list[str]:
    """File names the record at ``json_path`` lists (plain names only; [] if unreadable)."""
    try:
        doc = json.loads(json_path.read_text())
        names = doc.get("files", []) if isinstance(doc, dict) else []
    except (OSError, ValueError):
        return []
    stem = json_path.stem
    return [n for n in names if isinstance(n, str) and NAME_PATTERN.fullmatch(n)
            and ".." not in n and (n.startswith(f"{stem}_") or n.startswith(f"{stem}."))]


def write_run(res: RunResult, out_dir: str | pathlib.Path, name: str | None = None,
              plots: bool = True, reservation: Reservation | None = None
              ) -> dict[str, pathlib.Path]:
    """Write ``<name>.csv``, the PNG plots and ``<name>.json`` into ``out_dir``, atomically.

    Every file is written into a staging directory inside ``out_dir`` and renamed into place,
    the JSON last; files of an earlier record of the same name that this one does not have
    (plots) are removed. Without ``reservation`` (a :class:`Reservation` for ``name`` held by
    the caller) the record is reserved for the time of writing.

    Returns:
        kind -> path of every file written.

    Raises:
        OutputError: bad ``out_dir`` or ``name``, or another process writes the same record.
    """
    name = name or res.settings.scenario
    if reservation is None:
        with Reservation(out_dir, [name]) as r:
            return write_run(res, out_dir, name, plots, r)
    if name not in reservation.names:
        raise OutputError(f"record {name!r} is not reserved in {reservation.out}")
    out = reservation.out
    try:
        return _write_staged(res, out, name, plots)
    except OSError as exc:  # disk full, permissions changed during the run, ...
        raise OutputError(f"cannot write the record {name!r} into {out}: "
                          f"{exc.strerror or exc}; the files under that name are each whole "
                          "(read_csv checks that they match)") from None


def _write_staged(res: RunResult, out: pathlib.Path, name: str, plots: bool
                  ) -> dict[str, pathlib.Path]:
    staging = pathlib.Path(tempfile.mkdtemp(prefix=f".{name}.partial-", dir=out))
    try:
        staged: dict[str, pathlib.Path] = {"csv": staging / f"{name}.csv"}
        csv = write_csv(res, staged["csv"])
        if plots and res.data.shape[0] > 1:
            from cosim.plots import plot_run

            staged.update(plot_run(res, staging, name))
        staged["json"] = staging / f"{name}.json"
        write_json(res, staged["json"], [p.name for p in staged.values()], csv)
        for p in staged.values():
            _fsync(p)
        stale = set(_previous_files(out / f"{name}.json")) - {p.name for p in staged.values()}
        files = {kind: out / p.name for kind, p in staged.items()}
        for kind, p in staged.items():
            if kind != "json":
                os.replace(p, files[kind])
        os.replace(staged["json"], files["json"])  # last: the record is complete
        for n in stale:
            with contextlib.suppress(OSError):
                (out / n).unlink()
        with contextlib.suppress(OSError):
            _fsync(out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return files


def read_csv(path: str | pathlib.Path, verify: bool = True) -> dict[str, np.ndarray]:
    """Read a run's CSV back: column name -> (rows,) array.

    With ``verify`` (default) the JSON next to it (same stem) must describe this very file: its
    SHA-256, row count and columns; so a truncated or replaced CSV, or one whose JSON is
    missing (a record still being written), is refused.

    Raises:
        OutputError: the CSV is incomplete, inconsistent with its JSON, or malformed.
    """
    p = pathlib.Path(path)
    columns: list[str] | None = None
    rows: int | None = None
    if verify:
        jp = p.with_suffix(".json")
        try:
            doc = json.loads(jp.read_text())
        except FileNotFoundError:
            raise OutputError(f"{p}: no {jp.name} next to it; the record is incomplete "
                              "(read_csv(..., verify=False) reads it anyway)") from None
        except (OSError, ValueError) as exc:
            raise OutputError(f"{p}: its record {jp.name} is unreadable: {exc}") from None
        csv = doc.get("csv") if isinstance(doc, dict) else None
        if not isinstance(csv, dict) or not isinstance(csv.get("sha256"), str):
            raise OutputError(f"{p}: {jp.name} holds no checksum of the CSV")
        if csv.get("file") != p.name:
            raise OutputError(f"{p}: {jp.name} describes {csv.get('file')!r}, not {p.name}")
        digest = _sha256(p)
        if digest != csv["sha256"]:
            raise OutputError(f"{p} does not match its record {jp.name} (SHA-256 {digest[:12]} "
                              f"!= {csv['sha256'][:12]}): truncated, or written by another "
                              "run")
        columns = doc.get("columns")
        rows = csv.get("rows")
    try:
        with p.open() as fh:
            header = fh.readline().strip().split(",")
        with warnings.catch_warnings():  # a header-only file (no row recorded) is valid
            warnings.simplefilter("ignore", UserWarning)
            data = np.loadtxt(p, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as exc:
        raise OutputError(f"{p} is not a run's CSV: {exc}") from None
    if data.size == 0:
        data = np.zeros((0, len(header)))
    if data.shape[1] != len(header) or (columns is not None and header != columns):
        raise OutputError(f"{p}: header of {len(header)} columns does not match the data "
                          "or the record's column list")
    if rows is not None and data.shape[0] != rows:
        raise OutputError(f"{p}: {data.shape[0]} rows, its record says {rows}")
    return {c: data[:, i] for i, c in enumerate(header)}


def _fmt(v: Any, scale: float = 1.0, unit: str = "", prec: int = 3) -> str:
    if isinstance(v, int | float) and math.isfinite(v):
        return f"{v * scale:.{prec}f} {unit}".rstrip()
    return "-"


def _rho_verdict(rho: float, Ts: float) -> str:
    """What a frozen-loop spectral radius means, for the summary line."""
    if not math.isfinite(rho):
        return "(not computed)"
    if rho <= 1.0:
        return "<= 1 (stable as a linear loop)"
    e_fold = Ts / math.log(rho)  # rho^(t/Ts) = e at t = Ts / ln(rho)
    return (f"> 1 (UNSTABLE as a linear loop: an error mode grows x e every {e_fold:.3g} s; "
            "the nonlinear run can still settle within a short test)")


#: Width of the summary's wrapped lines [characters].
SUMMARY_WIDTH = 100


def summary_text(res: RunResult) -> str:
    """One-screen summary: outcome, what shaped the run (:func:`cosim.provenance.provenance`),
    tracking, end effector, vibration, latency, speed."""
    m, s, meta = res.merit, res.settings, res.meta
    lines = [f"== {s.scenario}  [{res.status}]  {res.message}"]
    lines += textwrap.wrap(provenance(s).text(), SUMMARY_WIDTH, initial_indent="   ",
                           subsequent_indent="     ", break_on_hyphens=False,
                           break_long_words=False)
    if meta.get("plant_mesh", meta.get("model_mesh")) != meta.get("model_mesh") or \
            meta.get("plant_formulation", "erls") != "erls":
        lines.append(f"   plant mesh {s.plant_elements} ({s.plant_formulation}, gauges "
                     f"{', '.join(meta.get('measured_variables', [])[:2])}), controller's "
                     f"model mesh {s.model_elements}")
    if s.scenario != "observer":
        lines.append(f"   k1 = {_fmt(m.get('k1'), 1e3, 'mrad')}   k2 = "
                     f"{_fmt(m.get('k2'), 1e3, 'mrad')}  (window {s.k2_start:g}-{s.k2_end:g} s)"
                     f"   max|e_q1| {_fmt(m.get('q1_error_max'), 1e3, 'mrad')}  max|e_q2| "
                     f"{_fmt(m.get('q2_error_max'), 1e3, 'mrad')}")
        lines.append(f"   end effector: max ||C - C_D|| = {_fmt(m.get('ee_error_max'), 1e3, 'mm')}"
                     f" (at {_fmt(m.get('ee_error_t_max'), 1, 's')})  rms "
                     f"{_fmt(m.get('ee_error_rms'), 1e3, 'mm')}  path error max "
                     f"{_fmt(m.get('path_error_max'), 1e3, 'mm')}")
        lines.append(f"   torque peaks: {_fmt(m.get('peak_tau1'), 1, 'N m')}, "
                     f"{_fmt(m.get('peak_tau2'), 1, 'N m')}")
    lines.append(f"   vibration: peak |u1| {_fmt(m.get('peak_u1'), 1e3, 'mrad')}  peak |u18| "
                 f"{_fmt(m.get('peak_u18'), 1e3, 'mrad')}  residual rms after "
                 f"{meta.get('motion_end', 0):g} s: u1 "
                 f"{_fmt(m.get('residual_rms_u1'), 1e3, 'mrad', 4)}"
                 f"  u18 {_fmt(m.get('residual_rms_u18'), 1e3, 'mrad', 4)}")
    lines.append(f"   observer: max|q1-q1^| {_fmt(m.get('est_q1_error_max'), 1e6, 'urad', 2)}"
                 f"  max|q2-q2^| {_fmt(m.get('est_q2_error_max'), 1e6, 'urad', 2)}; max error of "
                 f"u_i^ in % of max|u_i|: u8 {_fmt(m.get('est_u8_error_rel'), 100, '%', 2)}, "
                 f"worst u_i {_fmt(m.get('est_u_error_rel_worst'), 100, '%', 2)}; first 0.1 s: u8 "
                 f"{_fmt(m.get('est_u8_error_rel_early'), 100, '%', 2)}, max|q-q^| "
                 f"{_fmt(m.get('est_q_error_max_early'), 1e6, 'urad', 2)}")
    lines.append(f"   controller latency: median {_fmt(m.get('latency_median'), 1e6, 'us', 1)}"
                 f"  p99.9 {_fmt(m.get('latency_p999'), 1e6, 'us', 1)}  max "
                 f"{_fmt(m.get('latency_max'), 1e6, 'us', 1)}  steps over Ts: "
                 f"{m.get('latency_over_Ts', '-')}; CPU time median "
                 f"{_fmt(m.get('latency_cpu_median'), 1e6, 'us', 1)} p99.9 "
                 f"{_fmt(m.get('latency_cpu_p999'), 1e6, 'us', 1)}")
    rt = (f"   loop: {meta.get('simulated_seconds', 0):.3f} s simulated in "
          f"{meta.get('loop_seconds', 0):.3f} s wall = real-time factor "
          f"{_fmt(meta.get('real_time_factor'), 1, 'x', 2)}; FMU doStep median "
          f"{_fmt(meta.get('fmu_step_median'), 1e6, 'us', 1)}")
    if s.realtime:
        rt += f"; paced at 1/Ts, deadline misses {meta.get('deadline_misses')}"
    lines.append(rt)
    rho = meta.get("frozen_rho_end")
    if isinstance(rho, float):
        where = ("home" if s.design_dq1_deg == s.design_dq2_deg == 0 else
                 f"home + ({s.design_dq1_deg:g}, {s.design_dq2_deg:g}) deg")
        lines.append(f"   frozen loop (design at {where}, plant linearized at the final "
                     f"set-point): spectral radius {rho:.6f} {_rho_verdict(rho, s.Ts)}")
    if s.schedule != "fixed":
        lines.append(f"   schedule {s.schedule}: {len(meta.get('design_poses', []))} designs, "
                     f"{meta.get('design_swaps')} swaps")
    return "\n".join(lines)
