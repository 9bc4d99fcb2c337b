"""Pose-scheduled prediction and observer models: the linear model follows the pose.

The paper designs once, at one pose. Here the models of the observer and of the MPC's
prediction are taken from a table of designs precomputed at poses (:class:`PoseTable`), in one
of three modes (:data:`MODES`):

- ``"nearest"``: the design (observer model and gain, MPC law) nearest to the selecting pose,
  installed when the nearest one changes (the same as :meth:`Controller.use_design` of that
  design, by the frame invariance below, but ~2 µs instead of ~50 µs).
- ``"interpolated"``: the MPC's condensed law (Hessian and unconstrained gain) blended at the
  selecting pose (linear along a path of poses, bilinear on a q1 x q2 grid), every step.
- ``"ltv"``: time-varying prediction (LTV MPC): step ``k+i`` of the horizon predicts with the
  model blended at the reference pose ``q_D(k+i)``; the condensed law of every step along the
  reference is computed once, before the run.

In the last two modes the observer takes the nearest design's ``A, B, K`` (or, with
``observer_blend``, their blend: measured worse, see :class:`ModelScheduler`).

The selecting pose is the estimate ``q_hat(k)`` or the set-point ``q_D(k)`` (``source``).

Why blending in one frame is exact bookkeeping: in the five-bar's linear model nothing depends on
q itself (the q columns of ``F`` are zero, gravity off), so ``A`` acts on the absolute state the
same way whatever the linearization point ``x_e`` of the frame is
(``A (x - x_e) + x_e = A x``). The observer's state and the MPC's deviations therefore stay in the
frame of the controller's initial design and only matrices change: the estimate cannot jump.

What is done before the run and what per step: the condensed MPC laws (Hessian and
unconstrained gain, :class:`~pycontroller.condensing.Law`) of every design, or of every step
along the reference (LTV), are computed in :meth:`ModelScheduler.prepare`; a step only blends a few
matrices (observer ``A, B, K``; laws) and installs them, ~20-40 µs. Re-condensing on line
(:meth:`CondensedMpc.set_prediction`) costs ~1 ms at Hp = 20 with numpy, over the budget.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pycontroller.condensing import Law, blend_laws
from pycontroller.controller import Controller, ControllerSettings, Design
from pycontroller.linear_model import Array, LinearModel, output_slices
from pycontroller.observer import fused_step_matrix

MODES = ("nearest", "interpolated", "ltv")
SOURCES = ("estimate", "reference")


@dataclass(frozen=True)
class PoseTable:
    """Designs at poses, stacked for blending.

    Attributes:
        poses: (P, 2) design poses [rad].
        A: (P, na, na), B: (P, na, m) augmented discrete models; K: (P, na, p) steady-state
            Kalman gains.
        designs: the P :class:`Design` objects (for the ``"nearest"`` mode).
        kind: ``"path"`` (poses in order along a path; blending between the two ends of the
            nearest segment) or ``"grid"`` (q1 x q2 grid, ``poses[i n2 + j] = (ax1[i],
            ax2[j])``; bilinear blending, clamped at the edges).
        axes: the two grid axes (n1,), (n2,) [rad] for ``"grid"``, else None.
    """

    poses: Array
    A: Array
    B: Array
    K: Array
    designs: tuple[Design, ...]
    kind: str = "path"
    axes: tuple[Array, Array] | None = None

    @classmethod
    def build(cls, poses: Array, design_fn: Callable[[Array], Design], kind: str = "path",
              axes: tuple[Array, Array] | None = None) -> PoseTable:
        """Table of ``design_fn(q)`` for each row of ``poses`` (P, 2) [rad] (~60-90 ms each).

        Raises:
            ValueError: unknown ``kind``, a grid without matching axes, or designs of
                different augmented sizes.
        """
        poses = np.asarray(poses, dtype=float).reshape(-1, 2)
        if kind not in ("path", "grid"):
            raise ValueError(f"kind must be 'path' or 'grid', got {kind!r}")
        if kind == "grid":
            if axes is None or axes[0].size * axes[1].size != poses.shape[0]:
                raise ValueError("a grid table needs axes with n1 * n2 = number of poses")
            g1, g2 = np.meshgrid(axes[0], axes[1], indexing="ij")
            if not np.allclose(np.column_stack([g1.ravel(), g2.ravel()]), poses):
                raise ValueError("grid poses must be ordered (ax1[i], ax2[j]) at i * n2 + j")
        designs = tuple(design_fn(q) for q in poses)
        sizes = {d.model.n_aug for d in designs}
        if len(sizes) != 1:
            raise ValueError(f"designs of different augmented sizes {sizes}")
        return cls(poses=poses, A=np.stack([d.model.A for d in designs]),
                   B=np.stack([d.model.B for d in designs]),
                   K=np.stack([d.gain[0] for d in designs]), designs=designs, kind=kind,
                   axes=axes)

    @classmethod
    def for_settings(cls, poses: Array, settings: ControllerSettings, kind: str = "path",
                     axes: tuple[Array, Array] | None = None) -> PoseTable:
        """Table with the nominal linearization (``fmu_build.model.plant``) at each pose."""
        from pycontroller.linear_model import plant_model

        return cls.build(poses, lambda q: Design.build(plant_model(q), settings), kind, axes)

    def nearest(self, q: Array, hint: int = -1) -> int:
        """Index of the pose nearest to ``q`` (2,) [rad] (Euclidean in joint space; the
        first of equally near ones). A loop over Python floats: a few poses cost less than
        one numpy call each step. ``hint``: a likely answer (the last one); when ``q`` lies
        within half the distance from that pose to its nearest neighbour, no other pose can
        be as near (triangle inequality) and the loop is skipped."""
        q1, q2 = float(q[0]), float(q[1])
        if 0 <= hint < len(self._pose_list):
            p1, p2 = self._pose_list[hint]
            d1, d2 = p1 - q1, p2 - q2
            if d1 * d1 + d2 * d2 < self._half_gap2[hint]:
                return hint
        best, best_d = 0, math.inf
        for i, (p1, p2) in enumerate(self._pose_list):
            d1, d2 = p1 - q1, p2 - q2
            d = d1 * d1 + d2 * d2
            if d < best_d:
                best, best_d = i, d
        return best

    @functools.cached_property
    def _pose_list(self) -> list[tuple[float, float]]:
        return [(float(a), float(b)) for a, b in self.poses]

    @functools.cached_property
    def _half_gap2(self) -> list[float]:
        """Per pose, the square of half the distance to its nearest other pose [rad^2]
        (0 for a single pose: the hint is then never taken, nor needed)."""
        P = self.poses
        if P.shape[0] < 2:
            return [0.0]
        d2 = ((P[:, None, :] - P[None, :, :]) ** 2).sum(axis=2)
        np.fill_diagonal(d2, np.inf)
        return [float(v) for v in 0.25 * d2.min(axis=1)]

    def weights(self, q: Array) -> tuple[Array, Array]:
        """Blending indices and weights (non-negative, summing to 1) at ``q`` (2,) [rad]."""
        q = np.asarray(q, dtype=float)
        P = self.poses
        if P.shape[0] == 1:
            return np.array([0]), np.array([1.0])
        if self.kind == "grid":
            assert self.axes is not None
            idx, wts = [], []
            parts = []
            for ax, v in zip(self.axes, q, strict=True):
                if ax.size == 1:
                    parts.append(((0, 0), (1.0, 0.0)))
                    continue
                i = int(np.clip(np.searchsorted(ax, v) - 1, 0, ax.size - 2))
                t = float(np.clip((v - ax[i]) / (ax[i + 1] - ax[i]), 0.0, 1.0))
                parts.append(((i, i + 1), (1.0 - t, t)))
            n2 = self.axes[1].size
            for a, wa in zip(*parts[0], strict=True):
                for b, wb in zip(*parts[1], strict=True):
                    idx.append(a * n2 + b)
                    wts.append(wa * wb)
            return np.array(idx), np.array(wts)
        P0, d, inv_len2 = self._segments
        r1 = q[0] - P0[:, 0]
        r2 = q[1] - P0[:, 1]
        t = np.clip((r1 * d[:, 0] + r2 * d[:, 1]) * inv_len2, 0.0, 1.0)
        e1 = r1 - t * d[:, 0]
        e2 = r2 - t * d[:, 1]
        j = int(np.argmin(e1 * e1 + e2 * e2))
        return np.array([j, j + 1]), np.array([1.0 - t[j], t[j]])

    @functools.cached_property
    def fused(self) -> tuple[Array, Array]:
        """The observer's fused steady-state step matrices of each design, with and without
        the predict (:func:`~pycontroller.observer.fused_step_matrix`): (P, na + p, na + m + p)
        each."""
        C = self.designs[0].model.C
        W = np.stack([fused_step_matrix(A, B, C, K) for A, B, K in zip(self.A, self.B, self.K,
                                                                        strict=True)])
        W0 = np.stack([fused_step_matrix(A, B, C, K, predict=False)
                       for A, B, K in zip(self.A, self.B, self.K, strict=True)])
        return W, W0

    @functools.cached_property
    def _segments(self) -> tuple[Array, Array, Array]:
        """Path segments: start points (P-1, 2), directions (P-1, 2), 1/length^2 (P-1,)."""
        P = self.poses
        d = P[1:] - P[:-1]
        return P[:-1].copy(), d, 1.0 / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)

    def blend(self, q: Array) -> tuple[Array, Array, Array]:
        """Blended ``(A, B, K)`` at ``q`` (2,) [rad]: (na, na), (na, m), (na, p)."""
        idx, w = self.weights(q)
        return _wsum(self.A, idx, w), _wsum(self.B, idx, w), _wsum(self.K, idx, w)

    def along(self, q_path: Array) -> tuple[Array, Array]:
        """Blended ``A, B`` at each row of ``q_path`` (N, 2): (N, na, na), (N, na, m)."""
        q_path = np.asarray(q_path, dtype=float).reshape(-1, 2)
        na, m = self.B.shape[1], self.B.shape[2]
        A = np.empty((q_path.shape[0], na, na))
        B = np.empty((q_path.shape[0], na, m))
        for r, q in enumerate(q_path):
            idx, w = self.weights(q)
            A[r] = _wsum(self.A, idx, w)
            B[r] = _wsum(self.B, idx, w)
        return A, B


def quasi_static_outputs(linear: LinearModel, qdd: Array) -> Array:
    """Outputs ``y - y_e`` (p,) of the quasi-static deformation for joint accelerations
    ``qdd`` (2,) [rad/s^2] at the model's pose: the elastic coordinates ``u`` and torques
    that give ``udd = 0``, ``qdd`` at rest (``0 = F_acc,u u + G_acc tau`` on the elastic rows,
    ``qdd`` on the rigid ones; velocities and damping neglected). The gauge entries are
    rotations [rad]; the q entries are 0. Needs the model's state layout."""
    lay = linear.layout
    if lay is None:
        raise ValueError("the quasi-static outputs need a linear model with a state layout")
    zd, u = lay.zd, lay.u                   # acceleration rows, elastic position columns
    M = np.hstack([linear.F[zd, u], linear.G[zd]])
    rhs = np.zeros(lay.n_z)
    rhs[lay.qd] = qdd                       # rows of the crank accelerations in zdd
    sol = np.linalg.solve(M, rhs)
    x = np.zeros(lay.n_x)
    x[u] = sol[:lay.n_u]
    return linear.H @ x


