"""Every physical parameter of the FMU is validated at initialization like the model requires.

The classes come from the model's own parameter definition (``fmu_build.model.params``): a
parameter must be positive when :class:`Params` refuses 0 for it, non-negative when it accepts 0
but refuses a negative value, and is free otherwise. Every parameter is tried on the FMU, and
the lower bounds of the interface table (``min`` in modelDescription.xml) must say the same.
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np
import pytest
from fmu_support import LogCapture, make_slave

from fmu_build.model.params import DEFAULT_PARAMS, PARAM_NAMES, Params

ERROR = 3


def _accepted(i: int, value: float) -> bool:
    p = DEFAULT_PARAMS.vector()
    p[i] = value
    try:
        Params.from_vector(p)
    except ValueError:
        return False
    return True


def parameter_class(name: str) -> str:
    """"positive", "non-negative" or "free", from the model's parameter validation."""
    i = PARAM_NAMES.index(name)
    if not _accepted(i, 0.0):
        return "positive"
    if not _accepted(i, -1.0):
        return "non-negative"
    return "free"


def test_the_classes_are_the_expected_physics() -> None:
    """A guard on the derivation itself: the constants and lengths must be positive, the
    damping coefficients non-negative, gravity free."""
    classes = {n: parameter_class(n) for n in PARAM_NAMES}
    assert [n for n, c in classes.items() if c == "positive"] == [
        "E", "J", "a", "b", "m", "L1", "L2", "L3", "L4", "L5"]
    assert [n for n, c in classes.items() if c == "non-negative"] == ["alpha", "beta"]


def _init(fmu_dir: Any, md: Any, vr: dict[str, int], name: str,
          value: float) -> tuple[bool, list[str], Any]:
    """Set one parameter, initialize; (accepted, error messages, slave)."""
    log = LogCapture()
    s = make_slave(fmu_dir, md, log=log)
    s.setReal([vr[name]], [value])
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    try:
        s.exitInitializationMode()
    except Exception as exc:  # fmpy raises on fmi2Error
        assert int(getattr(exc, "status", -1)) == ERROR, exc
        return False, log.errors(), s
    return True, log.errors(), s


@pytest.mark.parametrize("name", PARAM_NAMES)
def test_every_parameter_is_validated_at_initialization(fmu_dir, model_description, vr,
                                                        name: str) -> None:
    cls = parameter_class(name)
    default = float(DEFAULT_PARAMS.vector()[PARAM_NAMES.index(name)])
    bad = {"positive": [0.0, -abs(default)], "non-negative": [-abs(default)], "free": []}[cls]
    for value in bad:
        ok, errors, s = _init(fmu_dir, model_description, vr, name, value)
        s.freeInstance()
        assert not ok, f"{name} = {value} accepted"
        words = "must be positive" if cls == "positive" else "must be non-negative"
        assert any(name in m and words in m for m in errors), (name, value, errors)
    # the boundary value of a non-negative parameter and any value of a free one are accepted
    # and simulate
    good = {"positive": default, "non-negative": 0.0, "free": -1.0}[cls]
    ok, errors, s = _init(fmu_dir, model_description, vr, name, good)
    assert ok, (name, good, errors)
    s.doStep(0.0, 1e-3)
    assert np.all(np.isfinite(s.getReal([vr["q1"], vr["q2"], vr["xC"], vr["yC"]])))
    s.freeInstance()


@pytest.mark.parametrize("name", PARAM_NAMES)
def test_interface_lower_bounds_agree_with_the_model(model_description, name: str) -> None:
    """``min`` is inclusive in FMI 2.0: a non-negative parameter declares 0, a positive one the
    smallest positive normal double (0 is below it), and the model accepts the value declared."""
    var = next(v for v in model_description.modelVariables if v.name == name)
    cls = parameter_class(name)
    if cls == "free":
        assert var.min is None
        return
    lo = float(var.min)
    assert lo == {"positive": sys.float_info.min, "non-negative": 0.0}[cls], (name, lo)
    assert _accepted(PARAM_NAMES.index(name), lo)


@pytest.mark.parametrize("name", [n for n in PARAM_NAMES if parameter_class(n) != "free"])
def test_the_fmu_accepts_its_declared_min_and_refuses_the_double_below(
        fmu_dir, model_description, vr, name: str) -> None:
    """The runtime's range check uses the number the XML declares: ``min`` itself passes it, the
    next double below is refused with a message naming the parameter. (At ``min`` a length
    may still give a start pose that cannot be assembled: only the range check is asserted.)"""
    var = next(v for v in model_description.modelVariables if v.name == name)
    lo = float(var.min)

    def range_errors(errors: list[str]) -> list[str]:
        return [m for m in errors if f"parameter {name} = " in m and "must be" in m]

    _, errors, s = _init(fmu_dir, model_description, vr, name, lo)
    s.freeInstance()
    assert not range_errors(errors), (name, lo, errors)
    ok, errors, s = _init(fmu_dir, model_description, vr, name, math.nextafter(lo, -math.inf))
    s.freeInstance()
    assert not ok and range_errors(errors), (name, errors)
