"""Variables of the FlexibleFiveBar FMU: one table for modelDescription.xml and the C runtime.

The value references here must match ``fmu_build/runtime/ffb_vr.h``; ``tests/test_fmu_build.py``
checks that both agree. The integrator defaults live here too and are written into the generated
``ffb_fmu_config.h`` so that the C defaults and the start values in modelDescription.xml cannot
drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

#: Integrator methods (Integer parameter ``integrator_method``), id -> (name, description).
METHODS: dict[int, tuple[str, str]] = {
    0: ("ROS34PW2", "Rosenbrock-W, order 3, 4 stages, L-stable (Rang & Angermann 2005)"),
    1: ("SHAMP4", "Rosenbrock, order 4, 4 stages with 3 evaluations (Shampine 1982), A-stable"),
    2: ("RODAS4", "Rosenbrock, order 4, 6 stages, stiffly accurate, L-stable (Hairer & Wanner)"),
    3: ("RODAS5P", "Rosenbrock, order 5, 8 stages, stiffly accurate (Steinebach 2023)"),
    4: ("RODAS4-DAE", "RODAS4 with the stages solved as the index-1 DAE in (z, dz/dt, d2z/dt2)"),
    5: ("RODAS5P-DAE", "RODAS5P with the stages solved as the index-1 DAE"),
}

#: Default integrator settings (chosen by measurement, see docs/fmu.md and fmu_build/bench.py).
DEFAULT_METHOD = 5
DEFAULT_HMAX = 1e-3
DEFAULT_JAC_INTERVAL = 0
DEFAULT_RESTART_LEVELS = 2
DEFAULT_RESTART_DTAU = 0.1
DEFAULT_TOL = 2e-8
DEFAULT_HMIN = 1e-4

FORMULATIONS = ("erls", "consistent")

# Value references (see fmu_build/runtime/ffb_vr.h).
VR_Q1_START, VR_Q2_START, VR_QD1_START, VR_QD2_START = 20, 21, 22, 23
VR_TAU1, VR_TAU2 = 30, 31
VR_Q1, VR_Q2, VR_U1, VR_UTIP, VR_XC, VR_YC = 40, 41, 42, 43, 44, 45
VR_QD1, VR_QD2 = 50, 51
VR_ENERGY = 60
VR_HMAX = 70
VR_RESTART_DTAU = 71
VR_TOL = 72
VR_HMIN = 73
VR_N_SUBSTEPS, VR_N_REJECTED, VR_N_JACOBIANS = 80, 81, 82
VR_U_BASE, VR_UD_BASE = 1000, 2000
VRI_FORMULATION, VRI_METHOD, VRI_JAC_INTERVAL, VRI_RESTART_LEVELS = 0, 1, 2, 3


@dataclass
class Variable:
    """One FMI 2.0 ScalarVariable."""

    name: str
    vr: int
    type: str  # "Real" | "Integer"
    causality: str
    variability: str
    description: str
    initial: str | None = None
    start: float | int | None = None
    unit: str | None = None
    attrs: dict[str, Any] = field(default_factory=dict)


def _dof_unit(label: str) -> str:
    return "rad" if label.startswith("theta") else "m"


def variables(info: dict[str, Any]) -> list[Variable]:
    """All variables of the FMU for the generated model ``info`` (from ``codegen.generate``)."""
    n_u = int(info["n_u"])
    out: list[Variable] = []
    for k, p in enumerate(info["params"]):
        attrs: dict[str, Any] = {}
        if k < 10:
            attrs["min"] = 0.0
        elif k < 12:
            attrs["min"] = 0.0
        out.append(Variable(p["name"], k, "Real", "parameter", "fixed", p["description"],
                            "exact", float(p["default"]), p["unit"], attrs))
    q_home = info["home_q"]
    out += [
        Variable("q1_start", VR_Q1_START, "Real", "parameter", "fixed",
                 "initial crank angle q1 (default: home pose, C = (0.15, 0.46) m)", "exact",
                 float(q_home[0]), "rad"),
        Variable("q2_start", VR_Q2_START, "Real", "parameter", "fixed",
                 "initial crank angle q2 (default: home pose)", "exact", float(q_home[1]), "rad"),
        Variable("qd1_start", VR_QD1_START, "Real", "parameter", "fixed",
                 "initial crank rate dq1/dt (elastic DOFs start at rest, undeformed)", "exact",
                 0.0, "rad/s"),
        Variable("qd2_start", VR_QD2_START, "Real", "parameter", "fixed",
                 "initial crank rate dq2/dt", "exact", 0.0, "rad/s"),
        Variable("formulation", VRI_FORMULATION, "Integer", "parameter", "fixed",
                 "equations of motion: 0 = erls (published ERLS model), 1 = consistent "
                 "(energy-consistent Lagrangian model)", "exact", 0, None,
                 {"min": 0, "max": 1}),
        Variable("integrator_method", VRI_METHOD, "Integer", "parameter", "fixed",
                 "integrator: " + "; ".join(f"{k} = {v[0]} ({v[1]})" for k, v in METHODS.items()),
                 "exact", DEFAULT_METHOD, None, {"min": 0, "max": max(METHODS)}),
        Variable("jacobian_interval", VRI_JAC_INTERVAL, "Integer", "parameter", "fixed",
                 "Jacobian refresh: k >= 1 every k communication steps (frozen in between), "
                 "0 = every internal substep", "exact", DEFAULT_JAC_INTERVAL, None, {"min": 0}),
        Variable("integrator_hmax", VR_HMAX, "Real", "parameter", "fixed",
                 "maximal internal step: each communication step H is split into ceil(H/hmax) "
                 "equal substeps", "exact", DEFAULT_HMAX, "s", {"min": 0.0}),
        Variable("integrator_restart_levels", VRI_RESTART_LEVELS, "Integer", "parameter",
                 "fixed", "graded start after an input jump larger than integrator_restart_dtau: "
                 "the first substep is replaced by substeps down to h/2^L (0 = off)", "exact",
                 DEFAULT_RESTART_LEVELS, None, {"min": 0, "max": 20}),
        Variable("integrator_restart_dtau", VR_RESTART_DTAU, "Real", "parameter", "fixed",
                 "input jump that triggers the graded start (max over tau1, tau2)", "exact",
                 DEFAULT_RESTART_DTAU, "N.m", {"min": 0.0}),
        Variable("integrator_tol", VR_TOL, "Real", "parameter", "fixed",
                 "error control of the substeps (RODAS methods): local error tolerance on "
                 "positions (rates weighted by 1000 rad/s), substeps up to integrator_hmax; "
                 "0 = fixed substeps", "exact", DEFAULT_TOL, None, {"min": 0.0}),
        Variable("integrator_hmin", VR_HMIN, "Real", "parameter", "fixed",
                 "error control: smallest substep, a substep of this size is accepted whatever "
                 "its error estimate (bounds the cost after input jumps); 0 = no floor",
                 "exact", DEFAULT_HMIN, "s", {"min": 0.0}),
        Variable("tau1", VR_TAU1, "Real", "input", "continuous",
                 "motor torque on crank 1 (q1), held constant over a communication step", None,
                 0.0, "N.m"),
        Variable("tau2", VR_TAU2, "Real", "input", "continuous",
                 "motor torque on crank 4 (q2), held constant over a communication step", None,
                 0.0, "N.m"),
        Variable("q1", VR_Q1, "Real", "output", "continuous", "crank angle q1 (link 1, A-B)",
                 None, None, "rad"),
        Variable("q2", VR_Q2, "Real", "output", "continuous", "crank angle q2 (link 4, E-D)",
                 None, None, "rad"),
        Variable("u1", VR_U1, "Real", "output", "continuous",
                 "elastic rotation at the tip (B end) of link 1 (strain gauge 1, = u[1])", None,
                 None, "rad"),
        Variable(f"u{n_u}", VR_UTIP, "Real", "output", "continuous",
                 f"elastic rotation at the tip (D end) of link 4 (strain gauge 2, = u[{n_u}])",
                 None, None, "rad"),
    ]
    if n_u != 18:
        out.append(Variable("u18", VR_UTIP, "Real", "output", "continuous",
                            f"alias of u{n_u}: tip rotation of link 4 under the name of the "
                            "default mesh, so masters written for it run unchanged", None, None,
                            "rad"))
    out += [
        Variable("xC", VR_XC, "Real", "output", "continuous",
                 "end effector (joint C) x position, elastic displacement included", None, None,
                 "m"),
        Variable("yC", VR_YC, "Real", "output", "continuous",
                 "end effector (joint C) y position, elastic displacement included", None, None,
                 "m"),
        Variable("qd1", VR_QD1, "Real", "local", "continuous", "crank rate dq1/dt", None, None,
                 "rad/s"),
        Variable("qd2", VR_QD2, "Real", "local", "continuous", "crank rate dq2/dt", None, None,
                 "rad/s"),
        Variable("integrator_substeps", VR_N_SUBSTEPS, "Real", "local", "discrete",
                 "statistics: accepted internal substeps since initialization", None, None,
                 None),
        Variable("integrator_rejected", VR_N_REJECTED, "Real", "local", "discrete",
                 "statistics: substeps rejected by the error control", None, None, None),
        Variable("integrator_jacobians", VR_N_JACOBIANS, "Real", "local", "discrete",
                 "statistics: Jacobian evaluations", None, None, None),
        Variable("energy", VR_ENERGY, "Real", "local", "continuous",
                 "mechanical energy (kinetic + elastic + gravity) of the selected formulation",
                 None, None, "J"),
    ]
    dofs = info["dofs"]
    for i in range(n_u):
        lab = dofs[i]["label"]
        desc = dofs[i].get("description") or lab
        out.append(Variable(f"u[{i + 1}]", VR_U_BASE + i, "Real", "local", "continuous",
                            f"elastic DOF {i + 1} ({lab}): {desc}, global frame", None, None,
                            _dof_unit(lab)))
    for i in range(n_u):
        lab = dofs[i]["label"]
        out.append(Variable(f"ud[{i + 1}]", VR_UD_BASE + i, "Real", "local", "continuous",
                            f"rate of elastic DOF {i + 1} ({lab})", None, None,
                            _dof_unit(lab) + "/s"))
    return out


#: Units used by the variables, as FMI 2.0 BaseUnit exponents.
UNITS: dict[str, dict[str, int]] = {
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "m4": {"m": 4},
    "m": {"m": 1},
    "kg/m": {"kg": 1, "m": -1},
    "1/s": {"s": -1},
    "s": {"s": 1},
    "m/s2": {"m": 1, "s": -2},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "m/s": {"m": 1, "s": -1},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2},
}
