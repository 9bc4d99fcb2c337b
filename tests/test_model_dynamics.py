"""Plant model: physical laws of the nonlinear dynamics and the linearization.

Integrations use scipy's solve_ivp at rtol 1e-10 on the compiled model functions.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from reference import rigid_fivebar as rfb
from scipy.integrate import solve_ivp

from fmu_build.model.convergence import convergence_table
from fmu_build.model.kinematics import home_q
from fmu_build.model.params import Params
from fmu_build.model.plant import Plant

UNDAMPED = Params(alpha=0.0, beta=0.0)


def _energy_run(plant: Plant, qd0, t_end: float, params: Params = UNDAMPED):
    x0 = plant.state(qd=qd0)
    sol = solve_ivp(lambda t, x: plant.rhs(x, [0.0, 0.0], params), (0.0, t_end), x0,
                    method="DOP853", rtol=1e-10, atol=1e-10, t_eval=np.linspace(0, t_end, 101))
    assert sol.status == 0, sol.message
    E = np.array([plant.energy(x, params) for x in sol.y.T])
    return E


@pytest.mark.slow
def test_consistent_formulation_conserves_energy(plant_consistent: Plant) -> None:
    """alpha = beta = 0, tau = 0, from home with qd = (2, -1) rad/s: |dE|/E <= 1e-9 over 1 s."""
    E = _energy_run(plant_consistent, [2.0, -1.0], 1.0)
    drift = np.abs(E - E[0]).max() / E[0]
    assert drift < 1e-9, drift


@pytest.mark.slow
def test_erls_energy_drift_is_nonzero_and_shrinks_with_speed(plant_erls: Plant) -> None:
    """The published form neglects terms of first order in u (times qdot^2, qdot^3): its energy
    is not conserved, and the relative drift falls faster than the speed does."""
    drifts = []
    for s in (1.0, 0.5, 0.25):
        E = _energy_run(plant_erls, [2.0 * s, -1.0 * s], 0.4)
        drifts.append(np.abs(E - E[0]).max() / E[0])
    assert drifts[0] > 1e-7, drifts  # clearly above integration error (1e-12 for consistent)
    assert drifts[1] < 0.5 * drifts[0] and drifts[2] < 0.5 * drifts[1], drifts


def _pulse(t: float) -> np.ndarray:
    """Impulse test torques: tau1 = 0.5 N.m on [0, 10) ms, tau2 = -0.5 N.m on [20, 30) ms."""
    return np.array([0.5 if t < 0.010 else 0.0, -0.5 if 0.020 <= t < 0.030 else 0.0])


PULSE_BREAKS = (0.0, 0.010, 0.020, 0.030)


def _integrate_piecewise(fun, x0, t_end, method, **kw):
    """Integrate across the torque discontinuities segment by segment."""
    edges = [*PULSE_BREAKS, t_end]
    ts, xs = [], []
    x = np.asarray(x0, float)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        mid = 0.5 * (a + b)
        tau = _pulse(mid)
        t_eval = np.linspace(a, b, max(3, int(round((b - a) / 0.005)) + 1))
        sol = solve_ivp(lambda t, y, tau=tau: fun(t, y, tau), (a, b), x, method=method,
                        t_eval=t_eval, **kw)
        assert sol.status == 0, sol.message
        ts.append(sol.t)
        xs.append(sol.y.T)
        x = sol.y[:, -1]
    return np.concatenate(ts), np.vstack(xs)


@pytest.mark.slow
def test_work_energy_theorem_consistent(plant_consistent: Plant) -> None:
    """No damping: E(t) - E(0) = int tau . qdot dt to 1e-9 of the work."""
    pl = plant_consistent
    nz = pl.n_z

    def fun(t, y, tau):
        x = y[:-1]
        return np.append(pl.rhs(x, tau, UNDAMPED), tau @ x[nz - 2:nz])

    y0 = np.append(pl.state(), 0.0)
    _, Y = _integrate_piecewise(fun, y0, 0.3, "DOP853", rtol=1e-10, atol=1e-12)
    E = np.array([pl.energy(y[:-1], UNDAMPED) for y in Y])
    W = Y[:, -1]
    assert abs(W).max() > 1e-4  # the pulses do real work
    err = np.abs(E - E[0] - W).max() / abs(W).max()
    assert err < 1e-9, err


@pytest.mark.slow
def test_rigid_limit_follows_rigid_fivebar(plant_erls: Plant) -> None:
    """E x 1e4: the crank angles under the pulse test follow the rigid model to 1e-5 rad."""
    stiff = Params().with_(E=200e9 * 1e4)
    pl = plant_erls

    def fun(t, x, tau):
        return pl.rhs(x, tau, stiff)

    def jac(t, x, tau):
        return pl.jacobian(x, tau, stiff)

    edges = [*PULSE_BREAKS, 0.5]
    x = pl.state()
    qs, ts = [], []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        tau = _pulse(0.5 * (a + b))
        t_eval = np.linspace(a, b, max(3, int(round((b - a) / 0.005)) + 1))
        sol = solve_ivp(fun, (a, b), x, method="Radau", rtol=1e-9, atol=1e-12, t_eval=t_eval,
                        jac=jac, args=(tau,))
        assert sol.status == 0, sol.message
        qs.append(sol.y[-2:].T)
        ts.append(sol.t)
        x = sol.y[:, -1]
    t = np.concatenate(ts)
    q = np.vstack(qs)
    t, keep = np.unique(t, return_index=True)  # segment ends appear twice
    q = q[keep]
    t_r, q_r, _ = rfb.simulate(home_q(), [0.0, 0.0], lambda tt: _pulse(tt), t, rtol=1e-11)
    err = np.abs(q - q_r).max()
    assert np.abs(q - q[0]).max() > 1e-2  # the mechanism really moved
    assert err < 1e-5, err


@pytest.mark.parametrize("formulation", ["erls", "consistent"])
def test_linearization_equals_finite_difference_jacobian(formulation: str, plant_erls: Plant,
                                                         plant_consistent: Plant) -> None:
    pl = plant_erls if formulation == "erls" else plant_consistent
    lin = pl.linearize()
    x0 = lin.x_e
    nx = pl.n_x
    Jfd = np.zeros((nx, nx))
    for i in range(nx):
        h = 1e-6 * max(1.0, abs(x0[i]))
        e = np.zeros(nx)
        e[i] = h
        Jfd[:, i] = (pl.rhs(x0 + e, [0, 0]) - pl.rhs(x0 - e, [0, 0])) / (2 * h)
    # central differences: error O(h^2 f''') ~ 1e-9 relative; 1e-6 is the bound docs/model.md states
    rel = np.abs(lin.F - Jfd).max() / np.abs(lin.F).max()
    assert rel < 1e-6, rel
    # G: response to a unit torque
    Gfd = np.column_stack([(pl.rhs(x0, e) - pl.rhs(x0, [0, 0])) for e in np.eye(2)])
    np.testing.assert_allclose(lin.G, Gfd, rtol=1e-9, atol=1e-9 * np.abs(lin.G).max())


def test_linearizations_of_both_formulations_are_identical(plant_erls: Plant,
                                                           plant_consistent: Plant) -> None:
    q = home_q() + np.array([0.3, -0.2])
    a, b = plant_erls.linearize(q), plant_consistent.linearize(q)
    np.testing.assert_allclose(b.F, a.F, rtol=1e-9, atol=1e-9 * np.abs(a.F).max())
    np.testing.assert_allclose(b.G, a.G, rtol=1e-9, atol=1e-12)


def test_undamped_linearization_has_exactly_two_rigid_modes(plant_erls: Plant) -> None:
    lin = plant_erls.linearize(params=UNDAMPED)
    w2 = sla.eigh(0.5 * (lin.K + lin.K.T), lin.M, eigvals_only=True)
    tol = 1e-9 * w2.max()
    assert (np.abs(w2) < tol).sum() == 2
    assert (w2 > tol).sum() == plant_erls.n_u
    # F_lin: null(F) = {(0, p): K p = 0}, so eigenvalue 0 has geometric multiplicity 2 (the
    # rigid DOFs) and algebraic multiplicity 4 (q and qdot); all others on the imaginary axis
    ev = np.linalg.eigvals(lin.F)
    assert (np.abs(ev) < 1.0).sum() == 4  # rad/s; the lowest elastic mode is ~240 rad/s
    assert np.abs(ev.real).max() < 1e-6 * np.abs(ev).max()


def test_frequencies_default_mesh_in_expected_bands(plant_erls: Plant) -> None:
    f = plant_erls.natural_frequencies()
    assert 35 < f[0] < 42 and 42 < f[1] < 50  # lowest pair near 40 Hz
    assert np.all((f[2:6] > 165) & (f[2:6] < 195))  # cluster at 170-190 Hz
    max_eig_hz = np.abs(np.linalg.eigvals(plant_erls.linearize(params=UNDAMPED).F)).max()
    assert 7e3 < max_eig_hz / (2 * np.pi) < 9e3  # stiffest (axial) mode near 8 kHz


@pytest.mark.slow
def test_mesh_convergence_is_monotone_and_below_one_percent() -> None:
    rows = convergence_table()
    f = np.array([r["freqs_hz"] for r in rows])
    # nested meshes + consistent mass: Rayleigh-Ritz upper bounds, non-increasing on refinement
    assert np.all(np.diff(f, axis=0) <= 1e-9 * f[:-1])
    assert np.all(np.abs(f[-2] / f[-1] - 1) < 0.01)
