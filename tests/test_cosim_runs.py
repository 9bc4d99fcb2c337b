"""Closed-loop co-simulations on the FMU: figure-of-merit bounds, broken controller and plant,
failures, outputs. Bounds and their reasons: docs/cosim.md ("Test bounds")."""

from __future__ import annotations

import json
import math
import pathlib
import time
from typing import Any

import numpy as np
import pytest

from cosim.master import RunResult, run
from cosim.outputs import read_csv, write_run
from cosim.recorder import column_groups
from cosim.settings import DEFAULT_FMU, make_settings

#: Bounds of the closed-loop tests with the paper's tuning (docs/cosim.md, "Test bounds").
#: Measured (nominal plant, 1 ms): joint k1 7.3, k2 0.93 mrad, peak |u1| 12.4, |u18| 11.3 mrad,
#: residual RMS 3.2 / 4.0 mrad, end effector 3.9 mm; cartesian 0.60 mm, path 0.48 mm, k1 0.77
#: mrad, peaks 1.4 / 2.4 mrad, residual 0.59 / 0.19 mrad.
JOINT_BOUNDS = {"k1": 10e-3, "k2": 2e-3, "peak_u1": 20e-3, "peak_u18": 20e-3,
                "residual_rms_u1": 6e-3, "residual_rms_u18": 6e-3, "ee_error_max": 6e-3}
CARTESIAN_BOUNDS = {"ee_error_max": 1.0e-3, "path_error_max": 0.8e-3, "k1": 1.5e-3,
                    "peak_u1": 4e-3, "peak_u18": 4e-3, "residual_rms_u1": 1e-3,
                    "residual_rms_u18": 1e-3}
#: Observer at home after the impulses: q within 0.5 mrad over 1 s; in the first 0.1 s (the
#: mechanism still near the linearization pose) q within 50 urad and u8 within 15 % of its peak.
OBSERVER_BOUNDS = {"est_q1_error_max": 0.5e-3, "est_q2_error_max": 0.5e-3,
                   "est_q_error_max_early": 50e-6, "est_u8_error_rel_early": 0.15}


def violations(res: RunResult, bounds: dict[str, float]) -> list[str]:
    """Bounds missed by ``res`` (a failed run misses all of them)."""
    if not res.ok:
        return [f"run failed: {res.message}"]
    out = []
    for k, b in bounds.items():
        v = res.merit[k]
        if not (math.isfinite(v) and v <= b):
            out.append(f"{k} = {v:.4g} > {b:.4g}")
    return out


@pytest.fixture(scope="module")
def fmu() -> str:
    """The FMU in dist/ (built here if missing, ~1 min)."""
    if not DEFAULT_FMU.is_file():
        from fmu_build.package.build import build

        build((1, 2, 2, 1), DEFAULT_FMU.parent, DEFAULT_FMU.parent.parent / "build")
    return str(DEFAULT_FMU)


_CACHE: dict[str, RunResult] = {}


def _run(fmu: str, **values: Any) -> RunResult:
    key = json.dumps(values, sort_keys=True)
    if key not in _CACHE:
        _CACHE[key] = run(make_settings({**values, "fmu": fmu, "frozen_check": False}))
    return _CACHE[key]


def test_recorded_states_follow_the_state_layout() -> None:
    """The state and measurement columns are named from the plant's StateLayout, for any mesh:
    the label at each index of x is the part of x the layout puts there."""
    from cosim.recorder import Recorder, state_labels
    from fmu_build.model.layout import layout_for

    for lay in (layout_for((1, 2, 2, 1)), layout_for((2, 3, 3, 2))):
        labels = state_labels(lay)
        assert len(labels) == lay.n_x
        x = np.arange(lay.n_x, dtype=float)
        for i, j in enumerate(x[lay.u].astype(int)):
            assert labels[j] == f"u{i + 1}" and labels[int(x[lay.ud][i])] == f"ud{i + 1}"
        assert [labels[i] for i in range(lay.q.start, lay.q.stop)] == ["q1", "q2"]
        assert [labels[i] for i in lay.gauge_x] == list(lay.gauge_names)
        rec = Recorder(3, lay)
        assert rec.groups["measured"] == [f"meas_{n}" for n in lay.output_names]
        assert len(rec.groups["true_state"]) == len(rec.groups["estimate"]) == lay.n_x


