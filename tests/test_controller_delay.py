"""Designs that know the actuation delay and the drive lag (pycontroller.delay), and the
frozen loop's delay margin.

The delayed discretization against closed-form responses of small linear plants, the design's
model against an independent fractional-delay discretization, the default design unchanged
bit for bit, and on the paper's configuration at home: a delay beyond the paper design's
margin destabilizes its frozen loop while the design that compensates it stays stable.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg as sla

from cosim import control
from cosim.presets import preset_values
from cosim.settings import Settings, make_settings
from fmu_build.model.linear import LinearModel
from fmu_build.numerics import one_blas_thread
from pycontroller import Controller, ControllerSettings, Design, MpcSettings
from pycontroller.closed_loop import closed_loop_matrix, delayed_loop_matrix, spectral_radius
from pycontroller.delay import discretize_delayed, split_delay
from pycontroller.disturbance import augment
from pycontroller.linear_model import plant_model
from pycontroller.margins import delay_margin, delay_radius
from pycontroller.model_bank import ModelBank
from pycontroller.observer import KalmanObserver, noise_covariances, steady_state_gain
from pycontroller.prediction import discretize
from pycontroller.scheduling import ModelScheduler, PoseTable

TS = 1.0e-3


@pytest.fixture(autouse=True)
def _blas_as_the_designs() -> object:
    """Every test on one BLAS thread, as the designs and the frozen-loop radii are built
    (:func:`fmu_build.numerics.one_blas_thread`): the references computed here compare like
    with like, bit for bit, whatever the thread count of the test process."""
    with one_blas_thread():
        yield
#: the paper's configuration (Hp = 10, Hc = 5, the MATLAB weights of the defaults)
PAPER = Settings()


def _scalar(a: float = 300.0, g: float = 2.0) -> LinearModel:
    """``x' = -a x + g tau`` [1/s], ``y = x``."""
    return LinearModel(F=np.array([[-a]]), G=np.array([[g]]), H=np.array([[1.0]]),
                       x_e=np.zeros(1), tau_e=np.zeros(1))


def _oscillator(w: float = 2 * math.pi * 80.0, zeta: float = 0.05) -> LinearModel:
    """``x = [z, z']``, ``z'' + 2 zeta w z' + w^2 z = tau``, ``y = z``."""
    F = np.array([[0.0, 1.0], [-w * w, -2.0 * zeta * w]])
    return LinearModel(F=F, G=np.array([[0.0], [1.0]]), H=np.array([[1.0, 0.0]]),
                       x_e=np.zeros(2), tau_e=np.zeros(1))


def _oscillator_step(t: np.ndarray, w: float = 2 * math.pi * 80.0,
                     zeta: float = 0.05) -> np.ndarray:
    """Closed-form unit-step response ``(len(t), 2)`` of :func:`_oscillator` from rest
    (``t < 0``: 0): ``z = (1 - e^(-zeta w t) (cos wd t + zeta w / wd sin wd t)) / w^2``."""
    wd = w * math.sqrt(1.0 - zeta * zeta)
    s = zeta * w
    tt = np.maximum(t, 0.0)
    e = np.exp(-s * tt)
    z = (1.0 - e * (np.cos(wd * tt) + s / wd * np.sin(wd * tt))) / (w * w)
    zd = e * np.sin(wd * tt) / wd
    return np.where(t[:, None] > 0.0, np.column_stack([z, zd]), 0.0)


def _scalar_step(t: np.ndarray, a: float = 300.0, g: float = 2.0,
                 T_d: float = 0.0) -> np.ndarray:
    """Closed-form unit-step response (len(t), 1) of :func:`_scalar`, through a first-order
    drive of time constant ``T_d`` when > 0 (``t < 0``: 0)."""
    tt = np.maximum(t, 0.0)
    x = (1.0 - np.exp(-a * tt)) / a
    if T_d > 0.0:
        x = x - (np.exp(-tt / T_d) - np.exp(-a * tt)) / (a - 1.0 / T_d)
    return (g * x)[:, None]


