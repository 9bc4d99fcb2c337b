"""Textbook planar Euler-Bernoulli frame element, cantilever theory and FE reference solvers.

Element (local dofs ``u1, v1, phi1, u2, v2, phi2``; length l, mass per length mbar):

* consistent mass: axial ``mbar l / 6 [[2, 1], [1, 2]]`` on (u1, u2); bending (cubic Hermite)
  ``mbar l / 420 [[156, 22l, 54, -13l], [22l, 4l^2, 13l, -3l^2], [54, 13l, 156, -22l],
  [-13l, -3l^2, -22l, 4l^2]]`` on (v1, phi1, v2, phi2);
* stiffness: ``EA/l [[1, -1], [-1, 1]]`` and ``EI/l^3 [[12, 6l, -12, 6l], [6l, 4l^2, -6l, 2l^2],
  [-12, -6l, 12, -6l], [6l, 2l^2, -6l, 4l^2]]``.

Rotary inertia of the section is neglected (Euler-Bernoulli). Global matrices of an element at
angle ``a`` are ``T^T K T`` with ``T = blockdiag(R, R)``, ``R = [[c, s, 0], [-s, c, 0], [0, 0, 1]]``
(global -> local).

Cantilever theory: ``cos(bL) cosh(bL) = -1``, ``omega_n = (b_n L)^2 sqrt(EI / (mbar L^4))``.

Five-bar frame at a frozen pose: the flexible five-bar with the rigid motion frozen is a planar
frame (revolute joints at B, C, D share translations, keep separate rotations; pins at A, E).
:func:`fivebar_frame` assembles it with the textbook elements and numbers the free dofs as in
docs/model.md ("DOF numbering"), so its matrices can be compared entry by entry with the model's
K_uu, M_uu (global frame), and :func:`fivebar_rigid_S` gives the rigid nodal field S for the
cranks-free linearization mass ``[Z S]^T M [Z S]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import eigh
from scipy.optimize import brentq

from . import rigid_fivebar as rfb

FloatArray = NDArray[np.float64]

__all__ = [
    "BeamSection",
    "CANTILEVER_BETA_L",
    "element_mass_local",
    "element_stiffness_local",
    "rotation_global_to_local",
    "element_matrices_global",
    "cantilever_beta_l",
    "cantilever_frequencies",
    "rod_axial_cantilever_frequencies",
    "fe_cantilever",
    "fe_cantilever_frequencies",
    "FrameModel",
    "fivebar_frame",
    "fivebar_rigid_S",
    "fivebar_frame_frequencies",
]

CANTILEVER_BETA_L: tuple[float, ...] = (1.8751040687, 4.6940911330, 7.8547574382)
"""First three roots of cos(x) cosh(x) = -1 (the brief's 1.8751, 4.6941, 7.8548)."""


@dataclass(frozen=True)
class BeamSection:
    """Section and material (the paper's Table II): E (Pa), I (m^4), A (m^2), mbar (kg/m)."""

    E: float = 200e9
    I: float = 1.08e-10
    A: float = 3.6e-5
    mbar: float = 0.282

    @property
    def EA(self) -> float:
        """Axial stiffness E A (N)."""
        return self.E * self.A

    @property
    def EI(self) -> float:
        """Bending stiffness E I (N m^2)."""
        return self.E * self.I


DEFAULT_SECTION = BeamSection()

_AX = (0, 3)
_BE = (1, 2, 4, 5)


def element_mass_local(l: float, mbar: float) -> FloatArray:
    """Consistent mass matrix (6x6) of a planar frame element in its local frame."""
    M = np.zeros((6, 6))
    M[np.ix_(_AX, _AX)] = mbar * l / 6.0 * np.array([[2.0, 1.0], [1.0, 2.0]])
    cb = mbar * l / 420.0
    M[np.ix_(_BE, _BE)] = cb * np.array(
        [
            [156.0, 22.0 * l, 54.0, -13.0 * l],
            [22.0 * l, 4.0 * l**2, 13.0 * l, -3.0 * l**2],
            [54.0, 13.0 * l, 156.0, -22.0 * l],
            [-13.0 * l, -3.0 * l**2, -22.0 * l, 4.0 * l**2],
        ]
    )
    return M


def element_stiffness_local(l: float, EA: float, EI: float) -> FloatArray:
    """Stiffness matrix (6x6) of a planar Euler-Bernoulli frame element in its local frame."""
    K = np.zeros((6, 6))
    K[np.ix_(_AX, _AX)] = EA / l * np.array([[1.0, -1.0], [-1.0, 1.0]])
    kb = EI / l**3
    K[np.ix_(_BE, _BE)] = kb * np.array(
        [
            [12.0, 6.0 * l, -12.0, 6.0 * l],
            [6.0 * l, 4.0 * l**2, -6.0 * l, 2.0 * l**2],
            [-12.0, -6.0 * l, 12.0, -6.0 * l],
            [6.0 * l, 2.0 * l**2, -6.0 * l, 4.0 * l**2],
        ]
    )
    return K


def rotation_global_to_local(angle: float) -> FloatArray:
    """T (6x6) with d_local = T d_global for an element whose axis is at ``angle`` from +x."""
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    T = np.zeros((6, 6))
    T[:3, :3] = R
    T[3:, 3:] = R
    return T


def element_matrices_global(
    l: float, angle: float, section: BeamSection = DEFAULT_SECTION
) -> tuple[FloatArray, FloatArray]:
    """(M, K) of one element in global dofs (x1, y1, phi1, x2, y2, phi2)."""
    T = rotation_global_to_local(angle)
    M = T.T @ element_mass_local(l, section.mbar) @ T
    K = T.T @ element_stiffness_local(l, section.EA, section.EI) @ T
    return M, K


# ---------------------------------------------------------------------------------------------
# Cantilever theory


def cantilever_beta_l(n_modes: int) -> FloatArray:
    """First ``n_modes`` roots b_n L of cos(x) cosh(x) = -1 (solved numerically).

    Solves the overflow-free form ``cos(x) + 1/cosh(x) = 0``, which has exactly one root in
    each interval ((n-1) pi, n pi).
    """

    def f(x: float) -> float:
        return float(np.cos(x) + 1.0 / np.cosh(x))

    tol = 1e-15
    roots = [
        brentq(f, (n - 1) * np.pi, n * np.pi, xtol=tol, rtol=tol) for n in range(1, n_modes + 1)
    ]
    return np.array(roots)


def cantilever_frequencies(n_modes: int, E: float, I: float, mbar: float, L: float) -> FloatArray:
    """Euler-Bernoulli clamped-free bending frequencies omega_n (rad/s), n = 1..n_modes."""
    bl = cantilever_beta_l(n_modes)
    return bl**2 * np.sqrt(E * I / (mbar * L**4))


def rod_axial_cantilever_frequencies(n_modes: int, EA: float, mbar: float, L: float) -> FloatArray:
    """Clamped-free axial rod frequencies (2n - 1) pi / 2 sqrt(EA / mbar) / L (rad/s)."""
    n = np.arange(1, n_modes + 1)
    return (2 * n - 1) * np.pi / 2.0 * np.sqrt(EA / mbar) / L


def fe_cantilever(
    n_elements: int, L: float, section: BeamSection = DEFAULT_SECTION, angle: float = 0.0
) -> tuple[FloatArray, FloatArray]:
    """Assembled (M, K) of a straight cantilever of ``n_elements`` textbook elements.

    The beam runs from the clamped node 0 at the origin along ``angle``; the three dofs of the
    clamped node are removed. Dofs: (x, y, phi) of nodes 1..n (global frame).
    """
    l = L / n_elements
    ndof = 3 * (n_elements + 1)
    M = np.zeros((ndof, ndof))
    K = np.zeros((ndof, ndof))
    Me, Ke = element_matrices_global(l, angle, section)
    for e in range(n_elements):
        idx = np.arange(3 * e, 3 * e + 6)
        M[np.ix_(idx, idx)] += Me
        K[np.ix_(idx, idx)] += Ke
    return M[3:, 3:], K[3:, 3:]


def fe_cantilever_frequencies(
    n_elements: int,
    n_modes: int,
    E: float,
    I: float,
    mbar: float,
    L: float,
    A: float = 3.6e-5,
    kind: str = "bending",
) -> FloatArray:
    """Lowest FE cantilever frequencies (rad/s) with textbook elements, clamped at one end.

    ``kind = "bending"`` returns the transverse modes only (classified by the share of the
    modal kinetic energy in the transverse/rotation dofs), ``"axial"`` the axial ones,
    ``"all"`` every mode.
    """
    section = BeamSection(E=E, I=I, A=A, mbar=mbar)
    M, K = fe_cantilever(n_elements, L, section)
    w2, V = eigh(K, M)
    omega = np.sqrt(np.clip(w2, 0.0, None))
    if kind == "all":
        return omega[:n_modes]
    ax = np.zeros(M.shape[0], dtype=bool)
    ax[0::3] = True
    # kinetic-energy share of the axial dofs for each mass-normalised mode
    share = np.array([V[ax, i] @ (M[np.ix_(ax, ax)] @ V[ax, i]) for i in range(V.shape[1])])
    sel = share < 0.5 if kind == "bending" else share >= 0.5
    if kind not in ("bending", "axial"):
        raise ValueError(f"unknown kind {kind!r}")
    out = omega[sel][:n_modes]
    if out.size < n_modes:
        raise ValueError(f"only {out.size} {kind} modes available with {n_elements} elements")
    return out


# ---------------------------------------------------------------------------------------------
# The five-bar as a planar frame at a frozen pose


@dataclass
class FrameModel:
    """Five-bar frame at a frozen pose, dofs in the spec's order.

    ``labels`` holds the n free dof names followed by the six constrained ones
    (``x_A, y_A, th_A, x_E, y_E, th_E``); ``M``, ``K`` are full (n+6)x(n+6) global-frame
    matrices in that order; ``n`` is the number of free dofs (18 for the default mesh).
    Label conventions: ``x_B``/``y_B`` joint translations, ``th_B^1`` rotation of link 1 at B,
    ``x_2.1``/``y_2.1``/``th_2.1`` interior node 1 of link 2 (counted from the link start).
    """

    labels: list[str]
    M: FloatArray
    K: FloatArray
    n: int
    mesh: tuple[int, int, int, int]
    theta: FloatArray

    @property
    def M_uu(self) -> FloatArray:
        """Free-free block of the mass matrix (n x n)."""
        return self.M[: self.n, : self.n]

    @property
    def K_uu(self) -> FloatArray:
        """Free-free block of the stiffness matrix (n x n)."""
        return self.K[: self.n, : self.n]


_LINK_ENDS = (("A", "B"), ("B", "C"), ("C", "D"), ("E", "D"))


def _spec_labels(mesh: tuple[int, int, int, int]) -> list[str]:
    """Free dof labels in the order of docs/model.md ("DOF numbering"), then the six
    constrained ones."""
    n1, n2, n3, n4 = mesh

    def interior(k: int, n: int) -> list[str]:
        out: list[str] = []
        for j in range(1, n):
            out += [f"x_{k}.{j}", f"y_{k}.{j}", f"th_{k}.{j}"]
        return out

    free = [
        "th_B^1",
        *interior(1, n1),
        "x_B",
        "y_B",
        "th_B^2",
        *interior(2, n2),
        "th_C^2",
        "x_C",
        "y_C",
        "th_C^3",
        *interior(3, n3),
        "th_D^3",
        "x_D",
        "y_D",
        *interior(4, n4),
        "th_D^4",
    ]
    return free + ["x_A", "y_A", "th_A^1", "x_E", "y_E", "th_E^4"]


def _node_labels(k: int, j: int, n: int) -> tuple[str, str, str]:
    """(x, y, rotation) labels of node j (0..n) of link k (1-based)."""
    start, end = _LINK_ENDS[k - 1]
    if j == 0:
        return f"x_{start}", f"y_{start}", f"th_{start}^{k}"
    if j == n:
        return f"x_{end}", f"y_{end}", f"th_{end}^{k}"
    return f"x_{k}.{j}", f"y_{k}.{j}", f"th_{k}.{j}"


def fivebar_frame(
    q: ArrayLike = rfb.HOME_Q,
    mesh: tuple[int, int, int, int] = (1, 2, 2, 1),
    section: BeamSection = DEFAULT_SECTION,
    rigid: rfb.RigidParams = rfb.DEFAULT,
) -> FrameModel:
    """Assemble the five-bar frame with textbook elements at the rigid pose q (elbow-out)."""
    theta = rfb.link_angles(q, rigid)
    labels = _spec_labels(mesh)
    index = {name: i for i, name in enumerate(labels)}
    N = len(labels)
    M = np.zeros((N, N))
    K = np.zeros((N, N))
    for k in range(1, 5):
        n = mesh[k - 1]
        l = rigid.L[k - 1] / n
        Me, Ke = element_matrices_global(l, float(theta[k - 1]), section)
        for j in range(n):
            idx = [index[s] for s in (*_node_labels(k, j, n), *_node_labels(k, j + 1, n))]
            M[np.ix_(idx, idx)] += Me
            K[np.ix_(idx, idx)] += Ke
    return FrameModel(labels=labels, M=M, K=K, n=N - 6, mesh=mesh, theta=theta)


def fivebar_rigid_S(
    q: ArrayLike = rfb.HOME_Q,
    mesh: tuple[int, int, int, int] = (1, 2, 2, 1),
    rigid: rfb.RigidParams = rfb.DEFAULT,
) -> FloatArray:
    """Rigid nodal velocity field S ((n+6) x 2, spec dof order): nodal velocities per unit qd.

    Node j of link k at arc length s from the link start P0_k moves as
    ``v = v0_k + s thetadot_k J e_k`` with rotation rate ``thetadot_k``; thetadot = Theta qd,
    Theta from the rigid reference (independent null-space computation).
    """
    theta = rfb.link_angles(q, rigid)
    Th = rfb.theta_jacobian(theta, rigid)
    labels = _spec_labels(mesh)
    index = {name: i for i, name in enumerate(labels)}
    L = rigid.L

    def perp(a: float) -> FloatArray:
        return np.array([-np.sin(a), np.cos(a)])

    S = np.zeros((len(labels), 2))
    for col in range(2):
        w = Th[:, col]
        v0 = [
            np.zeros(2),
            L[0] * w[0] * perp(theta[0]),
            L[0] * w[0] * perp(theta[0]) + L[1] * w[1] * perp(theta[1]),
            np.zeros(2),
        ]
        for k in range(1, 5):
            n = mesh[k - 1]
            for j in range(n + 1):
                s = j * L[k - 1] / n
                v = v0[k - 1] + s * w[k - 1] * perp(theta[k - 1])
                lx, ly, lr = _node_labels(k, j, n)
                S[index[lx], col] = v[0]
                S[index[ly], col] = v[1]
                S[index[lr], col] = w[k - 1]
    return S


def fivebar_frame_frequencies(
    q: ArrayLike = rfb.HOME_Q,
    mesh: tuple[int, int, int, int] = (1, 2, 2, 1),
    cranks: str = "locked",
    section: BeamSection = DEFAULT_SECTION,
    rigid: rfb.RigidParams = rfb.DEFAULT,
) -> FloatArray:
    """Natural frequencies (rad/s, ascending) of the frozen five-bar frame.

    ``cranks="locked"``: A and E clamped (the model's eig(K_uu, M_uu), n values).
    ``cranks="free"``: A and E pinned, crank root rotations free (the model's
    eig(K_lin, M_lin): two zero mechanism modes followed by n elastic ones).
    """
    fr = fivebar_frame(q, mesh, section, rigid)
    n = fr.n
    if cranks == "locked":
        keep = list(range(n))
    elif cranks == "free":
        keep = [*range(n), n + 2, n + 5]
    else:
        raise ValueError(f"unknown cranks {cranks!r}")
    Kk = fr.K[np.ix_(keep, keep)]
    Mk = fr.M[np.ix_(keep, keep)]
    w2 = eigh(Kk, Mk, eigvals_only=True)
    return np.sqrt(np.clip(w2, 0.0, None))
