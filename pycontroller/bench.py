"""Latency benchmark of one control step (observer update + MPC solve), ``make bench``.

A realistic closed loop on the linearized plant (no FMU): the joint-space test's moves
(q1 +45 deg, q2 +30 deg in 0.5 s, hold 0.5 s, then back), repeated, with
encoder/strain-gauge noise (1e-5 rad), torque bounds |tau| <= 1.5 N m and increment bounds
|dtau| <= 0.2 N m per sample (active in about half of the steps). Runs: nominal (constrained
steps by the exact active-set method); the same loop with the constrained steps sent to osqp,
at the default and at tight tolerances; the paper's torque noise of PSD 1e-4 (sigma 0.316 N m
per sample, constraints active nearly every step); nominal with osqp forced on every step (no
unconstrained shortcut); nominal with the numpy implementation of the exact method (the
reference of the compiled one); and the models following the pose: nearest design along the
path, and LTV prediction. Prints the median and 99.9th percentile of the compute time per step
(thread CPU time, next to the bounds, and wall clock), the deadline misses at 1 kHz (steps
whose compute time exceeds Ts), the machine's load average, and on every constrained step the
deviation of the applied move from an independent exact solve of the same QP (qpOASES,
:mod:`pycontroller.qp_reference`).

With ``--preset NAME`` (a preset of :mod:`cosim.presets`, e.g. ``opspace``) the controller
is the preset's: its horizons, weights, observer tuning, torque bounds and design model, on
the same loop (the plant: the nominal linearization at home, measurement noise 1e-5 rad);
the end-effector set-points of a joint-space move are the design's linear map of the crank
set-points. Runs: nominal (against the bounds), torque noise PSD 1e-4, osqp for the
constrained steps.

Run: ``python -m pycontroller.bench [--steps 10000] [--Hp 20] [--Hc 10] [--preset NAME]``.
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from fmu_build.model.layout import DEFAULT_LAYOUT, StateLayout
from fmu_build.numerics import one_blas_thread
from pycontroller.controller import Controller, ControllerSettings
from pycontroller.linear_model import Array, LinearModel, output_slices
from pycontroller.model_bank import ModelBank
from pycontroller.mpc_settings import MpcSettings
from pycontroller.prediction import discretize
from pycontroller.qp_kernel import CFLAGS, compiler
from pycontroller.qp_reference import ReferenceQp

TARGET_MEDIAN = 25e-6
"""Bound on the median CPU time per step [s] at Hp = 20, Hc = 10 (fixed and nearest design)."""
TARGET_P999 = 150e-6
"""Bound on the 99.9th percentile of the CPU time per step [s] (same runs)."""
TARGET_DEVIATION = 1e-6
"""Bound on the deviation of a constrained step's move from the exact optimum [N m]."""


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
    solver_calls: int
    dev_max: float
    dev_p99: float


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

    def __init__(self, steps: int, reference: ReferenceQp | None = None) -> None:
        self.lat = np.empty(steps)
        self.cpu = np.empty(steps)
        self.qp = 0
        self.fb = 0
        self.k1 = 0.0
        self.reference = reference
        self.dev: list[float] = []

    def record(self, k: int, lat: float, cpu: float, info, joint_error: float) -> None:  # noqa: ANN001
        """Store step ``k``: wall and CPU time [s], the controller's StepInfo, ||q_D - q|| [rad]."""
        self.lat[k] = lat
        self.cpu[k] = cpu
        if info.status != "unconstrained":
            self.qp += 1
        if not info.ok:
            self.fb += 1
        self.k1 = max(self.k1, joint_error)

    def check(self, ctrl: Controller, tau: Array, info) -> None:  # noqa: ANN001
        """On a constrained step, the deviation [N m] of the applied torque ``tau`` from the
        one of an exact solve of the step's QP (untimed)."""
        if self.reference is None or info.status == "unconstrained" or not info.ok:
            return
        mpc = ctrl.mpc
        qp = mpc.hard_bound_qp()
        x_ref, _ = self.reference.solve(qp.P, qp.q, qp.A, qp.b)
        base = ctrl.observer.model.base
        tau_ref = base.tau_e + qp.w_prev_dev + mpc.clip_first_move(x_ref, qp.w_prev_dev)
        self.dev.append(float(np.abs(tau - tau_ref).max()))

    def result(self, label: str, Ts: float, solver_calls: int) -> BenchResult:
        """The figures as a :class:`BenchResult` (deadline misses counted against ``Ts``)."""
        lat, cpu = self.lat, self.cpu
        dev = np.array(self.dev) if self.dev else np.full(1, np.nan)
        return BenchResult(label, lat.size, float(np.median(cpu)), float(np.percentile(cpu, 99.9)),
                           float(np.median(lat)), float(np.percentile(lat, 99.0)),
                           float(np.percentile(lat, 99.9)), float(lat.max()),
                           int(np.sum(lat > Ts)), self.qp, self.fb, self.k1, solver_calls,
                           float(dev.max()), float(np.percentile(dev, 99.0)))


