"""Reference trajectory over the prediction horizon (paper, Eqs. 10-12, section 5.1).

``r(k+i|k) = s(k+i) - lambda^i (s(k) - z(k))``, ``lambda = exp(-Ts / T_ref)``, ``i = 1..Hp``;
``T_ref = 0`` gives ``lambda = 0``, i.e. the raw set-point. With lookahead the future set-points
``s(k+i)`` come from the window the caller passes; without it ``s(k+i) = s(k)`` (the current
set-point held over the horizon).
"""

from __future__ import annotations

import numpy as np

from pycontroller.linear_model import Array


def approach_factor(Ts: float, T_ref: float) -> float:
    """``lambda = exp(-Ts / T_ref)`` in [0, 1); 0 for ``T_ref = 0``."""
    if T_ref < 0:
        raise ValueError("T_ref must be >= 0")
    return 0.0 if T_ref == 0.0 else float(np.exp(-Ts / T_ref))


class ReferenceShaper:
    """Builds the (Hp, nz) reference block ``r(k+i|k)`` each step without reallocating.

    Args:
        Hp: prediction horizon. nz: number of controlled variables.
        lam: approach factor (see :func:`approach_factor`). lookahead: see module docstring.
    """

    def __init__(self, Hp: int, nz: int, lam: float, lookahead: bool) -> None:
        self.Hp, self.nz = Hp, nz
        self.lam = float(lam)
        self.lookahead = bool(lookahead)
        self._decay = (self.lam ** np.arange(1, Hp + 1))[:, None]  # (Hp, 1)
        self._r = np.empty((Hp, nz))

    def __call__(self, window: Array, z_now: Array | None,
                 out: Array | None = None, offset: Array | None = None) -> Array:
        """Reference block for set-point window ``window`` and current ``z_now`` (nz,).

        ``window``: (nz,) current set-point s(k), or (L, nz) with row i = s(k+i); rows
        beyond L-1 repeat the last one. ``z_now`` may be None when the approach factor is 0
        (it is not used then). Returns ``out`` (Hp, nz) if given, else the internal buffer
        (absolute units), less ``offset`` (nz,) on every row if given (the same numbers as
        subtracting it afterwards; without the approach it is fused into the copy).
        """
        w = window if type(window) is np.ndarray else np.asarray(window, dtype=float)
        if w.ndim == 1:
            w = w[None, :]
        if w.ndim != 2 or w.shape[1] != self.nz or w.shape[0] < 1:
            raise ValueError(f"reference window must be (nz,) or (L, nz) with nz={self.nz}")
        r = self._r if out is None else out
        s0 = w[0]
        Hp = self.Hp
        fuse = offset is not None and self.lam == 0.0
        if fuse and self.lookahead and w.shape[0] > Hp:
            np.subtract(w[1:Hp + 1], offset, out=r)
            return r
        if self.lookahead and w.shape[0] > Hp:
            r[:] = w[1:Hp + 1]
        elif self.lookahead and w.shape[0] > 1:
            L = w.shape[0] - 1
            r[:L] = w[1:L + 1]
            r[L:] = w[L]
        else:
            r[:] = s0
        if self.lam > 0.0:
            if z_now is None:
                raise ValueError("the reference approach (T_ref > 0) needs z_now")
            r -= self._decay * (s0 - z_now)[None, :]
        if offset is not None:
            r -= offset
        return r
