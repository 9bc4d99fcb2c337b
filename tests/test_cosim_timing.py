"""The master's timing record, its columns derived after the loop, the paced mode's lateness
figures and the closed-loop benchmark (cosim.master, cosim.bench).

The figures themselves depend on the machine; what is checked is what must hold anywhere: the
CPU times add up, the paced run's misses agree with its per-step record and its lateness
percentiles are ordered, the derived columns equal their definitions, and the scheduling policy
is restored after a benchmark's real-time run.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from cosim.bench import fifo_scheduling, loop_bench, print_loop
from cosim.master import noise_sequences, pacing_figures, run, scenario_of
from cosim.settings import make_settings


@pytest.fixture(scope="module")
def short():  # noqa: ANN201
    return make_settings({"scenario": "joint", "duration": 0.05, "frozen_check": False})


def test_cpu_times_add_up(short) -> None:  # noqa: ANN001
    """Loop CPU time >= FMU calls' + controller's; the master's share per step is positive
    and its median no larger than the loop's CPU time per step."""
    r = run(short)
    m = r.meta
    assert r.status == "ok"
    assert m["loop_cpu_seconds"] >= m["fmu_cpu_seconds"] + m["controller_cpu_seconds"]
    assert m["master_cpu_per_step"] > 0.0
    assert 0.0 < m["master_cpu_median"] <= m["loop_cpu_seconds"] / m["n_steps"]
    assert "pacing" not in m


def test_derived_columns_equal_their_definitions(short) -> None:  # noqa: ANN001
    """The end-effector error and the applied torque, filled after the loop, equal
    ||C - C_D|| and the command plus the seeded torque noise, row by row."""
    s = short.replace(torque_noise=True, seed=4)
    r = run(s)
    d = r.signals()
    sc = scenario_of(s)
    n = d["t"].size
    np.testing.assert_array_equal(d["ee_error"], np.hypot(d["xC"] - sc.C_D[:n, 0],
                                                          d["yC"] - sc.C_D[:n, 1]))
    tau_noise, _ = noise_sequences(s, n)
    assert np.abs(tau_noise).max() > 0.1
    np.testing.assert_array_equal(d["tau1_applied"], d["tau1"] + tau_noise[:, 0])
    np.testing.assert_array_equal(d["tau2_applied"], d["tau2"] + tau_noise[:, 1])
    np.testing.assert_array_equal(d["t"], sc.t[:n])
    np.testing.assert_array_equal(d["q1D"], sc.q_D[:n, 0])
    assert np.all(np.isnan(d["path_error"]))  # no segment in the joint test


def test_paced_run_reports_lateness(short) -> None:  # noqa: ANN001
    """A paced run: its miss count is the per-step record's, every step has a lateness, and
    median <= p99 <= p99.9 <= max; a missed step is late by definition."""
    r = run(short.replace(realtime=True))
    p = r.meta["pacing"]
    d = r.signals()
    assert p["steps"] == r.meta["n_steps"]
    assert p["deadline_misses"] == r.meta["deadline_misses"] == int(np.nansum(d["deadline_miss"]))
    assert p["lateness_median"] <= p["lateness_p99"] <= p["lateness_p999"] <= p["lateness_max"]
    assert p["lateness_median"] >= 0.0
    assert p["policy"] in ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR", "other")
    assert r.meta["loop_seconds"] >= r.meta["n_steps"] * short.Ts


def test_pacing_figures_of_known_lateness() -> None:
    """Percentiles of a known sample; an empty sample gives NaN figures, not an error."""
    late = np.arange(1000) * 1e-6
    p = pacing_figures(late, 3)
    assert p["deadline_misses"] == 3 and p["steps"] == 1000
    assert p["lateness_max"] == pytest.approx(999e-6)
    assert p["lateness_p99"] == pytest.approx(np.percentile(late, 99))
    empty = pacing_figures(np.zeros(0), 0)
    assert math.isnan(empty["lateness_p99"]) and math.isnan(empty["lateness_max"])


def test_fifo_scheduling_restores_the_policy() -> None:
    """Granted or refused, the previous policy and priority hold after the block."""
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    with fifo_scheduling() as label:
        if label.startswith("SCHED_FIFO "):
            assert os.sched_getscheduler(0) == os.SCHED_FIFO
        else:
            assert "refused" in label
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before


def test_loop_bench_prints_every_figure_with_its_bound(short, capsys) -> None:  # noqa: ANN001
    """The closed-loop bench on a short run: defaults and tight reference agree on the
    figures of merit (within the bench's 0.2 %), and every bounded line says met or NOT met."""
    r = loop_bench(repeat=1, settings=short)
    assert r["status"] == "ok"
    print_loop(r)
    out = capsys.readouterr().out
    for name in ("real-time factor", "FMU doStep median", "master own CPU per step (mean)",
                 "controller CPU median", "k1", "paced at 1 kHz", "looser plant"):
        assert name in out
    bounded = [ln for ln in out.splitlines() if "(>=" in ln or "(<=" in ln]
    assert len(bounded) >= 7 and all("met" in ln for ln in bounded)
    assert "tight reference (integrator_tol = 1e-10)" in out
