"""Run studies and write their outputs: ``run_study`` (one study) and ``run_report`` (all of
them into one ``results.md`` with its figures ``study_*.png``; the command line chooses where:
``build/studies/`` by default, ``docs/`` with ``--docs``)."""

from __future__ import annotations

import contextlib
import datetime
import json
import pathlib
import threading
import time
import typing
from collections.abc import Callable
from typing import Any

from cosim.runner import RunRecord, RunSpec, RunStats, run_specs
from cosim.settings import ROOT
from cosim.studies import STUDIES
from cosim.studies.common import (
    CONFIGS,
    GROWTH_FLOOR,
    GROWTH_RATIO,
    GROWTH_WINDOW,
    StudyResult,
    growth,
    with_pairing,
)

DOCS = ROOT / "docs"
FIG_DIR = DOCS / "figures"


def study_specs(name: str, size: str = "full",
                pairing: dict[str, Any] | None = None) -> list[RunSpec]:
    """The runs of study ``name`` at ``size`` (``full`` or ``reduced``), with the plant/model
    ``pairing`` settings applied unless the study chooses its own (``Study.own_pairing``)."""
    if name not in STUDIES:
        raise KeyError(f"unknown study {name!r}; choose one of {', '.join(STUDIES)}")
    specs = STUDIES[name].specs(size)
    return specs if STUDIES[name].own_pairing else with_pairing(specs, pairing)


def start_offline(names: list[str], size: str) -> dict[str, threading.Thread]:
    """Start the :attr:`Study.offline` work of the studies ``names`` in background threads
    (daemons: an interrupted batch does not wait for them); returns study -> thread, to join
    before rendering that study. An exception there is dropped: the renderer calls the same
    function and raises it."""

    def work(fn: Callable[[str], object]) -> None:
        with contextlib.suppress(Exception):
            fn(size)

    threads = {n: threading.Thread(target=work, args=(fn,), name=f"offline-{n}", daemon=True)
               for n in names if (fn := STUDIES[n].offline) is not None}
    for th in threads.values():
        th.start()
    return threads


def run_study(name: str, size: str = "full", fig_dir: pathlib.Path = FIG_DIR,
              cache_dir: pathlib.Path | None = None, jobs: int | None = None,
              progress: bool = True, pairing: dict[str, Any] | None = None
              ) -> tuple[StudyResult, list[RunRecord], RunStats]:
    """Run (through the cache) and render one study (``pairing``: see :func:`study_specs`).

    Returns:
        (the rendered result, the run records, the runner's counters).
    """
    specs = study_specs(name, size, pairing)
    offline = start_offline([name], size)
    records, stats = run_specs(specs, cache_dir, jobs, progress, desc=name)
    for th in offline.values():
        th.join()
    res = STUDIES[name].render(records, pathlib.Path(fig_dir), size)
    return res, records, stats


def _section(res: StudyResult, md_dir: pathlib.Path, records: list[RunRecord]) -> str:
    fig = res.figure.relative_to(md_dir) if res.figure.is_relative_to(md_dir) else res.figure
    n_fail = sum(not r.ok for r in records)
    n_grow = sum(growth(r) is not None for r in records)
    grow = f", {n_grow} completed but bounded and growing" if n_grow else ""
    lines = [f"## {res.title}", "", f"`python -m cosim study {res.name}` — {len(records)} runs, "
             f"{n_fail} did not complete{grow}.", "", f"![{res.name}]({fig})", ""]
    lines += [f"*{n}*" for n in res.notes] + [""]
    lines += [res.table, "", f"**Paper.** {res.paper}", "", f"**Ours.** {res.ours}", ""]
    return "\n".join(lines)


