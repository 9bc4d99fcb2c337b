"""modelDescription.xml and the FMU's documentation page, generated from the interface table
(:mod:`fmu_build.interface`)."""

from __future__ import annotations

import html
import pathlib
import tomllib
from typing import Any
from xml.sax.saxutils import quoteattr

from fmu_build import interface as fv

_PYPROJECT = pathlib.Path(__file__).resolve().parents[2] / "pyproject.toml"


def project_metadata(pyproject: pathlib.Path = _PYPROJECT) -> dict[str, str]:
    """``version`` and ``author`` of the FMU, from the project's ``pyproject.toml`` (the
    ``[project]`` table: ``version``, the names of ``authors``); ``license`` when the project
    declares one."""
    project = tomllib.loads(pyproject.read_text())["project"]
    out = {"version": str(project["version"]),
           "author": ", ".join(a["name"] for a in project.get("authors", []) if "name" in a)}
    lic = project.get("license")
    if isinstance(lic, dict):
        lic = lic.get("text")
    if lic:
        out["license"] = str(lic)
    return out


def _fmt(v: float | int) -> str:
    if isinstance(v, int):
        return str(v)
    return repr(float(v))


def _enumerations(variables: list[fv.Variable]) -> list[fv.Enumeration]:
    """The enumeration types the variables declare, in order of first use."""
    out: list[fv.Enumeration] = []
    for v in variables:
        if v.enumeration is not None and v.enumeration not in out:
            out.append(v.enumeration)
    return out


