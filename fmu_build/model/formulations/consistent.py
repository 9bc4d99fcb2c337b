"""Formulation ``consistent``: Lagrange's equations of the exact kinetic energy of the ERLS
kinematics (energy-consistent).

    T = sum_k 1/2 int mbar |pdot|^2,  pdot = R_k (N T_k w + thetadot_k Q T_k u),  w = udot + S qdot
    V = sum_k 1/2 d_k^T K_L d_k,  d_k = T_k u_k
    M = d2T/dzd2,  f = dL/dz - (d2T/dzd dz) zd + Q_damping + [0; tau]

by automatic differentiation; the Rayleigh damping force is the one of ``erls``.
"""

from __future__ import annotations

import casadi as ca

from fmu_build.model.formulations.base import LinkTerms, Shared

NAME = "consistent"
DESCRIPTION = "energy-consistent Lagrangian model"


def equations(links: list[LinkTerms], sh: Shared) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Mass matrix (n_z, n_z), force (n_z,) and mechanical energy [J]."""
    T_kin = 0
    V_el = 0
    for lk in links:
        d = ca.mtimes(lk.T, lk.u)
        dw = ca.mtimes(lk.T, lk.ud + ca.mtimes(lk.S, sh.qd))
        T_kin += (0.5 * ca.mtimes([dw.T, lk.M, dw]) + lk.thd * ca.mtimes([dw.T, lk.G, d])
                  + 0.5 * lk.thd ** 2 * ca.mtimes([d.T, lk.H, d]))
        V_el += 0.5 * ca.mtimes([d.T, lk.K, d])
    damping_beta = ca.vertcat(-sh.beta * ca.mtimes(sh.K_uu, sh.ud), ca.SX.zeros(2))
    dT_dzd = ca.gradient(T_kin, sh.zd)
    M = ca.jacobian(dT_dzd, sh.zd)
    lagr = T_kin - V_el - sh.V_grav
    f = (ca.gradient(lagr, sh.z) - ca.mtimes(ca.jacobian(dT_dzd, sh.z), sh.zd)
         + sh.damping + damping_beta + sh.torque)
    energy = T_kin + V_el + sh.V_grav
    return ca.densify(0.5 * (M + M.T)), f, energy
