"""The exponential Rosenbrock methods of fmu_build.exponential (the measuring tool behind the
integrator's "one step per millisecond" finding): phi functions against their closed forms,
exactness on linear problems with a constant input, and the stated order on a nonlinear one."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla

from fmu_build.exponential import METHODS, phi_functions, step


def _phi_scalar(z: float, k: int) -> float:
    """phi_k(z) by its series (|z| small) or its closed form."""
    if abs(z) < 1e-3:
        return sum(z ** j / math.factorial(j + k) for j in range(12))
    v = math.exp(z)
    for j in range(k):
        v = (v - 1.0 / math.factorial(j)) / z
    return v


def test_phi_functions_match_the_closed_forms_on_a_diagonal_matrix() -> None:
    d = np.array([-40.0, -5.0, -0.7, 1e-4, 0.3, 2.0])
    phis = phi_functions(np.diag(d), 4)
    for k, P in enumerate(phis):
        want = np.array([_phi_scalar(z, k) for z in d])
        # off-diagonal entries are zero; the diagonal agrees to rounding of expm
        np.testing.assert_allclose(np.diag(P), want, rtol=1e-11, atol=1e-15)
        assert np.max(np.abs(P - np.diag(np.diag(P)))) < 1e-14


@pytest.mark.parametrize("method", list(METHODS))
def test_one_step_is_exact_on_a_linear_system_with_a_held_input(method: str) -> None:
    """x' = A x + b: every method must return expm(hA) x + h phi1(hA) b (what makes the class
    attractive for a held torque), also for a stiff, lightly damped A."""
    rng = np.random.default_rng(3)
    n = 8
    # lightly damped oscillators at 50..5000 rad/s plus a stiff overdamped block
    blocks = []
    for w in (50.0, 400.0, 2700.0, 5000.0):
        blocks.append(np.array([[-0.05 * w, -w], [w, -0.05 * w]]))
    T = rng.standard_normal((n, n)) + 3 * np.eye(n)
    A = T @ sla.block_diag(*blocks) @ np.linalg.inv(T)
    b = rng.standard_normal(n)
    x = rng.standard_normal(n)
    h = 1e-3
    phi = phi_functions(h * A, 1)
    exact = phi[0] @ x + h * (phi[1] @ b)
    got = step(method, lambda y: A @ y + b, lambda _y: A, x, h)
    assert np.max(np.abs(got - exact)) <= 1e-10 * np.max(np.abs(exact))


@pytest.mark.parametrize("method", list(METHODS))
def test_order_of_convergence_on_a_damped_pendulum(method: str) -> None:
    """theta'' = -sin(theta) - 0.1 theta' from (1.2, 0) to t = 2: the error falls with the
    stated order (observed over the halvings h = 0.2, 0.1, 0.05 within 0.35 of it)."""
    order = METHODS[method][0]

    def rhs(y: np.ndarray) -> np.ndarray:
        return np.array([y[1], -math.sin(y[0]) - 0.1 * y[1]])

    def jac(y: np.ndarray) -> np.ndarray:
        return np.array([[0.0, 1.0], [-math.cos(y[0]), -0.1]])

    from scipy.integrate import solve_ivp

    y0 = np.array([1.2, 0.0])
    t_end = 2.0
    ref = solve_ivp(lambda _t, y: rhs(y), (0, t_end), y0, rtol=1e-13, atol=1e-14,
                    method="DOP853").y[:, -1]
    errs = []
    for n in (10, 20, 40):
        y = y0.copy()
        for _ in range(n):
            y = step(method, rhs, jac, y, t_end / n)
        errs.append(np.max(np.abs(y - ref)))
    observed = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert all(o > order - 0.35 for o in observed), (method, observed, errs)


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="unknown method"):
        step("exprb9", lambda y: y, lambda y: np.eye(1), np.ones(1), 1e-3)
    with pytest.raises(ValueError, match="step size"):
        step("exprb2", lambda y: y, lambda y: np.eye(1), np.ones(1), 0.0)
    with pytest.raises(ValueError, match="square"):
        phi_functions(np.ones((2, 3)), 1)
