"""Frozen-loop margins of a configuration: spectral radius and plant-gain margin at the test
poses, on the nominal plant and on the robustness plants (linear, no FMU).

The poses are those the tests visit: home (the design pose), the joint test's end pose
(home + (45, 30) deg) and the straight line's two end points. The robustness plants are the
nominal model with E and m scaled by +-20 % together and apart (:data:`ROBUSTNESS_PLANTS`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from cosim import control
from cosim.settings import Settings, make_settings
from fmu_build.model.linear import Array

#: Robustness plants: name -> (E scale, m scale), together and apart.
ROBUSTNESS_PLANTS: dict[str, tuple[float, float]] = {
    "E, m -20 %": (0.8, 0.8), "E, m +20 %": (1.2, 1.2),
    "E -20 %": (0.8, 1.0), "E +20 %": (1.2, 1.0),
    "m -20 %": (1.0, 0.8), "m +20 %": (1.0, 1.2),
}


def test_poses() -> dict[str, Array]:
    """The poses [rad] of the tests: home, the joint test's end, the line's start and end."""
    from fmu_build.model.kinematics import inverse_kinematics
    from fmu_build.model.plant import home_q

    d = Settings()
    return {"home": home_q(),
            "joint end": home_q() + np.deg2rad([d.dq1_deg, d.dq2_deg]),
            "line start": inverse_kinematics(np.array([d.C0_x, d.C0_y])),
            "line end": inverse_kinematics(np.array([d.Cf_x, d.Cf_y]))}


@functools.lru_cache(maxsize=64)
def _plant(q1: float, q2: float, e_scale: float, m_scale: float, Ts: float) -> Any:
    from fmu_build.model.params import DEFAULT_PARAMS as P
    from pycontroller.linear_model import plant_model
    from pycontroller.prediction import discretize

    return discretize(plant_model(np.array([q1, q2]), P.with_(E=P.E * e_scale, m=P.m * m_scale)),
                      Ts)


def discrete_plant(q: Array, e_scale: float = 1.0, m_scale: float = 1.0, Ts: float = 1e-3):
    """The plant linearized at ``q`` with E and m scaled, discretized at ``Ts`` (cached)."""
    return _plant(float(q[0]), float(q[1]), float(e_scale), float(m_scale), float(Ts))


def fixed_controller(s: Settings):
    """The controller of ``s``'s fixed design (its unconstrained law is the loop's)."""
    from pycontroller import Controller

    return Controller(control.fixed_design(s), control.controller_settings(s))


@dataclass(frozen=True)
class Margins:
    """Margins of one configuration.

    Attributes:
        nominal: pose -> spectral radius of the frozen loop on the nominal plant.
        gain: pose -> (low, high) plant-gain factors with a stable loop ((1, 1) if unstable).
        robust: plant name -> spectral radius at home on that plant.
    """

    nominal: dict[str, float]
    gain: dict[str, tuple[float, float]]
    robust: dict[str, float]

    @property
    def worst(self) -> float:
        """The largest spectral radius of all (< 1: every frozen loop here is stable)."""
        return max(max(self.nominal.values()), max(self.robust.values()))


def margins(values: dict[str, Any], with_gain: bool = True) -> Margins:
    """:class:`Margins` of the configuration ``values`` (settings on top of the defaults)."""
    from pycontroller.margins import gain_margin, loop_radius

    s = make_settings(values, check_fmu=False)
    ctrl = fixed_controller(s)
    poses = test_poses()
    nominal, gain = {}, {}
    for name, q in poses.items():
        p = discrete_plant(q, Ts=s.Ts)
        if with_gain:
            g = gain_margin(ctrl, p)
            nominal[name], gain[name] = g.rho, (g.low, g.high)
        else:
            nominal[name], gain[name] = loop_radius(ctrl, p), (math.nan, math.nan)
    robust = {name: loop_radius(ctrl, discrete_plant(poses["home"], e, m, s.Ts))
              for name, (e, m) in ROBUSTNESS_PLANTS.items()}
    return Margins(nominal, gain, robust)


#: The order :func:`loop_radii` visits the plants in: the two that fail first (the
#: frequencies moved down by about 10 %), then the nominal plant and the others.
LOOP_ORDER = ("E -20 %", "m +20 %", "nominal", "E +20 %", "m -20 %", "E, m -20 %",
              "E, m +20 %")


def frozen_loops(values: dict[str, Any], plants: tuple[str, ...]
                 ) -> Iterator[tuple[str, str, Any, Any, Any]]:
    """The frozen loops of the configuration (settings ``values`` on top of the defaults),
    lazily: ``(plant, pose, controller, discrete plant, settings)`` for each plant of
    ``plants`` ("nominal" or a name of :data:`ROBUSTNESS_PLANTS`, in that order) at each
    test pose. One controller serves every loop."""
    s = make_settings(values, check_fmu=False)
    ctrl = fixed_controller(s)
    table = {"nominal": (1.0, 1.0), **ROBUSTNESS_PLANTS}
    for p in plants:
        e, m = table[p]
        for pose, q in test_poses().items():
            yield p, pose, ctrl, discrete_plant(q, e, m, s.Ts), s


def loop_radii(values: dict[str, Any],
               stop_at: float | None = None) -> dict[tuple[str, str], float]:
    """Spectral radius of the configuration's frozen loop (settings ``values`` on top of the
    defaults) on every plant at every test pose: ``(plant, pose) -> radius``, the plant
    ``"nominal"`` or a name of :data:`ROBUSTNESS_PLANTS` (in :data:`LOOP_ORDER`). All < 1:
    the loop is stable on the nominal and every robustness plant at the four test poses.
    ``stop_at``: return as soon as a radius reaches it (the dict then holds the loops
    visited so far, the last one that radius)."""
    from pycontroller.margins import loop_radius

    out: dict[tuple[str, str], float] = {}
    for p, pose, ctrl, plant, _s in frozen_loops(values, LOOP_ORDER):
        out[(p, pose)] = r = loop_radius(ctrl, plant)
        if stop_at is not None and r >= stop_at:
            return out
    return out


#: The loops of :func:`mismatch_split`: name -> what is built on the plant's own model.
SPLIT_LOOPS: dict[str, str] = {
    "as run": "observer and law on the design model",
    "observer on the plant's model": "law on the design model",
    "law on the plant's model": "observer on the design model",
    "plant state known": "law on the design model, no observer",
}


def mismatch_split(values: dict[str, Any], e_scale: float, m_scale: float,
                   pose: str = "home") -> dict[str, tuple[float, float]]:
    """Which part of the controller loses stability on a mismatched plant (E, m scaled),
    frozen loop at ``pose``: loop name of :data:`SPLIT_LOOPS` -> ``(|z|, f [Hz])`` of its
    leading eigenvalue. The observer and the law are each designed once on the design model
    (as run) and once on the plant's own linearization (same settings)."""
    from fmu_build.model.params import DEFAULT_PARAMS as P
    from pycontroller import Controller, Design
    from pycontroller.closed_loop import (
        closed_loop_matrix,
        leading_eigenvalue,
        state_feedback_matrix,
    )
    from pycontroller.linear_model import plant_model

    s = make_settings(values, check_fmu=False)
    cs = control.controller_settings(s)
    ctrl = fixed_controller(s)
    q = test_poses()[pose]
    plant = discrete_plant(q, e_scale, m_scale, s.Ts)
    own = Controller(Design.build(plant_model(control.design_pose(s),
                                              P.with_(E=P.E * e_scale, m=P.m * m_scale)),
                                  cs), cs)
    return {"as run": leading_eigenvalue(closed_loop_matrix(ctrl, plant), s.Ts),
            "observer on the plant's model":
                leading_eigenvalue(closed_loop_matrix(own, plant, law=ctrl), s.Ts),
            "law on the plant's model":
                leading_eigenvalue(closed_loop_matrix(ctrl, plant, law=own), s.Ts),
            "plant state known": leading_eigenvalue(state_feedback_matrix(ctrl, plant), s.Ts)}


