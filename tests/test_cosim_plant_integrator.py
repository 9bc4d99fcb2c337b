"""The plant FMU's integrator settings of a run (``cosim.plant_integrator``,
``cosim.master.integrator_parameters``).

A run keeps the FMU's defaults (integrator_tol 5e-8, substeps of 0.1 ms or less accepted
whatever their error) unless it sets ``plant_integrator_tol`` or ``plant_integrator_hmin``;
what it sets reaches the FMU instance and the run's record. The closed-loop figures of a
setting are judged against a tight run (integrator_tol 1e-10, no threshold) within
``fmu_build.closed_loop.AGREEMENT`` (0.2 %), on the operational-space preset's joint test:
its k2 (about 0.1 mrad, a tenth of the paper tuning's) is among the most sensitive figures of
a stable loop in the report. The FMU's defaults agree (+0.003 %), tol 1e-6 does not (+0.43 %;
docs/fmu.md, "Looser settings in the closed loop").
"""

from __future__ import annotations

import pytest

from cosim.master import integrator_parameters, run
from cosim.presets import preset_values
from cosim.settings import DEFAULT_FMU, make_settings
from fmu_build import closed_loop


@pytest.fixture(scope="module")
def fmu() -> str:
    if not DEFAULT_FMU.is_file():
        pytest.fail(f"no FMU at {DEFAULT_FMU}: build it with `python -m fmu_build`")
    return str(DEFAULT_FMU)


def test_only_what_a_run_sets_reaches_the_instance() -> None:
    s = make_settings({"scenario": "joint"}, check_fmu=False)
    assert integrator_parameters(s) == {}
    assert integrator_parameters(s.replace(plant_integrator_tol=1e-6)) == {
        "integrator_tol": 1e-6}
    assert integrator_parameters(s.replace(plant_integrator_hmin=0.0)) == {
        "integrator_hmin": 0.0}


def test_a_looser_tolerance_does_less_work_and_is_recorded(fmu: str) -> None:
    """tol 1e-6 takes fewer substeps per step than the default on the joint test (about 2.7
    against 6.6 over 1 s; here 0.2 s), and the run's record states what was set."""
    case = {"scenario": "joint", "duration": 0.2}
    loose = closed_loop.run_loop({**case, "plant_integrator_tol": 1e-6}, {}, fmu)
    default = closed_loop.run_loop(case, {}, fmu)
    assert loose.status == "ok" and default.status == "ok"
    assert loose.substeps < 0.7 * default.substeps, (loose.substeps, default.substeps)
    res = run(make_settings({**case, "plant_integrator_tol": 1e-6, "fmu": fmu,
                             "frozen_check": False}))
    assert res.meta["plant_integrator"] == {"integrator_tol": 1e-6}
    assert run(make_settings({**case, "fmu": fmu, "frozen_check": False})
               ).meta["plant_integrator"] == {}


@pytest.mark.slow
@pytest.mark.parametrize(("tol", "agrees"), [(-1.0, True), (1e-6, False)])
def test_the_opspace_preset_judges_a_tolerance(fmu: str, tol: float, agrees: bool) -> None:
    case = {**preset_values("opspace"), "scenario": "joint", "plant_integrator_tol": tol}
    mine = closed_loop.run_loop(case, {}, fmu)
    tight = closed_loop.run_loop(case, closed_loop.TIGHT, fmu)
    assert mine.status == "ok" and tight.status == "ok"
    rel = closed_loop.relative_changes(mine, tight)
    assert all(abs(v) <= closed_loop.AGREEMENT for v in rel.values()) == agrees, rel
