"""Stability margins of the frozen linear loop: spectral radius and plant-gain margin.

The loop is :func:`pycontroller.closed_loop.closed_loop_matrix`: the controller's design (Kalman
observer + unconstrained MPC law) on a discrete linear plant, e.g. the plant linearized at
another pose or with other parameters (E, m). The **gain margin** is the range of a factor
``g`` on the plant's input matrix (``B_p -> g B_p``: a motor or drive gain error, the same on
both motors) over which the loop stays stable (spectral radius < 1), found by bisection from
``g = 1``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pycontroller.closed_loop import closed_loop_matrix, spectral_radius
from pycontroller.controller import Controller
from pycontroller.prediction import DiscreteModel


def loop_radius(ctrl: Controller, plant: DiscreteModel, gain: float = 1.0) -> float:
    """Spectral radius of ``ctrl``'s frozen loop on ``plant`` with its input matrix times
    ``gain``; < 1: stable."""
    p = plant if gain == 1.0 else replace(plant, B=gain * plant.B)
    return spectral_radius(closed_loop_matrix(ctrl, p))


@dataclass(frozen=True)
class GainMargin:
    """The plant-gain factors ``g`` (``B_p -> g B_p``) with a stable loop around ``g = 1``.

    Attributes:
        low, high: the stable range ``(low, high)`` (to the bisection's tolerance); ``low`` is
            0 when the loop stays stable down to the search floor, ``high`` inf when it stays
            stable up to the search ceiling. rho: spectral radius at ``g = 1``.
    """

    low: float
    high: float
    rho: float

    @property
    def stable(self) -> bool:
        """Whether the loop is stable at ``g = 1``."""
        return self.rho < 1.0

    @property
    def db(self) -> tuple[float, float]:
        """The margins in dB: ``(20 log10 low, 20 log10 high)`` (-inf / inf when unbounded)."""
        lo = -np.inf if self.low <= 0 else 20.0 * np.log10(self.low)
        hi = np.inf if not np.isfinite(self.high) else 20.0 * np.log10(self.high)
        return float(lo), float(hi)


def gain_margin(ctrl: Controller, plant: DiscreteModel, floor: float = 0.05,
                ceiling: float = 20.0, rtol: float = 1e-3) -> GainMargin:
    """The :class:`GainMargin` of ``ctrl`` on ``plant``, searched over ``[floor, ceiling]``.

    Bisection on ``log g`` on each side of 1, to ``rtol`` relative. The stable set is assumed
    connected around 1 (checked on a coarse grid of 8 points per side). If the loop is
    unstable at ``g = 1`` the range is empty: ``low = high = 1``.
    """
    rho1 = loop_radius(ctrl, plant)
    if rho1 >= 1.0:
        return GainMargin(1.0, 1.0, rho1)

    def stable(g: float) -> bool:
        return loop_radius(ctrl, plant, g) < 1.0

    def edge(far: float) -> float:
        grid = np.geomspace(1.0, far, 9)[1:]
        inner = 1.0
        for g in grid:
            if not stable(float(g)):
                a, b = np.log(inner), np.log(float(g))
                while abs(b - a) > rtol:
                    mid = 0.5 * (a + b)
                    if stable(float(np.exp(mid))):
                        a = mid
                    else:
                        b = mid
                return float(np.exp(0.5 * (a + b)))
            inner = float(g)
        return 0.0 if far < 1.0 else float("inf")

    return GainMargin(edge(floor), edge(ceiling), rho1)