def increment_std(values: dict[str, Any], torque_psd: float = 1.0e-4,
                  plants: tuple[str, ...] = LOOP_ORDER) -> dict[tuple[str, str], float]:
    """Stationary std [N m per sample] of the torque increment the unconstrained law commands
    under white torque noise of PSD ``torque_psd`` [N^2 m^2 s] (variance PSD / Ts per sample
    on each motor), frozen loop on each plant at each test pose: ``(plant, pose) -> the larger
    motor's std`` (discrete Lyapunov equation of the loop; inf where the loop is unstable).
    Well above the increment bound, the noisy runs are saturated loops that the linear
    stability does not describe."""
    import scipy.linalg as sla

    from pycontroller.closed_loop import closed_loop_matrix, spectral_radius

    out: dict[tuple[str, str], float] = {}
    for p, pose, ctrl, plant, s in frozen_loops(values, plants):
        M = closed_loop_matrix(ctrl, plant)
        if spectral_radius(M) >= 1.0:
            out[(p, pose)] = math.inf
            continue
        n, nu = plant.n_states, plant.n_inputs
        E = np.zeros((M.shape[0], nu))
        E[:n] = plant.B
        S = sla.solve_discrete_lyapunov(M, (torque_psd / s.Ts) * (E @ E.T))
        D = M[-nu:].copy()              # w(k) - w(k-1) from the loop state
        D[:, -nu:] -= np.eye(nu)
        out[(p, pose)] = float(np.sqrt(np.diag(D @ S @ D.T)).max())
    return out


def bank_pose_radii(values: dict[str, Any]) -> dict[str, dict[float, dict[str, float]]]:
    """For a configuration with a model bank (``model_bank`` > 0): the frozen-loop spectral
    radius of each bank design (the fixed design's settings on the model with E scaled) on
    the nominal plant and each robustness plant at each test pose:
    ``plant -> {E scale of the design: {pose: radius}}``."""
    from pycontroller import Controller
    from pycontroller.margins import loop_radius

    s = make_settings(values, check_fmu=False)
    cs = control.controller_settings(s)
    ctrls = {e: Controller(control.settings_design_at(s, control.design_pose(s), e), cs)
             for e in control.bank_scales(s)}
    table = {"nominal": (1.0, 1.0), **ROBUSTNESS_PLANTS}
    return {p: {e: {name: loop_radius(c, discrete_plant(q, pe, pm, s.Ts))
                    for name, q in test_poses().items()} for e, c in ctrls.items()}
            for p, (pe, pm) in table.items()}


def worst_over(radii: dict[str, dict[float, dict[str, float]]],
               poses: tuple[str, ...] | None = None) -> dict[str, dict[float, float]]:
    """:func:`bank_pose_radii` reduced to the worst radius over ``poses`` (default all):
    ``plant -> {E scale: radius}``."""
    return {p: {e: max(r for name, r in by_pose.items() if poses is None or name in poses)
                for e, by_pose in by_scale.items()} for p, by_scale in radii.items()}
