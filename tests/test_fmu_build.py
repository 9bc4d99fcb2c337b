"""FMU packaging: modelDescription validity, variables, exports, sources, build errors."""

from __future__ import annotations

import pathlib
import re
import shutil
import subprocess
import sys
import zipfile
from typing import Any

import numpy as np
import pytest
from fmu_support import ROOT, initialize, make_slave, run_impulse


def test_validate_fmu_reports_nothing(fmu_path: pathlib.Path) -> None:
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmu_path)) == []


def test_fmu_layout(fmu_path: pathlib.Path, model_description) -> None:
    names = set(zipfile.ZipFile(fmu_path).namelist())
    mid = model_description.coSimulation.modelIdentifier
    assert mid == "FlexibleFiveBar"
    assert "modelDescription.xml" in names
    assert f"binaries/linux64/{mid}.so" in names
    assert "documentation/index.html" in names
    # every listed source file is shipped, and the hand-written runtime is among them
    srcs = model_description.buildConfigurations[0].sourceFileSets[0].sourceFiles
    for f in srcs:
        assert f"sources/{f}" in names
    from fmu_build.package.build import RUNTIME_SOURCES

    assert set(RUNTIME_SOURCES) | {"ffb_variable_table.c"} <= set(srcs)
    # FMI headers are not shipped (they come from the importer)
    assert not any(n.endswith("fmi2Functions.h") for n in names)


def test_capabilities_and_experiment(model_description) -> None:
    cs = model_description.coSimulation
    assert cs.canHandleVariableCommunicationStepSize
    assert cs.canGetAndSetFMUstate
    assert cs.canSerializeFMUstate
    de = model_description.defaultExperiment
    assert (float(de.startTime), float(de.stopTime), float(de.stepSize)) == (0.0, 1.0, 1e-3)


def test_variables(model_description) -> None:
    v = {x.name: x for x in model_description.modelVariables}
    for n in ("tau1", "tau2"):
        assert v[n].causality == "input" and v[n].unit == "N.m"
    for n, unit in (("q1", "rad"), ("q2", "rad"), ("u1", "rad"), ("u18", "rad"), ("xC", "m"),
                    ("yC", "m")):
        assert v[n].causality == "output" and v[n].unit == unit, n
    for i in range(1, 19):
        assert v[f"u[{i}]"].causality == "local"
        assert v[f"ud[{i}]"].unit in ("m/s", "rad/s")
    assert v["u[1]"].unit == "rad" and v["u[2]"].unit == "m"
    for n in ("E", "J", "a", "b", "m", "L1", "L2", "L3", "L4", "L5", "alpha", "beta", "gx", "gy",
              "q1_start", "q2_start", "qd1_start", "qd2_start", "integrator_hmax"):
        assert v[n].causality == "parameter" and v[n].variability == "fixed", n
        assert v[n].description
    assert v["jacobian_interval"].type == "Integer"
    assert v["jacobian_interval"].causality == "parameter"
    # the choice switches are FMI enumeration types whose items are the interface's tables
    from fmu_build import interface as fv

    for e in fv.enumerations():
        var = v[e.variable]
        assert var.type == "Enumeration" and var.causality == "parameter", e.variable
        assert var.declaredType.name == e.type_name
        assert [(i.name, int(i.value), i.description) for i in var.declaredType.items] == [
            (name, k, desc) for k, (name, desc) in enumerate(e.choices)], e.variable
    for n in ("integrator_substeps", "integrator_rejected", "integrator_jacobians"):
        assert v[n].type == "Integer" and v[n].causality == "local", n
    assert float(v["q1_start"].start) == pytest.approx(2.950359, abs=1e-6)
    assert float(v["q2_start"].start) == pytest.approx(0.191234, abs=1e-6)
    assert float(v["E"].start) == 200e9
    # outputs and initial unknowns are listed in the model structure
    outs = {u.variable.name for u in model_description.outputs}
    assert outs == {"q1", "q2", "u1", "u18", "xC", "yC"}
    inits = {u.variable.name: u for u in model_description.initialUnknowns}
    assert set(inits) == outs
    assert {d.name for d in inits["xC"].dependencies} >= {"q1_start", "q2_start", "L2"}
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert model_description.version == project["version"]
    assert model_description.author == ", ".join(a["name"] for a in project["authors"])