def _discrete_step(dm, steps: int) -> np.ndarray:
    """States (steps + 1, n) of ``dm`` from rest for a unit torque commanded from sample 0 on
    (every held torque 0 before)."""
    x = np.zeros(dm.n_states)
    out = [x.copy()]
    u = np.ones(dm.n_inputs)
    for _ in range(steps):
        x = dm.A @ x + dm.B @ u
        out.append(x.copy())
    return np.array(out)


@pytest.mark.parametrize("delay_samples", [0.0, 0.3, 0.75, 1.0, 2.0, 2.4])
def test_delayed_step_response_is_the_continuous_one_shifted(delay_samples: float) -> None:
    """The discrete model's response to a torque step is, at every sample, the continuous
    closed-form response shifted by the delay (1e-12 relative to its peak), for whole and
    fractional delays, on a first-order plant and a lightly damped oscillator."""
    d = delay_samples * TS
    t = np.arange(41) * TS
    for lin, ref in ((_scalar(), _scalar_step(t - d)), (_oscillator(), _oscillator_step(t - d))):
        got = _discrete_step(discretize_delayed(lin, TS, d), 40)[:, :lin.n_states]
        assert np.abs(got - ref).max() <= 1e-12 * np.abs(ref).max()


@pytest.mark.parametrize("delay_samples", [0.0, 0.4, 1.6])
def test_drive_lag_is_integrated_exactly(delay_samples: float) -> None:
    """With a first-order drive (T_d = 0.7 Ts) the step response is the closed form of the
    plant behind the lag, shifted by the delay (1e-12 relative); the drive's state is the
    applied torque ``1 - exp(-(t - d) / T_d)``."""
    d, T_d = delay_samples * TS, 0.7 * TS
    t = np.arange(31) * TS
    dm = discretize_delayed(_scalar(), TS, d, T_d)
    got = _discrete_step(dm, 30)
    ref = _scalar_step(t - d, T_d=T_d)
    assert np.abs(got[:, :1] - ref).max() <= 1e-12 * np.abs(ref).max()
    tau_a = np.where(t > d, 1.0 - np.exp(-np.maximum(t - d, 0.0) / T_d), 0.0)
    assert np.abs(got[:, 1] - tau_a).max() <= 1e-12


def test_split_delay() -> None:
    """Whole samples and the fraction; a whole sample in floating point is not split."""
    assert split_delay(0.0, TS) == (0, 0.0)
    assert split_delay(3 * 0.1 * TS * 10, TS) == (3, 0.0)
    n, f = split_delay(1.25e-3, TS)
    assert n == 1 and f == pytest.approx(0.25e-3, rel=1e-12)
    with pytest.raises(ValueError):
        split_delay(-1e-6, TS)


@pytest.fixture(scope="module")
def home_model() -> LinearModel:
    return plant_model()


def test_compensated_design_model_is_the_fractional_delay_discretization(
        home_model: LinearModel) -> None:
    """The design of ``design_delay = 1.4 Ts`` predicts with ``x(k+1) = A x + B1 u(k-2) +
    B0 u(k-1)``, state ``[x; u(k-1); u(k-2)]``, with ``A = expm(F Ts)``, ``B0 = Gamma(Ts -
    f)`` and ``B1 = Gamma(Ts) - Gamma(Ts - f)`` (another route than the code's ``expm(F (Ts -
    f)) Gamma(f)``), ``Gamma(t) = int_0^t expm(F s) ds G``: 1e-9 relative (on this stiff
    model ``expm(F Ts)`` and the plain ZOH's block exponential already differ by 4e-11)."""
    settings = ControllerSettings(mpc=MpcSettings(Hp=10, Hc=5), design_delay=1.4 * TS)
    design = Design.build(home_model, settings)
    base = design.model.base
    F, G = home_model.F, home_model.G
    n, m = G.shape
    f = 0.4 * TS

    def gamma(tt: float) -> np.ndarray:
        M = np.zeros((n + m, n + m))
        M[:n, :n], M[:n, n:] = F, G
        return sla.expm(M * tt)[:n, n:]

    A = sla.expm(F * TS)
    B0 = gamma(TS - f)
    B1 = gamma(TS) - B0
    assert base.n_states == n + 2 * m and base.extra_states == 2 * m
    tol = 1e-9
    assert np.abs(base.A[:n, :n] - A).max() <= tol * np.abs(A).max()
    assert np.abs(base.A[:n, n:n + m] - B0).max() <= tol * np.abs(B0).max()
    assert np.abs(base.A[:n, n + m:] - B1).max() <= tol * np.abs(B1).max()
    assert not base.B[:n].any()
    # the chain: u(k-1) <- u(k), u(k-2) <- u(k-1)
    assert np.array_equal(base.B[n:n + m], np.eye(m))
    assert np.array_equal(base.A[n + m:, n:n + m], np.eye(m))
    assert not base.A[n:n + m].any() and not base.A[n + m:, n + m:].any()
    assert np.array_equal(base.x_e[n:], np.tile(home_model.tau_e, 2))
    assert not base.C[:, n:].any()
    # the augmented model the observer and the MPC use is built on it
    assert np.array_equal(design.model.A[:base.n_states, :base.n_states], base.A)


