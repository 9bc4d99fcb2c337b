"""The one symbolic definition of the flexible five-bar plant (CasADi SX).

Everything that needs the physics (numeric Python functions, generated C of the FMU, the
Modelica model, the controller's linearization) is derived from :func:`build_model`.

State ``x = [udot (n); qdot (2); u (n); q (2)]`` (n = 18 for the default mesh), inputs
``tau = (tau1, tau2)`` [N.m], parameters ``p`` (see :mod:`fmu_build.model.params`). Each formulation
gives the mass matrix ``M(x, p)`` and force vector ``f(x, tau, p)`` of ``M zdd = f`` with
``z = [u; q]``; the formulations are modules of :mod:`fmu_build.model.formulations` (``erls``: the
paper's Eq. 1; ``consistent``: Lagrange's equations of the exact kinetic energy). This module
builds the kinematics they share, link by link, and the functions generated from each.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from types import ModuleType

import casadi as ca
import numpy as np

from fmu_build.model import formulations
from fmu_build.model.beam import frame_transform, link_matrices
from fmu_build.model.formulations.base import LinkTerms, Shared
from fmu_build.model.kinematics import rigid_geometry
from fmu_build.model.mesh import CONSTRAINED, DEFAULT_ELEMENTS, Mesh, make_mesh
from fmu_build.model.params import N_PARAMS

#: Names of the formulations (from the registry, :mod:`fmu_build.model.formulations`).
FORMULATIONS: tuple[str, ...] = formulations.names()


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


def build_model(elements: tuple[int, ...] = DEFAULT_ELEMENTS,
                extra: tuple[ModuleType, ...] = ()) -> SymbolicModel:
    """Build every formulation of the registry (plus ``extra`` modules, for tests) for
    ``elements`` beam elements per link."""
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

    K_uu = ca.SX.zeros(n, n)
    V_grav = 0
    damp_ud = ca.SX.zeros(n + 2)  # generalized Rayleigh alpha force (every formulation)
    links: list[LinkTerms] = []

    for k in range(4):
        nk = mesh.elements[k]
        Lk = L[k]
        ek = geo["e"][k]
        c, s = ek[0], ek[1]
        n_nodes = nk + 1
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
        M_L, K_L, Nint = mats["M"], mats["K"], mats["Nint"]
        Y_k = ca.horzcat(ca.mtimes(T_k, Z_k), ca.mtimes(T_k, S_k))
        g_f = ca.repmat(ca.vertcat(grav, 0), n_nodes, 1)
        d_k = ca.mtimes(T_k, u_k)
        links.append(LinkTerms(Y=Y_k, T=T_k, S=S_k, Sdqd=Sdqd_k, g_f=g_f, thd=thd[k], u=u_k,
                               ud=ud_k, d=d_k, M=M_L, K=K_L, G=mats["G"], H=mats["H"]))
        damp_ud -= alpha * ca.mtimes(Y_k.T, ca.mtimes(M_L, ca.mtimes(T_k, ud_k)))
        TZ = ca.mtimes(T_k, Z_k)
        K_uu += ca.mtimes([TZ.T, K_L, TZ])
        # Gravity potential -int mbar g.p dx (rigid part exact, elastic part via Nint).
        g_loc = ca.vertcat(c * grav[0] + s * grav[1], -s * grav[0] + c * grav[1])
        V_grav -= (mbar * ca.dot(grav, Lk * starts[k] + 0.5 * Lk**2 * ek)
                   + ca.mtimes([g_loc.T, Nint, d_k]))

    shared = Shared(n_u=n, u=u, ud=ud, z=z, zd=zd, qd=qd, K_uu=K_uu, beta=beta,
                    damping=damp_ud, torque=ca.vertcat(ca.SX.zeros(n), tau), V_grav=V_grav)

    p_C = geo["C"] + ca.vertcat(u[mesh.i_xC], u[mesh.i_yC])

    fns: dict[str, ca.Function] = {}
    for form in formulations.registry(extra):
        name = form.NAME
        M, f, en = form.equations(links, shared)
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
    # d(end effector)/dx: the output rows of the operational-space prediction model
    fns["outputs_jacobian"] = ca.Function("outputs_jacobian", [x, p],
                                          [ca.densify(ca.jacobian(p_C, x))], ["x", "p"],
                                          ["dC_dx"])
    return SymbolicModel(mesh=mesh, functions=fns)


#: Per-formulation functions the C runtime calls (``{F}_massforce`` serves Python and Modelica).
C_FORMULATION_FUNCTIONS: tuple[str, ...] = ("mass", "force", "residual", "resjac", "energy")


def c_functions(names: tuple[str, ...] = FORMULATIONS) -> tuple[str, ...]:
    """Functions that go into the generated C for the formulations ``names``."""
    return tuple([f"{F}_{what}" for F in names for what in C_FORMULATION_FUNCTIONS]
                 + ["outputs", "assembly"])


#: Functions that go into the generated C.
C_FUNCTIONS: tuple[str, ...] = c_functions()

#: Functions the compiled Python library holds: the C runtime's and ``{F}_massforce`` (M and f
#: in one call, for the numeric plant).
PY_COMPILED_FUNCTIONS: tuple[str, ...] = C_FUNCTIONS + tuple(f"{F}_massforce" for F in FORMULATIONS)


def symbolic_model(elements: tuple[int, ...] = DEFAULT_ELEMENTS) -> SymbolicModel:
    """The (cached) symbolic model of the registered formulations for a mesh."""
    return _symbolic_model(tuple(int(e) for e in elements), formulations.MODULES)


@lru_cache(maxsize=8)
def _symbolic_model(elements: tuple[int, ...], modules: tuple[str, ...]) -> SymbolicModel:
    del modules  # part of the cache key: the registry the model was built from
    return build_model(elements)
