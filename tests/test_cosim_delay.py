"""Actuation delay in the co-simulation master, through the real FMU: the torque computed at
``t_k`` acts from ``t_k + d`` (the FMU's step split there), the ``measured`` mode, the record
of the torque as it acted, and the paper's design with and without delay compensation."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from cosim import control
from cosim.fmu_plant import FmuPlant
from cosim.master import RunResult, noise_sequences, run
from cosim.plots import acted_torque
from cosim.recorder import state_labels
from cosim.scenarios import build
from cosim.settings import DEFAULT_FMU, Settings, SettingsError, make_settings

TS = 1e-3


@pytest.fixture(scope="module")
def fmu() -> str:
    """The FMU in dist/ (built here if missing, ~1 min)."""
    if not DEFAULT_FMU.is_file():
        from fmu_build.package.build import build as build_fmu

        build_fmu((1, 2, 2, 1), DEFAULT_FMU.parent, DEFAULT_FMU.parent.parent / "build")
    return str(DEFAULT_FMU)


def _settings(fmu: str, **values: Any) -> Settings:
    return make_settings({"fmu": fmu, "frozen_check": False, **values})


def _impulses(fmu: str, **values: Any) -> tuple[Settings, RunResult]:
    """The observer scenario's impulse torques (steps at 0, 10, 20, 30 ms), 50 ms."""
    s = _settings(fmu, scenario="observer", duration=0.05, **values)
    res = run(s)
    assert res.ok, res.message
    return s, res


def _replay(s: Settings, pieces: list[list[tuple[float, float]]], h: float) -> np.ndarray:
    """The FMU's true state at each sample ``t_k`` (rows, n_x), an independent instance
    stepped open loop in equal steps of ``h`` [s], ``pieces[k]`` the torques of the steps
    of sample k (``Ts / h`` of them)."""
    plant = FmuPlant(s.fmu, build(s).q_start, Ts=h)
    try:
        out = [plant.read()[2].copy()]
        for torques in pieces:
            for w in torques:
                plant.step(w)
            out.append(plant.read()[2].copy())
    finally:
        plant.close()
    return np.array(out)


def _true_states(res: RunResult) -> np.ndarray:
    d = res.signals()
    return np.column_stack([d[f"true_{c}"] for c in state_labels(res.layout)])


def _pairs(a: np.ndarray) -> list[tuple[float, float]]:
    return [(float(x), float(y)) for x, y in a]


@pytest.mark.parametrize("samples", [0.5, 1.5])
def test_torque_acts_from_tk_plus_delay(fmu: str, samples: float) -> None:
    """The record says the command of ``t_k`` acts from ``t_k + d`` (a queue of whole samples
    plus the fraction), and the FMU's state agrees with an independent instance stepped in
    half samples with the torque switched at ``t_k + d``, to 1e-9 of the state's size (the
    same substeps: only the time's last bits differ); switched at ``t_k`` or a sample later
    it differs by far more (negative controls)."""
    s, res = _impulses(fmu, actuation_delay=samples * TS)
    d = res.signals()
    tau = np.column_stack([d["tau1"], d["tau2"]])
    held = np.column_stack([d["tau1_held"], d["tau2_held"]])
    applied = np.column_stack([d["tau1_applied"], d["tau2_applied"]])
    n = int(samples)
    lag = np.vstack([np.zeros((n + 1, 2)), tau])
    np.testing.assert_array_equal(applied, lag[1:tau.shape[0] + 1])  # command k - n
    np.testing.assert_array_equal(held, lag[:tau.shape[0]])  # command k - n - 1
    np.testing.assert_allclose(d["t_switch"] - d["t"], (samples - n) * TS, atol=1e-15)
    np.testing.assert_array_equal(d["actuation_delay"], samples * TS)
    assert np.count_nonzero(np.any(held != applied, axis=1)) == 4  # the four torque steps

    x = _true_states(res)
    K = x.shape[0] - 1
    scale = float(np.max(np.abs(x - x[0])))
    at_switch = _replay(s, [[_pairs(held)[k], _pairs(applied)[k]] for k in range(K)], TS / 2)
    err = float(np.max(np.abs(x - at_switch)))
    assert err <= 1e-9 * scale, (err, scale)
    for wrong in (applied, held):  # the switch at t_k, or at t_k+1
        w = _pairs(wrong)
        other = _replay(s, [[w[k], w[k]] for k in range(K)], TS / 2)
        assert float(np.max(np.abs(x - other))) > 1e-3 * scale