def test_zero_delay_gives_todays_design_bit_for_bit(home_model: LinearModel) -> None:
    """``design_delay = 0`` and no drive: the design (discretization, augmentation, noise
    model, Kalman gain) is exactly the plain ZOH one."""
    settings = ControllerSettings(mpc=MpcSettings(Hp=10, Hc=5))
    assert settings.design_delay == 0.0 and settings.drive_time_constant == 0.0
    design = Design.build(home_model, settings)
    ref = augment(discretize(home_model, settings.Ts), settings.disturbance)
    K, P = steady_state_gain(ref, settings.noise)
    for a, b in ((design.model.A, ref.A), (design.model.B, ref.B), (design.model.C, ref.C),
                 (design.gain[0], K), (design.gain[1], P)):
        assert a.shape == b.shape and np.array_equal(a, b)
    assert design.model.base.extra_states == 0 and design.model.base.B_applied is None
    for a, b in zip(noise_covariances(design.model, settings.noise),
                    noise_covariances(ref, settings.noise), strict=True):
        assert np.array_equal(a, b)


@pytest.mark.parametrize(("delay", "drive"), [(0.6 * TS, 0.0), (1.3 * TS, 0.4 * TS)])
def test_observer_knows_the_torque_that_acts(home_model: LinearModel, delay: float,
                                             drive: float) -> None:
    """The held torques are states the controller commanded: the Kalman gain and covariance
    are zero on them, after each step the estimate of ``u(k-1)`` is the torque handed in
    (1e-9 N m), and on the exactly delayed linear plant
    (delay 0.6 Ts, or 1.3 Ts behind a drive lag of 0.4 Ts; no noise) the innovation stays at
    rounding level (1e-12 rad) while the plant moves."""
    settings = ControllerSettings(mpc=MpcSettings(Hp=10, Hc=5), design_delay=delay,
                                  drive_time_constant=drive)
    design = Design.build(home_model, settings)
    ctrl = Controller(design, settings)
    plant = discretize_delayed(home_model, TS, delay, drive)
    n, m = home_model.n_states, home_model.n_inputs
    # no noise and no offset reaches the drive and the held torques: never corrected
    K, P = design.gain
    assert not K[n:plant.n_states].any() and not P[n:plant.n_states].any()
    h = n + (m if drive else 0)  # where u(k-1) sits
    x = plant.x_e.copy()
    ref = plant.y_e + np.array([0.0, 0.0, 0.01, -0.01])
    tau_prev = None
    moved = 0.0
    for k in range(60):
        y = plant.y_e + plant.C @ (x - plant.x_e)
        tau, info = ctrl.step(y, ref, tau_prev)
        if k:
            assert np.abs(ctrl.x_hat[h:h + m] - tau_prev).max() <= 1e-9
            assert np.abs(info.innovation).max() <= 1e-12
        x = plant.x_e + plant.A @ (x - plant.x_e) + plant.B @ (tau - plant.tau_e)
        tau_prev = tau
        moved = max(moved, float(np.abs(y[2:] - plant.y_e[2:]).max()))
    assert moved > 1e-4  # the loop did move the cranks
    # the record gets the continuous model's states and the disturbances only
    out = np.empty(n + ctrl.observer.model.n_aug - plant.n_states)
    ctrl.estimate_into(out)
    assert np.array_equal(out[:n], ctrl.x_hat[:n])
    assert np.array_equal(out[n:], ctrl.disturbance_estimate)


