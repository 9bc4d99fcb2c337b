"""Latency benchmark of one control step (observer update + MPC solve), ``make bench``.

A realistic closed loop on the linearized plant (no FMU): the joint-space test's moves
(q1 +45 deg, q2 +30 deg in 0.5 s, hold 0.5 s, then back), repeated, with
encoder/strain-gauge noise (1e-5 rad), torque bounds |tau| <= 1.5 N m and increment bounds
|dtau| <= 0.2 N m per sample (active in about half of the steps). Three runs: nominal; with the
paper's torque noise of PSD 1e-4 (sigma 0.316 N m per sample, constraints active nearly every
step); nominal with osqp forced on every step (no unconstrained shortcut). Prints the median and
99.9th percentile of the compute time per step (wall clock and thread CPU time) and the
deadline misses at 1 kHz (steps whose compute time exceeds Ts). Two more runs with the
models following the pose: nearest design along the path, and LTV prediction.

Run: ``python -m pycontroller.bench [--steps 10000] [--Hp 20] [--Hc 10]``.
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import time
from dataclasses import dataclass, replace

import numpy as np

from fmu_build.model.layout import DEFAULT_LAYOUT, StateLayout
from pycontroller.controller import Controller, ControllerSettings
from pycontroller.linear_model import Array, LinearModel, output_slices
from pycontroller.mpc_settings import MpcSettings
from pycontroller.prediction import discretize

TARGET_P999 = 0.5e-3
"""Target for the 99.9th percentile [s] with Hp = 20, Hc = 10."""


@dataclass(frozen=True)
class BenchResult:
    """Latency figures [s] and counts of one benchmark run."""

    label: str
    steps: int
    cpu_median: float
    cpu_p999: float
    median: float
    p99: float
    p999: float
    worst: float
    misses: int
    qp_steps: int
    fallbacks: int
    k1: float


def back_and_forth(y_e: Array, Ts: float = 1.0e-3, layout: StateLayout = DEFAULT_LAYOUT):
    """Set-point: ramp +(45, 30) deg in 0.5 s, hold 0.5 s, ramp back, hold, repeat."""
    dq = np.deg2rad([45.0, 30.0])
    base = np.array(y_e, dtype=float)
    q = output_slices(layout)[1]

    def s(k: int) -> Array:
        t = (k * Ts) % 2.0
        if t < 0.5:
            a = t / 0.5
        elif t < 1.0:
            a = 1.0
        elif t < 1.5:
            a = 1.0 - (t - 1.0) / 0.5
        else:
            a = 0.0
        out = base.copy()
        out[q] += a * dq
        return out

    return s


class _StepStats:
    """Per-step figures of one benchmark loop: latency, CPU time, osqp use, fallbacks, k1."""

    def __init__(self, steps: int) -> None:
        self.lat = np.empty(steps)
        self.cpu = np.empty(steps)
        self.qp = 0
        self.fb = 0
        self.k1 = 0.0

    def record(self, k: int, lat: float, cpu: float, info, joint_error: float) -> None:  # noqa: ANN001
        """Store step ``k``: wall and CPU time [s], the controller's StepInfo, ||q_D - q|| [rad]."""
        self.lat[k] = lat
        self.cpu[k] = cpu
        if info.status != "unconstrained":
            self.qp += 1
        if not info.ok:
            self.fb += 1
        self.k1 = max(self.k1, joint_error)

    def result(self, label: str, Ts: float) -> BenchResult:
        """The figures as a :class:`BenchResult` (deadline misses counted against ``Ts``)."""
        lat, cpu = self.lat, self.cpu
        return BenchResult(label, lat.size, float(np.median(cpu)), float(np.percentile(cpu, 99.9)),
                           float(np.median(lat)), float(np.percentile(lat, 99.0)),
                           float(np.percentile(lat, 99.9)), float(lat.max()),
                           int(np.sum(lat > Ts)), self.qp, self.fb, self.k1)


