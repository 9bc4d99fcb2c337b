"""Shared fixtures: compiled plants (fast numeric evaluation of the generated model C)."""

from __future__ import annotations

import pathlib
import sys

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
