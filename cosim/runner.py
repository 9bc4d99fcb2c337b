"""The runner: single runs, batches and studies, all through the run cache (``cosim.cache``).

- :func:`run_one` runs one :class:`~cosim.settings.Settings` in this process (``python -m cosim
  run``) and returns its :class:`~cosim.result.RunResult`; with a cache directory it is served
  from, and stored into, the cache.
- :func:`run_specs` runs many :class:`RunSpec` (a batch or the runs of studies): it looks every
  run up in the cache, computes the missing ones on a ``dask.distributed`` cluster
  (:mod:`cosim.cluster`: an embedded local cluster by default; each worker gets the FMU file
  once, :mod:`cosim.fmu_transfer`, and instantiates its own FMU per run), stores the entries
  that come back in the cache (which lives with this process only), and returns one
  :class:`RunRecord` per spec in the input order, with the signals ``columns`` (default
  :data:`COMPACT_COLUMNS`).

A run that fails (divergence, FMU discard, observer, solver) is an outcome of the simulation:
stored, and a record with ``status == "failed"``. Anything else that ends a run with an
exception (disk full, out of memory, a bug, the FMU file replaced during the run, a worker that
runs other code, a worker killed while computing it, twice: it is retried once) is a record with
``status == "error"``: never stored, so the next call computes it again, and listed in
:attr:`RunStats.errors` (the study command exits non-zero with them). The other runs of the
batch complete.
Runs with ``realtime = true`` measure the machine, not the model: they are computed every time
and never stored.

Example::

    from cosim.runner import RunSpec, run_specs
    from cosim.settings import make_settings
    grid = [RunSpec(f"Hc={hc}", make_settings({"scenario": "joint", "Hc": hc}))
            for hc in range(1, 6)]
    records, stats = run_specs(grid, jobs=2)
    k1 = [r.value("k1") for r in records]          # NaN where a run did not complete
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from cosim import cache, plant_fmu
from cosim.fmu_plant import fmu_sha256
from cosim.master import plant_layout, run
from cosim.result import ENVIRONMENT_ERRORS, RunResult
from cosim.settings import Settings, from_dict, to_dict
from cosim.stop import StopRequest
from fmu_build.model.layout import StateLayout
from fmu_build.numerics import one_blas_thread


def compact_columns(layout: StateLayout) -> tuple[str, ...]:
    """Signals the studies keep per run (rad, rad/s, rad/s^2, m, N m; ``t`` in s): references,
    true crank angles and rates, the two gauge rotations, end-effector and path error, torques."""
    g1, g2 = layout.gauge_names
    return ("t", "q1D", "q2D", "qd1D", "qd2D", "qdd1D", "qdd2D", "true_q1", "true_q2",
            "true_qd1", "true_qd2", f"true_{g1}", f"true_{g2}", "ee_error", "path_error",
            "tau1", "tau2")


#: Default signals of :func:`run_specs` (the gauges of the plant's mesh: u1, u18 by default).
COMPACT_COLUMNS: tuple[str, ...] = compact_columns(plant_layout())


class FmuChangedError(RuntimeError):
    """The FMU file is not the one the run was keyed with (rebuilt during the batch)."""


@dataclass(frozen=True)
class RunSpec:
    """One run of a batch: a label (unique within it), the settings, tags for tables/plots."""

    label: str
    settings: Settings
    tags: dict[str, Any] = field(default_factory=dict)


@dataclass
class RunRecord:
    """Result of one run of :func:`run_specs`.

    Attributes:
        spec: the run. key: cache key. status: ``"ok"``, ``"failed"`` (the run stopped: see
            ``failure``/``message``) or ``"error"`` (no result: see ``message``).
        t_end: last recorded time [s] (where a failed run stopped; NaN for an error).
        merit: figures of merit (computed on the partial record for a failed run; use
            :attr:`ok` or :meth:`value` before trusting them).
        signals: column -> (rows,) arrays of the requested columns (empty for an error).
        info: what the runner adds: ``frozen_rho_end``, ``design_swaps``, ``rho_matched_end``,
            ``rho_start_plant`` (see :func:`loop_diagnostics`), ``wall`` [s]; with an
            actuation delay ``actuation_delay_median``, ``_p99``, ``_max`` [s] (the delays
            the steps used).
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

    @property
    def error(self) -> bool:
        """True if the run produced no result (an exception, not an outcome of the run)."""
        return self.status == "error"

    def value(self, name: str) -> float:
        """Figure of merit ``name``, NaN if the run did not complete."""
        return float(self.merit.get(name, math.nan)) if self.ok else math.nan


