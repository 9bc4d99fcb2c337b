"""Condensed MPC: prediction, Eq. (29), constraints, fallback, model swap (pycontroller)."""

from __future__ import annotations

import numpy as np
import pytest

from pycontroller import Controller, ControllerSettings, Design, MpcSettings
from pycontroller.condensing import condense
from pycontroller.disturbance import AugmentedModel
from pycontroller.linear_loop import run_linear_loop
from pycontroller.linear_model import LinearModel, plant_model
from pycontroller.mpc import CondensedMpc
from pycontroller.prediction import discretize


@pytest.fixture(scope="module")
def home() -> LinearModel:
    return plant_model()


@pytest.fixture(scope="module")
def design(home: LinearModel) -> Design:
    return Design.build(home, ControllerSettings())


def _simulate_z(model: AugmentedModel, xa: np.ndarray, w_prev: np.ndarray, dW: np.ndarray,
                Hp: int, Hc: int) -> tuple[np.ndarray, np.ndarray]:
    """Independent step-by-step prediction: z(k+1..k+Hp) and w(k..k+Hp-1)."""
    m = model.B.shape[1]
    x, w = xa.copy(), w_prev.copy()
    Z, W = [], []
    for j in range(Hp):
        if j < Hc:
            w = w + dW[j * m:(j + 1) * m]
        W.append(w.copy())
        x = model.A @ x + model.B @ w
        Z.append(model.C @ x)
    return np.concatenate(Z), np.concatenate(W)


def _random_problem(model: AugmentedModel, Hp: int, seed: int):
    rng = np.random.default_rng(seed)
    xa = np.zeros(model.n_aug)
    n = model.n_plant
    xa[:n] = 1e-3 * rng.standard_normal(n)
    xa[n:] = 1e-3 * rng.standard_normal(model.n_aug - n)
    w_prev = 0.2 * rng.standard_normal(2)
    T = np.zeros((Hp, 4))
    T[:, 2:] = np.cumsum(1e-3 * rng.standard_normal((Hp, 2)), axis=0)
    return xa, w_prev, T


def test_condensed_prediction_equals_simulation(design: Design) -> None:
    Hp, Hc = 12, 4
    pred = condense(design.model, Hp, Hc)
    rng = np.random.default_rng(3)
    xa, w_prev, _ = _random_problem(design.model, Hp, 3)
    dW = 0.1 * rng.standard_normal(Hc * 2)
    Z, _ = _simulate_z(design.model, xa, w_prev, dW, Hp, Hc)
    Zc = pred.Psi @ xa + pred.Upsilon @ w_prev + pred.Theta @ dW
    np.testing.assert_allclose(Zc, Z, rtol=1e-10, atol=1e-12 * np.abs(Z).max())


@pytest.mark.parametrize("convention", ["matlab", "unsquared"])
def test_unconstrained_move_equals_weighted_least_squares(design: Design,
                                                          convention: str) -> None:
    """Reference: the cost built by simulation as a stacked weighted residual, minimized by
    numpy's least squares (no condensed matrices involved)."""
    s = MpcSettings(Hp=10, Hc=5, weight_convention=convention, eps_abs=1e-10, eps_rel=1e-10,
                    max_iter=100000)
    mpc = CondensedMpc(design.model, s)
    Qd, Rd, Rw = s.quadratic_weights()
    if convention == "matlab":
        np.testing.assert_allclose(Qd, np.array([3000.0, 2000, 4000, 7000]) ** 2)
        np.testing.assert_allclose(Rd, [0.01, 0.01])
    else:
        np.testing.assert_allclose(Qd, [3000.0, 2000, 4000, 7000])
    for seed in range(3):
        xa, w_prev, T = _random_problem(design.model, s.Hp, seed)

        def residual(dW: np.ndarray, xa=xa, w_prev=w_prev, T=T) -> np.ndarray:
            Z, W = _simulate_z(design.model, xa, w_prev, dW, s.Hp, s.Hc)
            return np.concatenate([np.sqrt(np.tile(Qd, s.Hp)) * (Z - T.ravel()),
                                   np.sqrt(np.tile(Rd, s.Hc)) * dW,
                                   np.sqrt(np.tile(Rw, s.Hp)) * W])

        r0 = residual(np.zeros(10))
        J = np.column_stack([residual(e) - r0 for e in np.eye(10)])
        ref = np.linalg.lstsq(J, -r0, rcond=None)[0]
        got = mpc.unconstrained(xa, w_prev, T)
        np.testing.assert_allclose(got, ref, atol=1e-6 * max(1.0, np.abs(ref).max()))
        qp = mpc.solve(xa, w_prev, T, force_qp=True)
        assert qp.status == "solved"
        np.testing.assert_allclose(qp.dW, ref, atol=1e-6 * max(1.0, np.abs(ref).max()))
        fast = mpc.solve(xa, w_prev, T)
        assert fast.status == "unconstrained"
        np.testing.assert_allclose(fast.dtau, ref[:fast.dtau.size], atol=1e-9)


