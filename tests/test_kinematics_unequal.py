"""Rigid kinematics with unequal link lengths (L2 != L3, L1 != L4, other ground length).

With the paper's lengths L2 = L3, so any slip between the two coupler lengths in the closed form
is invisible; here every length differs. References: the closed form written from the model spec
(tests/reference/kinematics_closed_form.py) and, independently of any formula, the loop closure
itself (|C - B| = L2, |C - D| = L3) and the working mode.
"""

from __future__ import annotations

import numpy as np
import pytest
from reference import kinematics_closed_form as kcf

from fmu_build.model.kinematics import forward_kinematics, inverse_kinematics, joint_positions
from fmu_build.model.params import Params
from fmu_build.model.plant import Plant

#: Link lengths L1..L5 [m], all different, assemblable around the home region.
GEOMETRIES = [
    (0.3, 0.5, 0.7, 0.35, 0.3),
    (0.25, 0.65, 0.55, 0.3, 0.2),
    (0.35, 0.6, 0.45, 0.25, 0.4),
]


def _geometry(L: tuple[float, ...]) -> kcf.Geometry:
    return kcf.Geometry(L=tuple(L[:4]), E=(L[4], 0.0))


def _poses(params: Params, rng: np.random.Generator, n: int = 15) -> list[np.ndarray]:
    """Crank angles of end-effector positions in the workspace of ``params``."""
    out = []
    while len(out) < n:
        C = np.array([rng.uniform(-0.1, 0.4), rng.uniform(0.3, 0.7)])
        try:
            out.append(inverse_kinematics(C, params))
        except ValueError:
            continue
    return out


@pytest.mark.parametrize("L", GEOMETRIES)
def test_forward_kinematics_closes_the_loop(L: tuple[float, ...]) -> None:
    params = Params(L=L)
    rng = np.random.default_rng(21)
    for q in _poses(params, rng):
        pts = joint_positions(q, params)
        B, C, D, E = pts["B"], pts["C"], pts["D"], pts["E"]
        assert np.hypot(*(C - B)) == pytest.approx(L[1], rel=1e-12)
        assert np.hypot(*(C - D)) == pytest.approx(L[2], rel=1e-12)
        assert np.hypot(*B) == pytest.approx(L[0], rel=1e-12)
        assert np.hypot(*(D - E)) == pytest.approx(L[3], rel=1e-12)
        # elbow-out: C to the left of the directed line B -> D
        d, c = D - B, C - B
        assert d[0] * c[1] - d[1] * c[0] > 0


@pytest.mark.parametrize("L", GEOMETRIES)
def test_forward_kinematics_equals_the_closed_form(L: tuple[float, ...]) -> None:
    params = Params(L=L)
    geom = _geometry(L)
    rng = np.random.default_rng(22)
    for q in _poses(params, rng):
        ref = kcf.closure(q, geom)
        np.testing.assert_allclose(forward_kinematics(q, params), ref["C"], atol=1e-13)
        pts = joint_positions(q, params)
        np.testing.assert_allclose(pts["B"], ref["B"], atol=1e-13)
        np.testing.assert_allclose(pts["D"], ref["D"], atol=1e-13)


@pytest.mark.parametrize("L", GEOMETRIES)
def test_inverse_kinematics_round_trip(L: tuple[float, ...]) -> None:
    params = Params(L=L)
    rng = np.random.default_rng(23)
    for _ in range(15):
        C = np.array([rng.uniform(-0.1, 0.4), rng.uniform(0.3, 0.7)])
        try:
            q = inverse_kinematics(C, params)
        except ValueError:
            continue
        np.testing.assert_allclose(forward_kinematics(q, params), C, atol=1e-12)


@pytest.mark.parametrize("L", GEOMETRIES[:2])
def test_symbolic_model_uses_the_unequal_lengths(L: tuple[float, ...],
                                                 plant_erls: Plant) -> None:
    """The generated model (end-effector output, link angles' Jacobian) at u = 0 follows the
    same unequal-length kinematics: C from the closed form, Theta from the spec's A_c solve."""
    params = Params(L=L)
    geom = _geometry(L)
    theta_fn = plant_erls.model.functions["sensitivity"]
    rng = np.random.default_rng(24)
    for q in _poses(params, rng, 6):
        C = plant_erls.end_effector(plant_erls.state(q=q), params)
        np.testing.assert_allclose(C, kcf.closure(q, geom)["C"], atol=1e-13)
        Th = np.array(theta_fn(q, params.vector()))
        np.testing.assert_allclose(Th, kcf.Theta(q, geom), rtol=1e-10, atol=1e-12)
