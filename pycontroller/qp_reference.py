"""An independent exact solve of the MPC's hard-bounded QP, for checks and the benchmark.

``min 1/2 x' P x + q' x`` subject to ``A x <= b`` (dense, small), solved by qpOASES (an
online active-set method, through CasADi's ``conic`` interface, which the project already
depends on for the model). :func:`kkt_residuals` states how far a point is from optimal.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from pycontroller.linear_model import Array


@dataclass(frozen=True)
class Kkt:
    """KKT residuals of a point ``x`` with multipliers ``nu`` (>= 0 on ``A x <= b``).

    Attributes:
        stationarity: max |P x + q + A' nu|. primal: max(A x - b, 0).
        dual: max(-nu, 0). complementarity: max |nu_i (A x - b)_i|.
    """

    stationarity: float
    primal: float
    dual: float
    complementarity: float


def kkt_residuals(P: Array, q: Array, A: Array, b: Array, x: Array, nu: Array) -> Kkt:
    """The :class:`Kkt` residuals of ``x`` (n,), ``nu`` (r,) for the QP of the module."""
    s = A @ x - b
    fin = np.isfinite(b)
    return Kkt(stationarity=float(np.abs(P @ x + q + A.T @ nu).max()),
               primal=float(max(np.max(s[fin], initial=0.0), 0.0)),
               dual=float(max(np.max(-nu, initial=0.0), 0.0)),
               complementarity=float(np.max(np.abs(nu[fin] * s[fin]), initial=0.0)))


@contextlib.contextmanager
def _silenced_stdout() -> Iterator[None]:
    """Within the block, nothing reaches the standard output: neither what is written to
    Python's ``sys.stdout`` (CasADi routes its C++ output there) nor what C code prints to
    file descriptor 1 (its buffer flushed before the descriptor is restored)."""
    sys.stdout.flush()
    libc = ctypes.CDLL(None)
    libc.fflush(None)
    saved = os.dup(1)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        with contextlib.redirect_stdout(io.StringIO()):
            yield
    finally:
        libc.fflush(None)
        os.dup2(saved, 1)
        os.close(saved)
        os.close(null)


class ReferenceQp:
    """qpOASES on QPs of one size: ``n`` variables, ``r`` one-sided rows (dense).

    qpOASES prints its licence notice whenever a solver is constructed, before CasADi hands
    it ``printLevel`` ``"none"``: the construction runs with the standard output silenced (it
    prints nothing else); the solves print nothing at that level."""

    def __init__(self, n: int, r: int) -> None:
        import casadi as ca

        self._ca = ca
        self.n, self.r = n, r
        with _silenced_stdout():
            self._solver = ca.conic("reference_qp", "qpoases",
                                    {"h": ca.Sparsity.dense(n, n),
                                     "a": ca.Sparsity.dense(r, n)},
                                    {"printLevel": "none", "error_on_fail": False})

    def solve(self, P: Array, q: Array, A: Array, b: Array) -> tuple[Array, Array]:
        """``(x, nu)``: the optimum (n,) and the multipliers (r,) of ``A x <= b``; rows with
        an infinite ``b`` are left unbounded.

        Raises:
            RuntimeError: qpOASES reports no success.
        """
        ub = np.where(np.isfinite(b), b, np.inf)
        res = self._solver(h=P, g=q, a=A, lba=-np.inf, uba=ub)
        if not self._solver.stats()["success"]:
            raise RuntimeError(f"qpOASES: {self._solver.stats()['return_status']}")
        return np.array(res["x"]).ravel(), np.array(res["lam_a"]).ravel()
