"""Time laws and reference trajectories (paper sections 5 and 6).

All functions are vectorized over a time array ``t`` [s] of shape (N,). The kinematics are those
of :mod:`fmu_build.model.kinematics` (one definition, link lengths from the parameters), the
impulse profile that of :mod:`fmu_build.reference`.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from cosim.memo import Memo, content_key
from fmu_build.model.kinematics import inverse_kinematics, rigid_geometry
from fmu_build.model.params import DEFAULT_PARAMS, Params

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


@lru_cache(maxsize=1)
def _rigid_functions() -> tuple[ca.Function, ca.Function]:
    """Casadi functions of :func:`fmu_build.model.kinematics.rigid_geometry` (the one definition
    of the kinematics): ``(q, L) -> (C, J = dC/dq)`` and ``(q, qd, L) -> (dJ/dt) qd``."""
    q = ca.SX.sym("q", 2)
    qd = ca.SX.sym("qd", 2)
    L = ca.SX.sym("L", 5)
    C = rigid_geometry(q, L)["C"]
    J = ca.jacobian(C, q)
    return (ca.Function("rigid_fk", [q, L], [C, J], ["q", "L"], ["C", "J"]),
            ca.Function("rigid_jdot_qd", [q, qd, L], [ca.jtimes(J @ qd, q, qd)],
                        ["q", "qd", "L"], ["Jdot_qd"]))


def _lengths(params: Params) -> np.ndarray:
    return np.asarray(params.L, dtype=float).reshape(5, 1)


def rigid_forward_kinematics(q: Array, params: Params = DEFAULT_PARAMS) -> Array:
    """End effector C (N, 2) [m] of the rigid five-bar at crank angles ``q`` (N, 2) [rad].

    The closed form of :func:`fmu_build.model.kinematics.rigid_geometry` (circle intersection,
    elbow-out branch), evaluated for all N poses in one call; unlike
    ``fmu_build.model.kinematics.forward_kinematics`` it does not check the working mode.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    fk, _ = _rigid_functions()
    C, _ = fk.map(q.shape[0])(q.T, _lengths(params))
    return np.asarray(C).T


def rigid_jacobians(q: Array, params: Params = DEFAULT_PARAMS) -> tuple[Array, Array]:
    """End effector C (N, 2) [m] and Jacobians ``J = dC/dq`` (N, 2, 2) [m/rad] at ``q`` (N, 2)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    n = q.shape[0]
    fk, _ = _rigid_functions()
    C, J = fk.map(n)(q.T, _lengths(params))
    # the mapped J is [J_0 | J_1 | ...] (2, 2N): column 2 i + j is dC/dq_j of pose i
    return np.asarray(C).T, np.asarray(J).reshape(2, n, 2).transpose(1, 0, 2)


def joint_references_from_path(C: Array, Cd: Array, Cdd: Array,
                               params: Params = DEFAULT_PARAMS) -> tuple[Array, Array, Array]:
    """Joint positions, velocities and accelerations from a Cartesian path (elbow-out IK).

    Positions by ``fmu_build.model.kinematics.inverse_kinematics`` (elbow-out); velocities and
    accelerations through the rigid Jacobian ``J = dC/dq`` of the same kinematics (exact
    derivatives): ``qd = J^-1 Cd``, ``qdd = J^-1 (Cdd - Jdot qd)``.

    Args:
        C, Cd, Cdd: (N, 2) position [m], velocity [m/s], acceleration [m/s^2].

    Returns:
        ``(q, qd, qdd)``: (N, 2) each [rad, rad/s, rad/s^2], new arrays of the caller's (the
        solution is memoized per process by the content of ``C, Cd, Cdd`` and ``params``:
        the runs of a batch share a few paths, and the inverse kinematics cost ~0.2 s each).
    """
    arrays = [np.ascontiguousarray(a, dtype=float) for a in (C, Cd, Cdd)]
    got = _IK_MEMO.get(content_key(*arrays, extra=params),
                       lambda: _joint_references(*arrays, params))
    return got[0].copy(), got[1].copy(), got[2].copy()


#: :func:`joint_references_from_path` of this process: content hash -> read-only (q, qd, qdd).
_IK_MEMO: Memo[tuple[Array, Array, Array]] = Memo(64)


def clear_caches() -> None:
    """Forget the inverse kinematics memoized in this process."""
    _IK_MEMO.clear()


def _joint_references(C: Array, Cd: Array, Cdd: Array,
                      params: Params) -> tuple[Array, Array, Array]:
    N = C.shape[0]
    q = np.empty((N, 2))
    cache: dict[tuple[float, float], Array] = {}
    for i in range(N):
        key = (float(C[i, 0]), float(C[i, 1]))
        if key not in cache:
            cache[key] = inverse_kinematics(C[i], params)
        q[i] = cache[key]
    _, J = rigid_jacobians(q, params)
    qd = np.linalg.solve(J, Cd[:, :, None])[:, :, 0]
    _, jdot = _rigid_functions()
    quad = np.asarray(jdot.map(N)(q.T, qd.T, _lengths(params))).T  # (N, 2): Jdot qd [m/s^2]
    qdd = np.linalg.solve(J, (Cdd - quad)[:, :, None])[:, :, 0]
    return q, qd, qdd


def impulse_end() -> float:
    """End [s] of the last impulse of the observer test (``fmu_build.reference.IMPULSES``)."""
    from fmu_build.reference import IMPULSES

    return max(row[1] for row in IMPULSES)


def impulse_torques(t: Array, amplitude: float | None = None) -> Array:
    """Torques of the observer test (paper Fig. 2) at the sample times ``t``.

    The profile is the impulse test of ``fmu_build.reference`` (``impulse_torque``: tau1 on
    [0, 10) ms, tau2 of the opposite sign on [20, 30) ms), scaled so that its largest torque is
    ``amplitude`` [N m] (None: as defined there).

    Returns:
        (N, 2) torques [N m] held over each step starting at ``t``.
    """
    from fmu_build.reference import IMPULSES, impulse_torque

    t = np.asarray(t, dtype=float).reshape(-1)
    tau = np.array([impulse_torque(float(tk)) for tk in t], dtype=float).reshape(-1, 2)
    if amplitude is not None:
        tau *= amplitude / max(abs(v) for row in IMPULSES for v in row[2:])
    return tau
