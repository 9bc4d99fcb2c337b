"""Closed-form five-bar kinematics, written from the formulas of docs/model.md ("Kinematics").

Notation: ``J = [[0, -1], [1, 0]]``, ``e(theta) = (cos theta, sin theta)``.

* Loop closure: ``B = L1 e1``, ``D = E + L4 e4``, ``d = D - B``, ``rho = |d|``, ``dh = d / rho``,
  ``a = (L2^2 - L3^2 + rho^2) / (2 rho)``, ``h = sqrt(L2^2 - a^2)``,
  ``C = B + a dh + sigma h J dh`` (sigma = +1, elbow-out), ``e2 = (C - B)/L2``,
  ``e3 = (D - C)/L3``, ``theta2 = atan2(e2)``, ``theta3 = atan2(e3)``; theta1 = q1, theta4 = q2.
* Velocity: ``A_c = [L2 J e2, L3 J e3]`` (2x2),
  ``A_c [th2d; th3d] = -L1 J e1 q1d + L4 J e4 q2d``  ->  ``Theta = d theta / d q`` (4x2).
* Acceleration: ``thetadd = Theta qdd + gamma`` with ``gamma1 = gamma4 = 0`` and
  ``gamma_{2,3} = A_c^{-1} (L1 th1d^2 e1 + L2 th2d^2 e2 + L3 th3d^2 e3 - L4 th4d^2 e4)``.

Also provided: the end-effector Jacobian ``dC/dq`` and its velocity-product term, which follow
from ``C = B + L2 e2``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

__all__ = [
    "Geometry",
    "JMAT",
    "closure",
    "link_angles",
    "A_c",
    "Theta",
    "theta_dot",
    "gamma",
    "C_jacobian",
    "C_accel_bias",
]

JMAT: FloatArray = np.array([[0.0, -1.0], [1.0, 0.0]])
"""The planar 90 degree rotation J of the spec."""


@dataclass(frozen=True)
class Geometry:
    """Link lengths (L1..L4, m), pivot E (m) and branch sign sigma (+1: elbow-out)."""

    L: tuple[float, float, float, float] = (0.3, 0.6, 0.6, 0.3)
    E: tuple[float, float] = (0.3, 0.0)
    sigma: float = 1.0


DEFAULT = Geometry()


def _e(a: float) -> FloatArray:
    return np.array([np.cos(a), np.sin(a)])


def closure(q: ArrayLike, geom: Geometry = DEFAULT) -> dict[str, FloatArray]:
    """Closed-form loop closure of the spec.

    Returns a dict with the joint positions ``B, C, D`` (m) and ``theta`` (4,) (link angles).
    """
    q1, q2 = np.asarray(q, dtype=float)
    L1, L2, L3, L4 = geom.L
    E = np.asarray(geom.E, dtype=float)
    B = L1 * _e(q1)
    D = E + L4 * _e(q2)
    d = D - B
    rho = float(np.linalg.norm(d))
    dh = d / rho
    a = (L2**2 - L3**2 + rho**2) / (2.0 * rho)
    h2 = L2**2 - a**2
    if h2 < 0.0:
        raise ValueError("loop cannot close for this q")
    h = float(np.sqrt(h2))
    C = B + a * dh + geom.sigma * h * (JMAT @ dh)
    e2 = (C - B) / L2
    e3 = (D - C) / L3
    theta = np.array([q1, np.arctan2(e2[1], e2[0]), np.arctan2(e3[1], e3[0]), q2])
    return {"B": B, "C": C, "D": D, "theta": theta}


def link_angles(q: ArrayLike, geom: Geometry = DEFAULT) -> FloatArray:
    """theta = (theta1..theta4) for q = (q1, q2) by the closed-form closure."""
    return closure(q, geom)["theta"]


def A_c(theta: ArrayLike, geom: Geometry = DEFAULT) -> FloatArray:
    """A_c = [L2 J e2, L3 J e3] (2x2)."""
    th = np.asarray(theta, dtype=float)
    _, L2, L3, _ = geom.L
    return np.column_stack([L2 * (JMAT @ _e(th[1])), L3 * (JMAT @ _e(th[2]))])


def Theta(q: ArrayLike, geom: Geometry = DEFAULT, theta: ArrayLike | None = None) -> FloatArray:
    """Theta = d theta / d q (4x2); rows 1 and 4 are the unit rows.

    ``theta`` may be passed to skip the closure (must be consistent with q).
    """
    th = link_angles(q, geom) if theta is None else np.asarray(theta, dtype=float)
    L1, _, _, L4 = geom.L
    rhs = np.column_stack([-L1 * (JMAT @ _e(th[0])), L4 * (JMAT @ _e(th[3]))])
    mid = np.linalg.solve(A_c(th, geom), rhs)
    return np.vstack([[1.0, 0.0], mid, [0.0, 1.0]])


def theta_dot(q: ArrayLike, qd: ArrayLike, geom: Geometry = DEFAULT) -> FloatArray:
    """thetadot = Theta(q) qd (4,)."""
    return Theta(q, geom) @ np.asarray(qd, dtype=float)


def gamma(q: ArrayLike, qd: ArrayLike, geom: Geometry = DEFAULT) -> FloatArray:
    """Velocity-product term gamma (4,) with thetadd = Theta qdd + gamma."""
    th = link_angles(q, geom)
    thd = Theta(q, geom, th) @ np.asarray(qd, dtype=float)
    L1, L2, L3, L4 = geom.L
    r = (
        L1 * thd[0] ** 2 * _e(th[0])
        + L2 * thd[1] ** 2 * _e(th[1])
        + L3 * thd[2] ** 2 * _e(th[2])
        - L4 * thd[3] ** 2 * _e(th[3])
    )
    g23 = np.linalg.solve(A_c(th, geom), r)
    return np.array([0.0, g23[0], g23[1], 0.0])


def C_jacobian(q: ArrayLike, geom: Geometry = DEFAULT) -> FloatArray:
    """dC/dq (2x2) from C = L1 e1 + L2 e2: rows x, y; columns q1, q2."""
    th = link_angles(q, geom)
    Th = Theta(q, geom, th)
    L1, L2, _, _ = geom.L
    return np.outer(L1 * (JMAT @ _e(th[0])), Th[0]) + np.outer(L2 * (JMAT @ _e(th[1])), Th[1])


def C_accel_bias(q: ArrayLike, qd: ArrayLike, geom: Geometry = DEFAULT) -> FloatArray:
    """Velocity-product part of the end-effector acceleration: Cdd = C_jacobian qdd + bias."""
    th = link_angles(q, geom)
    thd = Theta(q, geom, th) @ np.asarray(qd, dtype=float)
    g = gamma(q, qd, geom)
    L1, L2, _, _ = geom.L
    out: FloatArray = np.zeros(2)
    for Lk, k in ((L1, 0), (L2, 1)):
        out = out + Lk * (g[k] * (JMAT @ _e(th[k])) - thd[k] ** 2 * _e(th[k]))
    return out
