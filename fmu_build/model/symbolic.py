"""The one symbolic definition of the flexible five-bar plant (CasADi SX).

Everything that needs the physics (numeric Python functions, generated C of the FMU, the
Modelica model, the controller's linearization) is derived from :func:`build_model`.

State ``x = [udot (n); qdot (2); u (n); q (2)]`` (n = 18 for the default mesh), inputs
``tau = (tau1, tau2)`` [N.m], parameters ``p`` (see :mod:`fmu_build.model.params`). Each formulation
gives the mass matrix ``M(x, p)`` and force vector ``f(x, tau, p)`` of ``M zdd = f`` with
``z = [u; q]``.

Formulation ``erls`` (the paper's Eq. 1, model-spec.md 4A)::

    M = sum_k Y_k^T M_L Y_k,  Y_k = [T_k Z_k | T_k S_k]
    f = -sum_k Y_k^T [M_L T_k (Sdot qdot - g_f + alpha udot)_k + 2 thetadot_k G_L T_k udot_k]
        - [K_uu (u + beta udot); 0] + [0; tau]

Formulation ``consistent`` (model-spec.md 4B): Lagrange's equations of the exact kinetic energy of
the same kinematics, ``T = sum_k 1/2 int mbar |pdot|^2`` with
``pdot = R_k (N T_k w + thetadot_k Q T_k u)``, ``w = udot + S qdot``, and of the strain energy
``V = sum_k 1/2 d_k^T K_L d_k``, ``d_k = T_k(theta_k) u_k``, obtained by automatic
differentiation: ``M = d2T/dzd2``, ``f = dL/dz - (d2T/dzd dz) zd + Q_damping + [0; tau]``.
The Rayleigh damping force is the same in both.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from fmu_build.model.beam import frame_transform, link_matrices
from fmu_build.model.kinematics import rigid_geometry
from fmu_build.model.mesh import CONSTRAINED, DEFAULT_ELEMENTS, Mesh, make_mesh
from fmu_build.model.params import N_PARAMS

FORMULATIONS: tuple[str, ...] = ("erls", "consistent")


@dataclass
class SymbolicModel:
    """Symbolic expressions and CasADi functions of the plant for one mesh.

    Attributes:
        mesh: DOF numbering.
        functions: CasADi functions by name (see :data:`FUNCTION_NAMES`), all outputs dense.
    """

    mesh: Mesh
    functions: dict[str, ca.Function]

    def __getitem__(self, name: str) -> ca.Function:
        return self.functions[name]


#: Generated functions. ``{F}`` is a formulation name.
FUNCTION_NAMES: tuple[str, ...] = (
    "{F}_mass", "{F}_force", "{F}_massforce", "{F}_residual", "{F}_resjac", "{F}_energy",
    "outputs", "assembly",
)


def _selection(mesh: Mesh, link: int) -> np.ndarray:
    """Z_k: maps the free vector u (n) to the link's nodal vector (3(n_k+1)), zeros where pinned."""
    nodes = mesh.node_dofs[link]
    Z = np.zeros((3 * len(nodes), mesh.n_u))
    for j, dofs in enumerate(nodes):
        for c, idx in enumerate(dofs):
            if idx != CONSTRAINED:
                Z[3 * j + c, idx] = 1.0
    return Z


