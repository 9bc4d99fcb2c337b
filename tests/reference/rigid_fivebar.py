"""Rigid five-bar reference: four uniform slender bars, dependent coordinates, Lagrange multipliers.

Geometry (docs/model.md): ground pivots A = (0, 0) and E = (0.3, 0); links 1: A->B, 2: B->C,
3: C->D, 4: E->D with lengths L = (0.3, 0.6, 0.6, 0.3) m. Each link k is a uniform slender bar,
m_k = mbar * L_k, centroidal inertia I_k = m_k L_k^2 / 12, centre of mass at mid-length.
Working mode "elbow-out": B left of the directed line A->C, D right of the directed line E->C,
equivalently C to the left of the directed line B->D (C above BD near home).

Coordinates: theta = (theta1, theta2, theta3, theta4), the absolute angles of the four links from
+x (link 4 measured along E->D). Independent coordinates q = (theta1, theta4) (the crank/motor
angles). Loop closure (2 equations)::

    Phi(theta) = L1 e1 + L2 e2 + L3 e3 - L4 e4 - E = 0,    e_k = (cos theta_k, sin theta_k).

Equations of motion (index-1 DAE)::

    [ M(theta)   Phi_t^T ] [thdd]   [ Q + Q_g - h(theta, thd) ]
    [ Phi_t        0     ] [lam ] = [ -(Phi_t thd)_t thd      ]

with M = sum_k m_k J_k^T J_k + diag(I_k) (J_k the Jacobian of the centre of mass of link k),
h = sum_k m_k J_k^T (Jdot_k thd) the velocity-product term, Q = (tau1, 0, 0, tau2) and
Q_g = sum_k m_k J_k^T g. Two integration schemes are provided:

* ``"partition"`` (default): coordinate partitioning. Only (q, qdot) are integrated; at every
  right-hand-side call the dependent angles are recomputed by the closed loop (circle
  intersection) and the dependent rates from the velocity constraint, then the augmented
  system above is solved for thdd. The constraints hold exactly (to round-off) at all times.
* ``"baumgarte"``: all eight (theta, thetadot) are integrated, the acceleration constraint is
  stabilised with Baumgarte terms -2 a Phidot - b^2 Phi.

Everything here is derived independently of fmu_build (numpy/scipy only).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

FloatArray = NDArray[np.float64]

__all__ = [
    "RigidParams",
    "RigidSolution",
    "HOME_C",
    "HOME_Q",
    "link_angles",
    "joint_positions",
    "forward_kinematics",
    "inverse_kinematics",
    "constraint",
    "constraint_jacobian",
    "dependent_rates",
    "theta_jacobian",
    "mass_matrix_full",
    "velocity_terms_full",
    "gravity_forces_full",
    "mass_matrix_reduced",
    "kinetic_energy",
    "potential_energy",
    "total_energy",
    "accelerations",
    "simulate_full",
    "simulate",
]

HOME_C: FloatArray = np.array([0.15, 0.46])
"""Home end-effector position C (m), as docs/model.md states it."""

HOME_Q: FloatArray = np.array([2.950359, 0.191234])
"""Home crank angles (rad) as docs/model.md quotes them (6 decimals)."""


@dataclass(frozen=True)
class RigidParams:
    """Parameters of the rigid five-bar.

    Attributes
    ----------
    mbar:
        Mass per unit length of every bar (kg/m).
    L:
        Link lengths (L1, L2, L3, L4) in m (links A->B, B->C, C->D, E->D).
    E:
        Position of the second ground pivot E (m); A is the origin.
    g:
        Gravity acceleration vector (gx, gy) in m/s^2 (default off: horizontal plane).
    baumgarte:
        (a, b) of the Baumgarte stabilisation ``-2 a Phidot - b^2 Phi`` (scheme "baumgarte").
    """

    mbar: float = 0.282
    L: tuple[float, float, float, float] = (0.3, 0.6, 0.6, 0.3)
    E: tuple[float, float] = (0.3, 0.0)
    g: tuple[float, float] = (0.0, 0.0)
    baumgarte: tuple[float, float] = (20.0, 20.0)

    @property
    def masses(self) -> FloatArray:
        """Link masses m_k = mbar L_k (kg)."""
        return self.mbar * np.asarray(self.L, dtype=float)

    @property
    def inertias(self) -> FloatArray:
        """Centroidal inertias I_k = m_k L_k^2 / 12 (kg m^2)."""
        L = np.asarray(self.L, dtype=float)
        return self.masses * L**2 / 12.0


DEFAULT = RigidParams()

# Lever arms c[k, j]: the centre of mass of link k is  r_k = P_k + sum_j c[k, j] e_j,
# with P_k = 0 for links 1-3 (chain from A) and P_4 = E.
_SIGN = np.array([1.0, 1.0, 1.0, -1.0])  # loop signs in Phi


def _levers(L: Sequence[float]) -> FloatArray:
    L1, L2, L3, L4 = L
    return np.array(
        [
            [0.5 * L1, 0.0, 0.0, 0.0],
            [L1, 0.5 * L2, 0.0, 0.0],
            [L1, L2, 0.5 * L3, 0.0],
            [0.0, 0.0, 0.0, 0.5 * L4],
        ]
    )


def _unit(a: float) -> FloatArray:
    return np.array([np.cos(a), np.sin(a)])


def _perp(a: float) -> FloatArray:
    """d e(a)/da = J e(a) = (-sin a, cos a)."""
    return np.array([-np.sin(a), np.cos(a)])


def _circle_intersection(
    p0: FloatArray, r0: float, p1: FloatArray, r1: float, left: bool
) -> FloatArray:
    """Intersection of circle(p0, r0) and circle(p1, r1).

    Returns the intersection point to the left (``left=True``) or to the right of the directed
    line p0 -> p1. Uses the law of cosines for the angle at p0.
    """
    d = p1 - p0
    rho = float(np.hypot(d[0], d[1]))
    if rho <= 0.0 or rho > r0 + r1 or rho < abs(r0 - r1):
        raise ValueError(f"circles do not intersect (rho={rho:.6g}, r0={r0}, r1={r1})")
    cos_phi = (r0**2 + rho**2 - r1**2) / (2.0 * r0 * rho)
    phi = float(np.arccos(np.clip(cos_phi, -1.0, 1.0)))
    base = float(np.arctan2(d[1], d[0]))
    ang = base + phi if left else base - phi
    return p0 + r0 * _unit(ang)


def joint_positions(q: ArrayLike, params: RigidParams = DEFAULT) -> dict[str, FloatArray]:
    """Positions of A, B, C, D, E (m) for crank angles q = (theta1, theta4), elbow-out."""
    q1, q4 = np.asarray(q, dtype=float)
    L1, L2, L3, L4 = params.L
    A = np.zeros(2)
    E = np.asarray(params.E, dtype=float)
    B = L1 * _unit(q1)
    D = E + L4 * _unit(q4)
    # elbow-out: C to the left of the directed line B -> D
    C = _circle_intersection(B, L2, D, L3, left=True)
    return {"A": A, "B": B, "C": C, "D": D, "E": E}


def link_angles(q: ArrayLike, params: RigidParams = DEFAULT) -> FloatArray:
    """All four link angles theta = (theta1, theta2, theta3, theta4) for q = (theta1, theta4).

    theta1 and theta4 are returned unchanged (no wrapping); theta2, theta3 lie in (-pi, pi].
    """
    q1, q4 = np.asarray(q, dtype=float)
    P = joint_positions(q, params)
    bc = P["C"] - P["B"]
    cd = P["D"] - P["C"]
    return np.array([q1, np.arctan2(bc[1], bc[0]), np.arctan2(cd[1], cd[0]), q4])


def forward_kinematics(q: ArrayLike, params: RigidParams = DEFAULT) -> FloatArray:
    """End-effector position C (m) for crank angles q = (theta1, theta4), elbow-out mode."""
    return joint_positions(q, params)["C"]


def inverse_kinematics(
    C: ArrayLike, params: RigidParams = DEFAULT, q_near: ArrayLike | None = None
) -> FloatArray:
    """Crank angles q = (theta1, theta4) that place the end effector at C, elbow-out mode.

    B is the intersection of circle(A, L1) and circle(C, L2) to the left of the directed line
    A -> C; D the intersection of circle(E, L4) and circle(C, L3) to the right of E -> C.
    Angles are returned in (-pi, pi], or, if ``q_near`` is given, shifted by multiples of 2 pi
    to the branch nearest to ``q_near``.
    """
    Cp = np.asarray(C, dtype=float)
    L1, L2, L3, L4 = params.L
    A = np.zeros(2)
    E = np.asarray(params.E, dtype=float)
    B = _circle_intersection(A, L1, Cp, L2, left=True)
    D = _circle_intersection(E, L4, Cp, L3, left=False)
    q = np.array([np.arctan2(B[1], B[0]), np.arctan2(D[1] - E[1], D[0] - E[0])])
    if q_near is not None:
        qn = np.asarray(q_near, dtype=float)
        q = q + 2.0 * np.pi * np.round((qn - q) / (2.0 * np.pi))
    return q


def constraint(theta: ArrayLike, params: RigidParams = DEFAULT) -> FloatArray:
    """Loop-closure residual Phi(theta) = L1 e1 + L2 e2 + L3 e3 - L4 e4 - E (2,)."""
    th = np.asarray(theta, dtype=float)
    out = -np.asarray(params.E, dtype=float)
    for k in range(4):
        out = out + _SIGN[k] * params.L[k] * _unit(th[k])
    return out


def constraint_jacobian(theta: ArrayLike, params: RigidParams = DEFAULT) -> FloatArray:
    """Phi_theta (2x4): column k = s_k L_k J e_k."""
    th = np.asarray(theta, dtype=float)
    return np.column_stack([_SIGN[k] * params.L[k] * _perp(th[k]) for k in range(4)])


def _constraint_gamma(theta: FloatArray, thd: FloatArray, params: RigidParams) -> FloatArray:
    """-(Phi_theta thd)_theta thd = sum_k s_k L_k thd_k^2 e_k."""
    out = np.zeros(2)
    for k in range(4):
        out += _SIGN[k] * params.L[k] * thd[k] ** 2 * _unit(theta[k])
    return out


def theta_jacobian(theta: ArrayLike, params: RigidParams = DEFAULT) -> FloatArray:
    """d theta / d q (4x2) on the constraint manifold (null-space basis of Phi_theta)."""
    Pt = constraint_jacobian(theta, params)
    dep = np.linalg.solve(Pt[:, [1, 2]], -Pt[:, [0, 3]])  # d(theta2, theta3)/dq
    return np.vstack([[1.0, 0.0], dep, [0.0, 1.0]])


def dependent_rates(theta: ArrayLike, qd: ArrayLike, params: RigidParams = DEFAULT) -> FloatArray:
    """Full angular rates thetadot (4,) consistent with the velocity constraint for qd."""
    return theta_jacobian(theta, params) @ np.asarray(qd, dtype=float)


def _com_jacobians(theta: FloatArray, params: RigidParams) -> list[FloatArray]:
    c = _levers(params.L)
    perps = [_perp(theta[j]) for j in range(4)]
    return [np.column_stack([c[k, j] * perps[j] for j in range(4)]) for k in range(4)]


def mass_matrix_full(theta: ArrayLike, params: RigidParams = DEFAULT) -> FloatArray:
    """Inertia matrix M(theta) (4x4) of the four unconstrained bars in the angles theta."""
    th = np.asarray(theta, dtype=float)
    M = np.diag(params.inertias).astype(float)
    for mk, Jk in zip(params.masses, _com_jacobians(th, params), strict=True):
        M += mk * Jk.T @ Jk
    return M


def velocity_terms_full(
    theta: ArrayLike, thd: ArrayLike, params: RigidParams = DEFAULT
) -> FloatArray:
    """Velocity-product term h = sum_k m_k J_k^T (Jdot_k thd) (4,), so M thdd + h = Q + ..."""
    th = np.asarray(theta, dtype=float)
    w = np.asarray(thd, dtype=float)
    c = _levers(params.L)
    h = np.zeros(4)
    for k, (mk, Jk) in enumerate(zip(params.masses, _com_jacobians(th, params), strict=True)):
        acc_v = np.zeros(2)  # Jdot_k thd = -sum_j c_kj thd_j^2 e_j
        for j in range(4):
            acc_v -= c[k, j] * w[j] ** 2 * _unit(th[j])
        h += mk * Jk.T @ acc_v
    return h


def gravity_forces_full(theta: ArrayLike, params: RigidParams = DEFAULT) -> FloatArray:
    """Generalized gravity forces Q_g = sum_k m_k J_k^T g (4,)."""
    th = np.asarray(theta, dtype=float)
    g = np.asarray(params.g, dtype=float)
    Q = np.zeros(4)
    for mk, Jk in zip(params.masses, _com_jacobians(th, params), strict=True):
        Q += mk * Jk.T @ g
    return Q


def mass_matrix_reduced(q: ArrayLike, params: RigidParams = DEFAULT) -> FloatArray:
    """Generalized inertia of the cranks (2x2): Theta^T M(theta) Theta at q."""
    th = link_angles(q, params)
    Th = theta_jacobian(th, params)
    return Th.T @ mass_matrix_full(th, params) @ Th


def kinetic_energy(q: ArrayLike, qd: ArrayLike, params: RigidParams = DEFAULT) -> float:
    """Kinetic energy 1/2 qd^T M_red(q) qd (J)."""
    v = np.asarray(qd, dtype=float)
    return float(0.5 * v @ mass_matrix_reduced(q, params) @ v)


def _com_positions(theta: FloatArray, params: RigidParams) -> FloatArray:
    c = _levers(params.L)
    base = [np.zeros(2), np.zeros(2), np.zeros(2), np.asarray(params.E, dtype=float)]
    return np.array([base[k] + sum(c[k, j] * _unit(theta[j]) for j in range(4)) for k in range(4)])


def potential_energy(q: ArrayLike, params: RigidParams = DEFAULT) -> float:
    """Gravity potential V = -sum_k m_k g . r_k (J), zero when gravity is off."""
    th = link_angles(q, params)
    r = _com_positions(th, params)
    return float(-np.sum(params.masses * (r @ np.asarray(params.g, dtype=float))))


def total_energy(q: ArrayLike, qd: ArrayLike, params: RigidParams = DEFAULT) -> float:
    """Kinetic plus gravity potential energy (J)."""
    return kinetic_energy(q, qd, params) + potential_energy(q, params)


def _solve_augmented(
    theta: FloatArray,
    thd: FloatArray,
    tau: FloatArray,
    params: RigidParams,
    stab: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    M = mass_matrix_full(theta, params)
    Pt = constraint_jacobian(theta, params)
    rhs_dyn = gravity_forces_full(theta, params) - velocity_terms_full(theta, thd, params)
    rhs_dyn[0] += tau[0]
    rhs_dyn[3] += tau[1]
    rhs_con = _constraint_gamma(theta, thd, params)
    if stab is not None:
        rhs_con = rhs_con + stab
    K = np.zeros((6, 6))
    K[:4, :4] = M
    K[:4, 4:] = Pt.T
    K[4:, :4] = Pt
    sol = np.linalg.solve(K, np.concatenate([rhs_dyn, rhs_con]))
    return sol[:4], sol[4:]


def accelerations(
    q: ArrayLike, qd: ArrayLike, tau: ArrayLike = (0.0, 0.0), params: RigidParams = DEFAULT
) -> tuple[FloatArray, FloatArray]:
    """Solve the index-1 DAE at a consistent state.

    Returns ``(thetadd (4,), lam (2,))`` for crank angles q, crank rates qd and torques tau.
    ``thetadd[[0, 3]]`` is qdd; ``lam`` are the multipliers (constraint forces at D, N).
    """
    th = link_angles(q, params)
    thd = dependent_rates(th, qd, params)
    return _solve_augmented(th, thd, np.asarray(tau, dtype=float), params)


TauFn = Callable[..., ArrayLike]


def _wrap_tau(tau_fn: TauFn | None) -> Callable[[float, FloatArray, FloatArray], FloatArray]:
    """Accept tau_fn(t), tau_fn(t, q) or tau_fn(t, q, qd); None means zero torque."""
    if tau_fn is None:
        return lambda t, q, qd: np.zeros(2)
    try:
        n = len(
            [
                p
                for p in inspect.signature(tau_fn).parameters.values()
                if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
            ]
        )
    except (TypeError, ValueError):
        n = 3
    if n <= 1:
        return lambda t, q, qd: np.asarray(tau_fn(t), dtype=float).reshape(2)
    if n == 2:
        return lambda t, q, qd: np.asarray(tau_fn(t, q), dtype=float).reshape(2)
    return lambda t, q, qd: np.asarray(tau_fn(t, q, qd), dtype=float).reshape(2)


@dataclass
class RigidSolution:
    """Full output of :func:`simulate_full` (arrays indexed by time along axis 0)."""

    t: FloatArray
    q: FloatArray  # (N, 2) crank angles (theta1, theta4)
    qd: FloatArray  # (N, 2)
    theta: FloatArray  # (N, 4) all link angles
    thetad: FloatArray  # (N, 4)
    work: FloatArray  # (N,) accumulated actuator work int tau . qd dt (J)
    constraint_residual: FloatArray  # (N,) |Phi(theta)| (m)
    scheme: str = "partition"
    extra: dict[str, object] = field(default_factory=dict)


def simulate_full(
    q0: ArrayLike,
    qd0: ArrayLike,
    tau_fn: TauFn | None,
    t_eval: ArrayLike,
    params: RigidParams = DEFAULT,
    rtol: float = 1e-11,
    atol: float = 1e-13,
    scheme: str = "partition",
    method: str = "DOP853",
    max_step: float = np.inf,
) -> RigidSolution:
    """Integrate the rigid five-bar from (q0, qd0) and sample at ``t_eval``.

    ``tau_fn(t, q, qd) -> (tau1, tau2)`` (N m); one- or two-argument callables ``tau_fn(t)``,
    ``tau_fn(t, q)`` are accepted, ``None`` means no torque. ``scheme`` is ``"partition"``
    (exact constraints, integrates q, qd) or ``"baumgarte"`` (integrates all theta, thetad).
    The actuator work is integrated alongside as an extra state.
    """
    tq = _wrap_tau(tau_fn)
    te = np.asarray(t_eval, dtype=float)
    q0a = np.asarray(q0, dtype=float)
    qd0a = np.asarray(qd0, dtype=float)
    span = (float(te[0]), float(te[-1]))
    if scheme == "partition":

        def rhs(t: float, y: FloatArray) -> FloatArray:
            q, qd = y[0:2], y[2:4]
            th = link_angles(q, params)
            thd = dependent_rates(th, qd, params)
            tau = tq(t, q, qd)
            thdd, _ = _solve_augmented(th, thd, tau, params)
            return np.concatenate([qd, thdd[[0, 3]], [tau @ qd]])

        y0 = np.concatenate([q0a, qd0a, [0.0]])
        sol = solve_ivp(
            rhs, span, y0, method=method, t_eval=te, rtol=rtol, atol=atol, max_step=max_step
        )
        if not sol.success:
            raise RuntimeError(sol.message)
        q = sol.y[0:2].T
        qd = sol.y[2:4].T
        work = sol.y[4]
        theta = np.array([link_angles(qi, params) for qi in q])
        thetad = np.array([dependent_rates(th, v, params) for th, v in zip(theta, qd, strict=True)])
    elif scheme == "baumgarte":
        a, b = params.baumgarte

        def rhs(t: float, y: FloatArray) -> FloatArray:
            th, thd = y[0:4], y[4:8]
            q, qd = th[[0, 3]], thd[[0, 3]]
            tau = tq(t, q, qd)
            Pt = constraint_jacobian(th, params)
            stab = -2.0 * a * (Pt @ thd) - b**2 * constraint(th, params)
            thdd, _ = _solve_augmented(th, thd, tau, params, stab)
            return np.concatenate([thd, thdd, [tau @ qd]])

        th0 = link_angles(q0a, params)
        y0 = np.concatenate([th0, dependent_rates(th0, qd0a, params), [0.0]])
        sol = solve_ivp(
            rhs, span, y0, method=method, t_eval=te, rtol=rtol, atol=atol, max_step=max_step
        )
        if not sol.success:
            raise RuntimeError(sol.message)
        theta = sol.y[0:4].T
        thetad = sol.y[4:8].T
        q = theta[:, [0, 3]]
        qd = thetad[:, [0, 3]]
        work = sol.y[8]
    else:
        raise ValueError(f"unknown scheme {scheme!r}")
    resid = np.array([np.linalg.norm(constraint(th, params)) for th in theta])
    return RigidSolution(
        t=sol.t,
        q=q,
        qd=qd,
        theta=theta,
        thetad=thetad,
        work=work,
        constraint_residual=resid,
        scheme=scheme,
        extra={"nfev": sol.nfev},
    )


def simulate(
    q0: ArrayLike,
    qd0: ArrayLike,
    tau_fn: TauFn | None,
    t_eval: ArrayLike,
    params: RigidParams = DEFAULT,
    rtol: float = 1e-11,
    **kwargs: object,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Integrate the rigid five-bar; return ``(t (N,), q (N, 2), qd (N, 2))``.

    q = (theta1, theta4): crank angles from +x (theta4 along E->D). See :func:`simulate_full`
    for the arguments (``atol``, ``scheme``, ``method``, ``max_step`` pass through).
    """
    res = simulate_full(q0, qd0, tau_fn, t_eval, params=params, rtol=rtol, **kwargs)  # type: ignore[arg-type]
    return res.t, res.q, res.qd
