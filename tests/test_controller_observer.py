"""Kalman observer on filterpy: convergence, time convention, gain, model swap."""

from __future__ import annotations

import numpy as np
import pytest

from fmu_build.model.layout import DEFAULT_LAYOUT as LAYOUT
from pycontroller import Controller, ControllerSettings
from pycontroller.disturbance import AugmentedModel, DisturbanceSettings, augment
from pycontroller.linear_loop import run_linear_loop
from pycontroller.linear_model import LinearModel, plant_model
from pycontroller.observer import (
    KalmanObserver,
    NoiseSettings,
    noise_covariances,
    steady_state_gain,
)
from pycontroller.prediction import DiscreteModel, discretize

# compare rates [1/s] and positions alike
VEL_SCALE = np.r_[np.full(LAYOUT.n_z, 10.0), np.ones(LAYOUT.n_z)]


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
    u0, ud0, qd0 = LAYOUT.u.start, LAYOUT.ud.start, LAYOUT.qd.start
    x[LAYOUT.q] += [0.01, -0.01]        # q off by 10 mrad
    x[u0], x[u0 + 10] = 2e-3, 1e-3     # deformations u1, u11
    x[ud0], x[qd0] = 0.5, 0.1          # rates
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


@pytest.mark.slow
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
    np.testing.assert_allclose(ctrl.observer.x_dev[LAYOUT.q],
                               x_before[LAYOUT.q] - other.linear.q_e, atol=1e-15)
    with pytest.raises(ValueError):
        ctrl.observer.set_model(augment(plant, DisturbanceSettings(enabled=False)))
    np.testing.assert_allclose(ctrl.x_hat, x_before, atol=1e-15)  # a refused swap changes nothing
    assert ctrl.observer.model is other.model


def test_noise_covariances_are_the_settings_variances(model: AugmentedModel) -> None:
    """R = diag(std^2) of the measurement std, Q = blocks of the variances per sample: torque
    noise through the plant's B, random-walk increments of the disturbance integrators."""
    noise = NoiseSettings(torque_var=(0.1, 0.2), measurement_std=(1e-5, 2e-5, 3e-5, 4e-5),
                          output_disturbance_var=4e-12, input_disturbance_var=9e-4)
    Q, R = noise_covariances(model, noise)
    np.testing.assert_array_equal(R, np.diag(np.array([1e-5, 2e-5, 3e-5, 4e-5]) ** 2))
    n, no = model.n_plant, len(model.output_idx)
    Bp = model.base.B
    np.testing.assert_allclose(Q[:n, :n], Bp @ np.diag([0.1, 0.2]) @ Bp.T, rtol=1e-14,
                               atol=1e-30)
    np.testing.assert_array_equal(np.diag(Q)[n:n + no], 4e-12)
    np.testing.assert_array_equal(np.diag(Q)[n + no:], 9e-4)
    assert np.count_nonzero(Q[:n, n:]) == 0
    off = NoiseSettings(measurement_noise=False, measurement_floor_std=1e-9)
    np.testing.assert_array_equal(noise_covariances(model, off)[1], 1e-18 * np.eye(LAYOUT.n_y))


def test_cosim_observer_tuning_uses_the_measurement_std() -> None:
    """The co-simulation's observer: R = obs_meas_std^2 on every output."""
    from cosim.control import controller_settings
    from cosim.settings import make_settings

    cs = controller_settings(make_settings({"obs_meas_std": 3e-6}))
    assert cs.noise.measurement_noise
    assert cs.noise.measurement_std == (3e-6,) * LAYOUT.n_y