def build_model(elements: tuple[int, ...] = DEFAULT_ELEMENTS) -> SymbolicModel:
    """Build both formulations of the plant for ``elements`` beam elements per link."""
    mesh = make_mesh(elements)
    n = mesh.n_u
    ud = ca.SX.sym("ud", n)
    qd = ca.SX.sym("qd", 2)
    u = ca.SX.sym("u", n)
    q = ca.SX.sym("q", 2)
    x = ca.vertcat(ud, qd, u, q)
    z = ca.vertcat(u, q)
    zd = ca.vertcat(ud, qd)
    tau = ca.SX.sym("tau", 2)
    acc = ca.SX.sym("a", n + 2)
    p = ca.SX.sym("p", N_PARAMS)

    E_mod, J_area, a_sec, b_sec, mbar = (p[i] for i in range(5))
    L = p[5:10]
    alpha, beta = p[10], p[11]
    grav = p[12:14]
    EA = E_mod * a_sec * b_sec
    EI = E_mod * J_area

    geo = rigid_geometry(q, L)
    theta = geo["theta"]
    Theta = ca.jacobian(theta, q)  # 4x2, d theta / dq
    thd = ca.mtimes(Theta, qd)
    starts = [geo["A"], geo["B"], geo["C"], geo["E"]]

    M_A = ca.SX.zeros(n + 2, n + 2)
    f_A = ca.SX.zeros(n + 2)
    K_uu = ca.SX.zeros(n, n)
    T_kin_B = 0
    V_el_B = 0
    V_grav = 0
    damp_ud = ca.SX.zeros(n + 2)  # generalized Rayleigh alpha force (both formulations)

    for k in range(4):
        nk = mesh.elements[k]
        Lk = L[k]
        ek = geo["e"][k]
        c, s = ek[0], ek[1]
        n_nodes = nk + 1
        dim = 3 * n_nodes
        # Rigid nodal field of the link: node positions and the link angle as nodal rotation.
        r_k = ca.vertcat(*[ca.vertcat(starts[k] + (j / nk) * Lk * ek, theta[k])
                           for j in range(n_nodes)])
        S_k = ca.jacobian(r_k, q)  # dim x 2 sensitivity coefficients
        Sdqd_k = ca.mtimes(ca.jacobian(ca.mtimes(S_k, qd), q), qd)  # Sdot qdot
        Z_k = ca.DM(_selection(mesh, k))
        u_k = ca.mtimes(Z_k, u)
        ud_k = ca.mtimes(Z_k, ud)
        T_k = frame_transform(c, s, n_nodes)
        mats = link_matrices(nk, Lk, mbar, EA, EI)
        M_L, K_L, G_L, H_L, Nint = mats["M"], mats["K"], mats["G"], mats["H"], mats["Nint"]
        Y_k = ca.horzcat(ca.mtimes(T_k, Z_k), ca.mtimes(T_k, S_k))
        g_f = ca.repmat(ca.vertcat(grav, 0), n_nodes, 1)

        # (A) published ERLS equations
        M_A += ca.mtimes([Y_k.T, M_L, Y_k])
        f_A -= ca.mtimes(Y_k.T, ca.mtimes(M_L, ca.mtimes(T_k, Sdqd_k - g_f))
                         + 2 * thd[k] * ca.mtimes(G_L, ca.mtimes(T_k, ud_k)))
        damp_ud -= alpha * ca.mtimes(Y_k.T, ca.mtimes(M_L, ca.mtimes(T_k, ud_k)))
        TZ = ca.mtimes(T_k, Z_k)
        K_uu += ca.mtimes([TZ.T, K_L, TZ])

        # (B) energies of the exact kinematics
        d_k = ca.mtimes(T_k, u_k)
        dw_k = ca.mtimes(T_k, ud_k + ca.mtimes(S_k, qd))
        T_kin_B += (0.5 * ca.mtimes([dw_k.T, M_L, dw_k])
                    + thd[k] * ca.mtimes([dw_k.T, G_L, d_k])
                    + 0.5 * thd[k] ** 2 * ca.mtimes([d_k.T, H_L, d_k]))
        V_el_B += 0.5 * ca.mtimes([d_k.T, K_L, d_k])
        # Gravity potential -int mbar g.p dx (rigid part exact, elastic part via Nint).
        g_loc = ca.vertcat(c * grav[0] + s * grav[1], -s * grav[0] + c * grav[1])
        V_grav -= (mbar * ca.dot(grav, Lk * starts[k] + 0.5 * Lk**2 * ek)
                   + ca.mtimes([g_loc.T, Nint, d_k]))
        del dim

    elastic = ca.vertcat(-ca.mtimes(K_uu, u + beta * ud), ca.SX.zeros(2))
    damping_beta = ca.vertcat(-beta * ca.mtimes(K_uu, ud), ca.SX.zeros(2))
    torque = ca.vertcat(ca.SX.zeros(n), tau)

    f_A = f_A + damp_ud + elastic + torque
    T_kin_A = 0.5 * ca.mtimes([zd.T, M_A, zd])
    V_el_A = 0.5 * ca.mtimes([u.T, K_uu, u])
    energy_A = T_kin_A + V_el_A + V_grav

    dT_dzd = ca.gradient(T_kin_B, zd)
    M_B = ca.jacobian(dT_dzd, zd)
    lagr = T_kin_B - V_el_B - V_grav
    f_B = (ca.gradient(lagr, z) - ca.mtimes(ca.jacobian(dT_dzd, z), zd)
           + damp_ud + damping_beta + torque)
    energy_B = T_kin_B + V_el_B + V_grav

    p_C = geo["C"] + ca.vertcat(u[mesh.i_xC], u[mesh.i_yC])

    fns: dict[str, ca.Function] = {}
    for name, M, f, en in (("erls", M_A, f_A, energy_A), ("consistent", M_B, f_B, energy_B)):
        M = ca.densify(0.5 * (M + M.T)) if name == "consistent" else ca.densify(M)
        res = ca.mtimes(M, acc) - f
        fns[f"{name}_mass"] = ca.Function(f"{name}_mass", [x, p], [M], ["x", "p"], ["M"])
        fns[f"{name}_force"] = ca.Function(
            f"{name}_force", [x, tau, p], [ca.densify(f)], ["x", "tau", "p"], ["f"])
        # Both at once: the kinematics and trigonometry they share are evaluated once.
        fns[f"{name}_massforce"] = ca.Function(
            f"{name}_massforce", [x, tau, p], [M, ca.densify(f)], ["x", "tau", "p"], ["M", "f"])
        # The integrator's DAE stage residual f - M a (shares the kinematics of M and f).
        fns[f"{name}_residual"] = ca.Function(
            f"{name}_residual", [x, tau, acc, p], [ca.densify(-res)], ["x", "tau", "a", "p"],
            ["r"])
        fns[f"{name}_resjac"] = ca.Function(
            f"{name}_resjac", [x, tau, acc, p], [ca.densify(ca.jacobian(res, x))],
            ["x", "tau", "a", "p"], ["J"])
        fns[f"{name}_energy"] = ca.Function(
            f"{name}_energy", [x, p], [ca.densify(en)], ["x", "p"], ["E"])
    fns["outputs"] = ca.Function("outputs", [x, p], [ca.densify(p_C)], ["x", "p"], ["C"])
    fns["assembly"] = ca.Function(
        "assembly", [q, p], [ca.densify(ca.vertcat(geo["h2"], geo["sB"], geo["sD"]))],
        ["q", "p"], ["check"])
    # Helpers for the Python side and tests (not generated into C).
    fns["stiffness_uu"] = ca.Function("stiffness_uu", [q, p], [ca.densify(K_uu)], ["q", "p"],
                                      ["K_uu"])
    fns["sensitivity"] = ca.Function("sensitivity", [q, p], [ca.densify(Theta)], ["q", "p"],
                                     ["Theta"])
    return SymbolicModel(mesh=mesh, functions=fns)


#: Functions that go into the generated C.
C_FUNCTIONS: tuple[str, ...] = tuple(
    [f"{F}_{what}" for F in FORMULATIONS
     for what in ("mass", "force", "massforce", "residual", "resjac", "energy")]
    + ["outputs", "assembly"]
)
