"""Sensors as on hardware: encoder counts on q1, q2; strain-gauge channels with offset, a
first-order anti-alias filter and an ADC. Applied to what the observer sees (``y_m``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cosim.trajectories import Array


def encoder_reading(q: Array | float, q_zero: Array | float, counts: int) -> Array:
    """The angle an incremental encoder of ``counts`` counts per revolution reports [rad]:
    zeroed at ``q_zero`` [rad], it has counted ``floor((q - q_zero) / step)`` edges
    (``step = 2 pi / counts``), so it reads ``q_zero + count * step`` (at most one step below
    the true angle). ``counts = 0``: an ideal sensor, ``q`` itself."""
    q = np.asarray(q, dtype=float)
    if counts == 0:
        return q.copy()
    step = 2.0 * math.pi / counts
    return q_zero + np.floor((q - q_zero) / step) * step


def adc_reading(v: Array | float, bits: int, full_scale: float) -> Array:
    """What an ADC of ``bits`` bits over ``[-full_scale, full_scale)`` reads of ``v`` (same
    unit): the nearest of its ``2**bits`` codes ``c * step`` (``step = 2 full_scale /
    2**bits``, ``c`` in ``-2**(bits-1) .. 2**(bits-1) - 1``), saturated at both ends.
    ``bits = 0``: an ideal channel, ``v`` itself."""
    v = np.asarray(v, dtype=float)
    if bits == 0:
        return v.copy()
    step = 2.0 * full_scale / 2.0 ** bits
    half = 2.0 ** (bits - 1)
    return np.clip(np.round(v / step), -half, half - 1.0) * step


@dataclass
class AntiAliasFilter:
    """A first-order low-pass ``T dz/dt = v - z`` (``T = 1 / (2 pi f_c)``) on a signal known
    at the samples, integrated exactly for the signal linear between them over ``Ts`` [s];
    started settled at its first input.

    Args:
        cutoff: ``f_c`` [Hz], > 0. Ts: sample period [s], > 0.
    """

    cutoff: float
    Ts: float

    def __post_init__(self) -> None:
        T = 1.0 / (2.0 * math.pi * self.cutoff)
        self.a = math.exp(-self.Ts / T)
        self.c = 1.0 - (T / self.Ts) * (1.0 - self.a)  # weight of the ramp v(k) - v(k-1)
        self._z: Array | None = None
        self._v: Array | None = None

    def step(self, v: Array) -> Array:
        """The filter's output at this sample for the input ``v`` (n,) here (a new array)."""
        v = np.array(v, dtype=float)
        if self._z is None or self._v is None:
            self._z, self._v = v.copy(), v
            return v.copy()
        z = self.a * self._z + (1.0 - self.a) * self._v + self.c * (v - self._v)
        self._z, self._v = z, v
        return z.copy()


@dataclass
class Sensors:
    """The sensor chain of a run, applied in place to the measured outputs ``y_m`` (n_y,).

    Gauges (positions ``gauge`` in ``y``): ``+ offset`` [rad], then the anti-alias filter
    (``cutoff`` [Hz], 0: none), then the ADC (``bits`` over ``+-full_scale`` [rad], 0: ideal).
    Cranks (positions ``crank``): the encoder of ``counts`` per revolution zeroed at
    ``q_zero`` (2,) [rad] (0: ideal).
    """

    gauge: list[int]
    crank: list[int]
    q_zero: Array
    counts: int = 0
    bits: int = 0
    full_scale: float = 0.05
    offset: float = 0.0
    cutoff: float = 0.0
    Ts: float = 1e-3

    def __post_init__(self) -> None:
        self._filter = AntiAliasFilter(self.cutoff, self.Ts) if self.cutoff > 0 else None

    @property
    def active(self) -> bool:
        """Whether any sensor differs from the ideal one."""
        return bool(self.counts or self.bits or self.offset or self._filter is not None)

    def apply(self, y_m: Array) -> None:
        """Replace the gauges' and the cranks' values of ``y_m`` by the sensors' readings."""
        g = y_m[self.gauge] + self.offset
        if self._filter is not None:
            g = self._filter.step(g)
        y_m[self.gauge] = adc_reading(g, self.bits, self.full_scale)
        y_m[self.crank] = encoder_reading(y_m[self.crank], self.q_zero, self.counts)
