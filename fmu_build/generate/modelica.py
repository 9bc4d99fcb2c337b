"""Generate the Modelica model of the plant from the one symbolic definition.

Usage: ``python -m fmu_build.generate.modelica --out modelica/FlexibleFiveBar.mo
[--elements 1,2,2,1]``.

The physics is *not* rewritten in Modelica: every CasADi function the FMU's C is generated from
(``{erls,consistent}_{massforce,energy}``, ``outputs``; built with ``cse=True`` exactly as
:mod:`fmu_build.generate.c_code` does) is printed instruction by instruction as the algorithm
section of a Modelica function. The SX virtual machine's work vector becomes a protected array
``w``, so each CasADi instruction is one Modelica assignment, e.g. ``w[12] := w[3]*w[7];``.
The two outputs of the same expression graph (C and Modelica) therefore cannot drift apart;
``tests/test_modelica.py``
regenerates the file and fails when the committed copy is stale.

Equations of motion: ``M(x) zdd = f(x, tau)``. Modelica tools handle that implicit form, but some
(rumoca) only simulate explicit ODEs, so the model is written explicitly, ``der(ud) = zdd``, with
``zdd`` from a generated function that factors ``M`` by a fully unrolled Cholesky decomposition
(literal indices only, no loops) and solves by forward/back substitution.

The file is one package without a Modelica Standard Library dependency:

- ``FlexibleFiveBar.Plant``: the plant, with the FMU's parameters, inputs, outputs and states.
- ``FlexibleFiveBar.ImpulseTest``: the plant driven by the impulse scenario of the FMU tests.
- ``FlexibleFiveBar.Functions``: the generated functions.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import casadi as ca

from fmu_build import interface as fv
from fmu_build.model import formulations
from fmu_build.model.layout import DEFAULT_LAYOUT, layout_of
from fmu_build.model.mesh import DEFAULT_ELEMENTS, Mesh, parse_elements
from fmu_build.model.params import PARAM_NAMES
from fmu_build.model.symbolic import build_model
from fmu_build.reference import DT, IMPULSES, T_END

PACKAGE = "FlexibleFiveBar"
INDENT = "  "


# ------------------------------------------------------------------------------------------
# Printing one SX function


def real_literal(v: float) -> str:
    """A Modelica Real literal for ``v`` that round-trips exactly (parenthesized if negative)."""
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"cannot print the non-finite constant {v!r} as a Modelica literal")
    text = repr(v)
    if "e" not in text and "." not in text:
        text += ".0"
    return f"({text})" if text.startswith("-") else text


def mo_string(text: str) -> str:
    """A Modelica string literal (description strings)."""
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _bool01(cond: str) -> str:
    return f"(if {cond} then 1.0 else 0.0)"


#: Unary CasADi operations: opcode -> Modelica expression of the operand.
_UNARY: dict[int, Callable[[str], str]] = {
    ca.OP_ASSIGN: lambda a: a,
    ca.OP_NEG: lambda a: f"-{a}",
    ca.OP_EXP: lambda a: f"exp({a})",
    ca.OP_LOG: lambda a: f"log({a})",
    ca.OP_SQRT: lambda a: f"sqrt({a})",
    ca.OP_SQ: lambda a: f"{a}*{a}",
    ca.OP_TWICE: lambda a: f"2.0*{a}",
    ca.OP_SIN: lambda a: f"sin({a})",
    ca.OP_COS: lambda a: f"cos({a})",
    ca.OP_TAN: lambda a: f"tan({a})",
    ca.OP_ASIN: lambda a: f"asin({a})",
    ca.OP_ACOS: lambda a: f"acos({a})",
    ca.OP_ATAN: lambda a: f"atan({a})",
    ca.OP_SINH: lambda a: f"sinh({a})",
    ca.OP_COSH: lambda a: f"cosh({a})",
    ca.OP_TANH: lambda a: f"tanh({a})",
    ca.OP_FABS: lambda a: f"abs({a})",
    ca.OP_SIGN: lambda a: f"sign({a})",
    ca.OP_FLOOR: lambda a: f"floor({a})",
    ca.OP_CEIL: lambda a: f"ceil({a})",
    ca.OP_INV: lambda a: f"1.0/{a}",
    ca.OP_NOT: lambda a: _bool01(f"{a} == 0.0"),
    ca.OP_LOG1P: lambda a: f"log(1.0 + {a})",
    ca.OP_EXPM1: lambda a: f"(exp({a}) - 1.0)",
}

#: Binary CasADi operations: opcode -> Modelica expression of the two operands.
_BINARY: dict[int, Callable[[str, str], str]] = {
    ca.OP_ADD: lambda a, b: f"{a} + {b}",
    ca.OP_SUB: lambda a, b: f"{a} - {b}",
    ca.OP_MUL: lambda a, b: f"{a}*{b}",
    ca.OP_DIV: lambda a, b: f"{a}/{b}",
    ca.OP_POW: lambda a, b: f"{a}^{b}",
    ca.OP_CONSTPOW: lambda a, b: f"{a}^{b}",
    ca.OP_ATAN2: lambda a, b: f"atan2({a}, {b})",
    ca.OP_FMIN: lambda a, b: f"min({a}, {b})",
    ca.OP_FMAX: lambda a, b: f"max({a}, {b})",
    ca.OP_HYPOT: lambda a, b: f"sqrt({a}*{a} + {b}*{b})",
    # C fmod truncates toward zero, as Modelica's rem().
    ca.OP_FMOD: lambda a, b: f"rem({a}, {b})",
    ca.OP_COPYSIGN: lambda a, b: f"(if {b} < 0.0 then -abs({a}) else abs({a}))",
    ca.OP_LT: lambda a, b: _bool01(f"{a} < {b}"),
    ca.OP_LE: lambda a, b: _bool01(f"{a} <= {b}"),
    ca.OP_EQ: lambda a, b: _bool01(f"{a} == {b}"),
    ca.OP_NE: lambda a, b: _bool01(f"{a} <> {b}"),
    ca.OP_AND: lambda a, b: _bool01(f"{a} <> 0.0 and {b} <> 0.0"),
    ca.OP_OR: lambda a, b: _bool01(f"{a} <> 0.0 or {b} <> 0.0"),
    ca.OP_IF_ELSE_ZERO: lambda a, b: f"(if {a} <> 0.0 then {b} else 0.0)",
}


def _op_name(op: int) -> str:
    for name in dir(ca):
        if name.startswith("OP_") and getattr(ca, name) == op:
            return name
    return str(op)


@dataclass(frozen=True)
class Port:
    """A function argument: Modelica name, size (flat, column-major) and description."""

    name: str
    size: int
    description: str


#: Maximal number of CasADi instructions printed into one Modelica function. rumoca's
#: translation time grows quadratically with the number of statements of a function (measured,
#: 0.10.2: 1000 statements 0.9 s, 2000 3.5 s, 4000 16 s; 16 functions of 250 statements 1.5 s;
#: the unsplit plant took 313 s), so long functions are split into parts called from a short
#: driver. The parts pass the whole work vector as one array (``r := s;``): copying only the
#: live slots element by element made the file 3.5 times longer and slower to compile. Parts of
#: 100, 250, 500 and 1000 instructions compiled in 18, 15-19, 28 and 58 s (wall, loaded machine).
CHUNK = 250


def _statement(fn: ca.Function, k: int, ins: Sequence[str], nz_in: list[list[int]],
               out_ref: Callable[[int, int], str], w: Callable[[int], str]) -> str:
    """The Modelica assignment of instruction k."""
    op = fn.instruction_id(k)
    arg = fn.instruction_input(k)
    res = fn.instruction_output(k)
    if op == ca.OP_CONST:
        return f"{w(res[0])} := {real_literal(fn.instruction_constant(k))};"
    if op == ca.OP_INPUT:
        return f"{w(res[0])} := {ins[arg[0]]}[{nz_in[arg[0]][arg[1]] + 1}];"
    if op == ca.OP_OUTPUT:
        return f"{out_ref(res[0], res[1])} := {w(arg[0])};"
    if op in _BINARY:
        return f"{w(res[0])} := {_BINARY[op](w(arg[0]), w(arg[1]))};"
    if op in _UNARY:
        return f"{w(res[0])} := {_UNARY[op](w(arg[0]))};"
    raise NotImplementedError(
        f"{fn.name()}: CasADi operation {_op_name(op)} has no Modelica translation")


def casadi_function(fn: ca.Function, name: str, description: str, inputs: Sequence[Port],
                    outputs: Sequence[Port], chunk: int = CHUNK) -> list[str]:
    """Modelica functions that evaluate the SX function ``fn`` instruction by instruction.

    Each CasADi instruction becomes one assignment to the work array ``w`` (the SX virtual
    machine's work vector), e.g. ``w[12] := w[3]*w[7];``. A function with more than ``chunk``
    instructions is split into consecutive parts: part ``NAME_cK`` takes the inputs and the work
    vector left by part K-1 and returns the updated work vector and the output entries it
    computed; ``NAME`` calls the parts in order and scatters those entries into its outputs.

    Args:
        fn: an SX function; sparse outputs are zero-filled first.
        name, description: Modelica name and description string.
        inputs, outputs: the ports, in the order of ``fn``'s inputs and outputs.
        chunk: the maximal number of instructions per Modelica function.

    Returns:
        The lines, indented for the functions package.
    """
    if not fn.is_a("SXFunction"):
        raise TypeError(f"{fn.name()} is not an SXFunction")
    ins = [p.name for p in inputs]
    nz_in = [list(fn.sparsity_in(i).find()) for i in range(fn.n_in())]
    nz_out = [list(fn.sparsity_out(i).find()) for i in range(fn.n_out())]
    n_work = max(1, fn.sz_w())
    n_instr = fn.n_instructions()
    zero_fill = [f"{p.name}[{k + 1}] := 0.0;" for i, p in enumerate(outputs)
                 if not fn.sparsity_out(i).is_dense() for k in range(p.size)]

    if n_instr <= chunk:
        body = zero_fill + [
            _statement(fn, k, ins, nz_in,
                       lambda i, j: f"{outputs[i].name}[{nz_out[i][j] + 1}]",
                       lambda s: f"w[{s + 1}]")
            for k in range(n_instr)]
        return modelica_function(name, description, inputs, outputs,
                                 [f"Real w[{n_work}] \"CasADi work vector\";"], body)

    bounds = list(range(0, n_instr, chunk)) + [n_instr]
    n_parts = len(bounds) - 1
    lines: list[str] = []
    driver_decl = [f"Real w[{n_work}] \"CasADi work vector\";"]
    driver: list[str] = list(zero_fill)
    for c_idx, (a, b) in enumerate(zip(bounds[:-1], bounds[1:], strict=True), start=1):
        cname = f"{name}_c{c_idx}"
        written = [(fn.instruction_output(k)[0], fn.instruction_output(k)[1])
                   for k in range(a, b) if fn.instruction_id(k) == ca.OP_OUTPUT]
        o_pos = {io: j for j, io in enumerate(written)}
        c_in = list(inputs)
        if c_idx > 1:
            c_in.append(Port("s", n_work, "work vector left by the previous part"))
        c_out = [Port("r", n_work, "work vector")]
        if written:
            c_out.append(Port("o", len(written), "output entries computed here"))
        body = ["r := s;" if c_idx > 1 else f"r := fill(0.0, {n_work});"]
        body += [_statement(fn, k, ins, nz_in, lambda i, j, o_pos=o_pos: f"o[{o_pos[(i, j)] + 1}]",
                            lambda s: f"r[{s + 1}]")
                 for k in range(a, b)]
        lines += modelica_function(cname, f"{name}, part {c_idx} of {n_parts}", c_in, c_out,
                                   [], body)
        call = f"{cname}({', '.join(ins + (['w'] if c_idx > 1 else []))})"
        if written:
            driver_decl.append(f"Real o{c_idx}[{len(written)}];")
            driver.append(f"(w, o{c_idx}) := {call};")
        else:
            driver.append(f"w := {call};")
        driver += [f"{outputs[i].name}[{nz_out[i][j] + 1}] := o{c_idx}[{jj + 1}];"
                   for jj, (i, j) in enumerate(written)]
    lines += modelica_function(name, description, inputs, outputs, driver_decl, driver)
    return lines


def modelica_function(name: str, description: str, inputs: Sequence[Port],
                      outputs: Sequence[Port], protected: Sequence[str],
                      body: Sequence[str]) -> list[str]:
    """Lines of a Modelica function (indented one level, for a package)."""
    i1, i2 = INDENT, 2 * INDENT
    lines = [f"{i1}function {name} {mo_string(description)}"]
    lines += [f"{i2}input Real {p.name}[{p.size}] {mo_string(p.description)};" for p in inputs]
    lines += [f"{i2}output Real {p.name}[{p.size}] {mo_string(p.description)};"
              for p in outputs]
    if protected:
        lines.append(f"{i1}protected")
        lines += [f"{i2}{decl}" for decl in protected]
    lines.append(f"{i1}algorithm")
    lines += [f"{i2}{s}" for s in body]
    lines.append(f"{i1}end {name};")
    return lines


# ------------------------------------------------------------------------------------------
# Unrolled dense SPD solve


def cholesky_solve_statements(n: int) -> list[str]:
    """Statements solving ``M a = f`` (M[n*n] column-major, SPD) by unrolled Cholesky.

    ``M = L L^T`` with ``L`` lower triangular, stored row by row in ``L[n*n]``; literal indices
    only, so no loop bounds need to be evaluated.
    """

    def m(i: int, j: int) -> str:  # 0-based (row, col) -> column-major M
        return f"M[{j * n + i + 1}]"

    def lo(i: int, j: int) -> str:
        return f"L[{i * n + j + 1}]"

    stmts: list[str] = []
    for j in range(n):
        sub = [f" - {lo(j, k)}*{lo(j, k)}" for k in range(j)]
        stmts.append(f"{lo(j, j)} := sqrt({m(j, j)}{''.join(sub)});")
        for i in range(j + 1, n):
            sub = [f" - {lo(i, k)}*{lo(j, k)}" for k in range(j)]
            stmts.append(f"{lo(i, j)} := ({m(i, j)}{''.join(sub)})/{lo(j, j)};")
    for i in range(n):
        sub = [f" - {lo(i, k)}*y[{k + 1}]" for k in range(i)]
        stmts.append(f"y[{i + 1}] := (f[{i + 1}]{''.join(sub)})/{lo(i, i)};")
    for i in reversed(range(n)):
        sub = [f" - {lo(k, i)}*a[{k + 1}]" for k in range(i + 1, n)]
        stmts.append(f"a[{i + 1}] := (y[{i + 1}]{''.join(sub)})/{lo(i, i)};")
    return stmts


# ------------------------------------------------------------------------------------------
# The package


def _cse(fn: ca.Function) -> ca.Function:
    """The same function rebuilt with common-subexpression elimination, as codegen.py does."""
    ins = fn.sx_in()
    return ca.Function(fn.name(), ins, fn.call(ins), fn.name_in(), fn.name_out(), {"cse": True})


def _dof_unit(label: str) -> str:
    return "rad" if label.startswith("theta") else "m"


def _state_vector(mesh: Mesh) -> str:
    n = mesh.n_u
    parts = [f"ud[{i + 1}]" for i in range(n)] + ["qd1", "qd2"]
    parts += [f"u[{i + 1}]" for i in range(n)] + ["q1", "q2"]
    return "{" + ", ".join(parts) + "}"


def parameter_declarations(variables: list[fv.Variable], indent: str) -> list[str]:
    """Modelica declarations of the FMU's parameters that the equations have (all but the
    integrator settings), from the interface table."""
    out = []
    for v in variables:
        if v.causality != "parameter" or fv.runtime_only(v):
            continue
        mods = [f'unit="{v.unit}"'] if v.unit else []
        if v.type == "Integer":
            mods += [f"{k}={int(v.attrs[k])}" for k in ("min", "max") if k in v.attrs]
            value = str(int(v.start or 0))
        else:
            value = real_literal(float(v.start or 0.0))
        mod = f"({', '.join(mods)})" if mods else ""
        out.append(f"{indent}parameter {v.type} {v.name}{mod} = {value} "
                   f"{mo_string(v.description)};")
    return out


def _dispatch(call: str, target: str, indent: str) -> list[str]:
    """``if formulation == k then target := <name>_call ...`` over the registered formulations,
    formulation 0 (the default) in the final ``else``."""
    forms = formulations.names()
    out = []
    for k, form in enumerate(forms[1:], start=1):
        out.append(f"{indent}{'if' if k == 1 else 'elseif'} formulation == {k} then")
        out.append(f"{indent}{INDENT}{target} := {form}_{call};")
    if len(forms) > 1:
        out.append(f"{indent}else")
    out.append(f"{indent}{INDENT if len(forms) > 1 else ''}{target} := "
               f"{forms[0]}_{call};")
    if len(forms) > 1:
        out.append(f"{indent}end if;")
    return out


def generate_text(elements: tuple[int, ...] = DEFAULT_ELEMENTS,
                  variables: list[fv.Variable] | None = None) -> str:
    """The complete Modelica source of the package for ``elements`` beam elements per link;
    the parameters are those of ``variables`` (default: the interface table of the mesh)."""
    if variables is None:
        variables = fv.variables(fv.model_info(tuple(elements)))
    sm = build_model(tuple(elements))
    mesh = sm.mesh
    g1, g2 = (i + 1 for i in layout_of(mesh).gauge_u)  # 1-based Modelica indices of the gauges
    alias = DEFAULT_LAYOUT.gauge_names[1]  # the tip output's name on the default mesh
    n_u, n_z, n_x = mesh.n_u, mesh.n_z, mesh.n_x
    n_p = len(PARAM_NAMES)
    x_port = Port("x", n_x, "states [ud; qd1; qd2; u; q1; q2]")
    p_port = Port("p", n_p, "parameters [" + ", ".join(PARAM_NAMES) + "]")
    tau_port = Port("tau", 2, "motor torques [tau1; tau2] (N.m)")
    i1, i2 = INDENT, 2 * INDENT
    el = ",".join(str(e) for e in mesh.elements)
    out: list[str] = [
        "// Generated by fmu_build.generate.modelica from the CasADi model in"
        " fmu_build/model/symbolic.py:",
        "// do not edit. Regenerate with",
        f"//   python -m fmu_build.generate.modelica --out modelica/{PACKAGE}.mo --elements {el}",
        f"package {PACKAGE} \"Flexible five-bar mechanism, ERLS finite-element model "
        f"(mesh {el}, {n_u} elastic DOFs)\"",
        "",
        f"{i1}package Functions \"Functions printed from the CasADi expression graphs\"",
    ]
    fn_lines: list[str] = []
    for form in formulations.names():
        fn_lines += casadi_function(
            _cse(sm[f"{form}_massforce"]), f"{form}_massforce",
            f"mass matrix M(x, p) and force vector f(x, tau, p) of the {form} formulation: "
            "M zdd = f",
            [x_port, tau_port, p_port],
            [Port("M", n_z * n_z, "mass matrix, column-major"),
             Port("f", n_z, "generalized forces")])
        fn_lines += casadi_function(
            _cse(sm[f"{form}_energy"]), f"{form}_energy",
            f"mechanical energy of the {form} formulation (J)",
            [x_port, p_port], [Port("E", 1, "kinetic + elastic + gravity energy")])
    fn_lines += casadi_function(
        _cse(sm["outputs"]), "outputs", "end-effector position (joint C) with elastic displacement",
        [x_port, p_port], [Port("C", 2, "[xC; yC] (m)")])
    fn_lines += modelica_function(
        "solve_spd", f"solve M a = f for a symmetric positive definite {n_z}x{n_z} M "
        "(unrolled Cholesky)",
        [Port("M", n_z * n_z, "matrix, column-major"), Port("f", n_z, "right-hand side")],
        [Port("a", n_z, "solution")],
        [f"Real L[{n_z * n_z}] \"Cholesky factor, row-major, lower triangle used\";",
         f"Real y[{n_z}] \"forward substitution result\";"],
        cholesky_solve_statements(n_z))
    # accelerations: the formulations of the registry behind the integer switch
    forms_doc = ", ".join(f"{k} = {n}" for k, n in enumerate(formulations.names()))
    fn_lines += [
        f"{i1}function accelerations \"accelerations zdd = M^-1 f of the selected formulation\"",
        f"{i2}input Real x[{n_x}] \"{x_port.description}\";",
        f"{i2}input Real tau[2] \"{tau_port.description}\";",
        f"{i2}input Real p[{n_p}] \"{p_port.description}\";",
        f"{i2}input Integer formulation {mo_string(forms_doc)};",
        f"{i2}output Real zdd[{n_z}] \"second derivatives of z = [u; q1; q2]\";",
        f"{i1}protected",
        f"{i2}Real M[{n_z * n_z}];",
        f"{i2}Real f[{n_z}];",
        f"{i1}algorithm",
        *_dispatch("massforce(x, tau, p)", "(M, f)", i2),
        f"{i2}zdd := solve_spd(M, f);",
        f"{i1}end accelerations;",
        f"{i1}function energy \"mechanical energy of the selected formulation (J)\"",
        f"{i2}input Real x[{n_x}] \"{x_port.description}\";",
        f"{i2}input Real p[{n_p}] \"{p_port.description}\";",
        f"{i2}input Integer formulation {mo_string(forms_doc)};",
        f"{i2}output Real E \"kinetic + elastic + gravity energy\";",
        f"{i1}protected",
        f"{i2}Real e[1];",
        f"{i1}algorithm",
        *_dispatch("energy(x, p)", "e", i2),
        f"{i2}E := e[1];",
        f"{i1}end energy;",
    ]
    out += [INDENT + line for line in fn_lines]
    out += [f"{i1}end Functions;", ""]

    # the plant model
    F = "Functions."
    plant: list[str] = [
        f"{i1}model Plant \"Flexible five-bar plant: same parameters, inputs, outputs and states "
        "as the FMU\"",
    ]
    plant += parameter_declarations(variables, i2)
    plant += [
        f"{i2}input Real tau1(unit=\"N.m\", start=0.0) \"motor torque on crank 1 (q1)\";",
        f"{i2}input Real tau2(unit=\"N.m\", start=0.0) \"motor torque on crank 4 (q2)\";",
        f"{i2}output Real q1(unit=\"rad\", start=q1_start, fixed=true) "
        "\"crank angle q1 (link 1, A-B)\";",
        f"{i2}output Real q2(unit=\"rad\", start=q2_start, fixed=true) "
        "\"crank angle q2 (link 4, E-D)\";",
        f"{i2}output Real u{g1}(unit=\"rad\") "
        f"\"elastic rotation at the tip (B end) of link 1 (strain gauge 1, = u[{g1}])\";",
        f"{i2}output Real u{g2}(unit=\"rad\") "
        f"\"elastic rotation at the tip (D end) of link 4 (strain gauge 2, = u[{g2}])\";",
    ]
    if alias != f"u{g2}":
        plant.append(f"{i2}output Real {alias}(unit=\"rad\") \"alias of u{g2}\";")
    plant += [
        f"{i2}output Real xC(unit=\"m\") "
        "\"end effector (joint C) x position, elastic displacement included\";",
        f"{i2}output Real yC(unit=\"m\") "
        "\"end effector (joint C) y position, elastic displacement included\";",
        f"{i2}Real qd1(unit=\"rad/s\", start=qd1_start, fixed=true) \"crank rate dq1/dt\";",
        f"{i2}Real qd2(unit=\"rad/s\", start=qd2_start, fixed=true) \"crank rate dq2/dt\";",
    ]
    labels = mesh.labels
    plant += [
        f"{i2}Real u[{n_u}](each start=0.0, each fixed=true) "
        + mo_string("elastic DOFs, global frame: " + ", ".join(
            f"{i + 1} {lab} ({_dof_unit(lab)})" for i, lab in enumerate(labels))) + ";",
        f"{i2}Real ud[{n_u}](each start=0.0, each fixed=true) \"rates of the elastic DOFs\";",
        f"{i2}Real energy(unit=\"J\") "
        "\"mechanical energy (kinetic + elastic + gravity) of the selected formulation\";",
        f"{i1}protected",
        f"{i2}parameter Real p[{n_p}] = {{" + ", ".join(PARAM_NAMES) + "} "
        "\"parameter vector of the generated functions\";",
        f"{i2}Real x[{n_x}] \"state vector [ud; qd1; qd2; u; q1; q2]\";",
        f"{i2}Real zdd[{n_z}] \"accelerations [der(ud); der(qd1); der(qd2)]\";",
        f"{i2}Real C[2] \"end-effector position\";",
        f"{i1}equation",
        f"{i2}x = {_state_vector(mesh)};",
        f"{i2}zdd = {F}accelerations(x, {{tau1, tau2}}, p, formulation);",
    ]
    plant += [f"{i2}der(ud[{i + 1}]) = zdd[{i + 1}];" for i in range(n_u)]
    plant += [
        f"{i2}der(qd1) = zdd[{n_u + 1}];",
        f"{i2}der(qd2) = zdd[{n_u + 2}];",
    ]
    plant += [f"{i2}der(u[{i + 1}]) = ud[{i + 1}];" for i in range(n_u)]
    plant += [
        f"{i2}der(q1) = qd1;",
        f"{i2}der(q2) = qd2;",
        f"{i2}u{g1} = u[{g1}];",
        f"{i2}u{g2} = u[{g2}];",
    ]
    if alias != f"u{g2}":
        plant.append(f"{i2}{alias} = u[{g2}];")
    plant += [
        f"{i2}C = {F}outputs(x, p);",
        f"{i2}xC = C[1];",
        f"{i2}yC = C[2];",
        f"{i2}energy = {F}energy(x, p, formulation);",
        f"{i1}end Plant;",
        "",
    ]
    out += plant

    # the impulse scenario
    def pulse(col: int) -> str:
        terms = [f"(if time >= {real_literal(t0)} and time < {real_literal(t1)} then "
                 f"{real_literal(amp[col])} else 0.0)"
                 for t0, t1, *amp in IMPULSES if amp[col] != 0.0]
        return " + ".join(terms) if terms else "0.0"

    out += [
        f"{i1}model ImpulseTest \"the plant from home at rest, driven by the impulse torques of "
        "the FMU tests\"",
        f"{i2}Plant plant;",
        f"{i1}equation",
        f"{i2}plant.tau1 = {pulse(0)};",
        f"{i2}plant.tau2 = {pulse(1)};",
        f"{i2}annotation(experiment(StartTime=0, StopTime={real_literal(T_END)}, "
        f"Interval={real_literal(DT)}, Tolerance=1e-08));",
        f"{i1}end ImpulseTest;",
        f"end {PACKAGE};",
        "",
    ]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    ap = argparse.ArgumentParser(prog="python -m fmu_build.generate.modelica", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path(f"modelica/{PACKAGE}.mo"))
    ap.add_argument("--elements", default="1,2,2,1", help="elements per link, e.g. 4,4,4,4")
    args = ap.parse_args(argv)
    try:
        elements = parse_elements(args.elements)
    except ValueError as exc:
        print(f"error: --elements {exc}", file=sys.stderr)
        return 2
    text = generate_text(elements)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"wrote {args.out} ({len(text.splitlines())} lines)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
