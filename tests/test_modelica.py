"""The generated Modelica model (modelica/FlexibleFiveBar.mo), checked by an independent compiler.

rumoca (PyPI, a Rust Modelica compiler with its own parser, flattener and ODE solvers) compiles
the committed model and simulates the impulse scenario of the FMU tests; q1, q2, u1, u18, xC, yC
are compared with

- the Python reference (scipy Radau, rtol 1e-10, on the same generated equations; cached under
  build/ by ``fmu_build.reference``), which measures rumoca's integration error, and
- the FMU itself (built fresh by the ``fmu_path`` fixture of tests/conftest.py), end to end.

Tolerances (over the 1 s test, 1 ms output grid):

- rumoca runs BDF with rtol 1e-8, atol 1e-10. Its local error per step is then about
  rtol * |q| = 3e-8 rad on the crank angles (|q| ~ 3 rad) and below 1e-10 on u (|u| < 7e-3 rad);
  the Radau reference is 100 times tighter (rtol 1e-10, atol 1e-10/1e-13). We allow a global error
  of a few local tolerances: 1e-7 rad on q1, q2, u1, u18 and 1e-7 m on C (C moves by L * dq,
  L < 1 m). Measured (rumoca 0.10.2): 3.8e-9 rad on q, 1.4e-9 rad on u.
- FMU vs rumoca: the FMU's accuracy bar against the same reference is 1e-6 rad on q and
  2 um on C (tests/test_fmu_accuracy.py); its u error measures 1.4e-8 to 4.4e-8 rad at
  its default settings (the runtime's integrator changed while this was written) and we allow
  1e-6 rad (6000 times below the u1 peak of 6.4e-3 rad). The bounds are those plus rumoca's 1e-7.
- The response is large compared with every bound (q swings by 0.25 rad, u1 peaks at 6.4e-3 rad),
  so a wrong coefficient in any term that the scenario excites would show.

A second run uses the consistent formulation (Integer switch at run time) with every parameter
and start value changed and gravity on, against Radau on the same parameters (so a default value
printed in place of a parameter would show), with the same bounds.

Horizon: the full 1 s of the FMU test for the ERLS formulation. rumoca's compile of the 32 kline
model takes about 11 s of CPU and each simulation about 16 s of setup (roughly independent of
the horizon: 1 ms costs nearly as much as 0.2 s) plus the integration (about 20 s for 1 s at
rtol 1e-8), so a shorter horizon would save little; the consistent formulation is run over 50 ms.
The whole file takes about 80 s of CPU (2-2.5 min wall on a loaded two-core machine).
"""

from __future__ import annotations

import math
import pathlib
import re
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
import pytest
import rumoca
from fmu_support import initialize, make_slave, run_impulse

from fmu_build.generate import modelica as modelica_gen
from fmu_build.model.layout import DEFAULT_LAYOUT
from fmu_build.model.params import DEFAULT_PARAMS, Params
from fmu_build.reference import Reference, cached_reference

ROOT = pathlib.Path(__file__).resolve().parent.parent
MODEL_FILE = ROOT / "modelica" / "FlexibleFiveBar.mo"
N_U = DEFAULT_LAYOUT.n_u
#: Indices into the reference state x = [ud; qd; u; q] of the compared outputs.
COLUMNS = dict(zip(DEFAULT_LAYOUT.output_names, DEFAULT_LAYOUT.y_index.tolist(), strict=True))

RUMOCA_RTOL, RUMOCA_ATOL = 1e-8, 1e-10
T_END, DT = 1.0, 1e-3
#: rumoca against the Radau reference (see the module docstring).
BOUND_REF = {"q1": 1e-7, "q2": 1e-7, "u1": 1e-7, "u18": 1e-7, "C": 1e-7}
#: rumoca against the FMU: the FMU's accuracy (bar or allowance) plus rumoca's bound.
BOUND_FMU = {"q1": 1e-6 + 1e-7, "q2": 1e-6 + 1e-7, "u1": 1e-6 + 1e-7, "u18": 1e-6 + 1e-7,
             "C": 2e-6 + 1e-7}


