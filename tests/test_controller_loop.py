"""Closed loop on the real linearization (no FMU): tracking, offset-free, lookahead."""

from __future__ import annotations

import numpy as np
import pytest

from fmu_build.model.layout import DEFAULT_LAYOUT as LAYOUT
from pycontroller import Controller, ControllerSettings, DisturbanceSettings, MpcSettings
from pycontroller.closed_loop import closed_loop_matrix, spectral_radius
from pycontroller.linear_loop import run_linear_loop
from pycontroller.linear_model import LinearModel, output_slices, plant_model
from pycontroller.prediction import DiscreteModel, discretize

STEP = np.deg2rad([5.0, 3.0])
RATE = np.array([0.5, 0.3])  # ramp slopes [rad/s]
Q_Y = output_slices(LAYOUT)[1]  # the crank angles in y


@pytest.fixture(scope="module")
def home() -> LinearModel:
    return plant_model()


@pytest.fixture(scope="module")
def plant(home: LinearModel) -> DiscreteModel:
    return discretize(home)


def _step(plant: DiscreteModel):
    def s(k: int) -> np.ndarray:
        out = plant.y_e.copy()
        out[Q_Y] += STEP * (k >= 10)
        return out
    return s


def _ramp(plant: DiscreteModel):
    def s(k: int) -> np.ndarray:
        out = plant.y_e.copy()
        out[Q_Y] += RATE * max(k - 10, 0) * plant.Ts
        return out
    return s


def _offset(rec) -> np.ndarray:
    """Mean tracking error of z over the last 0.5 s (averages out the residual 38 Hz ring)."""
    return (rec.y - rec.setpoint)[-500:].mean(axis=0)


def test_step_zero_steady_state_error_with_input_disturbance(home, plant) -> None:
    d = np.array([0.05, -0.03])  # constant torque offsets the controller does not know [N m]
    on = run_linear_loop(Controller(home, ControllerSettings()), plant, _step(plant), 2500,
                         input_disturbance=d)
    off = run_linear_loop(Controller(home, ControllerSettings(
        disturbance=DisturbanceSettings(enabled=False))), plant, _step(plant), 2500,
        input_disturbance=d)
    e_on, e_off = _offset(on), _offset(off)
    # without the disturbance model the torque offset leaves a visible joint offset ...
    assert np.all(np.abs(e_off[Q_Y]) > 5e-5)
    # ... with it the offset vanishes (residual ~1e-8 rad: the nominal-torque penalty w_tau)
    assert np.all(np.abs(e_on) < 1e-6), e_on
    # and the applied torque cancels the offsets
    np.testing.assert_allclose(on.tau[-500:].mean(axis=0), -d, atol=1e-4)


def test_step_tracking_no_disturbance(home, plant) -> None:
    rec = run_linear_loop(Controller(home, ControllerSettings()), plant, _step(plant), 2000)
    e = rec.y - rec.setpoint
    assert np.all(np.abs(_offset(rec)) < 1e-6)
    # settled (measured: 0.9% / 0.5% of the step after 0.6 s; 0.14% / 0.07% after 1 s)
    assert np.all(np.abs(e[600:, 2:]) < 0.015 * STEP)
    assert np.all(np.abs(e[1000:, 2:]) < 0.003 * STEP)


def test_ramp_zero_steady_state_error_and_lookahead_reduces_delay(home, plant) -> None:
    with_la = run_linear_loop(Controller(home, ControllerSettings()), plant, _ramp(plant), 1500)
    without = run_linear_loop(Controller(home, ControllerSettings(
        mpc=MpcSettings(lookahead=False))), plant, _ramp(plant), 1500)
    e_la, e_no = _offset(with_la), _offset(without)
    assert np.all(np.abs(e_la) < 1e-6), e_la
    # without lookahead the joints lag the ramp: delay = -error / slope, in samples
    delay_no = -e_no[Q_Y] / RATE / plant.Ts
    delay_la = -e_la[Q_Y] / RATE / plant.Ts
    assert np.all(delay_no > 1.0), delay_no
    assert np.all(np.abs(delay_la) < 0.01 * delay_no)


def test_closed_loop_linear_analysis_matches_simulation(home, plant) -> None:
    """The linear closed-loop matrix reproduces a simulated regulation transient, and the
    loop designed at home is stable at home (spectral radius < 1)."""
    ctrl = Controller(home, ControllerSettings())
    M = closed_loop_matrix(ctrl)
    rho = spectral_radius(M)
    assert rho < 1.0
    x0 = plant.x_e.copy()
    x0[LAYOUT.gauge_x[0]] = 1e-3  # deform u1
    rec = run_linear_loop(ctrl, plant, lambda k: plant.y_e, 60, x0=x0)
    # loop state s(k) = [x(k) - x_e; xa(k-1|k-1); w(k-1)]; the first step has no predict,
    # so start the comparison from k = 1.
    na, n = ctrl.observer.model.n_aug, plant.n_states
    ctrl2 = Controller(home, ControllerSettings())
    run_linear_loop(ctrl2, plant, lambda k: plant.y_e, 1, x0=x0)
    s = np.concatenate([rec.x[1] - plant.x_e, ctrl2.observer.x_dev.copy(), rec.tau[0]])
    for k in range(1, 59):
        s = M @ s
        np.testing.assert_allclose(s[:n], rec.x[k + 1] - plant.x_e, atol=1e-12 + 1e-8 *
                                   np.abs(rec.x[k + 1] - plant.x_e).max())
        np.testing.assert_allclose(s[n + na:], rec.tau[k], atol=1e-10)


def test_matlab_weight_convention_tracks_tighter_than_unsquared(home, plant) -> None:
    """Squared weights (Q/R ratio 9e8 instead of 3e4) track the joint ramps more tightly:
    measured k1 = 7.3 mrad vs 13.3 mrad on the linear model (the known ~2x lag of unsquared
    weights, docs/controller.md)."""
    from pycontroller.linear_loop import joint_ramp_setpoint

    sp = joint_ramp_setpoint(plant.y_e, np.deg2rad([45.0, 30.0]), 0.5)
    k1 = {}
    for conv in ("matlab", "unsquared"):
        rec = run_linear_loop(Controller(home, ControllerSettings(
            mpc=MpcSettings(weight_convention=conv))), plant, sp, 700)
        k1[conv] = np.linalg.norm((rec.y - rec.setpoint)[:, 2:], axis=1).max()
    assert k1["unsquared"] > 1.5 * k1["matlab"], k1


def test_time_varying_observer_and_measured_reference_options(home, plant) -> None:
    s = ControllerSettings(observer_time_varying=True,
                           mpc=MpcSettings(reference_from="measurement", T_ref=5e-3))
    rec = run_linear_loop(Controller(home, s), plant, _step(plant), 1500,
                          measurement_noise_std=np.full(4, 1e-5))
    e = rec.y - rec.setpoint
    assert np.all(np.abs(e[-300:, 2:].mean(axis=0)) < 1e-5)
    assert np.all(np.isfinite(rec.tau))