def run_report(size: str = "full", md_path: pathlib.Path = DOCS / "results.md",
               fig_dir: pathlib.Path = FIG_DIR, cache_dir: pathlib.Path | None = None,
               jobs: int | None = None, progress: bool = True,
               pairing: dict[str, Any] | None = None) -> dict[str, Any]:
    """Every study: one pooled batch of runs (duplicates across studies computed once), then the
    figures and ``md_path``; ``pairing`` (plant/model settings) applied to every study that
    does not choose its own. Returns counters and per-study results.

    A study is rendered as soon as its last record is there, while the batch computes the
    others (the batch submits a study's runs together, after the long runs), and its offline
    work (:attr:`Study.offline`) runs in a thread from the start. The figures and tables are
    the same as when rendered after the batch: a renderer sees only its own records. A
    renderer's exception is raised after the batch (whose runs are stored)."""
    t0 = time.perf_counter()
    specs = {name: study_specs(name, size, pairing) for name in STUDIES}
    flat = [sp for v in specs.values() for sp in v]
    owner = [name for name, v in specs.items() for _ in v]
    spans, i = {}, 0
    for name, v in specs.items():
        spans[name] = range(i, i + len(v))
        i += len(v)
    slots: list[RunRecord | None] = [None] * len(flat)
    missing = {name: len(v) for name, v in specs.items()}
    rendered: dict[str, StudyResult] = {}
    failed: list[Exception] = []
    offline = start_offline(list(STUDIES), size)

    def render(name: str) -> None:
        if name in offline:
            offline[name].join()
        recs = [slots[j] for j in spans[name]]
        assert all(r is not None for r in recs)
        rendered[name] = STUDIES[name].render(typing.cast(list[RunRecord], recs),
                                              pathlib.Path(fig_dir), size)

    def arrived(j: int, record: RunRecord) -> None:
        slots[j] = record
        name = owner[j]
        missing[name] -= 1
        if missing[name] == 0 and not failed:
            try:
                render(name)
            except Exception as exc:  # raised after the batch, which goes on
                failed.append(exc)

    records, stats = run_specs(flat, cache_dir, jobs, progress, desc="report",
                               on_record=arrived)
    if failed:
        raise failed[0]
    by_study = {name: records[spans[name].start:spans[name].stop] for name in STUDIES}
    for name in STUDIES:
        if name not in rendered:  # (a study without runs)
            render(name)
    md_path = pathlib.Path(md_path)
    results = {name: rendered[name] for name in STUDIES}
    wall = time.perf_counter() - t0
    from cosim import cache
    from cosim.cache import code_version
    from cosim.fmu_plant import fmu_sha256 as fmu_sha

    fmu = flat[0].settings.fmu
    cdir = pathlib.Path(cache_dir) if cache_dir is not None else cache.CACHE_DIR
    stamp = cdir / f"_report_{size}_{fmu_sha(fmu)[:12]}_{code_version()}.json"
    if stats.cached == 0 and stats.computed:  # a regeneration from an empty cache: keep it
        stamp.write_text(json.dumps({"runs": stats.computed, "wall": wall, "jobs": jobs,
                                     "date": datetime.datetime.now(datetime.UTC).isoformat()}))
    scratch = json.loads(stamp.read_text()) if stamp.is_file() else None
    head = [
        "# Results: the paper's studies on our co-simulation bench",
        "",
        "Generated by `python -m cosim report` (do not edit by hand; it is rewritten from the "
        "run cache and the figures are redrawn). Each section reproduces one study of the "
        "paper's sections 5 and 6 with closed-loop co-simulations of the FMU plant "
        "(`dist/FlexibleFiveBar.fmu`) and the observer/MPC (`pycontroller`), at Ts = 1 ms.",
        "",
        "Configurations (every figure says which it shows):",
        "",
    ]
    head += [f"- **{k}** — {v[1]}." for k, v in CONFIGS.items()]
    if pairing:
        head += ["", "Every study but the spillover one is run with " + ", ".join(
            f"`{k}={v}`" for k, v in pairing.items()) + " (docs/cosim.md, \"Plant and "
            "controller model\")."]
    head += [
        "",
        "The paper's configuration is designed once at home; on our plant it is not stable "
        "everywhere (the known behaviour in docs/controller.md): runs that diverge are stopped "
        "by the "
        "master's divergence checks (|u1|, |u18| > 0.05 rad, joint error > 0.5 rad, observer "
        "residual > 0.05 rad) and shown as **diverged @ t** in tables, with an x at the stop in "
        "plots and hatched cells in maps; their figures of merit are left out (—). The "
        "scheduled configuration is run beside it so the trends can be compared on a stable "
        "loop.",
        "",
        "A run that completes is **ok**, or *bounded but growing* when what its plot shows "
        "is still growing at the end: the rms of the joint error ||q_D − q||, "
        f"u1 or u18 over the last {GROWTH_WINDOW:.0%} of the test exceeds {GROWTH_RATIO:g} "
        f"times its rms over the {GROWTH_WINDOW:.0%} before (both windows after the end "
        "of the motion: halves of the time after it if that is shorter) and its peak in the "
        f"last window reaches {GROWTH_FLOOR:.0%} of that signal's peak over the run (the rms "
        "rather than the peak because under torque noise the peak over a window varies by "
        "half between the windows of a stationary run). The status names the signal "
        "and the ratio; the figures of merit of such a run are kept (it did not diverge within "
        "the test), but they would grow with a longer test.",
        "",
        "Units: k1, k2 (paper Eq. 30) and u1, u18 in mrad (residual RMS after the motion in "
        "µrad), end-effector error e = ||C − C_D|| in mm. \"frozen ρ\" is the spectral radius "
        "of the linear loop with the controller's design and the plant linearized at the "
        "test's final pose (> 1: unstable there).",
        "",
        f"Run: {datetime.datetime.now(datetime.UTC).strftime('%Y-%m-%d %H:%M UTC')}, "
        f"{len(flat)} runs requested, {stats.computed + stats.cached} distinct "
        f"({stats.computed} computed, {stats.cached} from the cache `build/run-cache/`), "
        f"report wall time {wall:.0f} s on {jobs or 'all'} worker processes; FMU SHA-256 "
        f"`{fmu_sha(fmu)[:12]}`, code version `{code_version()}`.",
        "",
        (f"From an empty cache (same FMU and code), the whole report took "
         f"{scratch['wall']:.0f} s ({scratch['wall'] / 60:.1f} min) for {scratch['runs']} runs "
         f"on {scratch['jobs'] or 'all'} worker processes ({scratch['date'][:16]} UTC)."
         if scratch else "No from-scratch timing recorded for this FMU and code version."),
        "",
    ]
    import numpy as np

    def cost(sched: bool) -> str:
        w = [r.info.get("wall", np.nan) for r in records
             if (r.spec.settings.schedule != "fixed") == sched]
        w = [x for x in w if np.isfinite(x)]
        return f"{np.median(w):.2f} s" if w else "—"

    head += [
        f"Sizing: one run (1-1.2 s of simulated time, 1000-1200 steps) costs a median "
        f"{cost(False)} of wall time in a worker with the fixed design and {cost(True)} with the "
        "path schedule, as measured when computed; with 2 workers the "
        "full grids of every study (the paper's, for both configurations) fit the 15-minute "
        "budget, so no study is reduced. `make test` runs the reduced version (2 points per "
        "study) from an empty cache.",
        "",
    ]
    body = [_section(results[n], md_path.parent, by_study[n]) for n in STUDIES]
    md_path.parent.mkdir(parents=True, exist_ok=True)
    md_path.write_text("\n".join(head + body))
    summary = {"wall": wall, "computed": stats.computed, "cached": stats.cached,
               "runs": len(flat), "studies": {n: r.rows for n, r in results.items()}}
    (ROOT / "build").mkdir(exist_ok=True)
    (ROOT / "build" / "study-report.json").write_text(json.dumps(summary, default=str,
                                                                 indent=1))
    return {"wall": wall, "stats": stats, "results": results, "records": by_study}
