"""Shared helpers for the FMU tests (tests/test_fmu_*.py).

The FMU is built once per session with ``fmu_build.package.build.build`` (cached objects make a
rebuild take seconds); the Radau reference of the impulse test is cached under build/.
"""

from __future__ import annotations

import pathlib
import shutil
import tempfile
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
TEST_DIST = ROOT / "build" / "test-dist"


class LogCapture:
    """fmpy logger callback that records (status, category, message)."""

    def __init__(self) -> None:
        self.records: list[tuple[int, str, str]] = []
        self.keepalive: Any = None

    def __call__(self, env: Any, instance: bytes, status: int, category: bytes,
                 message: bytes) -> None:
        self.records.append((int(status), category.decode(), message.decode()))

    def errors(self) -> list[str]:
        """Messages logged with status fmi2Error (3) or fmi2Discard (2)."""
        return [m for s, _, m in self.records if s in (2, 3)]


@pytest.fixture(scope="session")
def fmu_path() -> pathlib.Path:
    """The default-mesh FMU, freshly built into build/test-dist."""
    from fmu_build.package.build import build

    return build((1, 2, 2, 1), TEST_DIST, ROOT / "build")


@pytest.fixture(scope="session")
def fmu_dir(fmu_path: pathlib.Path) -> Iterator[pathlib.Path]:
    """The FMU extracted into a temporary directory."""
    from fmpy import extract

    d = pathlib.Path(tempfile.mkdtemp(prefix="ffb_fmu_"))
    extract(str(fmu_path), str(d))
    yield d
    shutil.rmtree(d, ignore_errors=True)


@pytest.fixture(scope="session")
def model_description(fmu_path: pathlib.Path) -> Any:
    """fmpy ModelDescription of the FMU."""
    from fmpy import read_model_description

    return read_model_description(str(fmu_path))


@pytest.fixture(scope="session")
def vr(model_description: Any) -> dict[str, int]:
    """Value reference by variable name."""
    return {v.name: v.valueReference for v in model_description.modelVariables}


@pytest.fixture(scope="session")
def reference() -> Any:
    """Radau (rtol 1e-10) reference of the impulse test, computed once and cached."""
    from fmu_build.reference import cached_reference

    return cached_reference()


def make_slave(fmu_dir: pathlib.Path, md: Any, name: str = "inst",
               log: LogCapture | None = None, guid: str | None = None) -> Any:
    """An instantiated FMU2Slave, logging into ``log`` when given."""
    from fmpy import calloc, free
    from fmpy.fmi2 import (
        FMU2Slave,
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
    )

    s = FMU2Slave(guid=guid or md.guid, unzipDirectory=str(fmu_dir),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    if log is None:
        s.instantiate(loggingOn=False)
        return s
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(log)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    log.keepalive = cb  # the ctypes callbacks must outlive the instance
    s.instantiate(loggingOn=False, callbacks=cb)
    return s


def initialize(s: Any, reals: dict[int, float] | None = None,
               ints: dict[int, int] | None = None) -> None:
    """Set start values, then setup/enter/exit initialization."""
    if ints:
        s.setInteger(list(ints), list(ints.values()))
    if reals:
        s.setReal(list(reals), list(reals.values()))
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()


def run_impulse(s: Any, vr: dict[str, int], n: int, k0: int = 0, dt: float = 1e-3,
                names: tuple[str, ...] = ("q1", "q2", "u1", "u18", "xC", "yC")) -> np.ndarray:
    """Steps k0..k0+n-1 of the impulse test; returns the outputs after each step."""
    from fmu_build.reference import impulse_torque

    ovr = [vr[k] for k in names]
    out = np.empty((n, len(names)))
    for i, k in enumerate(range(k0, k0 + n)):
        t = k * dt
        s.setReal([vr["tau1"], vr["tau2"]], list(impulse_torque(t)))
        # the step size as fmpy's master computes it (difference of grid points)
        s.doStep(t, (k + 1) * dt - t)
        out[i] = s.getReal(ovr)
    return out
