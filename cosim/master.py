"""The co-simulation master: FMU plant + observer/MPC at Ts, like a hardware-in-the-loop bench.

Per step ``k`` (time ``t_k = k Ts``, ``k = 0..N``):

1. read the FMU's outputs ``y = [u_gauge1, u_gauge2, q1, q2]`` (``u1, u18`` on the default mesh),
   the end effector and the full state;
2. add measurement noise (``meas_noise_std``) to get the measured ``y_m``, then the sensors'
   readings where they are not ideal (:mod:`cosim.sensors`: encoder counts, the gauges'
   offset, anti-alias filter and ADC);
3. let the schedule choose the design (``Controller.use_design`` on a change);
4. observer + MPC: ``tau = Controller.step(y_m, set-point window, tau(k-1))``; in the observer
   scenario only the observer runs and ``tau`` is the prescribed impulse torque;
5. check: estimate finite and within ``observer_bound`` of ``y_m``; the gauge rotations below
   ``elastic_bound`` and the joint errors below ``joint_error_bound`` (divergence);
6. apply ``tau + torque noise`` (zero-order hold) and ``doStep`` (except after the last row);
   with ``torque_dac_bits`` the drives get ``tau`` at the DAC's resolution (and the
   controller is told that torque).
   With an ``actuation_delay`` ``d = n Ts + f`` the torque commanded at ``t_k`` acts from
   ``t_k + d``: step ``k`` holds the command of ``k - n - 1`` over ``[t_k, t_k + f)`` and
   applies that of ``k - n`` after it (two ``doStep`` calls, :meth:`FmuPlant.step_split`;
   zero torque before the first command); with ``actuation_delay_measured`` ``d`` is the
   step's measured controller time (at most ``Ts``). The controller is always given the
   torque it commanded last (a design with ``design_delay`` delays it in its model).

Everything is recorded (``cosim.recorder``). A failure (FMU discard/error, divergence, controller
exception or repeated solver fallbacks) ends the run with ``status = "failed"`` and a message;
the rows recorded so far are kept. A stop request (``cosim.stop.StopRequest``, set by SIGINT or
SIGTERM while installed) is checked once per step, before the row is recorded, and ends the run
with ``status = "interrupted"`` (not an outcome of the simulation: never cached). :func:`run`
never raises for a failure of the run itself, only for bad settings (``SettingsError``) before
anything runs and for errors of the machine (``cosim.result.ENVIRONMENT_ERRORS``), which are not
outcomes of the simulation.

**Plant and model.** The plant is the FMU of ``plant_elements`` / ``plant_formulation``
(found or built by :func:`cosim.plant_fmu.resolve`, paired with the controller's model by
:func:`cosim.plant_fmu.check_pairing` before anything runs); the observer and the MPC use the
model mesh ``model_elements``. ``y`` is read from the plant's outputs at the model's gauge points
(:func:`cosim.plant_fmu.measured_names`), and the recorded true state is the plant's state at
the model's DOFs (:func:`fmu_build.model.layout.state_map`; NaN where the plant has no node at a
model node), so every column has the same meaning as with a matched plant.

Every state index and DOF count comes from a :class:`~fmu_build.model.layout.StateLayout`:
the model's for the recorded columns (:func:`plant_layout` for the default settings), the
plant's for the FMU's variables.
"""

from __future__ import annotations

import dataclasses
import gc
import math
import os
import platform
import time
from functools import lru_cache
from operator import sub
from typing import Any

import numpy as np

from cosim import control, merit, plant_fmu
from cosim.divergence import WINDOW as GROWTH_WINDOW
from cosim.divergence import growth
from cosim.fmu_plant import SCALED_PARAMS, FmuError, FmuPlant
from cosim.plant_integrator import SETTINGS as INTEGRATOR_SETTINGS
from cosim.recorder import Recorder
from cosim.result import ENVIRONMENT_ERRORS, RunResult
from cosim.scenarios import Scenario, build
from cosim.sensors import Sensors, adc_reading
from cosim.settings import Settings, settings_hash, to_dict, validate
from cosim.stop import StopRequest
from cosim.trajectories import Array
from fmu_build.model.formulations import index as formulation_index
from fmu_build.model.layout import StateLayout, layout_for, state_map
from fmu_build.model.mesh import DEFAULT_ELEMENTS
from fmu_build.numerics import numerical_environment, one_blas_thread

