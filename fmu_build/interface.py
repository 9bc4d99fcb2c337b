"""The interface table of the FlexibleFiveBar FMU: every variable and every Integer enumeration.

This is the one description of the FMU's interface. From it the build generates
``modelDescription.xml``, the C header of value references (``ffb_vr.h``), the C variable table
through which ``fmi2Get*``/``fmi2Set*`` and the parameter checks work (``ffb_variable_table.c``,
ranges included), the enumerations in C (``ffb_enums.h``), the FMU's documentation page and the
Modelica declarations (see :mod:`fmu_build.generate`). Nothing else lists the variables.

A variable's ``source`` says where the C runtime keeps it: a member of the model state
``ffb_state`` (``fmu_build/runtime/ffb_fmu_model.h``, e.g. ``"p[3]"``, ``"x[FFB_X_Q + 0]"``), a
value the model computes (``"computed:XC"``), or ``None``: a parameter the model does not read,
stored in a spare slot of the state (how a new parameter is first declared).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Any

from fmu_build.model.layout import DEFAULT_LAYOUT
from fmu_build.model.params import PARAM_NAMES, PARAM_SIGNS

#: Integrator methods (Integer parameter ``integrator_method``), id -> (name, description).
METHODS: dict[int, tuple[str, str]] = {
    0: ("ROS34PW2", "Rosenbrock-W, order 3, 4 stages, L-stable (Rang & Angermann 2005)"),
    1: ("SHAMP4", "Rosenbrock, order 4, 4 stages with 3 evaluations (Shampine 1982), A-stable"),
    2: ("RODAS4", "Rosenbrock, order 4, 6 stages, stiffly accurate, L-stable (Hairer & Wanner)"),
    3: ("RODAS5P", "Rosenbrock, order 5, 8 stages, stiffly accurate (Steinebach 2023)"),
    4: ("RODAS4-DAE", "RODAS4 with the stages solved as the index-1 DAE in (z, dz/dt, d2z/dt2)"),
    5: ("RODAS5P-DAE", "RODAS5P with the stages solved as the index-1 DAE"),
}

#: Norms of the error control's embedded estimate (Integer parameter ``integrator_error_norm``),
#: id -> (name, description).
ERROR_NORMS: dict[int, tuple[str, str]] = {
    0: ("RAW", "the embedded estimate itself"),
    1: ("FILTERED", "the estimate passed once more through the stage matrix, (I - h gamma A)^-1 "
                    "e: the overdamped stiff modes, which an L-stable method takes to their "
                    "quasi-static value anyway, no longer set the substep"),
}

#: Default integrator settings (chosen by measurement, see docs/fmu.md and fmu_build/bench.py).
DEFAULT_METHOD = 5
DEFAULT_HMAX = 1e-3
DEFAULT_JAC_INTERVAL = 0
DEFAULT_RESTART_LEVELS = 2
DEFAULT_RESTART_DTAU = 0.1
#: integrator_tol and integrator_hmin [s] of the default mesh; other meshes: integrator_defaults.
DEFAULT_TOL = 5e-8
#: Accepted values of integrator_tol (the runtime checks them too).
TOL_RANGE = (1e-14, 1e-2)
DEFAULT_HMIN = 1e-4
#: Accepted values of integrator_hmin [s] (the runtime checks them too).
HMIN_RANGE = (0.0, 1.0)
DEFAULT_ERROR_CONTROL = 1
DEFAULT_ERROR_NORM = 1


def integrator_defaults(elements: tuple[int, ...]) -> tuple[float, float]:
    """Start values (integrator_tol, integrator_hmin [s]) of the FMU of mesh ``elements``.

    The rule (docs/fmu.md, "Refined meshes"), by the shortest beam element, min over the links
    of L_k / n_k (the default lengths L1..L4), against the default mesh's: with r its ratio,
    a mesh with r >= 1 (the default mesh, or a coarser one) keeps :data:`DEFAULT_TOL` and
    :data:`DEFAULT_HMIN`; a finer one gets ``0.4 * DEFAULT_TOL * r**2`` and
    ``DEFAULT_HMIN * r**3``. The error of q over the 1 s impulse test was measured to grow
    about as the tolerance times 1 / r**2 (most where the cranks are refined: 8,1,1,8 needs a
    tighter one than 8,8,8,8), and the threshold below which a substep is accepted whatever
    its error must stay below the period of the highest mode, which shrinks as r**2.
    """
    from fmu_build.model.mesh import DEFAULT_ELEMENTS
    from fmu_build.model.params import DEFAULT_PARAMS

    def shortest(mesh: tuple[int, ...]) -> float:
        return min(length / n for length, n in zip(DEFAULT_PARAMS.L[:4], mesh, strict=True))

    r = shortest(tuple(elements)) / shortest(DEFAULT_ELEMENTS)
    if r >= 1.0:
        return DEFAULT_TOL, DEFAULT_HMIN
    return 0.4 * DEFAULT_TOL * r**2, DEFAULT_HMIN * r**3

# Value references.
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
VRI_ERROR_CONTROL = 4
VRI_ERROR_NORM = 5


@dataclass
class Variable:
    """One FMI 2.0 ScalarVariable.

    Attributes:
        attrs: ``min``/``max`` of the variable (inclusive, as in FMI 2.0; the C runtime checks
            the same numbers).
        source: where the C runtime keeps the value (see the module docstring).
        stored_as: ``"double"`` for an Integer the runtime keeps as a double in its state (the
            variable table converts on fmi2GetInteger); ``None``: stored as its own type.
        enumeration: the :class:`Enumeration` whose choices an Integer parameter takes: the XML
            declares it as an FMI 2.0 enumeration type (still read and written with
            fmi2GetInteger/fmi2SetInteger).
    """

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
    source: str | None = None
    stored_as: str | None = None
    enumeration: Enumeration | None = None


#: Error control switch (Integer parameter ``integrator_error_control``), id -> (name,
#: description).
ERROR_CONTROLS: dict[int, tuple[str, str]] = {
    0: ("FIXED", "fixed substeps: each communication step H split into ceil(H/integrator_hmax) "
                 "equal substeps"),
    1: ("ERROR_CONTROLLED", "error-controlled substeps with integrator_tol (RODAS methods)"),
}


@dataclass(frozen=True)
class Enumeration:
    """An Integer parameter whose values name choices: ``choices[id] = (name, description)``;
    ``type_name`` names its FMI 2.0 enumeration type in modelDescription.xml."""

    variable: str
    c_prefix: str
    choices: tuple[tuple[str, str], ...]
    type_name: str

    def names(self) -> tuple[str, ...]:
        """The choice names in id order."""
        return tuple(n for n, _ in self.choices)


def enumerations() -> tuple[Enumeration, ...]:
    """The Integer enumerations of the FMU: formulations (from the registry), methods, error
    norms and the error control switch."""
    from fmu_build.model import formulations

    return (
        Enumeration("formulation", "FFB_FORM_",
                    tuple((f.NAME, f.DESCRIPTION) for f in formulations.registry()),
                    "Formulation"),
        Enumeration("integrator_method", "FFB_METHOD_", tuple(METHODS[k] for k in sorted(METHODS)),
                    "IntegratorMethod"),
        Enumeration("integrator_error_norm", "FFB_ERRNORM_",
                    tuple(ERROR_NORMS[k] for k in sorted(ERROR_NORMS)), "IntegratorErrorNorm"),
        Enumeration("integrator_error_control", "FFB_ERRCTRL_",
                    tuple(ERROR_CONTROLS[k] for k in sorted(ERROR_CONTROLS)),
                    "IntegratorErrorControl"),
    )


#: ``min`` of a parameter that must be positive: the smallest positive normal double. FMI 2.0
#: bounds are inclusive, so the XML declares this number and the runtime refuses values below
#: it (0 included) with the same number from the variable table.
POSITIVE_MIN: float = sys.float_info.min


#: Sign constraints of the model parameters, by name (from :data:`PARAM_SIGNS`): "positive"
#: (> 0) or "nonnegative" (>= 0); free parameters are not listed.
PARAM_SIGN: dict[str, str] = {n: sign for n, sign in zip(PARAM_NAMES, PARAM_SIGNS, strict=True)
                              if sign != "free"}


def model_info(elements: tuple[int, ...]) -> dict[str, Any]:
    """What :func:`variables` needs of the model for a mesh (parameters, DOFs, home pose)."""
    from fmu_build.model.kinematics import home_q
    from fmu_build.model.mesh import make_mesh
    from fmu_build.model.params import (
        DEFAULT_PARAMS,
        PARAM_DESCRIPTIONS,
        PARAM_NAMES,
        PARAM_UNITS,
    )

    mesh = make_mesh(tuple(elements))
    q_home = home_q(DEFAULT_PARAMS)
    return {
        "elements": list(mesh.elements),
        "n_u": mesh.n_u,
        "params": [{"name": n, "unit": u, "description": d, "default": float(v)}
                   for n, u, d, v in zip(PARAM_NAMES, PARAM_UNITS, PARAM_DESCRIPTIONS,
                                         DEFAULT_PARAMS.vector(), strict=True)],
        "dofs": [{"name": n, "label": lab, "description": d}
                 for (n, d), lab in zip(mesh.describe(), mesh.labels, strict=True)],
        "home_q": [float(q_home[0]), float(q_home[1])],
    }


def runtime_only(v: Variable) -> bool:
    """A setting of the FMU's integrator (no meaning for the equations, e.g. in Modelica)."""
    return (v.source or "").startswith("integ.")


