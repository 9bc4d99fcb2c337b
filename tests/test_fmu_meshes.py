"""Every mesh the builder accepts meets the FMU's accuracy bar with the FMU's own defaults.

The impulse test (``fmu_build.reference``: tau1 = 0.5 N m on 0-10 ms, tau2 = -0.5 N m on
20-30 ms, 1 ms steps) of each mesh's FMU with the integrator start values of its
modelDescription, against a tight run of the same FMU, with the bar of
``fmu_build.reference.BAR``: |dq| <= 1e-6 rad, |du| <= 2 % of peak at both gauges,
|dC| <= 2 um, over the whole 1 s of the test: the error is made at the four torque jumps, and
the q bar binds on its drift through the free vibration after them. The tight run
(integrator_tol 1e-11, hmin 0) is 30 to 5000 times tighter than the defaults; its own error
against 1e-12 is at most 7.3e-9 rad (8,1,1,8), where at 1e-10 it would be 1.9e-7 rad.

Negative control: on every mesh finer than the default, the mesh-independent start values
(the default mesh's integrator_tol and integrator_hmin) fail the q bar. The refined
FMUs come from the plant FMU cache (``cosim.plant_fmu``, shared with the co-simulation tests
and the studies) and the tight runs are cached under build/mesh-tight/, keyed by the FMU file.
"""

from __future__ import annotations

import hashlib
import pathlib
import shutil
import subprocess
import sys
import tempfile
from typing import Any

import numpy as np
import pytest

from fmu_build import interface as fv
from fmu_build.model.mesh import DEFAULT_ELEMENTS, MAX_ELEMENTS, parse_elements
from fmu_build.reference import BAR, impulse_torque

ROOT = pathlib.Path(__file__).resolve().parent.parent
TIGHT_CACHE = ROOT / "build" / "mesh-tight"
#: Horizon of the comparison [s] (module docstring).
HORIZON = 1.0
#: The tight run's settings.
TIGHT = {"integrator_tol": 1e-11, "integrator_hmin": 0.0}
#: Meshes of the test: the default, then refined ones up to the limit, and the cranks alone
#: refined to it, where the rule's margin is smallest (marked: each builds its FMU once, the
#: finest in about 4 min of CPU).
MESHES = [DEFAULT_ELEMENTS, *(pytest.param(m, marks=[pytest.mark.refined_mesh, pytest.mark.slow])
                              for m in ((2, 2, 2, 2), (4, 4, 4, 4), (MAX_ELEMENTS,) * 4,
                                        (MAX_ELEMENTS, 1, 1, MAX_ELEMENTS)))]
#: Outputs compared, by value reference: q1, q2, the two gauges, xC, yC.
OUTPUTS = (fv.VR_Q1, fv.VR_Q2, fv.VR_U1, fv.VR_UTIP, fv.VR_XC, fv.VR_YC)


def _fmu(elements: tuple[int, int, int, int]) -> pathlib.Path:
    from cosim import plant_fmu
    from cosim.settings import DEFAULT_FMU

    if elements == DEFAULT_ELEMENTS:
        if not DEFAULT_FMU.is_file():  # make test builds it first; build here when run alone
            from fmu_build.package.build import build

            build(DEFAULT_ELEMENTS, DEFAULT_FMU.parent, ROOT / "build")
        return DEFAULT_FMU
    return plant_fmu.ensure_fmu(elements, log=False)


