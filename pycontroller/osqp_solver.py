"""The osqp adapter of :class:`pycontroller.qp_solver.QpSolver`.

The per-step calls (vector update, solve) go straight to the extension object that osqp's
Python wrapper holds (``OSQP._solver``, present in the pinned osqp 1.1): the wrapper clips the
bounds to ``OSQP_INFTY`` through a fresh constant lookup on every ``update`` and builds a
namespace of every info field on every ``solve``. Measured on the benchmark's constrained QP
(Hp = 20, Hc = 10; docs/controller.md): ~17-22 us less per solve of ~60 us. If a later osqp
drops that attribute, the adapter uses the public API (``update``, ``solve``) and
:attr:`OsqpSolver.uses_extension` is False (a test pins it to True on the pinned version).
Setup, matrix updates and warm starts always use the public API.

osqp prints "Polishing not needed - no active set detected at optimal point" through Python's
``sys.stdout`` whenever polishing finds no active constraint, whatever ``verbose`` says; the
adapter drops exactly that line (anything else written meanwhile passes through).
"""

from __future__ import annotations

import sys
import warnings
from typing import Any, TextIO

import numpy as np
import osqp
import scipy.sparse as spa

from pycontroller.linear_model import Array
from pycontroller.qp_solver import QpResult, QpStatus

#: osqp's status constants by name, and the project status each one means.
_STATUS_BY_NAME: dict[str, QpStatus] = {
    "OSQP_SOLVED": QpStatus.SOLVED,
    "OSQP_SOLVED_INACCURATE": QpStatus.SOLVED_INACCURATE,
    "OSQP_MAX_ITER_REACHED": QpStatus.MAX_ITER,
    "OSQP_PRIMAL_INFEASIBLE": QpStatus.PRIMAL_INFEASIBLE,
    "OSQP_PRIMAL_INFEASIBLE_INACCURATE": QpStatus.PRIMAL_INFEASIBLE,
    "OSQP_DUAL_INFEASIBLE": QpStatus.DUAL_INFEASIBLE,
    "OSQP_DUAL_INFEASIBLE_INACCURATE": QpStatus.DUAL_INFEASIBLE,
    "OSQP_TIME_LIMIT_REACHED": QpStatus.TIME_LIMIT,
    "OSQP_NON_CVX": QpStatus.NON_CONVEX,
    "OSQP_SIGINT": QpStatus.INTERRUPTED,
    "OSQP_UNSOLVED": QpStatus.UNSOLVED,
}

POLISH_NOTICE = "Polishing not needed"


def _status_codes(problem: osqp.OSQP) -> dict[int, QpStatus]:
    """osqp's integer status codes mapped to :class:`QpStatus` (from osqp's ``SolverStatus``
    enum where it exists, else from its named constants)."""
    members = getattr(getattr(osqp, "SolverStatus", None), "__members__", {})
    codes: dict[int, QpStatus] = {}
    for name, status in _STATUS_BY_NAME.items():
        if name in members:
            codes[int(members[name])] = status
            continue
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                warnings.simplefilter("ignore", PendingDeprecationWarning)
                codes[int(problem.constant(name))] = status
        except (KeyError, ValueError, AttributeError, RuntimeError):
            continue
    return codes


class _WithoutPolishNotice:
    """A stand-in for ``sys.stdout`` that drops osqp's polishing notice."""

    def __init__(self) -> None:
        self.target: TextIO | None = None

    def write(self, text: str) -> int:
        if text.startswith(POLISH_NOTICE) or self.target is None:
            return len(text)
        return self.target.write(text)

    def flush(self) -> None:
        if self.target is not None:
            self.target.flush()


class OsqpSolver:
    """An osqp problem behind the :class:`~pycontroller.qp_solver.QpSolver` protocol.

    Args:
        settings: keyword settings of ``osqp.OSQP.setup`` (``verbose`` defaults to False).
    """

    def __init__(self, **settings: Any) -> None:
        self.settings = {"verbose": False, **settings}
        self.problem: osqp.OSQP | None = None
        self._ext: Any = None
        self._inf = np.inf
        self._codes: dict[int, QpStatus] = {}
        self._quiet = _WithoutPolishNotice()
        self._l = np.empty(0)
        self._u = np.empty(0)

    @property
    def uses_extension(self) -> bool:
        """Whether the per-step calls take the direct path to osqp's extension object."""
        return self._ext is not None

    def setup(self, P: spa.csc_matrix, q: Array, A: spa.csc_matrix, l: Array,
              u: Array) -> None:
        """Build the osqp problem (see the protocol)."""
        problem = osqp.OSQP()
        problem.setup(P, q, A, l, u, **self.settings)
        self.problem = problem
        self._inf = float(problem.constant("OSQP_INFTY"))
        self._codes = _status_codes(problem)
        ext = getattr(problem, "_solver", None)
        self._ext = ext if ext is not None and hasattr(ext, "update_data_vec") else None
        self._l = np.empty_like(np.asarray(l, dtype=float))
        self._u = np.empty_like(np.asarray(u, dtype=float))

    def _problem(self) -> osqp.OSQP:
        if self.problem is None:
            raise RuntimeError("setup() first")
        return self.problem

    def update_vectors(self, q: Array, l: Array, u: Array) -> None:
        """New ``q`` and bounds; infinite bounds are clipped to ``OSQP_INFTY``."""
        if self._ext is not None:
            np.maximum(l, -self._inf, out=self._l)
            np.minimum(u, self._inf, out=self._u)
            self._ext.update_data_vec(q=q, l=self._l, u=self._u)
        else:
            self._problem().update(q=q, l=l, u=u)

    def update_matrices(self, Px: Array, Ax: Array) -> None:
        """New values of ``P`` and ``A`` in the setup pattern (osqp refactors its KKT)."""
        self._problem().update(Px=Px, Ax=Ax)

    def warm_start(self, x: Array, y: Array) -> None:
        """Primal and dual starting point of the next solve."""
        self._problem().warm_start(x=x, y=y)

    def solve(self) -> QpResult:
        """Solve; the status is mapped to :class:`QpStatus` (unknown codes: ``UNSOLVED``)."""
        problem = self._problem()
        saved = sys.stdout
        self._quiet.target = saved
        sys.stdout = self._quiet  # type: ignore[assignment]
        try:
            if self._ext is not None:
                self._ext.solve()
                info, x = self._ext.info, self._ext.solution.x
            else:
                with warnings.catch_warnings():  # (osqp 1.x: pending change of a default)
                    warnings.simplefilter("ignore", PendingDeprecationWarning)
                    res = problem.solve()
                info, x = res.info, res.x
        finally:
            sys.stdout = saved
            self._quiet.target = None
        status = self._codes.get(int(info.status_val), QpStatus.UNSOLVED)
        return QpResult(status, int(info.iter), x)
