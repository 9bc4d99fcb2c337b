"""Settings of one co-simulation run: one flat, frozen, hashable object.

A run is a pure function of its :class:`Settings` (``cosim.master.run``): studies build many
settings, run them in parallel processes and cache the results by :func:`settings_hash`.

Settings come from the defaults, then a TOML file (``--config``, flat ``key = value`` pairs or
tables whose keys are merged flat), then ``--set key=value`` pairs, in that order; every source
is checked against the field list here, so a typo fails before anything runs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import pathlib
import tomllib
import types
import typing
from dataclasses import dataclass, field
from typing import Any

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
FORMULATIONS = ("erls", "consistent")
SCHEDULE_SOURCES = ("estimate", "reference")
INF = math.inf


def _f(default: Any, help_: str) -> Any:
    return field(default=default, metadata={"help": help_})


@dataclass(frozen=True)
class Settings:
    """Every setting of a run (units in the help strings; ``python -m cosim --help`` lists them).

    The paper's Table IV tuning and MATLAB's weight convention are the defaults.
    """

    scenario: str = _f("joint", "scenario: " + ", ".join(SCENARIOS))
    duration: float = _f(-1.0, "test length [s]; < 0: scenario default (observer 1, joint 1, "
                               "cartesian T + 0.2)")
    Ts: float = _f(1e-3, "control period = FMU communication step [s]")
    # joint scenario
    dq1_deg: float = _f(45.0, "joint: q1 rotation [deg]")
    dq2_deg: float = _f(30.0, "joint: q2 rotation [deg]")
    ramp_time: float = _f(0.5, "joint: duration of the constant-speed ramps [s]")
    # cartesian scenario
    T: float = _f(1.0, "cartesian: motion time [s]")
    order: int = _f(3, "cartesian: polynomial time-law order (3, 5 or 7)")
    C0_x: float = _f(-0.100, "cartesian: start x [m]")
    C0_y: float = _f(0.460, "cartesian: start y [m]")
    Cf_x: float = _f(0.400, "cartesian: end x [m]")
    Cf_y: float = _f(0.460, "cartesian: end y [m]")
    # observer scenario
    impulse: float = _f(0.5, "observer: impulse torque amplitude [N m] (tau1 +a on 0-10 ms, "
                             "tau2 -a on 20-30 ms)")
    # controller
    Hp: int = _f(10, "prediction horizon [samples]")
    Hc: int = _f(5, "control horizon [samples], 1 <= Hc <= Hp")
    w_u1: float = _f(3000.0, "weight on u1")
    w_u18: float = _f(2000.0, "weight on u18")
    w_q1: float = _f(4000.0, "weight on q1")
    w_q2: float = _f(7000.0, "weight on q2")
    w_tau: float = _f(0.1, "weight on each torque")
    w_dtau: float = _f(0.1, "weight on each torque increment")
    weight_convention: str = _f("matlab", "weights enter squared ('matlab') or as given "
                                          "('unsquared')")
    lookahead: bool = _f(True, "reference lookahead (future set-points over the horizon)")
    T_ref: float = _f(0.0, "reference-trajectory time constant, paper Eq. 10 [s]; 0 = set-point")
    tau_max: float = _f(INF, "torque bound |tau| <= tau_max [N m] (inf: none)")
    dtau_max: float = _f(INF, "torque increment bound per sample [N m] (inf: none)")
    design_dq1_deg: float = _f(0.0, "linearization pose of the fixed design: q1 = home + this "
                                    "[deg]")
    design_dq2_deg: float = _f(0.0, "linearization pose of the fixed design: q2 = home + this "
                                    "[deg]")
    schedule: str = _f("fixed", "controller design: 'fixed' (one design, the paper), 'grid' "
                                "(designs on a q1 x q2 grid over the reference's range), 'path' "
                                "(designs along the reference); nearest one is used; 'ltv' "
                                "(time-varying prediction along the reference over the "
                                "horizon, path designs, pycontroller.scheduling)")
    schedule_step_deg: float = _f(5.0, "grid/path spacing of the design poses [deg]")
    schedule_from: str = _f("estimate", "pose that selects the design: 'estimate' or "
                                        "'reference'")
    schedule_interpolate: bool = _f(False, "grid/path: blend the models and MPC laws of the "
                                           "neighbouring design poses instead of the nearest "
                                           "(pycontroller.scheduling)")
    obs_meas_std: float = _f(1e-5, "observer's measurement-noise std on u1, u18, q1, q2 [rad] "
                                   "(Kalman tuning; 1e-6 makes the fixed design diverge)")
    deformation_ff: bool = _f(False, "references of u1, u18 = quasi-static strain of the "
                                     "reference acceleration at the pose instead of 0 "
                                     "(pycontroller.scheduling; beyond the paper)")
    # plant (FMU instance) mismatch and integrator
    plant_E_scale: float = _f(1.0, "plant Young's modulus / nominal (controller keeps nominal)")
    plant_m_scale: float = _f(1.0, "plant mass per length / nominal")
    plant_alpha_scale: float = _f(1.0, "plant Rayleigh alpha / nominal")
    plant_beta_scale: float = _f(1.0, "plant Rayleigh beta / nominal")
    formulation: str = _f("erls", "FMU equations: 'erls' (paper) or 'consistent'")
    # noise
    torque_noise: bool = _f(False, "add white torque noise on each motor")
    torque_psd: float = _f(1e-4, "torque-noise PSD [N^2 m^2 s]; variance PSD / Ts per sample")
    meas_noise_std: float = _f(0.0, "measurement noise std on u1, u18, q1, q2 [rad]")
    seed: int = _f(0, "seed of the noise sequences")
    # execution
    realtime: bool = _f(False, "pace the loop against the wall clock at 1/Ts, count misses")
    observer_bound: float = _f(0.05, "stop if |y - y_hat| exceeds this on any channel [rad]")
    elastic_bound: float = _f(0.05, "stop if |u1| or |u18| exceeds this (divergence) [rad]")
    joint_error_bound: float = _f(0.5, "stop if |qD - q| exceeds this on a joint [rad]")
    k2_start: float = _f(0.9, "start of the k2 window [s] (paper Eq. 30: 0.9 s)")
    k2_end: float = _f(1.0, "end of the k2 window [s] (paper Eq. 30: 1 s)")
    frozen_check: bool = _f(True, "report the frozen-loop spectral radius at the final pose")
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
    """``(name, default, help)`` of every setting, in declaration order."""
    return [(f.name, repr(f.default), f.metadata.get("help", "")) for f in FIELDS.values()]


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
            return str(value)
    except (TypeError, ValueError):
        raise SettingsError(f"setting {name!r} must be of type {tp.__name__}, got "
                            f"{value!r}") from None
    raise SettingsError(f"setting {name!r}: unsupported type {tp}")  # pragma: no cover


def _close_matches(name: str) -> str:
    import difflib

    m = difflib.get_close_matches(name, FIELDS, n=3)
    return f" (did you mean {', '.join(m)}?)" if m else ""


def validate(s: Settings, check_fmu: bool = True) -> None:
    """Raise :class:`SettingsError` with a clear message for inconsistent settings.

    Checks the scenario, the horizons (``1 <= Hc <= Hp``), positive times, the enumerations,
    the time-law order, the cartesian end points (reachable, elbow-out) and, with
    ``check_fmu``, that the FMU file exists.
    """
    if s.scenario not in SCENARIOS:
        raise SettingsError(f"unknown scenario {s.scenario!r}; choose one of "
                            f"{', '.join(SCENARIOS)}")
    if s.Hp < 1:
        raise SettingsError(f"prediction horizon Hp must be >= 1, got {s.Hp}")
    if s.Hc < 1:
        raise SettingsError(f"control horizon Hc must be >= 1, got {s.Hc}")
    if s.Hc > s.Hp:
        raise SettingsError(f"control horizon Hc ({s.Hc}) must not exceed the prediction "
                            f"horizon Hp ({s.Hp})")
    for name in ("Ts", "T", "ramp_time", "torque_psd", "observer_bound", "elastic_bound",
                 "obs_meas_std",
                 "joint_error_bound", "schedule_step_deg", "tau_max", "dtau_max"):
        v = getattr(s, name)
        if not (v > 0) or math.isnan(v):
            raise SettingsError(f"setting {name!r} must be > 0, got {v!r}")
    for name in ("plant_E_scale", "plant_m_scale"):
        v = getattr(s, name)
        if not (math.isfinite(v) and v > 0):
            raise SettingsError(f"setting {name!r} must be a positive factor, got {v!r}")
    for name in ("plant_alpha_scale", "plant_beta_scale", "meas_noise_std", "w_u1", "w_u18",
                 "w_q1", "w_q2", "w_tau", "w_dtau", "T_ref"):
        v = getattr(s, name)
        if not (math.isfinite(v) and v >= 0):
            raise SettingsError(f"setting {name!r} must be finite and >= 0, got {v!r}")
    if s.Ts > 0.1:
        raise SettingsError(f"Ts = {s.Ts} s is not a control period (expected ~1e-3 s)")
    if math.isfinite(s.duration) and 0 <= s.duration < s.Ts:
        raise SettingsError(f"duration {s.duration} s is shorter than one step Ts = {s.Ts} s")
    if s.order not in (3, 5, 7):
        raise SettingsError(f"time-law order must be 3, 5 or 7, got {s.order}")
    if s.schedule not in SCHEDULES:
        raise SettingsError(f"schedule must be one of {SCHEDULES}, got {s.schedule!r}")
    if s.schedule_from not in SCHEDULE_SOURCES:
        raise SettingsError(f"schedule_from must be one of {SCHEDULE_SOURCES}, got "
                            f"{s.schedule_from!r}")
    if s.weight_convention not in WEIGHT_CONVENTIONS:
        raise SettingsError(f"weight_convention must be one of {WEIGHT_CONVENTIONS}, got "
                            f"{s.weight_convention!r}")
    if s.formulation not in FORMULATIONS:
        raise SettingsError(f"formulation must be one of {FORMULATIONS}, got {s.formulation!r}")
    if s.k2_end <= s.k2_start:
        raise SettingsError(f"k2 window [{s.k2_start}, {s.k2_end}] s is empty")
    if s.scenario == "cartesian":
        from fmu_build.model.kinematics import KinematicsError
        from fmu_build.model.plant import inverse_kinematics

        for label, C in (("start", (s.C0_x, s.C0_y)), ("end", (s.Cf_x, s.Cf_y))):
            try:
                inverse_kinematics(C)
            except KinematicsError as exc:
                raise SettingsError(f"cartesian {label} point {C} m: {exc}") from None
    if check_fmu and not pathlib.Path(s.fmu).is_file():
        raise SettingsError(f"FMU not found at {s.fmu}: build it with "
                            "`.venv/bin/python -m fmu_build` (or `make fmu`)")


def _flatten(d: dict[str, Any], out: dict[str, Any]) -> None:
    for k, v in d.items():
        if isinstance(v, dict):
            _flatten(v, out)
        else:
            if k in out:
                raise SettingsError(f"setting {k!r} given twice in the config file")
            out[k] = v


def load_toml(path: str | pathlib.Path) -> dict[str, Any]:
    """Read a TOML config: flat ``key = value`` pairs; tables are merged flat."""
    p = pathlib.Path(path)
    if not p.is_file():
        raise SettingsError(f"config file {p} not found")
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise SettingsError(f"config file {p}: {exc}") from None
    out: dict[str, Any] = {}
    _flatten(data, out)
    return out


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
