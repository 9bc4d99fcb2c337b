"""Thin per-step adapter around an ``osqp.OSQP`` problem.

osqp's Python wrapper spends ~50 us per step around the C solve (it re-imports its extension
to look up ``OSQP_INFTY`` on every ``update``, rebuilds a namespace of every info field on every
``solve``). At a 1 ms period that is a tenth of the budget, so the per-step calls go straight to
the extension object the wrapper holds (``OSQP._solver``, osqp 1.x), with the public API as the
fallback if that attribute is missing (other osqp versions). Setup and matrix updates always go
through the public API.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import osqp
import scipy.sparse as spa

from pycontroller.linear_model import Array

STATUS_SOLVED = 1
STATUS_SOLVED_INACCURATE = 2
STATUS_MAX_ITER = 7


class OsqpRunner:
    """An osqp problem set up once; vectors updated and solved every step.

    Args:
        P: (n, n) upper-triangular CSC, A: (r, n) CSC, q: (n,), l, u: (r,) as for osqp.
        settings: keyword settings for ``OSQP.setup``.
    """

    def __init__(self, P: spa.csc_matrix, q: Array, A: spa.csc_matrix, l: Array, u: Array,
                 **settings: Any) -> None:
        self.problem = osqp.OSQP()
        self.problem.setup(P, q, A, l, u, **settings)
        self._inf = float(self.problem.constant("OSQP_INFTY"))
        self._ext = getattr(self.problem, "_solver", None)
        self._fast = self._ext is not None and hasattr(self._ext, "update_data_vec")
        self._l = np.empty_like(l)
        self._u = np.empty_like(u)

    def update_vectors(self, q: Array, l: Array, u: Array) -> None:
        """New linear cost ``q`` and bounds ``l <= A x <= u`` (infinite entries allowed)."""
        if self._fast:
            np.maximum(l, -self._inf, out=self._l)
            np.minimum(u, self._inf, out=self._u)
            self._ext.update_data_vec(q=q, l=self._l, u=self._u)
        else:
            self.problem.update(q=q, l=l, u=u)

    def update_matrices(self, Px: Array, Ax: Array) -> None:
        """New values of ``P`` and ``A`` in their setup sparsity pattern (data order)."""
        self.problem.update(Px=Px, Ax=Ax)

    def warm_start(self, x: Array, y: Array) -> None:
        """Primal and dual starting point of the next solve."""
        self.problem.warm_start(x=x, y=y)

    def solve(self) -> tuple[int, int, Array, str]:
        """Solve; returns ``(status code, iterations, x (view, copy to keep), status text)``."""
        if self._fast:
            ext = self._ext
            ext.solve()
            info = ext.info
            return int(info.status_val), int(info.iter), ext.solution.x, str(info.status)
        res = self.problem.solve(raise_error=False)
        return int(res.info.status_val), int(res.info.iter), res.x, str(res.info.status)
