"""A formulation used only by the tests: the ERLS equations without the gyroscopic coupling
``2 thetadot_k G_L T_k udot_k``. At rest (all rates zero) it equals ``erls`` exactly; in motion
its force differs by that term. Registering it (its dotted name in
``fmu_build.model.formulations.MODULES``) is the whole change that adds a formulation."""

from __future__ import annotations

import casadi as ca

from fmu_build.model.formulations.base import LinkTerms, Shared

NAME = "erls_nogyro"
DESCRIPTION = "ERLS without the gyroscopic coupling (test only)"


def equations(links: list[LinkTerms], sh: Shared) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Mass matrix (n_z, n_z), force (n_z,) and mechanical energy [J]."""
    n_z = sh.n_u + 2
    M = ca.SX.zeros(n_z, n_z)
    f = ca.SX.zeros(n_z)
    for lk in links:
        M += ca.mtimes([lk.Y.T, lk.M, lk.Y])
        f -= ca.mtimes(lk.Y.T, ca.mtimes(lk.M, ca.mtimes(lk.T, lk.Sdqd - lk.g_f)))
    elastic = ca.vertcat(-ca.mtimes(sh.K_uu, sh.u + sh.beta * sh.ud), ca.SX.zeros(2))
    f = f + sh.damping + elastic + sh.torque
    energy = (0.5 * ca.mtimes([sh.zd.T, M, sh.zd]) + 0.5 * ca.mtimes([sh.u.T, sh.K_uu, sh.u])
              + sh.V_grav)
    return ca.densify(M), f, energy
