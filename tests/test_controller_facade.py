"""Reference shaping (Eqs. 10-12), QP-variable equivalence, facade and benchmark smoke test."""

from __future__ import annotations

import numpy as np
import pytest

from pycontroller import Controller, ControllerSettings, Design, MpcSettings
from pycontroller.bench import bench_settings, run
from pycontroller.linear_model import LinearModel, plant_model
from pycontroller.mpc import CondensedMpc
from pycontroller.reference import ReferenceShaper, approach_factor
from pycontroller.synthetic import flexible_two_crank_model


@pytest.fixture(scope="module")
def home() -> LinearModel:
    return plant_model()


def test_reference_trajectory_eq12() -> None:
    Ts, T_ref, Hp = 1e-3, 5e-3, 6
    lam = approach_factor(Ts, T_ref)
    assert lam == pytest.approx(np.exp(-0.2))
    sh = ReferenceShaper(Hp, 2, lam, lookahead=True)
    window = np.array([[0.0, 1.0], [0.1, 1.1], [0.2, 1.2], [0.3, 1.3]])  # s(k)..s(k+3)
    z = np.array([-0.5, 0.5])
    r = sh(window, z).copy()
    for i in range(1, Hp + 1):
        s_i = window[min(i, 3)]  # rows beyond the window repeat the last one
        np.testing.assert_allclose(r[i - 1], s_i - np.exp(-i * Ts / T_ref) * (window[0] - z))
    # T_ref = 0: the raw set-point; no lookahead: s(k) held over the horizon
    raw = ReferenceShaper(Hp, 2, approach_factor(Ts, 0.0), lookahead=False)(window, z)
    np.testing.assert_allclose(raw, np.tile(window[0], (Hp, 1)))
    with pytest.raises(ValueError):
        sh(np.zeros((3, 5)), z)


@pytest.mark.parametrize("variables", ["increments", "whitened"])
def test_qp_variables_do_not_change_the_solution(variables: str) -> None:
    """The QP in increments, torques or whitened variables is the same problem."""
    lin = flexible_two_crank_model(nu=6)
    s = ControllerSettings(mpc=MpcSettings(tau_min=(-0.2, -0.2), tau_max=(0.2, 0.2),
                                           dtau_min=(-0.05, -0.05), dtau_max=(0.05, 0.05),
                                           z_min=(-1e-4, -np.inf, -np.inf, -np.inf),
                                           z_max=(1e-4, np.inf, np.inf, np.inf),
                                           eps_abs=1e-10, eps_rel=1e-10, max_iter=200000))
    d = Design.build(lin, s)
    ref = CondensedMpc(d.model, s.mpc)  # default: torques
    alt = CondensedMpc(d.model, MpcSettings(**{**s.mpc.__dict__, "qp_variables": variables}))
    rng = np.random.default_rng(1)
    for _ in range(3):
        xa = np.zeros(d.model.n_aug)
        xa[:d.model.n_plant] = 1e-3 * rng.standard_normal(d.model.n_plant)
        T = np.zeros((s.mpc.Hp, 4))
        T[:, 2:] = 0.05 * rng.standard_normal(2)
        w = 0.1 * rng.standard_normal(2)
        a, b = ref.solve(xa, w, T), alt.solve(xa, w, T)
        assert a.status == b.status == "solved"
        np.testing.assert_allclose(a.dW, b.dW, atol=1e-6)


def test_facade_first_step_and_none_torque(home: LinearModel) -> None:
    ctrl = Controller(home, ControllerSettings())
    y = np.array([0.0, 0.0, *home.q_e])
    tau0, info0 = ctrl.step(y, y, None)        # first step: no predict, at rest on target
    np.testing.assert_allclose(tau0, 0.0, atol=1e-9)
    assert info0.ok and info0.t_total >= info0.t_mpc > 0
    np.testing.assert_allclose(info0.innovation, 0.0, atol=1e-15)  # estimate started exact
    target = y + np.array([0.0, 0.0, 0.01, 0.0])
    tau1, info1 = ctrl.step(y, target, tau0)
    np.testing.assert_allclose(info1.innovation, 0.0, atol=1e-12)  # zero torque, at rest
    x_a = ctrl.x_hat.copy()
    # None later means "the torque I commanded": same as passing it explicitly
    twin = Controller(home, ControllerSettings())
    twin.step(y, y, None)
    twin.step(y, target, tau0)
    ctrl.step(y, target, None)
    twin.step(y, target, tau1)
    np.testing.assert_allclose(ctrl.x_hat, twin.x_hat, atol=1e-15)
    assert not np.allclose(ctrl.x_hat, x_a)
    assert tau1[0] > 0  # pushes q1 towards the target


def test_bench_runs_and_meets_the_constraints(home: LinearModel) -> None:
    r = run(home, bench_settings(20, 10), 600, "smoke")
    assert r.fallbacks == 0 and r.steps == 600
    assert 0 < r.median <= r.p999 <= r.worst
    assert r.qp_steps > 0           # the bounds really become active
    assert r.k1 < 0.05              # tracking the 45/30 deg ramps within 50 mrad


def test_non_finite_inputs_never_give_nan(home: LinearModel) -> None:
    ctrl = Controller(home, ControllerSettings(mpc=MpcSettings(tau_min=(-1.0, -1.0),
                                                               tau_max=(1.0, 1.0))))
    y = np.array([0.0, 0.0, *home.q_e])
    tau, _ = ctrl.step(y, y, None)
    x_before = ctrl.x_hat.copy()
    with pytest.raises(ValueError, match="non-finite"):
        ctrl.step(np.array([np.nan, 0.0, *home.q_e]), y, tau)
    np.testing.assert_array_equal(ctrl.x_hat, x_before)  # the estimate is untouched
    bad_ref = y.copy()
    bad_ref[2] = np.inf
    tau2, info = ctrl.step(y, bad_ref, tau)
    assert info.status.startswith("fallback") and not info.ok
    assert np.all(np.isfinite(tau2))
