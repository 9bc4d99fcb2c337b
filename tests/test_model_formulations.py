"""The formulation registry: a third formulation, defined in one file
(tests/reference/formulation_nogyro.py) and registered, reaches the symbolic model, the C
dispatch and enumeration, the FMU's XML and the Modelica model, with nothing else edited."""

from __future__ import annotations

import ctypes
import json
import pathlib
import shutil
import subprocess

import numpy as np
import pytest

from fmu_build.model import formulations
from fmu_build.model.params import DEFAULT_PARAMS

ROOT = pathlib.Path(__file__).resolve().parent.parent
EXTRA = "reference.formulation_nogyro"


@pytest.fixture
def three(monkeypatch: pytest.MonkeyPatch) -> tuple[str, ...]:
    """The registry with the test formulation appended (id 2)."""
    monkeypatch.setattr(formulations, "MODULES", (*formulations.MODULES, EXTRA))
    return formulations.names()


def test_registry_lists_the_modules() -> None:
    assert formulations.names() == ("erls", "consistent")
    assert formulations.index("consistent") == 1
    with pytest.raises(ValueError, match="unknown formulation"):
        formulations.index("nope")


def test_third_formulation_in_model_enums_xml_and_modelica(three: tuple[str, ...]) -> None:
    from fmu_build import interface as fv
    from fmu_build.generate import fmu_tables
    from fmu_build.generate.modelica import _dispatch, parameter_declarations
    from fmu_build.model.plant import Plant

    assert three == ("erls", "consistent", "erls_nogyro")
    # physics: equal to erls at rest, different in motion (the dropped gyroscopic term)
    ref, new = Plant(formulation="erls"), Plant(formulation="erls_nogyro")
    x = ref.state()
    tau = np.array([0.3, -0.2])
    np.testing.assert_array_equal(new.mass_matrix(x), ref.mass_matrix(x))
    np.testing.assert_array_equal(new.force(x, tau), ref.force(x, tau))
    rng = np.random.default_rng(1)
    xm = ref.state(qd=[2.0, -1.0], ud=1e-2 * rng.standard_normal(ref.n_u))
    assert np.max(np.abs(new.force(xm, tau) - ref.force(xm, tau))) > 1e-6
    # C enumeration and dispatch list
    enums = fmu_tables.enums_header()
    assert "#define FFB_FORM_ERLS_NOGYRO 2" in enums and "#define FFB_N_FORMS 3" in enums
    assert "X(erls) X(consistent) X(erls_nogyro)" in enums
    # XML range and description
    var = {v.name: v for v in fv.variables(fv.model_info((1, 2, 2, 1)))}["formulation"]
    assert var.attrs["max"] == 2 and "2 = erls_nogyro" in var.description
    # Modelica: declaration and dispatch
    decl = "\n".join(parameter_declarations([var], ""))
    assert "parameter Integer formulation(min=0, max=2)" in decl
    disp = "\n".join(_dispatch("energy(x, p)", "e", ""))
    assert "formulation == 2 then" in disp and "erls_nogyro_energy(x, p)" in disp


@pytest.mark.slow
def test_third_formulation_through_the_c_dispatch(three: tuple[str, ...], fmu_dir: pathlib.Path,
                                                  tmp_path: pathlib.Path) -> None:
    """The runtime's dispatch (ffb_model_glue.c), compiled against the generated enumeration
    with three formulations, evaluates the new one's mass matrix as CasADi does."""
    from fmu_build.generate import fmu_tables
    from fmu_build.generate.c_code import generate
    from fmu_build.model.symbolic import C_FORMULATION_FUNCTIONS, symbolic_model
    from fmu_build.package.build import C_DIR, RUNTIME_SOURCES, find_compiler, linked_objects

    mid = "FlexibleFiveBar"
    built = fmu_dir / "sources"  # the FMU's own generated headers
    gen = tmp_path / "gen"
    new_fns = tuple(f"erls_nogyro_{w}" for w in C_FORMULATION_FUNCTIONS)
    info = generate(gen, (1, 2, 2, 1), new_fns)
    built_info = json.loads((fmu_dir / "documentation" / "model_info.json").read_text())
    # headers of the model functions the FMU was built with (erls, consistent, outputs, ...)
    old = [s[:-2] + ".h" for s in built_info["sources"] if s not in fmu_tables.TABLE_SOURCES]
    for name in old:
        shutil.copy2(built / name, gen / name)
    headers = sorted({*old, *(s[:-2] + ".h" for s in info["sources"])})
    (gen / "ffb_model.h").write_text("".join(f'#include "{h}"\n' for h in headers))
    (gen / "ffb_enums.h").write_text(fmu_tables.enums_header())
    cc = find_compiler()
    objs = []
    for src in [gen / s for s in info["sources"]] + [C_DIR / "ffb_model_glue.c"]:
        obj = tmp_path / (src.stem + ".o")
        warn = ["-w"] if src.parent == gen else ["-Wall", "-Wextra", "-Werror"]
        subprocess.run([cc, "-std=c99", "-O1", "-fPIC", *warn, "-I", str(gen), "-I", str(C_DIR),
                        "-c", str(src), "-o", str(obj)], check=True)
        objs.append(str(obj))
    linked = dict(zip([*built_info["sources"], *RUNTIME_SOURCES], linked_objects(mid),
                      strict=True))
    objs += [str(linked[h[:-2] + ".c"]) for h in old if h[:-2] + ".c" in linked]
    so = tmp_path / "libglue.so"
    subprocess.run([cc, "-shared", "-o", str(so), *objs, "-lm"], check=True)
    lib = ctypes.CDLL(str(so))
    libc = ctypes.CDLL(None)
    mw = (ctypes.c_void_p * 5)()  # ffb_model_work: arg, res, iw, w, free_fn
    calloc = ctypes.cast(libc.calloc, ctypes.c_void_p)
    free = ctypes.cast(libc.free, ctypes.c_void_p)
    assert lib.ffb_model_work_init(mw, calloc, free) == 0
    sm = symbolic_model((1, 2, 2, 1))
    rng = np.random.default_rng(2)
    from fmu_build.model.kinematics import home_q
    from fmu_build.model.layout import layout_of

    lay = layout_of(sm.mesh)
    x = lay.join(udot=1e-3 * rng.standard_normal(lay.n_u), qdot=[1.0, -0.5],
                 u=1e-4 * rng.standard_normal(lay.n_u), q=home_q())
    p = DEFAULT_PARAMS.vector()
    n_z = lay.n_z
    M = np.zeros(n_z * n_z)
    dptr = ctypes.POINTER(ctypes.c_double)
    for form, name in enumerate(three):
        rc = lib.ffb_eval_mass(mw, form, x.ctypes.data_as(dptr), p.ctypes.data_as(dptr),
                               M.ctypes.data_as(dptr))
        assert rc == 0, name
        ref = np.array(sm[f"{name}_mass"](x, p))
        np.testing.assert_allclose(M.reshape((n_z, n_z), order="F"), ref, rtol=1e-12,
                                   atol=1e-12 * np.abs(ref).max())
    assert lib.ffb_form_valid(3) == 0 and lib.ffb_eval_mass(mw, 3, None, None, None) == -1
    lib.ffb_model_work_free(mw)
