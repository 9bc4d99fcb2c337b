"""Shared fixtures: compiled plants (fast numeric evaluation of the generated model C) and the
FMU built once per session (helpers that use it: fmu_support.py)."""

from __future__ import annotations

import pathlib
import shutil
import sys
import tempfile
from collections.abc import Iterator
from typing import Any

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


@pytest.fixture(scope="session")
def plant_erls():
    """ERLS (published) formulation, default mesh, compiled evaluation."""
    from fmu_build.model.plant import Plant

    return Plant(formulation="erls", compiled=True)


@pytest.fixture(scope="session")
def plant_consistent():
    """Energy-consistent formulation, default mesh, compiled evaluation."""
    from fmu_build.model.plant import Plant

    return Plant(formulation="consistent", compiled=True)


@pytest.fixture(scope="session")
def fmu_path() -> pathlib.Path:
    """The default-mesh FMU, freshly built into build/test-dist (cached objects: seconds)."""
    from fmu_build.package.build import build

    return build((1, 2, 2, 1), ROOT / "build" / "test-dist", ROOT / "build")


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
