"""Settings of one co-simulation run: one flat, frozen, hashable object.

A run is a pure function of its :class:`Settings` (``cosim.master.run``): studies build many
settings, run them in parallel processes and cache the results by :func:`settings_hash`.

Settings come from the defaults, then a TOML file (``--config``, flat ``key = value`` pairs or
tables whose keys are merged flat), then ``--set key=value`` pairs, in that order; every source
is checked against the field list here, so a typo fails before anything runs.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import pathlib
import tomllib
import types
import typing
from dataclasses import dataclass, field
from typing import Any

from cosim.plant_integrator import SETTINGS as INTEGRATOR_SETTINGS
from cosim.plant_integrator import problem as integrator_problem
from fmu_build.model.formulations import names as formulation_names
from fmu_build.model.mesh import DEFAULT_ELEMENTS, MAX_ELEMENTS
from fmu_build.model.mesh import parse_elements as parse_mesh

ROOT = pathlib.Path(__file__).resolve().parent.parent
DEFAULT_FMU = ROOT / "dist" / "FlexibleFiveBar.fmu"

SCENARIOS: dict[str, str] = {
    "observer": "impulsive torques from rest at home, open loop; true vs estimated states "
                "(paper Fig. 2-5)",
    "joint": "q1 +45 deg and q2 +30 deg at constant speed in 0.5 s, then hold; 1 s "
             "(paper Fig. 8-10)",
    "cartesian": "C along the straight line (-0.1, 0.46) -> (0.4, 0.46) m in T s, polynomial "
                 "time law of order 3/5/7 (paper Fig. 17-24)",
}

SCHEDULES = ("fixed", "grid", "path", "ltv")
WEIGHT_CONVENTIONS = ("matlab", "unsquared")
#: The FMU's formulations, from the model's registry (the first is the default).
FORMULATIONS: tuple[str, ...] = formulation_names()
SCHEDULE_SOURCES = ("estimate", "reference")
INF = math.inf

_TOL = INTEGRATOR_SETTINGS["plant_integrator_tol"][1]
_HMIN = INTEGRATOR_SETTINGS["plant_integrator_hmin"][1]
#: Longest run [steps]: the record keeps about 1 kB per step in memory (118 columns of float64)
#: and about 1.3 kB per step in the CSV, so 600 000 steps (10 min at Ts = 1 ms) is ~0.6 GB.
MAX_STEPS = 600_000
#: Most controller designs a schedule may build before the first step (``grid``, ``path``,
#: ``ltv``): each takes 0.15-0.4 s on one core, so 300 designs is 1-2 min of setup. The
#: straight line's 5 deg q1 x q2 grid needs 289.
MAX_DESIGNS = 300
#: Most bank models on each side of the fixed design (``model_bank``): 2 n + 1 predictors are
#: stepped every period (about 1 µs each in one batched product) and each design takes
#: 0.15-0.4 s to build.
MAX_BANK = 10
#: Longest actuation or design delay [samples of Ts]: the master queues that many torques
#: and the design model holds that many (two states each); beyond one or two samples every
#: design of the bench has lost stability long before (docs/controller.md, "Actuation delay").
MAX_DELAY_SAMPLES = 10


@dataclass(frozen=True)
class Allowed:
    """The values one setting accepts; every field of :class:`Settings` declares its own.

    Numbers must be finite unless ``inf_ok`` (then ``+inf`` means "no limit"); NaN is never
    accepted. ``lo``/``hi`` bound the value (excluded when ``lo_open``/``hi_open``); a non-empty
    ``choices`` lists the only accepted values instead.
    """

    lo: float = -INF
    hi: float = INF
    lo_open: bool = False
    hi_open: bool = False
    inf_ok: bool = False
    choices: tuple[Any, ...] = ()

    def describe(self, integer: bool = False) -> str:
        """The accepted values in words, e.g. ``"a finite number > 0"``, ``"one of 3, 5, 7"``."""
        if self.choices:
            return "one of " + ", ".join(str(c) for c in self.choices)
        parts = []
        if self.lo > -INF:
            parts.append(f"{'>' if self.lo_open else '>='} {self.lo:g}")
        if self.hi < INF:
            parts.append(f"{'<' if self.hi_open else '<='} {self.hi:g}")
        kind = "an integer" if integer else ("a number" if self.inf_ok else "a finite number")
        text = " ".join([kind, " and ".join(parts)]) if parts else kind
        return text + " or inf" if self.inf_ok else text

    def problem(self, value: Any) -> str | None:
        """Why ``value`` is not accepted (``"must be ..."``), None if it is."""
        if self.choices:
            return None if value in self.choices else f"must be {self.describe()}"
        if isinstance(value, bool) or not isinstance(value, int | float):
            return None  # booleans and free strings: their type is checked when coerced
        integer = isinstance(value, int)
        if value == INF and self.inf_ok:
            return None
        bad = isinstance(value, float) and not math.isfinite(value)  # NaN, -inf, inf
        if not bad:
            bad = value <= self.lo if self.lo_open else value < self.lo
            bad = bad or (value >= self.hi if self.hi_open else value > self.hi)
        return f"must be {self.describe(integer)}" if bad else None


def one_of(*choices: Any) -> Allowed:
    """Exactly one of ``choices``."""
    return Allowed(choices=tuple(choices))


#: Any finite number.
FINITE = Allowed()
#: A finite number > 0.
POSITIVE = Allowed(lo=0.0, lo_open=True)
#: A number > 0, or inf for "no limit".
POSITIVE_OR_INF = Allowed(lo=0.0, lo_open=True, inf_ok=True)
#: A finite number >= 0.
NON_NEGATIVE = Allowed(lo=0.0)
#: A rotation of at most half a turn either way [deg].
HALF_TURN = Allowed(lo=-180.0, hi=180.0)
#: A horizon [samples].
HORIZON = Allowed(lo=1, hi=200)
#: The default mesh, as a setting.
DEFAULT_MESH = ",".join(map(str, DEFAULT_ELEMENTS))


@dataclass(frozen=True)
class MeshAllowed(Allowed):
    """A mesh ``n1,n2,n3,n4`` (:func:`parse_mesh`)."""

    def describe(self, integer: bool = False) -> str:
        """The accepted values in words."""
        return f"four integers n1,n2,n3,n4 in 1..{MAX_ELEMENTS}"

    def problem(self, value: Any) -> str | None:
        """Why ``value`` is not a mesh, None if it is."""
        try:
            parse_mesh(value)
        except ValueError as exc:
            return str(exc).split(", got")[0]
        return None


#: A mesh setting.
MESH = MeshAllowed()


#: The scenarios with a controller in the loop (the observer scenario runs open loop).
CLOSED_LOOP = ("joint", "cartesian")
JOINT, CARTESIAN, OBSERVER = ("joint",), ("cartesian",), ("observer",)


def _f(default: Any, help_: str, allowed: Allowed | None = None,
       scenarios: tuple[str, ...] | None = None) -> Any:
    """A field with its help, its :class:`Allowed` values and the scenarios it applies to
    (None: every scenario)."""
    return field(default=default, metadata={"help": help_, "allowed": allowed,
                                            "scenarios": scenarios})


@dataclass(frozen=True)
class Settings:
    """Every setting of a run (units in the help strings; ``python -m cosim --help`` lists them).

    The paper's Table IV tuning and MATLAB's weight convention are the defaults. Each field
    states the values it accepts (:class:`Allowed`); :func:`validate` checks them and the
    relations between fields.
    """

    scenario: str = _f("joint", "scenario: " + ", ".join(SCENARIOS), one_of(*SCENARIOS))
    duration: float = _f(-1.0, "test length [s]; < 0: scenario default (observer 1, joint 1, "
                               "cartesian T + 0.2)", FINITE)
    Ts: float = _f(1e-3, "control period = FMU communication step [s]",
                   Allowed(lo=0.0, lo_open=True, hi=0.1))
    # joint scenario
    dq1_deg: float = _f(45.0, "q1 rotation [deg]", HALF_TURN, scenarios=JOINT)
    dq2_deg: float = _f(30.0, "q2 rotation [deg]", HALF_TURN, scenarios=JOINT)
    ramp_time: float = _f(0.5, "duration of the constant-speed ramps [s]", POSITIVE,
                          scenarios=JOINT)
    # cartesian scenario
    T: float = _f(1.0, "motion time [s]", POSITIVE, scenarios=CARTESIAN)
    order: int = _f(3, "polynomial time-law order (3, 5 or 7)", one_of(3, 5, 7),
                    scenarios=CARTESIAN)
    C0_x: float = _f(-0.100, "start x [m]", FINITE, scenarios=CARTESIAN)
    C0_y: float = _f(0.460, "start y [m]", FINITE, scenarios=CARTESIAN)
    Cf_x: float = _f(0.400, "end x [m]", FINITE, scenarios=CARTESIAN)
    Cf_y: float = _f(0.460, "end y [m]", FINITE, scenarios=CARTESIAN)
    # observer scenario
    impulse: float = _f(0.5, "impulse torque amplitude [N m] (tau1 +a on 0-10 ms, "
                             "tau2 -a on 20-30 ms)", FINITE, scenarios=OBSERVER)
    # controller
    Hp: int = _f(10, "prediction horizon [samples]", HORIZON, scenarios=CLOSED_LOOP)
    Hc: int = _f(5, "control horizon [samples], 1 <= Hc <= Hp", HORIZON, scenarios=CLOSED_LOOP)
    w_u1: float = _f(3000.0, "weight on u1", NON_NEGATIVE, scenarios=CLOSED_LOOP)
    w_u18: float = _f(2000.0, "weight on u18", NON_NEGATIVE, scenarios=CLOSED_LOOP)
    w_q1: float = _f(4000.0, "weight on q1", NON_NEGATIVE, scenarios=CLOSED_LOOP)
    w_q2: float = _f(7000.0, "weight on q2", NON_NEGATIVE, scenarios=CLOSED_LOOP)
    w_tau: float = _f(0.1, "weight on each torque (w_tau or w_dtau > 0: the QP must be "
                           "strictly convex)", NON_NEGATIVE, scenarios=CLOSED_LOOP)
    w_dtau: float = _f(0.1, "weight on each torque increment", NON_NEGATIVE, scenarios=CLOSED_LOOP)
    w_ee: float = _f(0.0, "weight on each end-effector coordinate error C - C_D (x and y) "
                          "[per m]; 0 (default): the cost weighs u1, u18, q1, q2 only, as in the "
                          "paper; > 0 adds the end effector to the controlled outputs (schedule "
                          "'fixed' only)", NON_NEGATIVE, scenarios=CLOSED_LOOP)
    weight_convention: str = _f("matlab", "weights enter squared ('matlab') or as given "
                                          "('unsquared')", one_of(*WEIGHT_CONVENTIONS),
                                scenarios=CLOSED_LOOP)
    lookahead: bool = _f(True, "reference lookahead (future set-points over the horizon)",
                         scenarios=CLOSED_LOOP)
    T_ref: float = _f(0.0, "reference-trajectory time constant, paper Eq. 10 [s]; 0 = set-point",
                      NON_NEGATIVE, scenarios=CLOSED_LOOP)
    tau_max: float = _f(INF, "torque bound |tau| <= tau_max [N m] (inf: none)", POSITIVE_OR_INF,
                        scenarios=CLOSED_LOOP)
    dtau_max: float = _f(INF, "torque increment bound per sample [N m] (inf: none)",
                         POSITIVE_OR_INF, scenarios=CLOSED_LOOP)
    design_dq1_deg: float = _f(0.0, "linearization pose of the fixed design: q1 = home + this "
                                    "[deg]", HALF_TURN)
    design_dq2_deg: float = _f(0.0, "linearization pose of the fixed design: q2 = home + this "
                                    "[deg]", HALF_TURN)
    schedule: str = _f("fixed", "controller design: 'fixed' (one design, the paper), 'grid' "
                                "(designs on a q1 x q2 grid over the reference's range), 'path' "
                                "(designs along the reference); nearest one is used; 'ltv' "
                                "(time-varying prediction along the reference over the "
                                "horizon, path designs, pycontroller.scheduling); at most "
                                f"{MAX_DESIGNS} designs", one_of(*SCHEDULES), scenarios=CLOSED_LOOP)
    schedule_step_deg: float = _f(5.0, "grid/path spacing of the design poses [deg]", POSITIVE,
                                  scenarios=CLOSED_LOOP)
    schedule_from: str = _f("estimate", "pose that selects the design: 'estimate' or "
                                        "'reference'", one_of(*SCHEDULE_SOURCES),
                            scenarios=CLOSED_LOOP)
    schedule_interpolate: bool = _f(False, "grid/path: blend the models and MPC laws of the "
                                           "neighbouring design poses instead of the nearest "
                                           "(pycontroller.scheduling)", scenarios=CLOSED_LOOP)
    obs_meas_std: float = _f(1e-5, "observer's measurement-noise std on u1, u18, q1, q2 [rad] "
                                   "(Kalman tuning; 1e-6 makes the fixed design diverge)",
                             POSITIVE)
    design_damping_scale: float = _f(1.0, "Rayleigh damping (alpha and beta) of the "
                                          "controller's design model / nominal: more damping "
                                          "than the plant's widens the observer's and the "
                                          "law's resonances (robustness to frequency error); "
                                          "1: the nominal model", POSITIVE)
    design_E_scale: float = _f(1.0, "Young's modulus of the controller's design model / "
                                    "nominal (e.g. the plant's own: the controller perfect "
                                    "identification would give; 1: the nominal model)",
                               POSITIVE)
    design_m_scale: float = _f(1.0, "mass per length of the controller's design model / "
                                    "nominal (1: the nominal model)", POSITIVE)
    deformation_ff: bool = _f(False, "references of u1, u18 = quasi-static strain of the "
                                     "reference acceleration at the pose instead of 0 "
                                     "(pycontroller.scheduling; beyond the paper)",
                              scenarios=CLOSED_LOOP)
    model_bank: int = _f(0, "models on each side of the fixed design in the identifying "
                            "model bank: designs with E x model_bank_ratio^i, i = -n..n; the "
                            "controller takes the one whose predictor matches the measured "
                            "outputs best (pycontroller.model_bank; schedule 'fixed' only; "
                            "0: off)", Allowed(lo=0, hi=MAX_BANK), scenarios=CLOSED_LOOP)
    model_bank_ratio: float = _f(1.05, "ratio of Young's moduli of neighbouring bank models "
                                       "(> 1)", Allowed(lo=1.0, lo_open=True, hi=2.0),
                                 scenarios=CLOSED_LOOP)
    model_bank_memory: float = _f(0.1, "forgetting time of the bank's prediction-error "
                                        "scores [s]", POSITIVE, scenarios=CLOSED_LOOP)
    model_bank_warmup: float = _f(0.05, "no bank switch before this time from the start [s]",
                                  NON_NEGATIVE, scenarios=CLOSED_LOOP)
    model_bank_switch: float = _f(2.0, "the controller switches to the best bank model when "
                                        "the active model's score exceeds the best one's by "
                                        "this factor (>= 1; hysteresis)", Allowed(lo=1.0),
                                  scenarios=CLOSED_LOOP)
    # plant (FMU instance) mismatch and integrator
    plant_E_scale: float = _f(1.0, "plant Young's modulus / nominal (controller keeps nominal)",
                              POSITIVE)
    plant_m_scale: float = _f(1.0, "plant mass per length / nominal", POSITIVE)
    plant_alpha_scale: float = _f(1.0, "plant Rayleigh alpha / nominal", NON_NEGATIVE)
    plant_beta_scale: float = _f(1.0, "plant Rayleigh beta / nominal", NON_NEGATIVE)
    plant_integrator_tol: float = _f(-1.0, "the plant FMU's integrator_tol (error-control "
                                           f"tolerance, {_TOL[0]:g} .. {_TOL[1]:g}); < 0: the "
                                           "FMU's default", FINITE)
    plant_integrator_hmin: float = _f(-1.0, "the plant FMU's integrator_hmin (substeps this "
                                            "short are accepted whatever their error, "
                                            f"{_HMIN[0]:g} .. {_HMIN[1]:g}; 0: none) [s]; < 0: "
                                            "the FMU's default", FINITE)
    # plant and controller model (docs/cosim.md, "Plant and controller model")
    plant_elements: str = _f(DEFAULT_MESH, "plant mesh: beam elements per link n1,n2,n3,n4 "
                                           f"(each 1..{MAX_ELEMENTS}); the FMU of that mesh is "
                                           "found or built once (cosim.plant_fmu)", MESH)
    plant_formulation: str = _f(FORMULATIONS[0], "plant (FMU) equations: " + ", ".join(
                                f"'{n}'" for n in FORMULATIONS) + " (the first is the paper's)",
                                one_of(*FORMULATIONS))
    model_elements: str = _f(DEFAULT_MESH, "mesh of the controller's design model (observer "
                                           "and MPC), n1,n2,n3,n4", MESH)
    # noise
    torque_noise: bool = _f(False, "add white torque noise on each motor")
    torque_psd: float = _f(1e-4, "torque-noise PSD [N^2 m^2 s]; variance PSD / Ts per sample",
                           POSITIVE)
    meas_noise_std: float = _f(0.0, "measurement noise std on u1, u18, q1, q2 [rad]",
                               NON_NEGATIVE)
    seed: int = _f(0, "seed of the noise sequences", Allowed(lo=0))
    # real-time implementation (docs/cosim.md, "Actuation delay")
    actuation_delay: float = _f(0.0, "the torque computed from y(t_k) acts from t_k + this "
                                     "[s], the previous one held before (0: the paper's "
                                     f"ideal loop; at most {MAX_DELAY_SAMPLES} Ts)",
                                NON_NEGATIVE)
    actuation_delay_measured: bool = _f(False, "each step's torque acts after that step's "
                                               "measured controller time (t_controller, at "
                                               "most Ts) instead of actuation_delay (which "
                                               "must then be 0)")
    design_delay: float = _f(0.0, "actuation delay the controller's design model includes "
                                  "[s] (pycontroller.delay; 0: none, the paper's design; at "
                                  f"most {MAX_DELAY_SAMPLES} Ts)", NON_NEGATIVE)
    encoder_counts: int = _f(0, "crank encoders' counts per revolution (lines x 4 with "
                                "quadrature), zeroed at the start pose; the observer sees "
                                "the counted angle (0: ideal)", Allowed(lo=0, hi=2 ** 32))
    gauge_adc_bits: int = _f(0, "strain-gauge ADC resolution [bits] over +-gauge_range, "
                                "saturating (0: ideal)", Allowed(lo=0, hi=32))
    gauge_range: float = _f(0.05, "strain-gauge channels' full scale +- [rad]", POSITIVE)
    gauge_offset: float = _f(0.0, "offset added to both strain-gauge channels [rad]", FINITE)
    gauge_filter_hz: float = _f(0.0, "strain-gauge anti-alias filter: first-order cut-off "
                                     "[Hz] (0: none)", NON_NEGATIVE)
    torque_dac_bits: int = _f(0, "drives' torque command resolution [bits] over "
                                 "+-torque_range, saturating; the controller is told the "
                                 "quantized torque (0: ideal)", Allowed(lo=0, hi=32))
    torque_range: float = _f(5.0, "drives' torque command full scale +- [N m]", POSITIVE)
    # execution
    realtime: bool = _f(False, "pace the loop against the wall clock at 1/Ts, count misses")
    observer_bound: float = _f(0.05, "stop if |y - y_hat| exceeds this on any channel [rad]",
                               POSITIVE_OR_INF)
    elastic_bound: float = _f(0.05, "stop if |u1| or |u18| exceeds this (divergence) [rad]",
                              POSITIVE_OR_INF)
    joint_error_bound: float = _f(0.5, "stop if |qD - q| exceeds this on a joint [rad]",
                                  POSITIVE_OR_INF, scenarios=CLOSED_LOOP)
    k2_start: float = _f(0.9, "start of the k2 window [s] (paper Eq. 30: 0.9 s)", NON_NEGATIVE,
                         scenarios=CLOSED_LOOP)
    k2_end: float = _f(1.0, "end of the k2 window [s] (paper Eq. 30: 1 s)", NON_NEGATIVE,
                       scenarios=CLOSED_LOOP)
    frozen_check: bool = _f(True, "report the frozen-loop spectral radius at the final pose",
                            scenarios=CLOSED_LOOP)
    fmu: str = _f(str(DEFAULT_FMU), "path of the FMU (built by python -m fmu_build)")

    def replace(self, **changes: Any) -> Settings:
        """A copy with ``changes`` applied and validated (see :func:`validate`; the FMU's
        existence is checked when a run starts)."""
        s = dataclasses.replace(self, **changes)
        validate(s, check_fmu=False)
        return s


class SettingsError(ValueError):
    """Bad settings; the message says which and why."""


FIELDS: dict[str, dataclasses.Field[Any]] = {f.name: f for f in dataclasses.fields(Settings)}
_HINTS = typing.get_type_hints(Settings)


def field_help() -> list[tuple[str, str, str]]:
    """``(name, default, help)`` of every setting, in declaration order; the help ends with the
    accepted values where the field restricts them."""
    out = []
    for f in FIELDS.values():
        help_ = f.metadata.get("help", "")
        if f.metadata.get("scenarios"):
            help_ = f"{', '.join(f.metadata['scenarios'])}: {help_}"
        allowed = f.metadata.get("allowed")
        if allowed is not None and not allowed.choices:
            help_ += f"; {allowed.describe(_HINTS[f.name] is int)}"
        out.append((f.name, repr(f.default), help_))
    return out


def applies_to(name: str) -> tuple[str, ...]:
    """The scenarios the setting ``name`` applies to (its field's ``scenarios``; all if none
    are declared)."""
    return FIELDS[name].metadata.get("scenarios") or tuple(SCENARIOS)


def not_applying(scenario: str, keys: typing.Iterable[str]) -> list[str]:
    """The known settings among ``keys`` that do nothing in ``scenario`` (in their order)."""
    return [k for k in keys if k in FIELDS and scenario not in applies_to(k)]


def check_applies(scenario: str, keys: typing.Iterable[str]) -> None:
    """Refuse (:class:`SettingsError`, one line) settings given for ``scenario`` that do not
    apply to it, e.g. ``T`` (the cartesian scenario's) in a joint run."""
    bad = not_applying(scenario, keys)
    if bad:
        where = ", ".join(applies_to(bad[0]))
        more = f" (and {', '.join(map(repr, bad[1:]))})" if len(bad) > 1 else ""
        raise SettingsError(f"setting {bad[0]!r}{more} does not apply to the {scenario} "
                            f"scenario: it is a setting of {where} only; remove it")


def _coerce(name: str, value: Any) -> Any:
    tp = _HINTS[name]
    if isinstance(tp, types.UnionType):  # pragma: no cover - no unions declared
        tp = typing.get_args(tp)[0]
    try:
        if tp is bool:
            if isinstance(value, bool):
                return value
            if isinstance(value, str) and value.strip().lower() in ("1", "true", "yes", "on"):
                return True
            if isinstance(value, str) and value.strip().lower() in ("0", "false", "no", "off"):
                return False
            raise ValueError(value)
        if tp is int:
            if isinstance(value, bool):
                raise ValueError(value)
            if isinstance(value, float):
                if not value.is_integer():
                    raise ValueError(value)
                return int(value)
            return int(str(value).strip())
        if tp is float:
            if isinstance(value, bool):
                raise ValueError(value)
            return float(value)
        if tp is str:
            if isinstance(FIELDS[name].metadata.get("allowed"), MeshAllowed):
                try:  # one spelling per mesh (the settings hash keys runs by it)
                    return ",".join(map(str, parse_mesh(str(value))))
                except ValueError:
                    return str(value)  # validate() says why
            return str(value)
    except (TypeError, ValueError, OverflowError):
        raise SettingsError(f"setting {name!r} must be of type {tp.__name__}, got "
                            f"{value!r}") from None
    raise SettingsError(f"setting {name!r}: unsupported type {tp}")  # pragma: no cover


def _close_matches(name: str) -> str:
    import difflib

    m = difflib.get_close_matches(name, FIELDS, n=3)
    return f" (did you mean {', '.join(m)}?)" if m else ""


def default_duration(s: Settings) -> float:
    """Test length of ``s`` [s]: ``duration``, or the scenario's default when it is < 0
    (observer 1, joint 1, cartesian T + 0.2)."""
    if s.duration >= 0:
        return s.duration
    return s.T + 0.2 if s.scenario == "cartesian" else 1.0


def _fail(name: str, problem: str, value: Any) -> SettingsError:
    return SettingsError(f"setting {name!r} {problem}, got {value!r}")


def validate(s: Settings, check_fmu: bool = True) -> None:
    """Raise :class:`SettingsError` with a one-line message for settings that cannot run.

    Checks every field against its own :class:`Allowed` values, then the relations between
    fields: ``Hc <= Hp``; ``w_tau`` or ``w_dtau`` > 0 (strictly convex QP); a duration of at
    least one step and at most :data:`MAX_STEPS`; a non-empty k2 window; the joint test's poses,
    the fixed design's pose and the cartesian line can be assembled (elbow-out); with
    ``check_fmu``, that the FMU file exists (with another ``plant_elements`` and the default
    ``fmu``, the plant's FMU comes from ``cosim.plant_fmu``'s cache instead). The size of a
    design schedule (at most :data:`MAX_DESIGNS`) needs the sampled reference:
    ``cosim.control.check_schedule_size``, which the command line and ``cosim.master.run``
    call before anything runs. The pairing of plant and model is checked when the run starts
    (``cosim.plant_fmu.check_pairing``).
    """
    for name, f in FIELDS.items():
        allowed = f.metadata.get("allowed")
        value = getattr(s, name)
        problem = allowed.problem(value) if allowed is not None else None
        if problem is not None:
            raise _fail(name, problem, value)
    if s.Hc > s.Hp:
        raise SettingsError(f"control horizon Hc ({s.Hc}) must not exceed the prediction "
                            f"horizon Hp ({s.Hp})")
    if not (s.w_tau > 0 or s.w_dtau > 0):
        raise SettingsError("w_tau and w_dtau are both 0: the MPC's QP needs w_tau > 0 or "
                            "w_dtau > 0 to be strictly convex")
    if s.w_ee > 0 and s.schedule != "fixed":
        raise SettingsError(f"w_ee > 0 (end-effector term) needs schedule = 'fixed', got "
                            f"{s.schedule!r}: its reference is mapped into the fixed design's "
                            "linear frame")
    if s.model_bank > 0 and s.schedule != "fixed":
        raise SettingsError(f"model_bank > 0 needs schedule = 'fixed', got {s.schedule!r}: "
                            "the bank scales the fixed design's model")
    for name, (_, accepted) in INTEGRATOR_SETTINGS.items():
        problem = integrator_problem(getattr(s, name), accepted)
        if problem is not None:
            raise _fail(name, problem, getattr(s, name))
    if 0 <= s.duration < s.Ts:
        raise SettingsError(f"duration {s.duration} s is shorter than one step Ts = {s.Ts} s")
    steps = default_duration(s) / s.Ts
    if steps > MAX_STEPS:
        raise SettingsError(f"duration {default_duration(s):g} s at Ts = {s.Ts:g} s is "
                            f"{steps:.0f} steps, more than the limit of {MAX_STEPS}")
    for name in ("actuation_delay", "design_delay"):
        if getattr(s, name) > MAX_DELAY_SAMPLES * s.Ts * (1 + 1e-12):
            raise _fail(name, f"must be at most {MAX_DELAY_SAMPLES} Ts = "
                        f"{MAX_DELAY_SAMPLES * s.Ts:g} s", getattr(s, name))
    if s.actuation_delay_measured and s.actuation_delay > 0:
        raise SettingsError("actuation_delay_measured uses each step's measured time as the "
                            f"delay: actuation_delay must be 0, got {s.actuation_delay!r}")
    if s.k2_end <= s.k2_start:
        raise SettingsError(f"k2 window [{s.k2_start}, {s.k2_end}] s is empty")
    _check_poses(s)
    if check_fmu and not (s.plant_elements != DEFAULT_MESH and s.fmu == str(DEFAULT_FMU)):
        # (another plant mesh with the default fmu: its FMU comes from cosim.plant_fmu's cache)
        try:
            found = pathlib.Path(s.fmu).is_file()
        except (OSError, ValueError):
            found = False
        if not found:
            raise SettingsError(f"FMU not found at {s.fmu}: build it with "
                                "`.venv/bin/python -m fmu_build` (or `make fmu`)")


def _check_poses(s: Settings) -> None:
    """The poses a run will use can be assembled in the elbow-out mode."""
    import numpy as np

    from fmu_build.model.kinematics import KinematicsError, check_pose, inverse_kinematics
    from fmu_build.model.plant import home_q

    home = home_q()
    try:
        check_pose(home + np.deg2rad([s.design_dq1_deg, s.design_dq2_deg]))
    except KinematicsError as exc:
        raise SettingsError(f"design pose home + ({s.design_dq1_deg:g}, {s.design_dq2_deg:g}) "
                            f"deg: {exc}") from None
    if s.scenario == "joint":
        problem = _joint_move_problem(s.dq1_deg, s.dq2_deg)
        if problem:
            raise SettingsError(problem)
    if s.scenario == "cartesian":
        for label, C in (("start", (s.C0_x, s.C0_y)), ("end", (s.Cf_x, s.Cf_y))):
            try:
                inverse_kinematics(C)
            except KinematicsError as exc:
                raise SettingsError(f"cartesian {label} point {C} m: {exc}") from None
        problem = _line_problem(s.C0_x, s.C0_y, s.Cf_x, s.Cf_y)
        if problem:
            raise SettingsError(problem)


@functools.lru_cache(maxsize=256)
def _joint_move_problem(dq1_deg: float, dq2_deg: float) -> str | None:
    """Why the joint test's straight move home -> home + (dq1, dq2) deg cannot be assembled
    all the way (checked every 5 deg at most), or None."""
    import numpy as np

    from fmu_build.model.kinematics import KinematicsError, check_pose
    from fmu_build.model.plant import home_q

    dq = np.deg2rad([dq1_deg, dq2_deg])
    for frac in np.linspace(0.0, 1.0, 37):
        try:
            check_pose(home_q() + frac * dq)
        except KinematicsError as exc:
            return (f"joint move home + ({dq1_deg:g}, {dq2_deg:g}) deg leaves the workspace "
                    f"at {frac:.0%} of the way: {exc}")
    return None


@functools.lru_cache(maxsize=256)
def _line_problem(x0: float, y0: float, xf: float, yf: float) -> str | None:
    """Why the straight line (x0, y0) -> (xf, yf) [m] leaves the workspace (checked at 1/40 of
    its length), or None."""
    from fmu_build.model.kinematics import KinematicsError, inverse_kinematics

    for i in range(1, 40):
        f = i / 40
        C = (x0 + f * (xf - x0), y0 + f * (yf - y0))
        try:
            inverse_kinematics(C)
        except KinematicsError as exc:
            return (f"cartesian line ({x0:g}, {y0:g}) -> ({xf:g}, {yf:g}) m leaves the "
                    f"workspace at {f:.0%} of the way: {exc}")
    return None


def _flatten(d: dict[str, Any], out: dict[str, Any]) -> None:
    for k, v in d.items():
        if isinstance(v, dict):
            _flatten(v, out)
        else:
            if k in out:
                raise SettingsError(f"setting {k!r} given twice in the config file")
            out[k] = v


#: Largest config file read [bytes] (a settings file is a few hundred bytes).
MAX_CONFIG_BYTES = 1_000_000


def load_toml(path: str | pathlib.Path) -> dict[str, Any]:
    """Read a TOML config: flat ``key = value`` pairs; tables are merged flat.

    Raises:
        SettingsError: missing, unreadable, too large, not UTF-8 text, or not valid TOML.
    """
    if not str(path).strip():
        raise SettingsError("--config is empty: give a TOML file")
    p = pathlib.Path(path)
    if p.is_dir():
        raise SettingsError(f"config file {p} is a directory, not a TOML file")
    if not p.is_file():
        raise SettingsError(f"config file {p} not found")
    try:
        if p.stat().st_size > MAX_CONFIG_BYTES:
            raise SettingsError(f"config file {p} is larger than {MAX_CONFIG_BYTES} bytes: "
                                "not a settings file")
        raw = p.read_bytes()
    except OSError as exc:
        raise SettingsError(f"config file {p} cannot be read: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SettingsError(f"config file {p} is not UTF-8 text (byte {exc.start}): a binary "
                            "file?") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SettingsError(f"config file {p} is not valid TOML: {exc}") from None
    out: dict[str, Any] = {}
    _flatten(data, out)
    for k, v in out.items():
        problem = _toml_type_problem(k, v)
        if problem:
            raise SettingsError(f"config file {p}: setting {k!r} {problem}, got {v!r} "
                                f"(a TOML {_TOML_TYPES.get(type(v), type(v).__name__)})")
    return out


#: The TOML type of a parsed value, in words.
_TOML_TYPES = {bool: "boolean", int: "integer", float: "float", str: "string"}


def _toml_type_problem(name: str, value: Any) -> str | None:
    """Why the TOML value ``value`` has the wrong type for the setting ``name``, or None
    (unknown names: :func:`make_settings` refuses them). TOML is typed: an integer is a
    number, but a string is no number or boolean and a float no integer."""
    if name not in FIELDS:
        return None
    tp = _HINTS[name]
    if tp is bool:
        return None if isinstance(value, bool) else "must be a boolean (true or false)"
    if tp is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
        return None if ok else "must be an integer (no quotes, no decimal point)"
    if tp is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        return None if ok else "must be a number (no quotes; no limit is written inf)"
    return None if isinstance(value, str) else "must be a string (in quotes)"


def parse_assignments(pairs: list[str]) -> dict[str, str]:
    """``["key=value", ...]`` -> dict (values stay strings, coerced by :func:`make_settings`)."""
    out: dict[str, str] = {}
    for p in pairs:
        if "=" not in p:
            raise SettingsError(f"--set expects key=value, got {p!r}")
        k, v = p.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def make_settings(values: dict[str, Any] | None = None, base: Settings | None = None,
                  check_fmu: bool = True) -> Settings:
    """Settings from ``base`` (default: defaults) with ``values`` coerced and validated.

    Raises:
        SettingsError: unknown key (with close matches), wrong type, or inconsistent values.
    """
    kw: dict[str, Any] = {}
    for k, v in (values or {}).items():
        if k not in FIELDS:
            raise SettingsError(f"unknown setting {k!r}{_close_matches(k)}; "
                                "`python -m cosim --help` lists them")
        kw[k] = _coerce(k, v)
    s = dataclasses.replace(base or Settings(), **kw)
    validate(s, check_fmu=check_fmu)
    return s


def to_dict(s: Settings) -> dict[str, Any]:
    """Plain dict of the settings (JSON-safe: inf/nan become strings)."""
    out: dict[str, Any] = {}
    for k in FIELDS:
        v = getattr(s, k)
        if isinstance(v, float) and not math.isfinite(v):
            v = str(v)
        out[k] = v
    return out


def from_dict(d: dict[str, Any], check_fmu: bool = False) -> Settings:
    """Inverse of :func:`to_dict` (e.g. settings read back from a run's JSON)."""
    return make_settings(d, check_fmu=check_fmu)


def settings_hash(s: Settings) -> str:
    """Stable SHA-256 (hex, 16 chars) of the settings that change a run's result.

    ``realtime`` and the FMU path are excluded (pacing does not change the numbers; a study
    cache should key the FMU by its content, see ``RunResult.meta['fmu_sha256']``).
    """
    d = to_dict(s)
    d.pop("realtime")
    d.pop("fmu")
    blob = json.dumps(d, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]
