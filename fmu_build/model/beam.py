"""Planar Euler-Bernoulli beam element and link-level matrices, symbolic (CasADi SX).

Local element DOFs (u1, v1, phi1, u2, v2, phi2): axial displacement, transverse displacement and
rotation at each end. Shape functions: linear axial, cubic Hermite transverse. All integrals are
computed by 6-point Gauss-Legendre quadrature, exact for the polynomial degrees involved (<= 6).

Matrices (docs/model.md, "Element and link matrices"), with N the 2x6 shape matrix,
J = [[0,-1],[1,0]] and Jh = blockdiag(J, 0, J, 0):

- ``M  = int mbar N^T N dx`` (consistent mass),
- ``K  = int EA Na'^T Na' + EI Nt''^T Nt'' dx`` (stiffness),
- ``G  = int mbar N^T Q dx`` with ``Q = J N - N Jh`` (Coriolis kernel, not symmetric),
- ``H  = int mbar Q^T Q dx``,
- ``Nint = int mbar N dx`` (2x6, for the gravity load).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

_XI, _W = np.polynomial.legendre.leggauss(6)
GAUSS_XI = 0.5 * (_XI + 1.0)  # nodes on [0, 1]
GAUSS_W = 0.5 * _W  # weights on [0, 1]

J2 = ca.DM([[0.0, -1.0], [1.0, 0.0]])


def _jhat(n_nodes: int) -> ca.DM:
    """blockdiag(J, 0) repeated over ``n_nodes`` nodes (3 DOFs per node)."""
    out = ca.DM.zeros(3 * n_nodes, 3 * n_nodes)
    for j in range(n_nodes):
        out[3 * j : 3 * j + 2, 3 * j : 3 * j + 2] = J2
    return out


def shape_matrix(xi: float, length: ca.SX) -> ca.SX:
    """Shape matrix N (2x6) at abscissa ``xi`` in [0, 1] of an element of ``length``."""
    N = ca.SX.zeros(2, 6)
    N[0, 0] = 1 - xi
    N[0, 3] = xi
    N[1, 1] = 1 - 3 * xi**2 + 2 * xi**3
    N[1, 2] = length * (xi - 2 * xi**2 + xi**3)
    N[1, 4] = 3 * xi**2 - 2 * xi**3
    N[1, 5] = length * (-(xi**2) + xi**3)
    return N


def _strain_rows(xi: float, length: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Axial strain row d(Na)/dx and curvature row d2(Nt)/dx2 (each 1x6)."""
    da = ca.SX.zeros(1, 6)
    da[0, 0] = -1 / length
    da[0, 3] = 1 / length
    kt = ca.SX.zeros(1, 6)
    kt[0, 1] = (-6 + 12 * xi) / length**2
    kt[0, 2] = (-4 + 6 * xi) / length
    kt[0, 4] = (6 - 12 * xi) / length**2
    kt[0, 5] = (-2 + 6 * xi) / length
    return da, kt


def element_matrices(length: ca.SX, mbar: ca.SX, EA: ca.SX, EI: ca.SX) -> dict[str, ca.SX]:
    """Element matrices M, K, G, H (6x6) and Nint (2x6) of one beam element, local frame."""
    jh = _jhat(2)
    M = ca.SX.zeros(6, 6)
    K = ca.SX.zeros(6, 6)
    G = ca.SX.zeros(6, 6)
    H = ca.SX.zeros(6, 6)
    Nint = ca.SX.zeros(2, 6)
    for xi, w in zip(GAUSS_XI, GAUSS_W, strict=True):
        N = shape_matrix(float(xi), length)
        Q = ca.mtimes(J2, N) - ca.mtimes(N, jh)
        dx = w * length
        M += dx * mbar * ca.mtimes(N.T, N)
        G += dx * mbar * ca.mtimes(N.T, Q)
        H += dx * mbar * ca.mtimes(Q.T, Q)
        Nint += dx * mbar * N
        da, kt = _strain_rows(float(xi), length)
        K += dx * (EA * ca.mtimes(da.T, da) + EI * ca.mtimes(kt.T, kt))
    return {"M": M, "K": K, "G": G, "H": H, "Nint": Nint}


def link_matrices(n_el: int, L: ca.SX, mbar: ca.SX, EA: ca.SX, EI: ca.SX) -> dict[str, ca.SX]:
    """Matrices of a link of length ``L`` made of ``n_el`` equal elements, in the link frame.

    Nodes j = 0..n_el at arc length j L/n_el, 3 DOFs each: size 3(n_el+1);
    ``Nint`` is 2 x 3(n_el+1).
    """
    el = element_matrices(L / n_el, mbar, EA, EI)
    dim = 3 * (n_el + 1)
    out = {k: ca.SX.zeros(dim, dim) for k in ("M", "K", "G", "H")}
    out["Nint"] = ca.SX.zeros(2, dim)
    for e in range(n_el):
        s = slice(3 * e, 3 * e + 6)
        for k in ("M", "K", "G", "H"):
            out[k][s, s] += el[k]
        out["Nint"][:, s] += el["Nint"]
    return out


def frame_transform(c: ca.SX, s: ca.SX, n_nodes: int) -> ca.SX:
    """Global->local transform T = blockdiag over nodes of [[c, s, 0], [-s, c, 0], [0, 0, 1]]."""
    T = ca.SX.zeros(3 * n_nodes, 3 * n_nodes)
    for j in range(n_nodes):
        b = 3 * j
        T[b, b] = c
        T[b, b + 1] = s
        T[b + 1, b] = -s
        T[b + 1, b + 1] = c
        T[b + 2, b + 2] = 1
    return T


def jhat(n_nodes: int) -> ca.DM:
    """Public alias of blockdiag(J, 0) over ``n_nodes`` nodes."""
    return _jhat(n_nodes)