__all__ = ["RunFailureError", "RunResult", "run", "plant_layout"]

#: Consecutive MPC fallbacks (osqp failures) that end a run.
MAX_SOLVER_FAILURES = 10


class RunFailureError(RuntimeError):
    """A run-ending condition inside the loop (message for the user, kind for the JSON)."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


def plant_layout() -> StateLayout:
    """State layout of the recorded columns with the default settings: the default 1,2,2,1
    model mesh (a run's columns follow its ``model_elements``: ``RunResult.layout``)."""
    return layout_for(DEFAULT_ELEMENTS)


def _output_positions(lay: StateLayout) -> tuple[list[int], list[int]]:
    """Positions in ``y = x[lay.y_index]`` of the two gauge rotations and of the crank angles."""
    yi = [int(i) for i in lay.y_index]
    return ([yi.index(i) for i in lay.gauge_x],
            [yi.index(i) for i in range(lay.q.start, lay.q.stop)])


def versions() -> dict[str, str]:
    """Versions of Python and the packages a run depends on, and the git commit (a new dict).

    Computed once per process (the two git calls cost 5-50 ms, once per run before): the
    commit and ``git_dirty`` are those of the process's first run; the code a run executes
    is identified by the run cache's code version (``cosim.cache.code_version``) anyway."""
    return dict(_versions())


@lru_cache(maxsize=1)
def _versions() -> dict[str, str]:
    import subprocess

    out = {"python": platform.python_version(), "platform": platform.platform()}
    for mod in ("numpy", "scipy", "fmpy", "osqp", "filterpy", "casadi"):
        try:
            out[mod] = __import__(mod).__version__
        except Exception:  # pragma: no cover - a missing optional package
            out[mod] = "unavailable"
    try:
        from cosim.settings import ROOT

        out["git"] = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                                    capture_output=True, text=True, timeout=5).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "cosim", "pycontroller",
                                "fmu_build"], cwd=ROOT, capture_output=True, text=True,
                               timeout=5).stdout.strip()
        out["git_dirty"] = "yes" if dirty else "no"  # uncommitted changes in the packages
    except Exception:  # pragma: no cover
        out["git"] = "unknown"
    return out


def plant_parameters(s: Settings) -> dict[str, float]:
    """Parameters set on the FMU instance for the plant mismatch (only the scaled ones)."""
    from fmu_build.model.params import DEFAULT_PARAMS

    out = {}
    for name, fld in SCALED_PARAMS.items():
        scale = getattr(s, fld)
        if scale != 1.0:
            out[name] = float(getattr(DEFAULT_PARAMS, name)) * scale
    return out


def start_radius(s: Settings, q_start: Array) -> float:
    """Spectral radius of the frozen loop at the start pose ``q_start`` (2,) [rad]: the run's
    design (the fixed design's pose, or the start pose for a schedule) against the plant
    with the run's parameter scaling (its own mesh; > 1: unstable from the start)."""
    from fmu_build.model.params import DEFAULT_PARAMS

    pp = plant_parameters(s)
    q_d = control.design_pose(s) if s.schedule == "fixed" else q_start
    return control.frozen_spectral_radius(s, q_d, q_start,
                                          dataclasses.replace(DEFAULT_PARAMS, **pp) if pp
                                          else None)


def integrator_parameters(s: Settings) -> dict[str, float]:
    """Integrator parameters set on the plant's FMU instance: FMU parameter name -> value of
    each of :data:`cosim.plant_integrator.SETTINGS` that ``s`` sets (>= 0); {} keeps the FMU's
    own defaults."""
    return {name: float(getattr(s, setting)) for setting, (name, _) in INTEGRATOR_SETTINGS.items()
            if getattr(s, setting) >= 0}


