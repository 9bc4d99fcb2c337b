"""The continuous-time linear model of the plant: the one type that crosses to the controller.

``d/dt (x - x_e) = F (x - x_e) + G (w - tau_e)``, ``y - y_e = H (x - x_e)`` with ``y_e = H x_e``.
The state ``x`` follows the mesh's :class:`~fmu_build.model.layout.StateLayout`
(``[udot; qdot; u; q]``), ``w = (tau1, tau2)`` [N m], ``y`` the measured outputs
``[gauge1, gauge2, q1, q2]`` [rad]. :meth:`fmu_build.model.plant.Plant.linearize` builds it
(with the mass, stiffness and damping matrices it came from); ``pycontroller`` discretizes it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fmu_build.model.layout import StateLayout

Array = NDArray[np.float64]


@dataclass(frozen=True)
class LinearModel:
    """Continuous-time linear model ``(F, G, H)`` in deviations from ``(x_e, tau_e)``.

    Attributes:
        F: (n, n) state matrix [1/s]. G: (n, m) input matrix. H: (p, n) output matrix.
        x_e: (n,) linearization state (absolute, physical units).
        tau_e: (m,) equilibrium torque [N m] (zero with gravity off).
        layout: where each part of the state sits (None for a stand-in model that has no
            mesh; then :attr:`q_e` is unavailable).
        M, K, D: (n_z, n_z) mass, stiffness and damping matrices of ``M zdd + D zd + K z = B w``
            at the linearization point, when the model came from the plant.
        H_ee: (2, n) end-effector rows ``d C / d x`` at ``x_e`` [m per state unit]
            (``dC/du`` on the elastic DOFs, ``dC/dq`` on the crank angles), when the model
            came from the plant: ``C - ee_e = H_ee (x - x_e)`` to first order.
        ee_e: (2,) end-effector position ``C(x_e)`` [m].
    """

    F: Array
    G: Array
    H: Array
    x_e: Array
    tau_e: Array
    layout: StateLayout | None = None
    M: Array | None = None
    K: Array | None = None
    D: Array | None = None
    H_ee: Array | None = None
    ee_e: Array | None = None

    def __post_init__(self) -> None:
        n = self.F.shape[0]
        if self.F.shape != (n, n):
            raise ValueError(f"F must be square, got {self.F.shape}")
        if self.G.shape[0] != n or self.H.shape[1] != n:
            raise ValueError(
                f"inconsistent shapes F{self.F.shape} G{self.G.shape} H{self.H.shape}")
        if self.x_e.shape != (n,) or self.tau_e.shape != (self.G.shape[1],):
            raise ValueError("x_e must be (n,), tau_e must be (m,)")
        if self.layout is not None and self.layout.n_x != n:
            raise ValueError(f"the layout has {self.layout.n_x} states, F has {n}")
        if (self.H_ee is None) != (self.ee_e is None):
            raise ValueError("H_ee and ee_e come together")
        if self.H_ee is not None and (self.H_ee.shape != (2, n) or self.ee_e.shape != (2,)):
            raise ValueError(f"H_ee must be (2, {n}) and ee_e (2,)")
        for name in ("F", "G", "H", "x_e", "tau_e"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"{name} has non-finite entries")

    @property
    def n_states(self) -> int:
        """Number of states ``n``."""
        return self.F.shape[0]

    @property
    def n_x(self) -> int:
        """Number of states ``n`` (the plant's name for it)."""
        return self.F.shape[0]

    @property
    def n_inputs(self) -> int:
        """Number of inputs ``m`` (torques)."""
        return self.G.shape[1]

    @property
    def n_outputs(self) -> int:
        """Number of measured outputs ``p``."""
        return self.H.shape[0]

    @property
    def y_e(self) -> Array:
        """(p,) output at the linearization point, ``H x_e``."""
        return self.H @ self.x_e

    @property
    def q_e(self) -> Array:
        """(2,) crank angles of the linearization point [rad]."""
        if self.layout is None:
            raise ValueError("this linear model has no state layout")
        return self.x_e[self.layout.q].copy()