@dataclass
class RumocaRun:
    """The impulse scenario simulated by rumoca, on the 1 ms grid."""

    t: np.ndarray
    y: dict[str, np.ndarray]
    compile_seconds: float
    simulate_seconds: float


def _on_grid(t: np.ndarray, dt: float) -> np.ndarray:
    """Indices of the first occurrence of each grid time (events repeat a time point)."""
    k = np.rint(t / dt)
    assert np.all(np.abs(t - k * dt) < 1e-9), "rumoca returned points off the output grid"
    _, first = np.unique(k, return_index=True)
    return first


@pytest.fixture(scope="module")
def rumoca_model() -> tuple[Any, float]:
    """The committed model's ImpulseTest compiled by rumoca, and the compile time [s]."""
    t0 = time.perf_counter()
    model = rumoca.Session().load(str(MODEL_FILE), model="FlexibleFiveBar.ImpulseTest")
    return model, time.perf_counter() - t0


def _simulate(model: Any, t_end: float, params: dict[str, float] | None = None
              ) -> tuple[np.ndarray, dict[str, np.ndarray], float]:
    """Simulate with rumoca's BDF; (grid times, outputs, seconds)."""
    t0 = time.perf_counter()
    res = model.simulate((0.0, t_end), dt=DT, params=params,
                         config=rumoca.SimConfig(solver="bdf", rtol=RUMOCA_RTOL,
                                                 atol=RUMOCA_ATOL))
    secs = time.perf_counter() - t0
    t = np.asarray(res.time, dtype=float)
    idx = _on_grid(t, DT)
    y = {name: np.asarray(res[f"plant.{name}"], dtype=float)[idx]
         for name in ("q1", "q2", "u1", "u18", "xC", "yC", "energy")}
    return t[idx], y, secs


@pytest.fixture(scope="module")
def radau() -> Reference:
    """The Radau reference of the impulse test (ERLS formulation, default mesh)."""
    return cached_reference()


def _errors(y: dict[str, np.ndarray], other: dict[str, np.ndarray]) -> dict[str, float]:
    """Max differences of q1, q2, u1, u18 and of the end-effector position C."""
    n = min(y["q1"].size, other["q1"].size)
    err = {k: float(np.max(np.abs(y[k][:n] - other[k][:n]))) for k in COLUMNS}
    err["C"] = float(np.max(np.hypot(y["xC"][:n] - other["xC"][:n],
                                     y["yC"][:n] - other["yC"][:n])))
    return err


def _reference_outputs(ref: Reference) -> dict[str, np.ndarray]:
    out = {k: ref.x[:, c] for k, c in COLUMNS.items()}
    out["xC"], out["yC"] = ref.C[:, 0], ref.C[:, 1]
    return out


# ------------------------------------------------------------------------------------------
# generation


def test_committed_model_is_up_to_date() -> None:
    """The committed file is exactly what the generator prints from the current model."""
    text = modelica_gen.generate_text()
    assert MODEL_FILE.read_text() == text, (
        "modelica/FlexibleFiveBar.mo is stale: run "
        "`python -m fmu_build.generate.modelica --out modelica/FlexibleFiveBar.mo`")


def test_every_printed_function_is_a_casadi_function_of_the_model() -> None:
    """The plant's physics comes only from printed CasADi graphs: each generated function is
    one of the model's functions (or a part of one), the solve, or the formulation switch."""
    text = MODEL_FILE.read_text()
    names = re.findall(r"^\s*function (\w+)", text, flags=re.MULTILINE)
    base = {re.sub(r"_c\d+$", "", n) for n in names}
    assert base == {"erls_massforce", "erls_energy", "consistent_massforce",
                    "consistent_energy", "outputs", "solve_spd", "accelerations", "energy"}
    # the number of printed assignments equals the number of CasADi instructions
    sm = modelica_gen.build_model()
    n_instr = sum(modelica_gen._cse(sm[n]).n_instructions()  # noqa: SLF001
                  for n in ("erls_massforce", "erls_energy", "consistent_massforce",
                            "consistent_energy", "outputs"))
    # one assignment per instruction: to the work vector, to an output part, or (in the
    # unsplit outputs function) straight to C
    n_stmt = len(re.findall(r"^\s*(?:r|w|o)\[\d+\] := ", text, flags=re.MULTILINE))
    n_stmt += len(re.findall(r"^\s*C\[\d+\] := w\[", text, flags=re.MULTILINE))
    assert n_stmt == n_instr