def test_documentation_page_stands_alone(fmu_dir: pathlib.Path, model_description) -> None:
    """documentation/index.html links nothing outside the FMU and lists every variable, the
    range of every bounded parameter as the XML declares it, and every elastic DOF with its
    value reference."""
    import html

    page = (fmu_dir / "documentation" / "index.html").read_text()
    assert not re.search(r"\b(href|src)\s*=", page)
    assert "docs/" not in page and ".md" not in page
    for v in model_description.modelVariables:
        assert f"<td>{html.escape(v.name)}</td>" in page, v.name
    for v in model_description.modelVariables:
        if v.causality == "parameter" and v.min is not None:
            assert repr(float(v.min)) in page or str(v.min) in page, v.name
    n_u = sum(1 for v in model_description.modelVariables if v.name.startswith("u["))
    for i in range(1, n_u + 1):
        assert f"<td>u[{i}]</td><td>{999 + i}</td>" in page


def _extra_parameter() -> Any:
    from fmu_build import interface as fv

    return fv.Variable("test_gain", 90, "Real", "parameter", "fixed",
                       "a parameter only this test declares", "exact", 1.5, "N.m",
                       {"min": 0.0})


@pytest.mark.slow
def test_a_parameter_added_to_the_table_reaches_xml_fmu_and_modelica(
        fmu_dir: pathlib.Path, tmp_path: pathlib.Path) -> None:
    """One new row in a copy of the interface table: it appears in modelDescription.xml, the
    compiled FMU gets and sets it (default from the table, range checked), and the Modelica
    model declares it. Nothing else is edited."""
    import json

    from fmpy import read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    from fmu_build import interface as fv
    from fmu_build.generate import fmu_tables
    from fmu_build.generate.model_description import model_description
    from fmu_build.generate.modelica import generate_text
    from fmu_build.package.build import (
        C_DIR,
        RUNTIME_SOURCES,
        find_compiler,
        fmi_headers_dir,
        linked_objects,
    )
    from fmu_build.package.toolchain import linux64

    mid = "FlexibleFiveBar"
    built = fmu_dir
    info = json.loads((built / "documentation" / "model_info.json").read_text())
    variables = [*fv.variables(info), _extra_parameter()]
    gen = tmp_path / "gen"
    shutil.copytree(built / "sources", gen)
    fmu_tables.write_tables(gen, variables, C_DIR)
    guid = "{00000000-0000-0000-0000-00000000cafe}"
    fmu_tables.write_config(gen, mid, guid)
    cc = find_compiler()
    objs = []
    inc = ["-I", str(gen), "-I", str(C_DIR), "-I", str(fmi_headers_dir())]
    for name in (*RUNTIME_SOURCES, *fmu_tables.TABLE_SOURCES):
        src = C_DIR / name if name in RUNTIME_SOURCES else gen / name
        obj = tmp_path / (name[:-2] + ".o")
        subprocess.run([cc, *linux64().runtime_flags, *inc, "-c", str(src), "-o", str(obj)],
                       check=True)
        objs.append(str(obj))
    # the generated model functions are unchanged: reuse the build's objects
    linked = dict(zip([*info["sources"], *RUNTIME_SOURCES], linked_objects(mid), strict=True))
    objs += [str(linked[s]) for s in info["sources"] if s not in fmu_tables.TABLE_SOURCES]
    unzip = tmp_path / "fmu"
    so = unzip / "binaries" / "linux64" / f"{mid}.so"
    so.parent.mkdir(parents=True)
    subprocess.run([cc, "-shared", "-o", str(so), *objs, "-lm"], check=True)
    xml = model_description(info, variables, guid, [*RUNTIME_SOURCES, *info["sources"]],
                            "2000-01-01T00:00:00Z")
    (unzip / "modelDescription.xml").write_text(xml)

    md = read_model_description(str(unzip / "modelDescription.xml"))
    var = {v.name: v for v in md.modelVariables}["test_gain"]
    assert (var.valueReference, var.causality, var.unit, float(var.start)) == (
        90, "parameter", "N.m", 1.5)

    s = FMU2Slave(guid=guid, unzipDirectory=str(unzip), modelIdentifier=mid,
                  instanceName="extra")
    s.instantiate(loggingOn=False)
    try:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        assert s.getReal([90]) == [1.5]
        s.setReal([90], [2.25])
        assert s.getReal([90]) == [2.25]
        s.setReal([90], [-1.0])
        with pytest.raises(FMICallException):  # below the table's min: refused at initialization
            s.exitInitializationMode()
        s.reset()
        s.setReal([90], [3.5])
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        assert s.getReal([90]) == [3.5]
        s.doStep(0.0, 1e-3)
    finally:
        s.freeInstance()

    mo = generate_text((1, 2, 2, 1), variables)
    assert 'parameter Real test_gain(unit="N.m") = 1.5 "a parameter only this test declares";' \
        in mo