def model_description(info: dict[str, Any], variables: list[fv.Variable], guid: str,
                      sources: list[str], generation_date: str,
                      metadata: dict[str, str] | None = None) -> str:
    """The FMI 2.0 modelDescription.xml text (``generation_date``: ISO 8601 UTC, see
    :func:`fmu_build.package.build.iso_date`; ``metadata``: author, version and license, by
    default :func:`project_metadata`)."""
    meta = project_metadata() if metadata is None else metadata
    mid = info["model_name"]
    index = {}
    for k, v in enumerate(variables, start=1):
        index.setdefault(v.name, k)
    L = []
    L.append('<?xml version="1.0" encoding="UTF-8"?>')
    L.append(
        '<fmiModelDescription fmiVersion="2.0" '
        f'modelName="{mid}" guid="{guid}" '
        'description="Nonlinear flexible five-bar mechanism (ERLS finite elements, '
        f'{info["n_u"]} elastic + 2 rigid DOFs, mesh {",".join(map(str, info["elements"]))})" '
        + "".join(f"{k}={quoteattr(meta[k])} " for k in ("author", "version", "license")
                  if meta.get(k))
        + 'generationTool="fmu_build (CasADi code generation + hand-written C runtime)" '
        f'generationDateAndTime="{generation_date}" '
        'variableNamingConvention="structured" '
        f'numberOfEventIndicators="0">')
    L.append(f'  <CoSimulation modelIdentifier="{mid}" needsExecutionTool="false" '
             'canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false" '
             'maxOutputDerivativeOrder="0" canRunAsynchronuously="false" '
             'canBeInstantiatedOnlyOncePerProcess="false" '
             'canNotUseMemoryManagementFunctions="false" canGetAndSetFMUstate="true" '
             'canSerializeFMUstate="true" providesDirectionalDerivative="false">')
    L.append("    <SourceFiles>")
    for s in sources:
        L.append(f'      <File name="{s}"/>')
    L.append("    </SourceFiles>")
    L.append("  </CoSimulation>")
    L.append("  <UnitDefinitions>")
    used = sorted({v.unit for v in variables if v.unit})
    for u in used:
        exps = " ".join(f'{k}="{e}"' for k, e in fv.UNITS[u].items())
        L.append(f'    <Unit name="{u}"><BaseUnit {exps}/></Unit>')
    L.append("  </UnitDefinitions>")
    enums = _enumerations(variables)
    if enums:
        L.append("  <TypeDefinitions>")
        for e in enums:
            L.append(f'    <SimpleType name="{e.type_name}">')
            L.append("      <Enumeration>")
            for k, (name, desc) in enumerate(e.choices):
                L.append(f"        <Item name={quoteattr(name)} value=\"{k}\" "
                         f"description={quoteattr(desc)}/>")
            L.append("      </Enumeration>")
            L.append("    </SimpleType>")
        L.append("  </TypeDefinitions>")
    L.append("  <LogCategories>")
    for name, desc in (("logStatusError", "errors (always logged)"),
                       ("logStatusDiscard", "discarded steps (always logged)"),
                       ("logStatusWarning", "warnings"),
                       ("logCalls", "trace of the FMI calls")):
        L.append(f'    <Category name="{name}" description="{desc}"/>')
    L.append("  </LogCategories>")
    L.append('  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="0.001"/>')
    L.append("  <ModelVariables>")
    for k, v in enumerate(variables, start=1):
        attrs = [f"name={quoteattr(v.name)}", f'valueReference="{v.vr}"',
                 f"description={quoteattr(v.description)}", f'causality="{v.causality}"',
                 f'variability="{v.variability}"']
        if v.initial:
            attrs.append(f'initial="{v.initial}"')
        L.append(f"    <!-- {k} --><ScalarVariable {' '.join(attrs)}>")
        ta = [f'declaredType="{v.enumeration.type_name}"'] if v.enumeration else []
        if v.start is not None:
            ta.append(f'start="{_fmt(v.start)}"')
        if v.unit:
            ta.append(f'unit="{v.unit}"')
        for a, val in v.attrs.items():
            ta.append(f'{a}="{_fmt(val)}"')
        tag = "Enumeration" if v.enumeration else v.type
        L.append(f"      <{tag} {' '.join(ta)}/>")
        L.append("    </ScalarVariable>")
    L.append("  </ModelVariables>")
    L.append("  <ModelStructure>")
    outputs = [(k, v) for k, v in enumerate(variables, start=1) if v.causality == "output"]
    L.append("    <Outputs>")
    for k, _ in outputs:
        L.append(f'      <Unknown index="{k}" dependencies=""/>')
    L.append("    </Outputs>")
    # At initialization the outputs follow from the start pose (elastic DOFs start at zero):
    # q from q*_start, C from the start pose and the link lengths.
    geo = sorted([index["q1_start"], index["q2_start"]]
                 + [index[f"L{i}"] for i in range(1, 6)])
    deps = {"q1": [index["q1_start"]], "q2": [index["q2_start"]], "xC": geo, "yC": geo}
    L.append("    <InitialUnknowns>")
    for k, v in outputs:
        d = " ".join(str(i) for i in deps.get(v.name, []))
        kinds = " ".join("dependent" for _ in deps.get(v.name, []))
        extra = f' dependenciesKind="{kinds}"' if kinds else ""
        L.append(f'      <Unknown index="{k}" dependencies="{d}"{extra}/>')
    L.append("    </InitialUnknowns>")
    L.append("  </ModelStructure>")
    L.append("</fmiModelDescription>")
    L.append("")
    return "\n".join(L)


def _range_text(v: fv.Variable) -> str:
    """The accepted values of ``v`` in words (the ``min``/``max`` of the XML, inclusive)."""
    lo, hi = v.attrs.get("min"), v.attrs.get("max")
    if lo == fv.POSITIVE_MIN and hi is None:
        return f"&gt; 0 (min = {_fmt(lo)}, the smallest positive normal double)"
    if lo is not None and hi is not None:
        return f"{_fmt(lo)} &hellip; {_fmt(hi)}"
    if lo is not None:
        return f"&ge; {_fmt(lo)}"
    if hi is not None:
        return f"&le; {_fmt(hi)}"
    return "any finite value"


def _choices_html(e: fv.Enumeration) -> str:
    return "; ".join(f"{k} = {html.escape(n)} ({html.escape(d)})"
                     for k, (n, d) in enumerate(e.choices))


