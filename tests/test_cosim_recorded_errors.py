"""The recorded error columns of a real closed-loop run are what their names say.

From the recorded columns alone: ``ee_error`` = |C - C_D| (same row), ``path_error`` = the
distance of C to the scenario's straight segment, the reference C_D = the rigid forward
kinematics of the joint reference q_D, and the figures of merit of the run = the figures of
merit recomputed from the recorded columns. A cartesian move of 0.3 s on the FMU in dist/.
"""

from __future__ import annotations

import numpy as np
import pytest

from cosim import merit
from cosim.master import RunResult, run
from cosim.settings import DEFAULT_FMU, make_settings
from fmu_build.model.kinematics import forward_kinematics


@pytest.fixture(scope="module")
def result() -> RunResult:
    if not DEFAULT_FMU.is_file():
        from fmu_build.package.build import build

        build((1, 2, 2, 1), DEFAULT_FMU.parent, DEFAULT_FMU.parent.parent / "build")
    res = run(make_settings({"scenario": "cartesian", "duration": 0.3, "fmu": str(DEFAULT_FMU),
                             "frozen_check": False}))
    assert res.ok, res.message
    return res


def test_end_effector_error_is_the_distance_to_the_reference(result: RunResult) -> None:
    d = result.signals()
    ee = np.hypot(d["xC"] - d["xCD"], d["yC"] - d["yCD"])
    np.testing.assert_allclose(d["ee_error"], ee, rtol=1e-12, atol=1e-15)
    # not trivially zero: the end effector lags the moving reference by tenths of a mm, while
    # the reference moves by ~0.1 mm per step (a one-step offset would show)
    assert ee[50:].max() > 1e-5
    assert np.abs(np.diff(d["xCD"][100:])).max() > 1e-5


def test_reference_is_the_forward_kinematics_of_the_joint_reference(result: RunResult) -> None:
    d = result.signals()
    for k in range(0, d["t"].size, 10):
        C = forward_kinematics(np.array([d["q1D"][k], d["q2D"][k]]))
        np.testing.assert_allclose(C, [d["xCD"][k], d["yCD"][k]], atol=1e-9)


def test_path_error_is_the_distance_to_the_segment(result: RunResult) -> None:
    d = result.signals()
    s = result.settings
    A, B = np.array([s.C0_x, s.C0_y]), np.array([s.Cf_x, s.Cf_y])
    pe = merit.segment_distance(np.column_stack([d["xC"], d["yC"]]), A, B)
    np.testing.assert_allclose(d["path_error"], pe, rtol=1e-12, atol=1e-15)
    assert pe.max() > 1e-6


def test_run_figures_equal_the_recomputed_ones(result: RunResult) -> None:
    d = result.signals()
    ee = np.hypot(d["xC"] - d["xCD"], d["yC"] - d["yCD"])
    e = np.hypot(d["q1D"] - d["true_q1"], d["q2D"] - d["true_q2"])
    assert result.merit["ee_error_max"] == pytest.approx(ee.max(), rel=1e-12)
    assert result.merit["ee_error_rms"] == pytest.approx(np.sqrt(np.mean(ee**2)), rel=1e-12)
    assert result.merit["k1"] == pytest.approx(e.max(), rel=1e-12)
