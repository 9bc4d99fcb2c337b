"""Run many independent closed-loop co-simulations in parallel, through the cache.

Each :class:`RunSpec` is one ``cosim.master.run`` of a :class:`~cosim.settings.Settings`.
:func:`run_specs` looks every run up in the cache (:mod:`cosim.studies.cache`), computes the
missing ones in a ``ProcessPoolExecutor`` (each worker process instantiates its own FMU per run,
``cosim.master.run`` does) with a tqdm progress bar, stores them, and returns one
:class:`RunRecord` per spec in the input order. A run that fails (divergence, FMU discard,
observer, solver) is a valid result with ``status == "failed"``; a worker exception is recorded
as ``status == "error"``; neither stops the study.
"""

from __future__ import annotations

import math
import os
import pathlib
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cosim.settings import Settings, from_dict, to_dict
from cosim.studies import cache

#: Figures of merit copied from a run into its record.
MERIT_KEYS: tuple[str, ...] = (
    "k1", "k2", "ee_error_max", "ee_error_rms", "ee_error_t_max", "path_error_max",
    "q1_error_max", "q2_error_max", "peak_u1", "peak_u18", "residual_rms_u1",
    "residual_rms_u18", "peak_tau1", "peak_tau2", "latency_median", "latency_p99",
    "latency_cpu_median", "latency_cpu_p999",
)


@dataclass(frozen=True)
class RunSpec:
    """One run of a study: a label (unique within the study), the settings, plot tags."""

    label: str
    settings: Settings
    tags: dict[str, Any] = field(default_factory=dict)


@dataclass
class RunRecord:
    """Result of one run.

    Attributes:
        spec: the run. key: cache key. status: ``"ok"``, ``"failed"`` (the run stopped: see
            ``failure``/``message``) or ``"error"`` (exception in the worker).
        t_end: last recorded time [s] (where a failed run stopped).
        merit: figures of merit (:data:`MERIT_KEYS`; computed on the partial record for a
            failed run; use :attr:`ok` before trusting them).
        signals: column -> (rows,) arrays of :data:`cache.SIGNALS`.
        info: the rest (frozen spectral radius at the final pose, run wall time...).
        cached: True if it came from the cache.
    """

    spec: RunSpec
    key: str
    status: str
    failure: str | None
    message: str
    t_end: float
    merit: dict[str, float]
    signals: dict[str, np.ndarray]
    info: dict[str, Any]
    cached: bool

    @property
    def ok(self) -> bool:
        """True if the run reached the end of its test."""
        return self.status == "ok"

    def value(self, name: str) -> float:
        """Figure of merit ``name``, NaN if the run did not complete."""
        return float(self.merit.get(name, math.nan)) if self.ok else math.nan


@dataclass
class RunStats:
    """Counters of one :func:`run_specs` call: runs found in the cache, runs computed, wall [s]."""

    cached: int = 0
    computed: int = 0
    wall: float = 0.0


def loop_diagnostics(s: Settings) -> dict[str, float]:
    """Frozen-loop spectral radii (unconstrained observer + MPC on the linearized plant).

    - ``rho_matched_end``: design and nominal plant both at the test's final pose (what a
      schedule reaches at the end; > 1: this tuning is unstable there whatever the design).
    - ``rho_start_plant``: the run's design at the start pose against the plant *with the run's
      parameter scaling* at the start pose (plant mismatch; > 1: unstable from the start).
    """
    from dataclasses import replace

    from cosim import control
    from cosim.master import plant_parameters
    from cosim.scenarios import build
    from fmu_build.model.params import DEFAULT_PARAMS
    from pycontroller import Controller
    from pycontroller.closed_loop import closed_loop_matrix, spectral_radius
    from pycontroller.linear_model import plant_model
    from pycontroller.prediction import discretize

    sc = build(s)
    q0, qe = sc.q_start, sc.q_D[sc.n_steps]
    cs = control.controller_settings(s)

    def rho(q_design: np.ndarray, plant: Any) -> float:
        ctrl = Controller(control.design_at(q_design, cs), cs)
        return float(spectral_radius(closed_loop_matrix(ctrl, discretize(plant, s.Ts))))

    out = {"rho_matched_end": rho(qe, control.linear_model_at(qe))}
    pp = plant_parameters(s)
    q_d = control.design_pose(s) if s.schedule == "fixed" else q0
    out["rho_start_plant"] = rho(q_d, plant_model(q0, replace(DEFAULT_PARAMS, **pp)) if pp
                                 else control.linear_model_at(q0))
    return out


