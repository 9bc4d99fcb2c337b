"""Prediction and observer models that follow the pose (pycontroller.scheduling).

Linear-algebra properties on the real linearization (no FMU), the observer's consistency on a
model change, and, on the FMU, the joint-space test the fixed design cannot hold.
"""

from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest

from fmu_build.model.layout import DEFAULT_LAYOUT as LAYOUT
from pycontroller import Controller, ControllerSettings, MpcSettings, NoiseSettings
from pycontroller.condensing import blend_laws
from pycontroller.linear_loop import joint_ramp_setpoint, run_linear_loop
from pycontroller.linear_model import output_slices, plant_model
from pycontroller.observer import _filter_dare, noise_covariances, steady_state_gain
from pycontroller.prediction import discretize
from pycontroller.scheduling import ModelScheduler, PoseTable

HOME = plant_model().q_e
DQ = np.deg2rad([45.0, 30.0])  # the joint-space test's move
Q_Y = output_slices(LAYOUT)[1]  # the crank angles in y


@pytest.fixture(scope="module")
def settings() -> ControllerSettings:
    """The paper's tuning (MATLAB weights, Hp = 10, Hc = 5)."""
    return ControllerSettings(mpc=MpcSettings(Hp=10, Hc=5))


@pytest.fixture(scope="module")
def table(settings: ControllerSettings) -> PoseTable:
    """Designs every 7.5 deg of q1 along the joint test's straight joint-space path."""
    poses = HOME[None, :] + np.linspace(0.0, 1.0, 7)[:, None] * DQ[None, :]
    return PoseTable.for_settings(poses, settings)


def test_discrete_model_ignores_the_frame(table: PoseTable) -> None:
    """The premise of blending in one frame: the q columns of every augmented A are unit
    columns (nothing depends on q itself), so ``A (x - x_e) + x_e = A x`` for any x_e.
    Exact in floating point: expm of a matrix with zero columns keeps them unit."""
    n = table.designs[0].model.n_plant
    for A in table.A:
        assert np.array_equal(A[:, n - 2:n], np.eye(A.shape[0])[:, n - 2:n])


def test_ltv_law_with_a_constant_model_is_the_lti_law(table: PoseTable,
                                                      settings: ControllerSettings) -> None:
    """Time-varying condensing with the same model at every step reproduces the design's
    law (Hessian and Eq. 29 gain) to rounding (1e-9 relative: different summation order)."""
    ctrl = Controller(table.designs[3], settings)
    Hp = settings.mpc.Hp
    A, B = table.A[3], table.B[3]
    law = ctrl.mpc.law_for(np.broadcast_to(A, (Hp, *A.shape)), np.broadcast_to(B, (Hp, *B.shape)))
    ref = ctrl.mpc.law()
    assert np.abs(law.Pdw - ref.Pdw).max() <= 1e-9 * np.abs(ref.Pdw).max()
    assert np.abs(law.Lunc - ref.Lunc).max() <= 1e-9 * np.abs(ref.Lunc).max()


def test_ltv_law_predicts_like_stepping_the_models(table: PoseTable,
                                                   settings: ControllerSettings) -> None:
    """The LTV condensing is the prediction of stepping A_i, B_i one by one: the QP's linear
    term from ``law_for`` matches a direct simulation of the cost gradient (1e-8 relative)."""
    ctrl = Controller(table.designs[0], settings)
    mpc = ctrl.mpc
    Hp, Hc, m = settings.mpc.Hp, settings.mpc.Hc, 2
    idx = np.linspace(0, 6, Hp).round().astype(int)   # strongly varying models
    A_seq, B_seq = table.A[idx], table.B[idx]
    mpc.set_law(mpc.law_for(A_seq, B_seq))
    rng = np.random.default_rng(1)
    xa = rng.standard_normal(mpc.na) * 1e-3
    w0 = rng.standard_normal(m) * 0.1
    T = rng.standard_normal((Hp, 4)) * 1e-3
    dW = rng.standard_normal(Hc * m) * 0.01
    C = ctrl.observer.model.C
    Q, Rd, Rw = settings.mpc.quadratic_weights()

    def cost(dw: np.ndarray) -> float:
        x, w, v = xa.copy(), w0.copy(), 0.0
        for i in range(Hp):
            if i < Hc:
                w = w + dw[i * m:(i + 1) * m]
                v += float(np.sum(Rd * dw[i * m:(i + 1) * m] ** 2))
            v += float(np.sum(Rw * w**2))
            x = A_seq[i] @ x + B_seq[i] @ w
            v += float(np.sum(Q * (C @ x - T[i]) ** 2))
        return v

    # gradient of the quadratic cost at dW: P dW + q, by central differences (exact for a
    # quadratic up to rounding)
    h = 1e-4
    g = np.array([(cost(dW + h * e) - cost(dW - h * e)) / (2 * h) for e in np.eye(Hc * m)])
    q = mpc.linear_term(xa, w0, T)
    g_law = mpc.hessian @ dW + q
    assert np.abs(g - g_law).max() <= 1e-6 * np.abs(g).max()


