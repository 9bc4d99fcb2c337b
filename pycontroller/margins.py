"""Stability margins of the frozen linear loop: spectral radius and plant-gain margin.

The loop is :func:`pycontroller.closed_loop.closed_loop_matrix`: the controller's design (Kalman
observer + unconstrained MPC law) on a discrete linear plant, e.g. the plant linearized at
another pose or with other parameters (E, m). The **gain margin** is the range of a factor
``g`` on the plant's input matrix (``B_p -> g B_p``: a motor or drive gain error, the same on
both motors) over which the loop stays stable (spectral radius < 1), found by bisection from
``g = 1``. The **delay margin** is the largest actuation delay of the plant (the torque
commanded at ``t_k`` acting from ``t_k + d``, :mod:`pycontroller.delay`) at which the loop is
still stable.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pycontroller.closed_loop import closed_loop_matrix, delayed_loop_matrix, spectral_radius
from pycontroller.controller import Controller
from pycontroller.linear_model import LinearModel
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


def delay_radius(ctrl: Controller, plant: LinearModel, delay: float,
                 drive_time_constant: float = 0.0) -> float:
    """Spectral radius of ``ctrl``'s frozen loop on the continuous ``plant`` with an actuation
    ``delay`` [s] (and a drive lag ``drive_time_constant`` [s]); < 1: stable."""
    return spectral_radius(delayed_loop_matrix(ctrl, plant, delay, drive_time_constant))


@dataclass(frozen=True)
class DelayMargin:
    """The actuation delays around the design's own with a stable frozen loop.

    Attributes:
        delay: the margin [s], the largest delay with a stable loop: stable on the coarse
            scan from ``design`` up to it, unstable just above (to the tolerance); ``inf``
            when stable up to the search ceiling. low: the smallest such delay [s], scanning
            down from ``design`` (0 when stable down to no delay). Both equal ``design``
            when the loop is unstable there.
        design: the delay the design compensates (``design_delay``) [s].
        Ts: the controller's period [s]. rho: spectral radius at ``design``.
    """

    delay: float
    low: float
    design: float
    Ts: float
    rho: float

    @property
    def samples(self) -> float:
        """The margin in samples, ``delay / Ts``."""
        return self.delay / self.Ts

    @property
    def stable(self) -> bool:
        """Whether the loop is stable at the design's own delay."""
        return self.rho < 1.0


def delay_margin(ctrl: Controller, plant: LinearModel, ceiling: float = 3.0,
                 step: float = 0.1, tol: float = 0.01,
                 drive_time_constant: float = 0.0) -> DelayMargin:
    """The :class:`DelayMargin` of ``ctrl`` on the continuous ``plant`` (its frozen loop,
    :func:`pycontroller.closed_loop.delayed_loop_matrix`).

    Stability need not be monotone in the delay, so the first crossing on each side of the
    design's own delay ``d0`` (``ctrl.settings.design_delay``, 0 for an uncompensated design)
    is searched: a coarse scan ``d0 + i step Ts`` (up to ``ceiling Ts``; down to 0) finds the
    first unstable delay, then bisection between it and the last stable one, to ``tol Ts``.
    An unstable window narrower than ``step Ts`` inside the scan could be missed.

    Args:
        ceiling: search ceiling [samples]. step: coarse scan step [samples], > 0.
            tol: bisection tolerance [samples], > 0. drive_time_constant: the plant's drive
            lag [s].
    """
    if not (step > 0.0 and tol > 0.0):
        raise ValueError(f"step and tol must be > 0, got {step}, {tol}")
    Ts = ctrl.settings.Ts
    d0 = ctrl.settings.design_delay / Ts  # [samples]

    def stable(r: float) -> bool:
        return delay_radius(ctrl, plant, r * Ts, drive_time_constant) < 1.0

    def edge(limit: float) -> float:
        """The last stable delay [samples] from ``d0`` towards ``limit`` (inf: none up)."""
        sign = 1.0 if limit > d0 else -1.0
        inner = d0
        i = 1
        while True:
            r = d0 + sign * i * step
            if sign * (r - limit) > 1e-9:
                r = limit
            if not stable(r):
                a, b = inner, r
                while abs(b - a) > tol:
                    mid = 0.5 * (a + b)
                    a, b = (mid, b) if stable(mid) else (a, mid)
                return a
            if r == limit:
                return float("inf") if sign > 0 else limit
            inner = r
            i += 1

    rho0 = delay_radius(ctrl, plant, d0 * Ts, drive_time_constant)
    if rho0 >= 1.0:
        return DelayMargin(d0 * Ts, d0 * Ts, d0 * Ts, Ts, rho0)
    hi = edge(max(ceiling, d0 + step))
    lo = edge(0.0) if d0 > 0.0 else 0.0
    return DelayMargin(hi * Ts, lo * Ts, d0 * Ts, Ts, rho0)
