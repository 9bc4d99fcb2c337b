"""Kalman observer on filterpy: convergence, time convention, gain, model swap."""

from __future__ import annotations

import numpy as np
import pytest

from pycontroller import Controller, ControllerSettings
from pycontroller.disturbance import AugmentedModel, DisturbanceSettings, augment
from pycontroller.linear_loop import run_linear_loop
from pycontroller.linear_model import LinearModel, plant_model
from pycontroller.observer import KalmanObserver, NoiseSettings, steady_state_gain
from pycontroller.prediction import DiscreteModel, discretize

VEL_SCALE = np.r_[np.full(20, 10.0), np.ones(20)]  # compare rates [1/s] and positions alike


@pytest.fixture(scope="module")
def home() -> LinearModel:
    return plant_model()


@pytest.fixture(scope="module")
def plant(home: LinearModel) -> DiscreteModel:
    return discretize(home)


@pytest.fixture(scope="module")
def model(plant: DiscreteModel) -> AugmentedModel:
    return augment(plant, DisturbanceSettings())


def _wrong_start(plant: DiscreteModel) -> np.ndarray:
    x = plant.x_e.copy()
    x[38:40] += [0.01, -0.01]   # q off by 10 mrad
    x[20], x[30] = 2e-3, 1e-3   # deformations u1, u11
    x[0], x[18] = 0.5, 0.1      # rates
    return x


def _open_loop(obs: KalmanObserver, plant: DiscreteModel, x: np.ndarray, n: int) -> np.ndarray:
    """Impulsive torques (paper Fig. 2-like) from the true state x; returns scaled errors."""
    errs = np.empty(n)
    w_prev = None
    for k in range(n):
        w = np.array([0.5, -0.3]) * (100 <= k < 105)
        y = plant.y_e + plant.C @ (x - plant.x_e)
        obs.step(y, w_prev)
        errs[k] = np.linalg.norm((obs.x_abs - x) / VEL_SCALE)
        x = plant.x_e + plant.A @ (x - plant.x_e) + plant.B @ w
        w_prev = w
    return errs


def test_observer_converges_from_wrong_initial_estimate(plant, model) -> None:
    obs = KalmanObserver(model)
    x0 = _wrong_start(plant)
    errs = _open_loop(obs, plant, x0, 6000)
    e0 = np.linalg.norm((plant.x_e - x0) / VEL_SCALE)
    # measured: 11% of the initial error after 0.5 s, 0.04% after 6 s (the first correction
    # kicks the rates up; the slowest observer pole is the weakly visible 38 Hz mode,
    # |lambda| = 0.99934, time constant 1.5 s)
    assert errs[500] < 0.25 * e0
    assert errs[-1] < 2e-3 * e0
    assert errs[-1] < 0.01 * errs[500]
    rho = np.max(np.abs(np.linalg.eigvals(model.A - obs.kf.K @ model.C @ model.A)))
    assert rho < 1.0


def test_steady_state_update_is_the_current_estimator(plant, model) -> None:
    """filterpy's predict/update_steadystate = xp = A x + B u, x = xp + K (y - y_e - C xp)."""
    K, _ = steady_state_gain(model, NoiseSettings())
    obs = KalmanObserver(model, gain=(K, steady_state_gain(model, NoiseSettings())[1]))
    rng = np.random.default_rng(0)
    xa = np.zeros(model.n_aug)
    y0 = plant.y_e + 1e-3 * rng.standard_normal(4)
    obs.step(y0, None)  # first call: update only
    xa = xa + K @ (y0 - plant.y_e - model.C @ xa)
    np.testing.assert_allclose(obs.x_dev, xa, atol=1e-12)
    for _ in range(20):
        u = rng.standard_normal(2)
        y = plant.y_e + 1e-3 * rng.standard_normal(4)
        obs.step(y, u)
        xp = model.A @ xa + model.B @ u
        xa = xp + K @ (y - plant.y_e - model.C @ xp)
        np.testing.assert_allclose(obs.x_dev, xa, rtol=1e-10, atol=1e-12)


def test_time_varying_filter_gain_converges_to_riccati_gain(plant, model) -> None:
    obs_ss = KalmanObserver(model)
    obs_tv = KalmanObserver(model, time_varying=True)
    obs_tv.reset(P0=3.0 * obs_ss._P_ss)
    _open_loop(obs_tv, plant, _wrong_start(plant), 6000)
    K_ss, K_tv = obs_ss.kf.K, obs_tv.kf.K
    assert np.linalg.norm(K_tv - K_ss) < 1e-3 * np.linalg.norm(K_ss)


def test_model_swap_keeps_the_absolute_estimate(home, plant) -> None:
    """Swapping to a linearization at another pose must not move the estimate: same absolute
    x_hat, same disturbance estimates; the loop keeps running without a torque jump."""
    ctrl = Controller(home, ControllerSettings())
    target = plant.y_e + np.array([0.0, 0.0, 0.02, 0.01])
    run_linear_loop(ctrl, plant, lambda k: target, 300, input_disturbance=[0.02, 0.0])
    other = ctrl.design_for(plant_model(q_e=home.q_e + np.array([0.02, 0.01])))
    x_before = ctrl.x_hat.copy()
    d_before = ctrl.disturbance_estimate
    ctrl.use_design(other)
    np.testing.assert_allclose(ctrl.x_hat, x_before, atol=1e-15)
    np.testing.assert_allclose(ctrl.disturbance_estimate, d_before, atol=1e-15)
    # deviations are now taken from the new x_e: q part of x_dev = q_hat - q_e_new
    np.testing.assert_allclose(ctrl.observer.x_dev[38:40],
                               x_before[38:40] - other.linear.q_e, atol=1e-15)
    with pytest.raises(ValueError):
        ctrl.observer.set_model(augment(plant, DisturbanceSettings(enabled=False)))
    np.testing.assert_allclose(ctrl.x_hat, x_before, atol=1e-15)  # a refused swap changes nothing
    assert ctrl.observer.model is other.model