_DECL = re.compile(r"^\s*(?:(parameter|input|output) )?(Real|Integer) (\w+)(?:\[(\d+)\])?"
                   r"(?:\((.*?)\))?(?: = ([^\s\"]+))? \"")


def _plant_declarations(text: str) -> dict[str, dict[str, Any]]:
    """Public declarations of FlexibleFiveBar.Plant: name -> prefix, type, size, attrs, value."""
    body = text[text.index("  model Plant "):text.index("  end Plant;")]
    public = body[:body.index("\n  protected\n")]
    out: dict[str, dict[str, Any]] = {}
    for line in public.splitlines()[1:]:
        m = _DECL.match(line)
        assert m, f"unparsed declaration: {line!r}"
        prefix, typ, name, size, attrs, value = m.groups()
        amap = dict(re.findall(r"(\w+)=(\"[^\"]*\"|[^,]+)", attrs or ""))
        out[name] = {"prefix": prefix or "local", "type": typ, "size": int(size or 0),
                     "unit": amap.get("unit", "").strip('"') or None, "value": value}
    return out


def test_plant_has_the_fmus_variables(model_description: Any) -> None:
    """Every FMU variable except the FMU integrator's own settings and counters is declared in
    Plant with the same causality, type (Integer for an enumeration), unit and (parameters)
    default."""
    decl = _plant_declarations(MODEL_FILE.read_text())
    seen = set()
    for v in model_description.modelVariables:
        if v.name.startswith("integrator_") or v.name == "jacobian_interval":
            continue
        m = re.fullmatch(r"(\w+)\[(\d+)\]", v.name)
        if m:  # u[i], ud[i]: arrays in Modelica
            d = decl[m.group(1)]
            assert 1 <= int(m.group(2)) <= d["size"], v.name
            assert d["prefix"] == v.causality == "local", v.name
            seen.add(m.group(1))
            continue
        assert v.name in decl, f"{v.name} is not declared in FlexibleFiveBar.Plant"
        d = decl[v.name]
        seen.add(v.name)
        assert d["prefix"] == v.causality, (v.name, d["prefix"], v.causality)
        # an FMI enumeration (the formulation switch) is an Integer with min/max in Modelica
        fmu_type = "Integer" if v.type == "Enumeration" else v.type
        assert d["type"] == fmu_type, (v.name, d["type"], v.type)
        if v.unit is not None and not d["size"]:
            assert d["unit"] == v.unit, (v.name, d["unit"], v.unit)
        if v.causality == "parameter":
            assert float(d["value"]) == float(v.start), (v.name, d["value"], v.start)
    assert seen == set(decl), set(decl) - seen


def _op_check_function() -> ca.Function:
    """An SX function using every operation the printer translates."""
    x = ca.SX.sym("x", 3)
    p = ca.SX.sym("p", 2)
    a, b, c = x[0], x[1], x[2]  # a in (0, 1), b > 1, c < 0
    outs = [
        a + b, a - b, a * b, a / b, -a, ca.exp(a), ca.log(b), b ** p[0], ca.sqrt(b), a ** 2,
        2 * a, ca.sin(a), ca.cos(a), ca.tan(a), ca.asin(a), ca.acos(a), ca.atan(c), ca.sinh(a),
        ca.cosh(a), ca.tanh(c), ca.fabs(c), ca.sign(c), ca.floor(b), ca.ceil(b), 1 / c,
        ca.atan2(c, a), ca.fmin(a, c), ca.fmax(a, c), ca.fmod(c * 7, b), ca.hypot(a, c),
        ca.copysign(a, c), ca.lt(a, b), ca.le(b, a), ca.eq(p[1], c + 0.4), ca.ne(a, b),
        ca.logic_and(ca.lt(a, b), ca.lt(c, a)), ca.logic_or(ca.lt(b, a), ca.lt(c, a)),
        ca.logic_not(ca.lt(a, b)), ca.if_else(ca.lt(c, p[1]), a, b), ca.log1p(a),
        ca.expm1(a), b ** 3.5,
    ]
    return ca.Function("opcheck", [x, p], [ca.vertcat(*outs)], ["x", "p"], ["y"])


