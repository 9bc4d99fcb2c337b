"""The FMU's default integrator settings in the closed loop they are chosen for.

With the defaults, the paper-tuning figures of the closed-loop joint test (k1, k2, the largest
end-effector error) agree within 0.2 % with a tight reference run (integrator_tol = 1e-10,
integrator_hmin = 0, set on the FMU instance), and the defaults do less integrator work per step
than that reference. Measured: the figures agree to 1e-5 relative, with about 7 substeps per
step against the reference's 28 (docs/fmu.md, "The closed loop"). The same check runs over
the cartesian and noisy tests in ``python -m fmu_build.bench``.
"""

from __future__ import annotations

import pytest

from fmu_build import closed_loop
from fmu_build import interface as fv
from fmu_build.model.mesh import DEFAULT_ELEMENTS


@pytest.fixture(scope="module")
def fmu() -> str:
    """The FMU in dist/ (built here if missing, ~1 min)."""
    from cosim.settings import DEFAULT_FMU

    if not DEFAULT_FMU.is_file():
        from fmu_build.package.build import build

        build(DEFAULT_ELEMENTS, DEFAULT_FMU.parent, DEFAULT_FMU.parent.parent / "build")
    return str(DEFAULT_FMU)


def test_start_values_reach_the_instance(fmu) -> None:
    """The values set through closed_loop.fmu_start_values are the instance's: a fixed-substep
    run (integrator_error_control = 0, hmax 0.25 ms) takes exactly 4 substeps per 1 ms step."""
    case = {"scenario": "joint", "duration": 0.05}
    r = closed_loop.run_loop(case, {"integrator_error_control": 0, "integrator_hmax": 2.5e-4,
                                    "integrator_restart_levels": 0}, fmu)
    assert r.status == "ok"
    assert r.substeps == 4 * len(r.t_fmu)
    assert r.rejected == 0


@pytest.mark.slow
def test_defaults_agree_with_the_tight_run_on_the_joint_test(fmu) -> None:
    settings, _ = closed_loop.CASES["joint"]
    default = closed_loop.run_loop(settings, {}, fmu)
    tight = closed_loop.run_loop(settings, closed_loop.TIGHT, fmu)
    assert default.status == "ok" and tight.status == "ok"
    rel = closed_loop.relative_changes(default, tight)
    assert all(abs(v) <= closed_loop.AGREEMENT for v in rel.values()), rel
    # the tight run really is another setting: several times the integrator work
    assert tight.substeps > 2 * default.substeps, (tight.substeps, default.substeps)


def test_a_coarse_setting_fails_the_agreement(fmu) -> None:
    """The check can fail: RODAS5P-DAE with two fixed 0.5 ms substeps per step is accurate
    enough (about 4e-4 relative), RODAS4-DAE with the same substeps is not (k2 off by 2 %)."""
    settings, _ = closed_loop.CASES["joint"]
    tight = closed_loop.run_loop(settings, closed_loop.TIGHT, fmu)
    coarse = closed_loop.run_loop(settings, {"integrator_method": 4,
                                             "integrator_error_control": 0,
                                             "integrator_hmax": 5e-4,
                                             "integrator_restart_levels": 0}, fmu)
    rel = closed_loop.relative_changes(coarse, tight)
    assert max(abs(v) for v in rel.values()) > closed_loop.AGREEMENT, rel


def test_the_tight_reference_is_stated_in_full() -> None:
    """Every integrator parameter of the interface table is set by the tight reference, so it
    does not move when a default changes."""
    names = {v.name for v in fv.variables(fv.model_info(DEFAULT_ELEMENTS))
             if fv.runtime_only(v) and v.causality == "parameter"}
    assert names == set(closed_loop.TIGHT)