def noise_sequences(s: Settings, n: int,
                    layout: StateLayout | None = None) -> tuple[Array, Array]:
    """Torque noise (n, 2) [N m] (variance PSD / Ts, one independent stream per motor) and
    measurement noise (n, n_y) [rad] on the measured outputs of ``layout`` (default: the
    plant's), from ``seed``."""
    n_y = (layout or plant_layout()).n_y
    ss = np.random.SeedSequence(s.seed)
    g1, g2, gm = (np.random.default_rng(c) for c in ss.spawn(3))
    tau = np.zeros((n, 2))
    if s.torque_noise:
        sigma = math.sqrt(s.torque_psd / s.Ts)
        tau[:, 0] = sigma * g1.standard_normal(n)
        tau[:, 1] = sigma * g2.standard_normal(n)
    meas = s.meas_noise_std * gm.standard_normal((n, n_y)) if s.meas_noise_std > 0 else \
        np.zeros((n, n_y))
    return tau, meas


def _pace(deadline: float) -> tuple[bool, float]:
    """Wait until ``deadline`` (perf_counter seconds): sleep to 0.4 ms before it, then spin.

    Returns:
        ``(missed, lateness)``: whether the deadline had passed already (the step's work
        overran), and how late the next step starts [s] (the overrun, or the wake-up's delay).
    """
    now = time.perf_counter()
    if now > deadline:
        return True, now - deadline
    if deadline - now > 5e-4:
        time.sleep(deadline - now - 4e-4)
    while (now := time.perf_counter()) < deadline:
        pass
    return False, now - deadline


def pacing_figures(lateness: Array, misses: int) -> dict[str, Any]:
    """Jitter of a paced run: deadline misses and the lateness [s] of the steps' starts
    (median, p99, p99.9, max), with the scheduling policy the loop ran under."""
    pct = (lambda q: float(np.percentile(lateness, q))) if lateness.size else (
        lambda q: math.nan)
    try:
        policy = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO",
                  os.SCHED_RR: "SCHED_RR"}.get(os.sched_getscheduler(0), "other")
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        policy = "unknown"
    return {"deadline_misses": int(misses), "steps": int(lateness.size),
            "lateness_median": pct(50), "lateness_p99": pct(99), "lateness_p999": pct(99.9),
            "lateness_max": float(lateness.max()) if lateness.size else math.nan,
            "policy": policy}


def _derived_columns(rec: Recorder, sc: Scenario, tau_noise: Array, s: Settings) -> None:
    """The columns computed from recorded ones, for the rows reached, in one pass: the
    end-effector error and path error (from xC, yC), and the torque as it acted over each
    step (:func:`actuation_columns`)."""
    n = rec.rows
    d = rec.data[:n]
    e, tq = rec.group_slice("end_effector").start, rec.group_slice("torque").start
    xC, yC = d[:, e], d[:, e + 1]
    d[:, e + 2] = np.hypot(xC - sc.C_D[:n, 0], yC - sc.C_D[:n, 1])
    if sc.segment is not None:
        d[:, e + 3] = merit.segment_distance(d[:, e:e + 2], *sc.segment)
    act = rec.group_slice("actuation")
    d[:, tq + 2:tq + 4], d[:, act.start:act.start + 2], d[:, act.start + 2:act.stop] = \
        actuation_columns(s, d[:, rec.index["t"]], d[:, tq:tq + 2], tau_noise[:n],
                          d[:, rec.index["t_controller"]])


def actuation_columns(s: Settings, t: Array, tau: Array, noise: Array,
                      t_controller: Array) -> tuple[Array, Array, Array]:
    """The torque as it acted over each step ``[t_k, t_k+1)`` (what :func:`run` applies).

    Args:
        s: the run's settings (``Ts``, ``actuation_delay``, ``actuation_delay_measured``,
            the torque DAC's). t: (n,) sample times [s]. tau: (n, 2) commanded torques
            [N m], before the DAC. noise: (n, 2) torque
            noise of each step [N m]. t_controller: (n,) measured controller wall times [s]
            (the delays of the ``measured`` mode).

    Returns:
        ``(applied, delay_switch, held)``: (n, 2) the torque acting after the step's switch,
        up to ``t_k+1`` [N m]; (n, 2) the delay of the command computed at ``t_k`` [s] and
        the switch time ``t_k + f`` [s]; (n, 2) the torque held before it, on
        ``[t_k, t_k + f)`` [N m]. Noise included. With no delay the switch is at ``t_k``
        and ``applied`` is ``tau + noise``, bit for bit.
    """
    n = t.shape[0]
    zero = np.zeros((1, 2))
    if s.torque_dac_bits:
        tau = adc_reading(tau, s.torque_dac_bits, s.torque_range)
    if s.actuation_delay_measured:
        delay = np.minimum(t_controller, s.Ts)
        f, whole = delay, 0
    else:
        from pycontroller.delay import split_delay

        whole, frac = split_delay(s.actuation_delay, s.Ts)
        delay, f = np.full(n, s.actuation_delay), np.full(n, frac)
    padded = np.vstack([np.repeat(zero, whole + 1, axis=0), tau])  # row j: command j-whole-1
    applied = padded[1:n + 1] + noise
    held = padded[:n] + noise
    return applied, np.column_stack([delay, t + f]), held


