"""Settings of the condensed MPC: horizons, weights, constraints, solver settings.

The cost, the constraints and the weight conventions are described in :mod:`pycontroller.mpc`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pycontroller.linear_model import Array

INF = np.inf


@dataclass(frozen=True)
class MpcSettings:
    """MPC tuning; defaults: paper's Table IV with MATLAB's weight convention.

    Attributes:
        Hp: prediction horizon [samples], >= 1.
        Hc: control horizon [samples], 1 <= Hc <= Hp.
        w_tau: (m,) weights on torques. w_dtau: (m,) weights on torque increments.
        w_z: (p,) weights on the measured outputs y = [u1, u18, q1, q2].
        scale_tau: (m,) torque scale factors [N m]. scale_z: (p,) output scale factors [rad].
        w_ee: (2,) weights on the end-effector error ``C - C_D`` (x, y); all zero (default):
            the controlled outputs are ``z = y``, as in the paper; any > 0: ``z = [y; C]``
            (the model must carry end-effector rows, ``with_end_effector``).
        scale_ee: (2,) end-effector scale factors [m].
        weight_convention: ``"matlab"`` (squared) or ``"unsquared"``.
        tau_min, tau_max: (m,) torque bounds [N m] (absolute). dtau_min, dtau_max: (m,)
            increment bounds per sample [N m].
        z_min, z_max: (nz,) soft bounds on z [rad] (absolute); infinite entries are unbounded.
        slack_quadratic, slack_linear: soft-constraint penalty ``rho_q eps^2 + rho_l eps``.
        T_ref: time constant of the reference trajectory, Eqs. 10-12 [s]; 0 = raw set-point.
        lookahead: use the future set-points s(k+i) (True) or hold s(k) over the horizon.
        reference_from: ``"estimate"`` (z from the observer) or ``"measurement"`` (y(k)) for the
            error epsilon(k) of Eq. 10.
        unconstrained_shortcut: skip the QP solve when the unconstrained optimum (Eq. 29)
            satisfies every constraint; it is then the QP's optimum (convex problem).
        qp_method: how a step with an active constraint is solved: ``"active_set"`` (default:
            the exact active-set method of :mod:`pycontroller.active_set` on the hard-bounded
            QP; with soft output bounds, or if it finds no optimal set, the QP solver below)
            or ``"solver"`` (always the QP solver, osqp by default). Measured in
            docs/controller.md.
        warm_shift: the exact method starts from the previous step's active set shifted by
            one move (the horizon recedes), instead of the set as it was.
        qp_variables: what osqp solves for (the cost and the solution are the same):
            ``"increments"`` (dW, Eq. 15), ``"torques"`` (``eta_j = w(k+j) - w(k-1)``: torque
            bounds become plain variable bounds, increment bounds a bidiagonal block) or
            ``"whitened"`` (``eta = L' dW`` with ``P = L L'``: identity Hessian, dense rows).
            Measured on the benchmark loop (docs/controller.md) for osqp's iteration count.
        eps_abs, eps_rel, max_iter, polishing, check_termination: osqp settings; ``max_iter``
            bounds the worst-case latency (200: ~0.3 ms of osqp; on the benchmark loop the
            capped solves change k1 by < 1e-3 relative, docs/controller.md).
        accept_suboptimal: when osqp stops at ``max_iter`` with a finite iterate, apply its
            first move clipped to the hard bounds (status ``"suboptimal"``, like MATLAB's
            UseSuboptimalSolution) instead of the fallback; lower ``max_iter`` bounds the
            latency.
        osqp_extra: further osqp settings, passed through unchanged.
    """

    Hp: int = 10
    Hc: int = 5
    w_tau: tuple[float, ...] = (0.1, 0.1)
    w_dtau: tuple[float, ...] = (0.1, 0.1)
    w_z: tuple[float, ...] = (3000.0, 2000.0, 4000.0, 7000.0)
    scale_tau: tuple[float, ...] = (1.0, 1.0)
    scale_z: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    w_ee: tuple[float, ...] = (0.0, 0.0)
    scale_ee: tuple[float, ...] = (1.0, 1.0)
    weight_convention: str = "matlab"
    tau_min: tuple[float, ...] = (-INF, -INF)
    tau_max: tuple[float, ...] = (INF, INF)
    dtau_min: tuple[float, ...] = (-INF, -INF)
    dtau_max: tuple[float, ...] = (INF, INF)
    z_min: tuple[float, ...] = (-INF, -INF, -INF, -INF)
    z_max: tuple[float, ...] = (INF, INF, INF, INF)
    slack_quadratic: float = 1.0e8
    slack_linear: float = 1.0e6
    T_ref: float = 0.0
    lookahead: bool = True
    reference_from: str = "estimate"
    unconstrained_shortcut: bool = True
    qp_method: str = "active_set"
    warm_shift: bool = False
    qp_variables: str = "torques"
    eps_abs: float = 1.0e-5
    eps_rel: float = 1.0e-5
    max_iter: int = 200
    polishing: bool = True
    check_termination: int = 5
    accept_suboptimal: bool = True
    osqp_extra: dict[str, object] = field(default_factory=dict)

    @property
    def end_effector(self) -> bool:
        """Whether the cost weighs the end effector (``z = [y; C]``)."""
        return max(self.w_ee) > 0.0

    def validate(self, m: int, nz: int) -> None:
        """Raise ``ValueError`` with a clear message for inconsistent settings (``nz``: the
        controlled outputs, measured ones plus the end effector when it is weighed)."""
        if len(self.w_ee) != 2 or len(self.scale_ee) != 2:
            raise ValueError("w_ee and scale_ee must have 2 entries (x, y)")
        if min(self.w_ee) < 0 or min(self.scale_ee) <= 0:
            raise ValueError("w_ee must be >= 0 and scale_ee > 0")
        if self.end_effector:
            nz -= 2
        for name in ("Hp", "Hc"):
            h = getattr(self, name)
            if isinstance(h, bool) or not isinstance(h, int | np.integer) or h < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {h!r}")
        if self.Hc > self.Hp:
            raise ValueError(f"Hc ({self.Hc}) must not exceed Hp ({self.Hp})")
        for name, size in (("w_tau", m), ("w_dtau", m), ("scale_tau", m), ("tau_min", m),
                           ("tau_max", m), ("dtau_min", m), ("dtau_max", m), ("w_z", nz),
                           ("scale_z", nz), ("z_min", nz), ("z_max", nz)):
            if len(getattr(self, name)) != size:
                raise ValueError(f"{name} must have {size} entries")
        if min(self.w_tau + self.w_dtau + self.w_z) < 0:
            raise ValueError("weights must be >= 0")
        if min(self.scale_tau + self.scale_z) <= 0:
            raise ValueError("scale factors must be > 0")
        if self.weight_convention not in ("matlab", "unsquared"):
            raise ValueError("weight_convention must be 'matlab' or 'unsquared'")
        if any(a > b for a, b in zip(self.tau_min, self.tau_max, strict=True)) or any(
                a > b for a, b in zip(self.dtau_min, self.dtau_max, strict=True)) or any(
                a > b for a, b in zip(self.z_min, self.z_max, strict=True)):
            raise ValueError("each lower bound must not exceed its upper bound")
        if max(self.dtau_min) > 0 or min(self.dtau_max) < 0:
            raise ValueError("increment bounds must include 0")
        if self.T_ref < 0:
            raise ValueError("T_ref must be >= 0")
        if self.qp_variables not in ("increments", "torques", "whitened"):
            raise ValueError("qp_variables must be 'increments', 'torques' or 'whitened'")
        if self.qp_method not in ("active_set", "solver"):
            raise ValueError("qp_method must be 'active_set' or 'solver'")
        if self.reference_from not in ("estimate", "measurement"):
            raise ValueError("reference_from must be 'estimate' or 'measurement'")
        if min(self.w_dtau) <= 0 and min(self.w_tau) <= 0:
            raise ValueError("need w_dtau > 0 or w_tau > 0 for a strictly convex QP")

    def solver_settings(self) -> dict[str, object]:
        """Keyword settings of the QP solver (osqp's names), warm starting on."""
        return {"eps_abs": self.eps_abs, "eps_rel": self.eps_rel, "max_iter": self.max_iter,
                "polishing": self.polishing, "warm_starting": True,
                "check_termination": self.check_termination, **self.osqp_extra}

    def quadratic_weights(self) -> tuple[Array, Array, Array]:
        """Diagonals ``(Q (nz,), Rd (m,), Rw (m,))`` of the cost under the chosen convention
        (``Q`` ends with the two end-effector weights when they are used)."""
        wz, sz = np.asarray(self.w_z, float), np.asarray(self.scale_z, float)
        if self.end_effector:
            wz = np.concatenate([wz, np.asarray(self.w_ee, float)])
            sz = np.concatenate([sz, np.asarray(self.scale_ee, float)])
        wd, wt = np.asarray(self.w_dtau, float), np.asarray(self.w_tau, float)
        st = np.asarray(self.scale_tau, float)
        if self.weight_convention == "matlab":
            return (wz / sz) ** 2, (wd / st) ** 2, (wt / st) ** 2
        return wz / sz**2, wd / st**2, wt / st**2