def test_no_delay_steps_whole_samples(fmu: str) -> None:
    """With no delay the command plus the torque noise acts over the whole step: the record
    has the switch at ``t_k`` and the FMU's state is that of an instance stepped once per
    sample with the recorded applied torque, bit for bit."""
    s, res = _impulses(fmu, torque_noise=True, torque_psd=1e-6)
    d = res.signals()
    tau = np.column_stack([d["tau1"], d["tau2"]])
    applied = np.column_stack([d["tau1_applied"], d["tau2_applied"]])
    noise = noise_sequences(s, tau.shape[0], res.layout)[0]
    np.testing.assert_array_equal(applied, tau + noise)
    np.testing.assert_array_equal(d["t_switch"], d["t"])
    np.testing.assert_array_equal(d["actuation_delay"], 0.0)
    x = _true_states(res)
    replay = _replay(s, [[w] for w in _pairs(applied)[:-1]], TS)
    np.testing.assert_array_equal(x, replay)


def test_measured_mode_uses_each_steps_time(fmu: str) -> None:
    """``actuation_delay_measured``: each step's delay is that step's measured controller
    time (at most Ts), the switch at ``t_k`` plus it, the command of ``t_k`` after it."""
    s, res = _impulses(fmu, actuation_delay_measured=True)
    d = res.signals()
    used, t_ctrl = d["actuation_delay"], d["t_controller"]
    np.testing.assert_array_equal(used, np.minimum(t_ctrl, TS))
    assert np.all(used > 0) and np.unique(used).size > 10  # a measurement, per step
    np.testing.assert_array_equal(d["t_switch"], d["t"] + used)
    np.testing.assert_array_equal(d["tau1_applied"], d["tau1"])
    np.testing.assert_array_equal(d["tau1_held"][1:], d["tau1"][:-1])
    assert res.meta["actuation_delay"]["median"] == pytest.approx(float(np.median(used[:-1])),
                                                           rel=1e-12)
    assert res.meta["actuation_delay"]["max"] == float(np.max(used[:-1]))


def test_paper_design_needs_the_compensation(fmu: str) -> None:
    """A quarter-sample delay is beyond the paper's design's delay margin (0.075 samples,
    docs/controller.md): the frozen loop on the delayed plant is unstable and the joint test
    diverges within 0.1 s; the design that includes the delay (``design_delay``) is stable at
    its design pose and runs."""
    base = {"scenario": "joint", "duration": 0.3, "actuation_delay": 0.25 * TS,
            "frozen_check": True}
    plain = run(_settings(fmu, **base))
    compensated = run(_settings(fmu, **base, design_delay=0.25 * TS))
    # (it grows by ~1.4 per sample: the FMU may refuse a step before a sample sees it)
    assert plain.failure in ("diverged", "fmu"), plain.message
    assert plain.data.shape[0] < 100
    assert plain.meta["frozen_rho_end"] > 1.2
    assert compensated.ok, compensated.message
    home = control.design_pose(compensated.settings)  # (the design pose: away from it even
    # the ideal loop's frozen radius exceeds 1 a little, docs/cosim.md)
    assert control.frozen_spectral_radius(plain.settings, home, home) > 1.2
    assert control.frozen_spectral_radius(compensated.settings, home, home) < 1.0
    assert compensated.merit["k1"] < 15e-3  # the ideal loop's 7.3 mrad, a little more


def test_delay_settings_checked() -> None:
    """Negative, too long (more than 10 samples) and the measured mode with a fixed delay
    are refused before anything runs."""
    for bad in ({"actuation_delay": -1e-4}, {"actuation_delay": 11 * TS},
                {"design_delay": 0.02}, {"actuation_delay_measured": True,
                                         "actuation_delay": 1e-4}):
        with pytest.raises(SettingsError):
            make_settings(bad, check_fmu=False)
    make_settings({"actuation_delay": 10 * TS, "design_delay": 10 * TS}, check_fmu=False)


def test_acted_torque_polyline() -> None:
    """The plotted torque holds each step's old value up to its switch, then the new one up
    to the next sample (the last step one period long)."""
    t = np.array([0.0, 1.0, 2.0])
    times, values = acted_torque(t, t + np.array([0.25, 0.0, 0.5]), np.array([0.0, 1.0, 2.0]),
                                 np.array([1.0, 2.0, 3.0]))
    np.testing.assert_array_equal(times, [0, .25, .25, 1, 1, 1, 1, 2, 2, 2.5, 2.5, 3])
    np.testing.assert_array_equal(values, [0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3])
