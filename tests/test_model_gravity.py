"""The plant in a vertical plane (gravity ``g = (gx, gy)`` != 0) against the independent rigid
five-bar (tests/reference/rigid_fivebar.py).

- Static torques that hold a pose: the rigid reference's virtual work, ``tau = -Theta^T Q_g``
  (checked against ``dV/dq`` of its potential by central differences), against the model's
  equilibrium: the torque that zeroes the q-rows of its force at rest at the static deflection
  ``u_s`` (``K_uu u_s`` = the elastic rows of the gravity force at u = 0). ERLS: the q-rows' gravity
  term does not depend on u, so the torques are the rigid ones to round-off (1e-12). Consistent:
  exact at u = 0; at u_s the deformed links' potential adds a term of first order in u_s (times
  g): below (total weight) x (longest link) x max|u_s| (measured 0.03-0.14 of it) and exactly
  quadratic in g. Both formulations' static deflections agree to round-off (the consistent mass
  matrix's load vector and the shape-function integral of the potential are the same integral).
- Energy balance while the mechanism falls (alpha = beta = 0, tau = 0, from home at rest, 0.1 s):
  the model's energy (kinetic + elastic + gravity potential) stays constant: consistent to 1e-9 of
  the energy gained by the motion (measured 1e-13), ERLS to 1e-4 (its truncated terms drift:
  measured 3e-6); the energy gained equals the rigid reference's potential drop to the same pose
  within 1e-3 (measured 3e-4: the deformed links' potential).
- The FMU with ``gx``, ``gy`` set falls like the rigid reference: q over 0.1 s within 2e-3 of the
  fall (measured 1e-3: the links' elastic sag and vibration under their weight).
"""

from __future__ import annotations

import numpy as np
import pytest
from reference import rigid_fivebar as rfb
from scipy.integrate import solve_ivp

from cosim.fmu_plant import FmuPlant
from cosim.settings import DEFAULT_FMU
from fmu_build.model.kinematics import home_q
from fmu_build.model.layout import DEFAULT_LAYOUT
from fmu_build.model.params import Params
from fmu_build.model.plant import Plant

#: Gravity vectors [m/s^2]: the vertical plane, an oblique one, gx alone.
GRAVITY = [(0.0, -9.81), (3.0, -9.0), (4.905, 0.0)]
#: Poses: home and two others [rad from home].
POSES = [(0.0, 0.0), (0.3, -0.2), (-0.4, 0.5)]


def rigid_static_torques(q: np.ndarray, g: tuple[float, float]) -> np.ndarray:
    """(2,) [N m] holding pose ``q`` in the rigid five-bar: virtual work of the weights,
    ``tau = -Theta^T Q_g``, checked against ``dV/dq`` of the reference's potential."""
    rp = rfb.RigidParams(g=g)
    th = rfb.link_angles(q, rp)
    tau = -rfb.theta_jacobian(th, rp).T @ rfb.gravity_forces_full(th, rp)
    h = 1e-6
    dV = np.array([(rfb.potential_energy(q + h * e, rp) - rfb.potential_energy(q - h * e, rp))
                   / (2 * h) for e in np.eye(2)])
    assert np.max(np.abs(dV - tau)) < 1e-8 * np.max(np.abs(tau)) + 1e-9
    return tau


