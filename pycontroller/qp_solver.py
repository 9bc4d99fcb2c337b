"""The QP solver as the MPC sees it: a small protocol and a project-level status.

The MPC solves ``min 1/2 x' P x + q' x`` subject to ``l <= A x <= u`` with a sparsity pattern
fixed at setup; per step only ``q, l, u`` change (and, on a model change, the values of ``P``
and ``A`` in that pattern). Any solver behind :class:`QpSolver` will do;
:class:`pycontroller.osqp_solver.OsqpSolver` is the one the project uses.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Protocol

import scipy.sparse as spa

from pycontroller.linear_model import Array


class QpStatus(enum.Enum):
    """Outcome of one QP solve, independent of the solver (values: short descriptions)."""

    SOLVED = "solved"
    SOLVED_INACCURATE = "solved inaccurate"
    MAX_ITER = "maximum iterations reached"
    PRIMAL_INFEASIBLE = "primal infeasible"
    DUAL_INFEASIBLE = "dual infeasible"
    NON_CONVEX = "non convex"
    TIME_LIMIT = "time limit reached"
    INTERRUPTED = "interrupted"
    UNSOLVED = "unsolved"

    @property
    def converged(self) -> bool:
        """True for a solution within the solver's tolerances (possibly relaxed ones)."""
        return self in (QpStatus.SOLVED, QpStatus.SOLVED_INACCURATE)


@dataclass(frozen=True)
class QpResult:
    """One solve.

    Attributes:
        status: the outcome. iterations: solver iterations.
        x: (n,) primal solution or last iterate (a view into solver memory: copy to keep it).
    """

    status: QpStatus
    iterations: int
    x: Array


class QpSolver(Protocol):
    """A QP with a fixed sparsity pattern, set up once and updated every step."""

    def setup(self, P: spa.csc_matrix, q: Array, A: spa.csc_matrix, l: Array,
              u: Array) -> None:
        """Build the problem: ``P`` (n, n) upper-triangular CSC, ``A`` (r, n) CSC with the
        pattern every later update keeps, ``q`` (n,), bounds ``l, u`` (r,) (infinite allowed)."""

    def update_vectors(self, q: Array, l: Array, u: Array) -> None:
        """New linear cost ``q`` (n,) and bounds ``l, u`` (r,)."""

    def update_matrices(self, Px: Array, Ax: Array) -> None:
        """New values of ``P`` and ``A`` in their setup pattern (CSC data order)."""

    def warm_start(self, x: Array, y: Array) -> None:
        """Primal (n,) and dual (r,) starting point of the next solve."""

    def solve(self) -> QpResult:
        """Solve with the current data."""
