"""Exact zero-order-hold discretization of the linear model (paper, Eq. 13).

``x(k+1) - x_e = A (x(k) - x_e) + B (w(k) - tau_e)``, ``y(k) - y_e = C (x(k) - x_e)`` with
``A = expm(F Ts)`` and ``B = int_0^Ts expm(F s) ds G``, both from one ``expm`` of the augmented
matrix ``[[F, G], [0, 0]] Ts`` (Van Loan).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from fmu_build.model.layout import StateLayout
from pycontroller.linear_model import Array, LinearModel

TS_DEFAULT = 1.0e-3
"""Default sampling time [s] (paper, section 5)."""


def zoh_discretize(F: Array, G: Array, Ts: float) -> tuple[Array, Array]:
    """Exact ZOH discretization.

    Args:
        F: (n, n) continuous state matrix [1/s].
        G: (n, m) continuous input matrix.
        Ts: sampling time [s], > 0.

    Returns:
        ``(A, B)``: (n, n) and (n, m) discrete matrices.
    """
    if not Ts > 0.0:
        raise ValueError(f"Ts must be > 0, got {Ts}")
    n, m = G.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = F
    aug[:n, n:] = G
    E = sla.expm(aug * Ts)
    return E[:n, :n].copy(), E[:n, n:].copy()


@dataclass(frozen=True)
class DiscreteModel:
    """Discrete-time model in deviations from ``(x_e, tau_e, y_e)``.

    Attributes:
        A: (n, n), B: (n, m), C: (p, n) discrete matrices.
        x_e: (n,) linearization state, tau_e: (m,) torque [N*m], y_e: (p,) outputs.
        Ts: sampling time [s].
        layout: the state layout of the continuous model (None for a stand-in model).
        C_ee: (2, n) end-effector rows ``C - ee_e = C_ee (x - x_e)`` (from
            :attr:`LinearModel.H_ee`; None for a stand-in model). ee_e: (2,) ``C(x_e)`` [m].
        extra_states: states after the continuous model's (the drive's applied torques and
            the actuation delay's held torques, :mod:`pycontroller.delay`); 0: none.
        B_applied: (n, m) how a torque added to the applied one (noise, an offset) enters:
            the undelayed ZOH input matrix on the continuous model's states, zero on the
            extra ones; None: ``B``.
    """

    A: Array
    B: Array
    C: Array
    x_e: Array
    tau_e: Array
    y_e: Array
    Ts: float
    layout: StateLayout | None = None
    C_ee: Array | None = None
    ee_e: Array | None = None
    extra_states: int = 0
    B_applied: Array | None = None

    @property
    def n_states(self) -> int:
        """Number of states ``n``."""
        return self.A.shape[0]

    @property
    def n_inputs(self) -> int:
        """Number of inputs ``m``."""
        return self.B.shape[1]

    @property
    def n_outputs(self) -> int:
        """Number of outputs ``p``."""
        return self.C.shape[0]

    @property
    def n_model_states(self) -> int:
        """States of the continuous model (the layout's), ``n - extra_states``."""
        return self.A.shape[0] - self.extra_states


def discretize(model: LinearModel, Ts: float = TS_DEFAULT) -> DiscreteModel:
    """ZOH-discretize a :class:`LinearModel` at ``Ts`` [s]."""
    A, B = zoh_discretize(model.F, model.G, Ts)
    return DiscreteModel(A=A, B=B, C=model.H.copy(), x_e=model.x_e.copy(),
                         tau_e=model.tau_e.copy(), y_e=model.y_e, Ts=float(Ts),
                         layout=model.layout,
                         C_ee=None if model.H_ee is None else model.H_ee.copy(),
                         ee_e=None if model.ee_e is None else model.ee_e.copy())
