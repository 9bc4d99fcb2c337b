"""Rigid five-bar kinematics in closed form (elbow-out working mode), symbolic and numeric.

Ground pivots A = (0, 0), E = (L5, 0). Links A->B (L1), B->C (L2), C->D (L3), E->D (L4); q1 is the
angle of A->B from +x, q2 the angle of E->D from +x (rad). Forward kinematics: circle intersection
of |C-B| = L2 and |C-D| = L3 with C above the line B->D. Working mode "elbow-out": B to the left
of the line A->C and D to the right of the line E->C.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from fmu_build.model.params import DEFAULT_PARAMS, Params

#: Home end-effector position [m] (docs/model.md): the default linearization point.
HOME_C: tuple[float, float] = (0.15, 0.46)


class KinematicsError(ValueError):
    """The requested pose cannot be assembled, is singular, or leaves the working mode."""


def _cross(a: ca.SX, b: ca.SX) -> ca.SX:
    return a[0] * b[1] - a[1] * b[0]


def rigid_geometry(q: ca.SX, L: ca.SX) -> dict[str, ca.SX]:
    """Symbolic closed-form forward kinematics.

    Args:
        q: crank angles (q1, q2) [rad], SX 2x1.
        L: lengths (L1..L5) [m], SX 5x1.

    Returns:
        dict with points A, B, C, D, E (2x1), unit link directions e1..e4, link angles theta
        (4x1: q1, angle of B->C, angle of C->D, q2), and the assembly indicators ``h2`` (> 0 iff
        assemblable: min(h^2, rho^2 - (1e-4 L2)^2)) [m^2], ``sB`` (> 0 iff B left of A->C),
        ``sD`` (< 0 iff D right of E->C).
    """
    L1, L2, L3, L4, L5 = (L[i] for i in range(5))
    e1 = ca.vertcat(ca.cos(q[0]), ca.sin(q[0]))
    e4 = ca.vertcat(ca.cos(q[1]), ca.sin(q[1]))
    A = ca.vertcat(0, 0)
    E = ca.vertcat(L5, 0)
    B = L1 * e1
    D = E + L4 * e4
    d = D - B
    rho = ca.sqrt(ca.dot(d, d))
    dh = d / rho
    a = (L2**2 - L3**2 + rho**2) / (2 * rho)
    h2 = L2**2 - a**2
    h = ca.sqrt(ca.fmax(h2, 0))
    perp = ca.vertcat(-dh[1], dh[0])
    C = B + a * dh + h * perp
    e2 = (C - B) / L2
    e3 = (D - C) / L3
    theta = ca.vertcat(q[0], ca.atan2(e2[1], e2[0]), ca.atan2(e3[1], e3[0]), q[1])
    # Assembly margin [m^2]: > 0 iff the dyad B-C-D closes (h^2 > 0) and B, D are distinct
    # (rho > 1e-4 L2; at B = D the direction of B->D, hence C, is undefined).
    margin = ca.fmin(h2, rho**2 - (1e-4 * L2) ** 2)
    return {
        "A": A, "B": B, "C": C, "D": D, "E": E,
        "e": [e1, e2, e3, e4], "theta": theta, "rho": rho,
        "h2": margin, "sB": _cross(C - A, B - A), "sD": _cross(C - E, D - E),
    }


def _fk_function() -> ca.Function:
    q = ca.SX.sym("q", 2)
    L = ca.SX.sym("L", 5)
    g = rigid_geometry(q, L)
    return ca.Function(
        "fk", [q, L], [g["C"], g["B"], g["D"], g["theta"], g["h2"], g["sB"], g["sD"]],
        ["q", "L"], ["C", "B", "D", "theta", "h2", "sB", "sD"],
    )


_FK = _fk_function()

#: Relative margin below which a pose counts as singular (h^2 / L2^2, rho / L).
SINGULAR_TOL = 1e-9


def check_pose(q: np.ndarray, params: Params = DEFAULT_PARAMS) -> None:
    """Raise :class:`KinematicsError` if ``q`` is unassemblable, singular or not elbow-out."""
    q = np.asarray(q, dtype=float).reshape(2)
    if not np.all(np.isfinite(q)):
        raise KinematicsError(f"pose q = {q} is not finite")
    out = _FK(q, np.array(params.L))
    h2, sB, sD = float(out[4]), float(out[5]), float(out[6])
    L2 = params.L[1]
    if not h2 > SINGULAR_TOL * L2**2:  # also catches NaN (B = D, direction undefined)
        raise KinematicsError(
            f"pose q = ({q[0]:.6f}, {q[1]:.6f}) rad cannot be assembled: |B-D| is outside "
            f"[|L2-L3|, L2+L3] or C is on the line B-D (h^2 = {h2:.3e} m^2)")
    if sB <= 0 or sD >= 0:
        raise KinematicsError(
            f"pose q = ({q[0]:.6f}, {q[1]:.6f}) rad is not in the elbow-out working mode "
            f"(B must lie left of A->C and D right of E->C; cross products {sB:.3e}, {sD:.3e})")


def forward_kinematics(q: np.ndarray, params: Params = DEFAULT_PARAMS) -> np.ndarray:
    """End-effector position C (m, shape (2,)) of the rigid mechanism at crank angles ``q`` (rad).

    Raises:
        KinematicsError: unassemblable, singular or outside the elbow-out working mode.
    """
    check_pose(q, params)
    return np.asarray(_FK(np.asarray(q, float).reshape(2), np.array(params.L))[0]).reshape(2)


def joint_positions(q: np.ndarray, params: Params = DEFAULT_PARAMS) -> dict[str, np.ndarray]:
    """Positions (m) of the joints A, B, C, D, E of the rigid mechanism at ``q``."""
    check_pose(q, params)
    out = _FK(np.asarray(q, float).reshape(2), np.array(params.L))
    L5 = params.L[4]
    return {
        "A": np.zeros(2), "B": np.asarray(out[1]).reshape(2), "C": np.asarray(out[0]).reshape(2),
        "D": np.asarray(out[2]).reshape(2), "E": np.array([L5, 0.0]),
    }


def inverse_kinematics(C: np.ndarray, params: Params = DEFAULT_PARAMS) -> np.ndarray:
    """Crank angles q = (q1, q2) [rad] that put the end effector at ``C`` [m], elbow-out mode.

    q1 = atan2(C) + psi1 (B to the left of A->C), q2 = atan2(C - E) - psi2 (D to the right of
    E->C), with the triangle angles psi from the law of cosines.

    The branches are q1 in [0, 2 pi) and q2 in [-pi, pi), continuous over the workspace.

    Raises:
        KinematicsError: C out of reach of either dyad, or at a singular (stretched/folded) pose.
    """
    C = np.asarray(C, dtype=float).reshape(2)
    if not np.all(np.isfinite(C)):
        raise KinematicsError(f"end-effector position {C} is not finite")
    L1, L2, L3, L4, L5 = params.L
    q = np.empty(2)
    for i, (P, la, lb, side) in enumerate(((np.zeros(2), L1, L2, +1.0),
                                           (np.array([L5, 0.0]), L4, L3, -1.0))):
        r_vec = C - P
        r = float(np.hypot(*r_vec))
        if r < SINGULAR_TOL:
            raise KinematicsError(f"C = {C} coincides with a ground pivot")
        cpsi = (la**2 + r**2 - lb**2) / (2 * la * r)
        if abs(cpsi) >= 1.0 - SINGULAR_TOL:
            raise KinematicsError(
                f"C = ({C[0]:.4f}, {C[1]:.4f}) m is out of reach of the dyad at "
                f"({P[0]:.3f}, {P[1]:.3f}): distance {r:.4f} m must lie strictly inside "
                f"({abs(la - lb):.4f}, {la + lb:.4f}) m")
        q[i] = np.arctan2(r_vec[1], r_vec[0]) + side * np.arccos(cpsi)
    # Branches that keep the working range continuous: q1 in [0, 2pi) (crank 1 points left),
    # q2 in [-pi, pi) (crank 2 points right).
    q[0] = q[0] % (2 * np.pi)
    q[1] = (q[1] + np.pi) % (2 * np.pi) - np.pi
    check_pose(q, params)
    return q


def home_q(params: Params = DEFAULT_PARAMS) -> np.ndarray:
    """Home crank angles (rad): the inverse kinematics of C = (0.15, 0.46) m."""
    return inverse_kinematics(np.array(HOME_C), params)