def test_operation_printer_agrees_with_casadi_in_rumoca(tmp_path: pathlib.Path) -> None:
    """Each operation's Modelica translation, evaluated by rumoca, equals CasADi's value.

    The function is printed twice, whole and split into 3-instruction parts (the chunking used
    for the big functions); the model integrates der(y) = f(x, p) with a constant right-hand
    side from y(0) = 0, so y(1) = f(x, p) up to rounding.
    """
    fn = _op_check_function()
    used = {fn.instruction_id(k) for k in range(fn.n_instructions())}
    missing = (set(modelica_gen._UNARY) | set(modelica_gen._BINARY)) - used  # noqa: SLF001
    # OP_ASSIGN is never emitted by SX graphs; everything else must be exercised
    assert missing <= {ca.OP_ASSIGN}, missing
    xv, pv = [0.3, 1.7, -0.4], [2.5, 0.0]
    expect = np.asarray(fn(xv, pv), dtype=float).ravel()
    n = expect.size
    ports_in = [modelica_gen.Port("x", 3, "x"), modelica_gen.Port("p", 2, "p")]
    ports_out = [modelica_gen.Port("y", n, "y")]
    lines = ["model OpCheck"]
    lines += modelica_gen.casadi_function(fn, "whole", "unsplit", ports_in, ports_out,
                                          chunk=10_000)
    lines += modelica_gen.casadi_function(fn, "split", "split", ports_in, ports_out, chunk=3)
    xs = "{" + ", ".join(modelica_gen.real_literal(v) for v in xv) + "}"
    ps = "{" + ", ".join(modelica_gen.real_literal(v) for v in pv) + "}"
    lines += [
        f"  Real y[{n}](each start=0.0, each fixed=true);",
        f"  Real z[{n}](each start=0.0, each fixed=true);",
        "equation",
        f"  der(y) = whole({xs}, {ps});",
        f"  der(z) = split({xs}, {ps});",
        "end OpCheck;",
    ]
    d = tmp_path / "opcheck"
    d.mkdir()
    (d / "OpCheck.mo").write_text("\n".join(lines) + "\n")
    model = rumoca.Session().load(str(d / "OpCheck.mo"), model="OpCheck")
    res = model.simulate((0.0, 1.0), dt=0.5,
                         config=rumoca.SimConfig(solver="bdf", rtol=1e-10, atol=1e-12))
    got_y = np.array([np.asarray(res[f"y[{i + 1}]"])[-1] for i in range(n)])
    got_z = np.array([np.asarray(res[f"z[{i + 1}]"])[-1] for i in range(n)])
    tol = 1e-9 * np.maximum(1.0, np.abs(expect))
    assert np.all(np.abs(got_y - expect) <= tol), np.c_[expect, got_y]
    assert np.all(np.abs(got_z - expect) <= tol), np.c_[expect, got_z]


def test_unsupported_operation_is_refused() -> None:
    """An operation without a translation stops the generator instead of printing nonsense."""
    x = ca.SX.sym("x")
    fn = ca.Function("f", [x], [ca.erf(x)])
    with pytest.raises(NotImplementedError, match="OP_ERF"):
        modelica_gen.casadi_function(fn, "f", "erf", [modelica_gen.Port("x", 1, "x")],
                                     [modelica_gen.Port("y", 1, "y")])


def test_other_meshes_generate() -> None:
    """A different mesh gives a consistent model (sizes, the u18 alias of the last DOF)."""
    text = modelica_gen.generate_text((1, 1, 1, 1))
    n_u = modelica_gen.build_model((1, 1, 1, 1)).mesh.n_u
    assert n_u != N_U
    decl = _plant_declarations(text)
    assert decl["u"]["size"] == decl["ud"]["size"] == n_u
    assert f"u{n_u}" in decl and "u18" in decl and decl["u18"]["prefix"] == "output"
    assert f"    u18 = u[{n_u}];" in text
    assert "function accelerations" in text and f"Real zdd[{n_u + 2}]" in text


