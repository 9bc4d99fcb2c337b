"""Linear closed-loop analysis: plant + Kalman observer + unconstrained MPC.

With no active constraint the MPC is the linear law ``dW = L [xa; w(k-1); T]`` (Eq. 29), so the
loop on a linear plant ``(A_p, B_p, C_p)`` (deviations, same state size as the design's plant
or any other model, e.g. a linearization at another pose) is linear. Loop state
``s(k) = [x(k); xa(k-1|k-1); w(k-1)]``::

    xa(k|k) = (I - K Ca)(Aa xa(k-1|k-1) + Ba w(k-1)) + K Cp x(k)
    w(k)    = w(k-1) + L_x xa(k|k) + L_w w(k-1)          (regulation, T = 0)
    x(k+1)  = Ap x(k) + Bp w(k)

Its spectral radius decides stability of the frozen loop (docs/controller.md). A plant with an
actuation delay or a drive lag is the exact discretization of :mod:`pycontroller.delay` (its
state then carries the held torques): :func:`delayed_loop_matrix`.
"""

from __future__ import annotations

import numpy as np

from pycontroller.controller import Controller
from pycontroller.delay import discretize_delayed
from pycontroller.linear_model import Array, LinearModel
from pycontroller.prediction import DiscreteModel


def closed_loop_matrix(ctrl: Controller, plant: DiscreteModel | None = None,
                       law: Controller | None = None) -> Array:
    """Closed-loop transition matrix (n + na + m square) of ``ctrl`` on ``plant``.

    Args:
        ctrl: a controller (its current design, gain and unconstrained MPC law are used).
        plant: discrete plant in deviations; default the controller's own model.
        law: take the unconstrained MPC law from this controller instead (same augmented
            state), ``ctrl`` keeping the observer: e.g. to tell an observer's model error
            from the law's.
    """
    model = ctrl.observer.model
    p = plant if plant is not None else model.base
    Aa, Ba, Ca = model.A, model.B, model.C
    K = ctrl.observer.kf.K
    n, na, m = p.n_states, model.n_aug, p.n_inputs
    L = (law if law is not None else ctrl).mpc.first_move_gain  # (m, na + m + Hp nz)
    Lx, Lw = L[:, :na], L[:, na:na + m]
    IKC = np.eye(na) - K @ Ca
    # xa(k) = Xx x + Xa xa(k-1) + Xw w(k-1)
    Xx = K @ p.C
    Xa = IKC @ Aa
    Xw = IKC @ Ba
    # w(k) = Wx x + Wa xa(k-1) + Ww w(k-1)
    Wx = Lx @ Xx
    Wa = Lx @ Xa
    Ww = np.eye(m) + Lx @ Xw + Lw
    M = np.zeros((n + na + m, n + na + m))
    M[:n, :n] = p.A + p.B @ Wx
    M[:n, n:n + na] = p.B @ Wa
    M[:n, n + na:] = p.B @ Ww
    M[n:n + na, :n] = Xx
    M[n:n + na, n:n + na] = Xa
    M[n:n + na, n + na:] = Xw
    M[n + na:, :n] = Wx
    M[n + na:, n:n + na] = Wa
    M[n + na:, n + na:] = Ww
    return M


def delayed_loop_matrix(ctrl: Controller, plant: LinearModel, delay: float,
                        drive_time_constant: float = 0.0) -> Array:
    """:func:`closed_loop_matrix` of ``ctrl`` on the continuous ``plant`` discretized at the
    controller's period with an actuation ``delay`` [s] and a drive lag of time constant
    ``drive_time_constant`` [s] (the plant's, which may differ from the design's
    ``design_delay``); square of size ``n + N m + na + m`` (``N`` held torques)."""
    p = discretize_delayed(plant, ctrl.settings.Ts, delay, drive_time_constant)
    return closed_loop_matrix(ctrl, p)


def state_feedback_matrix(ctrl: Controller, plant: DiscreteModel) -> Array:
    """Transition matrix (n + m square) of ``ctrl``'s unconstrained law on ``plant`` with the
    plant state known (no observer, disturbance estimates zero); loop state
    ``[x(k); w(k-1)]``: ``w(k) = w(k-1) + L_x x(k) + L_w w(k-1)``, ``x(k+1) = Ap x + Bp w(k)``."""
    na = ctrl.observer.model.n_aug
    n, m = plant.n_states, plant.n_inputs
    L = ctrl.mpc.first_move_gain
    Lx, Lw = L[:, :n], L[:, na:na + m]
    Ww = np.eye(m) + Lw
    return np.block([[plant.A + plant.B @ Lx, plant.B @ Ww], [Lx, Ww]])


def leading_eigenvalue(M: Array, Ts: float) -> tuple[float, float]:
    """``(|z|, f)`` of the eigenvalue of ``M`` with the largest modulus, ``f`` its frequency
    ``|arg z| / (2 pi Ts)`` [Hz] (at most the Nyquist frequency)."""
    ev = np.linalg.eigvals(M)
    z = ev[int(np.argmax(np.abs(ev)))]
    return float(abs(z)), float(abs(np.angle(z)) / (2.0 * np.pi * Ts))


def spectral_radius(M: Array) -> float:
    """Largest eigenvalue modulus of ``M``."""
    return float(np.max(np.abs(np.linalg.eigvals(M))))