def test_paper_eq29_closed_form(design: Design) -> None:
    """Without the torque term (the paper's Eq. 21): dW = 1/2 H^-1 G, H = Theta'Q Theta + R,
    G = 2 Theta' Q E(k), E(k) = T - Psi x - Upsilon w(k-1); osqp must reproduce it."""
    # osqp stops on ADMM residuals; with no active constraint there is nothing to polish, so
    # the formulation is checked at a tight solver tolerance
    s = MpcSettings(w_tau=(0.0, 0.0), eps_abs=1e-10, eps_rel=1e-10,
                    max_iter=100000)
    mpc = CondensedMpc(design.model, s)
    pred = condense(design.model, s.Hp, s.Hc)
    Qd, Rd, _ = s.quadratic_weights()
    Q = np.diag(np.tile(Qd, s.Hp))
    R = np.diag(np.tile(Rd, s.Hc))
    for seed in range(3):
        xa, w_prev, T = _random_problem(design.model, s.Hp, 10 + seed)
        E = T.ravel() - pred.Psi @ xa - pred.Upsilon @ w_prev
        H = pred.Theta.T @ Q @ pred.Theta + R
        G = 2.0 * pred.Theta.T @ Q @ E
        dW29 = 0.5 * np.linalg.solve(H, G)
        res = mpc.solve(xa, w_prev, T, force_qp=True)
        assert res.status == "solved"
        np.testing.assert_allclose(res.dW, dW29, atol=1e-6 * max(1.0, np.abs(dW29).max()))
        np.testing.assert_allclose(mpc.unconstrained(xa, w_prev, T), dW29, rtol=1e-7,
                                   atol=1e-9)


def test_horizon_settings_are_checked(design: Design) -> None:
    with pytest.raises(ValueError, match="Hc"):
        CondensedMpc(design.model, MpcSettings(Hp=5, Hc=6))
    with pytest.raises(ValueError, match="Hp"):
        CondensedMpc(design.model, MpcSettings(Hp=0, Hc=1))
    with pytest.raises(ValueError):
        CondensedMpc(design.model, MpcSettings(w_z=(1.0, 2.0)))
    with pytest.raises(ValueError):
        CondensedMpc(design.model, MpcSettings(tau_min=(1.0, 1.0), tau_max=(0.0, 0.0)))


def test_constraints_hold_and_unreachable_reference_saturates(home: LinearModel) -> None:
    tau_max, dtau_max = 0.4, 0.05
    s = ControllerSettings(mpc=MpcSettings(tau_min=(-tau_max, -tau_max), tau_max=(tau_max,) * 2,
                                           dtau_min=(-dtau_max,) * 2, dtau_max=(dtau_max,) * 2))
    ctrl = Controller(home, s)
    dm = discretize(home)
    target = dm.y_e + np.array([0.0, 0.0, 0.6, -0.4])  # a 0.6 rad step: needs >> 0.4 N m
    rec = run_linear_loop(ctrl, dm, lambda k: target, 400)
    tau = rec.tau
    assert np.all(np.isfinite(tau))
    assert np.all(np.abs(tau) <= tau_max + 1e-12)
    dtau = np.diff(np.vstack([np.zeros(2), tau]), axis=0)
    assert np.all(np.abs(dtau) <= dtau_max + 1e-12)
    assert not any(st.startswith("fallback") for st in rec.status)
    assert sum(st != "unconstrained" for st in rec.status) > 10  # osqp really was used
    # clean saturation: the torque ramps at the increment limit then sits on the bound
    k_sat = int(np.ceil(tau_max / dtau_max))
    np.testing.assert_allclose(np.abs(tau[k_sat:k_sat + 50, 0]), tau_max, atol=1e-9)
    # (interior ramp steps are osqp iterates, capped at max_iter = 200: within 1% of the limit)
    np.testing.assert_allclose(np.abs(tau[1:k_sat - 1, 0] - tau[:k_sat - 2, 0]), dtau_max,
                               atol=0.01 * dtau_max)


