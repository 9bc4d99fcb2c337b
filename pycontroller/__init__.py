"""Observer and constrained MPC for the flexible five-bar (paper sections 3.1, 3.2, 4).

Layers, each in its own small module:

- :mod:`pycontroller.linear_model`  the plant's linearization at a pose (the model's
  :class:`fmu_build.model.linear.LinearModel`, for any mesh and formulation).
- :mod:`pycontroller.prediction`    exact zero-order-hold discretization at ``Ts``.
- :mod:`pycontroller.structure`     controllability / observability checks and report.
- :mod:`pycontroller.disturbance`   disturbance-model augmentation (integrators) with an
  observability check.
- :mod:`pycontroller.observer`      Kalman observer built on ``filterpy``.
- :mod:`pycontroller.reference`     reference trajectory (Eqs. 10-12) and lookahead.
- :mod:`pycontroller.mpc_settings`  MPC tuning, constraints and solver settings.
- :mod:`pycontroller.condensing`    prediction matrices (Eq. 20) and the condensed law (Eq. 29).
- :mod:`pycontroller.qp_data`       the QP's fixed sparsity pattern and its values per model.
- :mod:`pycontroller.qp_solver`     the QP-solver protocol and its status enum.
- :mod:`pycontroller.osqp_solver`   the ``osqp`` adapter of that protocol.
- :mod:`pycontroller.mpc`           condensed constrained MPC (Eqs. 14-29): the per-step solve.
- :mod:`pycontroller.controller`    the facade a co-simulation master calls every step.
"""

from pycontroller.controller import Controller, ControllerSettings, Design, StepInfo
from pycontroller.disturbance import DisturbanceSettings, UnobservableDisturbanceError
from pycontroller.linear_model import LinearModel
from pycontroller.mpc_settings import MpcSettings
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