def _wsum(stack: Array, idx: Array, w: Array) -> Array:
    """``sum_i w[i] stack[idx[i]]`` (a few terms; plain numpy is fastest at this size)."""
    out = w[0] * stack[idx[0]]
    for i in range(1, len(idx)):
        if w[i] != 0.0:
            out += w[i] * stack[idx[i]]
    return out


class ModelScheduler:
    """Makes a :class:`Controller`'s models follow the pose (see the module docstring).

    Usage (a co-simulation master; ``cosim.master`` calls exactly these two)::

        sched = ModelScheduler(table, "ltv", "estimate", q_ref=q_D)   # q_D: (N, 2) [rad]
        sched.prepare(ctrl)
        for k in range(N):
            d = sched.select(k, k * Ts, ctrl.q_hat, q_D[k])
            if d is not None:
                ctrl.use_design(d)
            tau, info = ctrl.step(...)

    Args:
        table: the designs.
        mode: one of :data:`MODES`.
        source: ``"estimate"`` or ``"reference"``: the pose that selects (nearest) or blends
            (interpolated) the model, and the observer's model in ``"ltv"`` mode.
        q_ref: (N, 2) reference poses per step [rad] (needed for ``"ltv"``); rows past the
            end repeat the last one.
        periodic: the reference repeats with period N (step k uses row k mod N; the horizon
            wraps around), e.g. for the benchmark's back-and-forth moves.
        qdd_ref: (N, 2) reference joint accelerations [rad/s^2]; with it the references of
            u1 and u18 become the quasi-static strain of the reference motion at the pose
            (:func:`quasi_static_outputs`, nearest design to ``q_ref``) instead of 0: the
            deformation feedforward (goes beyond the paper; measured in docs/scheduling.md).
        observer_blend: in the ``"interpolated"`` and ``"ltv"`` modes, blend the observer's
            ``A, B, K`` too (True) or give the observer the consistent triple of the nearest
            design (False, default). Measured on the FMU with a 1e-6 rad measurement std
            (docs/scheduling.md): blended observer matrices raise k2 of the joint test from
            0.10 to 0.29-0.47 mrad and the straight line's end-effector error from 0.571 to
            0.655 mm; an elementwise blend of two ZOH matrices is not the model of any pose,
            and the high-gain observer is sensitive to that.
    """

    def __init__(self, table: PoseTable, mode: str = "ltv", source: str = "estimate",
                 q_ref: Array | None = None, periodic: bool = False,
                 observer_blend: bool = False, qdd_ref: Array | None = None) -> None:
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if source not in SOURCES:
            raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
        if mode == "ltv" and q_ref is None:
            raise ValueError("the 'ltv' mode needs the reference poses q_ref")
        self.table = table
        self.mode = mode
        self.source = source
        self.q_ref = None if q_ref is None else np.asarray(q_ref, dtype=float).reshape(-1, 2)
        self.poses = table.poses
        self.current = -1
        self.swaps = 0
        self._ctrl: Controller | None = None
        self.periodic = bool(periodic)
        if qdd_ref is not None and q_ref is None:
            raise ValueError("the deformation feedforward (qdd_ref) needs q_ref")
        self.qdd_ref = None if qdd_ref is None else np.asarray(qdd_ref, float).reshape(-1, 2)
        self._ff: Array | None = None
        self.observer_blend = bool(observer_blend)
        self._laws: list[Law] = []
        self._fused: tuple[Array, Array] | None = None

    def prepare(self, ctrl: Controller) -> None:
        """Bind to ``ctrl`` and precompute what the mode needs before the run: the condensed
        law of each design (``"nearest"``, ``"interpolated"``), or the condensed LTV law of
        every step along the reference (``"ltv"``: ~0.3 ms per step at Hp = 10, ~1 ms at
        Hp = 20)."""
        self._ctrl = ctrl
        self.current = -1
        self.swaps = 0
        mpc = ctrl.mpc
        if self.qdd_ref is not None:
            assert self.q_ref is not None
            L = ctrl.settings.mpc.Hp + 1
            N = self.q_ref.shape[0]
            p = ctrl.observer.model.C.shape[0]
            ff = np.zeros((N + L, ctrl.mpc.nz))  # end-effector columns (if any) stay 0
            for k in range(N):
                lin = self.table.designs[self.table.nearest(self.q_ref[k])].linear
                ff[k, :p] = quasi_static_outputs(lin,
                                                 self.qdd_ref[min(k, len(self.qdd_ref) - 1)])
            layout = self.table.designs[0].linear.layout
            assert layout is not None
            ff[:, output_slices(layout)[1]] = 0.0  # only the gauge channels get a feedforward
            ff[N:] = ff[:L] if self.periodic else ff[N - 1]
            self._ff = ff
        if not ctrl.settings.observer_time_varying:
            self._fused = self.table.fused
        if self.mode in ("nearest", "interpolated"):
            self._laws = [mpc.prepare(d.model).law for d in self.table.designs]
        else:
            assert self.q_ref is not None
            Hp = ctrl.settings.mpc.Hp
            N = self.q_ref.shape[0]
            if self.periodic:
                q = np.vstack([self.q_ref, self.q_ref[:Hp]])
            else:
                q = np.vstack([self.q_ref, np.repeat(self.q_ref[-1:], Hp, axis=0)])
            A_ref, B_ref = self.table.along(q)
            self._laws = [mpc.law_for(A_ref[j:j + Hp], B_ref[j:j + Hp]) for j in range(N)]

    def _fused_at(self, i: int) -> tuple[Array, Array] | None:
        f = self._fused
        return None if f is None else (f[0][i], f[1][i])

    def select(self, k: int, t: float, q_hat: Array, q_ref: Array) -> Design | None:
        """Update the bound controller for step ``k`` (time ``t`` [s]). Always returns None
        (the models are installed here, in the controller's frame); the return value is the
        ``cosim`` schedule protocol's design to ``use_design``.

        Args:
            q_hat: (2,) estimated pose [rad]. q_ref: (2,) set-point pose q_D(k) [rad].
        """
        ctrl = self._ctrl
        if ctrl is None:
            raise RuntimeError("call prepare(ctrl) first")
        q = q_hat if self.source == "estimate" else q_ref
        if self._ff is not None:
            N = self._ff.shape[0] - ctrl.settings.mpc.Hp - 1
            j = int(k) % N if self.periodic else min(max(int(k), 0), N - 1)
            ctrl.set_reference_offset(self._ff[j:j + ctrl.settings.mpc.Hp + 1])
        if self.mode == "nearest":
            i = self.table.nearest(q, self.current)
            if i == self.current:
                return None
            t_ = self.table
            # same result as use_design(designs[i]) (frame invariance), ~2 µs instead of
            # ~50 µs: osqp gets the new P values only on the next step that calls it
            ctrl.set_observer_model(t_.A[i], t_.B[i], t_.K[i], self._fused_at(i))
            ctrl.mpc.set_law(self._laws[i])
            self.current = i
            self.swaps += 1
            return None
        t_ = self.table
        if self.mode == "interpolated" or self.observer_blend:
            idx, w = t_.weights(q)
        if self.observer_blend:
            ctrl.set_observer_model(_wsum(t_.A, idx, w), _wsum(t_.B, idx, w),
                                    _wsum(t_.K, idx, w))
        else:
            i = int(idx[int(np.argmax(w))]) if self.mode == "interpolated" else t_.nearest(q)
            if i != self.current:
                ctrl.set_observer_model(t_.A[i], t_.B[i], t_.K[i], self._fused_at(i))
                self.current = i
        if self.mode == "interpolated":
            ctrl.mpc.set_law(blend_laws([self._laws[i] for i in idx], w))
        else:
            N = len(self._laws)
            j = int(k) % N if self.periodic else min(max(int(k), 0), N - 1)
            ctrl.mpc.set_law(self._laws[j])
        self.swaps += 1
        return None