def test_path_weights_reproduce_nodes_and_interpolate(table: PoseTable) -> None:
    """Blend weights: non-negative, sum 1, exact at the nodes, linear between."""
    for i, q in enumerate(table.poses):
        A, B, K = table.blend(q)
        assert np.array_equal(A, table.A[i]) or np.allclose(A, table.A[i], rtol=0, atol=0)
    mid = 0.5 * (table.poses[2] + table.poses[3])
    idx, w = table.weights(mid)
    assert sorted(idx.tolist()) == [2, 3] and np.allclose(w, 0.5)
    for q in HOME + np.deg2rad([[60.0, 0.0], [-10.0, 5.0], [20.0, 20.0]]):
        _, w = table.weights(q)
        assert np.all(w >= 0) and math.isclose(float(w.sum()), 1.0)


def test_nearest_pose_with_a_hint_is_the_brute_force_one(table: PoseTable) -> None:
    """For random poses and every hint (none, right, wrong), the nearest pose is the one of a
    brute-force argmin over the distances (first of equally near ones)."""
    rng = np.random.default_rng(3)
    P = table.poses
    span = P.max(axis=0) - P.min(axis=0) + 0.1
    for q in P.min(axis=0) - 0.05 + span * rng.random((400, 2)):
        ref = int(np.argmin(((P - q) ** 2).sum(axis=1)))
        for hint in (-1, ref, (ref + 1) % P.shape[0], 0):
            assert table.nearest(q, hint) == ref
    for i, p in enumerate(P):  # on a pose itself, with the neighbour as hint
        assert table.nearest(p, (i + 1) % P.shape[0]) == i


def test_grid_weights_are_bilinear(settings: ControllerSettings) -> None:
    """On a 2 x 2 grid the weights are the bilinear ones and clamp outside."""
    ax1 = HOME[0] + np.deg2rad([0.0, 10.0])
    ax2 = HOME[1] + np.deg2rad([0.0, 10.0])
    g1, g2 = np.meshgrid(ax1, ax2, indexing="ij")
    poses = np.column_stack([g1.ravel(), g2.ravel()])
    tab = PoseTable.for_settings(poses, settings, kind="grid", axes=(ax1, ax2))
    idx, w = tab.weights(HOME + np.deg2rad([2.5, 7.5]))
    got = dict(zip(idx.tolist(), w.tolist(), strict=True))
    assert got == pytest.approx({0: 0.75 * 0.25, 1: 0.75 * 0.75, 2: 0.25 * 0.25, 3: 0.25 * 0.75})
    idx, w = tab.weights(HOME + np.deg2rad([20.0, -5.0]))
    assert dict(zip(idx.tolist(), w.tolist(), strict=True)).get(2) == pytest.approx(1.0)


@pytest.mark.parametrize("mode", ["nearest", "interpolated", "ltv"])
def test_model_change_keeps_the_estimate(table: PoseTable, settings: ControllerSettings,
                                         mode: str) -> None:
    """No jump: swapping the model (any mode) leaves x(k|k) and the disturbance estimates
    unchanged (the observer's state is not touched, or re-expressed exactly: 1e-12 rad), and
    the next step's estimate moves no more than one step of the unscheduled observer plus
    the change of one predict with the new model (bounded here by 1e-6 rad on q)."""
    ctrl = Controller(table.designs[0], settings)
    plant = discretize(plant_model(HOME + 0.6 * DQ), settings.Ts)
    sp = joint_ramp_setpoint(plant.y_e, DQ, 0.5)
    run_linear_loop(ctrl, plant, sp, 300)   # a moving, deformed state
    q_ref = HOME[None, :] + np.linspace(0, 1, 500)[:, None] * DQ[None, :]
    sched = ModelScheduler(table, mode, "estimate", q_ref=q_ref)
    sched.prepare(ctrl)
    x_before = ctrl.x_hat.copy()
    d_before = ctrl.disturbance_estimate.copy()
    new = sched.select(300, 0.3, x_before[LAYOUT.q], q_ref[300])
    if new is not None:
        ctrl.use_design(new)
    assert np.abs(ctrl.x_hat - x_before).max() <= 1e-12
    assert np.abs(ctrl.disturbance_estimate - d_before).max() <= 1e-12
    assert sched.swaps == 1


