"""Rayleigh damping of the plant against the textbook matrices.

The model's damping (fmu_build/model/symbolic.py) is ``-alpha M_(:,u) udot - beta [K_uu udot; 0]``:
the mass-proportional part acts through the full ERLS mass matrix columns of the elastic DOFs
(it reaches the crank equations too), the stiffness-proportional part through K_uu only. At rest
(qdot = 0, u = 0) every other velocity term vanishes to first order in udot, so the odd part
``(f(udot) - f(-udot)) / 2`` of the force is exactly that damping force. M and K come here from
the textbook frame assembly (tests/reference/beam_textbook.py: ``M = [Z S]^T M_frame [Z S]``,
``K_uu`` of the frame), not from the model; alpha and beta are tested one at a time so that
the small alpha term is not hidden under the beta term (|beta K| >> |alpha M| for steel).
"""

from __future__ import annotations

import numpy as np
import pytest
from reference import beam_textbook as bt

from fmu_build.model.kinematics import home_q
from fmu_build.model.params import Params
from fmu_build.model.plant import Plant

P = Params()


def textbook_damping(q: np.ndarray, alpha: float, beta: float) -> np.ndarray:
    """(n+2, n) matrix D with damping force = -D udot, from the textbook frame at pose q."""
    fr = bt.fivebar_frame(q)
    S = bt.fivebar_rigid_S(q)
    n = fr.n
    Y = np.hstack([np.vstack([np.eye(n), np.zeros((6, n))]), S])
    M = Y.T @ fr.M @ Y
    D = alpha * M[:, :n]
    D[:n, :] += beta * fr.K_uu
    return D


def odd_force(plant: Plant, q: np.ndarray, ud: np.ndarray, params: Params) -> np.ndarray:
    """(f(udot) - f(-udot)) / 2 at rest pose q, zero torque."""
    fp = plant.force(plant.state(q=q, ud=ud), np.zeros(2), params)
    fm = plant.force(plant.state(q=q, ud=-ud), np.zeros(2), params)
    return 0.5 * (fp - fm)


@pytest.mark.parametrize("formulation", ["erls", "consistent"])
@pytest.mark.parametrize("which", ["alpha", "beta"])
def test_damping_force_is_rayleigh_of_the_textbook_matrices(formulation: str, which: str,
                                                            plant_erls: Plant,
                                                            plant_consistent: Plant) -> None:
    plant = plant_erls if formulation == "erls" else plant_consistent
    params = P.with_(beta=0.0) if which == "alpha" else P.with_(alpha=0.0)
    rng = np.random.default_rng(11)
    for dq in ([0.0, 0.0], [0.25, -0.15], [-0.3, 0.35]):
        q = home_q() + np.array(dq)
        ud = rng.normal(0.0, 0.05, plant.n_u)
        f = odd_force(plant, q, ud, params)
        ref = -textbook_damping(q, params.alpha, params.beta) @ ud
        # the textbook matrices agree with the model's to ~1e-12 relative (test_model_structure)
        np.testing.assert_allclose(f, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
        assert np.abs(ref).max() > 0  # the damping term is present at all


def test_damping_is_linear_in_the_coefficients(plant_erls: Plant) -> None:
    """Doubling alpha (beta) doubles the alpha (beta) part: no hidden factor in either."""
    q = home_q()
    ud = np.random.default_rng(12).normal(0.0, 0.05, plant_erls.n_u)
    f_a = odd_force(plant_erls, q, ud, P.with_(beta=0.0))
    f_2a = odd_force(plant_erls, q, ud, P.with_(alpha=2 * P.alpha, beta=0.0))
    f_b = odd_force(plant_erls, q, ud, P.with_(alpha=0.0))
    f_ab = odd_force(plant_erls, q, ud, P)
    np.testing.assert_allclose(f_2a, 2 * f_a, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(f_ab, f_a + f_b, rtol=1e-10, atol=1e-10 * np.abs(f_b).max())


def test_no_damping_without_coefficients(plant_erls: Plant, plant_consistent: Plant) -> None:
    q = home_q() + np.array([0.1, -0.1])
    ud = np.random.default_rng(13).normal(0.0, 0.05, plant_erls.n_u)
    for plant in (plant_erls, plant_consistent):
        f = odd_force(plant, q, ud, P.with_(alpha=0.0, beta=0.0))
        assert np.abs(f).max() < 1e-12 * np.abs(textbook_damping(q, 1.0, 0.0) @ ud).max()
