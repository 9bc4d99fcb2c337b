"""Every doStep returns in bounded time, through fmpy on the optimized FMU.

Each case runs in a forked child process with a timeout, so a hang fails the test instead of
stopping the suite: a huge step, a step over the maximum work per call (refused at once), error
control that reaches the maximum work inside a step (discarded with the state of the last
accepted substep), degenerate integrator settings, a subnormal step, and a coasting run that
leaves the elbow-out working mode.
"""

from __future__ import annotations

import math
import multiprocessing
import pathlib
import time
from typing import Any

import pytest
from fmu_support import LogCapture, make_slave

ERROR, DISCARD = 3, 2


def _scenario(conn: Any, fmu_dir: pathlib.Path, md: Any, reals: dict[str, float],
              tau1: float, H: float) -> None:
    """Child: initialize with ``reals`` (names), set tau1, doStep(0, H); send the outcome."""
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    log = LogCapture()
    s = make_slave(fmu_dir, md, log=log)
    outcome: dict[str, Any] = {"stage": "init", "status": 0}
    t0 = time.perf_counter()
    try:
        if reals:
            s.setReal([vrs[k] for k in reals], list(reals.values()))
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        outcome["stage"] = "step"
        s.setReal([vrs["tau1"]], [tau1])
        s.doStep(0.0, H)
    except Exception as exc:  # fmpy raises with the status attached
        outcome["status"] = int(getattr(exc, "status", -1))
    outcome["seconds"] = time.perf_counter() - t0
    outcome["messages"] = log.errors()
    if outcome["stage"] == "step":
        from fmpy.fmi2 import fmi2LastSuccessfulTime

        q = s.getReal([vrs["q1"], vrs["q2"]])
        outcome["finite"] = all(math.isfinite(v) for v in q)
        if outcome["status"] == DISCARD:
            outcome["t_ok"] = s.getRealStatus(fmi2LastSuccessfulTime)
    s.freeInstance()
    conn.send(outcome)


def _run(fmu_dir: pathlib.Path, md: Any, reals: dict[str, float] | None = None,
         tau1: float = 0.0, H: float = 1e-3, timeout: float = 60.0) -> dict[str, Any]:
    ctx = multiprocessing.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_scenario, args=(child, fmu_dir, md, reals or {}, tau1, H))
    p.start()
    if not parent.poll(timeout):
        p.kill()
        p.join()
        pytest.fail(f"doStep(0, {H}) with {reals} did not return within {timeout} s")
    out = parent.recv()
    p.join()
    return out


@pytest.mark.parametrize("H", [1e16, 1e5, 21.0])
def test_a_step_beyond_the_maximum_work_is_refused_at_once(fmu_dir, model_description,
                                                           H) -> None:
    out = _run(fmu_dir, model_description, H=H)
    assert out["stage"] == "step" and out["status"] == ERROR, out
    assert out["seconds"] < 5.0, out
    assert any("maximum of 20000 per doStep" in m for m in out["messages"]), out
    assert out["finite"]


def test_error_control_stops_at_the_maximum_work_within_a_step(fmu_dir,
                                                               model_description) -> None:
    """A tolerance of 1e-14 with substeps near the 0.1 ms integrator_hmin: 19 s would need
    about 190000 substeps; the call stops after 20000 (2 s of simulated time) with fmi2Discard
    and that state."""
    out = _run(fmu_dir, model_description,
               reals={"integrator_tol": 1e-14, "integrator_hmin": 1e-4}, tau1=0.005, H=19.0,
               timeout=120.0)
    assert out["status"] == DISCARD, out
    assert any("maximum work per step" in m for m in out["messages"]), out
    assert out["finite"] and 1.0 < out["t_ok"] < 19.0, out


def test_a_subnormal_step_has_its_own_message(fmu_dir, model_description) -> None:
    out = _run(fmu_dir, model_description, H=5e-324)
    assert out["status"] == ERROR, out
    msg = " ".join(out["messages"])
    assert "subnormal" in msg and "divergence" not in msg, out


def test_leaving_the_elbow_out_working_mode_is_discarded_with_its_message(
        fmu_dir, model_description) -> None:
    """Coasting at 20 rad/s the cranks swing through a singular pose within 0.1 s."""
    out = _run(fmu_dir, model_description, reals={"qd1_start": 20.0}, H=0.2)
    assert out["status"] == DISCARD, out
    assert any("left the elbow-out working mode" in m for m in out["messages"]), out
    assert out["finite"] and 0.0 < out["t_ok"] < 0.2, out


@pytest.mark.parametrize("name,value", [
    ("integrator_hmax", 1e-300), ("integrator_hmax", 0.0), ("integrator_hmax", 1e300),
    ("integrator_tol", 0.0), ("integrator_tol", 1e-300), ("integrator_tol", 10.0),
    ("integrator_hmin", -1e-3), ("integrator_hmin", 1e300)])
def test_degenerate_integrator_settings_are_refused(fmu_dir, model_description, name,
                                                    value) -> None:
    out = _run(fmu_dir, model_description, reals={name: value})
    assert out["stage"] == "init" and out["status"] == ERROR, out
    assert any(name in m for m in out["messages"]), out


def test_fixed_substeps_are_chosen_explicitly(fmu_dir, model_description) -> None:
    """integrator_tol = 0 is no longer a switch to fixed substeps (a tolerance of 0 read as
    "exact" silently gave one 1 ms substep): fixed substeps are integrator_error_control = 0."""
    from fmu_support import initialize, run_impulse

    vrs = {v.name: v.valueReference for v in model_description.modelVariables}
    s = make_slave(fmu_dir, model_description)
    initialize(s, reals={vrs["integrator_hmax"]: 2.5e-4},
               ints={vrs["integrator_error_control"]: 0})
    run_impulse(s, vrs, 10)
    n_sub = s.getInteger([vrs["integrator_substeps"]])[0]
    s.freeInstance()
    assert n_sub == 10 * 4 + 2  # 4 substeps per ms, the graded start adds 2 at the jump
