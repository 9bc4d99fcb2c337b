"""Controller construction from :class:`~cosim.settings.Settings`, and design schedules.

The controller is ``pycontroller.Controller`` (observer + MPC) with its nominal model; the
schedule decides which linear design it uses at each step:

- ``fixed``: one design at the home pose (or offset by ``design_dq1_deg, design_dq2_deg``):
  the paper.
- ``grid``: designs precomputed on a q1 x q2 grid (spacing ``schedule_step_deg``) covering the
  reference's range; the one nearest to the current pose is used (or, with
  ``schedule_interpolate``, the laws are blended bilinearly).
- ``path``: designs at poses along the reference, spaced ``schedule_step_deg`` apart (joint-space
  Euclidean distance); nearest one used (or blended along the path). Fewer designs than ``grid``
  for the same spacing.
- ``ltv``: time-varying prediction along the reference (designs along the path).

With ``model_bank`` > 0 the fixed design comes with a bank of designs on models whose Young's
modulus is scaled by ``model_bank_ratio ** i`` (:func:`build_bank`,
:mod:`pycontroller.model_bank`): the controller takes the design whose predictor has matched the
measured outputs best (plant-parameter identification; ``schedule`` 'fixed' only).

Every schedule but the plain fixed one is a :class:`pycontroller.scheduling.ModelScheduler` on a
:class:`~pycontroller.scheduling.PoseTable` of :func:`design_at` designs. The pose that selects
the design is the estimate ``q_hat`` or the set-point ``q_D(k)`` (``schedule_from``); the
estimate is kept across a change (one frame). :class:`DesignSchedule` is the hook a study can
replace: ``run(settings, schedule=...)``. The state layout (where ``q`` sits in the estimate,
how many outputs) comes from :func:`fmu_build.model.layout.layout_for`.
"""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache
from typing import TYPE_CHECKING, Protocol

import numpy as np

from cosim.memo import Memo, content_key, frozen
from cosim.settings import Settings
from fmu_build.model.layout import StateLayout, layout_for
from fmu_build.model.linear import Array
from fmu_build.model.mesh import DEFAULT_ELEMENTS
from fmu_build.numerics import one_blas_thread

if TYPE_CHECKING:  # pycontroller is imported lazily at run time (fast CLI start, --help)
    from cosim.scenarios import Scenario
    from fmu_build.model.params import Params
    from pycontroller import Controller, ControllerSettings, Design, LinearModel
    from pycontroller.model_bank import ModelBank
    from pycontroller.prediction import DiscreteModel
    from pycontroller.scheduling import ModelScheduler


def model_elements(s: Settings) -> tuple[int, ...]:
    """Mesh of the controller's design model (``model_elements``)."""
    from cosim.settings import parse_mesh

    return parse_mesh(s.model_elements)


def plant_elements(s: Settings) -> tuple[int, ...]:
    """Mesh of the plant (``plant_elements``; ``cosim.plant_fmu`` pairs the FMU with it)."""
    from cosim.settings import parse_mesh

    return parse_mesh(s.plant_elements)


def state_layout(s: Settings) -> StateLayout:
    """The state layout of the controller's model for ``s`` (``model_elements``)."""
    return layout_for(model_elements(s))


def controller_settings(s: Settings) -> ControllerSettings:
    """The pycontroller settings for ``s`` (Table IV tuning by default)."""
    from pycontroller import ControllerSettings, MpcSettings, NoiseSettings

    inf = math.inf
    lay = state_layout(s)
    m = lay.n_q  # one motor torque per crank

    def per_motor(v: float) -> tuple[float, ...]:
        return (v,) * m

    mpc = MpcSettings(
        Hp=s.Hp, Hc=s.Hc, w_tau=per_motor(s.w_tau), w_dtau=per_motor(s.w_dtau),
        w_z=(s.w_u1, s.w_u18, s.w_q1, s.w_q2), weight_convention=s.weight_convention,
        tau_min=per_motor(-s.tau_max if s.tau_max < inf else -inf),
        tau_max=per_motor(s.tau_max),
        dtau_min=per_motor(-s.dtau_max if s.dtau_max < inf else -inf),
        dtau_max=per_motor(s.dtau_max), T_ref=s.T_ref, lookahead=s.lookahead,
        w_ee=(s.w_ee, s.w_ee))
    return ControllerSettings(Ts=s.Ts, mpc=mpc,
                              noise=NoiseSettings(measurement_std=(s.obs_meas_std,) * lay.n_y),
                              design_delay=s.design_delay)


