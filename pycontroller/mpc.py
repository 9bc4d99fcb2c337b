"""Condensed constrained MPC (paper, Eqs. 14-29) solved with osqp.

Prediction (augmented model in deviations, ``z = y``; ``i = 1..Hp``, moves ``l = 0..Hc-1``)::

    Z = Psi xa(k|k) + Upsilon w(k-1) + Theta dW          (Eq. 20)
    Psi_i = C A^i,  Upsilon_i = S_i,  Theta_{i,l} = S_{i-l} (i > l, else 0)
    S_i = sum_{j<i} C A^j B  (step response)

Torques after the control horizon are held: ``w(k+j) = w(k-1) + sum_{l<=min(j,Hc-1)} dw(l)``.

Cost (MATLAB MPC Toolbox form; the paper's Eq. 21 plus the torque term of its Table III)::

    V = sum_{i=1..Hp} ||z(k+i) - r(k+i|k)||^2_Q + sum_{l<Hc} ||dw(l)||^2_Rd
        + sum_{j<Hp} ||w(k+j) - tau_e||^2_Rw + slack terms

with, per channel, weight convention ``"matlab"``: ``Q = (w_z / s_z)^2``,
``Rd = (w_dtau / s_tau)^2``, ``Rw = (w_tau / s_tau)^2`` (weights enter squared, divided by
scale factors), or ``"unsquared"``: ``Q = w_z / s_z^2`` etc.
The QP in ``theta = [dW (Hc m); eps (ns)]`` is
``min 1/2 theta' P theta + q' theta``, ``l <= Aq theta <= u`` with ``P = 2 (Theta' Q Theta + Rd +
Lambda' Rw Lambda)`` and ``q = 2 Theta' Q (Psi xa + Upsilon w - T) + 2 Lambda' Rw 1 w``; its
unconstrained minimizer ``-P^-1 q`` is Eq. (29) (``1/2 H^-1 G`` with ``H = P / 2``, ``G = -q``).

Constraints (Eqs. 23-25): hard torque bounds over the control horizon, hard increment bounds,
and soft output bounds ``z_min - s_z eps <= z <= z_max + s_z eps``, ``eps >= 0`` (one slack per
bounded channel), with cost ``rho_q eps^2 + rho_l eps``.

The QP is built once with a fixed sparsity pattern; per step only ``q, l, u`` change; a model
swap (:meth:`CondensedMpc.set_model`) rewrites the values of ``P`` and ``Aq`` in place. A
time-varying prediction (LTV MPC, :meth:`CondensedMpc.set_prediction`: one model per step of
the horizon) keeps the same pattern too, so osqp only receives new values.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as spa

from pycontroller.disturbance import AugmentedModel
from pycontroller.linear_model import Array
from pycontroller.qp_solver import OsqpRunner

INF = np.inf


@dataclass(frozen=True)
class MpcSettings:
    """MPC tuning; defaults: paper's Table IV with MATLAB's weight convention.

    Attributes:
        Hp: prediction horizon [samples], >= 1.
        Hc: control horizon [samples], 1 <= Hc <= Hp.
        w_tau: (m,) weights on torques. w_dtau: (m,) weights on torque increments.
        w_z: (nz,) weights on z = [u1, u18, q1, q2].
        scale_tau: (m,) torque scale factors [N m]. scale_z: (nz,) output scale factors [rad].
        weight_convention: ``"matlab"`` (squared) or ``"unsquared"``.
        tau_min, tau_max: (m,) torque bounds [N m] (absolute). dtau_min, dtau_max: (m,)
            increment bounds per sample [N m].
        z_min, z_max: (nz,) soft bounds on z [rad] (absolute); infinite entries are unbounded.
        slack_quadratic, slack_linear: soft-constraint penalty ``rho_q eps^2 + rho_l eps``.
        T_ref: time constant of the reference trajectory, Eqs. 10-12 [s]; 0 = raw set-point.
        lookahead: use the future set-points s(k+i) (True) or hold s(k) over the horizon.
        reference_from: ``"estimate"`` (z from the observer) or ``"measurement"`` (y(k)) for the
            error epsilon(k) of Eq. 10.
        unconstrained_shortcut: skip osqp when the unconstrained optimum (Eq. 29) satisfies
            every constraint; it is then the QP's optimum (convex problem).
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
    """

    Hp: int = 10
    Hc: int = 5
    w_tau: tuple[float, ...] = (0.1, 0.1)
    w_dtau: tuple[float, ...] = (0.1, 0.1)
    w_z: tuple[float, ...] = (3000.0, 2000.0, 4000.0, 7000.0)
    scale_tau: tuple[float, ...] = (1.0, 1.0)
    scale_z: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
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
    qp_variables: str = "torques"
    eps_abs: float = 1.0e-5
    eps_rel: float = 1.0e-5
    max_iter: int = 200
    polishing: bool = True
    check_termination: int = 5
    accept_suboptimal: bool = True
    osqp_extra: dict[str, object] = field(default_factory=dict)

    def validate(self, m: int, nz: int) -> None:
        """Raise ``ValueError`` with a clear message for inconsistent settings."""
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
        if self.reference_from not in ("estimate", "measurement"):
            raise ValueError("reference_from must be 'estimate' or 'measurement'")
        if min(self.w_dtau) <= 0 and min(self.w_tau) <= 0:
            raise ValueError("need w_dtau > 0 or w_tau > 0 for a strictly convex QP")

    def quadratic_weights(self) -> tuple[Array, Array, Array]:
        """Diagonals ``(Q (nz,), Rd (m,), Rw (m,))`` of the cost under the chosen convention."""
        wz, sz = np.asarray(self.w_z, float), np.asarray(self.scale_z, float)
        wd, wt = np.asarray(self.w_dtau, float), np.asarray(self.w_tau, float)
        st = np.asarray(self.scale_tau, float)
        if self.weight_convention == "matlab":
            return (wz / sz) ** 2, (wd / st) ** 2, (wt / st) ** 2
        return wz / sz**2, wd / st**2, wt / st**2


@dataclass(frozen=True)
class Prediction:
    """Condensed prediction matrices of Eq. (20) for one model.

    Attributes:
        Psi: (Hp nz, na). Upsilon: (Hp nz, m). Theta: (Hp nz, Hc m).
    """

    Psi: Array
    Upsilon: Array
    Theta: Array


def condense(model: AugmentedModel, Hp: int, Hc: int) -> Prediction:
    """Build ``Psi, Upsilon, Theta`` of Eq. (20) for ``model`` (z = the model's outputs)."""
    A, B, C = model.A, model.B, model.C
    nz, m = C.shape[0], B.shape[1]
    Psi = np.empty((Hp * nz, A.shape[0]))
    steps = np.empty((Hp + 1, nz, m))  # steps[i] = S_i, S_0 = 0
    steps[0] = 0.0
    CAj = C.copy()
    for i in range(1, Hp + 1):
        steps[i] = steps[i - 1] + CAj @ B
        CAj = CAj @ A
        Psi[(i - 1) * nz:i * nz] = CAj
    Upsilon = steps[1:].reshape(Hp * nz, m)
    Theta = np.zeros((Hp * nz, Hc * m))
    for i in range(1, Hp + 1):
        for ll in range(min(i, Hc)):
            Theta[(i - 1) * nz:i * nz, ll * m:(ll + 1) * m] = steps[i - ll]
    return Prediction(Psi=Psi, Upsilon=Upsilon, Theta=Theta)


def condense_ltv(A_seq: Array, B_seq: Array, C: Array, Lam: Array, Hp: int) -> Prediction:
    """``Psi, Upsilon, Theta`` of Eq. (20) for a time-varying prediction model (LTV MPC).

    ``x(k+i+1) = A_i x(k+i) + B_i w(k+i)``, ``z(k+i) = C x(k+i)``; the coefficients of
    ``[xa; w(k-1); dW]`` in ``x(k+i)`` follow ``X_{i+1} = A_i X_i + B_i [0, I, Lambda_i]``.

    Args:
        A_seq: (Hp, na, na) models at the steps ``k .. k+Hp-1`` (augmented, one frame).
        B_seq: (Hp, na, m). C: (nz, na). Lam: (Hp m, Hc m), ``w(k+j) - w(k-1) = Lam_j dW``.
        Hp: prediction horizon.
    """
    na, m = A_seq.shape[1], B_seq.shape[2]
    nz, nd = C.shape[0], Lam.shape[1]
    X = np.zeros((na, na + m + nd))
    X[:, :na] = np.eye(na)
    rows = np.empty((Hp, nz, na + m + nd))
    sel = np.zeros((m, na + m + nd))
    sel[:, na:na + m] = np.eye(m)
    for i in range(Hp):
        sel[:, na + m:] = Lam[i * m:(i + 1) * m]
        X = A_seq[i] @ X + B_seq[i] @ sel
        rows[i] = C @ X
    R = rows.reshape(Hp * nz, na + m + nd)
    return Prediction(Psi=R[:, :na], Upsilon=R[:, na:na + m], Theta=R[:, na + m:])


def _csc_with_pattern(mask: Array) -> tuple[spa.csc_matrix, Array, Array]:
    """CSC matrix whose structure is exactly ``mask`` (explicit zeros kept); returns it with
    the (row, col) index arrays in data order."""
    rows_list, cols_list = [], []
    for j in range(mask.shape[1]):
        r = np.nonzero(mask[:, j])[0]
        rows_list.append(r)
        cols_list.append(np.full(r.size, j))
    rows = np.concatenate(rows_list).astype(np.int64)
    cols = np.concatenate(cols_list).astype(np.int64)
    indptr = np.concatenate([[0], np.cumsum([r.size for r in rows_list])]).astype(np.int64)
    mat = spa.csc_matrix((np.zeros(rows.size), rows, indptr), shape=mask.shape)
    return mat, rows, cols


@dataclass(frozen=True)
class Law:
    """The model-dependent part of the condensed MPC that a step uses (issue 9).

    Attributes:
        Pdw: (Hc m, Hc m) Hessian over dW. Lunc: (Hc m, na + m + Hp nz) unconstrained law
            ``dW = Lunc [xa; w(k-1); T]`` (Eq. 29); the QP's linear term is ``-Pdw Lunc v``.
        Kf: (Hp ns, na + m) free response of the softly bounded outputs, Th_soft: (Hp ns,
            Hc m) their forced response; None without soft bounds.
    """

    Pdw: Array
    Lunc: Array
    Kf: Array | None = None
    Th_soft: Array | None = None


def blend_laws(laws: list[Law], weights: Array) -> Law:
    """Weighted sum of laws (weights >= 0 summing to 1): gain interpolation between designs.

    The blended Hessian stays positive definite (convex combination)."""
    w = [float(x) for x in weights]
    if len(w) != len(laws):
        raise ValueError("one weight per law")
    Pdw = w[0] * laws[0].Pdw
    Lunc = w[0] * laws[0].Lunc
    soft = laws[0].Kf is not None
    Kf = w[0] * laws[0].Kf if soft else None
    Th = w[0] * laws[0].Th_soft if soft else None
    for wi, law in zip(w[1:], laws[1:], strict=True):
        if wi == 0.0:
            continue
        Pdw = Pdw + wi * law.Pdw
        Lunc = Lunc + wi * law.Lunc
        if soft:
            Kf = Kf + wi * law.Kf
            Th = Th + wi * law.Th_soft
    return Law(Pdw, Lunc, Kf, Th)


@dataclass
class MoveResult:
    """Outcome of one MPC solve.

    Attributes:
        dtau: (m,) first increment (deviation units) [N m].
        dW: (Hc m,) the whole optimal increment sequence.
        status: ``"unconstrained"`` (Eq. 29 optimum, feasible), ``"solved"``,
            ``"solved_inaccurate"``, ``"suboptimal"`` (osqp hit ``max_iter``), or
            ``"fallback:<osqp status>"``.
        iterations: osqp iterations (0 when osqp was not called).
        slack: (ns,) slack values (zeros when no soft bounds or unconstrained).
    """

    dtau: Array
    dW: Array
    status: str
    iterations: int
    slack: Array


class CondensedMpc:
    """The QP of the module docstring, built once, updated each step, solved by osqp.

    Args:
        model: augmented discrete model (deviations) used for prediction.
        settings: :class:`MpcSettings`.
    """

    def __init__(self, model: AugmentedModel, settings: MpcSettings | None = None) -> None:
        s = settings if settings is not None else MpcSettings()
        m, nz = model.B.shape[1], model.C.shape[0]
        s.validate(m, nz)
        self.settings = s
        self.m, self.nz, self.Hp, self.Hc = m, nz, int(s.Hp), int(s.Hc)
        self.na = model.n_aug
        self.nd = s.Hc * m
        Qd, Rd, Rw = s.quadratic_weights()
        self._Qbar = np.tile(Qd, s.Hp)            # (Hp nz,)
        self._Rdbar = np.tile(Rd, s.Hc)           # (Hc m,)
        self._Rwbar = np.tile(Rw, s.Hp)           # (Hp m,)
        # Lambda: w(k+j) - w(k-1) = Lambda dW, j = 0..Hp-1 (held after Hc)
        Lam = np.zeros((s.Hp * m, self.nd))
        for j in range(s.Hp):
            for ll in range(min(j + 1, s.Hc)):
                Lam[j * m:(j + 1) * m, ll * m:(ll + 1) * m] = np.eye(m)
        self._Lam = Lam
        self._LamRw = Lam.T * self._Rwbar            # (nd, Hp m)
        self._ones_w = np.tile(np.eye(m), (s.Hp, 1))  # (Hp m, m)
        self._P_const = 2.0 * (np.diag(self._Rdbar) + self._LamRw @ self._Lam)
        self._Kw_const = 2.0 * self._LamRw @ self._ones_w
        self._matrices_stale = False
        # soft output bounds
        zmin, zmax = np.asarray(s.z_min, float), np.asarray(s.z_max, float)
        self._soft_ch = np.nonzero(np.isfinite(zmin) | np.isfinite(zmax))[0]
        self.ns = int(self._soft_ch.size)
        self.nv = self.nd + self.ns
        self._tau_min = np.asarray(s.tau_min, float)
        self._tau_max = np.asarray(s.tau_max, float)
        self._dmin = np.asarray(s.dtau_min, float)
        self._dmax = np.asarray(s.dtau_max, float)
        self._build_structure()
        self._solver: OsqpRunner | None = None
        self._last_was_osqp = False
        self._v = np.zeros(self.na + m + s.Hp * nz)  # [xa; w_prev; T] work vector
        self.set_model(model)

    # ----------------------------------------------------------------- structure
    def _build_structure(self) -> None:
        s, m, nz, nd, ns = self.settings, self.m, self.nz, self.nd, self.ns
        Hp, Hc = s.Hp, s.Hc
        # P: dense upper triangle over dW, diagonal over eps
        Pmask = np.zeros((self.nv, self.nv), dtype=bool)
        Pmask[:nd, :nd] = np.triu(np.ones((nd, nd), dtype=bool))
        Pmask[nd:, nd:] = np.eye(ns, dtype=bool)
        self._P, self._P_rows, self._P_cols = _csc_with_pattern(Pmask)
        # A rows: [torque (Hc m); increments (nd); z upper (Hp ns); z lower (Hp ns); eps (ns)]
        self.n_rows = 2 * nd + 2 * Hp * ns + ns
        Amask = np.zeros((self.n_rows, self.nv), dtype=bool)
        theta_mask = np.zeros((Hp * nz, nd), dtype=bool)
        for i in range(1, Hp + 1):
            theta_mask[(i - 1) * nz:i * nz, :min(i, Hc) * m] = True
        # dW = Tw eta: structural pattern of each block times Tw's pattern
        Tpat = self._transform_pattern()
        Amask[:nd, :nd] = ((self._Lam[:nd] != 0).astype(int) @ Tpat) > 0
        Amask[nd:2 * nd, :nd] = Tpat > 0
        theta_mask = (theta_mask.astype(int) @ Tpat) > 0
        if ns:
            sel = (np.arange(Hp)[:, None] * nz + self._soft_ch[None, :]).ravel()
            self._z_sel = sel
            r0 = 2 * nd
            for blk in range(2):
                rows = slice(r0 + blk * Hp * ns, r0 + (blk + 1) * Hp * ns)
                Amask[rows, :nd] = theta_mask[sel]
                Amask[rows, nd:] = np.tile(np.eye(ns, dtype=bool), (Hp, 1))
            Amask[2 * nd + 2 * Hp * ns:, nd:] = np.eye(ns, dtype=bool)
        self._A, self._A_rows, self._A_cols = _csc_with_pattern(Amask)
        self._l = np.empty(self.n_rows)
        self._u = np.empty(self.n_rows)
        self._q = np.zeros(self.nv)
        # constant bound parts
        self._dmin_t = np.tile(self._dmin, Hc)
        self._dmax_t = np.tile(self._dmax, Hc)
        self._l[nd:2 * nd] = self._dmin_t
        self._u[nd:2 * nd] = self._dmax_t
        if ns:
            self._l[2 * nd + 2 * Hp * ns:] = 0.0
            self._u[2 * nd + 2 * Hp * ns:] = INF
            self._u[2 * nd + Hp * ns:2 * nd + 2 * Hp * ns] = INF
            self._l[2 * nd:2 * nd + Hp * ns] = -INF
            self._q[nd:] = s.slack_linear

    def _transform_pattern(self) -> Array:
        """0/1 pattern of ``Tw`` (dW = Tw eta) for the chosen QP variables."""
        nd, m = self.nd, self.m
        kind = self.settings.qp_variables
        if kind == "increments":
            return np.eye(nd, dtype=int)
        if kind == "torques":
            return (np.eye(nd) - np.eye(nd, k=-m) != 0).astype(int)
        return np.triu(np.ones((nd, nd), dtype=int))  # whitened: Lc^-T is upper triangular

    # ----------------------------------------------------------------- model
    def prepare(self, model: AugmentedModel) -> dict[str, object]:
        """Every model-dependent quantity of the QP for ``model``, without touching the
        running problem (pure; ~0.3-0.5 ms for Hp = 10-20). Pass the result to :meth:`apply`.
        """
        if model.n_aug != self.na or model.B.shape[1] != self.m or model.C.shape[0] != self.nz:
            raise ValueError("model dimensions differ from the ones the QP was built for")
        s, nd, ns, m = self.settings, self.nd, self.ns, self.m
        d: dict[str, object] = {"model": model}
        tau_e = model.base.tau_e
        d["_tau_min_dev"] = self._tau_min - tau_e
        d["_tau_max_dev"] = self._tau_max - tau_e
        z_e = model.base.y_e
        zmin_dev = np.asarray(s.z_min, float) - z_e
        zmax_dev = np.asarray(s.z_max, float) - z_e
        if ns:
            d["_zmin_t"] = np.tile(zmin_dev[self._soft_ch], s.Hp)
            d["_zmax_t"] = np.tile(zmax_dev[self._soft_ch], s.Hp)
        pred = condense(model, s.Hp, s.Hc)
        d["pred"] = pred
        Th, Qb = pred.Theta, self._Qbar
        ThQ = Th.T * Qb                                      # (nd, Hp nz)
        Pdw = 2.0 * (ThQ @ Th + np.diag(self._Rdbar) + self._LamRw @ self._Lam)
        d["_Pdw"] = Pdw
        # q = Kq @ [xa; w_prev; T]  (T: stacked reference deviations, Hp nz)
        Kx = 2.0 * ThQ @ pred.Psi
        Kw = 2.0 * (ThQ @ pred.Upsilon + self._LamRw @ self._ones_w)
        KT = -2.0 * ThQ
        Kq = np.hstack([Kx, Kw, KT])
        d["_Kq"] = Kq
        # unconstrained minimizer dW* = L @ v  (Eq. 29). numpy's solver: scipy's bundled
        # OpenBLAS takes ~20 ms for this 20 x 128 solve on a busy 2-core machine.
        Lc = np.linalg.cholesky(Pdw)  # raises LinAlgError if P is not positive definite
        Lunc = -np.linalg.solve(Pdw, Kq)
        d["_Lunc"] = Lunc
        d["_Lunc_first"] = Lunc[:m].copy()
        # QP variables: dW = Tw eta (see MpcSettings.qp_variables)
        if s.qp_variables == "whitened":
            Tw, Tw_inv = np.linalg.inv(Lc).T, Lc.T.copy()
        elif s.qp_variables == "torques":
            Tw, Tw_inv = np.eye(nd) - np.eye(nd, k=-m), self._Lam[:nd].copy()
        else:
            Tw, Tw_inv = np.eye(nd), np.eye(nd)
        d["_Tw"], d["_Tw_inv"] = Tw, Tw_inv
        d["_Kq_eta"] = Tw.T @ Kq
        Pfull = np.zeros((self.nv, self.nv))
        Pfull[:nd, :nd] = Tw.T @ Pdw @ Tw
        Pfull[nd:, nd:] = 2.0 * s.slack_quadratic * np.eye(ns)
        Afull = np.zeros((self.n_rows, self.nv))
        Afull[:nd, :nd] = self._Lam[:nd] @ Tw
        Afull[nd:2 * nd, :nd] = Tw
        if ns:
            # free response on the softly bounded channels: zf = Kf @ [xa; w_prev]
            sel = self._z_sel
            d["_Kf"] = np.hstack([pred.Psi[sel], pred.Upsilon[sel]])
            Th_soft = pred.Theta[sel]
            d["_Th_soft"] = Th_soft
            sz = np.asarray(s.scale_z, float)[self._soft_ch]
            slack_cols = np.tile(np.diag(sz), (s.Hp, 1))
            r0, hs = 2 * nd, s.Hp * ns
            ThT = Th_soft @ Tw
            Afull[r0:r0 + hs, :nd] = ThT
            Afull[r0:r0 + hs, nd:] = -slack_cols
            Afull[r0 + hs:r0 + 2 * hs, :nd] = ThT
            Afull[r0 + hs:r0 + 2 * hs, nd:] = slack_cols
            Afull[r0 + 2 * hs:, nd:] = np.eye(ns)
        d["_Pdata"] = Pfull[self._P_rows, self._P_cols]
        d["_Adata"] = Afull[self._A_rows, self._A_cols]
        d["_owner"] = id(self)
        return d

    def apply(self, prepared: dict[str, object]) -> None:
        """Install a :meth:`prepare` result: new values of ``P`` and ``Aq`` go to osqp in the
        fixed sparsity pattern (osqp refactors its KKT matrix; ~0.05 ms in all)."""
        if prepared.get("_owner") != id(self):
            raise ValueError("prepared data belongs to another CondensedMpc")
        self.__dict__.update({k: v for k, v in prepared.items() if k != "_owner"})
        Pdata, Adata = self._Pdata, self._Adata
        if self._solver is None:
            self._P.data[:] = Pdata
            self._A.data[:] = Adata
            self._setup_solver()
        else:
            self._solver.update_matrices(Pdata, Adata)
        self._last_was_osqp = False
        self._matrices_stale = False

    def set_model(self, model: AugmentedModel) -> None:
        """Switch the prediction model: :meth:`apply` of :meth:`prepare`."""
        self.apply(self.prepare(model))

    def law_for(self, A_seq: Array, B_seq: Array) -> Law:
        """The condensed law of a time-varying prediction (LTV MPC, issue 9), pure: step
        ``k+i`` of the horizon predicts with ``A_seq[i], B_seq[i]``, augmented, in the frame of
        the current model (same ``x_e``, ``tau_e``, ``y_e``; on the five-bar the discrete model
        does not depend on the frame since nothing depends on q itself); ``C`` stays the
        current model's.

        Args:
            A_seq: (Hp, na, na). B_seq: (Hp, na, m).

        Cost: ~0.3 ms at Hp = 10, ~1 ms at Hp = 20 on this machine (numpy-call bound), so a
        law along a known reference is best computed before the run.
        """
        Hp, na, m = self.Hp, self.na, self.m
        if A_seq.shape != (Hp, na, na) or B_seq.shape != (Hp, na, m):
            raise ValueError(f"A_seq must be ({Hp}, {na}, {na}) and B_seq ({Hp}, {na}, {m}), "
                             f"got {A_seq.shape} and {B_seq.shape}")
        pred = condense_ltv(A_seq, B_seq, self.model.C, self._Lam, Hp)
        Th = pred.Theta
        ThQ = Th.T * self._Qbar
        Pdw = 2.0 * (ThQ @ Th) + self._P_const
        Kq = np.empty((self.nd, self._v.size))
        Kq[:, :na] = 2.0 * ThQ @ pred.Psi
        Kq[:, na:na + m] = 2.0 * (ThQ @ pred.Upsilon) + self._Kw_const
        Kq[:, na + m:] = -2.0 * ThQ
        Lunc = -np.linalg.solve(Pdw, Kq)
        Kf = Th_soft = None
        if self.ns:
            sel = self._z_sel
            Kf = np.hstack([pred.Psi[sel], pred.Upsilon[sel]])
            Th_soft = Th[sel]
        return Law(Pdw=Pdw, Lunc=Lunc, Kf=Kf, Th_soft=Th_soft)

    def law(self) -> Law:
        """The law in use (a copy)."""
        return Law(self._Pdw.copy(), self._Lunc.copy(),
                   None if not self.ns else self._Kf.copy(),
                   None if not self.ns else self._Th_soft.copy())

    def set_law(self, law: Law) -> None:
        """Install a condensed law (from :meth:`law_for`, or a blend of laws, see
        :func:`blend_laws`); ~µs. The new values of ``P`` (and ``Aq`` with soft bounds) go to
        osqp, in the fixed sparsity pattern, only when a step actually needs osqp."""
        if law.Pdw.shape != (self.nd, self.nd) or law.Lunc.shape != (self.nd, self._v.size):
            raise ValueError("law dimensions differ from this MPC's")
        if self.ns and (law.Kf is None or law.Th_soft is None):
            raise ValueError("this MPC has soft output bounds: the law needs Kf and Th_soft")
        self._Pdw, self._Lunc = law.Pdw, law.Lunc
        self._Lunc_first = law.Lunc[:self.m]
        if self.ns:
            self._Kf, self._Th_soft = law.Kf, law.Th_soft
        self._matrices_stale = True

    def set_prediction(self, A_seq: Array, B_seq: Array) -> None:
        """:meth:`set_law` of :meth:`law_for` ``(A_seq, B_seq)``."""
        self.set_law(self.law_for(A_seq, B_seq))

    def _push_matrices(self) -> None:
        """Bring the QP data of the installed law to osqp (values only, same pattern)."""
        nd = self.nd
        self._Kq = -self._Pdw @ self._Lunc
        self._Kq_eta = self._Tw.T @ self._Kq
        Pfull = np.zeros((self.nv, self.nv))
        Pfull[:nd, :nd] = self._Tw.T @ self._Pdw @ self._Tw
        Pfull[nd:, nd:] = 2.0 * self.settings.slack_quadratic * np.eye(self.ns)
        self._Pdata = Pfull[self._P_rows, self._P_cols]
        if self.ns:
            r0, hs = 2 * nd, self.Hp * self.ns
            ThT = self._Th_soft @ self._Tw
            Afull = np.zeros((self.n_rows, self.nv))
            Afull[self._A_rows, self._A_cols] = self._Adata
            Afull[r0:r0 + hs, :nd] = ThT
            Afull[r0 + hs:r0 + 2 * hs, :nd] = ThT
            self._Adata = Afull[self._A_rows, self._A_cols]
        assert self._solver is not None
        self._solver.update_matrices(self._Pdata, self._Adata)
        self._matrices_stale = False

    def _setup_solver(self) -> None:
        s = self.settings
        self._fill_bounds(np.zeros(self.m), np.zeros(self.na + self.m))
        self._solver = OsqpRunner(self._P, self._q, self._A, self._l, self._u, verbose=False,
                                  eps_abs=s.eps_abs, eps_rel=s.eps_rel, max_iter=s.max_iter,
                                  polishing=s.polishing, warm_starting=True,
                                  check_termination=s.check_termination, **s.osqp_extra)

    def _fill_bounds(self, w_prev_dev: Array, xw: Array) -> None:
        nd, ns, Hp = self.nd, self.ns, self.Hp
        m = self.m
        lo = self._l[:nd].reshape(self.Hc, m)
        hi = self._u[:nd].reshape(self.Hc, m)
        lo[:] = self._tau_min_dev - w_prev_dev
        hi[:] = self._tau_max_dev - w_prev_dev
        if ns:
            zf = self._Kf @ xw
            hs = Hp * ns
            self._u[2 * nd:2 * nd + hs] = self._zmax_t - zf
            self._l[2 * nd + hs:2 * nd + 2 * hs] = self._zmin_t - zf

    # ----------------------------------------------------------------- solve
    def linear_term(self, xa: Array, w_prev_dev: Array, T_dev: Array) -> Array:
        """QP linear term over dW, (nd,), for ``xa`` (na,), ``w_prev_dev`` (m,), ``T_dev``
        (Hp, nz) reference deviations."""
        if self._matrices_stale:
            self._push_matrices()
        v = self._v
        na, m = self.na, self.m
        v[:na] = xa
        v[na:na + m] = w_prev_dev
        v[na + m:] = T_dev.ravel()
        return self._Kq @ v

    def unconstrained(self, xa: Array, w_prev_dev: Array, T_dev: Array) -> Array:
        """Eq. (29): the unconstrained optimal increments dW (Hc m,) [N m]."""
        v = self._v
        na, m = self.na, self.m
        v[:na] = xa
        v[na:na + m] = w_prev_dev
        v[na + m:] = T_dev.ravel()
        return self._Lunc @ v

    @property
    def hessian(self) -> Array:
        """(nd, nd) Hessian ``P`` over dW (``2 H`` of Eq. 28)."""
        return self._Pdw

    def _feasible(self, dW: Array, w_prev_dev: Array, xw: Array) -> bool:
        if np.any(dW < self._dmin_t) or np.any(dW > self._dmax_t):
            return False
        w = w_prev_dev + np.cumsum(dW.reshape(self.Hc, self.m), axis=0)
        if np.any(w < self._tau_min_dev) or np.any(w > self._tau_max_dev):
            return False
        if self.ns:
            z = self._Kf @ xw + self._Th_soft @ dW
            if np.any(z > self._zmax_t) or np.any(z < self._zmin_t):
                return False
        return True

    def solve(self, xa: Array, w_prev_dev: Array, T_dev: Array,
              force_qp: bool = False) -> MoveResult:
        """Optimal increments for the estimate ``xa`` (na,), the previous torque deviation
        ``w_prev_dev`` (m,) [N m] and reference deviations ``T_dev`` (Hp, nz).

        Never returns NaN: on osqp failure the increment is the one that brings the previous
        torque inside the torque bounds (``status`` starts with ``"fallback"``).
        """
        s, nd, m = self.settings, self.nd, self.m
        v = self._v
        na = self.na
        v[:na] = xa
        v[na:na + m] = w_prev_dev
        v[na + m:] = T_dev.ravel()
        xw = v[:na + m]
        if not np.all(np.isfinite(v)):  # a diverged estimate or a bad reference
            return self._fallback(w_prev_dev, "fallback:non-finite input", 0)
        if s.unconstrained_shortcut and not force_qp:
            dW = self._Lunc @ v
            if self._feasible(dW, w_prev_dev, xw):
                self._last_was_osqp = False
                return MoveResult(dW[:m].copy(), dW, "unconstrained", 0, np.zeros(self.ns))
        solver = self._solver
        assert solver is not None
        if self._matrices_stale:
            self._push_matrices()
        self._q[:nd] = self._Kq_eta @ v
        self._fill_bounds(w_prev_dev, xw)
        solver.update_vectors(self._q, self._l, self._u)
        if not self._last_was_osqp:
            x0 = np.zeros(self.nv)
            x0[:nd] = self._Tw_inv @ np.clip(self._Lunc @ v, self._dmin_t, self._dmax_t)
            solver.warm_start(x0, np.zeros(self.n_rows))
        code, iters, x, status = solver.solve()
        self._last_was_osqp = True
        finite = x is not None and bool(np.all(np.isfinite(x)))
        accept = (1, 2, 7) if s.accept_suboptimal else (1, 2)
        if finite and code in accept:
            dW = self._Tw @ x[:nd]
            # exact hard bounds on the applied move (osqp meets them to eps_abs only)
            d0 = np.clip(dW[:m], self._dmin, self._dmax)
            d0 = np.clip(w_prev_dev + d0, self._tau_min_dev, self._tau_max_dev) - w_prev_dev
            tag = {1: "solved", 2: "solved_inaccurate", 7: "suboptimal"}[code]
            return MoveResult(d0, dW, tag, iters, np.array(x[nd:]))
        return self._fallback(w_prev_dev, f"fallback:{status}", iters)

    def _fallback(self, w_prev_dev: Array, status: str, iters: int) -> MoveResult:
        """The safe move: previous torque clipped to the torque bounds."""
        self._last_was_osqp = False
        d0 = np.clip(w_prev_dev, self._tau_min_dev, self._tau_max_dev) - w_prev_dev
        dW = np.zeros(self.nd)
        dW[:self.m] = d0
        return MoveResult(d0, dW, status, iters, np.zeros(self.ns))
