"""Formulation ``erls``: the published Equivalent Rigid Link System equations (the paper's Eq. 1).

    M = sum_k Y_k^T M_L Y_k,  Y_k = [T_k Z_k | T_k S_k]
    f = -sum_k Y_k^T [M_L T_k (Sdot qdot - g_f + alpha udot)_k + 2 thetadot_k G_L T_k udot_k]
        - [K_uu (u + beta udot); 0] + [0; tau]

Energy: 1/2 zd^T M zd + 1/2 u^T K_uu u + gravity potential (not conserved exactly by these
equations: they drop terms of the exact kinetic energy).
"""

from __future__ import annotations

import casadi as ca

from fmu_build.model.formulations.base import LinkTerms, Shared

NAME = "erls"
DESCRIPTION = "published ERLS model"


def equations(links: list[LinkTerms], sh: Shared) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Mass matrix (n_z, n_z), force (n_z,) and mechanical energy [J]."""
    n_z = sh.n_u + 2
    M = ca.SX.zeros(n_z, n_z)
    f = ca.SX.zeros(n_z)
    for lk in links:
        M += ca.mtimes([lk.Y.T, lk.M, lk.Y])
        f -= ca.mtimes(lk.Y.T, ca.mtimes(lk.M, ca.mtimes(lk.T, lk.Sdqd - lk.g_f))
                       + 2 * lk.thd * ca.mtimes(lk.G, ca.mtimes(lk.T, lk.ud)))
    elastic = ca.vertcat(-ca.mtimes(sh.K_uu, sh.u + sh.beta * sh.ud), ca.SX.zeros(2))
    f = f + sh.damping + elastic + sh.torque
    energy = (0.5 * ca.mtimes([sh.zd.T, M, sh.zd]) + 0.5 * ca.mtimes([sh.u.T, sh.K_uu, sh.u])
              + sh.V_grav)
    return ca.densify(M), f, energy
