"""Time laws and reference trajectories (docs/cosim.md, "Scenarios"; paper sections 5, 6).

All functions are vectorized over a time array ``t`` [s] of shape (N,).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: Coefficients of the normalized rest-to-rest polynomial s(tau), tau in [0, 1], by order:
#: s(0) = 0, s(1) = 1, and derivatives 1..(order-1)/2 zero at both ends.
POLY_COEFFS: dict[int, dict[int, float]] = {
    3: {2: 3.0, 3: -2.0},
    5: {3: 10.0, 4: -15.0, 5: 6.0},
    7: {4: 35.0, 5: -84.0, 6: 70.0, 7: -20.0},
}


def poly_time_law(t: Array, T: float, order: int = 3) -> tuple[Array, Array, Array]:
    """Normalized position, velocity and acceleration of the polynomial time law.

    Args:
        t: (N,) times [s]; values outside [0, T] are clamped (rest before and after).
        T: motion time [s] (> 0).
        order: 3 (zero velocity at the ends), 5 (+ zero acceleration), 7 (+ zero jerk).

    Returns:
        ``(s, s_dot, s_ddot)``, each (N,): s in [0, 1], s_dot [1/s], s_ddot [1/s^2].
    """
    if order not in POLY_COEFFS:
        raise ValueError(f"order must be one of {tuple(POLY_COEFFS)}, got {order}")
    tau = np.clip(np.asarray(t, dtype=float) / T, 0.0, 1.0)
    inside = (np.asarray(t) >= 0.0) & (np.asarray(t) <= T)
    s = np.zeros_like(tau)
    sd = np.zeros_like(tau)
    sdd = np.zeros_like(tau)
    for p, c in POLY_COEFFS[order].items():
        s += c * tau**p
        sd += c * p * tau ** (p - 1) / T
        sdd += c * p * (p - 1) * tau ** (p - 2) / T**2
    return s, np.where(inside, sd, 0.0), np.where(inside, sdd, 0.0)


def joint_ramps(t: Array, q0: Array, dq: Array, ramp_time: float) -> tuple[Array, Array]:
    """Constant-speed ramps from ``q0`` by ``dq`` in ``ramp_time``, then hold.

    Args:
        t: (N,) times [s]. q0: (2,) start pose [rad]. dq: (2,) rotations [rad].
        ramp_time: ramp duration [s].

    Returns:
        ``(q_D, qd_D)``: (N, 2) joint references [rad] and their rates [rad/s].
    """
    a = np.clip(np.asarray(t, dtype=float) / ramp_time, 0.0, 1.0)[:, None]
    moving = ((np.asarray(t) >= 0) & (np.asarray(t) < ramp_time))[:, None]
    q = np.asarray(q0, float)[None, :] + a * np.asarray(dq, float)[None, :]
    qd = np.where(moving, np.asarray(dq, float)[None, :] / ramp_time, 0.0)
    return q, qd


def straight_line(t: Array, C0: Array, Cf: Array, T: float,
                  order: int = 3) -> tuple[Array, Array, Array]:
    """End-effector straight line from ``C0`` to ``Cf`` in ``T`` with a polynomial time law.

    Returns:
        ``(C, Cd, Cdd)``: (N, 2) position [m], velocity [m/s], acceleration [m/s^2].
    """
    s, sd, sdd = poly_time_law(t, T, order)
    d = np.asarray(Cf, float) - np.asarray(C0, float)
    return (np.asarray(C0, float)[None, :] + s[:, None] * d[None, :], sd[:, None] * d[None, :],
            sdd[:, None] * d[None, :])


def rigid_forward_kinematics(q: Array, L: tuple[float, ...] = (0.3, 0.6, 0.6, 0.3, 0.3)
                             ) -> Array:
    """End effector C (N, 2) [m] of the rigid five-bar at crank angles ``q`` (N, 2) [rad].

    Vectorized closed form (circle intersection of B + L2 and D + L3), the elbow-out branch with
    C on the left of B->D (above the ground line); agrees with ``fmu_build.model.plant.
    forward_kinematics`` (tests/test_cosim_trajectories.py) and is ~1000x faster per point.
    """
    L1, L2, L3, L4, L5 = L
    q = np.atleast_2d(np.asarray(q, dtype=float))
    B = np.column_stack([L1 * np.cos(q[:, 0]), L1 * np.sin(q[:, 0])])
    D = np.column_stack([L5 + L4 * np.cos(q[:, 1]), L4 * np.sin(q[:, 1])])
    BD = D - B
    d = np.linalg.norm(BD, axis=1)
    a = (L2**2 - L3**2 + d**2) / (2 * d)
    h = np.sqrt(np.maximum(L2**2 - a**2, 0.0))
    u = BD / d[:, None]
    perp = np.column_stack([-u[:, 1], u[:, 0]])
    return B + a[:, None] * u + h[:, None] * perp


def joint_references_from_path(C: Array, Cd: Array, Cdd: Array) -> tuple[Array, Array, Array]:
    """Joint positions, velocities and accelerations from a Cartesian path (elbow-out IK).

    Positions by ``fmu_build.model.plant.inverse_kinematics`` (elbow-out); velocities and
    accelerations use the rigid Jacobian ``J = dC/dq`` by central differences of
    :func:`rigid_forward_kinematics`: ``qd = J^-1 Cd``, ``qdd = J^-1 (Cdd - Jdot qd)`` with
    ``Jdot qd`` from the second directional difference along ``qd``.

    Args:
        C, Cd, Cdd: (N, 2) position [m], velocity [m/s], acceleration [m/s^2].

    Returns:
        ``(q, qd, qdd)``: (N, 2) each [rad, rad/s, rad/s^2].
    """
    from fmu_build.model.plant import inverse_kinematics

    N = C.shape[0]
    q = np.empty((N, 2))
    cache: dict[tuple[float, float], Array] = {}
    for i in range(N):
        key = (float(C[i, 0]), float(C[i, 1]))
        if key not in cache:
            cache[key] = inverse_kinematics(C[i])
        q[i] = cache[key]
    fk = rigid_forward_kinematics
    h = 1e-6
    J = np.empty((N, 2, 2))
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        J[:, :, j] = (fk(q + e) - fk(q - e)) / (2 * h)
    qd = np.linalg.solve(J, Cd[:, :, None])[:, :, 0]
    speed = np.linalg.norm(qd, axis=1)
    hv = np.where(speed > 0, 1e-4 / np.maximum(speed, 1e-12), 0.0)[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        quad = np.where(speed[:, None] > 0,
                        (fk(q + hv * qd) - 2 * fk(q) + fk(q - hv * qd)) / np.where(hv > 0, hv,
                                                                                  1.0) ** 2,
                        0.0)
    qdd = np.linalg.solve(J, (Cdd - quad)[:, :, None])[:, :, 0]
    return q, qd, qdd


def impulse_torques(t: Array, amplitude: float = 0.5) -> Array:
    """Observer test torques (paper Fig. 2): tau1 = +a on [0, 10) ms, tau2 = -a on [20, 30) ms.

    Returns:
        (N, 2) torques [N m] held over each step starting at ``t``.
    """
    t = np.asarray(t, dtype=float)
    eps = 1e-9
    tau = np.zeros((t.size, 2))
    tau[(t >= -eps) & (t < 0.010 - eps), 0] = amplitude
    tau[(t >= 0.020 - eps) & (t < 0.030 - eps), 1] = -amplitude
    return tau
