"""The QP of the condensed MPC: fixed sparsity pattern, variable transform, matrix values.

The QP in ``theta = [eta (Hc m); eps (ns)]`` with ``dW = Tw eta`` is
``min 1/2 theta' P theta + q' theta``, ``l <= Aq theta <= u``:

- ``P = blkdiag(Tw' Pdw Tw, 2 rho_q I)``, ``q = [Tw' Kq v; rho_l 1]``, ``v = [xa; w(k-1); T]``;
- rows of ``Aq``: torques over the control horizon ``Lambda_{0..Hc-1} Tw`` (Hc m), increments
  ``Tw`` (Hc m), soft upper and lower output bounds ``[Theta_s Tw, -/+ S_z]`` (Hp ns each),
  slacks ``eps >= 0`` (ns).

The pattern (:class:`QpStructure`) is built once; a model or a law changes only the values
(:func:`matrix_values`, the one place that assembles ``P`` and ``Aq``). :class:`PreparedModel`
holds everything model-dependent that a step uses, computed without touching a running problem.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as spa

from pycontroller.condensing import CostTerms, Law, condense, condensed_law
from pycontroller.disturbance import AugmentedModel
from pycontroller.linear_model import Array
from pycontroller.mpc_settings import INF, MpcSettings

QP_VARIABLES = ("increments", "torques", "whitened")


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


def transform_pattern(kind: str, nd: int, m: int) -> Array:
    """0/1 pattern (nd, nd) of ``Tw`` (dW = Tw eta) for the QP variables ``kind``."""
    if kind == "increments":
        return np.eye(nd, dtype=int)
    if kind == "torques":
        return (np.eye(nd) - np.eye(nd, k=-m) != 0).astype(int)
    return np.triu(np.ones((nd, nd), dtype=int))  # whitened: Lc^-T is upper triangular


def variable_transform(kind: str, Pdw: Array, Lam: Array, m: int) -> tuple[Array, Array]:
    """``(Tw, Tw^-1)`` (nd, nd) of the QP variables ``kind`` (:attr:`MpcSettings.qp_variables`):
    identity, torques relative to w(k-1) (``Tw^-1 = Lambda_{0..Hc-1}``), or whitened
    (``Tw = Lc^-T`` with ``Pdw = Lc Lc'``: identity Hessian)."""
    nd = Pdw.shape[0]
    if kind == "whitened":
        Lc = np.linalg.cholesky(Pdw)
        return np.linalg.inv(Lc).T, Lc.T.copy()
    if kind == "torques":
        return np.eye(nd) - np.eye(nd, k=-m), Lam[:nd].copy()
    return np.eye(nd), np.eye(nd)


@dataclass(frozen=True)
class QpStructure:
    """Sizes, sparsity pattern and constant data of the QP for one set of settings.

    Attributes:
        nd: moves (Hc m). ns: softly bounded channels. nv: variables (nd + ns).
        n_rows: constraint rows (2 nd + 2 Hp ns + ns).
        soft_ch: (ns,) softly bounded channels of z. soft_rows: (Hp ns,) their rows of Z.
        slack_cols: (Hp ns, ns) ``S_z`` (the scale factors of the soft channels).
        P, A: CSC matrices with the pattern (values zero). P_rows, P_cols, A_rows, A_cols:
            (row, col) of each stored entry, in data order.
        dmin_t, dmax_t: (nd,) increment bounds over the control horizon [N m].
    """

    nd: int
    ns: int
    nv: int
    n_rows: int
    soft_ch: Array
    soft_rows: Array | None
    slack_cols: Array
    P: spa.csc_matrix
    P_rows: Array
    P_cols: Array
    A: spa.csc_matrix
    A_rows: Array
    A_cols: Array
    dmin_t: Array
    dmax_t: Array

    @classmethod
    def build(cls, settings: MpcSettings, m: int, nz: int, Lam: Array) -> QpStructure:
        """The structure for ``settings`` with ``m`` inputs, ``nz`` outputs and the hold
        matrix ``Lam`` (Hp m, Hc m)."""
        s = settings
        Hp, Hc = int(s.Hp), int(s.Hc)
        nd = Hc * m
        zmin, zmax = np.asarray(s.z_min, float), np.asarray(s.z_max, float)
        soft_ch = np.nonzero(np.isfinite(zmin) | np.isfinite(zmax))[0]
        ns = int(soft_ch.size)
        nv = nd + ns
        n_rows = 2 * nd + 2 * Hp * ns + ns
        # P: dense upper triangle over dW, diagonal over eps
        Pmask = np.zeros((nv, nv), dtype=bool)
        Pmask[:nd, :nd] = np.triu(np.ones((nd, nd), dtype=bool))
        Pmask[nd:, nd:] = np.eye(ns, dtype=bool)
        P, P_rows, P_cols = _csc_with_pattern(Pmask)
        Amask = np.zeros((n_rows, nv), dtype=bool)
        theta_mask = np.zeros((Hp * nz, nd), dtype=bool)
        for i in range(1, Hp + 1):
            theta_mask[(i - 1) * nz:i * nz, :min(i, Hc) * m] = True
        # dW = Tw eta: structural pattern of each block times Tw's pattern
        Tpat = transform_pattern(s.qp_variables, nd, m)
        Amask[:nd, :nd] = ((Lam[:nd] != 0).astype(int) @ Tpat) > 0
        Amask[nd:2 * nd, :nd] = Tpat > 0
        theta_mask = (theta_mask.astype(int) @ Tpat) > 0
        soft_rows = None
        if ns:
            soft_rows = (np.arange(Hp)[:, None] * nz + soft_ch[None, :]).ravel()
            r0 = 2 * nd
            for blk in range(2):
                rows = slice(r0 + blk * Hp * ns, r0 + (blk + 1) * Hp * ns)
                Amask[rows, :nd] = theta_mask[soft_rows]
                Amask[rows, nd:] = np.tile(np.eye(ns, dtype=bool), (Hp, 1))
            Amask[2 * nd + 2 * Hp * ns:, nd:] = np.eye(ns, dtype=bool)
        A, A_rows, A_cols = _csc_with_pattern(Amask)
        sz = np.asarray(s.scale_z, float)[soft_ch]
        return cls(nd=nd, ns=ns, nv=nv, n_rows=n_rows, soft_ch=soft_ch, soft_rows=soft_rows,
                   slack_cols=np.tile(np.diag(sz), (Hp, 1)), P=P, P_rows=P_rows,
                   P_cols=P_cols, A=A, A_rows=A_rows, A_cols=A_cols,
                   dmin_t=np.tile(np.asarray(s.dtau_min, float), Hc),
                   dmax_t=np.tile(np.asarray(s.dtau_max, float), Hc))

    def constant_vectors(self, settings: MpcSettings) -> tuple[Array, Array, Array]:
        """``(q, l, u)`` with their model-independent parts set (increment and slack bounds,
        the slacks' linear cost) and zeros elsewhere."""
        nd, ns, hs = self.nd, self.ns, int(settings.Hp) * self.ns
        q = np.zeros(self.nv)
        lo = np.zeros(self.n_rows)
        hi = np.zeros(self.n_rows)
        lo[nd:2 * nd] = self.dmin_t
        hi[nd:2 * nd] = self.dmax_t
        if ns:
            lo[2 * nd + 2 * hs:] = 0.0
            hi[2 * nd + 2 * hs:] = INF
            hi[2 * nd + hs:2 * nd + 2 * hs] = INF
            lo[2 * nd:2 * nd + hs] = -INF
            q[nd:] = settings.slack_linear
        return q, lo, hi


def matrix_values(qs: QpStructure, Pdw: Array, Th_soft: Array | None, Tw: Array,
                  slack_quadratic: float, Lam: Array) -> tuple[Array, Array]:
    """The values of ``P`` and ``Aq`` in the pattern of ``qs`` (data order).

    Args:
        Pdw: (nd, nd) Hessian over dW. Th_soft: (Hp ns, nd) forced response of the softly
            bounded outputs (None without soft bounds). Tw: (nd, nd) variable transform.
        slack_quadratic: ``rho_q``. Lam: (Hp m, Hc m) hold matrix.
    """
    nd, ns = qs.nd, qs.ns
    Pfull = np.zeros((qs.nv, qs.nv))
    Pfull[:nd, :nd] = Tw.T @ Pdw @ Tw
    Pfull[nd:, nd:] = 2.0 * slack_quadratic * np.eye(ns)
    Afull = np.zeros((qs.n_rows, qs.nv))
    Afull[:nd, :nd] = Lam[:nd] @ Tw
    Afull[nd:2 * nd, :nd] = Tw
    if ns:
        assert Th_soft is not None
        r0, hs = 2 * nd, qs.slack_cols.shape[0]
        ThT = Th_soft @ Tw
        Afull[r0:r0 + hs, :nd] = ThT
        Afull[r0:r0 + hs, nd:] = -qs.slack_cols
        Afull[r0 + hs:r0 + 2 * hs, :nd] = ThT
        Afull[r0 + hs:r0 + 2 * hs, nd:] = qs.slack_cols
        Afull[r0 + 2 * hs:, nd:] = np.eye(ns)
    return Pfull[qs.P_rows, qs.P_cols], Afull[qs.A_rows, qs.A_cols]


@dataclass(frozen=True)
class PreparedModel:
    """Everything model-dependent of one MPC's QP, for one model (see
    :meth:`pycontroller.mpc.CondensedMpc.prepare`).

    Attributes:
        owner: ``id`` of the :class:`~pycontroller.mpc.CondensedMpc` it was prepared for.
        model: the augmented model.
        law: the condensed law (Hessian, unconstrained gain, soft-bound responses).
        Kq: (nd, na + m + Hp nz) linear-term gain over dW, ``q_dW = Kq v``.
        Tw, Tw_inv: (nd, nd) variable transform ``dW = Tw eta`` and its inverse.
        Pdata, Adata: values of ``P`` and ``Aq`` in the fixed pattern.
        tau_min_dev, tau_max_dev: (m,) torque bounds in deviations from ``tau_e`` [N m].
        zmin_t, zmax_t: (Hp ns,) soft bounds in deviations from ``y_e`` over the horizon
            [rad] (None without soft bounds).
    """

    owner: int
    model: AugmentedModel
    law: Law
    Kq: Array
    Tw: Array
    Tw_inv: Array
    Pdata: Array
    Adata: Array
    tau_min_dev: Array
    tau_max_dev: Array
    zmin_t: Array | None = None
    zmax_t: Array | None = None


def prepare_model(model: AugmentedModel, settings: MpcSettings, cost: CostTerms,
                  qs: QpStructure, owner: int) -> PreparedModel:
    """The :class:`PreparedModel` of ``model`` (pure; ~0.3-0.5 ms for Hp = 10-20)."""
    s = settings
    law, Kq = condensed_law(condense(model, s.Hp, s.Hc), cost, qs.soft_rows)
    m = model.B.shape[1]
    Tw, Tw_inv = variable_transform(s.qp_variables, law.Pdw, cost.Lam, m)
    Pdata, Adata = matrix_values(qs, law.Pdw, law.Th_soft, Tw, s.slack_quadratic, cost.Lam)
    tau_e, z_e = model.base.tau_e, model.base.y_e  # soft bounds: measured outputs only
    zmin_t = zmax_t = None
    if qs.ns:
        zmin_t = np.tile((np.asarray(s.z_min, float) - z_e)[qs.soft_ch], s.Hp)
        zmax_t = np.tile((np.asarray(s.z_max, float) - z_e)[qs.soft_ch], s.Hp)
    return PreparedModel(owner=owner, model=model, law=law, Kq=Kq, Tw=Tw, Tw_inv=Tw_inv,
                         Pdata=Pdata, Adata=Adata,
                         tau_min_dev=np.asarray(s.tau_min, float) - tau_e,
                         tau_max_dev=np.asarray(s.tau_max, float) - tau_e,
                         zmin_t=zmin_t, zmax_t=zmax_t)