def test_joint_meets_bounds(fmu: str) -> None:
    res = _run(fmu, scenario="joint")
    assert violations(res, JOINT_BOUNDS) == []
    assert res.data.shape[0] == 1001 and res.merit["latency_median"] < 1e-3


def test_lookahead_lowers_k1(fmu: str) -> None:
    """Paper 5.1, Fig. 10: without lookahead the response lags (k1 grows; measured 12.5 vs 7.3
    mrad); the margin 1.3x is well above run-to-run noise (deterministic runs)."""
    with_la = _run(fmu, scenario="joint")
    without = _run(fmu, scenario="joint", lookahead=False)
    assert without.ok
    assert without.merit["k1"] > 1.3 * with_la.merit["k1"]


def test_cartesian_meets_bounds(fmu: str) -> None:
    res = _run(fmu, scenario="cartesian")
    assert violations(res, CARTESIAN_BOUNDS) == []
    assert res.data.shape[0] == 1201


def test_observer_tracks_the_fmu(fmu: str) -> None:
    res = _run(fmu, scenario="observer")
    assert violations(res, OBSERVER_BOUNDS) == []
    # open loop: the torques are the impulses, whatever the MPC would do
    d = res.signals()
    assert np.all(d["tau1"][:10] == 0.5) and np.all(d["tau1"][10:] == 0)


def test_broken_observer_misses_bounds(fmu: str) -> None:
    """Observer built at a pose 30 deg away from the plant's: its model is wrong."""
    res = _run(fmu, scenario="observer", design_dq1_deg=30.0)
    assert violations(res, OBSERVER_BOUNDS) != []


@pytest.mark.parametrize(("scenario", "broken"), [
    ("joint", {"w_q1": 0.0, "w_q2": 0.0}),             # controller ignores the joints
    ("joint", {"w_u1": 0.0, "w_u18": 0.0}),            # controller ignores the vibration
    ("joint", {"plant_E_scale": 0.5}),                 # plant twice as compliant
    ("cartesian", {"w_q1": 0.0, "w_q2": 0.0}),
    ("cartesian", {"plant_E_scale": 0.5}),
])
def test_broken_controller_or_plant_misses_bounds(fmu: str, scenario: str,
                                                  broken: dict[str, float]) -> None:
    bounds = JOINT_BOUNDS if scenario == "joint" else CARTESIAN_BOUNDS
    res = _run(fmu, scenario=scenario, **broken)
    assert violations(res, bounds) != []


def test_plant_parameters_reach_the_fmu(fmu: str) -> None:
    """E and m +20 % on the FMU instance (controller nominal): the run changes, stays stable
    (paper 5.4) and the JSON says what was set."""
    nominal = _run(fmu, scenario="joint")
    res = _run(fmu, scenario="joint", plant_E_scale=1.2, plant_m_scale=1.2)
    assert res.ok
    assert res.meta["plant_parameters"] == pytest.approx({"E": 240e9, "m": 0.282 * 1.2})
    assert abs(res.merit["k2"] - nominal.merit["k2"]) > 0.1 * nominal.merit["k2"]


@pytest.mark.slow
def test_divergence_stops_with_message_and_partial_record(fmu: str,
                                                          tmp_path: pathlib.Path) -> None:
    """A move beyond the fixed design's stable range (home + (70, 50) deg; frozen-loop spectral
    radius 1.014) diverges: the run stops with a clear message, the record is kept."""
    res = run(make_settings({"scenario": "joint", "dq1_deg": 70, "dq2_deg": 50,
                             "fmu": fmu, "frozen_check": False}))
    # Either the master's divergence bound trips first, or the FMU refuses the step because the
    # deformation left the model's range of validity (fmi2Discard): both are a divergence.
    assert res.status == "failed" and res.failure in ("diverged", "fmu"), res.failure
    marker = "diverged at t =" if res.failure == "diverged" else "outside the model's validity"
    assert marker in res.message, res.message
    rows = res.data.shape[0]
    assert 100 < rows < 1001
    files = write_run(res, tmp_path, plots=True)
    doc = json.loads(files["json"].read_text())
    assert doc["status"] == "failed" and marker in doc["message"]
    d = read_csv(files["csv"])
    assert d["t"].size == rows and d["t"][-1] == pytest.approx((rows - 1) * 1e-3)