def static_equilibrium(plant: Plant, q: np.ndarray,
                       P: Params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(u_s, tau at u_s, tau at u = 0)``: the static deflection (n_u,) under gravity at pose
    ``q`` and the torques (2,) [N m] that zero the model's q-rows at rest there."""
    n_u = plant.n_u
    f0 = plant.force(plant.state(q=q), [0.0, 0.0], P)
    K_uu = np.array(plant.model.functions["stiffness_uu"](q, P.vector()))
    u_s = np.linalg.solve(K_uu, f0[:n_u])
    f_s = plant.force(plant.state(q=q, u=u_s), [0.0, 0.0], P)
    # the elastic rows balance at u_s (they are linear in u at rest)
    assert np.max(np.abs(f_s[:n_u])) < 1e-9 * np.max(np.abs(f0[:n_u]))
    return u_s, -f_s[n_u:], -f0[n_u:]


@pytest.mark.parametrize("g", GRAVITY)
def test_static_torques_equal_the_rigid_virtual_work(plant_erls: Plant, plant_consistent: Plant,
                                                     g: tuple[float, float]) -> None:
    P = Params(g=g)
    half = Params(g=(0.5 * g[0], 0.5 * g[1]))
    # total weight [N] times the longest link [m]: the moment scale of a deflection u_s
    weight_moment = P.m * sum(P.L[:4]) * float(np.hypot(*g)) * max(P.L[:4])
    for dq in POSES:
        q = home_q() + np.array(dq)
        ref = rigid_static_torques(q, g)
        scale = np.max(np.abs(ref))
        u_e, tau_e, _ = static_equilibrium(plant_erls, q, P)
        assert np.max(np.abs(tau_e - ref)) < 1e-12 * scale, (tau_e, ref)
        u_c, tau_c, tau_c0 = static_equilibrium(plant_consistent, q, P)
        assert np.max(np.abs(tau_c0 - ref)) < 1e-12 * scale, (tau_c0, ref)
        dev = np.max(np.abs(tau_c - ref))
        assert dev < weight_moment * np.max(np.abs(u_c)), (tau_c, ref)
        _, tau_h, _ = static_equilibrium(plant_consistent, q, half)
        dev_h = tau_h - 0.5 * ref
        assert np.max(np.abs(4 * dev_h - (tau_c - ref))) < 1e-6 * dev
        # the same static deflection in both formulations
        assert np.max(np.abs(u_e - u_c)) < 1e-9 * np.max(np.abs(u_e))


@pytest.mark.slow
@pytest.mark.parametrize(("formulation", "rel"), [("consistent", 1e-9), ("erls", 1e-4)])
def test_energy_is_conserved_while_the_mechanism_falls(formulation: str, rel: float,
                                                       request: pytest.FixtureRequest) -> None:
    plant: Plant = request.getfixturevalue(f"plant_{formulation}")
    g = (0.0, -9.81)
    P = Params(alpha=0.0, beta=0.0, g=g)
    T = 0.1
    sol = solve_ivp(lambda t, x: plant.rhs(x, [0.0, 0.0], P), (0.0, T), plant.state(),
                    method="DOP853", rtol=1e-10, atol=1e-10, t_eval=np.linspace(0.0, T, 11))
    assert sol.status == 0, sol.message
    E = np.array([plant.energy(x, P) for x in sol.y.T])
    x_end = sol.y[:, -1]
    gained = plant.energy(x_end, P.with_(gx=0.0, gy=0.0))  # kinetic + elastic at the end
    rp = rfb.RigidParams(g=g)
    drop = rfb.potential_energy(home_q(), rp) - rfb.potential_energy(x_end[plant.layout.q], rp)
    assert drop > 0.1  # it fell (0.21 J)
    assert np.max(np.abs(E - E[0])) < rel * gained
    assert abs(gained - drop) < 1e-3 * drop


@pytest.mark.parametrize("g", [(0.0, -9.81), (4.905, 0.0)])
@pytest.mark.parametrize("formulation", [0, 1])
def test_fmu_falls_like_the_rigid_reference(g: tuple[float, float], formulation: int) -> None:
    if not DEFAULT_FMU.is_file():
        pytest.fail(f"{DEFAULT_FMU} is missing: run `make fmu` first")
    q0, n = home_q(), 100
    _, q_ref, _ = rfb.simulate(q0, [0.0, 0.0], None, np.arange(n + 1) * 1e-3,
                               params=rfb.RigidParams(g=g))
    plant = FmuPlant(str(DEFAULT_FMU), q0, {"gx": g[0], "gy": g[1], "alpha": 0.0, "beta": 0.0},
                     {"formulation": formulation}, 1e-3)
    q = np.zeros((n + 1, 2))
    try:
        for k in range(n + 1):
            q[k] = plant.read()[2][DEFAULT_LAYOUT.q]
            if k < n:
                plant.step((0.0, 0.0))
    finally:
        plant.close()
    fall = np.max(np.abs(q_ref - q0))
    assert fall > 0.05  # rad
    assert np.max(np.abs(q - q_ref)) < 2e-3 * fall
