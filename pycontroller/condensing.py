"""Condensing: the prediction matrices of Eq. (20) and the condensed law of the cost.

Prediction (augmented model in deviations, ``z = y``; ``i = 1..Hp``, moves ``l = 0..Hc-1``)::

    Z = Psi xa(k|k) + Upsilon w(k-1) + Theta dW          (Eq. 20)
    Psi_i = C A^i,  Upsilon_i = S_i,  Theta_{i,l} = S_{i-l} (i > l, else 0)
    S_i = sum_{j<i} C A^j B  (step response)

Torques after the control horizon are held: ``w(k+j) - w(k-1) = Lambda_j dW``.
With the stacked weights ``Q, Rd, Rw`` (:meth:`MpcSettings.quadratic_weights`) the cost over dW
has the Hessian ``Pdw = 2 (Theta' Q Theta + Rd + Lambda' Rw Lambda)`` and the linear term
``Kq [xa; w(k-1); T]`` with ``Kq = 2 [Theta' Q Psi, Theta' Q Upsilon + Lambda' Rw 1, -Theta' Q]``;
the unconstrained minimizer is ``dW = Lunc [xa; w(k-1); T]``, ``Lunc = -Pdw^-1 Kq`` (Eq. 29).
:func:`condensed_law` is the one place that forms them, for a time-invariant
(:func:`condense`) or a time-varying (:func:`condense_ltv`) prediction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pycontroller.disturbance import AugmentedModel
from pycontroller.linear_model import Array
from pycontroller.mpc_settings import MpcSettings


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
    """Build ``Psi, Upsilon, Theta`` of Eq. (20) for ``model`` (z = the model's controlled
    outputs, :attr:`AugmentedModel.C_ctrl`)."""
    A, B, C = model.A, model.B, model.C_ctrl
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


def hold_matrix(Hp: int, Hc: int, m: int) -> Array:
    """``Lambda`` (Hp m, Hc m): ``w(k+j) - w(k-1) = Lambda_j dW``, j = 0..Hp-1 (held after Hc)."""
    Lam = np.zeros((Hp * m, Hc * m))
    for j in range(Hp):
        for ll in range(min(j + 1, Hc)):
            Lam[j * m:(j + 1) * m, ll * m:(ll + 1) * m] = np.eye(m)
    return Lam


@dataclass(frozen=True)
class CostTerms:
    """The model-independent parts of the condensed cost, for one set of settings.

    Attributes:
        Qbar: (Hp nz,) output weights over the horizon. Rdbar: (Hc m,) increment weights.
        Lam: (Hp m, Hc m) :func:`hold_matrix`. LamRw: (Hc m, Hp m) ``Lambda' Rw``.
        Rd_diag: (Hc m, Hc m) ``diag(Rdbar)``. hold_P: (Hc m, Hc m) ``Lambda' Rw Lambda``.
        hold_w: (Hc m, m) ``Lambda' Rw 1`` (the torque term's coefficient of w(k-1)).
    """

    Qbar: Array
    Rdbar: Array
    Lam: Array
    LamRw: Array
    Rd_diag: Array
    hold_P: Array
    hold_w: Array

    @classmethod
    def build(cls, settings: MpcSettings, m: int) -> CostTerms:
        """The terms of ``settings`` for ``m`` inputs."""
        Qd, Rd, Rw = settings.quadratic_weights()
        Hp, Hc = int(settings.Hp), int(settings.Hc)
        Rdbar = np.tile(Rd, Hc)
        Rwbar = np.tile(Rw, Hp)
        Lam = hold_matrix(Hp, Hc, m)
        LamRw = Lam.T * Rwbar
        return cls(Qbar=np.tile(Qd, Hp), Rdbar=Rdbar, Lam=Lam, LamRw=LamRw,
                   Rd_diag=np.diag(Rdbar), hold_P=LamRw @ Lam,
                   hold_w=LamRw @ np.tile(np.eye(m), (Hp, 1)))


@dataclass(frozen=True)
class Law:
    """The model-dependent part of the condensed MPC that a step uses.

    Attributes:
        Pdw: (Hc m, Hc m) Hessian over dW. Lunc: (Hc m, na + m + Hp nz) unconstrained law
            ``dW = Lunc [xa; w(k-1); T]`` (Eq. 29); the QP's linear term is ``-Pdw Lunc v``.
        Kf: (Hp ns, na + m) free response of the softly bounded outputs, Th_soft: (Hp ns,
            Hc m) their forced response; None without soft bounds.
        Pinv: (Hc m, Hc m) ``Pdw^-1``, for the exact solver of the hard-bounded QP
            (:mod:`pycontroller.active_set`); None when not formed (e.g. a blend of laws: the
            MPC then inverts ``Pdw`` on the first constrained step).
    """

    Pdw: Array
    Lunc: Array
    Kf: Array | None = None
    Th_soft: Array | None = None
    Pinv: Array | None = None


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


def condensed_law(pred: Prediction, cost: CostTerms,
                  soft_rows: Array | None = None) -> tuple[Law, Array]:
    """The condensed law of ``pred`` under ``cost`` (module docstring), and ``Kq``.

    Args:
        pred: the prediction matrices. cost: the weights.
        soft_rows: rows of ``Z`` (Hp ns,) of the softly bounded channels, or None.

    Returns:
        ``(law, Kq)``: the :class:`Law` and ``Kq`` (Hc m, na + m + Hp nz).

    Raises:
        numpy.linalg.LinAlgError: ``Pdw`` is not positive definite.
    """
    Th = pred.Theta
    ThQ = Th.T * cost.Qbar                                     # (nd, Hp nz)
    Pdw = 2.0 * (ThQ @ Th + cost.Rd_diag + cost.hold_P)
    Kq = np.hstack([2.0 * ThQ @ pred.Psi, 2.0 * (ThQ @ pred.Upsilon + cost.hold_w), -2.0 * ThQ])
    np.linalg.cholesky(Pdw)  # raises LinAlgError if Pdw is not positive definite
    # numpy's solver: scipy's bundled OpenBLAS takes ~20 ms for this 20 x 128 solve on a busy
    # 2-core machine
    Lunc = -np.linalg.solve(Pdw, Kq)
    Pinv = np.linalg.inv(Pdw)
    if soft_rows is None:
        return Law(Pdw=Pdw, Lunc=Lunc, Pinv=Pinv), Kq
    Kf = np.hstack([pred.Psi[soft_rows], pred.Upsilon[soft_rows]])
    return Law(Pdw=Pdw, Lunc=Lunc, Kf=Kf, Th_soft=Th[soft_rows], Pinv=Pinv), Kq