def _raise_check(s: Settings, t: float, obs_error: Array, y: Array, closed: bool,
                 q_D: Array, solver_fail: int, last_status: str, lay: StateLayout) -> None:
    """Raise the :class:`RunFailureError` of the first failing per-step check: observer
    error ``y_hat - y_m`` (n_y,), gauge rotations and joint errors from the FMU's outputs
    ``y`` (n_y,) and the set-point ``q_D`` (2,) [rad]; consecutive solver failures."""
    y_gauge, y_q = _output_positions(lay)
    g1, g2 = lay.gauge_names
    err = np.abs(obs_error)
    if np.max(err) > s.observer_bound:
        i = int(np.argmax(err))
        raise RunFailureError("observer", f"observer diverged at t = {t:.3f} s: "
                              f"|y - y_hat| = {err[i]:.3g} rad on {lay.output_names[i]} > "
                              f"observer_bound {s.observer_bound} rad")
    ug = np.abs(y[y_gauge])
    if np.max(ug) > s.elastic_bound:
        raise RunFailureError("diverged", f"closed loop diverged at t = {t:.3f} s: "
                              f"|{g1}|, |{g2}| = {ug[0]:.3g}, {ug[1]:.3g} rad > "
                              f"elastic_bound {s.elastic_bound} rad")
    if closed:
        qe = np.abs(q_D - y[y_q])
        if np.max(qe) > s.joint_error_bound:
            j = int(np.argmax(qe)) + 1
            raise RunFailureError("diverged", f"closed loop diverged at t = {t:.3f} s:"
                                  f" joint error |q{j}D - q{j}| = {qe[j - 1]:.3g} rad > "
                                  f"joint_error_bound {s.joint_error_bound} rad")
        if solver_fail >= MAX_SOLVER_FAILURES:
            raise RunFailureError("solver", f"MPC solver failed {solver_fail} steps in "
                                  f"a row (last status {last_status!r}) at t = {t:.3f} s")


def _grown(rows: Array, rec: Recorder, lay: StateLayout) -> str | None:
    """What grew over the last recorded ``rows`` (``cosim.divergence.growth``): the commanded
    torques, the measured gauge rotations and the joint errors."""
    ix = rec.index
    meas = [ix[f"meas_{n}"] for n in lay.output_names]
    (ig1, ig2), (iq1, iq2) = _output_positions(lay)
    g1, g2 = lay.gauge_names
    return growth(rows[:, ix["t"]], {
        "tau1": (rows[:, ix["tau1"]], "N m"), "tau2": (rows[:, ix["tau2"]], "N m"),
        g1: (rows[:, meas[ig1]], "rad"), g2: (rows[:, meas[ig2]], "rad"),
        "q1D - q1": (rows[:, ix["q1D"]] - rows[:, meas[iq1]], "rad"),
        "q2D - q2": (rows[:, ix["q2D"]] - rows[:, meas[iq2]], "rad")})


