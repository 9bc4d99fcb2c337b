"""Exact discretization of the linear model with an actuation delay and a drive lag.

The torque commanded at ``t_k`` acts from ``t_k + d`` on (before that the previous one is
held), ``d = n Ts + f`` with ``n`` whole samples and ``0 <= f < Ts``. Over ``[t_k, t_k+1)`` the
plant sees ``u(k-n-1)`` on ``[t_k, t_k + f)`` and ``u(k-n)`` after it, so, exactly::

    x(k+1) = A x(k) + B1 u(k-n-1) + B0 u(k-n)
    A  = expm(F Ts)
    B0 = int_0^(Ts-f) expm(F s) ds G                   (the newer torque, acting last)
    B1 = expm(F (Ts-f)) int_0^f expm(F s) ds G          (the older torque, acting first)

The model's state is augmented by the held torques ``h_j = u(k-j)``, ``j = 1 .. N`` (a shift
chain, the most recent first; ``N = n`` for a whole-sample delay, ``n + 1`` with a fraction),
which the controller knows because it commanded them. A first-order drive lag
``T_d dtau_a/dt = tau_c - tau_a`` between commanded and applied torque is added to the
continuous model (state ``tau_a``) before discretizing, so it is integrated exactly for a held
command. With ``d = 0`` and no lag the model is :func:`pycontroller.prediction.discretize`'s.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from pycontroller.linear_model import Array, LinearModel
from pycontroller.prediction import DiscreteModel, discretize, zoh_discretize

#: A fraction of a sample below ``DELAY_SNAP * Ts`` counts as a whole number of samples
#: (a delay given as ``n * Ts`` in floating point is not split into a vanishing fraction).
DELAY_SNAP = 1.0e-9


def split_delay(delay: float, Ts: float) -> tuple[int, float]:
    """``(n, f)`` with ``delay = n Ts + f``, ``n >= 0`` whole samples and ``0 <= f < Ts`` [s];
    ``f`` within ``DELAY_SNAP * Ts`` of 0 or ``Ts`` snaps to a whole sample.

    Raises:
        ValueError: ``delay`` negative or not finite, or ``Ts`` not > 0.
    """
    if not (math.isfinite(delay) and delay >= 0.0):
        raise ValueError(f"the actuation delay must be finite and >= 0 s, got {delay}")
    if not Ts > 0.0:
        raise ValueError(f"Ts must be > 0, got {Ts}")
    r = delay / Ts
    n = math.floor(r)
    frac = r - n
    if frac > 1.0 - DELAY_SNAP:
        return n + 1, 0.0
    if frac < DELAY_SNAP:
        return n, 0.0
    return n, delay - n * Ts


def fractional_delay_matrices(F: Array, G: Array, Ts: float,
                              f: float) -> tuple[Array, Array, Array]:
    """The exact one-sample matrices with the torque switching ``f`` after the sample.

    Van Loan block exponentials ``expm([[F, G], [0, 0]] t)``: at ``t = Ts`` for ``A`` (the
    plain ZOH's, bit for bit), at ``Ts - f`` for ``B0`` and ``expm(F (Ts - f))``, at ``f``
    for ``int_0^f expm(F s) ds G``.

    Args:
        F: (n, n) continuous state matrix [1/s]. G: (n, m) input matrix.
        Ts: sampling time [s], > 0. f: fraction of the delay [s], ``0 < f < Ts``.

    Returns:
        ``(A, B0, B1)``: (n, n), (n, m), (n, m): ``x(k+1) = A x + B1 u_old + B0 u_new``,
        ``u_old`` acting over ``[0, f)``, ``u_new`` over ``[f, Ts)``.
    """
    if not 0.0 < f < Ts:
        raise ValueError(f"the fraction must be in (0, Ts) = (0, {Ts}), got {f}")
    A = zoh_discretize(F, G, Ts)[0]
    Phi_a, B0 = zoh_discretize(F, G, Ts - f)
    Gam_b = zoh_discretize(F, G, f)[1]
    return A, B0, Phi_a @ Gam_b


def with_drive(model: LinearModel, time_constant: float) -> LinearModel:
    """``model`` with a first-order drive on each torque, ``T dtau_a/dt = tau_c - tau_a``.

    State ``[x (n); tau_a (m)]`` (``tau_a`` the applied torque [N m], at ``tau_e`` in the
    linearization point); input the commanded torque; outputs and end-effector rows padded
    with zeros. ``time_constant`` [s] is ``1 / (2 pi f_c)`` of a current loop of bandwidth
    ``f_c``; 0 returns ``model`` itself (an ideal drive).

    Raises:
        ValueError: ``time_constant`` negative or not finite.
    """
    if not (math.isfinite(time_constant) and time_constant >= 0.0):
        raise ValueError(f"the drive time constant must be finite and >= 0 s, "
                         f"got {time_constant}")
    if time_constant == 0.0:
        return model
    n, m = model.G.shape
    F = np.zeros((n + m, n + m))
    F[:n, :n] = model.F
    F[:n, n:] = model.G
    F[n:, n:] = -np.eye(m) / time_constant
    G = np.zeros((n + m, m))
    G[n:] = np.eye(m) / time_constant

    def pad(H: Array | None) -> Array | None:
        return None if H is None else np.hstack([H, np.zeros((H.shape[0], m))])

    H = pad(model.H)
    assert H is not None
    return replace(model, F=F, G=G, H=H, H_ee=pad(model.H_ee), layout=None,
                   x_e=np.concatenate([model.x_e, model.tau_e]))


def delay_chain(A: Array, B0: Array, B1: Array | None, whole: int) -> tuple[Array, Array]:
    """The shift-chain augmentation of ``x(k+1) = A x + B1 u(k-whole-1) + B0 u(k-whole)``.

    Args:
        A: (n, n). B0: (n, m). B1: (n, m) or None (no fraction: ``B1 = 0``).
        whole: whole samples of delay, >= 0.

    Returns:
        ``(Ad, Bd)``: (n + N m, n + N m), (n + N m, m) on the state
        ``[x; u(k-1); ...; u(k-N)]``, ``N = whole + (B1 is not None)``; input ``u(k)``.
    """
    n, m = B0.shape
    N = whole + (B1 is not None)
    nd = n + N * m
    Ad = np.zeros((nd, nd))
    Bd = np.zeros((nd, m))
    Ad[:n, :n] = A

    def held(j: int) -> slice:  # position of u(k-j), j = 1..N
        return slice(n + (j - 1) * m, n + j * m)

    if whole == 0:
        Bd[:n] = B0
    else:
        Ad[:n, held(whole)] = B0
    if B1 is not None:
        Ad[:n, held(whole + 1)] = B1
    if N:
        Bd[held(1)] = np.eye(m)
    for j in range(2, N + 1):
        Ad[held(j), held(j - 1)] = np.eye(m)
    return Ad, Bd


def discretize_delayed(model: LinearModel, Ts: float, delay: float = 0.0,
                       drive_time_constant: float = 0.0) -> DiscreteModel:
    """Exact discretization of ``model`` at ``Ts`` [s] with an actuation ``delay`` [s] and a
    drive lag of time constant ``drive_time_constant`` [s] (see the module docstring).

    The state is ``[x (n); tau_a (m, with a drive); u(k-1); ...; u(k-N)]``, each held torque
    at ``tau_e`` in the linearization point; ``extra_states`` counts the states after ``x``
    and ``B_applied`` is the undelayed ZOH input matrix of ``x`` (torque noise acts on the
    mechanism as it is applied; zero on the drive and the held torques). The layout still
    indexes ``x``. With ``delay = 0`` and no drive the result is ``discretize(model, Ts)``.

    Raises:
        ValueError: negative or non-finite delay or time constant, ``Ts`` not > 0.
    """
    whole, f = split_delay(delay, Ts)
    driven = with_drive(model, drive_time_constant)
    if whole == 0 and f == 0.0 and driven is model:
        return discretize(model, Ts)
    base = discretize(driven, Ts)
    if f > 0.0:
        A, B0, B1 = fractional_delay_matrices(driven.F, driven.G, Ts, f)
        Ad, Bd = delay_chain(A, B0, B1, whole)
    else:
        Ad, Bd = delay_chain(base.A, base.B, None, whole)
    n, m = model.G.shape
    nd = Ad.shape[0]
    extra = nd - n
    n_held = nd - base.n_states
    B_applied = np.zeros((nd, m))
    B_applied[:n] = zoh_discretize(model.F, model.G, Ts)[1]

    def pad(M: Array | None) -> Array | None:
        return None if M is None else np.hstack([M, np.zeros((M.shape[0], n_held))])

    x_e = np.concatenate([base.x_e, np.tile(model.tau_e, n_held // m)])
    C = pad(base.C)
    assert C is not None
    return replace(base, A=Ad, B=Bd, C=C, x_e=x_e, C_ee=pad(base.C_ee), layout=model.layout,
                   extra_states=extra, B_applied=B_applied)
