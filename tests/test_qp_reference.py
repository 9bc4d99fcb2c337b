"""The reference QP solver (pycontroller.qp_reference, qpOASES through CasADi) is quiet: its
construction prints no licence notice, and the standard output works as before afterwards."""

from __future__ import annotations

import numpy as np
import pytest

from pycontroller.qp_reference import ReferenceQp, kkt_residuals


def test_reference_solver_prints_nothing_and_leaves_stdout_working(
        capfd: pytest.CaptureFixture[str]) -> None:
    """Built twice (qpOASES prints its notice at every construction) and solved: nothing of
    it on either stream, at the file descriptors; what is printed around it is kept, in
    order; the solve is still right (the box-constrained minimum of a separable QP is the
    clipped unconstrained one)."""
    print("before")
    n = 3
    A = np.vstack([np.eye(n), -np.eye(n)])
    b = np.array([0.5, 0.5, 0.5, 0.5, 0.5, 0.5])  # |x_i| <= 0.5
    P, q = np.diag([1.0, 2.0, 4.0]), np.array([-2.0, 0.4, 1.0])
    for _ in range(2):
        x, nu = ReferenceQp(n, 2 * n).solve(P, q, A, b)
    print("after")
    out = capfd.readouterr()
    assert "qpOASES" not in out.out + out.err and "License" not in out.out + out.err
    assert out.out == "before\nafter\n"
    np.testing.assert_allclose(x, np.clip(-q / np.diag(P), -0.5, 0.5), atol=1e-12)
    k = kkt_residuals(P, q, A, b, x, nu)
    assert max(k.stationarity, k.primal, k.dual, k.complementarity) <= 1e-12
