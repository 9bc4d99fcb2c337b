"""Shared helpers for the FMU tests (tests/test_fmu_*.py); their fixtures are in conftest.py."""

from __future__ import annotations

import concurrent.futures
import hashlib
import os
import pathlib
import subprocess
from typing import Any

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent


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


#: Sanitizers of the C tests. GCC's -fsanitize=undefined leaves out float-cast-overflow (a
#: double too large for the integer it is converted to), so it is named here.
SANITIZE = ["-fsanitize=address,undefined,float-cast-overflow,float-divide-by-zero",
            "-fno-omit-frame-pointer", "-fno-sanitize-recover=all"]


def _compile_cached(cc: str, src: pathlib.Path, obj: pathlib.Path, flags: list[str],
                    deps: list[pathlib.Path]) -> None:
    stamp = obj.with_suffix(".stamp")
    key = hashlib.sha256(b"".join(p.read_bytes() for p in (src, *deps))
                         + " ".join(flags).encode()).hexdigest()
    if obj.exists() and stamp.exists() and stamp.read_text() == key:
        return
    res = subprocess.run([cc, *flags, "-c", str(src), "-o", str(obj)], capture_output=True,
                         text=True)
    assert res.returncode == 0, f"compiling {src.name} failed:\n{res.stderr}"
    stamp.write_text(key)


def build_sanitized(fmu_dir: pathlib.Path, driver: str) -> pathlib.Path:
    """The C master ``fmu_build/harness/linux/<driver>`` linked statically with the FMU's own
    ``sources/`` (what an importer gets), everything instrumented with ``SANITIZE``.

    float-divide-by-zero applies to the hand-written runtime and the drivers, where a division
    by zero is a bug; the generated model code is built without it (CasADi's code may divide by
    zero on purpose where a result is not used). Objects are cached by content under
    build/asan/<worker>.
    """
    import fmpy

    from fmu_build.package.build import C_DIR, HARNESS_DIR, RUNTIME_SOURCES, find_compiler

    cc = find_compiler()
    gen = fmu_dir / "sources"
    out = ROOT / "build" / "asan" / os.environ.get("PYTEST_XDIST_WORKER", "main")
    out.mkdir(parents=True, exist_ok=True)
    fmi = pathlib.Path(fmpy.__file__).parent / "c-code"
    inc = ["-I", str(gen), "-I", str(C_DIR), "-I", str(fmi)]
    headers = sorted(gen.glob("*.h"))
    generated_san = [f.replace(",float-divide-by-zero", "") for f in SANITIZE]
    jobs = []
    for src in sorted(p for p in gen.glob("ffb_*.c") if p.name not in RUNTIME_SOURCES):
        # generated code: instrumented, -O0 keeps the compile of the large Jacobians short
        jobs.append((src, out / (src.stem + ".o"), [*generated_san, "-O0", "-w", *inc]))
    for name in (*RUNTIME_SOURCES, driver):
        src = gen / name if name in RUNTIME_SOURCES else HARNESS_DIR / "linux" / name
        jobs.append((src, out / (pathlib.Path(name).stem + ".o"),
                     [*SANITIZE, "-O1", "-g", "-std=c99", "-D_POSIX_C_SOURCE=199309L", "-Wall",
                      "-Wextra", "-Werror", *inc]))
    with concurrent.futures.ThreadPoolExecutor(max_workers=os.cpu_count() or 2) as ex:
        list(ex.map(lambda j: _compile_cached(cc, *j, headers), jobs))
    exe = out / (pathlib.Path(driver).stem + "_asan")
    subprocess.run([cc, *SANITIZE, "-o", str(exe), *[str(j[1]) for j in jobs], "-lm"],
                   check=True, capture_output=True, text=True)
    syms = subprocess.run(["nm", str(exe)], capture_output=True, text=True).stdout
    assert "__asan_init" in syms and "__ubsan_handle" in syms  # really instrumented
    return exe


def run_sanitized(exe: pathlib.Path, *args: str,
                  timeout: float) -> subprocess.CompletedProcess[str]:
    """Runs a sanitized driver; any sanitizer report ends it with a non-zero exit code."""
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:halt_on_error=1:abort_on_error=0",
               UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1")
    return subprocess.run([str(exe), *args], capture_output=True, text=True, env=env,
                          timeout=timeout)
