"""Studies: the reduced version of every study end to end, trends that the physics
and the paper both support, divergence handling, and the run cache.

The reduced report is computed once per test session into a directory shared by the pytest-xdist
workers (the first worker computes it under a file lock, the others read it from the cache).
"""

from __future__ import annotations

import fcntl
import math
import pathlib
import time
from typing import Any

import pytest

from cosim.runner import RunSpec, run_specs
from cosim.settings import DEFAULT_FMU, make_settings
from cosim.studies import STUDIES

pytestmark = [pytest.mark.slow, pytest.mark.cluster]


def _ensure_fmu() -> None:
    if not DEFAULT_FMU.is_file():  # make test builds it first; build here when run alone
        from fmu_build.package.build import build

        build((1, 2, 2, 1), DEFAULT_FMU.parent, DEFAULT_FMU.parent.parent / "build")


@pytest.fixture(scope="session")
def reduced(tmp_path_factory: pytest.TempPathFactory, worker_id: str) -> dict[str, Any]:
    """The reduced report (every study, few points) in a session-shared temporary directory."""
    from cosim.studies.report import run_report

    _ensure_fmu()
    root = tmp_path_factory.getbasetemp()
    if worker_id != "master":
        root = root.parent
    d = root / "studies-reduced"
    d.mkdir(exist_ok=True)
    with open(d / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            out = run_report("reduced", d / "results.md", d / "figures", d / "cache", jobs=2,
                             progress=False)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    out["dir"] = d
    return out


def _rows(reduced: dict[str, Any], name: str) -> list[dict[str, Any]]:
    return reduced["results"][name].rows


@pytest.mark.parametrize("name", list(STUDIES))
def test_each_study_makes_table_figure_and_text(reduced: dict[str, Any], name: str) -> None:
    res = reduced["results"][name]
    assert res.figure.is_file() and res.figure.stat().st_size > 10_000
    assert res.figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    lines = res.table.splitlines()
    assert lines[0].startswith("| ") and lines[1].startswith("|---") and len(lines) >= 4
    assert len(res.paper) > 40 and len(res.ours) > 40  # the two sentences of the report
    assert reduced["records"][name], "a study without runs"
    md = (reduced["dir"] / "results.md").read_text()
    assert f"python -m cosim study {name}`" in md and f"figures/{res.figure.name}" in md


def test_report_counts_and_reuses_runs_shared_by_studies(reduced: dict[str, Any]) -> None:
    st = reduced["stats"]
    n_specs = sum(len(v) for v in reduced["records"].values())
    # the default-tuning joint and cartesian runs appear in several studies: computed once
    assert st.computed + st.cached < n_specs


def test_lookahead_lowers_k1(reduced: dict[str, Any]) -> None:
    rows = {r["lookahead"]: r for r in _rows(reduced, "lookahead") if r["config"] == "fixed"}
    assert rows[True]["ok"] and rows[False]["ok"]
    assert rows[True]["k1"] < 0.8 * rows[False]["k1"]


def test_longer_control_horizon_damps_faster(reduced: dict[str, Any]) -> None:
    rows = {r["Hc"]: r for r in _rows(reduced, "control-horizon")}
    assert rows[1]["ok"] and rows[5]["ok"]
    assert rows[5]["residual_rms_u1"] < rows[1]["residual_rms_u1"]
    assert rows[5]["k2"] < rows[1]["k2"]


def test_longer_prediction_horizon_damps_faster(reduced: dict[str, Any]) -> None:
    rows = sorted(_rows(reduced, "prediction-horizon"), key=lambda r: r["Hp"])
    assert all(r["ok"] for r in rows)
    assert rows[-1]["residual_rms_u1"] < rows[0]["residual_rms_u1"]


def test_horizon_map_reports_its_minimum(reduced: dict[str, Any]) -> None:
    rows = _rows(reduced, "horizon-map")
    assert {r["metric"] for r in rows} == {"k1", "k2"}
    for r in rows:
        assert r["argmin"] is not None and math.isfinite(r["min"]) and r["min"] > 0


def test_torque_noise_raises_vibration_not_instability(reduced: dict[str, Any]) -> None:
    rows = {r["plant"]: r for r in _rows(reduced, "robustness")}
    nom, noisy = rows["nominal"], rows["+20%+noise"]
    assert nom["ok"] == 1 and noisy["ok"] == noisy["runs"]
    assert noisy["residual_rms_u1"] > nom["residual_rms_u1"]


def test_shorter_motion_time_raises_end_effector_error(reduced: dict[str, Any]) -> None:
    rows = {r["T"]: r for r in _rows(reduced, "cartesian-duration")}
    assert rows[1.0]["ok"] and rows[0.5]["ok"]
    assert rows[1.0]["ee_error_max"] < 1e-3  # the paper: below 0.6 mm at T = 1 s
    assert rows[0.5]["ee_error_max"] > 2.0 * rows[1.0]["ee_error_max"]


def test_higher_deformation_weights_raise_tracking_error(reduced: dict[str, Any]) -> None:
    rows = {r["factor"]: r for r in _rows(reduced, "deformation-weights")}
    assert rows[1.0]["ok"] and rows[10.0]["ok"]
    assert rows[10.0]["ee_error_max"] > 3.0 * rows[1.0]["ee_error_max"]
    assert rows[10.0]["k1"] > rows[1.0]["k1"]


def test_higher_order_law_has_higher_peaks(reduced: dict[str, Any]) -> None:
    rows = {r["order"]: r for r in _rows(reduced, "interpolation-order")}
    assert rows[7]["peak_qd_ref"] > 1.2 * rows[3]["peak_qd_ref"]
    assert rows[7]["peak_qdd_ref"] > 1.2 * rows[3]["peak_qdd_ref"]
    # the smoother law leaves less residual vibration (no acceleration step at t = 0, T)
    assert rows[7]["residual_rms_u1"] < rows[3]["residual_rms_u1"]


def test_diverged_run_is_recorded_not_raised(tmp_path: pathlib.Path) -> None:
    _ensure_fmu()
    s = make_settings({"scenario": "joint", "duration": 0.3, "elastic_bound": 1e-4,
                       "frozen_check": False})
    (rec,), stats = run_specs([RunSpec("tiny-bound", s, {"config": "fixed"})], tmp_path,
                              jobs=1, progress=False)
    assert stats.computed == 1
    assert rec.status == "failed" and rec.failure == "diverged" and rec.t_end < 0.3
    assert math.isnan(rec.value("k1")) and not math.isnan(rec.merit["k1"])
    assert rec.signals["t"].size == round(rec.t_end / 1e-3) + 1


def test_cache_returns_the_same_result_without_recomputing(tmp_path: pathlib.Path) -> None:
    _ensure_fmu()
    a = make_settings({"scenario": "joint", "duration": 0.2, "frozen_check": False})
    b = a.replace(Hc=2)
    specs = [RunSpec("a", a), RunSpec("b", b)]
    t0 = time.perf_counter()
    first, st1 = run_specs(specs, tmp_path, jobs=2, progress=False)
    t_first = time.perf_counter() - t0
    assert (st1.computed, st1.cached) == (2, 0) and not any(r.cached for r in first)
    t0 = time.perf_counter()
    again, st2 = run_specs(specs, tmp_path, jobs=2, progress=False)
    t_again = time.perf_counter() - t0
    assert (st2.computed, st2.cached) == (0, 2) and all(r.cached for r in again)
    assert t_again < 0.5 * t_first
    for x, y in zip(first, again, strict=True):
        assert x.merit == y.merit and x.status == y.status
        assert (x.signals["tau1"] == y.signals["tau1"]).all()
    # one changed setting: only that run is computed
    c = a.replace(Hc=3)
    _, st3 = run_specs([RunSpec("a", a), RunSpec("c", c)], tmp_path, jobs=2, progress=False)
    assert (st3.computed, st3.cached) == (1, 1)


def test_spillover_paper_design_diverges_on_the_refined_plant(reduced: dict[str, Any]) -> None:
    """The paper's design completes the joint test on its own 1,2,2,1 plant and not on the
    2,2,2,2 plant, whose frozen loop is unstable (spectral radius > 1.5)."""
    rows = {r["plant"]: r for r in _rows(reduced, "spillover")}
    assert rows["1,2,2,1"]["ok"] and rows["1,2,2,1"]["frozen_rho"] < 1.01
    assert not rows["2,2,2,2"]["ok"] and rows["2,2,2,2"]["frozen_rho"] > 1.5


def test_realtime_rows_margin_and_delay_outcome(reduced: dict[str, Any]) -> None:
    """One row per design x delay x compensation of the reduced grid; the paper design's
    margin column is :func:`pycontroller.margins.delay_margin` of an independently built
    controller (to its 1 % of Ts bisection: exactly the same search); at 0.25 samples, beyond
    that margin, the uncompensated run diverges and its frozen ρ is > 1, the compensated one
    completes."""
    from cosim import control
    from pycontroller import Controller
    from pycontroller.margins import delay_margin

    rows = _rows(reduced, "realtime")
    keys = [(r["design"], r["delay"], r["compensated"]) for r in rows]
    assert sorted(keys) == sorted([("paper", 0.0, False), ("paper", 0.25, False),
                                   ("paper", 0.25, True)])
    s = make_settings({})
    q = control.design_pose(s)
    m = delay_margin(Controller(control.fixed_design(s), control.controller_settings(s)),
                     control.plant_linear_at(s, q))
    by = {(r["delay"], r["compensated"]): r for r in rows}
    assert 0.0 < m.samples < 0.25
    assert by[0.0, False]["margin"] == pytest.approx(m.samples, abs=1e-12)
    assert by[0.0, False]["ok"]
    assert not by[0.25, False]["ok"] and by[0.25, False]["frozen_rho"] > 1.0
    assert by[0.25, True]["ok"] and by[0.25, True]["margin_low"] < 0.25 < by[0.25, True]["margin"]
