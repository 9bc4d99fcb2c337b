"""Observer and constrained MPC for the flexible five-bar (paper sections 3.1, 3.2, 4).

Layers, each in its own small module:

- :mod:`pycontroller.linear_model`  continuous-time linear model in deviations from a
  linearization point (from ``fmu_build.model.plant`` or a synthetic stand-in).
- :mod:`pycontroller.prediction`    exact zero-order-hold discretization at ``Ts``.
- :mod:`pycontroller.structure`     controllability / observability checks and report.
- :mod:`pycontroller.disturbance`   disturbance-model augmentation (integrators) with an
  observability check.
- :mod:`pycontroller.observer`      Kalman observer built on ``filterpy``.
- :mod:`pycontroller.reference`     reference trajectory (Eqs. 10-12) and lookahead.
- :mod:`pycontroller.mpc`           condensed constrained MPC (Eqs. 14-29) solved with ``osqp``.
- :mod:`pycontroller.controller`    the facade a co-simulation master calls every step.
"""

from pycontroller.controller import Controller, ControllerSettings, Design, StepInfo
from pycontroller.disturbance import DisturbanceSettings, UnobservableDisturbanceError
from pycontroller.linear_model import LinearModel
from pycontroller.mpc import MpcSettings
from pycontroller.observer import NoiseSettings

__all__ = [
    "Controller",
    "ControllerSettings",
    "Design",
    "DisturbanceSettings",
    "LinearModel",
    "MpcSettings",
    "NoiseSettings",
    "StepInfo",
    "UnobservableDisturbanceError",
]