def documentation_html(info: dict[str, Any], variables: list[fv.Variable]) -> str:
    """A self-contained documentation page for the FMU: the model, how to simulate it, its
    inputs, outputs and parameters (units, ranges, choices), the DOF numbering and every
    variable; it links to nothing outside the page."""
    esc = html.escape
    mid = info["model_name"]
    mesh = ",".join(map(str, info["elements"]))
    n_u = info["n_u"]

    def cell(x: object) -> str:
        return f"<td>{x}</td>"

    def start(v: fv.Variable) -> str:
        return "" if v.start is None else esc(_fmt(v.start))

    io_rows = "\n".join(
        "<tr>" + "".join(cell(c) for c in (esc(v.name), v.causality, esc(v.unit or ""),
                                           esc(v.description))) + "</tr>"
        for v in variables if v.causality in ("input", "output"))
    param_rows = "\n".join(
        "<tr>" + "".join(cell(c) for c in (
            esc(v.name), "Enumeration" if v.enumeration else v.type, start(v),
            esc(v.unit or ""),
            _range_text(v) if v.enumeration is None else _choices_html(v.enumeration),
            esc(v.description)))
        + "</tr>"
        for v in variables if v.causality == "parameter")
    dof_rows = "\n".join(
        f"<tr><td>u[{i}]</td><td>{fv.VR_U_BASE + i - 1}</td><td>{esc(d['label'])}</td>"
        f"<td>{esc(d.get('description') or d['label'])}</td></tr>"
        for i, d in enumerate(info["dofs"], start=1))
    all_rows = "\n".join(
        "<tr>" + "".join(cell(c) for c in (
            esc(v.name), v.vr, "Enumeration" if v.enumeration else v.type, v.causality,
            v.variability, esc(v.unit or ""), start(v), esc(v.description))) + "</tr>"
        for v in variables)
    outputs = [v.name for v in variables if v.causality == "output"]
    gauges = [v for v in variables if v.causality == "output" and v.name.startswith("u")]
    tol, hmin = fv.integrator_defaults(tuple(info["elements"]))
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{mid}</title>
<style>body{{font-family:sans-serif;max-width:70em}}td,th{{border:1px solid #ccc;padding:2px 6px}}
table{{border-collapse:collapse;font-size:90%}}code,pre{{background:#f4f4f4}}</style></head><body>
<h1>{mid}</h1>
<h2>The model</h2>
<p>A planar five-bar mechanism with flexible links, as an FMI 2.0 co-simulation FMU. Two
motor-driven cranks, link 1 (A&ndash;B, angle q1) and link 4 (E&ndash;D, angle q2), drive two
coupler links, link 2 (B&ndash;C) and link 3 (C&ndash;D); C is the end effector; the ground link
A&ndash;E has length L5. Each link is an Euler&ndash;Bernoulli beam of finite elements in the
ERLS (equivalent rigid link system) formulation: nonlinear rigid-body motion of the cranks plus
small elastic displacements of the nodes. This FMU's mesh is {mesh} elements on links 1&ndash;4:
{n_u} elastic DOFs u[1]&hellip;u[{n_u}] and the two crank angles, {info['n_x']} states. The
inputs are the two motor torques, held constant over each communication step. The integrator
runs inside the FMU.</p>
<h2>How to simulate it</h2>
<ul>
<li>Co-simulation, communication step 1 ms (the default experiment: 0&ndash;1 s, step 0.001 s);
other and variable steps are accepted, each step is split into internal substeps.</li>
<li>Set parameters between fmi2EnterInitializationMode and fmi2ExitInitializationMode (all
are fixed); Real ones with fmi2SetReal, Integer and enumeration ones with fmi2SetInteger.</li>
<li>Each step: fmi2SetReal the inputs tau1, tau2, fmi2DoStep, fmi2GetReal the outputs. The
outputs have no direct feedthrough from the inputs.</li>
<li>The start pose is q1_start, q2_start (default: the home pose), at rest, undeformed.</li>
</ul>
<p>With fmpy (Python; a torque step needs its time repeated in the input table, since fmpy
interpolates between rows):</p>
<pre>import numpy as np
from fmpy import simulate_fmu
u = np.array([(0.0, 0.5, 0.0), (0.01, 0.5, 0.0), (0.01, 0.0, 0.0), (0.02, 0.0, 0.0),
              (0.02, 0.0, -0.5), (0.03, 0.0, -0.5), (0.03, 0.0, 0.0), (1.0, 0.0, 0.0)],
             dtype=[("time", float), ("tau1", float), ("tau2", float)])
res = simulate_fmu("{mid}.fmu", stop_time=1.0, output_interval=1e-3, input=u,
                   output={outputs!r},
                   start_values={{"formulation": 0}})</pre>
<h2>Inputs and outputs</h2>
<table><tr><th>name</th><th>causality</th><th>unit</th><th>description</th></tr>
{io_rows}
</table>
<p>The strain-gauge outputs {", ".join(esc(v.name) for v in gauges)} are elastic DOFs of the
table below, read where the gauges sit: the tips of the cranks.</p>
<h2>Parameters</h2>
<p>The ranges are those of the XML (min and max are inclusive, as in FMI 2.0) and the FMU
checks the same numbers: an Integer or enumeration at fmi2SetInteger, every parameter at
fmi2ExitInitializationMode (fmi2Error and a log message naming the parameter). FMI 2.0 has no
exclusive bounds: a parameter that must be positive declares as min the smallest positive normal
double, 2.2250738585072014e-308, so 0 is refused.</p>
<table><tr><th>name</th><th>type</th><th>default</th><th>unit</th><th>range</th>
<th>description</th></tr>
{param_rows}
</table>
<h2>Elastic DOF numbering</h2>
<p>Nodal displacements and rotations of the mesh in the global frame (x, y in m, rotations
theta in rad); label theta_B(1) is the rotation of link 1's end at joint B, x_B the x
displacement of joint B. Variable u[i] has value reference {fv.VR_U_BASE} + i &minus; 1,
its rate ud[i] {fv.VR_UD_BASE} + i &minus; 1.</p>
<table><tr><th>DOF</th><th>value reference</th><th>label</th><th>meaning</th></tr>
{dof_rows}
</table>
<h2>Integrator</h2>
<p>Linearly implicit Rosenbrock methods with the stage matrix reduced to the second-order
structure, M + h&gamma;C + (h&gamma;)<sup>2</sup>K (one {info['n_z']}&times;{info['n_z']} LU per
substep), optionally
with the stages solved as the index-1 DAE in (z, dz/dt, d<sup>2</sup>z/dt<sup>2</sup>) (no
Cholesky per stage). Default: RODAS5P in the DAE form with error control (integrator_tol =
{tol:.3g}; substeps between integrator_hmin = {hmin:.3g} s and
integrator_hmax = {fv.DEFAULT_HMAX:g} s, landing exactly on the communication points), the
Jacobian at every substep, and a graded start after input jumps larger than
integrator_restart_dtau. With integrator_error_control = 0 each communication step H is split
into ceil(H/integrator_hmax) equal substeps. One fmi2DoStep does at most 20000 substeps: a longer
step is refused (fixed substeps) or discarded at the last accepted substep (error control). The
counters integrator_substeps, integrator_rejected and integrator_jacobians (Integer, read with
fmi2GetInteger) count since initialization. Keep the default settings unless you have measured
the accuracy of another.</p>
<h2>Errors</h2>
<p>Bad parameters (outside the ranges above; an unassemblable start pose; a start pose
outside the elbow-out working mode) are refused at fmi2ExitInitializationMode with fmi2Error and
a log message. Non-finite inputs give fmi2Error. A divergent step returns fmi2Discard and keeps
the last good state.</p>
<h2>All variables</h2>
<table><tr><th>name</th><th>vr</th><th>type</th><th>causality</th><th>variability</th>
<th>unit</th><th>start</th><th>description</th></tr>
{all_rows}
</table></body></html>
"""