@lru_cache(maxsize=512)
@one_blas_thread()  # cached: computed as the runs that share it compute
def _linear(q1: float, q2: float, elements: tuple[int, ...] = DEFAULT_ELEMENTS,
            damping_scale: float = 1.0, e_scale: float = 1.0,
            m_scale: float = 1.0) -> LinearModel:
    from pycontroller.linear_model import plant_model

    if damping_scale == 1.0 and e_scale == 1.0 and m_scale == 1.0:
        return frozen(plant_model(np.array([q1, q2]), elements=elements))
    from fmu_build.model.params import DEFAULT_PARAMS as P

    return frozen(plant_model(np.array([q1, q2]), P.with_(alpha=P.alpha * damping_scale,
                                                          beta=P.beta * damping_scale,
                                                          E=P.E * e_scale, m=P.m * m_scale),
                              elements))


#: Designs built in this process, keyed by everything :meth:`Design.build` reads: the pose,
#: the mesh, the design model's damping scale and :meth:`Design.build_key` of the controller
#: settings (not the MPC's weights and horizons, which the design does not depend on). The
#: cached designs are read-only.
_DESIGNS: Memo[Design] = Memo(513)


def _design(q1: float, q2: float, csettings: ControllerSettings,
            elements: tuple[int, ...] = DEFAULT_ELEMENTS, damping_scale: float = 1.0,
            e_scale: float = 1.0, m_scale: float = 1.0) -> Design:
    from pycontroller import Design

    key = (q1, q2, elements, damping_scale, e_scale, m_scale, Design.build_key(csettings))
    return _DESIGNS.get(key, lambda: Design.build(_linear(q1, q2, elements, damping_scale,
                                                          e_scale, m_scale), csettings))


def clear_caches() -> None:
    """Forget every design, linearization, discretization and frozen-loop radius cached in
    this process (the next run builds them afresh; tests compare the two)."""
    _linear.cache_clear()
    for store in (_DESIGNS, _PLANTS, _RADII, _DISCRETE, _ANALYSIS, _PATH_POSES):
        store.clear()
    from cosim import trajectories

    trajectories.clear_caches()


def linear_model_at(q: Array, elements: tuple[int, ...] = DEFAULT_ELEMENTS) -> LinearModel:
    """Nominal linearization at pose ``q`` (2,) [rad] of the mesh ``elements`` (cached per
    process, read-only; the linearization at rest is the same for every formulation)."""
    return _linear(float(q[0]), float(q[1]), tuple(elements))


def _plant_key(s: Settings, q: Array, params: Params | None) -> tuple[object, ...]:
    """What :func:`plant_linear_at` depends on: pose, plant mesh and, with ``params``, the
    parameters and the formulation."""
    pose = (float(q[0]), float(q[1]), plant_elements(s))
    return pose if params is None else (*pose, repr(params), s.plant_formulation)


_PLANTS: Memo[LinearModel] = Memo(257)


def plant_linear_at(s: Settings, q: Array, params: Params | None = None) -> LinearModel:
    """The plant's linearization at pose ``q`` (2,) [rad]: its mesh (``plant_elements``), and
    ``params`` (default nominal; e.g. the run's plant mismatch). Its outputs are the gauges at
    the plant's own nodes, the same physical points as the model's. Cached per process by
    its inputs, read-only."""
    if params is None:
        return linear_model_at(q, plant_elements(s))
    from pycontroller.linear_model import plant_model

    return _PLANTS.get(_plant_key(s, q, params),
                       lambda: plant_model(np.asarray(q, dtype=float), params,
                                           plant_elements(s), s.plant_formulation))


def design_at(q: Array, csettings: ControllerSettings,
              elements: tuple[int, ...] = DEFAULT_ELEMENTS,
              damping_scale: float = 1.0, e_scale: float = 1.0,
              m_scale: float = 1.0) -> Design:
    """Nominal design (ZOH, augmentation, Kalman gain) at ``q`` on the mesh ``elements``
    (cached per process by everything the design depends on, read-only). ``damping_scale``
    multiplies the design model's Rayleigh damping (``alpha`` and ``beta``; the setting
    ``design_damping_scale``, 1: the nominal model); ``e_scale`` and ``m_scale`` its Young's
    modulus and mass per length (``design_E_scale``, ``design_m_scale``, and the model bank's
    designs, :func:`bank_scales`)."""
    return _design(float(q[0]), float(q[1]), csettings, tuple(elements), float(damping_scale),
                   float(e_scale), float(m_scale))


