"""The best end-effector tracking any controller can achieve on the linearized plant when the
whole path is known in advance: a lower bound for every MPC, whatever its horizon and weights.

Tip tracking on flexible links is non-minimum phase: the torques act at the cranks, and the
tip follows only through the deflection of the links. A motion that starts accelerating at
t = 0 (the 3rd-order time law) from rest therefore leaves an error that no finite (or
infinite) preview removes. This module computes the least possible maximum error by offline
optimal control over the whole motion, as a linear program.

Model (discrete, Ts; in absolute coordinates, since nothing in the linearized plant depends on
``q`` itself, the model of the pose nearest to the reference is used at each step)::

    x(k+1) = A_k x(k) + B_k tau(k),   x(0) = x0 (at rest, on the reference)
    e(k)   = J_k (q(k) - q_D(k)) + S u(k)          (end-effector error, first order)

``J_k = dC/dq`` at the reference pose ``q_D(k)`` and ``S = dC/du`` (the model's end-effector
rows). The Euclidean norm is bounded from below by its support function on ``n_dir``
directions ``d_i``: ``max_i d_i' e <= |e| <= max_i d_i' e / cos(pi / n_dir)``. The LP

    min t  subject to the dynamics and  d_i' e(k) <= t  (every k = 1..N, every i)

has the optimum ``t*``, so the least achievable ``max_k |e(k)|`` lies in
``[t*, t* / cos(pi / n_dir)]``; :attr:`PreviewBound.achieved` is that of the LP's own torques,
simulated on the same model. The torques are free, or bounded by ``tau_max``; the state is
known exactly (no observer, no noise): the figure is a bound for the controller, not a
design. With free torques the bound is near zero (the linear model can be inverted with the
path known); the torque bound is what makes it informative.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as spa
from scipy.optimize import linprog

from pycontroller.linear_model import Array
from pycontroller.prediction import DiscreteModel

#: The error is computed in mm inside the LP (better scaled for the solver).
_MM = 1.0e3


@dataclass(frozen=True)
class PreviewBound:
    """Outcome of :func:`preview_bound` (``tau_max``: the torque bound it was computed with).

    Attributes:
        bound: ``t*`` [m]: no controller gets ``max_k |e(k)|`` below it on this model.
        achieved: ``max_k |e(k)|`` [m] of the LP's torques on the same model (at most
            ``bound / cos(pi / n_dir)``): the least achievable error lies in
            ``[bound, achieved]``.
        t_max: time of the largest error of the LP's solution [s].
        tau: (N, m) the optimal torques [N m]. error: (N + 1, 2) their end-effector error [m].
        n_dir: directions of the polygonal norm.
    """

    bound: float
    achieved: float
    t_max: float
    tau: Array
    error: Array
    n_dir: int
    tau_max: float = np.inf


def _directions(n_dir: int) -> Array:
    a = 2.0 * np.pi * np.arange(n_dir) / n_dir
    return np.column_stack([np.cos(a), np.sin(a)])


def simulate(models: Sequence[DiscreteModel], index: Array, x0: Array, tau: Array) -> Array:
    """States (N + 1, n) of the model sequence (``models[index[k]]`` at step k) from ``x0``
    (n,) under ``tau`` (N, m), absolute coordinates."""
    N = tau.shape[0]
    x = np.empty((N + 1, x0.size))
    x[0] = x0
    for k in range(N):
        dm = models[int(index[k])]
        x[k + 1] = dm.A @ x[k] + dm.B @ tau[k]
    return x


def preview_bound(models: Sequence[DiscreteModel], index: Array, x0: Array, q_D: Array,
                  J: Array, n_dir: int = 16, tau_max: float = np.inf,
                  method: str = "highs-ipm") -> PreviewBound:
    """The least maximum end-effector error over the whole motion (module docstring).

    Args:
        models: discrete plant models with end-effector rows (``C_ee``) and a state layout.
        index: (N,) int, the model used on step k -> k+1.
        x0: (n,) initial state (absolute; at rest on the reference).
        q_D: (N + 1, 2) reference crank angles [rad]. J: (N + 1, 2, 2) ``dC/dq`` at ``q_D``
            [m/rad].
        n_dir: directions of the polygonal norm (>= 4).
        tau_max: torque bound ``|tau_i| <= tau_max`` [N m] (inf: free torques).
        method: scipy's HiGHS method (the interior point is the fast one at this size).

    Raises:
        RuntimeError: the LP solver did not find the optimum.
    """
    lay = models[0].layout
    if lay is None or models[0].C_ee is None:
        raise ValueError("the models need a state layout and end-effector rows")
    N = int(index.size)
    n, m = models[0].A.shape[0], models[0].B.shape[1]
    S = models[0].C_ee[:, lay.u]                      # dC/du (2, n_u), constant
    D = _directions(n_dir)                            # (n_dir, 2)
    nx, nt = N * n, N * m
    nv = nx + nt + 1
    # dynamics: x_{k+1} - A_k x_k - B_k tau_k = 0 (x_0 known), variables x_1..x_N, tau_0..
    rows, cols, vals = [], [], []
    b_eq = np.zeros(nx)
    for k in range(N):
        dm = models[int(index[k])]
        r = k * n + np.arange(n)
        rows.append(r)
        cols.append(r)
        vals.append(np.ones(n))
        if k > 0:
            Ai = spa.coo_matrix(-dm.A)
            rows.append(k * n + Ai.row)
            cols.append((k - 1) * n + Ai.col)
            vals.append(Ai.data)
        else:
            b_eq[:n] = dm.A @ x0
        Bi = spa.coo_matrix(-dm.B)
        rows.append(k * n + Bi.row)
        cols.append(nx + k * m + Bi.col)
        vals.append(Bi.data)
    A_eq = spa.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(nx, nv))
    # error rows: d_i' (J_k q_k + S u_k) * MM - t <= d_i' J_k q_D(k) * MM, k = 1..N
    q_cols = np.arange(lay.q.start, lay.q.stop)
    u_cols = np.arange(lay.u.start, lay.u.stop)
    rows, cols, vals = [], [], []
    b_ub = np.empty(N * n_dir)
    DS = D @ S * _MM                                  # (n_dir, n_u)
    for k in range(1, N + 1):
        base = (k - 1) * n
        r0 = (k - 1) * n_dir
        DJ = D @ J[k] * _MM                           # (n_dir, 2)
        rr = r0 + np.arange(n_dir)
        for block, cc in ((DJ, q_cols), (DS, u_cols)):
            rows.append(np.repeat(rr, cc.size))
            cols.append(np.tile(base + cc, n_dir))
            vals.append(block.ravel())
        rows.append(rr)
        cols.append(np.full(n_dir, nv - 1))
        vals.append(-np.ones(n_dir))
        b_ub[rr] = DJ @ q_D[k]
    A_ub = spa.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(N * n_dir, nv))
    c = np.zeros(nv)
    c[-1] = 1.0
    tb = (None, None) if not np.isfinite(tau_max) else (-float(tau_max), float(tau_max))
    bounds = [(None, None)] * nx + [tb] * nt + [(0.0, None)]
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds,
                  method=method)
    if res.status != 0:
        raise RuntimeError(f"the bound's LP failed: {res.message}")
    tau = res.x[nx:nx + nt].reshape(N, m)
    x = simulate(models, index, x0, tau)
    err = (np.einsum("kij,kj->ki", J, x[:, lay.q] - q_D) + x[:, lay.u] @ S.T)
    norm = np.hypot(err[:, 0], err[:, 1])
    k_max = int(np.argmax(norm))
    Ts = models[0].Ts
    return PreviewBound(bound=float(res.x[-1]) / _MM, achieved=float(norm[k_max]),
                        t_max=k_max * Ts, tau=tau, error=err, n_dir=n_dir,
                        tau_max=float(tau_max))