def _compute(settings: dict[str, Any], key: str, cache_dir: str) -> dict[str, Any]:
    """Worker: run, store in the cache, return the ``info`` part.

    If the FMU file changed since ``key`` was computed (a rebuild during the study), the run is
    stored under the key of the FMU it actually used and reported as an error here, so a cache
    entry never holds the result of another FMU than its key says.
    """
    from cosim.master import run

    t0 = time.perf_counter()
    s = from_dict(settings, check_fmu=True)
    if cache.run_key(s) != key:
        return {"status": "error", "failure": "fmu-changed", "message": "the FMU changed "
                "during the study; rerun it", "t_end": math.nan, "merit": {}}
    try:
        res = run(s)
    except Exception as exc:  # a crash of one run must not stop the study
        info = {"status": "error", "failure": "exception", "message": repr(exc),
                "t_end": math.nan, "merit": {}, "wall": time.perf_counter() - t0}
        cache.store(pathlib.Path(cache_dir), key, info, {})
        return info
    d = res.signals()
    sig = {c: np.asarray(d[c], dtype=float) for c in cache.SIGNALS if c in d}
    rho = res.meta.get("frozen_rho_end")
    info = {
        "status": res.status, "failure": res.failure, "message": res.message,
        "t_end": float(d["t"][-1]) if d["t"].size else math.nan,
        "merit": {k: float(res.merit[k]) for k in MERIT_KEYS if k in res.merit},
        "frozen_rho_end": float(rho) if isinstance(rho, (int, float)) else math.nan,
        "design_swaps": int(res.meta.get("design_swaps", 0)),
    }
    if s.scenario != "observer":
        try:
            info.update(loop_diagnostics(s))
        except Exception as exc:  # diagnostic only
            info["diagnostics_error"] = repr(exc)
    info["wall"] = time.perf_counter() - t0
    used = res.meta.get("fmu", {}).get("sha256")
    if used and used != cache.fmu_sha(s.fmu):  # rebuilt while this run was loading it
        info.update(status="error", failure="fmu-changed",
                    message="the FMU changed during the run; rerun the study")
        return info
    cache.store(pathlib.Path(cache_dir), key, info, sig)
    return info


def _cost(s: Settings) -> float:
    """Rough relative cost of a run, to submit the long ones first."""
    base = 1.0 + s.Hp * s.Hc / 60.0
    return base * (2.5 if s.schedule != "fixed" else 1.0) * (1.2 if s.scenario == "cartesian"
                                                              else 1.0)


def _record(spec: RunSpec, key: str, entry: dict[str, Any], cached: bool) -> RunRecord:
    info = dict(entry["info"])
    signals = entry["signals"] or {c: np.zeros(0) for c in cache.SIGNALS}  # error: no record
    entry = {**entry, "signals": signals}
    return RunRecord(spec, key, info.pop("status"), info.pop("failure"), info.pop("message"),
                     float(info.pop("t_end")), dict(info.pop("merit")), entry["signals"], info,
                     cached)


def run_specs(specs: list[RunSpec], cache_dir: str | pathlib.Path | None = None,
              jobs: int | None = None, progress: bool = True,
              desc: str = "runs") -> tuple[list[RunRecord], RunStats]:
    """Records of ``specs`` (same order), computing only what the cache lacks.

    Args:
        specs: the runs; identical settings are computed once.
        cache_dir: cache directory (default :data:`cache.CACHE_DIR`).
        jobs: worker processes (default: ``os.cpu_count()``).
        progress: tqdm progress bar over the runs to compute.
        desc: progress-bar label.

    Returns:
        (records, stats).
    """
    t0 = time.perf_counter()
    cdir = pathlib.Path(cache_dir) if cache_dir is not None else cache.CACHE_DIR
    keys = [cache.run_key(sp.settings) for sp in specs]
    entries: dict[str, dict[str, Any]] = {}
    from_cache: set[str] = set()
    todo: dict[str, Settings] = {}
    for sp, k in zip(specs, keys, strict=True):
        if k in entries or k in todo:
            continue
        e = cache.load(cdir, k)
        if e is None:
            todo[k] = sp.settings
        else:
            entries[k] = e
            from_cache.add(k)
    stats = RunStats(cached=len(from_cache), computed=len(todo))
    if todo:
        order = sorted(todo, key=lambda k: -_cost(todo[k]))
        n = max(1, min(jobs or os.cpu_count() or 1, len(order)))
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(order), desc=desc, unit="run", smoothing=0.05)
        with ProcessPoolExecutor(max_workers=n) as ex:
            futs = {ex.submit(_compute, to_dict(todo[k]), k, str(cdir)): k for k in order}
            for f in as_completed(futs):
                k = futs[f]
                try:
                    got = f.result()
                except Exception as exc:  # worker process died: record, do not stop
                    got = {"status": "error", "failure": "exception", "message": repr(exc),
                           "t_end": math.nan, "merit": {}}
                e = cache.load(cdir, k)
                if e is None:  # not stored (worker died): keep the info, uncached
                    e = {"info": got, "signals": {}}
                entries[k] = e
                if bar is not None:
                    bar.update(1)
        if bar is not None:
            bar.close()
    records = [_record(sp, k, entries[k], k in from_cache)
               for sp, k in zip(specs, keys, strict=True)]
    stats.wall = time.perf_counter() - t0
    return records, stats
