"""Physical parameters of the flexible five-bar (paper, Table II; docs/model.md).

The parameter *vector* ``p`` (shape (14,)) is the order used by every generated function:
``[E, J, a, b, m, L1, L2, L3, L4, L5, alpha, beta, gx, gy]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

#: Names of the entries of the parameter vector, in order.
PARAM_NAMES: tuple[str, ...] = (
    "E", "J", "a", "b", "m", "L1", "L2", "L3", "L4", "L5", "alpha", "beta", "gx", "gy",
)
#: SI units of the parameter vector entries (FMI unit strings).
PARAM_UNITS: tuple[str, ...] = (
    "Pa", "m4", "m", "m", "kg/m", "m", "m", "m", "m", "m", "1/s", "s", "m/s2", "m/s2",
)
#: One-line descriptions of the parameter vector entries.
PARAM_DESCRIPTIONS: tuple[str, ...] = (
    "Young's modulus",
    "flexural second moment of area of the cross-section",
    "cross-section width",
    "cross-section thickness",
    "mass per unit length of the links",
    "length of link 1 (crank A-B)",
    "length of link 2 (B-C)",
    "length of link 3 (C-D)",
    "length of link 4 (crank E-D)",
    "ground length A-E",
    "Rayleigh mass-proportional damping",
    "Rayleigh stiffness-proportional damping",
    "gravity acceleration, x component (0 = horizontal plane)",
    "gravity acceleration, y component (0 = horizontal plane)",
)
#: Sign constraint of each entry: "positive" (> 0), "nonnegative" (>= 0) or "free"; every entry
#: must be finite. The one statement of the valid parameter ranges: :class:`Params` and the
#: FMU's interface table (``min`` attributes, runtime checks) both read it.
PARAM_SIGNS: tuple[str, ...] = ("positive",) * 10 + ("nonnegative",) * 2 + ("free",) * 2
N_PARAMS = len(PARAM_NAMES)


@dataclass(frozen=True)
class Params:
    """Physical parameters; defaults are the paper's Table II (docs/model.md).

    Attributes:
        E: Young's modulus [Pa].
        J: flexural second moment of area [m^4].
        a, b: square cross-section sides [m] (axial stiffness uses the area ``a*b``).
        m: mass per unit length [kg/m].
        L: link lengths (L1, L2, L3, L4, L5) [m]; L5 is the ground A-E.
        alpha: Rayleigh mass-proportional damping [1/s].
        beta: Rayleigh stiffness-proportional damping [s].
        g: gravity acceleration (gx, gy) [m/s^2]; (0, 0) for the horizontal plane.
    """

    E: float = 200e9
    J: float = 1.08e-10
    a: float = 6e-3
    b: float = 6e-3
    m: float = 0.282
    L: tuple[float, float, float, float, float] = field(default=(0.3, 0.6, 0.6, 0.3, 0.3))
    alpha: float = 8.72e-2
    beta: float = 2.1e-5
    g: tuple[float, float] = field(default=(0.0, 0.0))

    def __post_init__(self) -> None:
        if len(self.L) != 5:
            raise ValueError(f"L must hold 5 lengths (L1..L5), got {len(self.L)}")
        if len(self.g) != 2:
            raise ValueError(f"g must hold (gx, gy), got {self.g!r}")
        vec = np.array([self.E, self.J, self.a, self.b, self.m, *self.L, self.alpha, self.beta,
                        *self.g], dtype=float)
        for name, val, sign in zip(PARAM_NAMES, vec, PARAM_SIGNS, strict=True):
            ok = np.isfinite(val) and {"positive": val > 0, "nonnegative": val >= 0,
                                       "free": True}[sign]
            if not ok:
                need = {"positive": "positive and finite", "nonnegative":
                        "non-negative and finite", "free": "finite"}[sign]
                raise ValueError(f"parameter {name} must be {need}, got {float(val)!r}")
        vec.setflags(write=False)
        object.__setattr__(self, "_vec", vec)

    def vector(self) -> np.ndarray:
        """The parameter vector ``p``, shape (14,), in :data:`PARAM_NAMES` order."""
        return self._vec.copy()

    @classmethod
    def from_vector(cls, p: np.ndarray) -> Params:
        """Inverse of :meth:`vector`."""
        p = np.asarray(p, dtype=float).reshape(-1)
        if p.size != N_PARAMS:
            raise ValueError(f"parameter vector must have {N_PARAMS} entries, got {p.size}")
        return cls(E=p[0], J=p[1], a=p[2], b=p[3], m=p[4], L=tuple(p[5:10]),
                   alpha=p[10], beta=p[11], g=(p[12], p[13]))

    def with_(self, **changes: Any) -> Params:
        """A copy with some fields changed (also accepts ``L1``..``L5``, ``gx``, ``gy``)."""
        L = list(self.L)
        g = list(self.g)
        for i in range(5):
            key = f"L{i + 1}"
            if key in changes:
                L[i] = float(changes.pop(key))
        for i, key in enumerate(("gx", "gy")):
            if key in changes:
                g[i] = float(changes.pop(key))
        return replace(self, L=tuple(L), g=tuple(g), **changes)


DEFAULT_PARAMS = Params()
