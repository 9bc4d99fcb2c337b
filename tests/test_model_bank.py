"""The identifying model bank (pycontroller.model_bank): its batched predictors are the
controller's observers, its switching rule, its hand-over, and that it finds a plant whose
Young's modulus is off by 20 % in a closed loop the fixed design cannot hold (linear plant,
no FMU)."""

from __future__ import annotations

import numpy as np
import pytest

from cosim import control
from cosim.presets import preset_values
from cosim.settings import SettingsError, make_settings
from fmu_build.model.params import DEFAULT_PARAMS as P
from pycontroller import Controller
from pycontroller.linear_model import plant_model
from pycontroller.margins import loop_radius
from pycontroller.model_bank import ModelBank
from pycontroller.observer import KalmanObserver
from pycontroller.prediction import discretize

SETTINGS = make_settings({**preset_values("opspace-adaptive"), "model_bank": 2},
                         check_fmu=False)


def _bank() -> tuple[ModelBank, Controller]:
    q0 = control.design_pose(SETTINGS)
    bank = control.build_bank(SETTINGS, q0)
    assert bank is not None
    return bank, control.build_controller(SETTINGS, q0)


def _inputs(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Measured outputs near home (gauges ~1e-4 rad) and torques ~0.3 N m."""
    rng = np.random.default_rng(seed)
    q0 = control.design_pose(SETTINGS)
    y = np.column_stack([1e-4 * rng.standard_normal((n, 2)),
                         q0 + 1e-3 * rng.standard_normal((n, 2))])
    return y, 0.3 * rng.standard_normal((n, 2))


def test_batched_predictors_equal_separate_observers():
    """Each of the K predictors is the steady-state Kalman observer of its design: the
    batched product gives the same estimates and innovations as K KalmanObservers."""
    bank, _ = _bank()
    cs = control.controller_settings(SETTINGS)
    x0 = control.state_layout(SETTINGS).join(q=control.design_pose(SETTINGS))
    obs = [KalmanObserver(d.model, cs.noise, False, x0, d.gain) for d in bank.designs]
    y, tau = _inputs(60)
    for k in range(len(y)):
        tp = tau[k - 1] if k else None
        bank.update(y[k], tp)
        for j, ob in enumerate(obs):
            ob.step(y[k], tp)
            np.testing.assert_allclose(bank.estimate(j), ob.x_dev, rtol=1e-9, atol=1e-15)
            np.testing.assert_allclose(bank.innovations[j], ob.innovation, rtol=1e-9,
                                       atol=1e-15)


def test_scores_are_forgotten_means_of_weighted_squared_innovations():
    bank, _ = _bank()
    y, tau = _inputs(80, seed=1)
    lam = np.exp(-SETTINGS.Ts / SETTINGS.model_bank_memory)
    w = 1.0 / np.asarray(control.controller_settings(SETTINGS).noise.measurement_std) ** 2
    E = []
    for k in range(len(y)):
        bank.update(y[k], tau[k - 1] if k else None)
        E.append((bank.innovations ** 2) @ w)
        # the plain mean until the forgetting factor is reached, then exponential forgetting
        n_plain = min(k + 1, int(np.floor(1.0 / (1.0 - lam))))
        J = np.mean(E[:n_plain], axis=0)
        for e2 in E[n_plain:]:
            J = lam * J + (1 - lam) * e2
        np.testing.assert_allclose(bank.scores, J, rtol=1e-10)


def test_switch_needs_the_ratio_and_the_warm_up():
    bank, _ = _bank()
    mid = bank.active
    warm = round(SETTINGS.model_bank_warmup / SETTINGS.Ts)
    y, tau = _inputs(warm, seed=4)
    for k in range(warm):
        bank.scores[:] = 1.0
        bank.scores[0] = 1e-6
        assert bank.proposal() is None                   # not during the warm-up
        bank.update(y[k], tau[k - 1] if k else None)
    bank.scores[:] = 1.0
    assert bank.proposal() is None                       # all equal: keep
    bank.scores[0] = 1.0 / (SETTINGS.model_bank_switch * 1.01)
    assert bank.proposal() == 0                          # better by more than the ratio
    bank.scores[0] = 1.0 / (SETTINGS.model_bank_switch * 0.99)
    assert bank.proposal() is None                       # better, but not by the ratio
    bank.scores[mid] = 0.0
    assert bank.proposal() is None                       # the active one is the best


def test_hand_over_gives_the_controller_that_predictor():
    """After a hand-over the controller's observer continues from the bank's estimate on
    the new model: one more step of both with the same inputs agrees."""
    bank, ctrl = _bank()
    y, tau = _inputs(40, seed=2)
    rows = control.setpoint_table(SETTINGS, _joint_scenario())
    for k in range(20):
        bank.update(y[k], tau[k - 1] if k else None)
        ctrl.step(y[k], rows[k:k + SETTINGS.Hp + 1], tau[k - 1] if k else None)
    bank.hand_over(ctrl, 0, step=20)
    assert bank.active == 0 and bank.switches == [(20, 0)]
    assert ctrl.design is bank.designs[0] or ctrl.observer.model is bank.designs[0].model
    np.testing.assert_array_equal(ctrl.observer.x_dev, bank.estimate(0))
    ctrl.step(y[20], rows[20:20 + SETTINGS.Hp + 1], tau[19])
    bank.update(y[20], tau[19])
    np.testing.assert_allclose(ctrl.observer.x_dev, bank.estimate(0), rtol=1e-9, atol=1e-15)


def _joint_scenario():
    from cosim.scenarios import build

    return build(make_settings({**preset_values("opspace-adaptive"), "scenario": "joint"},
                               check_fmu=False))


@pytest.mark.parametrize("e_scale", [0.8, 1.0])
def test_bank_finds_the_plant_and_holds_the_loop(e_scale: float):
    """Linear plant at home with E scaled, torque noise PSD 1e-4 (the robustness test's),
    regulation at home. The fixed design's frozen loop on E -20 % is unstable: it ends in an
    oscillation held by the torque-increment bound. With the bank the controller ends on a
    design whose frozen loop on that plant is stable, and the gauge u1 vibrates less than half
    as much over the last 300 ms of 1.5 s (measured: 0.40 of the fixed design's; with the
    preset's 60-step horizon the fixed loop's growth is slower, so 0.8 s gave 0.51). On the
    nominal plant
    the bank keeps the fixed design, so the run is the fixed design's, bit for bit."""
    from pycontroller.linear_loop import run_linear_loop

    s = make_settings(preset_values("opspace-adaptive"), check_fmu=False)
    q0 = control.design_pose(s)
    plant = discretize(plant_model(q0, P.with_(E=P.E * e_scale)), s.Ts)
    row = control.setpoint_table(s, _joint_scenario())[0]
    n, std = 1500, float(np.sqrt(1e-4 / s.Ts))

    def run(with_bank: bool):
        ctrl = control.build_controller(s, q0)
        bank = control.build_bank(s, q0, ctrl) if with_bank else None
        rec = run_linear_loop(ctrl, plant, lambda k: row, n, torque_noise_std=std, seed=3,
                              bank=bank)
        return rec, bank

    def rms_u1(rec) -> float:
        return float(np.sqrt(np.mean(rec.y[-300:, 0] ** 2)))

    (rec, bank), (fixed, _) = run(True), run(False)
    assert bank is not None
    cs = control.controller_settings(s)
    if e_scale == 1.0:
        assert control.bank_scales(s)[bank.active] == 1.0 and bank.switches == []
        np.testing.assert_array_equal(rec.tau, fixed.tau)
        return
    assert loop_radius(Controller(bank.designs[bank.active], cs), plant) < 1.0
    assert loop_radius(Controller(control.fixed_design(s), cs), plant) > 1.0
    assert rms_u1(rec) < 0.5 * rms_u1(fixed), (rms_u1(rec), rms_u1(fixed))


def test_bank_settings_are_checked():
    with pytest.raises(SettingsError, match="model_bank > 0 needs schedule"):
        make_settings({"model_bank": 2, "schedule": "grid"})
    with pytest.raises(SettingsError, match="model_bank_ratio"):
        make_settings({"model_bank": 2, "model_bank_ratio": 1.0})
    with pytest.raises(SettingsError, match="model_bank_switch"):
        make_settings({"model_bank": 2, "model_bank_switch": 0.5})
    assert control.bank_scales(make_settings({})) == ()
    assert control.build_bank(make_settings({}, check_fmu=False), np.zeros(2)) is None


def test_bank_rejects_bad_arguments():
    bank, ctrl = _bank()
    d = bank.designs
    std = (1e-5,) * 4
    with pytest.raises(ValueError, match="at least one"):
        ModelBank([], 0, 1e-3, 0.1, 2.0, std)
    with pytest.raises(ValueError, match="active design"):
        ModelBank(d, len(d), 1e-3, 0.1, 2.0, std)
    with pytest.raises(ValueError, match="memory"):
        ModelBank(d, 0, 1e-3, 0.0, 2.0, std)
    with pytest.raises(ValueError, match="switch_ratio"):
        ModelBank(d, 0, 1e-3, 0.1, 0.9, std)
    with pytest.raises(ValueError, match="warmup"):
        ModelBank(d, 0, 1e-3, 0.1, 2.0, std, warmup=-1.0)
    with pytest.raises(ValueError, match="measurement_std"):
        ModelBank(d, 0, 1e-3, 0.1, 2.0, (1e-5,) * 3)
    with pytest.raises(ValueError, match="finite"):
        ctrl.observer.set_estimate(np.full(d[0].model.n_aug, np.nan))


@pytest.mark.slow
def test_every_robustness_plant_has_stable_bank_designs():
    """What the adaptive preset rests on: for the nominal plant and each robustness plant
    (E, m +-20 % together and apart) at least two of the bank's designs have a frozen loop
    stable at all four test poses, the fixed design (E x 1) among them on the nominal plant,
    and on E -20 % the fixed design is not (the reason for the bank)."""
    from cosim.studies.opspace_margins import bank_pose_radii, worst_over

    radii = worst_over(bank_pose_radii(preset_values("opspace-adaptive")))
    assert set(radii) == {"nominal", "E, m -20 %", "E, m +20 %", "E -20 %", "E +20 %",
                          "m -20 %", "m +20 %"}
    for plant, by_scale in radii.items():
        assert sum(rho < 1.0 for rho in by_scale.values()) >= 2, (plant, by_scale)
    assert radii["nominal"][1.0] < 1.0
    assert radii["E -20 %"][1.0] > 1.0


def test_design_model_scales_move_the_frequencies_by_the_square_root_of_e_over_m():
    """``design_E_scale`` and ``design_m_scale`` build the design model on scaled E and m
    (the study's perfect-identification reference): its modes' |lambda| scale by
    sqrt(E/m), here 1.1 for E x 1.21 and 1 for E and m both x 1.21; the defaults are the
    nominal design itself (the same cached object)."""
    def omegas(values: dict) -> np.ndarray:
        ev = np.linalg.eigvals(control.fixed_design(make_settings(values,
                                                                  check_fmu=False)).linear.F)
        return np.sort(np.abs(ev[ev.imag > 1.0]))

    w0 = omegas({})
    np.testing.assert_allclose(omegas({"design_E_scale": 1.21}) / w0, 1.1, rtol=1e-9)
    np.testing.assert_allclose(omegas({"design_E_scale": 1.21, "design_m_scale": 1.21}) / w0,
                               1.0, rtol=1e-9)
    nominal = make_settings({}, check_fmu=False)
    assert control.fixed_design(nominal) is control.design_at(
        control.design_pose(nominal), control.controller_settings(nominal))
