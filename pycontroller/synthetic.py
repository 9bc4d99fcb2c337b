"""Synthetic stand-in models with the five-bar's structure, for algorithm tests.

Two rigid inertias (the cranks) coupled through the mass matrix to ``nu`` lightly damped
elastic coordinates, two torque inputs on the rigid coordinates, outputs
``y = [u_1, u_nu, q_1, q_2]``; state ``x = [udot, qdot, u, q]`` as in the real model.
"""

from __future__ import annotations

import numpy as np

from pycontroller.linear_model import Array, LinearModel


def flexible_two_crank_model(
    nu: int = 6,
    q_e: tuple[float, float] = (2.950359, 0.191234),
    freqs_hz: tuple[float, ...] | None = None,
    crank_inertia: float = 2.0e-3,
    alpha: float = 8.72e-2,
    beta: float = 2.1e-5,
    seed: int = 1,
) -> LinearModel:
    """A ``2 (nu + 2)``-state model: ``M zdd + D zd + K z = B w`` with ``z = [u; q]``.

    Args:
        nu: number of elastic coordinates (>= 2).
        q_e: linearization pose [rad], only sets ``x_e`` (the linear model does not depend on it).
        freqs_hz: natural frequencies of the elastic coordinates [Hz] (default: log-spaced
            30 Hz ... 3 kHz).
        crank_inertia: rigid inertia of each crank [kg m^2].
        alpha, beta: Rayleigh damping of the elastic coordinates [1/s], [s].
        seed: random seed of the mass coupling and mode shapes.
    """
    if nu < 2:
        raise ValueError("nu must be >= 2")
    rng = np.random.default_rng(seed)
    if freqs_hz is None:
        freqs_hz = tuple(np.geomspace(30.0, 3000.0, nu))
    omega = 2.0 * np.pi * np.asarray(freqs_hz, dtype=float)
    nz = nu + 2
    m_el = 5.0e-3  # modal mass scale [kg] (or kg m^2 for rotations)
    shapes, _ = np.linalg.qr(rng.standard_normal((nu, nu)))
    K_uu = m_el * shapes @ np.diag(omega**2) @ shapes.T
    M = np.zeros((nz, nz))
    M[:nu, :nu] = m_el * np.eye(nu)
    coupling = 0.3 * np.sqrt(m_el * crank_inertia) * rng.standard_normal((nu, 2)) / np.sqrt(nu)
    M[:nu, nu:] = coupling
    M[nu:, :nu] = coupling.T
    M[nu:, nu:] = crank_inertia * np.eye(2) + 1.0e-4 * np.array([[0.0, 1.0], [1.0, 0.0]])
    K = np.zeros((nz, nz))
    K[:nu, :nu] = K_uu
    # Rayleigh damping on the elastic coordinates only, as in the paper's Eq. (6)
    D = np.zeros((nz, nz))
    D[:nu, :nu] = alpha * M[:nu, :nu] + beta * K_uu
    B = np.zeros((nz, 2))
    B[nu:, :] = np.eye(2)
    Minv = np.linalg.inv(M)
    F = np.zeros((2 * nz, 2 * nz))
    F[:nz, :nz] = -Minv @ D
    F[:nz, nz:] = -Minv @ K
    F[nz:, :nz] = np.eye(nz)
    G = np.zeros((2 * nz, 2))
    G[:nz, :] = Minv @ B
    H = output_matrix(nu)
    x_e = np.zeros(2 * nz)
    x_e[nz + nu:] = q_e  # x = [udot (nu); qdot (2); u (nu); q (2)]
    return LinearModel(F=F, G=G, H=H, x_e=x_e, tau_e=np.zeros(2))


def output_matrix(nu: int) -> Array:
    """(4, 2(nu+2)) selector of ``y = [u_1, u_nu, q_1, q_2]`` from ``x = [udot, qdot, u, q]``."""
    nz = nu + 2
    H = np.zeros((4, 2 * nz))
    H[0, nz + 0] = 1.0
    H[1, nz + nu - 1] = 1.0
    H[2, 2 * nz - 2] = 1.0
    H[3, 2 * nz - 1] = 1.0
    return H