def end_effector_columns(plant, q_sp: Array, layout: StateLayout) -> Array:  # noqa: ANN001
    """(N, 2) end-effector set-points [m] of crank set-points ``q_sp`` (N, 2) [rad] on a
    joint-space move: the design's linear map ``C(q_e) + dC/dq (q_D - q_e)`` (the end
    effector's own reference, ``C_D = C(q_D)``, makes the second-order remainder of the
    co-simulation's map vanish)."""
    dx = np.zeros((q_sp.shape[0], plant.n_states))
    dx[:, layout.q] = q_sp - plant.x_e[layout.q]
    return plant.ee_e[None, :] + dx @ plant.C_ee.T


def run(linear: LinearModel, settings: ControllerSettings, steps: int, label: str,
        force_qp: bool = False, torque_psd: float = 0.0, seed: int = 0,
        disable_gc: bool = True, reference: ReferenceQp | None = None,
        numpy_exact: bool = False, design: LinearModel | None = None,
        meas_std: float | None = None,
        bank: Callable[[Controller], ModelBank] | None = None) -> BenchResult:
    """Closed loop of ``steps`` steps; the timed span is ``Controller.step`` only (with a
    model bank: :meth:`ModelBank.control_step`, the bank's work included).

    ``torque_psd``: torque-noise PSD [N^2 m^2 s] (variance PSD / Ts per sample).
    ``reference``: exact solver for the deviation of the constrained steps' moves.
    ``numpy_exact``: constrained steps by the numpy implementation of the exact method
    instead of the compiled one (the reference of the speed-up).
    ``design``: the controller's model (default ``linear``, the plant's).
    ``meas_std``: std of the simulated measurement noise [rad] (default the observer's).
    ``bank``: builds the model bank for the controller (stepped like a master steps it).
    """
    plant = discretize(linear, settings.Ts)
    layout = linear.layout if linear.layout is not None else DEFAULT_LAYOUT
    q_x, q_y = layout.q, output_slices(layout)[1]
    if force_qp:  # (no polishing: most of these QPs have no active constraint to polish)
        settings = replace(settings, mpc=replace(settings.mpc, unconstrained_shortcut=False,
                                                 polishing=False))
    ctrl = Controller(linear if design is None else design, settings)
    if numpy_exact:
        ctrl.mpc.use_numpy_exact()
    mb = bank(ctrl) if bank is not None else None
    rng = np.random.default_rng(seed)
    sp = back_and_forth(plant.y_e, settings.Ts, layout)
    L = settings.mpc.Hp + 1
    table = np.array([sp(k) for k in range(steps + L)])
    if settings.mpc.end_effector:
        table = np.hstack([table, end_effector_columns(plant, table[:, q_y], layout)])
    x = plant.x_e.copy()
    A, B, C = plant.A, plant.B, plant.C
    torque_std = np.sqrt(torque_psd / settings.Ts)
    meas_std = (np.array(settings.noise.measurement_std) if meas_std is None
                else np.full(plant.n_outputs, meas_std))
    stats = _StepStats(steps, reference)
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
            tau, info = (ctrl.step(y, win, tau_prev) if mb is None
                         else mb.control_step(ctrl, k, y, win, tau_prev))
            stats.record(k, time.perf_counter() - t0, time.thread_time() - c0, info,
                         float(np.linalg.norm(x[q_x] - win[0, q_y])))
            stats.check(ctrl, tau, info)
            w = tau + torque_std * rng.standard_normal(2)
            x = plant.x_e + A @ (x - plant.x_e) + B @ w
            tau_prev = tau
    finally:
        if disable_gc:
            gc.enable()
    return stats.result(label, settings.Ts, ctrl.mpc.solver_calls)


