"""Plant model: element matrices, assembly, kinematics and sensitivities vs independent references.

The references in tests/reference/ were written separately from fmu_build (textbook beam
element, frame assembly, closed-form five-bar kinematics, rigid bars).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from reference import beam_textbook as bt
from reference import kinematics_closed_form as kcf
from reference import rigid_fivebar as rfb

from fmu_build.model.beam import element_matrices, link_matrices
from fmu_build.model.kinematics import (
    KinematicsError,
    check_pose,
    forward_kinematics,
    home_q,
    inverse_kinematics,
)
from fmu_build.model.mesh import make_mesh
from fmu_build.model.params import Params
from fmu_build.model.plant import Plant

P = Params()
EA = P.E * P.a * P.b
EI = P.E * P.J


def _num(expr_fn, *args):
    """Evaluate a function of SX scalars numerically."""
    syms = [ca.SX.sym(f"a{i}") for i in range(len(args))]
    out = expr_fn(*syms)
    keys = list(out)
    f = ca.Function("f", syms, [out[k] for k in keys])
    vals = f(*args)
    vals = vals if isinstance(vals, tuple | list) else [vals]
    return {k: np.array(v) for k, v in zip(keys, vals, strict=True)}


@pytest.mark.parametrize("length", [0.15, 0.3, 0.6])
def test_element_matrices_equal_textbook(length: float) -> None:
    el = _num(lambda l, m, ea, ei: element_matrices(l, m, ea, ei), length, P.m, EA, EI)
    Mt = bt.element_mass_local(length, P.m)
    Kt = bt.element_stiffness_local(length, EA, EI)
    # Gauss quadrature of degree-6 polynomials is exact: agreement to rounding.
    np.testing.assert_allclose(el["M"], Mt, rtol=1e-12, atol=1e-14 * abs(Mt).max())
    np.testing.assert_allclose(el["K"], Kt, rtol=1e-12, atol=1e-12 * abs(Kt).max())
    # Coriolis kernel properties: G + G^T = 0 is NOT expected, but G maps rigid fields to 0.
    assert np.allclose(el["H"], el["H"].T)


def test_cantilever_frequencies_match_euler_bernoulli() -> None:
    """8-element clamped-free beam, bending DOFs: first three frequencies within 0.5 %."""
    L = 0.6
    mats = _num(lambda l, m, ea, ei: link_matrices(8, l, m, ea, ei), L, P.m, EA, EI)
    keep = [i for i in range(3, 27) if i % 3 != 0]  # transverse v and rotation, node 0 clamped
    M = mats["M"][np.ix_(keep, keep)]
    K = mats["K"][np.ix_(keep, keep)]
    import scipy.linalg as sla

    w = np.sqrt(sla.eigh(K, M, eigvals_only=True)[:3])
    beta_l = np.array([1.8751, 4.6941, 7.8548])
    w_theory = beta_l**2 * np.sqrt(EI / (P.m * L**4))
    assert np.all(np.abs(w / w_theory - 1) < 5e-3), (w, w_theory)
    assert np.all(w >= w_theory * (1 - 1e-4))  # consistent-mass FE bounds from above


def test_mesh_numbering_default() -> None:
    mesh = make_mesh()
    assert mesh.n_u == 18
    assert mesh.labels[0] == "theta_B(1)" and mesh.labels[-1] == "theta_D(4)"
    assert (mesh.index("x_C"), mesh.index("y_C")) == (8, 9)  # u9, u10
    assert mesh.index("theta_2.1") == 6  # u7
    assert make_mesh((4, 4, 4, 4)).n_u == 12 + 3 * 12
    with pytest.raises(ValueError, match="four positive"):
        make_mesh((1, 0, 2, 1))


def test_home_pose_and_kinematics_roundtrip() -> None:
    q = home_q()
    np.testing.assert_allclose(q, [2.950359, 0.191234], atol=1e-6)
    np.testing.assert_allclose(q, rfb.inverse_kinematics(rfb.HOME_C), atol=1e-12)
    rng = np.random.default_rng(1)
    for _ in range(30):
        C = np.array([rng.uniform(-0.12, 0.42), rng.uniform(0.35, 0.6)])
        qq = inverse_kinematics(C)
        np.testing.assert_allclose(forward_kinematics(qq), C, atol=1e-12)
        np.testing.assert_allclose(rfb.forward_kinematics(qq), C, atol=1e-12)


@pytest.mark.parametrize("C", [(2.0, 2.0), (0.15, 0.95), (0.0, 0.0)])
def test_inverse_kinematics_rejects_unreachable(C) -> None:
    with pytest.raises(KinematicsError):
        inverse_kinematics(np.array(C))


def test_check_pose_rejects_other_working_mode_and_unassemblable() -> None:
    q = home_q()
    with pytest.raises(KinematicsError, match="working mode"):
        check_pose([q[0] - 2.2, q[1]])  # crank 1 swung to the other side of A-C
    with pytest.raises(KinematicsError, match="assembled"):
        check_pose([np.pi / 3, 2 * np.pi / 3])  # B = D: the dyad B-C-D is undefined
    with pytest.raises(KinematicsError, match="assembled"):
        check_pose(q, Params().with_(L2=0.3, L3=0.3))  # |B-D| = 0.89 m > L2 + L3


def test_sensitivity_matches_closed_form(plant_erls: Plant) -> None:
    theta_fn = plant_erls.model.functions["sensitivity"]
    rng = np.random.default_rng(2)
    for _ in range(10):
        q = home_q() + rng.uniform(-0.5, 0.5, 2)
        Th = np.array(theta_fn(q, P.vector()))
        np.testing.assert_allclose(Th, kcf.Theta(q), rtol=1e-10, atol=1e-12)


def test_mass_and_stiffness_match_frame_assembly(plant_erls: Plant) -> None:
    """M(q) = [Z S]^T M_frame [Z S] at u = 0, K_uu = frame K_uu (textbook elements)."""
    K_fn = plant_erls.model.functions["stiffness_uu"]
    for dq in ([0, 0], [0.3, -0.2], [-0.4, 0.5]):
        q = home_q() + np.array(dq)
        fr = bt.fivebar_frame(q)
        S = bt.fivebar_rigid_S(q)
        n = fr.n
        Y = np.hstack([np.vstack([np.eye(n), np.zeros((6, n))]), S])
        M_ref = Y.T @ fr.M @ Y
        M = plant_erls.mass_matrix(plant_erls.state(q=q))
        np.testing.assert_allclose(M, M_ref, rtol=1e-10, atol=1e-12 * abs(M_ref).max())
        K = np.array(K_fn(q, P.vector()))
        np.testing.assert_allclose(K, fr.K_uu, rtol=1e-10, atol=1e-10 * abs(K).max())
        # rigid-body fields carry no strain: K_full S = 0
        assert abs(fr.K @ S).max() < 1e-6 * abs(fr.K).max()


def test_rigid_part_of_mass_matrix_is_rigid_inertia(plant_erls: Plant) -> None:
    q = home_q() + np.array([0.2, 0.1])
    M = plant_erls.mass_matrix(plant_erls.state(q=q))
    np.testing.assert_allclose(M[-2:, -2:], rfb.mass_matrix_reduced(q), rtol=1e-10)


def test_formulations_agree_at_zero_deformation(plant_erls: Plant,
                                                plant_consistent: Plant) -> None:
    """(B) reduces to (A) when u = 0: the neglected terms are all of first order in u."""
    rng = np.random.default_rng(3)
    n = plant_erls.n_u
    for _ in range(5):
        x = plant_erls.state(q=home_q() + rng.uniform(-0.3, 0.3, 2), qd=rng.normal(0, 2, 2),
                             ud=rng.normal(0, 0.1, n))
        tau = rng.normal(0, 1, 2)
        np.testing.assert_allclose(plant_consistent.mass_matrix(x), plant_erls.mass_matrix(x),
                                   rtol=1e-12, atol=1e-15)
        fa = plant_erls.force(x, tau)
        fb = plant_consistent.force(x, tau)
        np.testing.assert_allclose(fb, fa, rtol=1e-9, atol=1e-9 * abs(fa).max())
        # ... and differ once the links are deformed
    x[n + 2:2 * n + 2] = rng.normal(0, 1e-3, n)
    assert abs(plant_consistent.force(x, tau) - plant_erls.force(x, tau)).max() > 1e-6


def test_end_effector_includes_elastic_displacement(plant_erls: Plant) -> None:
    mesh = plant_erls.mesh
    u = np.zeros(mesh.n_u)
    u[mesh.i_xC], u[mesh.i_yC] = 1e-3, -2e-3
    C = plant_erls.end_effector(plant_erls.state(u=u))
    np.testing.assert_allclose(C, np.array([0.15 + 1e-3, 0.46 - 2e-3]), atol=1e-12)


def test_params_validation() -> None:
    with pytest.raises(ValueError, match="E must be positive"):
        Params(E=-1.0)
    with pytest.raises(ValueError, match="L2"):
        Params(L=(0.3, 0.0, 0.6, 0.3, 0.3))
    p = Params().with_(E=1.0e11, L2=0.55, gy=-9.81)
    assert p.E == 1e11 and p.L[1] == 0.55 and p.g == (0.0, -9.81)
    np.testing.assert_array_equal(Params.from_vector(p.vector()).vector(), p.vector())


def _shape(xi: float, length: float) -> np.ndarray:
    """Textbook shape matrix (2x6): linear axial, cubic Hermite transverse (written anew)."""
    return np.array([
        [1 - xi, 0, 0, xi, 0, 0],
        [0, 1 - 3 * xi**2 + 2 * xi**3, length * (xi - 2 * xi**2 + xi**3), 0,
         3 * xi**2 - 2 * xi**3, length * (xi**3 - xi**2)],
    ])


def _material_points(plant: Plant, z: np.ndarray) -> list[np.ndarray]:
    """Global positions of the Gauss points of every element, from the rigid reference
    kinematics plus R N T u (no S, G or H involved)."""
    mesh = plant.mesh
    n = mesh.n_u
    u, q = z[:n], z[n:]
    pts = rfb.joint_positions(q)
    theta = rfb.link_angles(q)
    starts = [pts["A"], pts["B"], pts["C"], pts["E"]]
    xg, _ = np.polynomial.legendre.leggauss(6)
    out = []
    for k in range(4):
        c, s = np.cos(theta[k]), np.sin(theta[k])
        R = np.array([[c, -s], [s, c]])
        nk = mesh.elements[k]
        length = P.L[k] / nk
        nodal = []
        for dofs in mesh.node_dofs[k]:
            g = np.array([u[i] if i >= 0 else 0.0 for i in dofs])
            nodal.append(np.array([c * g[0] + s * g[1], -s * g[0] + c * g[1], g[2]]))
        for e in range(nk):
            d = np.concatenate([nodal[e], nodal[e + 1]])
            for xi in 0.5 * (xg + 1):
                rigid = starts[k] + (e + xi) * length * np.array([c, s])
                out.append(rigid + R @ (_shape(xi, length) @ d))
    return out


def test_consistent_kinetic_energy_is_the_integral_of_the_velocity_field(
        plant_consistent: Plant) -> None:
    """T = 1/2 int mbar |pdot|^2 dx, with pdot by central differences of the material points'
    positions along the motion: an independent check of the kinetic energy behind M."""
    rng = np.random.default_rng(5)
    pl = plant_consistent
    n = pl.n_u
    _, wg = np.polynomial.legendre.leggauss(6)
    for _ in range(3):
        # large deformations on purpose: the identity is exact, and the terms of second order
        # in u (H) must show
        z = np.concatenate([rng.normal(0, 0.05, n), home_q() + rng.uniform(-0.3, 0.3, 2)])
        zd = np.concatenate([rng.normal(0, 0.5, n), rng.normal(0, 2.0, 2)])
        h = 1e-6
        plus, minus = _material_points(pl, z + h * zd), _material_points(pl, z - h * zd)
        T_ref = 0.0
        i = 0
        for k in range(4):
            nk = pl.mesh.elements[k]
            length = P.L[k] / nk
            for _e in range(nk):
                for w in wg:
                    v = (plus[i] - minus[i]) / (2 * h)
                    T_ref += 0.5 * P.m * (0.5 * w * length) * (v @ v)
                    i += 1
        x = np.concatenate([zd, z])
        T_model = pl.energy(x) - pl.energy(np.concatenate([np.zeros(n + 2), z]))
        assert T_model == pytest.approx(T_ref, rel=1e-9)
        assert 0.5 * zd @ pl.mass_matrix(x) @ zd == pytest.approx(T_ref, rel=1e-9)