def settings_design_at(s: Settings, q: Array, e_factor: float = 1.0) -> Design:
    """:func:`design_at` ``q`` with the design model of ``s``: its mesh, damping scale, E and
    m scales (``e_factor`` multiplies E on top: a bank design)."""
    return design_at(q, controller_settings(s), model_elements(s), s.design_damping_scale,
                     s.design_E_scale * e_factor, s.design_m_scale)


def design_pose(s: Settings) -> Array:
    """Linearization pose of the fixed design [rad]: home + (design_dq1_deg, design_dq2_deg)."""
    from fmu_build.model.plant import home_q

    return home_q() + np.deg2rad([s.design_dq1_deg, s.design_dq2_deg])


def setpoint_table(s: Settings, sc: Scenario) -> Array:
    """The controller's set-points ``s(k)`` (rows of ``sc.q_D``, nz) [rad, m], absolute.

    ``[0, 0, q1D, q2D]`` (:meth:`Scenario.setpoints`), and with the end-effector term
    (``w_ee > 0``) two more columns: the end-effector reference mapped into the fixed design's
    linear frame, ``r = C(q_e) + J_e (q_D - q_e) + (C_D - C(q_D))`` with ``J_e = dC/dq`` at the
    design pose ``q_e`` (the model's own rows, :attr:`LinearModel.H_ee`). The linear model
    predicts ``C(q_e) + J_e (q - q_e) + dC/du u``, so the cost weighs
    ``J_e (q - q_D) + dC/du u + (C(q_D) - C_D)``: the end-effector error ``C - C_D`` to first
    order in the tracking error, without the second-order terms of the whole motion (which
    the fixed design's rows cannot represent). ``C_D`` is the time law's desired position;
    rows past the run repeat the final pose.
    """
    from cosim.trajectories import rigid_forward_kinematics

    base = sc.setpoints()
    if s.w_ee <= 0:
        return base
    lin = linear_model_at(design_pose(s), model_elements(s))
    assert lin.H_ee is not None and lin.ee_e is not None and lin.layout is not None
    q_e = lin.q_e
    J_e = lin.H_ee[:, lin.layout.q]
    fk = rigid_forward_kinematics(sc.q_D)
    C_D = fk.copy()
    C_D[:sc.C_D.shape[0]] = sc.C_D
    ee_ref = lin.ee_e[None, :] + (sc.q_D - q_e[None, :]) @ J_e.T + (C_D - fk)
    return np.hstack([base, ee_ref])


class DesignSchedule(Protocol):
    """Chooses the controller's design each step.

    Attributes:
        current: index of the design in use (recorded per step; 0 when there is one design).
    """

    current: int

    def prepare(self, ctrl: Controller) -> None:
        """Called once before the loop (e.g. to bind precomputed designs to ``ctrl``)."""

    def select(self, k: int, t: float, q_hat: Array, q_ref: Array) -> Design | None:
        """Design to use from step ``k`` on, or None to keep the current one.

        Args:
            k: step index. t: time [s]. q_hat: (2,) estimated pose [rad].
            q_ref: (2,) set-point pose q_D(k) [rad].
        """


class FixedSchedule:
    """One design for the whole run (the paper)."""

    current = 0

    def prepare(self, ctrl: Controller) -> None:
        """Nothing to prepare."""

    def select(self, k: int, t: float, q_hat: Array, q_ref: Array) -> None:
        """Always keep the current design."""
        return None


def grid_poses(q_ref: Array, step: float) -> Array:
    """q1 x q2 grid (spacing ``step`` [rad]) covering the range of ``q_ref`` (N, 2)."""
    axes = []
    for j in range(2):
        lo, hi = float(q_ref[:, j].min()), float(q_ref[:, j].max())
        n = max(1, int(math.ceil((hi - lo) / step - 1e-9)))
        axes.append(np.linspace(lo, hi, n + 1) if hi > lo else np.array([lo]))
    g1, g2 = np.meshgrid(*axes, indexing="ij")
    return np.column_stack([g1.ravel(), g2.ravel()])


def path_poses(q_ref: Array, step: float) -> Array:
    """Poses along ``q_ref`` (N, 2), consecutive ones ``step`` [rad] apart (plus both ends); a
    new array (memoized per process by the content of ``q_ref`` and ``step``: a loop over the
    reference's rows, ~10 ms, once per run and path before)."""
    q_ref = np.ascontiguousarray(q_ref, dtype=float)
    return _PATH_POSES.get(content_key(q_ref, extra=float(step)),
                           lambda: _path_poses(q_ref, step)).copy()


_PATH_POSES: Memo[Array] = Memo(257)


