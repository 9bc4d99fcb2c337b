"""The C runtime under AddressSanitizer + UndefinedBehaviorSanitizer.

The FMU sources (generated model code and the hand-written runtime) are compiled together with
the C master fmu_build/harness/linux/ffb_harness.c, all instrumented, and the harness runs a full
1 s simulation, then reset, FMU state get/set, serialization round trips, misuse cases,
divergence and every method/formulation. Any sanitizer report fails the test (halt_on_error).
"""

from __future__ import annotations

import pathlib
import subprocess

import pytest
from fmu_support import build_sanitized, run_sanitized

pytestmark = pytest.mark.sanitizer


@pytest.fixture(scope="module")
def sanitized_harness(fmu_dir: pathlib.Path) -> pathlib.Path:
    return build_sanitized(fmu_dir, "ffb_harness.c")


def _run(exe: pathlib.Path, *args: str) -> subprocess.CompletedProcess[str]:
    return run_sanitized(exe, *args, timeout=600)


def test_full_run_is_sanitizer_clean(sanitized_harness: pathlib.Path) -> None:
    res = _run(sanitized_harness, "full")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "runtime error" not in res.stderr and "AddressSanitizer" not in res.stderr
    assert "full run" in res.stdout


def test_reset_state_serialization_and_misuse_are_sanitizer_clean(
        sanitized_harness: pathlib.Path) -> None:
    res = _run(sanitized_harness, "check")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "runtime error" not in res.stderr and "AddressSanitizer" not in res.stderr
    assert "LeakSanitizer" not in res.stderr
    assert "all expectations met" in res.stdout
    # the misuse cases were exercised and reported through the logger
    for text in ("not allowed in state", "fixed parameter", "wrong communication point",
                 "not finite", "must be positive", "elbow-out", "cannot be assembled",
                 "wrong GUID", "integration failed", "serialized state has"):
        assert text in res.stderr, text