def _dof_unit(label: str) -> str:
    return "rad" if label.startswith("theta") else "m"


def variables(info: dict[str, Any]) -> list[Variable]:
    """All variables of the FMU for the generated model ``info`` (from ``codegen.generate``)."""
    from fmu_build.model.layout import layout_for

    lay = layout_for(tuple(info["elements"]))
    n_u = lay.n_u
    tol, hmin = integrator_defaults(tuple(info["elements"]))
    g1, g2 = lay.gauge_u
    forms = enumerations()[0]
    out: list[Variable] = []
    for k, p in enumerate(info["params"]):
        sign = PARAM_SIGN.get(p["name"])
        attrs: dict[str, Any] = {}
        if sign:
            attrs["min"] = POSITIVE_MIN if sign == "positive" else 0.0
        out.append(Variable(p["name"], k, "Real", "parameter", "fixed", p["description"],
                            "exact", float(p["default"]), p["unit"], attrs, source=f"p[{k}]"))
    q_home = info["home_q"]
    out += [
        Variable("q1_start", VR_Q1_START, "Real", "parameter", "fixed",
                 "initial crank angle q1 (default: home pose, C = (0.15, 0.46) m)", "exact",
                 float(q_home[0]), "rad", source="q_start[0]"),
        Variable("q2_start", VR_Q2_START, "Real", "parameter", "fixed",
                 "initial crank angle q2 (default: home pose)", "exact", float(q_home[1]), "rad",
                 source="q_start[1]"),
        Variable("qd1_start", VR_QD1_START, "Real", "parameter", "fixed",
                 "initial crank rate dq1/dt (elastic DOFs start at rest, undeformed)", "exact",
                 0.0, "rad/s", source="qd_start[0]"),
        Variable("qd2_start", VR_QD2_START, "Real", "parameter", "fixed",
                 "initial crank rate dq2/dt", "exact", 0.0, "rad/s", source="qd_start[1]"),
        Variable("formulation", VRI_FORMULATION, "Integer", "parameter", "fixed",
                 "equations of motion: " + ", ".join(
                     f"{k} = {n} ({d})" for k, (n, d) in enumerate(forms.choices)),
                 "exact", 0, None, {"min": 0, "max": len(forms.choices) - 1},
                 source="formulation"),
        Variable("integrator_method", VRI_METHOD, "Integer", "parameter", "fixed",
                 "integrator: " + "; ".join(f"{k} = {v[0]} ({v[1]})" for k, v in METHODS.items()),
                 "exact", DEFAULT_METHOD, None, {"min": 0, "max": max(METHODS)},
                 source="integ.method"),
        Variable("jacobian_interval", VRI_JAC_INTERVAL, "Integer", "parameter", "fixed",
                 "Jacobian refresh: k >= 1 every k communication steps (frozen in between), "
                 "0 = every internal substep", "exact", DEFAULT_JAC_INTERVAL, None, {"min": 0},
                 source="integ.jac_interval"),
        Variable("integrator_hmax", VR_HMAX, "Real", "parameter", "fixed",
                 "maximal internal step: with fixed substeps each communication step H is split "
                 "into ceil(H/hmax) equal substeps (at most 20000 per step)", "exact",
                 DEFAULT_HMAX, "s", {"min": 1e-8, "max": 1.0}, source="integ.hmax"),
        Variable("integrator_restart_levels", VRI_RESTART_LEVELS, "Integer", "parameter",
                 "fixed", "graded start after an input jump larger than integrator_restart_dtau: "
                 "the first substep is replaced by substeps down to h/2^L (0 = off)", "exact",
                 DEFAULT_RESTART_LEVELS, None, {"min": 0, "max": 20},
                 source="integ.restart_levels"),
        Variable("integrator_restart_dtau", VR_RESTART_DTAU, "Real", "parameter", "fixed",
                 "input jump that triggers the graded start (max over tau1, tau2)", "exact",
                 DEFAULT_RESTART_DTAU, "N.m", {"min": 0.0}, source="integ.restart_dtau"),
        Variable("integrator_error_control", VRI_ERROR_CONTROL, "Integer", "parameter",
                 "fixed", "1 = error-controlled substeps with integrator_tol (RODAS methods), "
                 "0 = fixed substeps of at most integrator_hmax", "exact",
                 DEFAULT_ERROR_CONTROL, None, {"min": 0, "max": 1},
                 source="integ.error_control"),
        Variable("integrator_error_norm", VRI_ERROR_NORM, "Integer", "parameter", "fixed",
                 "error control: norm of the embedded error estimate: " + "; ".join(
                     f"{k} = {v[0]} ({v[1]})" for k, v in ERROR_NORMS.items()),
                 "exact", DEFAULT_ERROR_NORM, None, {"min": 0, "max": max(ERROR_NORMS)},
                 source="integ.error_norm"),
        Variable("integrator_tol", VR_TOL, "Real", "parameter", "fixed",
                 "error control of the substeps (integrator_error_control = 1): local error "
                 "tolerance on positions (rates weighted by 1000 rad/s), substeps up to "
                 "integrator_hmax", "exact", tol, None,
                 {"min": TOL_RANGE[0], "max": TOL_RANGE[1]},
                 source="integ.tol"),
        Variable("integrator_hmin", VR_HMIN, "Real", "parameter", "fixed",
                 "error control: a substep this short or shorter is accepted whatever its "
                 "error estimate, and a rejected one is retried no shorter (bounds the cost "
                 "after input jumps; the substeps after such an acceptance may be shorter); "
                 "0 = every substep meets the tolerance",
                 "exact", hmin, "s", {"min": HMIN_RANGE[0], "max": HMIN_RANGE[1]},
                 source="integ.hmin"),
        Variable("tau1", VR_TAU1, "Real", "input", "continuous",
                 "motor torque on crank 1 (q1), held constant over a communication step", None,
                 0.0, "N.m", source="tau[0]"),
        Variable("tau2", VR_TAU2, "Real", "input", "continuous",
                 "motor torque on crank 4 (q2), held constant over a communication step", None,
                 0.0, "N.m", source="tau[1]"),
        Variable("q1", VR_Q1, "Real", "output", "continuous", "crank angle q1 (link 1, A-B)",
                 None, None, "rad", source="x[FFB_X_Q + 0]"),
        Variable("q2", VR_Q2, "Real", "output", "continuous", "crank angle q2 (link 4, E-D)",
                 None, None, "rad", source="x[FFB_X_Q + 1]"),
        Variable(f"u{g1 + 1}", VR_U1, "Real", "output", "continuous",
                 f"elastic rotation at the tip (B end) of link 1 (strain gauge 1, = u[{g1 + 1}])",
                 None, None, "rad", source="x[FFB_X_GAUGE1]"),
        Variable(f"u{g2 + 1}", VR_UTIP, "Real", "output", "continuous",
                 f"elastic rotation at the tip (D end) of link 4 (strain gauge 2, = u[{g2 + 1}])",
                 None, None, "rad", source="x[FFB_X_GAUGE2]"),
    ]
    default_gauge = DEFAULT_LAYOUT.gauge_names[1]
    if lay.gauge_names[1] != default_gauge:
        out.append(Variable(default_gauge, VR_UTIP, "Real", "output", "continuous",
                            f"alias of u{g2 + 1}: tip rotation of link 4 under the name of the "
                            "default mesh, so masters written for it run unchanged", None, None,
                            "rad", source="x[FFB_X_GAUGE2]"))
    out += [
        Variable("xC", VR_XC, "Real", "output", "continuous",
                 "end effector (joint C) x position, elastic displacement included", None, None,
                 "m", source="computed:XC"),
        Variable("yC", VR_YC, "Real", "output", "continuous",
                 "end effector (joint C) y position, elastic displacement included", None, None,
                 "m", source="computed:YC"),
        Variable("qd1", VR_QD1, "Real", "local", "continuous", "crank rate dq1/dt", None, None,
                 "rad/s", source="x[FFB_X_QD + 0]"),
        Variable("qd2", VR_QD2, "Real", "local", "continuous", "crank rate dq2/dt", None, None,
                 "rad/s", source="x[FFB_X_QD + 1]"),
        Variable("integrator_substeps", VR_N_SUBSTEPS, "Integer", "local", "discrete",
                 "statistics: accepted internal substeps since initialization", None, None,
                 None, source="integ.n_steps", stored_as="double"),
        Variable("integrator_rejected", VR_N_REJECTED, "Integer", "local", "discrete",
                 "statistics: substeps rejected by the error control", None, None, None,
                 source="integ.n_rejected", stored_as="double"),
        Variable("integrator_jacobians", VR_N_JACOBIANS, "Integer", "local", "discrete",
                 "statistics: Jacobian evaluations", None, None, None,
                 source="integ.n_jac", stored_as="double"),
        Variable("energy", VR_ENERGY, "Real", "local", "continuous",
                 "mechanical energy (kinetic + elastic + gravity) of the selected formulation",
                 None, None, "J", source="computed:ENERGY"),
    ]
    dofs = info["dofs"]
    for i in range(n_u):
        lab = dofs[i]["label"]
        desc = dofs[i].get("description") or lab
        out.append(Variable(f"u[{i + 1}]", VR_U_BASE + i, "Real", "local", "continuous",
                            f"elastic DOF {i + 1} ({lab}): {desc}, global frame", None, None,
                            _dof_unit(lab), source=f"x[FFB_X_U + {i}]"))
    for i in range(n_u):
        lab = dofs[i]["label"]
        out.append(Variable(f"ud[{i + 1}]", VR_UD_BASE + i, "Real", "local", "continuous",
                            f"rate of elastic DOF {i + 1} ({lab})", None, None,
                            _dof_unit(lab) + "/s", source=f"x[FFB_X_UD + {i}]"))
    enums = {e.variable: e for e in enumerations()}
    for v in out:
        v.enumeration = enums.get(v.name)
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