def run(linear: LinearModel, settings: ControllerSettings, steps: int, label: str,
        force_qp: bool = False, torque_psd: float = 0.0, seed: int = 0,
        disable_gc: bool = True) -> BenchResult:
    """Closed loop of ``steps`` steps; the timed span is ``Controller.step`` only.

    ``torque_psd``: torque-noise PSD [N^2 m^2 s] (variance PSD / Ts per sample).
    """
    plant = discretize(linear, settings.Ts)
    layout = linear.layout if linear.layout is not None else DEFAULT_LAYOUT
    q_x, q_y = layout.q, output_slices(layout)[1]
    if force_qp:  # (no polishing: most of these QPs have no active constraint to polish)
        settings = replace(settings, mpc=replace(settings.mpc, unconstrained_shortcut=False,
                                                 polishing=False))
    ctrl = Controller(linear, settings)
    rng = np.random.default_rng(seed)
    sp = back_and_forth(plant.y_e, settings.Ts, layout)
    L = settings.mpc.Hp + 1
    table = np.array([sp(k) for k in range(steps + L)])
    x = plant.x_e.copy()
    A, B, C = plant.A, plant.B, plant.C
    torque_std = np.sqrt(torque_psd / settings.Ts)
    meas_std = np.array(settings.noise.measurement_std)
    stats = _StepStats(steps)
    tau_prev = None
    if disable_gc:
        gc.collect()
        gc.disable()
    try:
        for k in range(steps):
            y = plant.y_e + C @ (x - plant.x_e) + meas_std * rng.standard_normal(meas_std.size)
            win = table[k:k + L]
            c0 = time.thread_time()
            t0 = time.perf_counter()
            tau, info = ctrl.step(y, win, tau_prev)
            stats.record(k, time.perf_counter() - t0, time.thread_time() - c0, info,
                         float(np.linalg.norm(x[q_x] - win[0, q_y])))
            w = tau + torque_std * rng.standard_normal(2)
            x = plant.x_e + A @ (x - plant.x_e) + B @ w
            tau_prev = tau
    finally:
        if disable_gc:
            gc.enable()
    return stats.result(label, settings.Ts)