def _path_poses(q_ref: Array, step: float) -> Array:
    poses = [q_ref[0]]
    for q in q_ref[1:]:
        if np.linalg.norm(q - poses[-1]) >= step:
            poses.append(q)
    if np.linalg.norm(q_ref[-1] - poses[-1]) > 0.25 * step:
        poses.append(q_ref[-1])
    return np.array(poses)


def design_count(s: Settings) -> int:
    """Number of controller designs the schedule of ``s`` builds before the first step."""
    if s.schedule == "fixed":
        return 1
    keep = ("scenario", "duration", "Ts", "dq1_deg", "dq2_deg", "ramp_time", "T", "order",
            "C0_x", "C0_y", "Cf_x", "Cf_y", "schedule", "schedule_step_deg")
    return _design_count(dataclasses.replace(Settings(), **{k: getattr(s, k) for k in keep}))


@lru_cache(maxsize=256)
def _design_count(s: Settings) -> int:
    """:func:`design_count` of settings that differ from the defaults only where the reference
    poses and the schedule are concerned (cached: the cartesian reference costs ~0.2 s)."""
    from cosim.scenarios import build

    sc = build(s)
    q_ref = sc.q_D[:sc.n_steps + 1]
    step = math.radians(s.schedule_step_deg)
    if s.schedule == "grid":
        n = 1
        for j in range(2):  # the grid's size without building it (it may be huge)
            span = float(q_ref[:, j].max() - q_ref[:, j].min())
            n *= max(1, int(math.ceil(span / step - 1e-9))) + 1 if span > 0 else 1
        return n
    return len(path_poses(q_ref, step))


def check_schedule_size(s: Settings) -> None:
    """Raise ``SettingsError`` if the schedule of ``s`` would build more than
    ``cosim.settings.MAX_DESIGNS`` designs (checked before anything runs)."""
    from cosim.settings import MAX_DESIGNS, SettingsError

    n = design_count(s)
    if n > MAX_DESIGNS:
        raise SettingsError(f"schedule={s.schedule} with schedule_step_deg = "
                            f"{s.schedule_step_deg:g} needs {n} designs, more than the limit "
                            f"of {MAX_DESIGNS}: use a larger schedule_step_deg")


def build_schedule(s: Settings, q_ref: Array, qdd_ref: Array | None = None) -> DesignSchedule:
    """The schedule of ``s`` for the reference poses ``q_ref`` (N, 2) [rad].

    Args:
        qdd_ref: (N, 2) reference joint accelerations [rad/s^2]; needed (only) with
            ``deformation_ff``.

    Raises:
        ValueError: ``deformation_ff`` without ``qdd_ref``.
    """
    if s.schedule == "fixed" and not s.deformation_ff:
        return FixedSchedule()
    if s.deformation_ff and qdd_ref is None:
        raise ValueError("the deformation feedforward needs the reference accelerations qdd_ref")
    return model_scheduler(s, q_ref, qdd_ref if s.deformation_ff else None)


def model_scheduler(s: Settings, q_ref: Array, qdd_ref: Array | None = None) -> ModelScheduler:
    """The :class:`~pycontroller.scheduling.ModelScheduler` of ``s``: designs at the poses of
    its schedule (:func:`grid_poses`, :func:`path_poses`, or the fixed design pose), in the mode
    it asks for (nearest, interpolated or LTV), with the deformation feedforward if ``qdd_ref``
    (N, 2) [rad/s^2] is given."""
    from pycontroller.scheduling import ModelScheduler, PoseTable

    step = math.radians(s.schedule_step_deg)
    if s.schedule == "fixed":
        poses = design_pose(s)[None, :]
    elif s.schedule == "grid":
        poses = grid_poses(q_ref, step)
    else:
        poses = path_poses(q_ref, step)
    axes = (np.unique(poses[:, 0]), np.unique(poses[:, 1])) if s.schedule == "grid" else None
    table = PoseTable.build(poses, lambda q: settings_design_at(s, q),
                            "grid" if s.schedule == "grid" else "path", axes)
    mode = "ltv" if s.schedule == "ltv" else (
        "interpolated" if s.schedule_interpolate and s.schedule != "fixed" else "nearest")
    return ModelScheduler(table, mode, s.schedule_from, q_ref=q_ref, qdd_ref=qdd_ref)


def build_controller(s: Settings, q_start: Array) -> Controller:
    """Controller with the fixed design of ``s``, estimate started at rest at ``q_start``."""
    from pycontroller import Controller

    return Controller(fixed_design(s), controller_settings(s),
                      x0=state_layout(s).join(q=q_start))