def run_scheduled(settings: ControllerSettings, steps: int, label: str, mode: str,
                  step_deg: float = 5.0, seed: int = 0, disable_gc: bool = True,
                  reference: ReferenceQp | None = None) -> BenchResult:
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
    stats = _StepStats(steps, reference)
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
            stats.check(ctrl, tau, info)
            i = table.nearest(x[q_x])
            x = table.A[i][:n_x, :n_x] @ x + table.B[i][:n_x] @ tau
            tau_prev = tau
    finally:
        if disable_gc:
            gc.enable()
    return stats.result(label, settings.Ts, ctrl.mpc.solver_calls)


def checked(fn, reference: ReferenceQp | None, *args, **kwargs) -> BenchResult:  # noqa: ANN001, ANN002, ANN003
    """``fn(*args, **kwargs)`` (:func:`run` or :func:`run_scheduled`) timed without the
    reference, then, if ``reference`` is given, the same seeded loop again untimed with the
    exact reference solve of every constrained step; the timed figures with the second run's
    deviations.

    The reference solve runs between two controller steps, so timing the same loop would
    charge the controller for the caches the reference evicts (measured: median 22 us against
    15 us, p99.9 206 us against 122-154 us). Both loops are deterministic (same seed, same
    arithmetic), so the second one meets the same constrained steps: a differing k1 or number
    of constrained steps raises.
    """
    fast = fn(*args, reference=None, **kwargs)
    if reference is None:
        return fast
    slow = fn(*args, reference=reference, **kwargs)
    if slow.k1 != fast.k1 or slow.qp_steps != fast.qp_steps:
        raise RuntimeError(f"{fast.label}: the checked loop differs from the timed one "
                           f"(k1 {slow.k1} vs {fast.k1}, constrained {slow.qp_steps} vs "
                           f"{fast.qp_steps})")
    return replace(fast, dev_max=slow.dev_max, dev_p99=slow.dev_p99)


def bench_settings(Hp: int = 20, Hc: int = 10) -> ControllerSettings:
    """Benchmark settings: Table IV weights, the horizons given, realistic bounds."""
    mpc = MpcSettings(Hp=Hp, Hc=Hc, tau_min=(-1.5, -1.5), tau_max=(1.5, 1.5),
                      dtau_min=(-0.2, -0.2), dtau_max=(0.2, 0.2))
    return ControllerSettings(mpc=mpc)


def with_solver(settings: ControllerSettings, tight: bool) -> ControllerSettings:
    """``settings`` with every constrained step sent to osqp; ``tight``: eps 1e-9, polishing,
    4000 iterations, instead of the defaults."""
    mpc = replace(settings.mpc, qp_method="solver")
    if tight:
        mpc = replace(mpc, eps_abs=1e-9, eps_rel=1e-9, polishing=True, max_iter=4000)
    return replace(settings, mpc=mpc)


def _us(x: float) -> str:
    return f"{x * 1e6:7.1f} us"


def format_result(r: BenchResult) -> str:
    """One line of wall-clock figures in microseconds."""
    return (f"{r.label:<34s} median {_us(r.median)}  p99 {_us(r.p99)}  "
            f"p99.9 {_us(r.p999)}  max {r.worst * 1e6:8.1f} us  "
            f"misses@1kHz {r.misses:4d}/{r.steps}")


