"""Self-consistency checks of the independent reference implementations in tests/reference.

These tests do not touch the main model (fmu_build); they only establish that the references
are trustworthy before other tests compare the model against them.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import eigh

try:
    from tests.reference import beam_textbook as bt
    from tests.reference import kinematics_closed_form as kcf
    from tests.reference import rigid_fivebar as rfb
except ImportError:  # pytest run with tests/ (not the repo root) on sys.path
    from reference import beam_textbook as bt  # type: ignore[no-redef]
    from reference import kinematics_closed_form as kcf  # type: ignore[no-redef]
    from reference import rigid_fivebar as rfb  # type: ignore[no-redef]

E_Y, I_Z, MBAR, AREA = 200e9, 1.08e-10, 0.282, 3.6e-5
QD0 = np.array([1.0, -0.5])


def _cross(u: np.ndarray, v: np.ndarray) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


def _rng(seed: int = 12345) -> np.random.Generator:
    return np.random.default_rng(seed)


def _random_poses(n: int, spread: float = 0.4, seed: int = 7) -> list[np.ndarray]:
    rng = _rng(seed)
    return [rfb.HOME_Q + rng.uniform(-spread, spread, 2) for _ in range(n)]


# ------------------------------------------------------------------------------ rigid five-bar


def test_home_inverse_and_forward_kinematics() -> None:
    q = rfb.inverse_kinematics(rfb.HOME_C)
    np.testing.assert_allclose(q, [2.950359, 0.191234], atol=5e-7)
    np.testing.assert_allclose(rfb.forward_kinematics(q), rfb.HOME_C, atol=1e-13)
    np.testing.assert_allclose(rfb.forward_kinematics(rfb.HOME_Q), rfb.HOME_C, atol=2e-7)
    P = rfb.joint_positions(q)
    # elbow-out: B left of A->C, D right of E->C, C left of (above) B->D
    assert _cross(P["C"] - P["A"], P["B"] - P["A"]) > 0
    assert _cross(P["C"] - P["E"], P["D"] - P["E"]) < 0
    assert _cross(P["D"] - P["B"], P["C"] - P["B"]) > 0
    for k, (a, b) in enumerate([("A", "B"), ("B", "C"), ("C", "D"), ("E", "D")]):
        assert np.linalg.norm(P[b] - P[a]) == pytest.approx(rfb.DEFAULT.L[k], abs=1e-14)


def test_ik_of_fk_is_identity() -> None:
    for q in _random_poses(50, 0.6):
        q_back = rfb.inverse_kinematics(rfb.forward_kinematics(q), q_near=q)
        np.testing.assert_allclose(q_back, q, atol=1e-11)


def test_fk_agrees_with_closed_form_spec() -> None:
    for q in _random_poses(20):
        np.testing.assert_allclose(rfb.forward_kinematics(q), kcf.closure(q)["C"], atol=1e-13)
        np.testing.assert_allclose(rfb.link_angles(q), kcf.link_angles(q), atol=1e-12)


def test_reduced_mass_matrix_from_finite_difference_kinetic_energy() -> None:
    """1/2 qd^T M_red qd equals the bar kinetic energy from FD of the joint positions."""
    rng = _rng(1)
    p = rfb.DEFAULT
    h = 1e-6
    for q in _random_poses(5):
        qd = rng.normal(size=2)
        Pp = rfb.joint_positions(q + h * qd)
        Pm = rfb.joint_positions(q - h * qd)
        thp, thm = rfb.link_angles(q + h * qd), rfb.link_angles(q - h * qd)
        T = 0.0
        for k, (a, b) in enumerate([("A", "B"), ("B", "C"), ("C", "D"), ("E", "D")]):
            v = (0.5 * (Pp[a] + Pp[b]) - 0.5 * (Pm[a] + Pm[b])) / (2 * h)
            w = (thp[k] - thm[k]) / (2 * h)
            T += 0.5 * p.masses[k] * v @ v + 0.5 * p.inertias[k] * w**2
        Mr = rfb.mass_matrix_reduced(q)
        np.testing.assert_allclose(Mr, Mr.T, atol=1e-16)
        assert np.all(np.linalg.eigvalsh(Mr) > 0)
        assert rfb.kinetic_energy(q, qd) == pytest.approx(T, rel=1e-8)


def test_acceleration_at_rest_is_inverse_inertia_times_torque() -> None:
    tau = np.array([0.07, -0.04])
    for q in _random_poses(5):
        thdd, _ = rfb.accelerations(q, [0.0, 0.0], tau)
        np.testing.assert_allclose(
            thdd[[0, 3]], np.linalg.solve(rfb.mass_matrix_reduced(q), tau), rtol=1e-11
        )


@pytest.mark.slow
@pytest.mark.parametrize("scheme", ["partition", "baumgarte"])
def test_energy_conserved_without_torque(scheme: str) -> None:
    t_eval = np.linspace(0.0, 1.0, 21)
    res = rfb.simulate_full(rfb.HOME_Q, QD0, None, t_eval, scheme=scheme)
    E = np.array([rfb.kinetic_energy(q, v) for q, v in zip(res.q, res.qd, strict=True)])
    assert np.max(np.abs(E - E[0])) / E[0] < 1e-9
    assert res.constraint_residual.max() < 1e-10
    assert abs(res.q[-1, 0] - res.q[0, 0]) > 0.5  # the mechanism really moved


def test_energy_conserved_with_gravity() -> None:
    """Falling from home at rest under g = -9.81 y (0.2 s: before the B = D singularity)."""
    p = rfb.RigidParams(g=(0.0, -9.81))
    t_eval = np.linspace(0.0, 0.2, 21)
    t, q, qd = rfb.simulate(rfb.HOME_Q, [0.0, 0.0], None, t_eval, params=p)
    E = np.array([rfb.total_energy(a, b, p) for a, b in zip(q, qd, strict=True)])
    scale = np.max(np.abs([rfb.kinetic_energy(a, b, p) for a, b in zip(q, qd, strict=True)]))
    assert np.max(np.abs(E - E[0])) / scale < 1e-9


def _pulse(t: float) -> np.ndarray:
    """Smooth torque pulse on both motors for 0.05 s <= t <= 0.25 s."""
    if 0.05 <= t <= 0.25:
        return np.array([0.05, -0.03]) * np.sin(np.pi * (t - 0.05) / 0.2) ** 2
    return np.zeros(2)


@pytest.mark.parametrize("scheme", ["partition", "baumgarte"])
def test_work_energy_with_torque_pulse(scheme: str) -> None:
    t_eval = np.linspace(0.0, 0.6, 13)
    res = rfb.simulate_full(rfb.HOME_Q, [0.0, 0.0], _pulse, t_eval, scheme=scheme, max_step=0.01)
    E = np.array([rfb.kinetic_energy(q, v) for q, v in zip(res.q, res.qd, strict=True)])
    assert E[-1] > 1e-4
    np.testing.assert_allclose(E - E[0], res.work, rtol=0, atol=1e-9 * E[-1])
    # after the pulse the energy stays constant
    after = res.t >= 0.25
    assert np.ptp(E[after]) < 1e-9 * E[-1]


@pytest.mark.slow
def test_schemes_agree() -> None:
    t_eval = np.linspace(0.0, 0.6, 7)
    a = rfb.simulate_full(rfb.HOME_Q, QD0, _pulse, t_eval, scheme="partition", max_step=0.01)
    b = rfb.simulate_full(rfb.HOME_Q, QD0, _pulse, t_eval, scheme="baumgarte", max_step=0.01)
    np.testing.assert_allclose(a.q, b.q, atol=1e-9)
    np.testing.assert_allclose(a.qd, b.qd, atol=1e-8)


def test_tau_fn_signatures() -> None:
    t_eval = np.linspace(0.0, 0.1, 3)
    r1 = rfb.simulate(rfb.HOME_Q, QD0, lambda t: [0.01, 0.0], t_eval)
    r3 = rfb.simulate(rfb.HOME_Q, QD0, lambda t, q, qd: [0.01, 0.0], t_eval)
    np.testing.assert_allclose(r1[1], r3[1], atol=1e-14)


# ------------------------------------------------------------------- closed-form kinematics


def test_theta_matches_finite_differences() -> None:
    h = 1e-6
    for q in _random_poses(10):
        fd = np.column_stack(
            [
                (kcf.link_angles(q + h * ei) - kcf.link_angles(q - h * ei)) / (2 * h)
                for ei in np.eye(2)
            ]
        )
        np.testing.assert_allclose(kcf.Theta(q), fd, atol=1e-8)
        # independent null-space Jacobian of the rigid reference
        np.testing.assert_allclose(kcf.Theta(q), rfb.theta_jacobian(rfb.link_angles(q)), atol=1e-12)


def test_gamma_matches_finite_differences() -> None:
    """theta(q(t)) along q(t) = q0 + v t + a t^2/2: thetadd(0) = Theta a + gamma(q0, v)."""
    rng = _rng(2)
    h = 1e-4
    for q0 in _random_poses(10):
        v, a = rng.normal(size=2), rng.normal(size=2)

        def th(t: float, q0: np.ndarray = q0, v: np.ndarray = v, a: np.ndarray = a) -> np.ndarray:
            return kcf.link_angles(q0 + v * t + 0.5 * a * t**2)

        fd = (th(h) - 2 * th(0.0) + th(-h)) / h**2
        pred = kcf.Theta(q0) @ a + kcf.gamma(q0, v)
        np.testing.assert_allclose(pred, fd, atol=2e-5 * max(1.0, np.abs(fd).max()))
        g = kcf.gamma(q0, v)
        assert g[0] == 0.0 and g[3] == 0.0


def test_end_effector_jacobian_and_bias() -> None:
    rng = _rng(3)
    h = 1e-4
    for q0 in _random_poses(5):
        v, a = rng.normal(size=2), rng.normal(size=2)

        def C(t: float, q0: np.ndarray = q0, v: np.ndarray = v, a: np.ndarray = a) -> np.ndarray:
            return kcf.closure(q0 + v * t + 0.5 * a * t**2)["C"]

        np.testing.assert_allclose(kcf.C_jacobian(q0) @ v, (C(h) - C(-h)) / (2 * h), atol=1e-8)
        fd2 = (C(h) - 2 * C(0.0) + C(-h)) / h**2
        pred = kcf.C_jacobian(q0) @ a + kcf.C_accel_bias(q0, v)
        np.testing.assert_allclose(pred, fd2, atol=1e-5)


def test_velocity_constraint_holds() -> None:
    rng = _rng(4)
    L = kcf.DEFAULT.L
    for q in _random_poses(5):
        qd = rng.normal(size=2)
        th, thd = kcf.link_angles(q), kcf.theta_dot(q, qd)
        s = (1.0, 1.0, 1.0, -1.0)
        res = sum(
            s[k] * L[k] * thd[k] * np.array([-np.sin(th[k]), np.cos(th[k])]) for k in range(4)
        )
        np.testing.assert_allclose(res, 0.0, atol=1e-14)


# ------------------------------------------------------------------------- textbook beams


def test_beta_l_roots() -> None:
    bl = bt.cantilever_beta_l(6)
    np.testing.assert_allclose(bl[:3], [1.8751, 4.6941, 7.8548], atol=6e-5)
    np.testing.assert_allclose(bl[:3], bt.CANTILEVER_BETA_L, atol=1e-9)
    np.testing.assert_allclose(np.cos(bl) * np.cosh(bl), -1.0, atol=1e-8 * np.cosh(bl).max())
    # asymptotics (2n - 1) pi / 2
    assert bl[5] == pytest.approx(5.5 * np.pi, abs=1e-6)


def test_element_matrices_properties() -> None:
    l = 0.3
    M = bt.element_mass_local(l, MBAR)
    K = bt.element_stiffness_local(l, E_Y * AREA, E_Y * I_Z)
    np.testing.assert_allclose(M, M.T, atol=0)
    np.testing.assert_allclose(K, K.T, atol=0)
    for r in ([1, 0, 0, 1, 0, 0], [0, 1, 0, 0, 1, 0]):
        rv = np.array(r, float)
        assert rv @ M @ rv == pytest.approx(MBAR * l, rel=1e-14)
    rot = np.array([0, 0, 1, 0, l, 1], float)  # small rigid rotation about node 1
    np.testing.assert_allclose(K @ rot, 0.0, atol=1e-6)
    assert rot @ M @ rot == pytest.approx(MBAR * l**3 / 3, rel=1e-12)  # slender bar about end
    assert np.sum(np.linalg.eigvalsh(K) < 1e-6 * np.abs(K).max()) == 3
    # global transform: rigid translations stay rigid, K stays positive semi-definite
    Mg, Kg = bt.element_matrices_global(l, 0.7)
    assert np.sum(np.linalg.eigvalsh(Kg) < 1e-6 * np.abs(Kg).max()) == 3
    np.testing.assert_allclose(
        np.linalg.eigvalsh(Mg), np.linalg.eigvalsh(bt.element_mass_local(l, MBAR)), rtol=1e-12
    )


@pytest.mark.parametrize("L", [0.3, 0.6])
def test_fe_cantilever_converges_to_theory(L: float) -> None:
    theory = bt.cantilever_frequencies(4, E_Y, I_Z, MBAR, L)
    fe8 = bt.fe_cantilever_frequencies(8, 4, E_Y, I_Z, MBAR, L, AREA)
    assert np.all(np.abs(fe8 / theory - 1) < 5e-3)
    # consistent-mass FE is an upper bound and converges monotonically
    fe4 = bt.fe_cantilever_frequencies(4, 3, E_Y, I_Z, MBAR, L, AREA)
    fe16 = bt.fe_cantilever_frequencies(16, 3, E_Y, I_Z, MBAR, L, AREA)
    assert np.all(fe4 >= fe8[:3]) and np.all(fe8[:3] >= fe16) and np.all(fe16 >= theory[:3])
    assert np.all(np.abs(fe16 / theory[:3] - 1) < 1e-4)
    # axial modes against rod theory
    ax = bt.fe_cantilever_frequencies(8, 1, E_Y, I_Z, MBAR, L, AREA, kind="axial")
    assert ax[0] == pytest.approx(
        bt.rod_axial_cantilever_frequencies(1, E_Y * AREA, MBAR, L)[0], rel=5e-3
    )


def test_cantilever_frequency_invariant_to_orientation() -> None:
    M0, K0 = bt.fe_cantilever(4, 0.6)
    M1, K1 = bt.fe_cantilever(4, 0.6, angle=2.1)
    np.testing.assert_allclose(
        eigh(K1, M1, eigvals_only=True), eigh(K0, M0, eigvals_only=True), rtol=1e-9
    )


def test_fivebar_frame_consistency() -> None:
    fr = bt.fivebar_frame()
    assert fr.n == 18 and len(fr.labels) == 24
    assert fr.labels[0] == "th_B^1" and fr.labels[17] == "th_D^4"
    S = bt.fivebar_rigid_S()
    # rigid field reproduced exactly: consistent-mass kinetic energy = slender-bar reference
    np.testing.assert_allclose(S.T @ fr.M @ S, rfb.mass_matrix_reduced(rfb.HOME_Q), atol=1e-15)
    # the rigid field is strain free (to round-off of the large axial terms)
    assert np.abs(fr.K @ S).max() < 1e-12 * np.abs(fr.K).max()
    # linearization mass [Z S]^T M [Z S] reproduces the pinned-crank frame spectrum
    n = fr.n
    ZS = np.zeros((n + 6, n + 2))
    ZS[:n, :n] = np.eye(n)
    ZS[:, n:] = S
    M_lin = ZS.T @ fr.M @ ZS
    K_lin = np.zeros_like(M_lin)
    K_lin[:n, :n] = fr.K_uu
    w_lin = np.sqrt(np.clip(eigh(K_lin, M_lin, eigvals_only=True), 0, None))
    w_free = bt.fivebar_frame_frequencies(cranks="free")
    w_locked = bt.fivebar_frame_frequencies(cranks="locked")
    np.testing.assert_allclose(w_lin[2:], w_free[2:], rtol=1e-8)
    assert np.all(w_free[:2] < 1e-3) and np.all(w_lin[:2] < 1e-2)
    # Cauchy interlacing between the locked (2 constraints more) and free frames
    assert np.all(w_free[:n] <= w_locked * (1 + 1e-12))
    assert np.all(w_locked <= w_free[2:] * (1 + 1e-12))
