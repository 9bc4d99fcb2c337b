"""Sensors as on hardware (cosim.sensors): the encoder's counts, the ADC's codes, ranges and
saturation, the anti-alias filter against its closed form, and a run's measured columns."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.master import run
from cosim.scenarios import build
from cosim.sensors import AntiAliasFilter, adc_reading, encoder_reading
from cosim.settings import DEFAULT_FMU, SettingsError, make_settings


def test_encoder_counts_edges_from_its_zero() -> None:
    """An angle between two edges reads the lower one, on both sides of the zero; a sweep of
    one revolution passes exactly ``counts`` readings; 0 counts is the ideal sensor."""
    counts, q0 = 4096, 0.7
    step = 2 * math.pi / counts
    q = q0 + np.array([0.3, 1.0 + 1e-9, 5.999, -0.3, -2.5]) * step
    np.testing.assert_allclose((encoder_reading(q, q0, counts) - q0) / step,
                               [0, 1, 5, -1, -3], atol=1e-9)
    sweep = q0 + np.linspace(0.0, 2 * math.pi, 200_001)[:-1]
    readings = np.round((encoder_reading(sweep, q0, counts) - q0) / step)
    assert np.unique(readings).size == counts
    assert np.all(encoder_reading(sweep, q0, counts) <= sweep + 1e-12)
    np.testing.assert_array_equal(encoder_reading(q, q0, 0), q)


def test_adc_codes_rounding_and_saturation() -> None:
    """4 bits over +-1: steps of 1/8, the nearest code, 16 codes from -1 to 7/8, saturated
    beyond the range; 0 bits is the ideal channel."""
    v = np.array([0.06, 0.07, -0.07, 0.874, 5.0, -5.0, -1.0])
    np.testing.assert_array_equal(adc_reading(v, 4, 1.0),
                                  [0.0, 0.125, -0.125, 0.875, 0.875, -1.0, -1.0])
    assert np.unique(adc_reading(np.linspace(-3, 3, 10_001), 4, 1.0)).size == 16
    np.testing.assert_array_equal(adc_reading(v, 0, 1.0), v)


def test_anti_alias_filter_exact_for_a_ramp() -> None:
    """``T dz/dt = v - z`` with ``v = t`` from ``z = 0``: ``z = t - T (1 - exp(-t/T))`` at
    every sample to 1e-12 (the ramp is linear between samples: the integration is exact)."""
    Ts, fc = 1e-3, 50.0
    T = 1 / (2 * math.pi * fc)
    filt = AntiAliasFilter(fc, Ts)
    t = np.arange(200) * Ts
    z = np.array([filt.step(np.array([tk]))[0] for tk in t])
    np.testing.assert_allclose(z, t - T * (1 - np.exp(-t / T)), rtol=0, atol=1e-12)


@pytest.fixture(scope="module")
def fmu() -> str:
    """The FMU in dist/ (built here if missing, ~1 min)."""
    if not DEFAULT_FMU.is_file():
        from fmu_build.package.build import build as build_fmu

        build_fmu((1, 2, 2, 1), DEFAULT_FMU.parent, DEFAULT_FMU.parent.parent / "build")
    return str(DEFAULT_FMU)


def test_run_measures_through_the_sensors(fmu: str) -> None:
    """The observer sees the encoder's counted angle and the ADC's codes of gauge + offset;
    the true state beside it is the FMU's."""
    s = make_settings({"fmu": fmu, "scenario": "observer", "duration": 0.04,
                       "encoder_counts": 2 ** 12, "gauge_adc_bits": 8, "gauge_range": 0.01,
                       "gauge_offset": 1e-3, "frozen_check": False})
    res = run(s)
    assert res.ok, res.message
    d = res.signals()
    q0 = build(s).q_start
    step_q, step_u = 2 * math.pi / 2 ** 12, 0.02 / 2 ** 8
    for j, name in enumerate(("q1", "q2")):
        counted = (d[f"meas_{name}"] - q0[j]) / step_q
        np.testing.assert_allclose(counted, np.round(counted), atol=1e-6)
        lag = d[f"true_{name}"] - d[f"meas_{name}"]
        assert np.all((lag >= -1e-12) & (lag < step_q))
        assert np.ptp(counted) >= 1  # the impulses move the cranks by counts
    for name in ("u1", "u18"):
        codes = d[f"meas_{name}"] / step_u
        np.testing.assert_allclose(codes, np.round(codes), atol=1e-9)
        assert np.max(np.abs(d[f"meas_{name}"] - d[f"true_{name}"] - 1e-3)) <= step_u / 2 + 1e-12
    with pytest.raises(SettingsError):
        make_settings({"gauge_adc_bits": 33}, check_fmu=False)


def test_drives_apply_the_dac_torque(fmu: str) -> None:
    """With a 4-bit torque DAC over +-1 N m the 0.3 N m impulses act as 0.25 N m (the
    commanded column keeps 0.3), and the FMU's state is that of an instance stepped with the
    DAC's torque, bit for bit; in closed loop every applied torque is a code within half a
    step of the command."""
    from cosim.fmu_plant import FmuPlant
    from cosim.recorder import state_labels

    s = make_settings({"fmu": fmu, "scenario": "observer", "duration": 0.04, "impulse": 0.3,
                       "torque_dac_bits": 4, "torque_range": 1.0, "frozen_check": False})
    res = run(s)
    assert res.ok, res.message
    d = res.signals()
    assert np.max(d["tau1"]) == 0.3 and np.max(d["tau1_applied"]) == 0.25
    assert np.min(d["tau2_applied"]) == -0.25
    plant = FmuPlant(s.fmu, build(s).q_start, Ts=s.Ts)
    try:
        x = [plant.read()[2].copy()]
        for w in zip(d["tau1_applied"][:-1], d["tau2_applied"][:-1], strict=True):
            plant.step((float(w[0]), float(w[1])))
            x.append(plant.read()[2].copy())
    finally:
        plant.close()
    true = np.column_stack([d[f"true_{c}"] for c in state_labels(res.layout)])
    np.testing.assert_array_equal(true, np.array(x))

    closed = run(make_settings({"fmu": fmu, "duration": 0.05, "torque_dac_bits": 6,
                                "torque_range": 2.0, "frozen_check": False}))
    assert closed.ok, closed.message
    c = closed.signals()
    step = 4.0 / 2 ** 6
    for j in ("tau1", "tau2"):
        codes = c[f"{j}_applied"] / step
        np.testing.assert_array_equal(codes, np.round(codes))
        assert np.max(np.abs(c[f"{j}_applied"] - c[j])) <= step / 2
        assert np.any(c[f"{j}_applied"] != c[j])
