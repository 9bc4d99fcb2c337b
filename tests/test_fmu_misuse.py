"""Bad input and misuse: every case returns fmi2Error/fmi2Discard and logs a clear message."""

from __future__ import annotations

import math

import pytest
from fmu_support import LogCapture, initialize, make_slave

ERROR, DISCARD = 3, 2


def _status(exc: BaseException) -> int:
    return int(getattr(exc, "status", -1))


@pytest.fixture
def slave(fmu_dir, model_description):
    log = LogCapture()
    s = make_slave(fmu_dir, model_description, log=log)
    yield s, log
    s.freeInstance()


def _expect(call, status: int, log: LogCapture, *words: str) -> None:
    n0 = len(log.errors())
    with pytest.raises(Exception) as ei:
        call()
    assert _status(ei.value) == status, ei.value
    new = " ".join(log.errors()[n0:])
    assert new, "no message logged"
    for w in words:
        assert w in new, (w, new)


def test_do_step_before_initialization(slave) -> None:
    s, log = slave
    _expect(lambda: s.doStep(0.0, 1e-3), ERROR, log, "fmi2DoStep", "not allowed")


def test_set_fixed_parameter_after_initialization(slave, vr) -> None:
    s, log = slave
    initialize(s)
    _expect(lambda: s.setReal([vr["E"]], [1e11]), ERROR, log, "fixed parameter")
    s.reset()
    initialize(s)
    _expect(lambda: s.setInteger([vr["formulation"]], [1]), ERROR, log, "fixed parameter")


def test_wrong_communication_point(slave) -> None:
    s, log = slave
    initialize(s)
    s.doStep(0.0, 1e-3)
    _expect(lambda: s.doStep(0.5, 1e-3), ERROR, log, "communication point")


def test_non_positive_step(slave) -> None:
    s, log = slave
    initialize(s)
    _expect(lambda: s.doStep(0.0, 0.0), ERROR, log, "communicationStepSize")


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_input(slave, vr, value) -> None:
    s, log = slave
    initialize(s)
    _expect(lambda: s.setReal([vr["tau2"]], [value]), ERROR, log, "tau2", "not finite")


def test_outputs_cannot_be_set(slave, vr) -> None:
    s, log = slave
    initialize(s)
    _expect(lambda: s.setReal([vr["q1"]], [1.0]), ERROR, log, "cannot be set")


@pytest.mark.parametrize("name,value", [("E", -1.0), ("E", 0.0), ("J", -1e-10), ("m", 0.0),
                                        ("L3", -0.6), ("beta", -1e-5)])
def test_bad_parameters_are_refused_at_initialization(slave, vr, name, value) -> None:
    s, log = slave
    s.setReal([vr[name]], [value])
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    _expect(s.exitInitializationMode, ERROR, log, name)


def test_unassemblable_lengths(slave, vr) -> None:
    s, log = slave
    s.setReal([vr["L2"], vr["L3"]], [0.1, 0.1])
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    _expect(s.exitInitializationMode, ERROR, log, "cannot be assembled")


def test_start_pose_outside_working_mode(slave, vr) -> None:
    """The elbow-in pose: C mirrored below the line B-D, i.e. q1 swung far round."""
    s, log = slave
    s.setReal([vr["q1_start"]], [0.45])
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    _expect(s.exitInitializationMode, ERROR, log, "elbow-out working mode")


def test_bad_integer_settings(slave, vr) -> None:
    s, log = slave
    _expect(lambda: s.setInteger([vr["formulation"]], [2]), ERROR, log, "formulation")
    s.reset()
    _expect(lambda: s.setInteger([vr["integrator_method"]], [99]), ERROR, log,
            "integrator_method")


def test_error_control_needs_a_rodas_method(slave, vr) -> None:
    s, log = slave
    s.setInteger([vr["integrator_method"]], [0])
    s.setReal([vr["integrator_tol"]], [1e-8])
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    _expect(s.exitInitializationMode, ERROR, log, "integrator_tol")


def test_wrong_guid_is_refused(fmu_dir, model_description) -> None:
    log = LogCapture()
    with pytest.raises(Exception, match="instantiate"):
        make_slave(fmu_dir, model_description, log=log, guid="{00000000-0000-0000-0000-0}")
    assert any("wrong GUID" in m for m in log.errors())


def test_divergent_integration_is_discarded_not_silent(slave, vr) -> None:
    """An absurd torque drives the elastic DOFs out of the model's range: fmi2Discard with a
    message, the outputs stay finite (the last good state), further steps are refused, and
    fmi2Reset recovers the instance."""
    from fmpy.fmi2 import fmi2LastSuccessfulTime, fmi2Terminated

    s, log = slave
    initialize(s)
    s.doStep(0.0, 1e-3)
    s.setReal([vr["tau1"]], [1e6])
    _expect(lambda: s.doStep(1e-3, 1e-3), DISCARD, log, "integration failed")
    vals = s.getReal([vr["q1"], vr["q2"], vr["u1"], vr["u18"], vr["xC"], vr["yC"]])
    assert all(math.isfinite(v) for v in vals)
    assert s.getBooleanStatus(fmi2Terminated) is True
    t_ok = s.getRealStatus(fmi2LastSuccessfulTime)
    assert 1e-3 - 1e-15 <= t_ok < 2e-3
    _expect(lambda: s.doStep(t_ok, 1e-3), ERROR, log, "discarded")
    s.reset()
    initialize(s)
    s.doStep(0.0, 1e-3)  # usable again
