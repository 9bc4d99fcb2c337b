"""The FMU's integrator settings judged by the closed loop they run in.

The impulse test (``fmu_build.bench``) holds the input over long stretches; inside the MPC loop
the torque changes at every 1 ms step and every change excites the plant's 0.4-8 kHz modes
again, so a setting's cost and accuracy there differ from the impulse test's. This module runs
the closed-loop tests of ``cosim`` (``cosim.master.run``) with the FMU's integrator parameters
set on the instance, and compares a setting against a tight reference run in the same process,
interleaved, so that the ratio survives a shared machine's load.

Figures compared: the paper's k1, k2 and the largest end-effector error (``cosim.merit``), and
the FMU's doStep time per step (``t_fmu`` of the run record: setReal of the two torques and
doStep through fmpy, wall clock) with its median. ``python -m fmu_build.bench`` prints the
table (``make bench``); ``tests/test_fmu_closed_loop.py`` checks the agreement.

``cosim`` is imported lazily: it depends on ``fmu_build``, not the other way round.
"""

from __future__ import annotations

import contextlib
import os
import statistics
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fmu_build import interface as fv

#: The tight reference: error control at integrator_tol = 1e-10 with integrator_hmin = 0, the
#: other integrator settings as they were before the closed-loop defaults (stated in full so
#: that the reference does not move with the defaults).
TIGHT: dict[str, float | int] = {"integrator_method": 5, "integrator_error_control": 1,
                                 "integrator_tol": 1e-10, "integrator_hmin": 0.0,
                                 "integrator_hmax": 1e-3, "jacobian_interval": 0,
                                 "integrator_restart_levels": 2,
                                 "integrator_restart_dtau": 0.1, "integrator_error_norm": 0}

#: The closed-loop tests: name -> cosim settings (paper tuning), and the bound on the median
#: doStep time with the default settings [s].
CASES: dict[str, tuple[dict[str, Any], float]] = {
    "joint": ({"scenario": "joint"}, 15e-6),
    "cartesian": ({"scenario": "cartesian"}, 15e-6),
    "joint, torque noise PSD 1e-4": ({"scenario": "joint", "torque_noise": True,
                                      "torque_psd": 1e-4, "seed": 0}, 40e-6),
    "joint, +20 % plant, torque noise": ({"scenario": "joint", "torque_noise": True,
                                          "torque_psd": 1e-4, "seed": 0, "plant_E_scale": 1.2,
                                          "plant_m_scale": 1.2}, 40e-6),
}

#: Figures of merit compared against the tight run, and the largest relative change allowed.
FIGURES = ("k1", "k2", "ee_error_max")
AGREEMENT = 2e-3


def _integer_parameters() -> set[str]:
    """Names of the FMU's Integer parameters (from the interface table)."""
    from fmu_build.model.mesh import DEFAULT_ELEMENTS

    return {v.name for v in fv.variables(fv.model_info(DEFAULT_ELEMENTS))
            if v.type == "Integer" and v.causality == "parameter"}


@dataclass(frozen=True)
class LoopRun:
    """One closed-loop run.

    Attributes:
        status: the run's status ("ok" when it completed). figures: k1, k2 [rad],
        ee_error_max [m]. t_fmu: (n,) doStep times [s] (setReal of the torques + doStep).
        substeps, rejected: the FMU's integrator statistics at the end of the run.
    """

    status: str
    figures: dict[str, float]
    t_fmu: np.ndarray
    substeps: float
    rejected: float

    @property
    def median(self) -> float:
        """Median doStep time [s]."""
        return float(np.median(self.t_fmu))


@contextlib.contextmanager
def fmu_start_values(values: dict[str, float | int]) -> Iterator[list[tuple[float, float]]]:
    """Within the block, every plant that ``cosim.master.run`` instantiates gets ``values``
    (FMU parameter name -> start value, Integer parameters by the interface table) on top of
    the run's own parameters. Yields a list that receives, per plant closed, the integrator
    statistics (substeps, rejected substeps)."""
    import cosim.master as master
    from cosim.fmu_plant import FmuPlant

    integer = _integer_parameters()
    reals = {k: float(v) for k, v in values.items() if k not in integer}
    ints = {k: int(v) for k, v in values.items() if k in integer}
    stats: list[tuple[float, float]] = []

    class _Plant(FmuPlant):
        def __post_init__(self) -> None:
            self.params = {**self.params, **reals}
            self.integers = {**self.integers, **ints}
            super().__post_init__()

        def close(self) -> None:
            if self._alive:
                n = self.slave.getInteger([self.vr["integrator_substeps"],
                                           self.vr["integrator_rejected"]])
                stats.append((float(n[0]), float(n[1])))
            super().close()

    saved = master.FmuPlant
    master.FmuPlant = _Plant
    try:
        yield stats
    finally:
        master.FmuPlant = saved


