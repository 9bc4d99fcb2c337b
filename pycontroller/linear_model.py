"""Continuous-time linear model of the five-bar in deviations from a linearization point.

State ordering (paper, section 3.1), ``n = 2 * (nu + 2)``::

    x = [udot_1..udot_nu, qdot_1, qdot_2, u_1..u_nu, q_1, q_2]

Units: elastic coordinates ``u`` in m or rad (nodal translations / rotations), ``q`` in rad,
derivatives per second. Inputs ``w = [tau_1, tau_2]`` in N*m. Measured outputs
``y = [u_1, u_nu, q_1, q_2]``.

The model is linear in *deviations*: ``d/dt (x - x_e) = F (x - x_e) + G (w - tau_e)``,
``y - y_e = H (x - x_e)`` with ``x_e = (0, 0, 0, q_e)`` (rest, undeformed, at pose ``q_e``) and
``y_e = H x_e``. Angles ``q`` are absolute everywhere outside this module's deviation arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class LinearModel:
    """Continuous-time linear model ``(F, G, H)`` around ``x_e``, with the input at equilibrium.

    Attributes:
        F: (n, n) state matrix [1/s].
        G: (n, m) input matrix.
        H: (p, n) output matrix (measured outputs, also the controlled variables z).
        x_e: (n,) linearization state (absolute, physical units).
        tau_e: (m,) equilibrium torque [N*m] (zero with gravity off).
    """

    F: Array
    G: Array
    H: Array
    x_e: Array
    tau_e: Array

    def __post_init__(self) -> None:
        n = self.F.shape[0]
        if self.F.shape != (n, n):
            raise ValueError(f"F must be square, got {self.F.shape}")
        if self.G.shape[0] != n or self.H.shape[1] != n:
            raise ValueError(
                f"inconsistent shapes F{self.F.shape} G{self.G.shape} H{self.H.shape}"
            )
        if self.x_e.shape != (n,) or self.tau_e.shape != (self.G.shape[1],):
            raise ValueError("x_e must be (n,), tau_e must be (m,)")
        for name in ("F", "G", "H", "x_e", "tau_e"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"{name} has non-finite entries")

    @property
    def n_states(self) -> int:
        """Number of states ``n``."""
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
        """(2,) joint angles of the linearization point [rad]."""
        return self.x_e[-2:].copy()

    @classmethod
    def from_plant(cls, lm: Any) -> LinearModel:
        """Wrap a linearization from ``fmu_build.model.plant.Plant().linearize(...)``.

        ``lm`` must expose ``F`` (40x40), ``G`` (40x2), ``H`` (4x40), ``q_e`` (2,), and optionally
        ``x_e`` (40,) and ``tau_e`` (2,); missing ones default to ``x_e = (0, 0, 0, q_e)`` and
        ``tau_e = 0``.
        """
        F = np.array(lm.F, dtype=float)
        G = np.array(lm.G, dtype=float)
        H = np.array(lm.H, dtype=float)
        n = F.shape[0]
        x_e = getattr(lm, "x_e", None)
        if x_e is None:
            x_e = np.zeros(n)
            x_e[-2:] = np.asarray(lm.q_e, dtype=float)
        tau_e = getattr(lm, "tau_e", None)
        if tau_e is None:
            tau_e = np.zeros(G.shape[1])
        return cls(F=F, G=G, H=H, x_e=np.array(x_e, dtype=float).ravel(),
                   tau_e=np.array(tau_e, dtype=float).ravel())


def plant_model(q_e: Any = None, params: Any = None) -> LinearModel:
    """Linearize the project's plant (``fmu_build.model.plant``) at ``q_e`` (default: home pose).

    Args:
        q_e: (2,) joint angles [rad] or None for the home pose.
        params: ``fmu_build.model.plant.Params`` or None for the nominal parameters.
    """
    from fmu_build.model.plant import Plant  # imported lazily: the controller works without it

    plant = Plant()
    lm = plant.linearize(q_e=q_e) if params is None else plant.linearize(q_e=q_e, params=params)
    return LinearModel.from_plant(lm)