def fixed_design(s: Settings) -> Design:
    """The fixed design of ``s``: at :func:`design_pose`, on the model mesh, with the design
    model's damping, E and m scales (cached per process, read-only)."""
    return settings_design_at(s, design_pose(s))


def bank_scales(s: Settings) -> tuple[float, ...]:
    """Young's-modulus scales of the model bank's designs: ``model_bank_ratio ** i`` for
    ``i = -model_bank .. model_bank`` (the middle one, 1, is the fixed design); empty when
    ``model_bank`` is 0 (no bank)."""
    n = s.model_bank
    return tuple(float(s.model_bank_ratio ** i) for i in range(-n, n + 1)) if n else ()


def build_bank(s: Settings, q_start: Array, ctrl: Controller | None = None
               ) -> ModelBank | None:
    """The model bank of ``s`` (``model_bank`` > 0), or None: the fixed design at each of
    :func:`bank_scales` (cached per process like every design), the nominal one active,
    every predictor started at rest at ``q_start``; with ``ctrl``, the QP data of every
    design prepared for it (:meth:`~pycontroller.model_bank.ModelBank.prepare`)."""
    scales = bank_scales(s)
    if not scales:
        return None
    from pycontroller.model_bank import ModelBank

    cs = controller_settings(s)
    q = design_pose(s)
    designs = [settings_design_at(s, q, e) for e in scales]
    bank = ModelBank(designs, active=s.model_bank, Ts=s.Ts, memory=s.model_bank_memory,
                     switch_ratio=s.model_bank_switch, measurement_std=cs.noise.measurement_std,
                     x0=state_layout(s).join(q=q_start), warmup=s.model_bank_warmup)
    if ctrl is not None:
        bank.prepare(ctrl)
    return bank


def frozen_spectral_radius(s: Settings, q_design: Array, q_plant: Array,
                           params: Params | None = None, delay: float | None = None) -> float:
    """Spectral radius of the unconstrained loop: controller (model mesh) designed at
    ``q_design``, the plant (its own mesh, :func:`plant_linear_at`, with ``params``: default
    nominal) linearized at ``q_plant`` (both [rad]) with the actuation ``delay`` [s] (default
    ``s.actuation_delay``; > 0: the exact delayed discretization,
    :func:`pycontroller.closed_loop.delayed_loop_matrix`); > 1 means the frozen loop is
    unstable.

    Cached per process, keyed by every controller setting, the design pose, the model mesh
    and its damping scale, the plant's pose, mesh, parameters and formulation and the delay
    (a float: nothing to share by reference)."""
    d = s.actuation_delay if delay is None else float(delay)
    key = (repr(controller_settings(s)), float(q_design[0]), float(q_design[1]),
           model_elements(s), float(s.design_damping_scale), float(s.design_E_scale),
           float(s.design_m_scale), _plant_key(s, q_plant, params), d)
    from pycontroller.closed_loop import closed_loop_matrix, delayed_loop_matrix, spectral_radius

    if d > 0:
        return _RADII.get(key, lambda: float(spectral_radius(delayed_loop_matrix(
            _analysis_controller(s, key[:7]), plant_linear_at(s, q_plant, params), d))))
    return _RADII.get(key, lambda: float(spectral_radius(closed_loop_matrix(
        _analysis_controller(s, key[:7]), _plant_discrete(s, q_plant, params)))))


_RADII: Memo[float] = Memo(4097)
_ANALYSIS: Memo[Controller] = Memo(65, freeze=False)


def _analysis_controller(s: Settings, key: tuple[object, ...]) -> Controller:
    """The controller :func:`frozen_spectral_radius` reads the gains of (never stepped and
    never handed out: the same one serves every plant it is checked against), per ``key``
    (every controller setting, the design pose, the model mesh, its damping scale)."""
    from pycontroller import Controller

    def build() -> Controller:
        _, q1, q2, mesh, damping, e_scale, m_scale = key
        cs = controller_settings(s)
        return Controller(design_at(np.array([q1, q2]), cs, mesh, damping, e_scale, m_scale),
                          cs)

    return _ANALYSIS.get(key, build)


_DISCRETE: Memo[DiscreteModel] = Memo(257)


def _plant_discrete(s: Settings, q: Array, params: Params | None) -> DiscreteModel:
    """ZOH discretization at ``s.Ts`` of :func:`plant_linear_at` (cached like it, read-only)."""
    from pycontroller.prediction import discretize

    return _DISCRETE.get((_plant_key(s, q, params), s.Ts),
                         lambda: discretize(plant_linear_at(s, q, params), s.Ts))