def run_loop(case: dict[str, Any], values: dict[str, float | int],
             fmu: str | None = None) -> LoopRun:
    """Run the closed-loop test ``case`` (cosim settings) with the FMU start values ``values``
    ({} = the FMU's defaults)."""
    from cosim.master import run
    from cosim.settings import make_settings

    settings = {**case, "frozen_check": False, **({"fmu": fmu} if fmu else {})}
    with fmu_start_values(values) as stats:
        res = run(make_settings(settings))
    d = res.signals()
    t = d["t_fmu"][np.isfinite(d["t_fmu"])]
    n_sub, n_rej = stats[-1] if stats else (float("nan"), float("nan"))
    return LoopRun(res.status, {k: float(res.merit[k]) for k in FIGURES}, t, n_sub, n_rej)


@dataclass(frozen=True)
class Comparison:
    """A setting against the tight reference on one closed-loop test (``repeat`` interleaved
    pairs; figures are deterministic, times vary).

    Attributes:
        case: test name. bound: bound on the default's median doStep time [s].
        medians, tight_medians: median doStep time of each run [s].
        rel: relative change of each figure against the tight run.
        substeps_per_step, rejected_per_step: integrator work per 1 ms step (default setting).
        status, tight_status: run statuses.
    """

    case: str
    bound: float
    medians: list[float]
    tight_medians: list[float]
    rel: dict[str, float]
    substeps_per_step: float
    rejected_per_step: float
    status: str
    tight_status: str

    @property
    def median(self) -> float:
        """Median over the repeats of the default's doStep medians [s]."""
        return statistics.median(self.medians)

    @property
    def ratio(self) -> float:
        """Tight / default doStep medians (pairwise, median over the repeats)."""
        return statistics.median(t / d for t, d in zip(self.tight_medians, self.medians,
                                                      strict=True))

    @property
    def agrees(self) -> bool:
        """Both runs completed and every figure is within :data:`AGREEMENT` of the tight one."""
        return (self.status == "ok" and self.tight_status == "ok"
                and all(abs(v) <= AGREEMENT for v in self.rel.values()))


def relative_changes(run_: LoopRun, tight: LoopRun) -> dict[str, float]:
    """(figure - tight figure) / tight figure for each of :data:`FIGURES`."""
    return {k: (run_.figures[k] - tight.figures[k]) / tight.figures[k] for k in FIGURES}


def compare(case: str, values: dict[str, float | int] | None = None, repeat: int = 3,
            fmu: str | None = None) -> Comparison:
    """``values`` (default: the FMU's defaults) against :data:`TIGHT` on the test ``case`` of
    :data:`CASES`, ``repeat`` times, the two runs interleaved."""
    settings, bound = CASES[case]
    runs, tights = [], []
    for _ in range(max(1, repeat)):
        runs.append(run_loop(settings, values or {}, fmu))
        tights.append(run_loop(settings, TIGHT, fmu))
    r, t = runs[0], tights[0]
    n = max(len(r.t_fmu), 1)
    return Comparison(case, bound, [x.median for x in runs], [x.median for x in tights],
                      relative_changes(r, t), r.substeps / n, r.rejected / n, r.status,
                      t.status)


def report(cases: Sequence[str] = tuple(CASES), values: dict[str, float | int] | None = None,
           repeat: int = 3, fmu: str | None = None) -> list[Comparison]:
    """Print, per closed-loop test, the doStep medians of the setting (default: the FMU's
    defaults) and of the tight reference with the bound, their ratio, the work per step and
    the relative change of k1, k2 and the max end-effector error against the tight run, with
    the machine's load. Returns the comparisons."""
    label = "defaults" if not values else ", ".join(f"{k}={v}" for k, v in values.items())
    print(f"closed loop (cosim, paper tuning, 1 s): FMU {label} vs tight reference "
          f"(integrator_tol = {TIGHT['integrator_tol']:g}, integrator_hmin = 0), {repeat} "
          "interleaved pairs per test")
    print(f"load average before: {_load()} on {os.cpu_count()} CPUs (doStep times are wall "
          "clock: setReal of the torques + doStep through fmpy)")
    out = []
    for case in cases:
        c = compare(case, values, repeat, fmu)
        out.append(c)
        rel = "  ".join(f"{k} {100 * v:+.4f} %" for k, v in c.rel.items())
        met = "met" if c.median <= c.bound else "NOT met"
        print(f"  {case:<34s} doStep median {1e6 * c.median:7.1f} us (<= {1e6 * c.bound:.0f}: "
              f"{met}), tight {1e6 * statistics.median(c.tight_medians):7.1f} us, ratio "
              f"{c.ratio:5.2f}; {c.substeps_per_step:.2f} substeps + "
              f"{c.rejected_per_step:.2f} rejected per step", flush=True)
        print(f"  {'':<34s} vs tight: {rel} (|.| <= {100 * AGREEMENT:.1f} %: "
              f"{'met' if c.agrees else 'NOT met'}; status {c.status}/{c.tight_status})")
    print(f"load average after: {_load()}")
    return out


def _load() -> str:
    try:
        return " ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:  # pragma: no cover - no load average on this platform
        return "unknown"