@dataclass
class RunStats:
    """Counters of one :func:`run_specs` call.

    Attributes:
        cached: distinct runs found in the cache. computed: distinct runs computed (or tried).
        wall: wall time [s]. errors: ``(label, message)`` of every spec without a result.
    """

    cached: int = 0
    computed: int = 0
    wall: float = 0.0
    errors: list[tuple[str, str]] = field(default_factory=list)


def loop_diagnostics(s: Settings) -> dict[str, float]:
    """Frozen-loop spectral radii (unconstrained observer + MPC on the linearized plant).

    - ``rho_matched_end``: design and nominal plant both at the test's final pose (what a
      schedule reaches at the end; > 1: this tuning is unstable there whatever the design).
    - ``rho_start_plant``: the run's design at the start pose against the plant *with the run's
      parameter scaling* at the start pose (plant mismatch; > 1: unstable from the start).

    The design is on the model mesh, the plant linearized on its own (``plant_elements``).
    """

    from cosim import control
    from cosim.master import start_radius
    from cosim.scenarios import build

    sc = build(s)
    q0, qe = sc.q_start, sc.q_D[sc.n_steps]
    return {"rho_matched_end": control.frozen_spectral_radius(s, qe, qe),
            "rho_start_plant": start_radius(s, q0)}


@one_blas_thread()  # the run and its diagnostics, here or on a worker (_worker)
def compute(s: Settings, key: str, fmu: str, columns: Sequence[str] | None,
            progress: bool = False, stop: StopRequest | None = None
            ) -> tuple[cache.Entry | None, RunResult]:
    """Run ``s`` and make its cache entry (nothing is stored here).

    Args:
        s: settings. key: its cache key. fmu: the FMU's SHA-256 the key was made with.
        columns: signals to keep (None: all). progress: tqdm bar over the steps.
        stop: stop request checked once per step (``cosim.stop``); an interrupted run has no
            entry (None): it is not an outcome of the simulation.

    Raises:
        FmuChangedError: the FMU file is not the one of ``fmu`` (before or after the run).
        Anything :func:`cosim.master.run` raises (environment errors, bugs): not an outcome.
    """
    t0 = time.perf_counter()
    if fmu_sha256(s.fmu) != fmu:
        raise FmuChangedError("the FMU changed since the batch started; run it again")
    res = run(s, progress=progress) if stop is None else run(s, progress=progress, stop=stop)
    if res.status == "interrupted":
        return None, res
    used = res.meta.get("fmu", {}).get("sha256")
    if used is not None and used != fmu:
        raise FmuChangedError("the FMU changed during the run; run it again")
    rho = res.meta.get("frozen_rho_end")
    info: dict[str, Any] = {
        "frozen_rho_end": float(rho) if isinstance(rho, int | float) else math.nan,
        "design_swaps": int(res.meta.get("design_swaps", 0)),
    }
    bank = res.meta.get("model_bank")
    if bank is not None:
        info["bank_final_E_scale"] = float(bank["final_E_scale"])
    for q, v in res.meta.get("actuation_delay", {}).items():  # the delays the steps used [s]
        info[f"actuation_delay_{q}"] = float(v)
    if s.scenario != "observer":
        try:
            info.update(loop_diagnostics(s))
        except ENVIRONMENT_ERRORS:
            raise
        except Exception as exc:  # a diagnostic of the loop, not the run's result
            info["diagnostics_error"] = repr(exc)
    info["wall"] = time.perf_counter() - t0
    return cache.Entry.of(key, res, info, columns, gauge_sources(columns, res.layout)), res


