"""Closed loop of the controller on a discrete *linear* plant (no FMU): tests and benchmark.

The plant is stepped exactly like a co-simulation master would step the FMU: read ``y(k)``,
call :meth:`Controller.step`, apply the torque (plus optional disturbance / noise the controller
does not know about) over ``[k, k+1]``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fmu_build.model.layout import DEFAULT_LAYOUT, StateLayout
from pycontroller.controller import Controller
from pycontroller.linear_model import Array, output_slices
from pycontroller.model_bank import ModelBank
from pycontroller.prediction import DiscreteModel


@dataclass
class LoopRecord:
    """Recorded signals, one row per step ``k = 0..N-1``.

    Attributes:
        y: (N, p) measured outputs (absolute). setpoint: (N, nz) s(k) (nz = p, or p + 2 with
            the end effector controlled). tau: (N, m) torques.
        x: (N, n) true plant state (absolute). x_hat: (N, nx) estimate x(k|k) of the
            continuous model's states (``nx = plant.n_model_states``: without the held
            torques of a delayed plant or design).
        status: (N,) MPC status strings. t_step: (N,) controller compute time per step [s].
    """

    y: Array
    setpoint: Array
    tau: Array
    x: Array
    x_hat: Array
    status: list[str]
    t_step: Array


def joint_ramp_setpoint(y_e: Array, dq: Array, T_move: float, Ts: float = 1.0e-3,
                        layout: StateLayout = DEFAULT_LAYOUT) -> Callable[[int], Array]:
    """Set-point ``s(k) = [0, 0, q_e + dq min(kTs/T_move, 1)]`` (the joint-space test):
    gauges at zero, crank angles ramping by ``dq`` (2,) [rad] in ``T_move`` [s]."""
    gauges, q = output_slices(layout)
    base = np.array(y_e, dtype=float)
    base[gauges] = 0.0
    dq = np.asarray(dq, dtype=float)

    def s(k: int) -> Array:
        out = base.copy()
        out[q] += dq * min(k * Ts / T_move, 1.0)
        return out

    return s


def run_linear_loop(ctrl: Controller, plant: DiscreteModel, setpoint: Callable[[int], Array],
                    n_steps: int, x0: Array | None = None,
                    input_disturbance: Array | None = None, torque_noise_std: float = 0.0,
                    measurement_noise_std: Array | None = None, seed: int = 0,
                    window: int | None = None, bank: ModelBank | None = None) -> LoopRecord:
    """Run ``n_steps`` steps of ``ctrl`` on ``plant`` (deviation model around ``plant.x_e``).

    Args:
        setpoint: ``k -> s(k)`` (nz,) absolute.
        x0: (n,) initial absolute plant state (default ``plant.x_e``).
        input_disturbance: (m,) constant torque added to the applied torque [N m] (unknown to
            the controller, which is told the torque it commanded).
        torque_noise_std: std of white torque noise per sample [N m].
        measurement_noise_std: (p,) std of white noise on y [rad].
        window: number of set-point rows passed (default ``Hp + 1``).
        bank: a model bank, stepped with the controller (:meth:`ModelBank.control_step`).
    """
    rng = np.random.default_rng(seed)
    n, m, p = plant.n_states, plant.n_inputs, plant.n_outputs
    nx = plant.n_model_states
    x = np.array(plant.x_e if x0 is None else x0, dtype=float)
    d = np.zeros(m) if input_disturbance is None else np.asarray(input_disturbance, float)
    L = (ctrl.settings.mpc.Hp + 1) if window is None else window
    tau_prev: Array | None = None
    future = [setpoint(i) for i in range(L)]
    nz = np.asarray(future[0]).shape[0]   # p, or p + 2 with the end effector controlled
    rec = LoopRecord(np.empty((n_steps, p)), np.empty((n_steps, nz)), np.empty((n_steps, m)),
                     np.empty((n_steps, n)), np.empty((n_steps, nx)), [], np.empty(n_steps))
    for k in range(n_steps):
        y = plant.y_e + plant.C @ (x - plant.x_e)
        if measurement_noise_std is not None:
            y = y + rng.standard_normal(p) * measurement_noise_std
        win = np.array(future)
        tau, info = (ctrl.step(y, win, tau_prev) if bank is None
                     else bank.control_step(ctrl, k, y, win, tau_prev))
        rec.y[k], rec.setpoint[k], rec.tau[k], rec.x[k] = y, future[0], tau, x
        rec.x_hat[k] = ctrl.x_hat[:nx]
        rec.status.append(info.status)
        rec.t_step[k] = info.t_total
        w = tau + d + torque_noise_std * rng.standard_normal(m)
        x = plant.x_e + plant.A @ (x - plant.x_e) + plant.B @ (w - plant.tau_e)
        tau_prev = tau
        future.pop(0)
        future.append(setpoint(k + L))
    return rec
