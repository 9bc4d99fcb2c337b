"""A bank of design models that identifies online which one the plant behaves like.

The operational-space MPC is sensitive to the plant's elastic frequencies: its frozen loop
is stable only for a plant from about E x 1 to E x 1.1 of its design model's (unstable at
E x 0.95), while the same controller designed on the plant's own model is stable. The bank runs one
steady-state Kalman predictor per design (the same observer the controller uses, on models
whose E is scaled in steps), all fed with the measured outputs and the applied torques, and
scores each by its recent one-step prediction error: an exponentially forgotten mean of the
weighted squared innovations,

    J_j(k) = lam J_j(k-1) + (1 - lam) sum_i (e_j,i(k) / sigma_i)^2,   lam = exp(-Ts / T_mem)

(e_j: (p,) innovation y(k) - y_hat_j(k|k-1) [rad]; sigma_i: the observer's measurement-noise
std; the plain mean of the first updates until ``lam`` is reached: lam(k) = min(lam,
1 - 1/k)). The controller keeps its design until the best-scoring one predicts better by the
factor ``switch_ratio`` (J_active > switch_ratio J_best), at the earliest after the warm-up
time. Then the controller takes that design and that predictor's estimate
(:meth:`ModelBank.hand_over`), so it continues from the estimate the new model produced, not
the old model's.

All K predictors are stepped by one batched product (``(K, na + p, na + m + p)`` fused
matrices, :func:`pycontroller.observer.fused_step_matrix`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from pycontroller.controller import Controller, Design, StepInfo
from pycontroller.linear_model import Array
from pycontroller.observer import fused_step_matrix


class ModelBank:
    """K designs with the same state layout, scored online by their prediction errors.

    Args:
        designs: the K designs (same augmented dimension, inputs and outputs).
        active: index of the design the controller starts with.
        Ts: control period [s].
        memory: forgetting time ``T_mem`` of the scores [s] (> 0).
        switch_ratio: a switch needs ``J_active > switch_ratio * J_best`` (> 1: hysteresis).
        measurement_std: (p,) output weights ``sigma`` [rad] (> 0).
        x0: (n,) initial absolute plant-state estimate of every predictor, or only the
            continuous model's states (default: each design's linearization state);
            disturbances start at zero.
        warmup: no switch before this time [s] (default ``memory``).

    Raises:
        ValueError: no designs, designs of different shapes, or a bad number.
    """

    def __init__(self, designs: Sequence[Design], active: int, Ts: float, memory: float,
                 switch_ratio: float, measurement_std: Sequence[float],
                 x0: Array | None = None, warmup: float | None = None) -> None:
        if not designs:
            raise ValueError("a model bank needs at least one design")
        models = [d.model for d in designs]
        na, m, p = models[0].n_aug, models[0].B.shape[1], models[0].C.shape[0]
        for mod in models:
            if (mod.n_aug, mod.B.shape[1], mod.C.shape[0]) != (na, m, p):
                raise ValueError("the bank's designs must share the augmented state, input and "
                                 "output dimensions")
        if not 0 <= active < len(designs):
            raise ValueError(f"active design {active} is not one of the {len(designs)}")
        for name, v in (("Ts", Ts), ("memory", memory)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v}")
        if not (math.isfinite(switch_ratio) and switch_ratio >= 1.0):
            raise ValueError(f"switch_ratio must be finite and >= 1, got {switch_ratio}")
        std = np.asarray(measurement_std, dtype=float)
        if std.shape != (p,) or not np.all(np.isfinite(std) & (std > 0)):
            raise ValueError(f"measurement_std must be {p} finite values > 0, got {std}")
        self.designs = tuple(designs)
        self.active = int(active)
        self.switch_ratio = float(switch_ratio)
        self.switches: list[tuple[int, int]] = []     # (step, new active index)
        self._lam = math.exp(-Ts / memory)
        wu = memory if warmup is None else warmup
        if not (math.isfinite(wu) and wu >= 0):
            raise ValueError(f"warmup must be finite and >= 0, got {wu}")
        self._warmup = math.ceil(wu / Ts - 1e-9)  # updates before the first switch
        self._w = 1.0 / std ** 2
        self._na, self._m = na, m
        K = len(designs)
        self._W = np.stack([fused_step_matrix(mod.A, mod.B, mod.C, d.gain[0])
                            for mod, d in zip(models, designs, strict=True)])
        self._W0 = np.stack([fused_step_matrix(mod.A, mod.B, mod.C, d.gain[0], predict=False)
                             for mod, d in zip(models, designs, strict=True)])
        self._x_e = np.stack([mod.base.x_e for mod in models])       # (K, n)
        self._tau_e = np.stack([mod.base.tau_e for mod in models])   # (K, m)
        self._y_e = np.stack([mod.base.y_e for mod in models])       # (K, p)
        self._xi = np.zeros((K, na + m + p, 1))    # [x(k-1|k-1); u(k-1); z(k)] per design
        self._out = np.zeros((K, na + p, 1))       # [x(k|k); innovation] per design
        self.scores = np.zeros(K)
        self._steps = 0
        n = models[0].n_plant
        if x0 is not None:
            x0 = np.asarray(x0, dtype=float)
            if x0.shape != (n,):  # the continuous model's states only: held torques at tau_e
                n = models[0].base.n_model_states
            self._xi[:, :n, 0] = x0[None, :] - self._x_e[:, :n]

    @property
    def size(self) -> int:
        """Number of designs K."""
        return len(self.designs)

    @property
    def innovations(self) -> Array:
        """(K, p) innovations of the last update [rad] (a view)."""
        return self._out[:, self._na:, 0]

    def estimate(self, j: int) -> Array:
        """(na,) deviation estimate x(k|k) of design ``j`` after the last update (a copy)."""
        return self._xi[j, :self._na, 0].copy()

    def update(self, y: Array, tau_prev: Array | None) -> None:
        """Step every predictor with the applied torque ``tau_prev`` (m,) [N m] of the last
        period and the measured outputs ``y`` (p,) [rad], and update the scores. The first
        update, or ``tau_prev=None``, skips the predict (like the controller's observer)."""
        na, m = self._na, self._m
        xi = self._xi
        xi[:, na + m:, 0] = np.asarray(y, dtype=float)[None, :] - self._y_e
        if self._steps > 0 and tau_prev is not None:
            xi[:, na:na + m, 0] = np.asarray(tau_prev, dtype=float)[None, :] - self._tau_e
            np.matmul(self._W, xi, out=self._out)
        else:
            np.matmul(self._W0, xi, out=self._out)
        xi[:, :na, 0] = self._out[:, :na, 0]
        e = self._out[:, na:, 0]
        # the exponentially weighted mean; until one forgetting time has passed, the plain
        # mean of the updates so far (the weight of the first ones is not diluted by zeros)
        lam = min(self._lam, 1.0 - 1.0 / (self._steps + 1))
        self.scores *= lam
        self.scores += (1.0 - lam) * ((e * e) @ self._w)
        self._steps += 1

    def proposal(self) -> int | None:
        """The design to switch to now (its score beats the active one's by the switch
        ratio), or None; None as well during the warm-up (``warmup / Ts`` updates): a decision
        on a few samples would be locked in by the hysteresis."""
        if self._steps < self._warmup:
            return None
        b = int(np.argmin(self.scores))
        if b != self.active and self.scores[self.active] > self.switch_ratio * self.scores[b]:
            return b
        return None

    def control_step(self, ctrl: Controller, step: int, y: Array, reference: Array,
                     tau_prev: Array | None) -> tuple[Array, StepInfo]:
        """One control period with the bank, in place of ``ctrl.step(y, reference,
        tau_prev)``: first the controller takes the design :meth:`proposal` names, if any
        (from the scores and estimates up to the last period, so the estimate handed over is
        ``x(k-1|k-1)``), then it steps, then every predictor is updated with the same ``y``
        (p,) [rad] and ``tau_prev`` (m,) [N m]. Returns the controller's ``(tau, info)``;
        :attr:`active` is the design it used."""
        j = self.proposal()
        if j is not None:
            self.hand_over(ctrl, j, step)
        out = ctrl.step(y, reference, tau_prev)
        self.update(y, tau_prev)
        return out

    def prepare(self, ctrl: Controller) -> None:
        """Form the QP data of every design for ``ctrl``'s MPC now (about 0.5 ms each at
        Hp = 30), so that a switch during the run only installs them and the observer's
        matrices (0.2-0.5 ms measured) instead of also forming them (about 1 ms more)."""
        self.designs = tuple(replace(d, mpc_prepared=ctrl.mpc.prepare(d.model))
                             for d in self.designs)

    def hand_over(self, ctrl: Controller, j: int, step: int = -1) -> None:
        """Make design ``j`` the controller's: its prediction and observer model, and its
        predictor's estimate (plant state and disturbances) as the controller's estimate."""
        ctrl.use_design(self.designs[j])
        ctrl.observer.set_estimate(self.estimate(j))
        self.active = int(j)
        self.switches.append((int(step), int(j)))