class _Impulse:
    """One extracted FMU, run through the impulse test with given start values."""

    def __init__(self, fmu: pathlib.Path) -> None:
        from fmpy import extract, read_model_description

        self.fmu = fmu
        self.md = read_model_description(str(fmu))
        self.dir = tempfile.mkdtemp(prefix="ffb_mesh_")
        extract(str(fmu), self.dir)

    def start(self, name: str) -> float:
        """The start value of variable ``name`` in the modelDescription."""
        return float(next(v.start for v in self.md.modelVariables if v.name == name))

    def run(self, reals: dict[str, float] | None = None) -> np.ndarray:
        """Outputs (n + 1, 6) at the communication points 0, 1 ms, ..., HORIZON."""
        from fmpy.fmi2 import FMU2Slave

        vr = {v.name: v.valueReference for v in self.md.modelVariables}
        s = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir, instanceName="mesh",
                      modelIdentifier=self.md.coSimulation.modelIdentifier)
        s.instantiate(loggingOn=False)
        if reals:
            s.setReal([vr[k] for k in reals], list(reals.values()))
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        n = int(round(HORIZON / 1e-3))
        out = np.empty((n + 1, len(OUTPUTS)))
        out[0] = s.getReal(list(OUTPUTS))
        for k in range(n):
            t = k * 1e-3
            s.setReal([fv.VR_TAU1, fv.VR_TAU2], list(impulse_torque(t)))
            s.doStep(t, (k + 1) * 1e-3 - t)
            out[k + 1] = s.getReal(list(OUTPUTS))
        s.terminate()
        s.freeInstance()
        return out

    def tight(self) -> np.ndarray:
        """The tight run, cached under build/mesh-tight/ by the FMU's bytes and the horizon."""
        key = hashlib.sha256(self.fmu.read_bytes() + repr((HORIZON, TIGHT)).encode())
        f = TIGHT_CACHE / f"{key.hexdigest()[:20]}.npy"
        if f.is_file():
            return np.load(f)
        out = self.run(TIGHT)
        f.parent.mkdir(parents=True, exist_ok=True)
        tmp = f.with_suffix(f".{id(out)}.tmp.npy")
        np.save(tmp, out)
        tmp.replace(f)
        return out

    def close(self) -> None:
        """Remove the extracted files."""
        shutil.rmtree(self.dir, ignore_errors=True)


def errors(run: np.ndarray, tight: np.ndarray) -> dict[str, float]:
    """Errors of ``run`` against ``tight`` in the units of :data:`BAR` (columns: OUTPUTS)."""
    return {
        "dq": float(np.max(np.abs(run[:, :2] - tight[:, :2]))),
        "du1_rel": float(np.max(np.abs(run[:, 2] - tight[:, 2])) / np.max(np.abs(tight[:, 2]))),
        "dutip_rel": float(np.max(np.abs(run[:, 3] - tight[:, 3]))
                           / np.max(np.abs(tight[:, 3]))),
        "dC": float(np.max(np.linalg.norm(run[:, 4:] - tight[:, 4:], axis=1))),
    }


@pytest.fixture(scope="module", params=MESHES, ids=lambda m: ",".join(map(str, m)))
def impulse(request: pytest.FixtureRequest) -> Any:
    """The impulse runner of one mesh's FMU."""
    runner = _Impulse(_fmu(request.param))
    runner.elements = request.param
    yield runner
    runner.close()


def test_the_fmu_starts_with_the_rule_of_its_mesh(impulse: Any) -> None:
    tol, hmin = fv.integrator_defaults(impulse.elements)
    assert impulse.start("integrator_tol") == tol
    assert impulse.start("integrator_hmin") == hmin
    if impulse.elements == DEFAULT_ELEMENTS:
        assert (tol, hmin) == (fv.DEFAULT_TOL, fv.DEFAULT_HMIN)


def test_default_settings_meet_the_bar_against_a_tight_run(impulse: Any) -> None:
    tight = impulse.tight()
    err = errors(impulse.run(), tight)
    for k, bar in BAR.items():
        assert err[k] <= bar, (impulse.elements, k, err[k], bar)
    # not trivially met: the response is large against the bar
    assert np.ptp(tight[:, 0]) > 100 * BAR["dq"] and np.max(np.abs(tight[:, 2])) > 1e-4
    if fv.integrator_defaults(impulse.elements) != (fv.DEFAULT_TOL, fv.DEFAULT_HMIN):
        # negative control: the default mesh's start values fail the bar on this mesh
        old = errors(impulse.run({"integrator_tol": fv.DEFAULT_TOL,
                                  "integrator_hmin": fv.DEFAULT_HMIN}), tight)
        assert old["dq"] > BAR["dq"], (impulse.elements, old)


def test_the_builder_and_the_settings_share_one_mesh_limit() -> None:
    from cosim.settings import SettingsError, make_settings

    top = ",".join([str(MAX_ELEMENTS)] * 4)
    over = f"{MAX_ELEMENTS + 1},1,1,1"
    assert parse_elements(top) == (MAX_ELEMENTS,) * 4
    assert make_settings({"plant_elements": top}).plant_elements == top
    with pytest.raises(SettingsError, match=f"1..{MAX_ELEMENTS}"):
        make_settings({"plant_elements": over})
    res = subprocess.run([sys.executable, "-m", "fmu_build", "--elements", over],
                         capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 2
    assert res.stderr.strip() == (f"error: --elements must be four integers in "
                                  f"1..{MAX_ELEMENTS}, got '{over}'")
    for bad in ("0,1,1,1", "1,2,2", "1,2,2,x", "+1,2,2,1"):
        with pytest.raises(ValueError, match="must be four"):
            parse_elements(bad)
