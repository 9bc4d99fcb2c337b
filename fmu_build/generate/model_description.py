"""modelDescription.xml and the FMU's documentation page, generated from the interface table
(:mod:`fmu_build.interface`)."""

from __future__ import annotations

import html
from typing import Any
from xml.sax.saxutils import quoteattr

from fmu_build import interface as fv


def _fmt(v: float | int) -> str:
    if isinstance(v, int):
        return str(v)
    return repr(float(v))


def model_description(info: dict[str, Any], variables: list[fv.Variable], guid: str,
                      sources: list[str], generation_date: str) -> str:
    """The FMI 2.0 modelDescription.xml text (``generation_date``: ISO 8601 UTC, see
    :func:`fmu_build.package.build.iso_date`)."""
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
        'generationTool="fmu_build (CasADi code generation + hand-written C runtime)" '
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
        ta = []
        if v.start is not None:
            ta.append(f'start="{_fmt(v.start)}"')
        if v.unit:
            ta.append(f'unit="{v.unit}"')
        for a, val in v.attrs.items():
            ta.append(f'{a}="{_fmt(val)}"')
        L.append(f"      <{v.type} {' '.join(ta)}/>")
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


def documentation_html(info: dict[str, Any], variables: list[fv.Variable]) -> str:
    """A self-contained documentation page for the FMU."""
    rows = "\n".join(
        f"<tr><td>{html.escape(v.name)}</td><td>{v.vr}</td><td>{v.type}</td>"
        f"<td>{v.causality}</td><td>{v.variability}</td><td>{html.escape(v.unit or '')}</td>"
        f"<td>{'' if v.start is None else html.escape(_fmt(v.start))}</td>"
        f"<td>{html.escape(v.description)}</td></tr>"
        for v in variables)
    methods = "".join(f"<li>{k}: {html.escape(n)} &mdash; {html.escape(d)}</li>"
                      for k, (n, d) in fv.METHODS.items())
    tol, hmin = fv.integrator_defaults(tuple(info["elements"]))
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{info['model_name']}</title>
<style>body{{font-family:sans-serif;max-width:70em}}td,th{{border:1px solid #ccc;padding:2px 6px}}
table{{border-collapse:collapse;font-size:90%}}</style></head><body>
<h1>{info['model_name']}</h1>
<p>Nonlinear planar flexible five-bar mechanism: ERLS finite-element model with
{info['n_u']} elastic DOFs (mesh {','.join(map(str, info['elements']))} elements per link) and the
two crank angles q1, q2 ({info['n_x']} states). Inputs are the two motor torques,
held constant over each communication step. FMI 2.0 co-simulation; the integrator runs inside
the FMU.</p>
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
step is refused (fixed substeps) or discarded at the last accepted substep (error control).
Methods (parameter integrator_method):</p>
<ul>{methods}</ul>
<p>See docs/fmu.md in the project for the measurements behind the defaults.</p>
<h2>Errors</h2>
<p>Bad parameters (non-positive E, J, a, b, m, lengths; an unassemblable start pose; a start pose
outside the elbow-out working mode) are refused at fmi2ExitInitializationMode with fmi2Error and
a log message. Non-finite inputs give fmi2Error. A divergent step returns fmi2Discard and keeps
the last good state.</p>
<h2>Variables</h2>
<table><tr><th>name</th><th>vr</th><th>type</th><th>causality</th><th>variability</th>
<th>unit</th><th>start</th><th>description</th></tr>
{rows}
</table></body></html>
"""
