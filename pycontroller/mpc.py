"""Condensed constrained MPC (paper, Eqs. 14-29): the per-step solve.

Cost (MATLAB MPC Toolbox form; the paper's Eq. 21 plus the torque term of its Table III)::

    V = sum_{i=1..Hp} ||z(k+i) - r(k+i|k)||^2_Q + sum_{l<Hc} ||dw(l)||^2_Rd
        + sum_{j<Hp} ||w(k+j) - tau_e||^2_Rw + slack terms

with, per channel, weight convention ``"matlab"``: ``Q = (w_z / s_z)^2``,
``Rd = (w_dtau / s_tau)^2``, ``Rw = (w_tau / s_tau)^2`` (weights enter squared, divided by
scale factors), or ``"unsquared"``: ``Q = w_z / s_z^2`` etc. Its Hessian over dW is
``P = 2 (Theta' Q Theta + Rd + Lambda' Rw Lambda)`` and its linear term
``q = 2 Theta' Q (Psi xa + Upsilon w - T) + 2 Lambda' Rw 1 w``; the unconstrained minimizer
``-P^-1 q`` is Eq. (29) (``1/2 H^-1 G`` with ``H = P / 2``, ``G = -q``).

Constraints (Eqs. 23-25): hard torque bounds over the control horizon, hard increment bounds,
and soft output bounds ``z_min - s_z eps <= z <= z_max + s_z eps``, ``eps >= 0`` (one slack per
bounded channel), with cost ``rho_q eps^2 + rho_l eps``.

The concerns live in their own modules: settings (:mod:`pycontroller.mpc_settings`),
condensing and the condensed law (:mod:`pycontroller.condensing`), the QP's pattern and values
(:mod:`pycontroller.qp_data`), the solver (:mod:`pycontroller.qp_solver`,
:mod:`pycontroller.osqp_solver`). This module installs models and laws and solves each step:
the QP is built once with a fixed sparsity pattern; per step only ``q, l, u`` change; a model
swap (:meth:`CondensedMpc.set_model`) or a time-varying prediction (LTV MPC,
:meth:`CondensedMpc.set_prediction`: one model per step of the horizon) only rewrites the values
of ``P`` and ``Aq``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pycontroller.active_set import ActiveSetQp
from pycontroller.condensing import CostTerms, Law, condense_ltv, condensed_law
from pycontroller.disturbance import AugmentedModel
from pycontroller.linear_model import Array
from pycontroller.mpc_settings import MpcSettings
from pycontroller.osqp_solver import OsqpSolver
from pycontroller.qp_data import PreparedModel, QpStructure, matrix_values, prepare_model
from pycontroller.qp_kernel import CompiledActiveSet
from pycontroller.qp_kernel import load as load_kernel
from pycontroller.qp_solver import QpSolver, QpStatus

#: Tags of :attr:`MoveResult.status` for the solver outcomes whose move is applied.
_APPLIED = {QpStatus.SOLVED: "solved", QpStatus.SOLVED_INACCURATE: "solved_inaccurate",
            QpStatus.MAX_ITER: "suboptimal"}

#: The slack of a step without soft bounds (shared, read-only).
_NO_SLACK = np.zeros(0)
_NO_SLACK.flags.writeable = False


def hard_bound_rows(Lam: Array, Hc: int, m: int) -> Array:
    """The hard bounds as one-sided rows over ``[dW; w(k-1)]`` (4 Hc m, Hc m + m): increments
    ``dW <= dtau_max``, torques ``Lambda_{0..Hc-1} dW + w(k-1) <= tau_max``, then the same
    two negated for the lower bounds (right-hand sides: :meth:`CondensedMpc.hard_bound_rhs`)."""
    nd = Hc * m
    upper = np.zeros((2 * nd, nd + m))
    upper[:nd, :nd] = np.eye(nd)
    upper[nd:, :nd] = Lam[:nd]
    upper[nd:, nd:] = np.tile(np.eye(m), (Hc, 1))
    return np.vstack([upper, -upper])


@dataclass(frozen=True)
class HardBoundQp:
    """The hard-bounded QP of one step over the moves dW (Hc m,):
    ``min 1/2 dW' P dW + q' dW`` subject to ``A dW <= b``.

    Attributes:
        P: (nd, nd). q: (nd,). A: (4 nd, nd) rows of :func:`hard_bound_rows`. b: (4 nd,)
        right-hand sides at this step's ``w(k-1)`` (infinite where unbounded).
        w_prev_dev: (m,) the step's previous torque deviation [N m].
    """

    P: Array
    q: Array
    A: Array
    b: Array
    w_prev_dev: Array


@dataclass
class MoveResult:
    """Outcome of one MPC solve.

    Attributes:
        dtau: (m,) first increment (deviation units) [N m].
        dW: (Hc m,) the whole optimal increment sequence.
        status: ``"unconstrained"`` (Eq. 29 optimum, feasible), ``"solved"``,
            ``"solved_inaccurate"``, ``"suboptimal"`` (the solver hit ``max_iter``), or
            ``"fallback:<solver status>"``.
        iterations: solver iterations (0 when the solver was not called).
        slack: (ns,) slack values (zeros when no soft bounds or unconstrained).
    """

    dtau: Array
    dW: Array
    status: str
    iterations: int
    slack: Array


class CondensedMpc:
    """The QP of the module docstring, built once, updated each step, solved by a
    :class:`~pycontroller.qp_solver.QpSolver` (osqp by default).

    Args:
        model: augmented discrete model (deviations) used for prediction.
        settings: :class:`MpcSettings`.
        solver: the QP solver (default: :class:`~pycontroller.osqp_solver.OsqpSolver` with
            the settings' solver settings); it is set up on first use.
    """

    def __init__(self, model: AugmentedModel, settings: MpcSettings | None = None,
                 solver: QpSolver | None = None) -> None:
        s = settings if settings is not None else MpcSettings()
        m, nz = model.B.shape[1], model.C_ctrl.shape[0]
        s.validate(m, nz)
        self.settings = s
        self.m, self.nz, self.Hp, self.Hc = m, nz, int(s.Hp), int(s.Hc)
        self.na = model.n_aug
        self.cost = CostTerms.build(s, m)
        self.qp = QpStructure.build(s, m, nz, self.cost.Lam)
        self.nd, self.ns, self.nv, self.n_rows = self.qp.nd, self.qp.ns, self.qp.nv, \
            self.qp.n_rows
        self._dmin = np.asarray(s.dtau_min, float)
        self._dmax = np.asarray(s.dtau_max, float)
        self._q, self._l, self._u = self.qp.constant_vectors(s)
        self._solver: QpSolver = solver if solver is not None else OsqpSolver(
            **s.solver_settings())
        self._solver_ready = False
        self._last_was_qp = False
        self._v = np.zeros(self.na + m + s.Hp * nz)  # [xa; w_prev; T] work vector
        self._T_view = self._v[self.na + m:].reshape(s.Hp, nz)
        self._prepared: PreparedModel | None = None
        self._law = Law(np.zeros((0, 0)), np.zeros((0, 0)))
        self._Kq = self._Kq_eta = self._Lunc_first = np.zeros((0, 0))
        self._matrices_stale = False
        nd = self.nd
        # hard bounds as rows over [dW; w(k-1)]: the gate and the exact solver
        self._rows = hard_bound_rows(self.cost.Lam, self.Hc, m)
        self._b4 = np.zeros(4 * nd)
        self._dwx = np.zeros(nd + m)       # [dW_unc; w(k-1)]
        self._s4 = np.zeros(4 * nd)
        self._e4 = np.zeros(4 * nd)        # excess of each row at dW_unc
        self._exact: ActiveSetQp | None = None
        self.solver_calls = 0
        """Steps that went to the QP solver (osqp by default) since construction."""
        # the exact solver's rows: the torque rows of the first move are parallel to its
        # increment rows (both bound dW_0), so each pair is one row with the tighter bound
        # (its excess is the larger one)
        first_tor = np.r_[nd:nd + m, 3 * nd:3 * nd + m]
        first_inc = np.r_[0:m, 2 * nd:2 * nd + m]
        self._keep = np.setdiff1d(np.arange(4 * nd), first_tor)
        self._par_inc, self._par_tor = first_inc, first_tor
        self._par_pos = np.searchsorted(self._keep, first_inc)
        self._er = np.zeros(self._keep.size)
        self._kernel: CompiledActiveSet | None = None
        if self.ns == 0 and s.qp_method == "active_set":
            shift = self._shift_map() if s.warm_shift else None
            self._exact = ActiveSetQp(self._rows[self._keep, :nd], shift=shift)
            if load_kernel() is not None:
                self._kernel = CompiledActiveSet(self._rows, self._keep, self._par_pos,
                                                 self._par_inc, self._par_tor, shift)
                self._kernel.bind_w_prev(self._v[self.na:self.na + m])
        self.set_model(model)

    @property
    def exact_method(self) -> str:
        """How constrained steps are solved: ``"compiled"`` (the C kernel of
        :mod:`pycontroller.qp_kernel`), ``"numpy"`` (:mod:`pycontroller.active_set`), or
        ``"solver"`` (osqp; also with soft bounds)."""
        if self._exact is None:
            return "solver"
        return "compiled" if self._kernel is not None else "numpy"

    def use_numpy_exact(self) -> None:
        """Solve constrained steps with the numpy implementation of the exact method (the
        reference of the compiled one); no effect without the exact method."""
        self._kernel = None

    # ----------------------------------------------------------------- model
    def prepare(self, model: AugmentedModel) -> PreparedModel:
        """Every model-dependent quantity of the QP for ``model``, without touching the
        running problem (pure; ~0.3-0.5 ms for Hp = 10-20). Pass the result to :meth:`apply`.
        """
        if model.n_aug != self.na or model.B.shape[1] != self.m or \
                model.C_ctrl.shape[0] != self.nz:
            raise ValueError("model dimensions differ from the ones the QP was built for")
        prepared = prepare_model(model, self.settings, self.cost, self.qp, id(self))
        self._prepare_exact(prepared.law)
        return prepared

    def _prepare_exact(self, law: Law) -> None:
        """The compiled exact method's per-law matrices, formed now (off the control step)."""
        kernel = self._kernel
        if kernel is not None and not kernel.use_would_hit(law):
            kernel.add_hessian_inverse(law.Pinv if law.Pinv is not None
                                       else np.linalg.inv(law.Pdw), owner=law)

    def owns(self, prepared: PreparedModel) -> bool:
        """Whether ``prepared`` was prepared by this MPC (and can be :meth:`apply`-ed)."""
        return prepared.owner == id(self)

    def apply(self, prepared: PreparedModel) -> None:
        """Install a :meth:`prepare` result: new values of ``P`` and ``Aq`` go to the solver in
        the fixed sparsity pattern (osqp refactors its KKT matrix; ~0.05 ms in all)."""
        if not self.owns(prepared):
            raise ValueError("prepared data belongs to another CondensedMpc")
        self._prepared = prepared
        self._install_law(prepared.law, prepared.Kq)
        self._b4[:] = self.hard_bound_rhs(prepared)
        if self._kernel is not None:
            self._kernel.set_bounds(self._b4, self._dmin, self._dmax, prepared.tau_min_dev,
                                    prepared.tau_max_dev)
        if not self._solver_ready:
            self.qp.P.data[:] = prepared.Pdata
            self.qp.A.data[:] = prepared.Adata
            self._fill_bounds(np.zeros(self.m), np.zeros(self.na + self.m))
            self._solver.setup(self.qp.P, self._q, self.qp.A, self._l, self._u)
            self._solver_ready = True
        else:
            self._solver.update_matrices(prepared.Pdata, prepared.Adata)
        self._last_was_qp = False
        self._matrices_stale = False

    def set_model(self, model: AugmentedModel) -> None:
        """Switch the prediction model: :meth:`apply` of :meth:`prepare`."""
        self.apply(self.prepare(model))

    @property
    def model(self) -> AugmentedModel:
        """The prediction model installed last (its frame: ``x_e``, ``tau_e``, ``y_e``)."""
        assert self._prepared is not None
        return self._prepared.model

    def law_for(self, A_seq: Array, B_seq: Array) -> Law:
        """The condensed law of a time-varying prediction (LTV MPC), pure: step ``k+i`` of the
        horizon predicts with ``A_seq[i], B_seq[i]``, augmented, in the frame of the current
        model (same ``x_e``, ``tau_e``, ``y_e``; on the five-bar the discrete model does not
        depend on the frame since nothing depends on q itself); ``C`` stays the current
        model's.

        Args:
            A_seq: (Hp, na, na). B_seq: (Hp, na, m).

        Cost: ~0.3 ms at Hp = 10, ~1 ms at Hp = 20 on this machine (numpy-call bound), so a
        law along a known reference is best computed before the run.
        """
        Hp, na, m = self.Hp, self.na, self.m
        if A_seq.shape != (Hp, na, na) or B_seq.shape != (Hp, na, m):
            raise ValueError(f"A_seq must be ({Hp}, {na}, {na}) and B_seq ({Hp}, {na}, {m}), "
                             f"got {A_seq.shape} and {B_seq.shape}")
        pred = condense_ltv(A_seq, B_seq, self.model.C_ctrl, self.cost.Lam, Hp)
        return condensed_law(pred, self.cost, self.qp.soft_rows)[0]

    def law(self) -> Law:
        """The law in use (a copy)."""
        law = self._law
        return Law(law.Pdw.copy(), law.Lunc.copy(),
                   None if law.Kf is None else law.Kf.copy(),
                   None if law.Th_soft is None else law.Th_soft.copy(),
                   None if law.Pinv is None else law.Pinv.copy())

    def set_law(self, law: Law) -> None:
        """Install a condensed law (from :meth:`law_for`, or a blend of laws, see
        :func:`~pycontroller.condensing.blend_laws`); ~µs. The new values of ``P`` (and ``Aq``
        with soft bounds) go to the solver, in the fixed sparsity pattern, only when a step
        actually needs it."""
        if law.Pdw.shape != (self.nd, self.nd) or law.Lunc.shape != (self.nd, self._v.size):
            raise ValueError("law dimensions differ from this MPC's")
        if self.ns and (law.Kf is None or law.Th_soft is None):
            raise ValueError("this MPC has soft output bounds: the law needs Kf and Th_soft")
        self._law = law
        self._Lunc_first = law.Lunc[:self.m]
        self._matrices_stale = True

    def set_prediction(self, A_seq: Array, B_seq: Array) -> None:
        """:meth:`set_law` of :meth:`law_for` ``(A_seq, B_seq)``."""
        self.set_law(self.law_for(A_seq, B_seq))

    def _shift_map(self) -> tuple[Array, Array]:
        """Warm start of the exact solver one step later: row ``i`` of the reduced rows is
        taken active if its source row (the same bound one move later, the last move its own)
        or, for the merged first-move rows, the first-move torque row's source was."""
        nd, m, Hc = self.nd, self.m, self.Hc
        full = np.arange(4 * nd).reshape(4, Hc, m)
        src_full = np.concatenate([full[:, 1:], full[:, -1:]], axis=1).reshape(-1)
        pos = np.full(4 * nd, self._keep.size)      # full row -> reduced row (or none)
        pos[self._keep] = np.arange(self._keep.size)
        src1 = pos[src_full[self._keep]]
        src2 = np.full(self._keep.size, self._keep.size)
        src2[self._par_pos] = pos[src_full[self._par_tor]]
        return src1, src2

    def hard_bound_rhs(self, prepared: PreparedModel) -> Array:
        """Right-hand sides (4 Hc m,) of :func:`hard_bound_rows` in ``prepared``'s frame
        (infinite where unbounded) [N m]."""
        nd, Hc = self.nd, self.Hc
        b = np.empty(4 * nd)
        b[:nd] = self.qp.dmax_t
        b[nd:2 * nd] = np.tile(prepared.tau_max_dev, Hc)
        b[2 * nd:3 * nd] = -self.qp.dmin_t
        b[3 * nd:] = -np.tile(prepared.tau_min_dev, Hc)
        return b

    def _install_law(self, law: Law, Kq: Array) -> None:
        assert self._prepared is not None
        self._law = law
        self._Lunc_first = law.Lunc[:self.m]
        self._Kq = Kq
        self._Kq_eta = self._prepared.Tw.T @ Kq

    def _push_matrices(self) -> None:
        """Bring the QP data of the law installed by :meth:`set_law` to the solver (values
        only, same pattern); the linear-term gain is the law's own, ``-Pdw Lunc``."""
        prep, law = self._prepared, self._law
        assert prep is not None
        self._install_law(law, -law.Pdw @ law.Lunc)
        Pdata, Adata = matrix_values(self.qp, law.Pdw, law.Th_soft, prep.Tw,
                                     self.settings.slack_quadratic, self.cost.Lam)
        self._solver.update_matrices(Pdata, Adata)
        self._matrices_stale = False

    def _fill_bounds(self, w_prev_dev: Array, xw: Array) -> None:
        prep = self._prepared
        assert prep is not None
        nd, m = self.nd, self.m
        self._l[:nd].reshape(self.Hc, m)[:] = prep.tau_min_dev - w_prev_dev
        self._u[:nd].reshape(self.Hc, m)[:] = prep.tau_max_dev - w_prev_dev
        if self.ns:
            assert self._law.Kf is not None
            zf = self._law.Kf @ xw
            hs = self.Hp * self.ns
            self._u[2 * nd:2 * nd + hs] = prep.zmax_t - zf
            self._l[2 * nd + hs:2 * nd + 2 * hs] = prep.zmin_t - zf

    # ----------------------------------------------------------------- solve
    def _load(self, xa: Array, w_prev_dev: Array, T_dev: Array) -> Array:
        """The work vector ``v = [xa; w(k-1); T]`` (na + m + Hp nz,)."""
        v = self._v
        na, m = self.na, self.m
        v[:na] = xa
        v[na:na + m] = w_prev_dev
        if T_dev is not self._T_view:
            v[na + m:] = T_dev.ravel()
        return v

    def reference_view(self) -> Array:
        """(Hp, nz) view of the reference-deviation part of the step's work vector: a caller
        may write ``T_dev`` there and pass the view to :meth:`solve` (saves a copy)."""
        return self._T_view

    def linear_term(self, xa: Array, w_prev_dev: Array, T_dev: Array) -> Array:
        """QP linear term over dW, (nd,), for ``xa`` (na,), ``w_prev_dev`` (m,), ``T_dev``
        (Hp, nz) reference deviations."""
        if self._matrices_stale:
            self._push_matrices()
        return self._Kq @ self._load(xa, w_prev_dev, T_dev)

    def unconstrained(self, xa: Array, w_prev_dev: Array, T_dev: Array) -> Array:
        """Eq. (29): the unconstrained optimal increments dW (Hc m,) [N m]."""
        return self._law.Lunc @ self._load(xa, w_prev_dev, T_dev)

    @property
    def hessian(self) -> Array:
        """(nd, nd) Hessian ``P`` over dW (``2 H`` of Eq. 28)."""
        return self._law.Pdw

    @property
    def first_move_gain(self) -> Array:
        """(m, na + m + Hp nz) rows of the unconstrained law giving the applied move:
        ``dtau = first_move_gain [xa; w(k-1); T]``."""
        return self._Lunc_first

    def _feasible(self, dW: Array, w_prev_dev: Array, xw: Array) -> bool:
        prep = self._prepared
        assert prep is not None
        if np.any(dW < self.qp.dmin_t) or np.any(dW > self.qp.dmax_t):
            return False
        w = w_prev_dev + np.cumsum(dW.reshape(self.Hc, self.m), axis=0)
        if np.any(w < prep.tau_min_dev) or np.any(w > prep.tau_max_dev):
            return False
        if self.ns:
            assert self._law.Kf is not None and self._law.Th_soft is not None
            z = self._law.Kf @ xw + self._law.Th_soft @ dW
            if np.any(z > prep.zmax_t) or np.any(z < prep.zmin_t):
                return False
        return True

    def solve(self, xa: Array, w_prev_dev: Array, T_dev: Array,
              force_qp: bool = False) -> MoveResult:
        """Optimal increments for the estimate ``xa`` (na,), the previous torque deviation
        ``w_prev_dev`` (m,) [N m] and reference deviations ``T_dev`` (Hp, nz).

        The unconstrained optimum (Eq. 29) is returned when it meets every constraint
        (``unconstrained_shortcut``); otherwise the exact active-set method solves the
        hard-bounded QP (``qp_method="active_set"``, no soft bounds), else the QP solver.
        ``force_qp`` sends every step to the QP solver.

        Never returns NaN: on solver failure the increment is the one that brings the previous
        torque inside the torque bounds (``status`` starts with ``"fallback"``).
        """
        v = self._load(xa, w_prev_dev, T_dev)
        # a diverged estimate or a bad reference (a finite sum of squares: finite entries)
        if not math.isfinite(v.dot(v)) and not np.all(np.isfinite(v)):
            return self._fallback(w_prev_dev, "fallback:non-finite input", 0)
        if self.ns:
            return self._solve_soft(v, w_prev_dev, force_qp)
        nd, m = self.nd, self.m
        kernel = self._kernel
        if kernel is not None and not force_qp:
            return self._solve_compiled(kernel, v, w_prev_dev)
        dwx, e4 = self._dwx, self._e4
        dW = dwx[:nd]
        np.dot(self._law.Lunc, v, out=dW)
        dwx[nd:] = w_prev_dev
        np.dot(self._rows, dwx, out=self._s4)
        np.subtract(self._s4, self._b4, out=e4)
        if force_qp:
            return self._solve_qp(v, w_prev_dev)
        if self.settings.unconstrained_shortcut and e4.max() <= 0.0:
            self._last_was_qp = False
            return MoveResult(dW[:m].copy(), dW.copy(), "unconstrained", 0, _NO_SLACK)
        exact = self._exact
        if exact is None:
            return self._solve_qp(v, w_prev_dev)
        law = self._law
        if not exact.use(law):
            exact.set_hessian_inverse(law.Pinv if law.Pinv is not None
                                      else np.linalg.inv(law.Pdw), owner=law)
        er = self._er
        np.take(e4, self._keep, out=er)
        er[self._par_pos] = np.maximum(e4[self._par_inc], e4[self._par_tor])
        x = exact.solve(dW, er)
        if x is None:
            return self._solve_qp(v, w_prev_dev)
        self._last_was_qp = False
        return MoveResult(self._clip_first(x, w_prev_dev), x, "solved", exact.iterations,
                          _NO_SLACK)

    def _solve_compiled(self, kernel: CompiledActiveSet, v: Array,
                        w_prev_dev: Array) -> MoveResult:
        """The step through the C kernel: gate, exact solve, clipped first move; osqp only
        when the kernel finds no optimum."""
        law = self._law
        dW = kernel.dW
        np.dot(law.Lunc, v, out=dW)
        if kernel.use(law):
            code = kernel.step()
        else:  # a law met for the first time (blended, LTV): its M, G only if a row binds
            code = kernel.gate()
            if code:
                kernel.set_hessian_inverse(law.Pinv if law.Pinv is not None
                                           else np.linalg.inv(law.Pdw), owner=law)
                code = kernel.finish()
        if code == 0:
            self._last_was_qp = False
            if self.settings.unconstrained_shortcut:
                return MoveResult(dW[:self.m].copy(), dW.copy(), "unconstrained", 0, _NO_SLACK)
            return MoveResult(kernel.d0.copy(), dW.copy(), "solved", 0, _NO_SLACK)
        if code == 1:
            self._last_was_qp = False
            return MoveResult(kernel.d0.copy(), kernel.x.copy(), "solved", kernel.iterations,
                              _NO_SLACK)
        return self._solve_qp(v, w_prev_dev)

    def hard_bound_qp(self) -> HardBoundQp:
        """The hard-bounded QP of the last :meth:`solve` (for checks against an independent
        solver; soft bounds are not included). Its linear term is ``-Pdw Lunc v``, the law's
        own."""
        nd, na, m = self.nd, self.na, self.m
        law, v = self._law, self._v
        w_prev = v[na:na + m].copy()
        return HardBoundQp(P=law.Pdw, q=-law.Pdw @ (law.Lunc @ v), A=self._rows[:, :nd],
                           b=self._b4 - self._rows[:, nd:] @ w_prev, w_prev_dev=w_prev)

    def clip_first_move(self, dW: Array, w_prev_dev: Array) -> Array:
        """The first move (m,) of ``dW`` clipped to the increment, then the torque bounds."""
        return self._clip_first(dW, w_prev_dev)

    def _clip_first(self, dW: Array, w_prev_dev: Array) -> Array:
        """The first move of ``dW`` clipped to the hard bounds (exactly, after rounding)."""
        prep = self._prepared
        assert prep is not None
        d0 = np.maximum(dW[:self.m], self._dmin)
        np.minimum(d0, self._dmax, out=d0)
        w = w_prev_dev + d0
        np.maximum(w, prep.tau_min_dev, out=w)
        np.minimum(w, prep.tau_max_dev, out=w)
        return np.subtract(w, w_prev_dev, out=d0)

    def _solve_soft(self, v: Array, w_prev_dev: Array, force_qp: bool) -> MoveResult:
        """A step of an MPC with soft output bounds: the shortcut, else the QP solver."""
        if self.settings.unconstrained_shortcut and not force_qp:
            dW = self._law.Lunc @ v
            if self._feasible(dW, w_prev_dev, v[:self.na + self.m]):
                self._last_was_qp = False
                return MoveResult(dW[:self.m].copy(), dW, "unconstrained", 0,
                                  np.zeros(self.ns))
        return self._solve_qp(v, w_prev_dev)

    def _solve_qp(self, v: Array, w_prev_dev: Array) -> MoveResult:
        """The step through the QP solver (osqp by default), warm started."""
        s, nd, m = self.settings, self.nd, self.m
        self.solver_calls += 1
        xw = v[:self.na + m]
        prep = self._prepared
        assert prep is not None
        if self._matrices_stale:
            self._push_matrices()
        self._q[:nd] = self._Kq_eta @ v
        self._fill_bounds(w_prev_dev, xw)
        solver = self._solver
        solver.update_vectors(self._q, self._l, self._u)
        if not self._last_was_qp:
            x0 = np.zeros(self.nv)
            x0[:nd] = prep.Tw_inv @ np.clip(self._law.Lunc @ v, self.qp.dmin_t, self.qp.dmax_t)
            solver.warm_start(x0, np.zeros(self.n_rows))
        res = solver.solve()
        self._last_was_qp = True
        x = res.x
        finite = x is not None and bool(np.all(np.isfinite(x)))
        tag = _APPLIED.get(res.status)
        if res.status is QpStatus.MAX_ITER and not s.accept_suboptimal:
            tag = None
        if finite and tag is not None:
            dW = prep.Tw @ x[:nd]
            # exact hard bounds on the applied move (the solver meets them to eps_abs only)
            return MoveResult(self._clip_first(dW, w_prev_dev), dW, tag, res.iterations,
                              np.array(x[nd:]))
        return self._fallback(w_prev_dev, f"fallback:{res.status.value}", res.iterations)

    def _fallback(self, w_prev_dev: Array, status: str, iters: int) -> MoveResult:
        """The safe move: previous torque clipped to the torque bounds."""
        prep = self._prepared
        assert prep is not None
        self._last_was_qp = False
        d0 = np.clip(w_prev_dev, prep.tau_min_dev, prep.tau_max_dev) - w_prev_dev
        dW = np.zeros(self.nd)
        dW[:self.m] = d0
        return MoveResult(d0, dW, status, iters, np.zeros(self.ns))