@one_blas_thread()  # every run on one BLAS thread: the figures do not depend on the process
def run(settings: Settings, progress: bool = False,
        schedule: control.DesignSchedule | None = None,
        stop: StopRequest | None = None,
        plant_overrides: dict[str, float] | None = None,
        measured: tuple[str, ...] | None = None) -> RunResult:
    """Run one co-simulation; a pure function of ``settings`` (the noise is seeded).

    Args:
        settings: validated :class:`Settings` (raises ``SettingsError`` otherwise, also for a
            plant the model cannot be paired with and for an FMU file that cannot be loaded,
            :func:`cosim.plant_fmu.check_archive`).
        progress: show a tqdm progress bar.
        schedule: design schedule overriding ``settings.schedule`` (e.g. a test's own).
        stop: checked once per step; when set, the run ends with status ``"interrupted"``.
        plant_overrides: further Real parameters set on the FMU instance (e.g. the
            integrator's, for a benchmark's reference run); recorded in ``meta``.
        measured: the FMU variables read as ``y`` (4,), overriding
            :func:`cosim.plant_fmu.measured_names` (e.g. a test's wrong mapping).

    Returns:
        :class:`RunResult` (status ``"failed"`` or ``"interrupted"`` with the partial record);
        its settings are the resolved ones (:func:`cosim.plant_fmu.resolve`).
    """
    validate(settings, check_fmu=False)
    control.check_schedule_size(settings)
    t_setup = time.perf_counter()
    s = plant_fmu.resolve(settings)
    plant_lay = plant_fmu.check_pairing(s, measured)
    lay = control.state_layout(s)  # the model's: the recorded columns
    names = measured or plant_fmu.measured_names(plant_lay, lay)
    x_map = state_map(plant_lay, lay)
    x_all = bool(np.all(x_map >= 0))
    x_same = x_all and x_map.shape[0] == plant_lay.n_x and bool(np.all(x_map == np.arange(
        lay.n_x)))
    x_take = np.maximum(x_map, 0)
    sc = build(s)
    N = sc.n_steps
    y_gauge, y_q = _output_positions(lay)
    meta: dict[str, Any] = {"versions": versions(), "settings_hash": settings_hash(s),
                            "n_steps": N, "duration": float(sc.t[-1]),
                            "mesh": list(lay.mesh.elements),
                            "plant_mesh": list(plant_lay.mesh.elements),
                            "model_mesh": list(lay.mesh.elements),
                            "plant_formulation": s.plant_formulation,
                            "measured_variables": list(names),
                            "numerics": numerical_environment()}  # not in the settings hash
    rec = Recorder(N + 1, lay)
    # the columns written per step (into the record's row); time and reference in one block
    # now, the derived columns after the loop (_derived_columns)
    data = rec.data
    c_meas, c_true, c_est, c_dist, c_timing = (rec.group_slice(g) for g in (
        "measured", "true_state", "estimate", "disturbance_estimate", "timing"))
    c_ee, c_tau = rec.group_slice("end_effector"), rec.group_slice("torque")
    c_xy, c_cmd = slice(c_ee.start, c_ee.start + 2), slice(c_tau.start, c_tau.start + 2)
    i_fmu, i_miss = rec.index["t_fmu"], rec.index["deadline_miss"]
    t_col = sc.t[:N + 1]
    data[:, rec.index["t"]] = t_col
    data[:, rec.group_slice("reference")] = np.column_stack(
        [sc.q_D[:N + 1], sc.qd_D[:N + 1], sc.qdd_D[:N + 1], sc.C_D[:N + 1]])
    y_index = np.asarray(lay.y_index)
    q_D_rows = sc.q_D[:N + 1].tolist()
    (ig1, ig2), (iq1, iq2) = y_gauge, y_q
    e_joint = 0.0
    lateness = np.full(N, math.nan)  # paced mode: start of step k+1 minus its deadline [s]
    fmu_cpu = 0.0
    master_cpu = np.full(N, math.nan)  # the master's own CPU time in step k [s]
    cpu_loop = 0.0
    closed = sc.open_loop is None
    setpoints = control.setpoint_table(s, sc)
    win = s.Hp + 1 if s.lookahead else 1
    tau_noise, meas_noise = noise_sequences(s, N + 1, lay)

    from pycontroller.delay import split_delay

    measured_delay = s.actuation_delay_measured
    delayed = measured_delay or s.actuation_delay > 0
    n_whole, f_delay = split_delay(s.actuation_delay, s.Ts)
    commands: list[tuple[float, float]] = [(0.0, 0.0)] * (n_whole + 1)  # row j: command
    # j - n_whole - 1 (zero torque before the first command)
    sensors = Sensors(list(y_gauge), list(y_q), np.asarray(sc.q_start, dtype=float),
                      s.encoder_counts, s.gauge_adc_bits, s.gauge_range, s.gauge_offset,
                      s.gauge_filter_hz, s.Ts)
    sensing = sensors.active
    dac_bits = s.torque_dac_bits
    ctrl = control.build_controller(s, sc.q_start)
    bank = control.build_bank(s, sc.q_start, ctrl) if closed else None
    sched = schedule if schedule is not None else (
        control.build_schedule(s, sc.q_D[:N + 1], sc.qdd_D[:N + 1]) if closed
        else control.FixedSchedule())
    sched.prepare(ctrl)
    plant: FmuPlant | None = None
    status, failure, message = "ok", None, ""
    misses = 0
    solver_fail = 0
    t_loop = 0.0
    bar = None
    try:
        integrator = integrator_parameters(s)
        plant = FmuPlant(s.fmu, sc.q_start, {**plant_parameters(s), **integrator,
                                             **(plant_overrides or {})},
                         {"formulation": formulation_index(s.plant_formulation)}, s.Ts,
                         layout=plant_lay, measured=names)
        meta["fmu"] = plant.info()
        meta["plant_parameters"] = plant_parameters(s)
        meta["plant_integrator"] = integrator
        if plant_overrides:
            meta["plant_overrides"] = dict(plant_overrides)
        meta["setup_seconds"] = time.perf_counter() - t_setup
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=N, desc=f"{s.scenario}", unit="step", mininterval=0.25,
                       leave=False, disable=None)  # stderr, terminals only; cleared on close
        tau_prev: Array | None = None
        design_index = 0
        # per-step lookups made once: Python floats and lists, the rows and their group
        # views, the bounds (the loop reads them ~20 times a step)
        t_list = t_col.tolist()
        rows = list(data[:N + 1])
        meas_rows = list(meas_noise[:N + 1])
        noise_rows = [tuple(r) for r in tau_noise[:N + 1].tolist()]
        obs_bound, el_bound = s.observer_bound, s.elastic_bound
        jt_bound, realtime = s.joint_error_bound, s.realtime
        # a schedule that never swaps needs no call per step (nor the estimate it reads)
        fixed = type(sched) is control.FixedSchedule
        # the estimate and the disturbance estimate are adjacent groups: one write for both
        assert c_est.stop == c_dist.start, "the record's estimate groups are not adjacent"
        c_est_dist = slice(c_est.start, c_dist.stop)
        meas_views = [r[c_meas] for r in rows]
        est_dist_views = [r[c_est_dist] for r in rows]
        est_views = [r[c_est] for r in rows]
        x_hat = ctrl.x_hat
        gc_was = gc.isenabled()
        gc.disable()
        t0 = time.perf_counter()
        cpu0 = fc1 = time.thread_time()
        try:
            for k in range(N + 1):
                if stop:
                    t = t_list[k]
                    raise RunFailureError("interrupted", f"interrupted by {stop.signal_name} " + (
                        f"at t = {t:.3f} s" if k else "before the first step"))
                y, C, x = plant.read()
                if not x_same:  # the plant's state at the model's DOFs (NaN where it has
                    # no such node)
                    x = x[x_map] if x_all else np.where(x_map >= 0, x[x_take], math.nan)
                row = rows[k]
                rec.rows = k + 1
                y_m = np.add(y, meas_rows[k], out=meas_views[k])  # (a view of the row)
                if sensing:
                    sensors.apply(y_m)
                row[c_true] = x
                row[c_xy] = C
                yl = y.tolist()
                if not math.isfinite(sum(yl)) and not all(map(math.isfinite, yl)):
                    raise RunFailureError("fmu", f"FMU outputs are not finite at "
                                                 f"t = {t_list[k]:.3f} s")
                c0 = time.perf_counter()
                cc0 = time.thread_time()
                cpu_before = cc0 - fc1
                if closed:
                    if bank is None and not fixed:
                        # (the estimate x(k-1|k-1) of the last step: nothing changed it since)
                        new = sched.select(k, t_list[k], x_hat[lay.q], sc.q_D[k])
                        if new is not None:
                            ctrl.use_design(new)
                        design_index = max(int(getattr(sched, "current", 0)), 0)
                    try:
                        if bank is None:
                            tau, info = ctrl.step(y_m, setpoints[k:k + win], tau_prev)
                        else:
                            tau, info = bank.control_step(ctrl, k, y_m, setpoints[k:k + win],
                                                          tau_prev)
                            design_index = bank.active
                    except ENVIRONMENT_ERRORS:
                        raise
                    except Exception as exc:
                        raise RunFailureError("controller", f"controller step failed at t = "
                                                       f"{t_list[k]:.3f} s: {exc!r}") from exc
                    t_obs, t_mpc, iters, ok = info.t_observer, info.t_mpc, info.iterations, \
                        info.ok
                    solver_fail = 0 if ok else solver_fail + 1
                else:
                    tau = sc.open_loop[k]
                    o0 = time.perf_counter()
                    ctrl.observer.step(y_m, tau_prev)
                    t_obs, t_mpc, iters, ok = time.perf_counter() - o0, 0.0, 0, True
                c1 = time.perf_counter()
                cc1 = time.thread_time()
                ctrl.estimate_into(est_dist_views[k])
                x_hat = est_views[k]  # (a view of the row)
                row[c_cmd] = tau
                row[c_timing] = (c1 - c0, cc1 - cc0, t_obs, t_mpc, math.nan, iters, float(ok),
                                 design_index, 0.0)
                # checks, all at once (the row is recorded first: the failing sample is in the
                # output); the messages name the first failing one
                if not math.isfinite(x_hat.dot(x_hat)) and not np.all(np.isfinite(x_hat)):
                    raise RunFailureError("observer", f"observer estimate is not finite at "
                                                 f"t = {t_list[k]:.3f} s")
                # (on 8 numbers, Python floats cost a third of the numpy calls)
                e_obs = max(map(abs, map(sub, x_hat.take(y_index).tolist(), y_m.tolist())))
                e_gauge = max(abs(yl[ig1]), abs(yl[ig2]))
                if closed:
                    qa, qb = q_D_rows[k]
                    e_joint = max(abs(qa - yl[iq1]), abs(qb - yl[iq2]))
                if (e_obs > obs_bound or e_gauge > el_bound or e_joint > jt_bound
                        or solver_fail >= MAX_SOLVER_FAILURES):
                    _raise_check(s, t_list[k], x_hat.take(y_index) - y_m, y, closed, sc.q_D[k],
                                 solver_fail, info.status if closed else "", lay)
                if k == N:
                    break
                # tau(k) + torque noise, held over the step (Python floats: the same IEEE
                # additions as numpy's, without an array)
                if dac_bits:  # the drives' resolution (the controller knows the code)
                    tau = adc_reading(tau, dac_bits, s.torque_range)
                (ta, tb), (na, nb) = tau.tolist(), noise_rows[k]
                w = (ta + na, tb + nb)
                f0 = time.perf_counter()
                fc0 = time.thread_time()
                master_cpu[k] = cpu_before + (fc0 - cc1)
                if not delayed:
                    plant.step(w)
                else:  # the held command until t_k + f, the delayed one after it
                    commands.append((ta, tb))
                    (ha, hb), (aa, ab) = commands[k], commands[k + 1]
                    plant.step_split((ha + na, hb + nb), (aa + na, ab + nb),
                                     min(c1 - c0, s.Ts) if measured_delay else f_delay)
                fc1 = time.thread_time()
                fmu_cpu += fc1 - fc0
                row[i_fmu] = time.perf_counter() - f0
                tau_prev = tau
                if realtime:
                    missed, late = _pace(t0 + (k + 1) * s.Ts)
                    misses += missed
                    lateness[k] = late
                    row[i_miss] = float(missed)
                if bar is not None and k % 50 == 49:
                    bar.update(50)
        finally:
            t_loop = time.perf_counter() - t0
            cpu_loop = time.thread_time() - cpu0
            if gc_was:
                gc.enable()
    except RunFailureError as exc:
        status = "interrupted" if exc.kind == "interrupted" else "failed"
        failure, message = exc.kind, str(exc)
    except FmuError as exc:
        status, failure, message = "failed", "fmu", str(exc)
        grew = _grown(data[:rec.rows], rec, lay) if closed else None
        if closed and grew is None and rec.rows < 2 * GROWTH_WINDOW:
            # too few rows to watch a growth: a frozen loop unstable from the start says it
            rho = start_radius(s, sc.q_start)
            if rho > 1.0:
                grew = (f"its frozen loop is unstable from the start (spectral radius "
                        f"{rho:.4g} > 1: an error grows x{rho:.3g} per step)")
        if grew:  # the loop diverged and the FMU gave up first: say both
            failure = "diverged"
            message = (f"closed loop diverged at t = {t_col[rec.rows - 1]:.3f} s: {grew}, "
                       f"then the FMU gave up: {exc}")
    finally:
        if bar is not None:
            bar.close()
        if plant is not None:
            plant.close()
    _derived_columns(rec, sc, tau_noise, s)
    if status == "ok":
        message = f"completed {N} steps ({sc.t[-1]:.3f} s)"
    data = rec.matrix().copy()
    res = RunResult(s, status, failure, message, rec.columns, data, {}, meta, lay)
    d = res.signals()
    res.merit = merit.figures_of_merit(d, s.scenario, sc.motion_end, (s.k2_start, s.k2_end),
                                       s.Ts, lay)
    rows = int(data.shape[0])
    sim_time = float(d["t"][-1]) if rows else 0.0
    meta.update({"loop_seconds": t_loop, "simulated_seconds": sim_time,
                 "real_time_factor": sim_time / t_loop if t_loop > 0 else math.nan,
                 "realtime": s.realtime, "deadline_misses": misses,
                 "rows": int(data.shape[0]), "motion_end": sc.motion_end,
                 "design_swaps": int(getattr(sched, "swaps", 0)) + (
                     len(bank.switches) if bank is not None else 0),
                 "design_poses": np.asarray(getattr(sched, "poses", [control.design_pose(s)]))
                 .tolist()})
    f_fmu = d["t_fmu"][np.isfinite(d["t_fmu"])]
    meta["fmu_step_median"] = float(np.median(f_fmu)) if f_fmu.size else math.nan
    # CPU time of the loop's thread [s]: all of it, the FMU calls', and what is left for the
    # master after the controller's (its own overhead, free of other processes' preemption)
    c_ctrl = d["t_controller_cpu"]
    ctrl_cpu = float(np.sum(c_ctrl[np.isfinite(c_ctrl)]))
    meta.update({"loop_cpu_seconds": cpu_loop, "fmu_cpu_seconds": fmu_cpu,
                 "controller_cpu_seconds": ctrl_cpu,
                 "master_cpu_per_step": (cpu_loop - fmu_cpu - ctrl_cpu) / max(rows, 1),
                 "master_cpu_median": float(np.nanmedian(master_cpu)) if rows > 1 else math.nan})
    if bank is not None:
        scales = control.bank_scales(s)
        meta["model_bank"] = {"E_scales": list(scales),
                              "switches": [[k, scales[j]] for k, j in bank.switches],
                              "final_E_scale": scales[bank.active]}
    if s.realtime:
        meta["pacing"] = pacing_figures(lateness[np.isfinite(lateness)], misses)
    if delayed:  # the delays the steps used [s] (all equal unless measured)
        used = _used_delays(d)
        meta["actuation_delay"] = {q: float(np.percentile(used, p)) if used.size else math.nan
                                   for q, p in (("median", 50), ("p99", 99), ("max", 100))}
    if s.frozen_check and closed:
        try:
            meta["frozen_rho_end"] = control.frozen_spectral_radius(
                s, control.design_pose(s), sc.q_D[N], delay=_frozen_delay(s, d))
        except ENVIRONMENT_ERRORS:
            raise
        except Exception as exc:  # diagnostic only
            meta["frozen_rho_end"] = f"unavailable: {exc!r}"
    meta["settings"] = to_dict(s)
    return res


def _frozen_delay(s: Settings, d: dict[str, Array]) -> float:
    """The plant's actuation delay of the frozen-loop check [s]: ``actuation_delay``, or in
    the ``measured`` mode the median of the delays the run used."""
    if not s.actuation_delay_measured:
        return s.actuation_delay
    used = _used_delays(d)
    return float(np.median(used)) if used.size else 0.0


def _used_delays(d: dict[str, Array]) -> Array:
    """The actuation delays [s] the run's steps used (the last row takes no step; NaN rows
    were not reached)."""
    used = d["actuation_delay"][:-1]
    return used[np.isfinite(used)]


def scenario_of(s: Settings) -> Scenario:
    """The sampled scenario of ``s`` (for plots and studies)."""
    return build(s)