@pytest.mark.slow
def test_scheduled_design_keeps_the_wide_move_stable(fmu: str) -> None:
    """Designs along the path (nearest to the estimated pose) stabilize the same move."""
    res = run(make_settings({"scenario": "joint", "dq1_deg": 70, "dq2_deg": 50,
                             "schedule": "path", "fmu": fmu, "frozen_check": False}))
    assert res.ok, res.message
    assert res.meta["design_swaps"] >= 10
    assert res.merit["k2"] < 2e-3


def test_fmu_discard_stops_the_run(fmu: str) -> None:
    """A torque 2e4 times the test's makes the FMU's integrator give up (fmi2Discard; an FMU
    that returned non-finite outputs instead would be caught as well)."""
    res = run(make_settings({"scenario": "observer", "impulse": 1e4, "duration": 0.05,
                             "elastic_bound": 1e9, "observer_bound": 1e9, "fmu": fmu}))
    assert res.status == "failed" and res.failure == "fmu"
    assert any(m in res.message for m in ("fmi2Discard", "fmi2Error", "not finite"))
    assert 1 <= res.data.shape[0] < 51


@pytest.mark.slow
def test_outputs_hold_every_signal(fmu: str, tmp_path: pathlib.Path) -> None:
    res = _run(fmu, scenario="cartesian")
    files = write_run(res, tmp_path, "cart")
    d = read_csv(files["csv"])
    header = files["csv"].read_text().splitlines()[0].split(",")
    assert header[0] == "t"
    expected = [c for g in column_groups().values() for c in g]
    assert header == expected
    assert d["t"].size == 1201
    for g in ("reference", "measured", "end_effector", "torque", "true_state", "estimate"):
        for c in column_groups()[g]:
            assert np.all(np.isfinite(d[c])), c
    # the CSV round-trips the recorded values and the true state matches the FMU outputs
    assert np.allclose(d["true_q1"], res.signals()["true_q1"], rtol=1e-9, atol=1e-12)
    assert np.allclose(d["meas_u1"], d["true_u1"])  # no measurement noise by default
    doc = json.loads(files["json"].read_text())
    assert doc["status"] == "ok" and doc["settings"]["scenario"] == "cartesian"
    assert doc["figures_of_merit"]["ee_error_max"] == pytest.approx(res.merit["ee_error_max"])
    for k in ("numpy", "fmpy", "osqp", "python"):
        assert k in doc["meta"]["versions"]
    assert len(doc["meta"]["fmu"]["sha256"]) == 64
    pngs = [f for f in files.values() if f.suffix == ".png"]
    assert len(pngs) == 4 and all(p.stat().st_size > 10_000 for p in pngs)


def test_measurement_noise_and_torque_noise_are_applied(fmu: str) -> None:
    res = _run(fmu, scenario="joint", duration=0.3, meas_noise_std=1e-4, torque_noise=True,
               seed=5)
    d = res.signals()
    dm = d["meas_q1"] - d["true_q1"]
    assert np.std(dm) == pytest.approx(1e-4, rel=0.2)  # 300 samples: rel. s.e. ~4 %
    dt = d["tau1_applied"] - d["tau1"]
    assert np.std(dt) == pytest.approx(math.sqrt(1e-4 / 1e-3), rel=0.2)


def test_realtime_mode_paces_the_loop(fmu: str) -> None:
    s = make_settings({"scenario": "joint", "duration": 0.2, "realtime": True, "fmu": fmu,
                       "frozen_check": False})
    t0 = time.perf_counter()
    res = run(s)
    assert res.ok
    assert res.meta["loop_seconds"] >= 0.2 * 0.999  # never faster than the wall clock
    assert time.perf_counter() - t0 >= 0.2
    assert 0 <= res.meta["deadline_misses"] <= 200