def test_real_literals_round_trip() -> None:
    for v in (0.0, 1.0, -2.5, 1e-300, 2.1e-05, 200e9, math.pi, -1 / 3):
        text = modelica_gen.real_literal(v)
        assert float(text.strip("()")) == v
        assert "." in text or "e" in text
    with pytest.raises(ValueError):
        modelica_gen.real_literal(float("nan"))


def test_cholesky_statements_solve_a_linear_system() -> None:
    """The unrolled Cholesky statements, executed as Python, solve an SPD system."""
    n = 6
    rng = np.random.default_rng(3)
    A = rng.standard_normal((n, n))
    M = A @ A.T + n * np.eye(n)
    f = rng.standard_normal(n)
    env: dict[str, Any] = {"M": [0.0] + list(M.ravel(order="F")), "f": [0.0] + list(f),
                           "L": [0.0] * (n * n + 1), "y": [0.0] * (n + 1),
                           "a": [0.0] * (n + 1), "sqrt": math.sqrt}
    for s in modelica_gen.cholesky_solve_statements(n):
        exec(s.replace(":=", "=").rstrip(";"), env)  # noqa: S102 - generated arithmetic only
    assert np.allclose(np.array(env["a"][1:]), np.linalg.solve(M, f), rtol=1e-12, atol=1e-12)


# ------------------------------------------------------------------------------------------
# simulation with rumoca


def _check_parameters(model: Any, model_description: Any) -> None:
    """rumoca's flattened model has the FMU's parameters with the FMU's start values."""
    params = model.parameters
    for v in model_description.modelVariables:
        if v.causality != "parameter" or v.name.startswith("integrator_") or \
                v.name == "jacobian_interval":
            continue
        name = f"plant.{v.name}"
        assert name in params, name
        assert params[name].value == pytest.approx(float(v.start), rel=1e-15, abs=0.0), name


def _check_against_radau(run: RumocaRun, radau: Reference) -> None:
    ref = _reference_outputs(radau)
    assert run.t.size == radau.t.size
    assert np.allclose(run.t, radau.t, rtol=0, atol=1e-12)
    err = _errors(run.y, ref)
    print("rumoca vs Radau:", err, f"compile {run.compile_seconds:.1f} s, "
          f"simulate {run.simulate_seconds:.1f} s")
    for k, bound in BOUND_REF.items():
        assert err[k] <= bound, ("rumoca vs Radau", k, err[k], bound)
    # the comparison is far from trivial: the response dwarfs the bounds
    assert np.ptp(ref["q1"]) > 0.1 and np.max(np.abs(ref["u1"])) > 5e-3
    assert np.max(np.abs(ref["u18"])) > 5e-3


def _check_against_fmu(run: RumocaRun, fmu_dir: pathlib.Path, model_description: Any) -> None:
    vr = {v.name: v.valueReference for v in model_description.modelVariables}
    s = make_slave(fmu_dir, model_description)
    initialize(s)
    names = ("q1", "q2", "u1", "u18", "xC", "yC")
    first = s.getReal([vr[k] for k in names])
    out = np.vstack([first, run_impulse(s, vr, int(round(T_END / DT)), names=names)])
    s.terminate()
    s.freeInstance()
    fmu = {k: out[:, i] for i, k in enumerate(names)}
    err = _errors(run.y, fmu)
    print("rumoca vs FMU:", err)
    for k, bound in BOUND_FMU.items():
        assert err[k] <= bound, ("rumoca vs FMU", k, err[k], bound)


def _check_home_and_energy(run: RumocaRun, radau: Reference) -> None:
    """Outputs at t = 0 are the home pose; the printed energy function agrees with Python's."""
    from fmu_build.model.plant import Plant

    assert abs(run.y["xC"][0] - 0.15) < 1e-9 and abs(run.y["yC"][0] - 0.46) < 1e-9
    plant = Plant()
    k = np.arange(0, radau.t.size, 100)
    e_ref = np.array([plant.energy(radau.x[i]) for i in k])
    e_mo = run.y["energy"][k]
    print("energy: max rel diff", np.max(np.abs(e_mo - e_ref)) / np.max(e_ref))
    assert np.max(e_ref) > 1e-4
    # the energy is quadratic in the velocities: relative error ~ 2 x relative state error
    assert np.max(np.abs(e_mo - e_ref)) <= 1e-5 * np.max(e_ref), np.c_[e_ref, e_mo]