def run_scheduled(settings: ControllerSettings, steps: int, label: str, mode: str,
                  step_deg: float = 5.0, seed: int = 0, disable_gc: bool = True) -> BenchResult:
    """The same loop with the models following the pose (``pycontroller.scheduling``).

    Designs every ``step_deg`` along the back-and-forth path; ``mode`` as in
    :class:`~pycontroller.scheduling.ModelScheduler` (selection by the estimated pose). The
    plant is piecewise linear: at each step it uses the design model nearest to its true pose.
    The timed span is the schedule's ``select`` (plus ``use_design`` on a swap) and
    ``Controller.step``.
    """
    from pycontroller.linear_model import plant_model
    from pycontroller.scheduling import ModelScheduler, PoseTable

    home = plant_model()
    assert home.layout is not None
    q_x, q_y = home.layout.q, output_slices(home.layout)[1]
    sp = back_and_forth(home.y_e, settings.Ts, home.layout)
    period = int(round(2.0 / settings.Ts))
    L = settings.mpc.Hp + 1
    table_sp = np.array([sp(k) for k in range(steps + L)])
    q_path = table_sp[:period, q_y]
    n = max(1, int(np.ceil(np.degrees(np.abs(q_path[period // 4] - q_path[0]).max())
                           / step_deg)))
    poses = q_path[0][None, :] + np.linspace(0.0, 1.0, n + 1)[:, None] * (
        np.deg2rad([45.0, 30.0])[None, :])
    table = PoseTable.for_settings(poses, settings)
    ctrl = Controller(table.designs[0], settings)
    sched = ModelScheduler(table, mode, "estimate", q_ref=q_path, periodic=True)
    sched.prepare(ctrl)
    base = table.designs[0].model.base
    n_x = base.n_states
    x = base.x_e.copy()
    rng = np.random.default_rng(seed)
    meas_std = np.array(settings.noise.measurement_std)
    stats = _StepStats(steps)
    tau_prev = None
    if disable_gc:
        gc.collect()
        gc.disable()
    try:
        for k in range(steps):
            y = base.C @ x + meas_std * rng.standard_normal(meas_std.size)
            win = table_sp[k:k + L]
            c0 = time.thread_time()
            t0 = time.perf_counter()
            new = sched.select(k, k * settings.Ts, ctrl.q_hat, win[0, q_y])
            if new is not None:
                ctrl.use_design(new)
            tau, info = ctrl.step(y, win, tau_prev)
            stats.record(k, time.perf_counter() - t0, time.thread_time() - c0, info,
                         float(np.linalg.norm(x[q_x] - win[0, q_y])))
            i = table.nearest(x[q_x])
            x = table.A[i][:n_x, :n_x] @ x + table.B[i][:n_x] @ tau
            tau_prev = tau
    finally:
        if disable_gc:
            gc.enable()
    return stats.result(label, settings.Ts)


def bench_settings(Hp: int = 20, Hc: int = 10) -> ControllerSettings:
    """Benchmark settings: Table IV weights, the horizons given, realistic bounds."""
    mpc = MpcSettings(Hp=Hp, Hc=Hc, tau_min=(-1.5, -1.5), tau_max=(1.5, 1.5),
                      dtau_min=(-0.2, -0.2), dtau_max=(0.2, 0.2))
    return ControllerSettings(mpc=mpc)


def format_result(r: BenchResult) -> str:
    """One line of figures in microseconds."""
    return (f"{r.label:<28s} median {r.median * 1e6:7.1f} us  p99 {r.p99 * 1e6:7.1f} us  "
            f"p99.9 {r.p999 * 1e6:7.1f} us  max {r.worst * 1e6:8.1f} us  "
            f"misses@1kHz {r.misses:4d}/{r.steps}  osqp steps {r.qp_steps:5d}  "
            f"fallbacks {r.fallbacks}")


def main(argv: list[str] | None = None) -> int:
    """Command line entry point; returns 0 (with ``--strict``: 1 if the wall-clock p99.9 of
    the nominal run misses the target)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10_000)
    ap.add_argument("--Hp", type=int, default=20)
    ap.add_argument("--Hc", type=int, default=10)
    ap.add_argument("--keep-gc", action="store_true",
                    help="leave Python's cyclic garbage collector on during the loop")
    ap.add_argument("--strict", action="store_true",
                    help="exit with status 1 if the p99.9 target is missed")
    args = ap.parse_args(argv)
    from pycontroller.linear_model import plant_model

    linear = plant_model()
    s = bench_settings(args.Hp, args.Hc)
    print(f"pycontroller bench: Hp={args.Hp} Hc={args.Hc} Ts=1 ms, {args.steps} steps, "
          f"linearized plant at home, joint-space moves back and forth, measurement noise, "
          f"|tau| <= 1.5 N m, |dtau| <= 0.2 N m; {platform.processor() or platform.machine()}, "
          f"python {platform.python_version()}, gc {'on' if args.keep_gc else 'off'}")
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())} "
          f"on {os.cpu_count()} CPUs (wall-clock tails include preemption by other processes)")
    gc_off = not args.keep_gc
    results = [
        run(linear, s, args.steps, "nominal", disable_gc=gc_off),
        run(linear, s, args.steps, "torque noise PSD 1e-4", torque_psd=1e-4,
            disable_gc=gc_off),
        run(linear, s, args.steps, "nominal, osqp every step", force_qp=True,
            disable_gc=gc_off),
        run_scheduled(s, args.steps, "scheduled: nearest (path 5)", "nearest",
                      disable_gc=gc_off),
        run_scheduled(s, args.steps, "scheduled: LTV (path 5)", "ltv", disable_gc=gc_off),
    ]
    print("wall clock per step (time.perf_counter):")
    for r in results:
        print("  " + format_result(r))
    print("CPU time per step (time.thread_time, excludes preemption):")
    for r in results:
        print(f"  {r.label:<28s} median {r.cpu_median * 1e6:7.1f} us  "
              f"p99.9 {r.cpu_p999 * 1e6:7.1f} us  k1 {r.k1 * 1e3:6.2f} mrad")
    ok = results[0].p999 <= TARGET_P999
    ok_cpu = results[0].cpu_p999 <= TARGET_P999
    print(f"target p99.9 <= {TARGET_P999 * 1e3:.1f} ms, nominal run: wall clock "
          f"{'met' if ok else 'NOT met'}, CPU time {'met' if ok_cpu else 'NOT met'}")
    for r in results[3:]:
        print(f"  {r.label}: CPU time p99.9 {r.cpu_p999 * 1e6:.0f} us "
              f"({'met' if r.cpu_p999 <= TARGET_P999 else 'NOT met'}), wall clock p99.9 "
              f"{r.p999 * 1e6:.0f} us")
    return 0 if ok or not args.strict else 1


if __name__ == "__main__":
    raise SystemExit(main())
