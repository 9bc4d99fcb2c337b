"""An independent exact solve of the MPC's hard-bounded QP, for checks and the benchmark.

``min 1/2 x' P x + q' x`` subject to ``A x <= b`` (dense, small), solved by qpOASES (an
online active-set method, through CasADi's ``conic`` interface, which the project already
depends on for the model). :func:`kkt_residuals` states how far a point is from optimal.
"""

from __future__ import annotations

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


class ReferenceQp:
    """qpOASES on QPs of one size: ``n`` variables, ``r`` one-sided rows (dense)."""

    def __init__(self, n: int, r: int) -> None:
        import casadi as ca

        self._ca = ca
        self.n, self.r = n, r
        self._solver = ca.conic("reference_qp", "qpoases",
                                {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(r, n)},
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
