"""Prediction model, structure report and disturbance augmentation (pycontroller)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as sig

from fmu_build.model.layout import DEFAULT_LAYOUT as LAYOUT
from pycontroller.disturbance import (
    DisturbanceSettings,
    UnobservableDisturbanceError,
    _build,
    augment,
)
from pycontroller.linear_model import LinearModel, plant_model
from pycontroller.observer import NoiseSettings, steady_state_gain
from pycontroller.prediction import discretize, zoh_discretize
from pycontroller.structure import controllability, observability
from pycontroller.synthetic import flexible_two_crank_model


@pytest.fixture(scope="module")
def home() -> LinearModel:
    """The real linearization at home (fmu_build.model.plant)."""
    return plant_model()


def test_zoh_double_integrator_closed_form() -> None:
    # x'' = w: A = [[1, Ts], [0, 1]], B = [Ts^2/2, Ts] (exact).
    Ts = 1e-3
    F = np.array([[0.0, 0.0], [1.0, 0.0]])  # state [v, x] like the plant's [qdot, q]
    G = np.array([[1.0], [0.0]])
    A, B = zoh_discretize(F, G, Ts)
    np.testing.assert_allclose(A, [[1.0, 0.0], [Ts, 1.0]], atol=1e-15)
    np.testing.assert_allclose(B, [[Ts], [Ts**2 / 2]], rtol=1e-12)


def test_zoh_matches_scipy_cont2discrete_on_real_model(home: LinearModel) -> None:
    dm = discretize(home, 1e-3)
    Ad, Bd, *_ = sig.cont2discrete((home.F, home.G, home.H, np.zeros((4, 2))), 1e-3, "zoh")
    np.testing.assert_allclose(dm.A, Ad, rtol=1e-9, atol=1e-9 * np.abs(Ad).max())
    np.testing.assert_allclose(dm.B, Bd, rtol=1e-9, atol=1e-9 * np.abs(Bd).max())
    # the linear model is in deviations from x_e = (0, 0, 0, q_e)
    rest = home.x_e.copy()
    assert np.allclose(rest[LAYOUT.q], home.q_e)
    rest[LAYOUT.q] = 0.0
    assert np.allclose(rest, 0.0)
    np.testing.assert_allclose(dm.y_e, [0.0, 0.0, *home.q_e])


def test_structure_of_real_linearization(home: LinearModel) -> None:
    """Controllable from the torques and observable from y = [u1, u18, q1, q2], except modes
    that sampling at 1 ms makes vanish within a step (stabilizable / detectable)."""
    dm = discretize(home)
    rc = controllability(dm.A, dm.B)
    ro = observability(dm.A, dm.C)
    print(rc.summary(dm.Ts))
    print(ro.summary(dm.Ts))
    for rep in (rc, ro):
        assert rep.stable_if_lost
        slow = np.abs(rep.eigenvalues) > 1e-6
        assert np.all(rep.margins[slow] > rep.tol), rep.summary()
        assert rep.max_lost_modulus < 1e-6
        assert rep.rank >= 36
    # the four rigid-body eigenvalues (q, qdot) are at 1 and pass
    near1 = np.abs(rc.eigenvalues - 1.0) < 1e-4
    assert near1.sum() == 4


def test_structure_detects_an_uncontrollable_mode() -> None:
    # a decoupled undamped oscillator that no input reaches must be reported
    A = np.diag([0.5, 0.9])
    B = np.array([[1.0], [0.0]])
    rep = controllability(A, B)
    assert not rep.full_rank and rep.rank == 1
    assert rep.stable_if_lost  # |0.9| < 1
    A2 = np.array([[1.0, 1e-3], [0.0, 1.0]])  # double integrator seen through its velocity only
    rep2 = observability(A2, np.array([[0.0, 1.0]]))
    assert not rep2.full_rank and not rep2.stable_if_lost


def test_observability_check_rejects_q_output_integrators(home: LinearModel) -> None:
    dm = discretize(home)
    for bad in ((2,), (3,), (0, 1, 2, 3)):
        with pytest.raises(UnobservableDisturbanceError, match="q"):
            augment(dm, DisturbanceSettings(output_integrators=bad))
    # the default (u1, u18 + torque offsets) is accepted; "auto" picks exactly u1, u18
    assert augment(dm, DisturbanceSettings()).output_idx == (0, 1)
    auto = augment(dm, DisturbanceSettings(output_integrators="auto"))
    assert auto.output_idx == (0, 1) and auto.input_idx == (0, 1)
    # independent confirmation: with q integrators the filter Riccati equation has no
    # stabilizing solution (docs/controller.md, known behaviour)
    A, B, C = _build(dm, (0, 1, 2, 3), (0, 1))
    from pycontroller.disturbance import AugmentedModel

    forced = AugmentedModel(A, B, C, dm, (0, 1, 2, 3), (0, 1))
    with pytest.raises((np.linalg.LinAlgError, ValueError)):
        steady_state_gain(forced, NoiseSettings())


def test_disturbance_indices_are_validated() -> None:
    dm = discretize(flexible_two_crank_model(nu=4))
    with pytest.raises(ValueError):
        augment(dm, DisturbanceSettings(output_integrators=(0, 0)))
    with pytest.raises(ValueError):
        augment(dm, DisturbanceSettings(input_integrators=(5,)))
    plain = augment(dm, DisturbanceSettings(enabled=False))
    assert plain.n_aug == dm.n_states
