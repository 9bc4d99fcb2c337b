# ruff: noqa: F401, F811  (pytest fixtures imported from fmu_support are used as parameters)
"""The C runtime under AddressSanitizer + UndefinedBehaviorSanitizer.

The FMU sources (generated model code and the hand-written runtime) are compiled together with
the C master fmu_build/harness/linux/ffb_harness.c, all instrumented, and the harness runs a full
1 s simulation, then reset, FMU state get/set, serialization round trips, misuse cases,
divergence and every method/formulation. Any sanitizer report fails the test (halt_on_error).
"""

from __future__ import annotations

import concurrent.futures
import hashlib
import os
import pathlib
import subprocess

import pytest
from fmu_support import ROOT, fmu_dir, fmu_path

SAN = ["-fsanitize=address,undefined", "-fno-omit-frame-pointer", "-fno-sanitize-recover=all"]


def _compile(cc: str, src: pathlib.Path, obj: pathlib.Path, flags: list[str]) -> None:
    stamp = obj.with_suffix(".stamp")
    key = hashlib.sha256(src.read_bytes() + " ".join(flags).encode()).hexdigest()
    if obj.exists() and stamp.exists() and stamp.read_text() == key:
        return
    subprocess.run([cc, *flags, "-c", str(src), "-o", str(obj)], check=True,
                   capture_output=True, text=True)
    stamp.write_text(key)


@pytest.fixture(scope="module")
def sanitized_harness(fmu_dir: pathlib.Path) -> pathlib.Path:
    import fmpy

    from fmu_build.package.build import C_DIR, HARNESS_DIR, RUNTIME_SOURCES, find_compiler

    cc = find_compiler()
    # compile from the FMU's own sources/ (what an importer gets; stable while other pytest
    # workers rebuild build/gen)
    gen = fmu_dir / "sources"
    out = ROOT / "build" / "asan" / os.environ.get("PYTEST_XDIST_WORKER", "main")
    out.mkdir(parents=True, exist_ok=True)
    fmi = pathlib.Path(fmpy.__file__).parent / "c-code"
    inc = ["-I", str(gen), "-I", str(C_DIR), "-I", str(fmi)]
    jobs = []
    for src in sorted(p for p in gen.glob("ffb_*.c") if p.name not in RUNTIME_SOURCES):
        # generated code: instrumented, -O0 keeps the compile of the large Jacobians short
        jobs.append((src, out / (src.stem + ".o"), [*SAN, "-O0", "-w", *inc]))
    for name in (*RUNTIME_SOURCES, "ffb_harness.c"):
        src = gen / name if name in RUNTIME_SOURCES else HARNESS_DIR / "linux" / name
        jobs.append((src, out / (pathlib.Path(name).stem + ".o"),
                     [*SAN, "-O1", "-g", "-std=c99", "-D_POSIX_C_SOURCE=199309L", "-Wall",
                      "-Wextra", "-Werror", *inc]))
    with concurrent.futures.ThreadPoolExecutor(max_workers=os.cpu_count() or 2) as ex:
        list(ex.map(lambda j: _compile(cc, *j), jobs))
    exe = out / "ffb_harness_asan"
    subprocess.run([cc, *SAN, "-o", str(exe), *[str(j[1]) for j in jobs], "-lm"], check=True,
                   capture_output=True, text=True)
    syms = subprocess.run(["nm", str(exe)], capture_output=True, text=True).stdout
    assert "__asan_init" in syms and "__ubsan_handle" in syms  # really instrumented
    return exe


def _run(exe: pathlib.Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:halt_on_error=1:abort_on_error=0",
               UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1")
    return subprocess.run([str(exe), *args], capture_output=True, text=True, env=env,
                          timeout=600)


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