@pytest.mark.slow
def test_schedule_hook_swaps_designs_where_expected(fmu: str) -> None:
    """A custom schedule through ``run(..., schedule=)``: two designs (start and end pose),
    chosen by the set-point; the swap happens where q_D passes the midpoint (t = 0.25 s)."""
    from cosim.control import controller_settings, design_at
    from fmu_build.model.plant import home_q
    from pycontroller.scheduling import ModelScheduler, PoseTable

    s = make_settings({"scenario": "joint", "duration": 0.6, "fmu": fmu,
                       "frozen_check": False})
    q0 = home_q()
    q1 = q0 + np.deg2rad([45.0, 30.0])
    cs = controller_settings(s)
    table = PoseTable.build(np.array([q0, q1]), lambda q: design_at(q, cs))
    sched = ModelScheduler(table, "nearest", "reference")
    res = run(s, schedule=sched)
    assert res.ok and sched.swaps == 2  # the initial pick and one swap
    d = res.signals()
    idx = d["design_index"]
    k_swap = int(np.argmax(idx == 1))
    assert np.all(idx[:k_swap] == 0) and np.all(idx[k_swap:] == 1)
    assert d["t"][k_swap] == pytest.approx(0.25, abs=1.5e-3)


def test_observer_divergence_is_reported(fmu: str) -> None:
    """E x 0.5: the loop oscillates at the sampling rate; the estimate leaves the measurement
    by more than ``observer_bound`` within a few ms and the run says so."""
    res = _run(fmu, scenario="joint", plant_E_scale=0.5)
    assert res.failure == "observer" and "observer diverged at t =" in res.message
    assert res.data.shape[0] < 50


def test_controller_exception_and_solver_failures_stop_the_run(
        fmu: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Fault injection in the controller facade: an exception, then persistent fallbacks."""
    import pycontroller

    s = make_settings({"scenario": "joint", "duration": 0.2, "fmu": fmu,
                       "frozen_check": False})
    real_step = pycontroller.Controller.step
    calls = {"n": 0}

    def raising(self, y, ref, tau_prev):
        calls["n"] += 1
        if calls["n"] > 30:
            raise np.linalg.LinAlgError("injected")
        return real_step(self, y, ref, tau_prev)

    monkeypatch.setattr(pycontroller.Controller, "step", raising)
    res = run(s)
    assert res.failure == "controller" and "injected" in res.message
    assert res.data.shape[0] == 31  # the failing row is recorded (torques NaN there)
    assert np.isnan(res.signals()["tau1"][-1]) and np.isfinite(res.signals()["tau1"][-2])

    def failing(self, y, ref, tau_prev):
        tau, info = real_step(self, y, ref, tau_prev)
        info.status, info.ok = "fallback:injected", False
        return tau, info

    monkeypatch.setattr(pycontroller.Controller, "step", failing)
    res = run(s)
    assert res.failure == "solver" and "10 steps in a row" in res.message
    assert res.data.shape[0] == 10


@pytest.mark.slow
def test_cli_run_writes_files_and_prints_the_summary(fmu: str, tmp_path: pathlib.Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    from cosim.cli import main

    cfg = tmp_path / "c.toml"
    cfg.write_text('duration = 0.05\n[controller]\nHp = 12\nHc = 4\n')
    code = main(["run", "joint", "--config", str(cfg), "--set", "Hc=3", "--set", f"fmu={fmu}",
                 "--out", str(tmp_path / "o"), "--quiet"])
    assert code == 0
    out = capsys.readouterr().out
    assert "== joint  [ok]" in out and "k1 =" in out and "real-time factor" in out
    doc = json.loads((tmp_path / "o" / "joint.json").read_text())
    assert (doc["settings"]["Hp"], doc["settings"]["Hc"]) == (12, 3)  # --set after --config
    assert read_csv(tmp_path / "o" / "joint.csv")["t"].size == 51
    assert (tmp_path / "o" / "joint_positions.png").is_file()
