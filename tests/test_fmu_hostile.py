"""The C runtime against hostile input, under AddressSanitizer + UndefinedBehaviorSanitizer.

The driver fmu_build/harness/linux/ffb_fuzz.c is linked with the FMU's sources, all instrumented
(``fmu_support.SANITIZE``: address, undefined, float-cast-overflow, float-divide-by-zero):

- ``state``: thousands of corruptions of valid serialized FMU states (bit flips, byte overwrites,
  truncations, extensions, crafted integers, reals and header fields, crafted values of each
  named field); refused ones must give fmi2Error with a message and leave the instance and the
  FMUstate being overwritten as they were; accepted ones must be valid, set, serialize to the
  same bytes, and read and step without a sanitizer report.
- ``calls``: random sequences of FMI 2.0 calls checked against the standard's state machine.
- ``bounds``: huge steps, tiny substeps, degenerate tolerances: refused in bounded time.

Every logged message must be printable ASCII. Any failed expectation or sanitizer report fails
the test; the case counts are printed.
"""

from __future__ import annotations

import pathlib
import time

import pytest
from fmu_support import build_sanitized, run_sanitized

pytestmark = pytest.mark.sanitizer


@pytest.fixture(scope="module")
def fuzz_driver(fmu_dir: pathlib.Path) -> pathlib.Path:
    return build_sanitized(fmu_dir, "ffb_fuzz.c")


def _check(exe: pathlib.Path, *args: str, timeout: float) -> str:
    t0 = time.perf_counter()
    res = run_sanitized(exe, *args, timeout=timeout)
    el = time.perf_counter() - t0
    report = f"{res.stdout}\n{res.stderr[-6000:]}\n({el:.1f} s)"
    assert res.returncode == 0, report
    assert "runtime error" not in res.stderr and "AddressSanitizer" not in res.stderr, report
    assert "LeakSanitizer" not in res.stderr, report
    print(report)
    return res.stdout


@pytest.mark.slow
def test_corrupted_states_are_refused_or_valid(fuzz_driver: pathlib.Path) -> None:
    out = _check(fuzz_driver, "state", "4000", "20261216", timeout=300)
    assert "state fuzz: 4000 cases" in out


@pytest.mark.slow
def test_random_call_sequences_follow_the_state_machine(fuzz_driver: pathlib.Path) -> None:
    out = _check(fuzz_driver, "calls", "2000", "20261216", timeout=300)
    assert "call sequences: 2000 sequences" in out


def test_huge_steps_tiny_substeps_and_degenerate_tolerances_are_refused(
        fuzz_driver: pathlib.Path) -> None:
    out = _check(fuzz_driver, "bounds", timeout=60)
    assert "bounds: 0 failures" in out
