"""The QP solver seam: the protocol, the osqp adapter's fast path and status mapping, the MPC's
typed prepared data, and a console free of osqp's polishing notice (pycontroller)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import osqp
import pytest
import scipy.sparse as spa

from fmu_build.model.layout import DEFAULT_LAYOUT
from pycontroller import ControllerSettings, Design, MpcSettings
from pycontroller.linear_model import plant_model
from pycontroller.mpc import CondensedMpc
from pycontroller.osqp_solver import OsqpSolver
from pycontroller.qp_data import PreparedModel
from pycontroller.qp_solver import QpResult, QpStatus


@pytest.fixture(scope="module")
def design() -> Design:
    return Design.build(plant_model(), ControllerSettings())


def _box_qp(lo: float, hi: float) -> tuple[spa.csc_matrix, np.ndarray, spa.csc_matrix,
                                             np.ndarray, np.ndarray]:
    """min 1/2 |x|^2 - [1, 2] x subject to lo <= x_i <= hi (optimum: clip([1, 2]))."""
    P = spa.csc_matrix(np.eye(2))
    A = spa.csc_matrix(np.eye(2))
    return P, np.array([-1.0, -2.0]), A, np.full(2, lo), np.full(2, hi)


def _solver(**settings: object) -> OsqpSolver:
    return OsqpSolver(eps_abs=1e-10, eps_rel=1e-10, max_iter=10000, **settings)


def test_pinned_osqp_keeps_the_extension_fast_path() -> None:
    """The adapter's per-step calls use osqp's extension object (``OSQP._solver``). This
    fails on an osqp version without it: the ~20 us per solve it saves (docs/controller.md)
    would be lost silently otherwise."""
    solver = _solver()
    solver.setup(*_box_qp(-np.inf, 1.5))
    assert solver.uses_extension, f"osqp {osqp.__version__}: no OSQP._solver.update_data_vec"
    assert hasattr(solver.problem._solver, "solve") and hasattr(solver.problem._solver, "info")


def test_fast_path_and_public_api_give_the_same_solve() -> None:
    """The extension path and the public API (the path a future osqp without the attribute
    takes) return the same iterates, iteration counts and status."""
    results = []
    for fast in (True, False):
        solver = _solver()
        solver.setup(*_box_qp(-np.inf, 1.5))
        if not fast:
            solver._ext = None
        assert solver.uses_extension is fast
        out = []
        for hi in (1.5, 0.5, np.inf):
            solver.update_vectors(np.array([-1.0, -2.0]), np.full(2, -np.inf), np.full(2, hi))
            r = solver.solve()
            out.append((r.status, r.iterations, r.x.copy()))
        results.append(out)
    for (sa, ia, xa), (sb, ib, xb) in zip(*results, strict=True):
        assert sa is sb and ia == ib
        np.testing.assert_array_equal(xa, xb)
    np.testing.assert_allclose(results[0][0][2], [1.0, 1.5], atol=1e-8)
    np.testing.assert_allclose(results[0][1][2], [0.5, 0.5], atol=1e-8)


@pytest.mark.parametrize(("lo", "hi", "max_iter", "expected"), [
    (-np.inf, 1.5, 10000, QpStatus.SOLVED),
    (1.0, 0.0, 10000, QpStatus.PRIMAL_INFEASIBLE),   # l > u: no feasible point
    (-np.inf, 1.5, 1, QpStatus.MAX_ITER),
])
def test_osqp_statuses_map_to_project_statuses(lo: float, hi: float, max_iter: int,
                                               expected: QpStatus) -> None:
    solver = OsqpSolver(eps_abs=1e-10, eps_rel=1e-10, max_iter=max_iter, check_termination=1)
    P, q, A, lo_v, hi_v = _box_qp(-np.inf, np.inf)
    if lo > hi:  # osqp refuses l > u at setup; an infeasible pair of rows instead
        A = spa.csc_matrix(np.array([[1.0, 0.0], [1.0, 0.0]]))
        lo_v, hi_v = np.array([1.0, -np.inf]), np.array([np.inf, 0.0])
    else:
        hi_v = np.full(2, hi)
    solver.setup(P, q, A, lo_v, hi_v)
    res = solver.solve()
    assert isinstance(res, QpResult) and res.status is expected
    assert res.status.converged is (expected is QpStatus.SOLVED)


def test_polishing_notice_is_dropped_and_other_output_kept(capfd: pytest.CaptureFixture[str],
                                                          design: Design) -> None:
    """osqp prints a notice whenever polishing finds no active constraint; none of it
    reaches the console, and ``sys.stdout`` is restored after each solve."""
    import sys

    mpc = CondensedMpc(design.model, MpcSettings(polishing=True))
    out_before = sys.stdout
    T = np.zeros((mpc.Hp, mpc.nz))
    for _ in range(3):  # unconstrained problem through the QP: nothing to polish
        res = mpc.solve(np.zeros(mpc.na), np.zeros(mpc.m), T, force_qp=True)
        assert res.status == "solved"
    assert sys.stdout is out_before
    print("after the solves")
    captured = capfd.readouterr()
    assert "Polishing" not in captured.out + captured.err
    assert "after the solves" in captured.out


class _CountingSolver:
    """A :class:`~pycontroller.qp_solver.QpSolver` that forwards to osqp and counts calls."""

    def __init__(self, inner: OsqpSolver) -> None:
        self.inner = inner
        self.calls: dict[str, int] = {}

    def _count(self, name: str) -> None:
        self.calls[name] = self.calls.get(name, 0) + 1

    def setup(self, P, q, A, l, u) -> None:  # noqa: ANN001, E741
        self._count("setup")
        self.inner.setup(P, q, A, l, u)

    def update_vectors(self, q, l, u) -> None:  # noqa: ANN001, E741
        self._count("update_vectors")
        self.inner.update_vectors(q, l, u)

    def update_matrices(self, Px, Ax) -> None:  # noqa: ANN001
        self._count("update_matrices")
        self.inner.update_matrices(Px, Ax)

    def warm_start(self, x, y) -> None:  # noqa: ANN001
        self._count("warm_start")
        self.inner.warm_start(x, y)

    def solve(self) -> QpResult:
        self._count("solve")
        return self.inner.solve()


def test_mpc_reaches_the_solver_only_through_the_protocol(design: Design) -> None:
    """Any QpSolver can stand behind the MPC: a wrapper sees setup once, a matrix update on a
    model change, and gives the same moves as the default solver (``qp_method="solver"``:
    every constrained step goes to the solver)."""
    s = MpcSettings(tau_min=(-0.2, -0.2), tau_max=(0.2, 0.2), qp_method="solver")
    wrapped = _CountingSolver(OsqpSolver(**s.solver_settings()))
    a = CondensedMpc(design.model, s, solver=wrapped)
    b = CondensedMpc(design.model, s)
    T = np.zeros((s.Hp, a.nz))
    T[:, DEFAULT_LAYOUT.n_y - DEFAULT_LAYOUT.n_q:] = 0.3  # a crank step that needs > 0.2 N m
    for _ in range(3):
        ra = a.solve(np.zeros(a.na), np.zeros(a.m), T)
        rb = b.solve(np.zeros(b.na), np.zeros(b.m), T)
        assert ra.status == rb.status == "solved"
        np.testing.assert_array_equal(ra.dW, rb.dW)
    assert wrapped.calls["setup"] == 1 and wrapped.calls["solve"] == 3
    other = Design.build(plant_model(plant_model().q_e + 0.2), ControllerSettings(mpc=s))
    a.set_model(other.model)
    assert wrapped.calls["update_matrices"] == 1 and wrapped.calls["setup"] == 1


def test_prepared_data_is_typed_and_bound_to_its_mpc(design: Design) -> None:
    s = MpcSettings()
    a, b = CondensedMpc(design.model, s), CondensedMpc(design.model, s)
    prep = a.prepare(design.model)
    assert isinstance(prep, PreparedModel) and a.owns(prep) and not b.owns(prep)
    with pytest.raises(ValueError, match="another CondensedMpc"):
        b.apply(prep)
    with pytest.raises(AttributeError):
        prep.law = prep.law  # frozen
    a.apply(replace(prep))
    np.testing.assert_array_equal(a.hessian, prep.law.Pdw)