def gauge_sources(columns: Sequence[str] | None, layout: StateLayout) -> list[str] | None:
    """The recorded columns the kept ``columns`` are taken from: the gauge signals under the
    default mesh's names (``true_u1``, ``true_u18``, ...) come from the run's own gauge columns
    (``true_u24`` on a 2,2,2,2 model), like the FMU's ``u18`` alias of the tip; so studies read
    the gauges by one name whatever the model mesh. None for every column."""
    if columns is None:
        return None
    rename = {f"{pre}{d}": f"{pre}{g}" for d, g in zip(plant_layout().gauge_names,
                                                        layout.gauge_names, strict=True)
              for pre in ("true_", "est_", "meas_")}
    return [rename.get(c, c) for c in columns]


def _error_text(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


class WorkerCodeError(RuntimeError):
    """A worker runs other code than the client (another checkout or package versions)."""


def _worker(settings: dict[str, Any], key: str, fmu: str, code: str,
            columns: list[str] | None) -> dict[str, Any]:
    """Dask task: compute one run on a worker and return its cache entry (the client stores it).

    Args:
        settings: :func:`cosim.settings.to_dict` of the run (its ``fmu`` is a path of the
            client's; the worker uses its own copy of the file of hash ``fmu``). key: cache key.
        fmu: the FMU's SHA-256. code: the client's code version (the key was made with it).
        columns: signals to keep.

    Returns:
        ``{"entry": Entry}`` or ``{"error": message}``; an exception of the run is reported,
        never stored.
    """
    try:
        from cosim.fmu_transfer import local_path, worker_code_version

        mine = worker_code_version()
        if mine != code:
            raise WorkerCodeError(f"this worker runs code version {mine}, the client {code}: "
                                  "install the client's checkout and packages on the workers")
        here = local_path(fmu)
        entry, _ = compute(from_dict({**settings, "fmu": here}, check_fmu=True), key, fmu,
                           columns)
        assert entry is not None  # (no stop request in a worker: never interrupted)
        return {"entry": entry}
    except Exception as exc:  # every exception: reported as an error of this run
        return {"error": _error_text(exc)}


def _as_client_entry(entry: cache.Entry, fmu_path: str) -> cache.Entry:
    """``entry`` with the FMU path of its record (``meta.fmu.path``) the client's, not the
    worker's copy."""
    meta = dict(entry.meta)
    if isinstance(meta.get("fmu"), dict):
        meta["fmu"] = {**meta["fmu"], "path": fmu_path}
    return dataclasses.replace(entry, meta=meta)


def _cost(s: Settings) -> float:
    """Rough CPU time of a run [s], to submit the long ones first (so that no worker is left
    with a long run at the end of a batch): its steps times the FMU's doStep (grows with the
    plant mesh, ~3x with the consistent formulation), the controller's step (grows with the
    horizons) and the master's, plus the scheduled designs and the LTV laws built before
    the first step. Measured figures (docs/cosim.md, "Speed") set the constants."""
    from cosim import control
    from cosim.settings import default_duration

    steps = default_duration(s) / s.Ts
    elements = sum(control.plant_elements(s))
    fmu = 60e-6 * (elements / 6) ** 2.3 * (3.3 if s.plant_formulation == "consistent" else 1.0)
    ctrl = 20e-6 + 0.3e-6 * s.Hp * s.Hc
    designs = 0.0 if s.schedule == "fixed" else 0.02 * control.design_count(s)
    laws = steps * 0.05e-6 * s.Hp * s.Hc if s.schedule == "ltv" else 0.0
    return 0.1 + steps * (fmu + ctrl + 15e-6) + designs + laws


def _record(spec: RunSpec, key: str, got: cache.Entry | str, cached: bool,
            columns: Sequence[str]) -> RunRecord:
    if isinstance(got, str):
        return RunRecord(spec, key, "error", None, got, math.nan, {},
                         {c: np.zeros(0) for c in columns}, {}, False)
    return RunRecord(spec, key, got.status, got.failure, got.message, got.t_end,
                     dict(got.merit), got.signals(), dict(got.info), cached)


def run_specs(specs: Sequence[RunSpec], cache_dir: str | pathlib.Path | None = None,
              jobs: int | None = None, progress: bool = True, desc: str = "runs",
              columns: Sequence[str] = COMPACT_COLUMNS,
              on_record: Callable[[int, RunRecord], None] | None = None
              ) -> tuple[list[RunRecord], RunStats]:
    """Records of ``specs`` (same order), computing only what the cache lacks, on Dask.

    The missing runs are submitted to the cluster of :func:`cosim.cluster.client` (the
    embedded local cluster, or the scheduler of ``--scheduler``/``$FFB_DASK_SCHEDULER``) in
    the order of :func:`submission_order`; their FMU files go to the workers once
    (:mod:`cosim.fmu_transfer`); the entries come back here and are stored in the cache as
    they arrive. A run whose worker died is retried once on another worker
    (:data:`cosim.cluster.RETRIES`), then reported.

    Args:
        specs: the runs; identical runs (same key) are computed once.
        cache_dir: cache directory (default :data:`cosim.cache.CACHE_DIR`).
        jobs: worker processes of the embedded local cluster (default: the machine's cores;
            ignored on an external cluster).
        progress: one progress bar over the batch (done/total, ETA). desc: its label.
        columns: signals kept per run (``t`` first).
        on_record: called here (this thread) with each spec's index and record as soon as
            it is known: the cached ones first, the computed ones as they come back, so that
            a caller can render the runs that are done while the others compute.

    Returns:
        (records, stats); ``stats.errors`` lists the specs without a result.

    Raises:
        cosim.cluster.ClusterError: the external scheduler cannot be reached (nothing ran).
    """
    t0 = time.perf_counter()
    cdir = pathlib.Path(cache_dir) if cache_dir is not None else cache.CACHE_DIR
    cache.remove_temporaries(cdir)
    cols = list(columns)
    # the plant FMU of each run (found, or built once here, before any worker starts)
    specs = [replace(sp, settings=plant_fmu.resolve(sp.settings)) for sp in specs]
    fmus = {sp.settings.fmu: fmu_sha256(sp.settings.fmu) for sp in specs}
    keys = [cache.run_key(sp.settings) for sp in specs]
    got: dict[str, cache.Entry | str] = {}
    from_cache: set[str] = set()
    todo: dict[str, Settings] = {}
    for sp, k in zip(specs, keys, strict=True):
        if k in got or k in todo:
            continue
        e = None if sp.settings.realtime else cache.load(cdir, k, cols)
        if e is None:
            todo[k] = sp.settings
        else:
            got[k] = e
            from_cache.add(k)
    stats = RunStats(cached=len(from_cache), computed=len(todo))
    slots: dict[str, list[int]] = {}
    for i, k in enumerate(keys):
        slots.setdefault(k, []).append(i)
    done: list[RunRecord | None] = [None] * len(specs)

    def arrived(k: str) -> None:
        for i in slots[k]:
            done[i] = _record(specs[i], k, got[k], k in from_cache, cols)
            if on_record is not None:
                on_record(i, done[i])

    for k in from_cache:
        arrived(k)
    if todo:
        _compute_on_cluster(todo, fmus, cdir, cols, jobs, got,
                            (len(from_cache) + len(todo), len(from_cache), desc, progress),
                            arrived)
    records = [r for r in done if r is not None]
    assert len(records) == len(specs)
    stats.errors = [(r.spec.label, r.message) for r in records if r.error]
    stats.wall = time.perf_counter() - t0
    return records, stats


def submission_order(todo: dict[str, Settings]) -> list[str]:
    """The order a batch's runs (key -> settings, in the order of their specs) go to the
    workers: first the long ones (estimated cost, :func:`_cost`, above :data:`LONG_RUN`
    times the median), longest first, so that none of them is left for the end of the batch
    while the other workers idle; then the others in the order of their specs (a study's runs
    together: its records are complete early, and the caller can render it while the rest
    compute)."""
    costs = {k: _cost(s) for k, s in todo.items()}
    if not costs:
        return []
    cut = LONG_RUN * float(np.median(list(costs.values())))
    long = sorted((k for k in todo if costs[k] > cut), key=lambda k: -costs[k])
    return long + [k for k in todo if costs[k] <= cut]


#: A run counts as long (submitted first) above this multiple of the batch's median cost.
LONG_RUN = 2.0


def _compute_on_cluster(todo: dict[str, Settings], fmus: dict[str, str], cdir: pathlib.Path,
                        cols: list[str], jobs: int | None, got: dict[str, cache.Entry | str],
                        bar_args: tuple[int, int, str, bool],
                        arrived: Callable[[str], None]) -> None:
    """Compute the runs ``todo`` (key -> settings) on the cluster; fill ``got`` with each
    key's entry (stored unless ``realtime``) or error message, calling ``arrived(key)`` once
    it is there."""
    from distributed import KilledWorker, as_completed

    from cosim import cluster
    from cosim.batch_progress import BatchProgress
    from cosim.fmu_transfer import ship

    client = cluster.client(jobs)
    code = cache.code_version()
    order = submission_order(todo)
    refused = ship(client, {fmus[todo[k].fmu]: todo[k].fmu for k in order},
                   cluster.shipped(client))
    total, done, desc, progress = bar_args
    bar = BatchProgress(total, done, desc, lambda: cluster.worker_count(client), progress)
    futs: dict[Any, str] = {}
    try:
        for rank, k in enumerate(order):
            sha = fmus[todo[k].fmu]
            if sha in refused:
                got[k] = refused[sha]
                bar.update("error")
                arrived(k)
                continue
            f = client.submit(_worker, to_dict(todo[k]), k, sha, code, cols,
                              key=f"cosim-run-{k}", priority=len(order) - rank)
            futs[f] = k
        for f in as_completed(list(futs), loop=client.loop):
            k = futs.pop(f)
            try:
                out = f.result()
            except KilledWorker as exc:
                out = {"error": f"the workers running it died {cluster.RETRIES + 1} times "
                                f"(retried {cluster.RETRIES}x): {_error_text(exc)}"}
            except Exception as exc:  # lost connection, cancelled by the scheduler
                out = {"error": f"no result from the cluster: {_error_text(exc)}"}
            f.release()
            if "entry" in out:
                entry = _as_client_entry(out["entry"], todo[k].fmu)
                if todo[k].realtime:
                    got[k] = entry
                else:
                    cache.store(cdir, entry)
                    e = cache.load(cdir, k, cols)  # what a later call will see
                    got[k] = e if e is not None else "the stored entry cannot be read back"
            else:
                got[k] = out["error"]
            bar.update(got[k].status if isinstance(got[k], cache.Entry) else "error")
            arrived(k)
    except BaseException:  # interrupted: stop the pending runs, store nothing more
        client.cancel(list(futs))
        raise
    finally:
        bar.close()


def run_one(s: Settings, cache_dir: str | pathlib.Path | None = None,
            progress: bool = False, stop: StopRequest | None = None
            ) -> tuple[RunResult, bool]:
    """One run in this process, every signal recorded.

    Args:
        s: validated settings. cache_dir: run cache to serve from and store into (None: always
            compute, store nothing). progress: tqdm bar over the steps. stop: stop request
            checked once per step (SIGINT/SIGTERM, ``cosim.stop``); an interrupted run
            (status ``"interrupted"``) is returned and never stored.

    Returns:
        (the run's result, True if it came from the cache). Exceptions of the run (environment
        errors, interrupts) propagate and nothing is stored.
    """
    s = plant_fmu.resolve(s)
    if cache_dir is None or s.realtime:
        return (run(s, progress=progress) if stop is None else
                run(s, progress=progress, stop=stop)), False
    cdir = pathlib.Path(cache_dir)
    cache.remove_temporaries(cdir)
    key = cache.run_key(s)
    e = cache.load(cdir, key, None)
    if e is not None:
        return e.result(s), True
    entry, res = compute(s, key, fmu_sha256(s.fmu), None, progress, stop)
    if entry is not None:
        cache.store(cdir, entry)
    return res, False