def _paper_controller(design_delay: float = 0.0, s: Settings = PAPER) -> Controller:
    """The fixed design of ``s`` (default the paper's) at home, built the way the
    co-simulation builds it, with ``design_delay`` [s]."""
    cs = dataclasses.replace(control.controller_settings(s), design_delay=design_delay)
    q = control.design_pose(s)
    design = Design.build(control.linear_model_at(q, control.model_elements(s)), cs)
    return Controller(design, cs)


@pytest.fixture(scope="module")
def paper() -> Controller:
    return _paper_controller()


@pytest.fixture(scope="module")
def home_plant() -> LinearModel:
    return control.plant_linear_at(PAPER, control.design_pose(PAPER))


def test_paper_design_without_delay_is_the_frozen_radius(paper: Controller,
                                                         home_plant: LinearModel) -> None:
    """No delay on the plant: the same loop as the co-simulation's frozen-loop check."""
    q = control.design_pose(PAPER)
    rho = delay_radius(paper, home_plant, 0.0)
    assert rho == control.frozen_spectral_radius(PAPER, q, q)
    assert rho < 1.0


def test_delay_beyond_the_margin_destabilizes_and_compensation_restores(
        paper: Controller, home_plant: LinearModel) -> None:
    """The paper design's delay margin lies within a sample; at a quarter sample (beyond it)
    its frozen loop is unstable, the design with ``design_delay`` = Ts/4 is stable there
    (and, a control, unstable on the plant without delay, which it does not match), and the
    margin is a stability edge: stable at it, unstable 1 % of Ts above."""
    margin = delay_margin(paper, home_plant)
    assert 0.0 < margin.samples < 0.25
    d = 0.25 * TS
    assert delay_radius(paper, home_plant, d) > 1.0
    comp = _paper_controller(d)
    assert delay_radius(comp, home_plant, d) < 1.0
    assert delay_radius(comp, home_plant, 0.0) > 1.0
    assert delay_radius(paper, home_plant, margin.delay) < 1.0
    assert delay_radius(paper, home_plant, margin.delay + 0.01 * TS) >= 1.0
    cm = delay_margin(comp, home_plant)
    assert cm.low < d < cm.delay and cm.stable


def test_operational_space_design_compensates_a_whole_sample(home_plant: LinearModel) -> None:
    """The operational-space MPC (end effector in the cost, ``--preset opspace``): its
    frozen loop is unstable with a one-sample delay, the design with ``design_delay = Ts``
    (end-effector rows padded over the held torques) is stable there, and its delay margin
    lies beyond the sample."""
    s = make_settings(preset_values("opspace"), check_fmu=False)
    plain, comp = _paper_controller(0.0, s), _paper_controller(TS, s)
    assert comp.observer.model.has_end_effector
    assert delay_radius(plain, home_plant, TS) > 1.0
    assert delay_radius(comp, home_plant, TS) < 1.0
    assert delay_margin(comp, home_plant, step=0.25).delay > TS


def test_delayed_loop_matrix_on_a_discretized_plant(paper: Controller,
                                                    home_plant: LinearModel) -> None:
    """The delayed loop is ``closed_loop_matrix`` on the delayed discretization (the plant
    state carries the held torque: one more m block)."""
    M = delayed_loop_matrix(paper, home_plant, 0.5 * TS)
    plant = discretize_delayed(home_plant, TS, 0.5 * TS)
    assert np.array_equal(M, closed_loop_matrix(paper, plant))
    assert M.shape[0] == closed_loop_matrix(paper).shape[0] + home_plant.n_inputs
    assert spectral_radius(M) > 1.0