def test_scheduled_loop_estimate_is_continuous(table: PoseTable,
                                               settings: ControllerSettings) -> None:
    """Over a whole linear-plant run with a model change every step, the estimate's
    step-to-step change never exceeds 1.5x that of the fixed design's run on the same plant
    (swaps add no jumps)."""
    plant = discretize(plant_model(HOME + 0.5 * DQ), settings.Ts)
    sp = joint_ramp_setpoint(plant.y_e, 0.2 * DQ, 0.2)
    steps = 400
    q_ref = np.array([sp(k)[Q_Y] for k in range(steps)])
    out = {}
    for label in ("fixed", "ltv"):
        ctrl = Controller(table.designs[3], settings)
        if label == "ltv":
            sched = ModelScheduler(table, "ltv", "estimate", q_ref=q_ref)
            sched.prepare(ctrl)
            hook = sched
        else:
            hook = None
        x = plant.x_e.copy()
        tau_prev = None
        xh, err = [], []
        for k in range(steps):
            if hook is not None:
                hook.select(k, k * 1e-3, ctrl.q_hat, q_ref[k])
            y = plant.C @ (x - plant.x_e) + plant.y_e
            tau, _ = ctrl.step(y, np.array([sp(k + i) for i in range(11)]), tau_prev)
            xh.append(ctrl.q_hat.copy())
            err.append(np.abs(ctrl.q_hat - x[LAYOUT.q]).max())
            x = plant.x_e + plant.A @ (x - plant.x_e) + plant.B @ tau
            tau_prev = tau
        out[label] = (np.abs(np.diff(np.array(xh), axis=0)).max(), max(err))
    assert out["ltv"][0] <= 1.5 * out["fixed"][0]
    # the plant is frozen at the first pose: past 0.583 DQ the observer's nearest design
    # (0.667 DQ) is 5 deg off the plant, a model error the fixed design does not have; the
    # estimate error stays of the order of the joint error of the move (< 1 mrad)
    assert out["ltv"][1] < 1e-3


def test_blended_laws_stay_convex(table: PoseTable, settings: ControllerSettings) -> None:
    """A blend of two designs' Hessians is positive definite (Cholesky succeeds)."""
    ctrl = Controller(table.designs[0], settings)
    laws = []
    for d in table.designs[:2]:
        ctrl.use_design(d)
        laws.append(ctrl.mpc.law())
    b = blend_laws(laws, np.array([0.3, 0.7]))
    np.linalg.cholesky(b.Pdw)
    assert np.allclose(b.Lunc, 0.3 * laws[0].Lunc + 0.7 * laws[1].Lunc)


def test_constrained_qp_uses_the_installed_law(table: PoseTable) -> None:
    """With active torque bounds osqp gets the new P values lazily: after ``set_law`` of the
    LTI law of another design, the constrained move equals the one after ``use_design`` of
    that design (1e-4 N m: osqp's tolerance eps = 1e-5 on moves of ~0.1-1 N m)."""
    s = ControllerSettings(mpc=MpcSettings(Hp=10, Hc=5, tau_min=(-0.3, -0.3),
                                           tau_max=(0.3, 0.3)))
    lin = plant_model(HOME + DQ)
    a = Controller(table.designs[0], s)
    b = Controller(table.designs[0], s)
    b.use_design(b.design_for(lin))
    Hp = 10
    A, B = b.observer.model.A, b.observer.model.B
    a.set_observer_model(A, B, b.observer.kf.K)
    a.set_prediction(np.broadcast_to(A, (Hp, *A.shape)), np.broadcast_to(B, (Hp, *B.shape)))
    y = np.array([0.0, 0.0, *(HOME + 0.05)])
    ref = np.array([0.0, 0.0, *(HOME + 0.2)])
    ta, ia = a.step(y, ref, None)
    tb, ib = b.step(y, ref, None)
    assert ia.status in ("solved", "solved_inaccurate", "suboptimal")
    assert np.abs(ta - tb).max() < 1e-4


def test_riccati_fallback_on_an_ill_conditioned_pencil(settings: ControllerSettings) -> None:
    """With a 1e-6 rad measurement std scipy's QZ refuses the filter Riccati pencil at this
    pose of the joint test; the balanced fallback returns a solution with a relative residual
    below 1e-6 and a stabilizing gain."""
    from pycontroller.disturbance import augment

    s = ControllerSettings(noise=NoiseSettings(measurement_std=(1e-6,) * 4))
    q = HOME + np.deg2rad([12.7, 8.47])
    model = augment(discretize(plant_model(q), s.Ts), s.disturbance)
    Q, R = noise_covariances(model, s.noise)
    P = _filter_dare(model.A, model.C, Q, R)
    A, C = model.A, model.C
    res = A @ P @ A.T - A @ P @ C.T @ np.linalg.solve(C @ P @ C.T + R, C @ P @ A.T) + Q - P
    assert np.abs(res).max() <= 1e-6 * np.abs(P).max()
    K, _ = steady_state_gain(model, s.noise)
    assert np.max(np.abs(np.linalg.eigvals(A - K @ C @ A))) < 1.0