def _simulate_innovations(model: AugmentedModel, noise: NoiseSettings, n_steps: int,
                          seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Innovations of the steady-state observer on the augmented model driven by noise drawn
    from ``noise`` directly (not from the observer's covariances). The true state starts from
    the filter's own a-priori distribution, so the innovation sequence is stationary from k = 0.
    Returns the innovations (n_steps, p) and the filter's predicted covariance S (p, p)."""
    rng = np.random.default_rng(seed)
    obs = KalmanObserver(model, noise)
    K, P = steady_state_gain(model, noise)
    S = model.C @ P @ model.C.T + np.diag(np.asarray(noise.measurement_std) ** 2)
    n, na = model.n_plant, model.n_aug
    no = len(model.output_idx)
    w_ev, w_V = np.linalg.eigh(0.5 * (P + P.T))
    xa = w_V @ (np.sqrt(np.clip(w_ev, 0.0, None)) * rng.standard_normal(na))
    base = model.base
    tau_std = np.sqrt(np.asarray(noise.torque_var))
    y_std = np.asarray(noise.measurement_std)
    innov = np.empty((n_steps, model.C.shape[0]))
    for k in range(n_steps):
        y = base.y_e + model.C @ xa + y_std * rng.standard_normal(y_std.size)
        obs.step(y, None if k == 0 else base.tau_e)
        innov[k] = obs.kf.y[:, 0]
        proc = np.zeros(na)
        proc[:n] = base.B @ (tau_std * rng.standard_normal(tau_std.size))
        proc[n:n + no] = np.sqrt(noise.output_disturbance_var) * rng.standard_normal(no)
        proc[n + no:] = np.sqrt(noise.input_disturbance_var) * rng.standard_normal(na - n - no)
        xa = model.A @ xa + proc
    return innov, S


def test_innovations_match_the_filters_own_prediction(model: AugmentedModel) -> None:
    """Under the noise the observer is tuned for, its innovations are white with the
    covariance it predicts, S = C P C' + R: the normalized innovation squared e' S^-1 e is
    chi-square with p = 4 degrees of freedom. Bounds: the mean of N = 3000 NIS values has a
    standard deviation sqrt(2 p / N) = 0.052 (bound 0.35, ~7 sigma); each output's sample
    variance is within 15 % of S_ii (its relative std is sqrt(2 / N) = 2.6 %); the lag-1
    autocorrelation is below 5 / sqrt(N) = 0.09. A measurement std used as a variance in the
    tuning (R 1e5 times too large here) gives a mean NIS of 1.7."""
    N = 3000
    noise = NoiseSettings(measurement_std=(2e-5, 2e-5, 1e-5, 1e-5))
    e, S = _simulate_innovations(model, noise, N, seed=5)
    p = S.shape[0]
    nis = np.einsum("ki,ij,kj->k", e, np.linalg.inv(S), e)
    assert abs(nis.mean() - p) < 0.35, nis.mean()
    # the chi-square shape: the fraction above the 95 % quantile of chi2(4) (9.488) is 5 %
    # (binomial std sqrt(0.05 * 0.95 / N) = 0.4 %)
    assert abs(np.mean(nis > 9.4877) - 0.05) < 0.02
    np.testing.assert_allclose(e.var(axis=0), np.diag(S), rtol=0.15)
    en = e / np.sqrt(np.diag(S))
    rho1 = np.sum(en[1:] * en[:-1], axis=0) / np.sum(en * en, axis=0)
    assert np.all(np.abs(rho1) < 5.0 / np.sqrt(N)), rho1


def test_estimate_into_writes_the_estimate_and_the_disturbances(home, plant) -> None:
    """What the master records per step (one write into the row) is bit for bit
    ``[x_hat; disturbance_estimate]``, before and after a model swap (whose x_e differs)."""
    ctrl = Controller(home, ControllerSettings())
    target = plant.y_e + np.array([0.0, 0.0, 0.02, 0.01])
    run_linear_loop(ctrl, plant, lambda k: target, 200, input_disturbance=[0.02, 0.0])
    for _ in range(2):
        out = np.full(ctrl.x_hat.size + ctrl.disturbance_estimate.size, np.nan)
        assert ctrl.estimate_into(out) is out
        want = np.concatenate([ctrl.x_hat, ctrl.disturbance_estimate])
        assert np.array_equal(out, want) and np.array_equal(np.signbit(out), np.signbit(want))
        ctrl.use_design(ctrl.design_for(plant_model(q_e=home.q_e + np.array([0.02, 0.01]))))