def _run(ctrl: Controller, plant, steps: int, sched: ModelScheduler | None = None,
         q_ref: np.ndarray | None = None) -> tuple[float, float]:
    """Largest and final crank error [rad] of a regulation run (cranks 5 mrad off the
    reference) on the discrete ``plant``, or inf when it diverges."""
    x = plant.x_e.copy()
    lay = plant.layout
    x[lay.q] += 5e-3
    ref = plant.y_e.copy()
    tau_prev = None
    err = 0.0
    for k in range(steps):
        y = plant.y_e + plant.C @ (x - plant.x_e)
        if sched is not None:
            new = sched.select(k, k * TS, ctrl.q_hat, q_ref[k])
            if new is not None:
                ctrl.use_design(new)
        tau, _ = ctrl.step(y, ref, tau_prev)
        x = plant.x_e + plant.A @ (x - plant.x_e) + plant.B @ (tau - plant.tau_e)
        tau_prev = tau
        err = max(err, float(np.abs(x[lay.q] - plant.x_e[lay.q]).max()))
        if not err < 1.0:
            return math.inf, math.inf
    return err, float(np.abs(x[lay.q] - plant.x_e[lay.q]).max())


@pytest.mark.parametrize("mode", ["nearest", "ltv"])
def test_scheduled_designs_compensate_the_delay(home_model: LinearModel, mode: str) -> None:
    """A pose table of designs with ``design_delay`` = Ts/2, scheduled (nearest and LTV),
    brings the half-sample-delayed plant back from 5 mrad off (below a quarter of it after
    0.6 s, never beyond twice it: the paper's tuning regulates slowly, its slowest pole pair
    at 0.9996 on this model), where the same table without the delay diverges."""
    home = home_model.q_e
    poses = home[None, :] + np.linspace(0.0, 1.0, 3)[:, None] * np.deg2rad([10.0, 5.0])[None, :]
    q_ref = np.repeat(home[None, :], 1000, axis=0)
    plant = discretize_delayed(home_model, TS, 0.5 * TS)
    errs = {}
    for dd in (0.0, 0.5 * TS):
        settings = ControllerSettings(mpc=MpcSettings(Hp=10, Hc=5), design_delay=dd)
        table = PoseTable.for_settings(poses, settings)
        ctrl = Controller(table.designs[0], settings, x0=home_model.x_e)
        sched = ModelScheduler(table, mode, "estimate", q_ref=q_ref)
        sched.prepare(ctrl)
        errs[dd] = _run(ctrl, plant, 600, sched, q_ref)
    largest, final = errs[0.5 * TS]
    assert largest <= 1e-2 and final <= 1.25e-3
    assert errs[0.0][0] == math.inf


def test_model_bank_of_delay_designs_predicts_like_observers(home_model: LinearModel) -> None:
    """A model bank of designs with a delay (E scaled by 0.8, 1, 1.25) started from the
    continuous model's state: each batched predictor is its design's observer (1e-9)."""
    settings = ControllerSettings(mpc=MpcSettings(Hp=10, Hc=5), design_delay=0.3 * TS)
    from fmu_build.model.params import DEFAULT_PARAMS as P

    designs = [Design.build(plant_model(params=P.with_(E=P.E * e)), settings)
               for e in (0.8, 1.0, 1.25)]
    x0 = home_model.x_e
    bank = ModelBank(designs, 1, TS, 0.05, 2.0, settings.noise.measurement_std, x0=x0)
    obs = [KalmanObserver(d.model, settings.noise, False, x0, d.gain) for d in designs]
    rng = np.random.default_rng(3)
    for k in range(40):
        y = home_model.y_e + 1e-4 * rng.standard_normal(4)
        tp = 0.3 * rng.standard_normal(2) if k else None
        bank.update(y, tp)
        for j, ob in enumerate(obs):
            ob.step(y, tp)
            np.testing.assert_allclose(bank.estimate(j), ob.x_dev, rtol=1e-9, atol=1e-15)