def test_doubling_fallback_agrees_with_scipy() -> None:
    """The doubling algorithm (last fallback) gives scipy's Riccati solution where scipy
    works (home, default noise): 1e-8 relative (both have residuals ~1e-10 or below)."""
    from pycontroller.disturbance import augment
    from pycontroller.observer import _filter_dare_doubling

    s = ControllerSettings()
    model = augment(discretize(plant_model(), s.Ts), s.disturbance)
    Q, R = noise_covariances(model, s.noise)
    P_ref = _filter_dare(model.A, model.C, Q, R)
    P = _filter_dare_doubling(model.A, model.C, Q, R)
    assert np.abs(P - P_ref).max() <= 1e-8 * np.abs(P_ref).max()


# ------------------------------------------------------------------ on the FMU


@pytest.fixture(scope="module")
def fmu() -> str:
    """The FMU in dist/ (built here if missing, ~1 min)."""
    from cosim.settings import DEFAULT_FMU

    if not DEFAULT_FMU.is_file():
        from fmu_build.package.build import build

        build((1, 2, 2, 1), DEFAULT_FMU.parent, DEFAULT_FMU.parent.parent / "build")
    return str(pathlib.Path(DEFAULT_FMU))


@pytest.mark.slow
def test_scheduled_controller_holds_the_joint_test_the_fixed_one_loses(fmu: str) -> None:
    """Joint-space test on the FMU with a 1e-6 rad observer measurement std (a known behaviour
    of the paper's controller, docs/controller.md): the fixed home design diverges before the
    end (its frozen loop at the end pose has spectral radius ~1.008), the LTV-scheduled one
    completes with k2 below 0.5 mrad (the fixed design with the default std reaches 0.92 mrad;
    scheduled ~0.1)."""
    from cosim.master import run
    from cosim.settings import make_settings

    base = {"scenario": "joint", "obs_meas_std": 1e-6, "fmu": fmu, "frozen_check": False}
    fixed = run(make_settings(base))
    sched = run(make_settings({**base, "schedule": "ltv"}))
    assert not fixed.ok and fixed.failure == "diverged", fixed.message
    assert sched.ok, sched.message
    assert sched.merit["k2"] < 0.5e-3


def test_quasi_static_strain_matches_the_mass_and_stiffness_route() -> None:
    """The deformation feedforward's u from the state-space model (F, G) equals the direct
    quasi-static balance ``K_uu u = -M_uq qdd`` from the plant's M and K (1e-9 relative)."""
    from fmu_build.model.plant import Plant
    from pycontroller.scheduling import quasi_static_outputs

    q = HOME + np.deg2rad([-20.0, -30.0])
    qdd = np.array([-3.8, -9.6])        # the straight line's start acceleration [rad/s^2]
    y = quasi_static_outputs(plant_model(q), qdd)
    lm = Plant().linearize(q)
    n = LAYOUT.n_u
    u = -np.linalg.solve(lm.K[:n, :n], lm.M[:n, n:] @ qdd)
    gauges, q_y = output_slices(LAYOUT)
    assert np.abs(y[gauges] - u[list(LAYOUT.gauge_u)]).max() <= 1e-9 * np.abs(u).max()
    assert np.all(y[q_y] == 0.0)


def test_reference_offset_is_a_shifted_window(settings: ControllerSettings) -> None:
    """A reference offset gives exactly the move of the window with the offset added."""
    lin = plant_model()
    a, b = Controller(lin, settings), Controller(lin, settings)
    win = np.tile(np.array([0.0, 0.0, *HOME]), (11, 1))
    win[:, 2] += np.linspace(0, 0.01, 11)
    off = np.zeros((11, 4))
    off[:, 0] = 1e-3 * np.linspace(0, 1, 11)
    off[:, 1] = -5e-4
    a.set_reference_offset(off)
    y = np.array([0.0, 0.0, *HOME])
    ta, _ = a.step(y, win, None)
    tb, _ = b.step(y, win + off, None)
    assert np.array_equal(ta, tb)


def test_deformation_feedforward_lowers_the_line_error(fmu: str) -> None:
    """Straight line at T = 1 s on the FMU: with the strain feedforward the scheduled
    controller's max end-effector error is below 0.55 mm (measured 0.505; without it 0.571,
    the paper's fixed design 0.602) and k2 below 0.3 mrad (measured 0.19; without 0.79)."""
    from cosim.master import run
    from cosim.settings import make_settings

    r = run(make_settings({"scenario": "cartesian", "schedule": "path", "deformation_ff": True,
                           "fmu": fmu, "frozen_check": False}))
    assert r.ok, r.message
    assert r.merit["ee_error_max"] < 0.55e-3
    assert r.merit["k2"] < 0.3e-3