def format_cpu(r: BenchResult, bounded: bool) -> str:
    """One line of CPU-time figures, with the bounds where they apply."""
    def fig(x: float, bound: float) -> str:
        if not bounded:
            return _us(x)
        return f"{_us(x)} (<= {bound * 1e6:.0f}: {'met' if x <= bound else 'NOT met'})"

    return (f"{r.label:<34s} median {fig(r.cpu_median, TARGET_MEDIAN)}  "
            f"p99.9 {fig(r.cpu_p999, TARGET_P999)}  k1 {r.k1 * 1e3:6.2f} mrad")


def format_qp(r: BenchResult) -> str:
    """Constrained steps, osqp calls, fallbacks and the deviation from the exact optimum."""
    dev = (f"worst {r.dev_max:.1e} N m (<= {TARGET_DEVIATION:.0e}: "
           f"{'met' if r.dev_max <= TARGET_DEVIATION else 'NOT met'}), p99 {r.dev_p99:.1e}"
           if np.isfinite(r.dev_max) else "no constrained step")
    return (f"{r.label:<34s} constrained {r.qp_steps:5d}  osqp calls {r.solver_calls:5d}  "
            f"fallbacks {r.fallbacks}  deviation from exact: {dev}")


def _load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


@one_blas_thread()
def main(argv: list[str] | None = None) -> int:
    """Command line entry point; returns 0 (with ``--strict``: 1 if a CPU-time bound of the
    nominal or nearest-design run, or the deviation bound, is missed)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10_000)
    ap.add_argument("--Hp", type=int, default=20)
    ap.add_argument("--Hc", type=int, default=10)
    ap.add_argument("--keep-gc", action="store_true",
                    help="leave Python's cyclic garbage collector on during the loop")
    ap.add_argument("--no-reference", action="store_true",
                    help="skip the exact reference solves of the constrained steps")
    ap.add_argument("--strict", action="store_true",
                    help="exit with status 1 if a bound is missed")
    ap.add_argument("--preset", default=None,
                    help="the controller of this preset of cosim.presets (e.g. opspace); "
                         "its horizons replace --Hp/--Hc")
    args = ap.parse_args(argv)
    if args.preset is not None:
        return main_preset(args)
    from pycontroller.linear_model import plant_model

    linear = plant_model()
    s = bench_settings(args.Hp, args.Hc)
    print(f"pycontroller bench: Hp={args.Hp} Hc={args.Hc} Ts=1 ms, {args.steps} steps, "
          f"linearized plant at home, joint-space moves back and forth, measurement noise, "
          f"|tau| <= 1.5 N m, |dtau| <= 0.2 N m; {platform.processor() or platform.machine()}, "
          f"python {platform.python_version()}, gc {'on' if args.keep_gc else 'off'}")
    exact = Controller(linear, s).mpc.exact_method
    print(f"constrained steps: exact dual active-set method, {exact}"
          + (f" ({compiler()}, {' '.join(CFLAGS)})" if exact == "compiled" else ""))
    print(f"load average before: {_load()} on {os.cpu_count()} CPUs (wall-clock tails "
          f"include preemption by other processes; the bounds apply to the CPU time)")
    gc_off = not args.keep_gc
    nd = args.Hc * 2
    ref = None if args.no_reference else ReferenceQp(nd, 4 * nd)

    def timed(fn, *a, **kw) -> BenchResult:  # noqa: ANN001, ANN002, ANN003
        return checked(fn, ref, *a, disable_gc=gc_off, **kw)

    bounded = [
        timed(run, linear, s, args.steps, "nominal"),
        timed(run_scheduled, s, args.steps, "scheduled: nearest (path 5)", "nearest"),
    ]
    others = [
        timed(run, linear, s, args.steps, "nominal, exact method in numpy", numpy_exact=True),
        timed(run, linear, with_solver(s, False), args.steps, "nominal, osqp (default eps)"),
        timed(run, linear, with_solver(s, True), args.steps, "nominal, osqp tight (eps 1e-9)"),
        timed(run, linear, s, args.steps, "torque noise PSD 1e-4", torque_psd=1e-4),
        run(linear, with_solver(s, False), args.steps, "nominal, osqp every step",
            force_qp=True, disable_gc=gc_off),
        timed(run_scheduled, s, args.steps, "scheduled: LTV (path 5)", "ltv"),
    ]
    results = bounded + others
    print(f"load average after: {_load()}")
    print("CPU time per step (time.thread_time, excludes preemption):")
    for r in bounded:
        print("  " + format_cpu(r, True))
    for r in others:
        print("  " + format_cpu(r, False))
    print("wall clock per step (time.perf_counter):")
    for r in results:
        print("  " + format_result(r))
    print("constrained steps:")
    for r in results:
        print("  " + format_qp(r))
    ok = all(r.cpu_median <= TARGET_MEDIAN and r.cpu_p999 <= TARGET_P999 for r in bounded)
    ok_dev = ref is None or all(r.dev_max <= TARGET_DEVIATION for r in bounded)
    print(f"bounds (nominal and nearest design, CPU time): "
          f"{'met' if ok else 'NOT met'}; deviation: {'met' if ok_dev else 'NOT met'}")
    return 0 if (ok and ok_dev) or not args.strict else 1


def main_preset(args: argparse.Namespace) -> int:
    """``--preset``: the preset's controller on the benchmark loop (nominal, torque noise,
    osqp); returns 0 (with ``--strict``: 1 if the nominal run misses a CPU-time bound)."""
    from cosim import control
    from cosim.presets import preset_values
    from cosim.settings import make_settings
    from pycontroller.linear_model import plant_model

    cs = make_settings(preset_values(args.preset), check_fmu=False)
    s = control.controller_settings(cs)
    design = control.fixed_design(cs).linear
    linear = plant_model()
    Hp, Hc = s.mpc.Hp, s.mpc.Hc
    print(f"pycontroller bench, preset {args.preset}: Hp={Hp} Hc={Hc} Ts=1 ms, {args.steps} "
          f"steps, linearized plant at home, joint-space moves back and forth, measurement "
          f"noise 1e-5 rad, |tau| <= {cs.tau_max:g} N m, |dtau| <= {cs.dtau_max:g} N m; "
          f"{platform.processor() or platform.machine()}, python {platform.python_version()}, "
          f"gc {'on' if args.keep_gc else 'off'}")
    print(f"load average before: {_load()} on {os.cpu_count()} CPUs")
    gc_off = not args.keep_gc
    nd = Hc * 2
    ref = None if args.no_reference else ReferenceQp(nd, 4 * nd)

    def bank(ctrl: Controller) -> ModelBank:
        b = control.build_bank(cs, control.design_pose(cs), ctrl)
        assert b is not None
        return b

    def timed(*a, **kw) -> BenchResult:  # noqa: ANN002, ANN003
        return checked(run, ref, linear, *a, disable_gc=gc_off, design=design,
                       meas_std=1e-5, bank=bank if cs.model_bank else None, **kw)

    nominal = timed(s, args.steps, "nominal")
    others = [timed(s, args.steps, "torque noise PSD 1e-4", torque_psd=1e-4),
              timed(with_solver(s, False), args.steps, "nominal, osqp (default eps)")]
    print(f"load average after: {_load()}")
    print("CPU time per step (time.thread_time, excludes preemption):")
    print("  " + format_cpu(nominal, True))
    for r in others:
        print("  " + format_cpu(r, False))
    print("wall clock per step (time.perf_counter):")
    for r in [nominal, *others]:
        print("  " + format_result(r))
    print("constrained steps:")
    for r in [nominal, *others]:
        print("  " + format_qp(r))
    ok = nominal.cpu_median <= TARGET_MEDIAN and nominal.cpu_p999 <= TARGET_P999
    print(f"bounds (nominal, CPU time): {'met' if ok else 'NOT met'}")
    return 0 if ok or not args.strict else 1


if __name__ == "__main__":
    raise SystemExit(main())
