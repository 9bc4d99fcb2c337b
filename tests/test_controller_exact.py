"""The exact solver of the hard-bounded QP and the constraint-activity gate (pycontroller).

The active-set method, in both implementations (numpy, :mod:`pycontroller.active_set`, and
the C kernel, :mod:`pycontroller.qp_kernel`), is checked against independent solvers (scipy's
SLSQP on random QPs, qpOASES on the MPC's own QPs) and by the KKT conditions; the gate sends a
step to the solver exactly when the unconstrained move violates a bound, and otherwise returns
the law's move.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from pycontroller import Controller, ControllerSettings, Design, MpcSettings
from pycontroller.active_set import ActiveSetQp
from pycontroller.linear_model import LinearModel, plant_model
from pycontroller.mpc import CondensedMpc
from pycontroller.observer import KalmanObserver
from pycontroller.qp_kernel import CFLAGS, SOURCE, CompiledActiveSet, compiler
from pycontroller.qp_kernel import load as load_kernel
from pycontroller.qp_reference import ReferenceQp, kkt_residuals

METHODS = ("numpy", "compiled")


def _random_qp(rng: np.random.Generator, n: int, r: int, decades: float = 6.0):
    """A strictly convex QP with r random rows, feasible at 0 (b > 0), and a Hessian with
    eigenvalues over ``decades`` decades (6: ill-conditioned like the MPC's)."""
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    P = Q @ np.diag(np.logspace(0, decades, n)) @ Q.T
    q = np.sqrt(np.diag(P)) * rng.standard_normal(n)  # unconstrained optimum of size ~1
    A = rng.standard_normal((r, n))
    b = rng.uniform(0.1, 1.0, r)
    return P, q, A, b


def _solve(P, q, A, b, method="numpy"):  # noqa: ANN001, ANN202
    if method == "compiled":
        assert load_kernel() is not None, "the QP kernel did not build"
        solver = CompiledActiveSet.for_rows(A)
    else:
        solver = ActiveSetQp(A)
    solver.set_hessian_inverse(np.linalg.inv(P), owner=P)
    x_u = -np.linalg.solve(P, q)
    x = solver.solve(x_u, A @ x_u - b)
    return solver, x


def _mpc(s: MpcSettings, design: Design, method: str) -> CondensedMpc:
    mpc = CondensedMpc(design.model, s)
    if method == "numpy":
        mpc.use_numpy_exact()
    assert mpc.exact_method == method
    return mpc


def test_kernel_compiles_without_warnings(tmp_path) -> None:  # noqa: ANN001
    """The C kernel is C99 and clean under -Wall -Wextra -pedantic (warnings as errors)."""
    cc = compiler()
    assert cc is not None
    import subprocess

    res = subprocess.run([*cc.split(), *CFLAGS, "-pedantic", "-Werror", "-o",
                          str(tmp_path / "k.so"), str(SOURCE), "-lm"],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("seed", range(12))
def test_active_set_meets_kkt_and_matches_slsqp(seed: int, method: str) -> None:
    """Random QPs with 8 variables and 24 rows (several active): the KKT conditions hold to
    rounding, and SLSQP (an independent sequential method) reaches the same optimum to its
    own accuracy (1e-6 relative on the cost; Hessian over 3 decades, where SLSQP's line
    search converges)."""
    rng = np.random.default_rng(seed)
    P, q, A, b = _random_qp(rng, 8, 24, decades=3.0)
    solver, x = _solve(P, q, A, b, method)
    assert x is not None
    nu = np.zeros(A.shape[0])
    nu[solver.active] = solver.nu
    kkt = kkt_residuals(P, q, A, b, x, nu)
    scale = np.abs(q).max()
    assert kkt.primal <= 1e-12 and kkt.dual == 0.0
    assert kkt.stationarity <= 1e-9 * scale and kkt.complementarity <= 1e-9 * scale
    assert solver.active.size > 0  # the test exercises active rows

    def cost(z: np.ndarray) -> float:
        return float(0.5 * z @ P @ z + q @ z)

    ref = minimize(cost, np.zeros(8), jac=lambda z: P @ z + q, method="SLSQP",
                   constraints=[{"type": "ineq", "fun": lambda z: b - A @ z,
                                 "jac": lambda z: -A}],
                   options={"ftol": 1e-12, "maxiter": 500})
    assert np.max(A @ ref.x - b) <= 1e-8  # SLSQP's point is feasible
    assert cost(x) <= ref.fun + 1e-9 * abs(ref.fun)  # never worse than SLSQP
    assert abs(cost(x) - ref.fun) <= 1e-6 * abs(ref.fun)
    np.testing.assert_allclose(x, ref.x, rtol=0, atol=1e-4)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("seed", range(6))
def test_active_set_matches_qpoases_on_box_problems(seed: int, method: str) -> None:
    """Box-constrained QPs (rows +-I) of 20 variables: the same optimum as qpOASES to
    1e-9 of the unconstrained move's size."""
    rng = np.random.default_rng(100 + seed)
    n = 20
    P, q, _, _ = _random_qp(rng, n, 1)
    A = np.vstack([np.eye(n), -np.eye(n)])
    x_u = -np.linalg.solve(P, q)
    half = 0.5 * np.abs(x_u).max()
    b = np.full(2 * n, half)
    solver, x = _solve(P, q, A, b, method)
    x_ref, _ = ReferenceQp(n, 2 * n).solve(P, q, A, b)
    assert x is not None and solver.active.size > 0
    np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-9 * np.abs(x_u).max())


@pytest.mark.parametrize("method", METHODS)
def test_active_set_reports_infeasible_rows(method: str) -> None:
    """x <= -1 and -x <= -1 (x >= 1): no solution, and the method says so (None)."""
    P = np.eye(1)
    q = np.zeros(1)
    A = np.array([[1.0], [-1.0]])
    b = np.array([-1.0, -1.0])
    _, x = _solve(P, q, A, b, method)
    assert x is None


@pytest.fixture(scope="module")
def home() -> LinearModel:
    return plant_model()


def _bounded(**kw: object) -> MpcSettings:
    return MpcSettings(Hp=20, Hc=10, tau_min=(-1.5, -1.5), tau_max=(1.5, 1.5),
                       dtau_min=(-0.2, -0.2), dtau_max=(0.2, 0.2), **kw)


@pytest.mark.parametrize("method", METHODS)
def test_gate_unconstrained_step_equals_the_law(home: LinearModel, method: str) -> None:
    """A step whose unconstrained move meets every bound returns exactly the law's move
    (no solver), and a step that violates a bound goes to the exact solver, whose move
    equals qpOASES's on the same QP to 1e-9 N m and differs from the law's."""
    s = _bounded()
    design = Design.build(home, ControllerSettings(mpc=s))
    mpc = _mpc(s, design, method)
    xa = np.zeros(mpc.na)
    w_prev = np.zeros(2)
    T = np.zeros((s.Hp, mpc.nz))
    T[:, 2:] = 1e-4  # a small crank step: far inside the bounds
    res = mpc.solve(xa, w_prev, T)
    v = np.concatenate([xa, w_prev, T.ravel()])
    law_dW = mpc.law().Lunc @ v
    assert res.status == "unconstrained" and res.iterations == 0
    np.testing.assert_array_equal(res.dW, law_dW)
    np.testing.assert_array_equal(res.dtau, law_dW[:2])
    T[:, 2:] = 0.05  # a step that needs more than 0.2 N m per sample
    res = mpc.solve(xa, w_prev, T)
    v = np.concatenate([xa, w_prev, T.ravel()])
    law_dW = mpc.law().Lunc @ v
    assert np.abs(law_dW[:2]).max() > 0.2  # the law's move violates the increment bound
    assert res.status == "solved" and mpc.solver_calls == 0
    qp = mpc.hard_bound_qp()
    x_ref, nu_ref = ReferenceQp(mpc.nd, qp.A.shape[0]).solve(qp.P, qp.q, qp.A, qp.b)
    np.testing.assert_allclose(res.dW, x_ref, rtol=0, atol=1e-9)
    assert np.abs(res.dtau).max() <= 0.2 and np.any(nu_ref > 0)


def test_a_law_met_for_the_first_time_solves_like_an_installed_one(home: LinearModel) -> None:
    """A law the compiled kernel has not seen (a blend, a time-varying step's) is gated
    before its matrices are formed: on an unconstrained step none are formed and the move is
    the law's; on a constrained step they are formed and the move equals the one of the
    installed law's solve to 1e-12 N m, and qpOASES's to 1e-9 N m."""
    import dataclasses

    s = _bounded()
    design = Design.build(home, ControllerSettings(mpc=s))
    mpc = _mpc(s, design, "compiled")
    xa, w_prev = np.zeros(mpc.na), np.zeros(2)
    law = mpc.law()
    for target, constrained in ((1e-4, False), (0.05, True)):
        T = np.zeros((s.Hp, mpc.nz))
        T[:, 2:] = target
        mpc.set_law(law)
        ref = mpc.solve(xa, w_prev, T)
        fresh = dataclasses.replace(law)  # the same numbers in a new law object
        mpc.set_law(fresh)
        kernel = mpc._kernel
        assert kernel is not None and not kernel.use_would_hit(fresh)
        res = mpc.solve(xa, w_prev, T)
        assert kernel.use_would_hit(fresh) == constrained
        assert res.status == ref.status == ("solved" if constrained else "unconstrained")
        np.testing.assert_allclose(res.dW, ref.dW, rtol=0, atol=1e-12)
        if constrained:
            qp = mpc.hard_bound_qp()
            x_ref, _ = ReferenceQp(mpc.nd, qp.A.shape[0]).solve(qp.P, qp.q, qp.A, qp.b)
            np.testing.assert_allclose(res.dW, x_ref, rtol=0, atol=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("method", METHODS)
def test_exact_and_osqp_agree_along_a_loop(home: LinearModel, method: str) -> None:
    """A closed loop of 600 steps on the linear plant with the bounds active for a good part
    of it: on every constrained step the exact move equals qpOASES's to 1e-9 N m; osqp at
    tight tolerances agrees to 1e-6 N m; the two implementations of the exact method give
    the same torques to 1e-9 N m."""
    from pycontroller.bench import back_and_forth
    from pycontroller.prediction import discretize

    s = _bounded()
    cs = ControllerSettings(mpc=s)
    plant = discretize(home, cs.Ts)
    ctrl = Controller(home, cs)
    if method == "numpy":
        ctrl.mpc.use_numpy_exact()
    other = Controller(home, cs)
    if method == "compiled":
        other.mpc.use_numpy_exact()
    assert ctrl.mpc.exact_method == method and other.mpc.exact_method != method
    tight = Controller(home, ControllerSettings(mpc=_bounded(
        qp_method="solver", eps_abs=1e-10, eps_rel=1e-10, max_iter=10000)))
    ref = ReferenceQp(ctrl.mpc.nd, 4 * ctrl.mpc.nd)
    sp = back_and_forth(plant.y_e, cs.Ts)
    x = plant.x_e.copy()
    tau_prev = None
    constrained = 0
    for k in range(600):
        y = plant.y_e + plant.C @ (x - plant.x_e)
        win = np.array([sp(k + i) for i in range(s.Hp + 1)])
        tau, info = ctrl.step(y, win, tau_prev)
        tau_t, info_t = tight.step(y, win, tau_prev)
        tau_o, info_o = other.step(y, win, tau_prev)
        assert info_o.status == info.status
        np.testing.assert_allclose(tau_o, tau, rtol=0, atol=1e-9)
        if info.status != "unconstrained":
            constrained += 1
            qp = ctrl.mpc.hard_bound_qp()
            x_ref, _ = ref.solve(qp.P, qp.q, qp.A, qp.b)
            d_ref = ctrl.mpc.clip_first_move(x_ref, qp.w_prev_dev)
            np.testing.assert_allclose(tau - qp.w_prev_dev - plant.tau_e, d_ref, atol=1e-9)
            np.testing.assert_allclose(tau_t, tau, atol=1e-6)
        x = plant.x_e + plant.A @ (x - plant.x_e) + plant.B @ tau
        tau_prev = tau
    assert constrained > 100
    assert ctrl.mpc.solver_calls == 0


def test_fused_observer_equals_filterpy_steps(home: LinearModel) -> None:
    """The fused steady-state step gives filterpy's predict_steadystate + update_steadystate
    to 1e-12 of the state's size, with the same innovation."""
    from filterpy.kalman import KalmanFilter

    design = Design.build(home, ControllerSettings())
    model = design.model
    obs = KalmanObserver(model, gain=design.gain)
    kf = KalmanFilter(dim_x=model.n_aug, dim_z=model.C.shape[0], dim_u=2)
    kf.F, kf.B, kf.H, kf.K = model.A, model.B, model.C, design.gain[0]
    kf.x = np.zeros((model.n_aug, 1))
    rng = np.random.default_rng(5)
    y_e, tau_e = model.base.y_e, model.base.tau_e
    for k in range(200):
        y = y_e + 1e-3 * rng.standard_normal(y_e.size)
        tau = tau_e + 0.1 * rng.standard_normal(2)
        x = obs.step(y, None if k == 0 else tau)
        if k:
            kf.predict_steadystate(u=(tau - tau_e).reshape(-1, 1))
        kf.update_steadystate((y - y_e).reshape(-1, 1))
        scale = np.abs(kf.x).max()
        np.testing.assert_allclose(x, kf.x[:, 0], rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(obs.innovation, kf.y[:, 0], rtol=0, atol=1e-12 * scale)