@pytest.mark.slow
def test_rumoca_impulse_test_matches_radau_and_the_fmu(
        rumoca_model: tuple[Any, float], radau: Reference, fmu_dir: pathlib.Path,
        model_description: Any) -> None:
    """ImpulseTest (ERLS, default parameters) simulated by rumoca over 1 s, compared with the
    Radau reference and with the FMU; also the parameters rumoca sees, the home start and the
    energy. One test for the one expensive simulation, so that pytest-xdist cannot run it twice
    in two workers."""
    model, compile_seconds = rumoca_model
    _check_parameters(model, model_description)
    t, y, secs = _simulate(model, T_END)
    run = RumocaRun(t, y, compile_seconds, secs)
    _check_against_radau(run, radau)
    _check_against_fmu(run, fmu_dir, model_description)
    _check_home_and_energy(run, radau)


#: Non-default parameters and start values for the second run: every parameter differs from its
#: default (gravity switched on), so a constant printed in place of a parameter would show.
VARIANT = {"E": 1.8e11, "J": 1.2e-10, "a": 6.5e-3, "b": 5.5e-3, "m": 0.30, "L1": 0.31,
           "L2": 0.61, "L3": 0.59, "L4": 0.29, "L5": 0.31, "alpha": 0.2, "beta": 3e-5,
           "gx": 1.0, "gy": -9.81}
VARIANT_START = {"q1_start": 2.90, "q2_start": 0.25, "qd1_start": 0.5, "qd2_start": -0.3}


def _radau(formulation: str, params: Params, x0: np.ndarray, t_end: float
           ) -> dict[str, np.ndarray]:
    """scipy Radau (rtol 1e-10, as fmu_build.reference) of the impulse test from x0."""
    from fmu_build.model.plant import Plant
    from fmu_build.reference import solve_impulse

    plant = Plant(formulation=formulation, compiled=True)
    xs = solve_impulse(plant, x0, t_end, DT, params)
    out = {k: xs[:, c] for k, c in COLUMNS.items()}
    C = np.array([plant.end_effector(xi, params) for xi in xs])
    out["xC"], out["yC"] = C[:, 0], C[:, 1]
    return out


@pytest.mark.slow
def test_rumoca_consistent_formulation_with_other_parameters(
        rumoca_model: tuple[Any, float]) -> None:
    """Formulation 1 (energy-consistent, selected by the Integer parameter at run time), with
    every physical parameter and start value changed (gravity on), over the first 50 ms
    (rumoca's per-call setup dominates the cost): same bounds as for the ERLS run, against Radau
    on the same formulation and parameters; and far from the ERLS solution with the same
    parameters, so the switch really selects the other equations."""
    from fmu_build.model.plant import Plant

    t_end = 0.05
    params = DEFAULT_PARAMS.with_(**VARIANT)
    plant = Plant(formulation="consistent")
    x0 = plant.state(q=np.array([VARIANT_START["q1_start"], VARIANT_START["q2_start"]]),
                     qd=np.array([VARIANT_START["qd1_start"], VARIANT_START["qd2_start"]]))
    overrides = {f"plant.{k}": v for k, v in {**VARIANT, **VARIANT_START}.items()}
    t, y, secs = _simulate(rumoca_model[0], t_end, params={**overrides, "plant.formulation": 1})
    assert t.size == int(round(t_end / DT)) + 1
    ref = _radau("consistent", params, x0, t_end)
    err = _errors(y, ref)
    print(f"rumoca (consistent, other parameters) vs Radau: {err}, simulate {secs:.1f} s")
    for k, bound in BOUND_REF.items():
        assert err[k] <= bound, (k, err[k], bound)
    far = _errors(y, _radau("erls", params, x0, t_end))
    print("distance to the ERLS solution:", far)
    for k in COLUMNS:
        assert far[k] > 100 * BOUND_REF[k], (k, far[k])