def test_soft_output_bound_limits_vibration(home: LinearModel) -> None:
    dm = discretize(home)
    step = dm.y_e + np.array([0.0, 0.0, 0.05, 0.03])
    free = run_linear_loop(Controller(home, ControllerSettings()), dm, lambda k: step, 300)
    peak = np.abs(free.y[:, 0]).max()
    bound = 0.3 * peak
    s = ControllerSettings(mpc=MpcSettings(z_min=(-bound, -np.inf, -np.inf, -np.inf),
                                           z_max=(bound, np.inf, np.inf, np.inf)))
    ctrl = Controller(home, s)
    rec = run_linear_loop(ctrl, dm, lambda k: step, 300)
    assert not any(st.startswith("fallback") for st in rec.status)
    assert np.abs(rec.y[:, 0]).max() < 0.6 * peak
    assert np.all(np.isfinite(rec.tau))


def test_infeasible_problem_falls_back_to_clipped_previous_torque(design: Design) -> None:
    s = MpcSettings(tau_min=(-1.0, -1.0), tau_max=(1.0, 1.0), dtau_min=(-0.01, -0.01),
                    dtau_max=(0.01, 0.01), max_iter=200)
    mpc = CondensedMpc(design.model, s)
    xa, _, T = _random_problem(design.model, s.Hp, 0)
    w_prev = np.array([5.0, -0.5])  # outside the torque bound, increments too small to return
    res = mpc.solve(xa, w_prev, T)
    assert res.status.startswith("fallback")
    np.testing.assert_allclose(w_prev + res.dtau, [1.0, -0.5])
    assert np.all(np.isfinite(res.dW))


def test_model_swap_equals_fresh_build(home: LinearModel) -> None:
    """set_model rewrites P and A values in the fixed pattern; the result must equal a QP built
    from scratch for the new model (with active constraints, so osqp is exercised)."""
    s = ControllerSettings(mpc=MpcSettings(tau_min=(-0.3, -0.3), tau_max=(0.3, 0.3),
                                           z_min=(-2e-3, -2e-3, -np.inf, -np.inf),
                                           z_max=(2e-3, 2e-3, np.inf, np.inf),
                                           eps_abs=1e-9, eps_rel=1e-9, max_iter=100000))
    d_home = Design.build(home, s)
    other = plant_model(q_e=home.q_e + np.deg2rad([20.0, 15.0]))
    d_other = Design.build(other, s)
    swapped = CondensedMpc(d_home.model, s.mpc)
    swapped.set_model(d_other.model)
    fresh = CondensedMpc(d_other.model, s.mpc)
    for seed in range(3):
        xa, w_prev, T = _random_problem(d_other.model, s.mpc.Hp, seed)
        xa *= 0.1
        T[:, 2:] += 0.05
        a = swapped.solve(xa, 0.2 * w_prev, T, force_qp=True)
        b = fresh.solve(xa, 0.2 * w_prev, T, force_qp=True)
        first = w_prev * 0.2 + a.dW[:w_prev.size]
        assert np.abs(a.slack).max() > 0 or np.any(np.abs(first) > 0.3 - 1e-6)
        assert a.status == b.status == "solved"
        np.testing.assert_allclose(a.dW, b.dW, atol=1e-6)
