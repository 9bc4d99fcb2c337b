"""The controller facade a co-simulation master calls once per control period.

Usage::

    from pycontroller import Controller, ControllerSettings
    from pycontroller.linear_model import plant_model

    ctrl = Controller(plant_model(), ControllerSettings())
    tau_applied = None                     # nothing applied before the first step
    for k in range(N):
        y = read_outputs()                 # (4,) [u1, u18, q1, q2], rad, absolute
        tau, info = ctrl.step(y, ref_window(k), tau_applied)
        tau_applied = apply(tau)           # what the plant really got (e.g. after clipping)

``ref_window(k)``: (4,) set-point ``s(k) = [0, 0, q1D, q2D]`` or (L, 4) rows ``s(k), s(k+1), ...``
(lookahead uses rows 1..Hp; missing rows repeat the last one).

Scheduled linearization: build :class:`Design` objects off-line (or in a background
thread) with :meth:`Controller.design_for`, then :meth:`Controller.use_design` swaps the
observer's and the MPC's model (~0.05 ms) without a jump in the estimate.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from fmu_build.numerics import one_blas_thread
from pycontroller.delay import discretize_delayed
from pycontroller.disturbance import (
    AugmentedModel,
    DisturbanceSettings,
    augment,
    with_end_effector,
)
from pycontroller.linear_model import Array, LinearModel
from pycontroller.mpc import CondensedMpc
from pycontroller.mpc_settings import MpcSettings
from pycontroller.observer import KalmanObserver, NoiseSettings, steady_state_gain
from pycontroller.prediction import TS_DEFAULT
from pycontroller.qp_data import PreparedModel
from pycontroller.reference import ReferenceShaper, approach_factor

_clock = time.perf_counter


@dataclass(frozen=True)
class ControllerSettings:
    """All controller settings.

    Attributes:
        Ts: control period [s].
        mpc: MPC tuning and constraints.
        disturbance: disturbance integrators of the observer / prediction model.
        noise: observer noise covariances.
        observer_time_varying: full Kalman recursion instead of the steady-state gain.
        design_delay: actuation delay the design model includes [s] (the torque commanded
            at ``t_k`` acts from ``t_k + design_delay``; :mod:`pycontroller.delay`); 0: none.
        drive_time_constant: first-order drive lag the design model includes [s]; 0: an
            ideal drive.
    """

    Ts: float = TS_DEFAULT
    mpc: MpcSettings = field(default_factory=MpcSettings)
    disturbance: DisturbanceSettings = field(default_factory=DisturbanceSettings)
    noise: NoiseSettings = field(default_factory=NoiseSettings)
    observer_time_varying: bool = False
    design_delay: float = 0.0
    drive_time_constant: float = 0.0


@dataclass(frozen=True)
class Design:
    """Everything model-dependent, precomputable: augmented model and Kalman gain.

    Attributes:
        linear: the continuous model it came from.
        model: augmented discrete model.
        gain: ``(K, P)`` steady-state Kalman gain and a-priori covariance.
        mpc_prepared: the QP's model-dependent data for one controller's MPC
            (:meth:`CondensedMpc.prepare`), set by :meth:`Controller.design_for`; with it
            :meth:`Controller.use_design` only pushes values.
    """

    linear: LinearModel
    model: AugmentedModel
    gain: tuple[Array, Array]
    mpc_prepared: PreparedModel | None = None

    @classmethod
    @one_blas_thread()
    def build(cls, linear: LinearModel, settings: ControllerSettings) -> Design:
        """Discretize (with the design's actuation delay and drive lag, if any), augment
        (raises ``UnobservableDisturbanceError``), append the end effector to the controlled
        outputs when the MPC weighs it, and design the gain (on the measured outputs). On one
        BLAS thread (:func:`fmu_build.numerics.one_blas_thread`): a design is the same
        whichever process builds it, and whenever it is reused."""
        model = augment(discretize_delayed(linear, settings.Ts, settings.design_delay,
                                           settings.drive_time_constant),
                        settings.disturbance)
        if settings.mpc.end_effector:
            model = with_end_effector(model)
        return cls(linear=linear, model=model, gain=steady_state_gain(model, settings.noise))

    @staticmethod
    def build_key(settings: ControllerSettings) -> tuple[object, ...]:
        """Every controller setting :meth:`build` reads (the period, the disturbance model,
        the noise model, whether the end effector is controlled, the design's delay and
        drive lag), as a hashable value: two settings with the same key give the same design
        for the same linear model (the MPC's weights, horizons and bounds do not enter it)."""
        return (settings.Ts, repr(settings.disturbance), repr(settings.noise),
                settings.mpc.end_effector, settings.design_delay, settings.drive_time_constant)


@dataclass(slots=True)
class StepInfo:
    """Per-step report.

    Attributes:
        status: MPC status (``"unconstrained"``, ``"solved"``, ``"solved_inaccurate"`` or
            ``"fallback:..."``). ok: False on fallback.
        iterations: osqp iterations. slack: (ns,) soft-constraint slacks.
        t_observer, t_mpc, t_total: compute times of this step [s].
        innovation: (p,) observer innovation ``y(k) - y_hat(k|k-1)`` [rad]; a master can
            flag a diverging observer when it grows far beyond the measurement noise.
    """

    status: str
    ok: bool
    iterations: int
    slack: Array
    t_observer: float
    t_mpc: float
    t_total: float
    innovation: Array


class Controller:
    """Kalman observer + condensed MPC, stepped once per ``Ts``.

    Args:
        model: the linear model (or a prebuilt :class:`Design`) for prediction and observation.
        settings: :class:`ControllerSettings`.
        x0: (n,) initial absolute state estimate; default the linearization state.
    """

    def __init__(self, model: LinearModel | Design, settings: ControllerSettings | None = None,
                 x0: Array | None = None) -> None:
        self.settings = settings if settings is not None else ControllerSettings()
        design = model if isinstance(model, Design) else Design.build(model, self.settings)
        self.design = design
        s = self.settings
        self.observer = KalmanObserver(design.model, s.noise, s.observer_time_varying, x0,
                                       design.gain)
        self.mpc = CondensedMpc(design.model, s.mpc)
        self.shaper = ReferenceShaper(s.mpc.Hp, design.model.C_ctrl.shape[0],
                                      approach_factor(s.Ts, s.mpc.T_ref), s.mpc.lookahead)
        self._tau_prev = design.model.base.tau_e.copy()
        self._ref_offset: Array | None = None

    def design_for(self, linear: LinearModel) -> Design:
        """Build a :class:`Design` for another linearization with this controller's settings,
        including this controller's QP data (~60-90 ms: ZOH, Riccati, condensing)."""
        d = Design.build(linear, self.settings)
        return replace(d, mpc_prepared=self.mpc.prepare(d.model))

    def use_design(self, design: Design) -> None:
        """Swap the prediction and observer model at run time; the absolute estimate is kept.
        With a design from :meth:`design_for` this costs ~0.05 ms, else the QP data are
        computed here (~0.5 ms more at Hp = 20)."""
        self.observer.set_model(design.model, design.gain)
        prepared = design.mpc_prepared
        if prepared is not None and self.mpc.owns(prepared):
            self.mpc.apply(prepared)
        else:
            self.mpc.set_model(design.model)
        self.design = design

    def set_observer_model(self, A: Array, B: Array, K: Array,
                           fused: tuple[Array, Array] | None = None) -> None:
        """Observer model of another pose, in the current frame (~µs): augmented
        ``A`` (na, na), ``B`` (na, m) and gain ``K`` (na, p), optionally with their
        precomputed fused step matrices (:meth:`KalmanObserver.set_matrices`). The estimate
        is untouched."""
        self.observer.set_matrices(A, B, K, fused)

    def set_prediction(self, A_seq: Array, B_seq: Array) -> None:
        """Time-varying prediction over the horizon (LTV MPC): step ``k+i`` uses
        ``A_seq[i]`` (Hp, na, na), ``B_seq[i]`` (Hp, na, m). Holds until the next call or
        :meth:`use_design`. See :meth:`CondensedMpc.set_prediction`."""
        self.mpc.set_prediction(A_seq, B_seq)

    def set_reference_offset(self, offset: Array | None) -> None:
        """Offsets (L, nz) added to the rows of every following ``step``'s reference window
        (row i to s(k+i); rows past the offset's end get its last row), or None to stop.
        Used by :class:`pycontroller.scheduling.ModelScheduler` for the deformation
        feedforward (references of u1, u18 = the quasi-static strain of the reference
        motion); the caller keeps it current every step."""
        self._ref_offset = None if offset is None else np.asarray(offset, dtype=float)

    def reset(self, x0: Array | None = None) -> None:
        """Restart the observer at ``x0`` (n,) absolute, zero disturbances."""
        self.observer.reset(x0)
        self._tau_prev = self.design.model.base.tau_e.copy()

    @property
    def x_hat(self) -> Array:
        """(n,) absolute plant-state estimate x(k|k)."""
        return self.observer.x_abs

    @property
    def q_hat(self) -> Array:
        """(2,) estimated crank angles [rad] (absolute), from the design's state layout."""
        layout = self.design.linear.layout
        if layout is None:
            raise ValueError("the controller's linear model has no state layout")
        obs = self.observer
        return obs._x_e[layout.q] + obs.x_dev[layout.q]

    @property
    def disturbance_estimate(self) -> Array:
        """Estimated output disturbances (integrated outputs) then torque offsets [N m]."""
        return self.observer.disturbances

    def estimate_into(self, out: Array) -> Array:
        """Write :attr:`x_hat` (n,) then :attr:`disturbance_estimate` into ``out`` (na,)
        without making arrays (a master recording them per step) and return ``out``."""
        return self.observer.estimate_into(out)

    def step(self, y_meas: Array, reference: Array,
             tau_applied_prev: Array | None) -> tuple[Array, StepInfo]:
        """One control period.

        Args:
            y_meas: (p,) measured outputs ``[u1, u18, q1, q2]`` at time k [rad, absolute].
            reference: (nz,) set-point ``s(k)`` or (L, nz) window ``s(k), s(k+1), ...``
                (``[0, 0, q1D, q2D]``, then the end effector's reference ``[x, y]`` [m] in the
                design's linear frame when the MPC weighs it).
            tau_applied_prev: (m,) torque actually applied over [k-1, k] [N m]; None on the
                first step (the observer then skips its predict); None later means "what I
                commanded last" is taken as applied. With a ``design_delay`` or a
                ``drive_time_constant`` it is the torque commanded at k-1 (after any
                clipping): the design model delays it and holds the earlier ones itself.

        Returns:
            ``(tau, info)``: (m,) torque to apply over [k, k+1] [N m], never NaN; and a
            :class:`StepInfo`.

        Raises:
            ValueError: non-finite ``y_meas`` or ``tau_applied_prev`` (nothing is updated).
        """
        t0 = _clock()
        y_arr = y_meas if type(y_meas) is np.ndarray else np.asarray(y_meas, dtype=float)
        # (a finite sum of squares means finite entries; the elementwise test only when it is
        # not: np.vdot is one C call, cheaper than sum())
        if not math.isfinite(np.vdot(y_arr, y_arr)) and not np.all(np.isfinite(y_arr)):
            raise ValueError(f"non-finite measurement y = {y_arr}; the estimate is left as it was")
        if tau_applied_prev is not None:
            if type(tau_applied_prev) is not np.ndarray:
                tau_applied_prev = np.asarray(tau_applied_prev, dtype=float)
            if not math.isfinite(np.vdot(tau_applied_prev, tau_applied_prev)) and \
                    not np.all(np.isfinite(tau_applied_prev)):
                raise ValueError(f"non-finite applied torque {tau_applied_prev}")
        observer = self.observer
        if tau_applied_prev is None and observer.started:
            tau_applied_prev = self._tau_prev
        xa = observer.step(y_arr, tau_applied_prev)
        t1 = _clock()
        base = observer.model.base
        if tau_applied_prev is not None:
            self._tau_prev = np.asarray(tau_applied_prev, dtype=float)
        if self.shaper.lam > 0.0:
            z_now = (y_arr if self.settings.mpc.reference_from == "measurement"
                     else observer.z_estimate())
            model = observer.model
            if model.has_end_effector:  # the end effector is not measured: its estimate
                n_y = z_now.size
                z_now = np.concatenate([z_now, model.z_e[n_y:] + model.C_ctrl[n_y:] @ xa])
        else:
            z_now = None
        if self._ref_offset is not None:
            reference = _with_offset(np.asarray(reference, dtype=float), self._ref_offset)
        mpc = self.mpc
        T_dev = self.shaper(reference, z_now, out=mpc.reference_view(),
                            offset=observer.model.z_e)
        w_prev_dev = self._tau_prev - base.tau_e
        res = mpc.solve(xa, w_prev_dev, T_dev)
        tau = base.tau_e + w_prev_dev + res.dtau
        self._tau_prev = tau
        t2 = _clock()
        info = StepInfo(res.status, not res.status.startswith("fallback"), res.iterations,
                        res.slack, t1 - t0, t2 - t1, t2 - t0, observer.innovation.copy())
        return tau, info


def _with_offset(reference: Array, offset: Array) -> Array:
    """``reference`` (nz,) or (L, nz) plus ``offset`` (Lo, nz) row by row (the last offset row
    repeats); a (nz,) reference gets ``offset[0]``."""
    if reference.ndim == 1:
        return reference + offset[0]
    L = reference.shape[0]
    idx = np.minimum(np.arange(L), offset.shape[0] - 1)
    return reference + offset[idx]