def test_only_fmi_symbols_exported(fmu_dir: pathlib.Path) -> None:
    from fmu_build.package.build import exported_symbols

    if shutil.which("nm") is None:
        pytest.fail("nm (binutils) is needed to inspect the exported symbols")
    syms = exported_symbols(fmu_dir / "binaries" / "linux64" / "FlexibleFiveBar.so")
    assert syms and all(s.startswith("fmi2") for s in syms), syms
    for f in ("fmi2Instantiate", "fmi2DoStep", "fmi2GetFMUstate", "fmi2SerializeFMUstate",
              "fmi2Reset", "fmi2GetRealStatus"):
        assert f in syms


@pytest.mark.slow
def test_sources_compile_into_a_working_binary(fmu_dir: pathlib.Path, model_description, vr,
                                               tmp_path: pathlib.Path) -> None:
    """sources/ is complete: compiled on its own (as an importer would) it gives the same run."""
    import fmpy

    from fmu_build.package.build import find_compiler

    cc = find_compiler()
    src = fmu_dir / "sources"
    files = model_description.buildConfigurations[0].sourceFileSets[0].sourceFiles
    work = tmp_path / "fmu"
    shutil.copytree(fmu_dir, work)
    so = work / "binaries" / "linux64" / "FlexibleFiveBar.so"
    so.unlink()
    inc = pathlib.Path(fmpy.__file__).parent / "c-code"
    cmd = [cc, "-shared", "-fPIC", "-O0", "-w", "-I", str(src), "-I", str(inc), "-o", str(so),
           *[str(src / f) for f in files], "-lm"]
    subprocess.run(cmd, check=True, capture_output=True)
    outs = []
    for d in (fmu_dir, work):
        s = make_slave(d, model_description)
        initialize(s)
        outs.append(run_impulse(s, vr, 20))
        s.terminate()
        s.freeInstance()
    np.testing.assert_allclose(outs[1], outs[0], rtol=1e-9, atol=1e-13)


def test_bad_elements_argument_is_a_clear_error() -> None:
    res = subprocess.run([sys.executable, "-m", "fmu_build", "--elements", "1,2,x"],
                         capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 2
    assert "--elements" in res.stderr


def test_missing_compiler_is_a_clear_error(tmp_path: pathlib.Path) -> None:
    import os

    env = dict(os.environ, CC="no-such-compiler-ffb")
    res = subprocess.run([sys.executable, "-m", "fmu_build", "--out", str(tmp_path)],
                         capture_output=True, text=True, cwd=ROOT, env=env)
    assert res.returncode == 1
    assert "no-such-compiler-ffb" in res.stderr and "not found" in res.stderr


@pytest.mark.slow
def test_refined_mesh_builds_under_its_own_name(tmp_path: pathlib.Path) -> None:
    """Another mesh gives another model name, index-named tip output and the u18 alias."""
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    from fmu_build.package.build import build

    fmu = build((1, 1, 1, 1), tmp_path / "dist", ROOT / "build")
    assert fmu.name == "FlexibleFiveBar_1_1_1_1.fmu"
    assert validate_fmu(str(fmu)) == []
    md = read_model_description(str(fmu))
    v = {x.name: x for x in md.modelVariables}
    assert "u12" in v and "u[12]" in v and "u[13]" not in v
    assert v["u18"].valueReference == v["u12"].valueReference  # alias of the tip rotation
    assert md.coSimulation.modelIdentifier == "FlexibleFiveBar_1_1_1_1"
