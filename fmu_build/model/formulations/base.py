"""What :mod:`fmu_build.model.symbolic` hands to a formulation: per-link kinematics and the
quantities every formulation shares (all CasADi SX)."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca


@dataclass(frozen=True)
class LinkTerms:
    """One link k of the ERLS kinematics (nodal vectors of size dim = 3 (n_k + 1)).

    Attributes:
        Y: [T Z | T S], (dim, n_z): maps zd to the link's nodal rates in the local frame.
        T: frame rotation of the nodal vector (dim, dim).
        S: sensitivity coefficients d r/d q of the rigid nodal field (dim, 2).
        Sdqd: Sdot qdot (dim,).
        g_f: gravity as a nodal field (dim,).
        thd: link angular rate theta_k dot (scalar).
        u, ud: the link's nodal displacements and rates, global frame (dim,).
        M, K, G, H: the link's consistent matrices (mass, stiffness, Coriolis-like, centrifugal).
    """

    Y: ca.SX
    T: ca.SX
    S: ca.SX
    Sdqd: ca.SX
    g_f: ca.SX
    thd: ca.SX
    u: ca.SX
    ud: ca.SX
    M: ca.SX
    K: ca.SX
    G: ca.SX
    H: ca.SX


@dataclass(frozen=True)
class Shared:
    """Quantities common to all formulations.

    Attributes:
        n_u: elastic DOFs; u, ud, z, zd, qd: state parts (SX columns).
        K_uu: assembled elastic stiffness (n_u, n_u); beta: Rayleigh stiffness factor.
        damping: generalized Rayleigh mass-proportional force (n_z,).
        torque: [0; tau] (n_z,).
        V_grav: gravity potential of the deformed links [J].
    """

    n_u: int
    u: ca.SX
    ud: ca.SX
    z: ca.SX
    zd: ca.SX
    qd: ca.SX
    K_uu: ca.SX
    beta: ca.SX
    damping: ca.SX
    torque: ca.SX
    V_grav: ca.SX
