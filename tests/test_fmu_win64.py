"""The win64 binary (mingw-w64 cross build) run under wine, against the linux64 binary.

Both binaries are driven by the same FMI 2.0 master, ``fmu_build/harness/win64/
ffb_win_harness.c``, compiled with mingw-w64 (LoadLibrary/GetProcAddress, run under wine) and
with gcc (dlopen/dlsym): 1000 doSteps of 1 ms of the impulse test from home at rest with the
default parameters, the six outputs written with 17 significant digits (exact round trip).

What is compared and why the tolerances are what they are:

- The two binaries are compiled from the same sources by the same gcc version (12.2) with the
  same flags and the same floating-point rules (x86-64 SSE2 double arithmetic, no FMA,
  ``-ffp-contract=off``, no fast-math). The only code that differs is the C library: glibc's
  ``sin``/``cos``/``sincos``/``pow`` on linux64; mingw-w64's own, linked statically, on win64
  (sin/cos are x87 ``fsin``/``fcos`` rounded to double: they differ from glibc in ~0.1 % of the
  arguments by 1-5 ulp, measured below). These ulp differences start at step 3 and stay at the
  rounding floor: measured max |difference| / peak is 5e-15 (q1), 1.2e-12 (q2), 2.2e-12 (u1),
  2.9e-12 (u18), 1.8e-13 (xC), 7e-14 (yC) with the default integrator settings. The elastic
  rotations u1, u18 (peak ~6e-3 rad) and the crank angle q2 (peak ~0.25 rad) are solved in the
  same state vector as q1 (~3 rad): their absolute floor is set by rounding of the O(1)
  quantities (measured |du| <= 2.2e-14 rad, i.e. ~50 ulp of q1; |dq2| 2.9e-13 rad), so relative
  to their own peak they reach 1e-12..4e-12. The test asserts 1e-12 relative to the peak for
  xC, yC, 1e-12 relative to the largest crank angle (|q| <= 3.2 rad) for q1, q2, u1, u18, plus
  1e-11 relative to their own peak for all four.
- That the C library is the *whole* difference is checked directly: the linux64 objects linked
  with ``ffb_x87_trig.c`` (sin, cos, sincos computed as mingw-w64 does) give the win64
  trajectory **bit for bit**.
- In an MSVC-built host (Simulink, Dymola) the x87 precision control is 53 bits (Windows x64
  default) instead of the 64 bits of a mingw-built program; mingw-w64's ``pow`` (used by the
  step-size controller) computes in x87 long double and changes with it. The harness's
  ``--x87-pc53`` runs that case: the same bounds hold.
"""

from __future__ import annotations

import fcntl
import os
import pathlib
import shutil
import subprocess
import time
import zipfile
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from fmu_support import ROOT, initialize, make_slave, run_impulse
from optional_tools import need

from fmu_build.package import toolchain, win64

pytestmark = pytest.mark.win64

HARNESS_DIR = ROOT / "fmu_build" / "harness" / "win64"
WINE_PREFIX = ROOT / "build" / "wine-prefix"
OUTS = ("q1", "q2", "u1", "u18", "xC", "yC")
N_STEPS = 1000
WARN = ("-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror")


def _work_dir() -> pathlib.Path:
    d = ROOT / "build" / "win64-test" / os.environ.get("PYTEST_XDIST_WORKER", "main")
    d.mkdir(parents=True, exist_ok=True)
    return d


def _win_path(p: pathlib.Path) -> str:
    """The path as a Windows program sees it under wine (drive Z: is the Unix root)."""
    return "Z:" + str(p.resolve()).replace("/", "\\")


def _run_checked(cmd: list[str], **kw: Any) -> subprocess.CompletedProcess[str]:
    res = subprocess.run(cmd, capture_output=True, text=True, check=False, **kw)
    assert res.returncode == 0, f"{' '.join(cmd)}\n{res.stdout}\n{res.stderr}"
    return res


def _read_csv(path: pathlib.Path) -> np.ndarray:
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    header = path.read_text().splitlines()[0].split(",")
    assert header == ["k", "t", *OUTS]
    assert data.shape == (N_STEPS, 2 + len(OUTS))
    np.testing.assert_array_equal(data[:, 0], np.arange(1, N_STEPS + 1))
    return data[:, 2:]


@pytest.fixture(scope="session")
def wine_env() -> dict[str, str]:
    """Environment for wine with a private prefix under build/, initialized once (wineboot).

    Serialized between pytest-xdist workers with a lock file; a prefix that finished wineboot
    before (marker file) is reused.
    """
    wine = win64.find_wine()
    need(wine is not None, "wine",
         "install it (Debian/Ubuntu: sudo apt-get install wine64 wine) to run the win64 binary")
    assert wine is not None
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    env.update(WINEPREFIX=str(WINE_PREFIX), WINEDEBUG="-all",
               WINEDLLOVERRIDES="mscoree,mshtml=")  # no Mono/Gecko install prompts
    WINE_PREFIX.parent.mkdir(parents=True, exist_ok=True)
    marker = WINE_PREFIX / ".ffb-wineboot-done"
    with open(ROOT / "build" / ".wine-prefix.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not marker.exists():
            t0 = time.perf_counter()
            res = subprocess.run([wine, "wineboot", "--init"], env=env, capture_output=True,
                                 text=True, timeout=300, check=False)
            assert res.returncode == 0, f"wineboot failed:\n{res.stdout}\n{res.stderr}"
            marker.write_text(f"wineboot {time.perf_counter() - t0:.1f} s\n")
    env["FFB_WINE"] = wine
    return env


def _mingw() -> str:
    """The mingw-w64 cross compiler (skips the test where it is absent)."""
    cc = toolchain.find_mingw()
    need(cc is not None, toolchain.MINGW_CC, toolchain.MINGW_HINT)
    assert cc is not None
    return cc


@pytest.fixture(scope="session")
def win64_dll(fmu_dir: pathlib.Path) -> pathlib.Path:
    """The FMU's win64 binary; skips (fails under CI) when the FMU was built without it."""
    dll = fmu_dir / "binaries" / "win64" / "FlexibleFiveBar.dll"
    if not dll.is_file():
        if os.environ.get(toolchain.ENV_NO_WIN64, "") not in ("", "0"):
            need(False, "the win64 binary (FFB_NO_WIN64 is set)", "unset FFB_NO_WIN64")
        need(False, f"the win64 binary ({toolchain.MINGW_CC} not found at build time)",
             toolchain.MINGW_HINT)
    return dll


@pytest.fixture(scope="session")
def harnesses() -> dict[str, pathlib.Path]:
    """The harness compiled for win64 (mingw-w64, static) and for linux64 (gcc), warning-free."""
    from fmu_build.package.build import find_compiler, fmi_headers_dir

    src = HARNESS_DIR / "ffb_win_harness.c"
    out = _work_dir()
    inc = ["-I", str(fmi_headers_dir())]
    exe = out / "ffb_win_harness.exe"
    res = _run_checked([_mingw(), *WARN, *inc, "-static", "-o", str(exe),
                        str(src)])
    assert not res.stderr.strip(), res.stderr
    native = out / "ffb_win_harness"
    res = _run_checked([find_compiler(), *WARN, *inc, "-o", str(native), str(src), "-ldl",
                        "-lm"])
    assert not res.stderr.strip(), res.stderr
    assert win64.pe_imports(exe) == ["KERNEL32.dll", "msvcrt.dll"]
    return {"win64": exe, "linux64": native}


def _run_native(harness: pathlib.Path, so: pathlib.Path, fmu_dir: pathlib.Path,
                csv: pathlib.Path) -> np.ndarray:
    res = _run_checked([str(harness), str(so), str(fmu_dir / "modelDescription.xml"), str(csv)],
                       timeout=120)
    assert f"{N_STEPS} doSteps" in res.stdout, res.stdout
    return _read_csv(csv)


@pytest.fixture(scope="session")
def trajectories(harnesses: dict[str, pathlib.Path], wine_env: dict[str, str],
                 fmu_dir: pathlib.Path, win64_dll: pathlib.Path) -> Iterator[dict[str, Any]]:
    """Outputs of both binaries (rows = steps 1..1000, columns = OUTS), and the wine run time."""
    out = _work_dir()
    lin = _run_native(harnesses["linux64"], fmu_dir / "binaries" / "linux64" /
                      "FlexibleFiveBar.so", fmu_dir, out / "linux64.csv")
    t0 = time.perf_counter()
    win, res = _run_wine(harnesses, wine_env, fmu_dir, out / "win64.csv")
    wall = time.perf_counter() - t0
    yield {"linux64": lin, "win64": win, "wine_wall_s": wall, "wine_out": res}


def _run_wine(harnesses: dict[str, pathlib.Path], wine_env: dict[str, str],
              fmu_dir: pathlib.Path, csv: pathlib.Path, *opts: str) -> tuple[np.ndarray, str]:
    res = _run_checked([wine_env["FFB_WINE"], str(harnesses["win64"]), *opts,
                        _win_path(fmu_dir / "binaries" / "win64" / "FlexibleFiveBar.dll"),
                        _win_path(fmu_dir / "modelDescription.xml"), _win_path(csv)],
                       env=wine_env, timeout=300)
    assert f"{N_STEPS} doSteps" in res.stdout, res.stdout + res.stderr
    return _read_csv(csv), res.stdout


def test_fmu_ships_a_valid_win64_binary(fmu_path: pathlib.Path, fmu_dir: pathlib.Path,
                                        win64_dll: pathlib.Path) -> None:
    from fmpy import supported_platforms
    from fmpy.validation import validate_fmu

    assert "binaries/win64/FlexibleFiveBar.dll" in zipfile.ZipFile(fmu_path).namelist()
    assert validate_fmu(str(fmu_path)) == []
    assert {"linux64", "win64", "c-code"} <= set(supported_platforms(str(fmu_path)))
    objdump = toolchain.mingw_objdump(_mingw())
    assert objdump is not None
    head = _run_checked([objdump, "-p", str(win64_dll)]).stdout
    assert "file format pei-x86-64" in head and "(PE32+)" in head  # a 64-bit PE image
    characteristics = head.split("Characteristics", 1)[1].split("\n\n", 1)[0]
    assert "\tDLL" in characteristics  # ... that is a DLL


def test_win64_exports_only_the_fmi_functions_and_needs_no_extra_dll(
        fmu_dir: pathlib.Path, win64_dll: pathlib.Path) -> None:
    """Same export table as the linux64 .so (all 34 fmi2 functions, nothing else); imports only
    from DLLs every Windows has (no libgcc_s_seh-1.dll, libwinpthread-1.dll, ...)."""
    from fmu_build.package.build import exported_symbols

    _mingw()  # objdump
    dll = win64_dll
    exports = win64.pe_exports(dll)
    assert exports == sorted(exported_symbols(fmu_dir / "binaries" / "linux64" /
                                              "FlexibleFiveBar.so"))
    assert len(exports) == 34 and all(e.startswith("fmi2") for e in exports)
    imports = win64.pe_imports(dll)
    assert imports and {d.lower() for d in imports} <= win64.SYSTEM_DLLS, imports
    assert win64.check_dll(dll) == exports


def test_native_harness_is_the_fmpy_master(harnesses: dict[str, pathlib.Path],
                                           trajectories: dict[str, Any], fmu_dir: pathlib.Path,
                                           model_description: Any, vr: dict[str, int]) -> None:
    """The C harness drives the FMU exactly as tests/fmu_support.run_impulse (fmpy) does: the
    linux64 run through it equals the fmpy run bit for bit."""
    s = make_slave(fmu_dir, model_description)
    initialize(s)
    ref = run_impulse(s, vr, N_STEPS)
    s.terminate()
    s.freeInstance()
    np.testing.assert_array_equal(trajectories["linux64"], ref)


def _assert_close_to_linux64(lin: np.ndarray, win: np.ndarray, what: str) -> np.ndarray:
    """The bounds of the module docstring; returns |win - lin|."""
    assert np.isfinite(win).all()
    peak = np.abs(lin).max(axis=0)
    assert peak[OUTS.index("u1")] > 1e-3 and peak[OUTS.index("u18")] > 1e-3  # the input acted
    diff = np.abs(win - lin)
    rel_peak = diff.max(axis=0) / peak
    print(f"{what} vs linux64, max |diff| / peak: "
          + ", ".join(f"{n} {r:.1e}" for n, r in zip(OUTS, rel_peak, strict=True)))
    position = [OUTS.index(n) for n in ("xC", "yC")]
    state = [OUTS.index(n) for n in ("q1", "q2", "u1", "u18")]
    assert (rel_peak[position] <= 1e-12).all(), rel_peak
    q_scale = np.abs(lin[:, :2]).max()
    assert (diff[:, state].max(axis=0) <= 1e-12 * q_scale).all(), rel_peak
    assert (rel_peak[state] <= 1e-11).all(), rel_peak
    return diff


def test_win64_under_wine_equals_linux64(trajectories: dict[str, Any]) -> None:
    diff = _assert_close_to_linux64(trajectories["linux64"], trajectories["win64"], "win64")
    print(f"wine run {trajectories['wine_wall_s']:.2f} s wall: {trajectories['wine_out']}")
    # not identical: the difference exists (the libm), and test_libm_is_the_whole_difference
    # accounts for all of it
    assert (diff > 0).any()


def test_win64_in_a_host_with_53_bit_x87_precision(trajectories: dict[str, Any],
                                                     harnesses: dict[str, pathlib.Path],
                                                     wine_env: dict[str, str],
                                                     fmu_dir: pathlib.Path) -> None:
    """MSVC-built hosts (Simulink, Dymola) run with the x87 precision control at 53 bits (the
    Windows x64 default); mingw-w64's pow computes in x87 long double, so the DLL's results
    there differ from the 64-bit-precision run (measured: by the same rounding-floor amount,
    up to 3e-12 of the u18 peak) and stay within the same bounds of linux64."""
    win53, _ = _run_wine(harnesses, wine_env, fmu_dir, _work_dir() / "win64_pc53.csv",
                         "--x87-pc53")
    _assert_close_to_linux64(trajectories["linux64"], win53, "win64 (x87 53-bit)")
    d = np.abs(win53 - trajectories["win64"]).max(axis=0) / np.abs(trajectories["win64"]).max(0)
    print("win64 53-bit vs 64-bit x87 precision, max |diff| / peak:",
          ", ".join(f"{n} {r:.1e}" for n, r in zip(OUTS, d, strict=True)))


def _mingw_libm_vs_glibc(wine_env: dict[str, str]) -> dict[str, tuple[float, int]]:
    """sin, cos, pow, sqrt of the same 20000 arguments under glibc and mingw-w64 (wine):
    fraction of results that differ and the largest difference in ulp."""
    src = _work_dir() / "libm_probe.c"
    src.write_text(r"""
#include <math.h>
#include <stdio.h>
#include <stdint.h>
static uint64_t s = 88172645463325252ULL;
static double rnd(void) { s ^= s << 13; s ^= s >> 7; s ^= s << 17;
                          return (double)(s >> 11) / 9007199254740992.0; }
int main(int argc, char **argv) {
    FILE *f = fopen(argv[argc - 1], "wb"); int i;
    for (i = 0; i < 20000; i++) {
        const double x = 8 * rnd() - 4, b = 1e-3 + 2 * rnd(), e = -1.0 / (1 + i % 6);
        const double r[4] = {sin(x), cos(x), pow(b, e), sqrt(b)};
        fwrite(r, sizeof r, 1, f);
    }
    return fclose(f);
}
""")
    from fmu_build.package.build import find_compiler

    d = _work_dir()
    _run_checked([find_compiler(), "-O2", "-o", str(d / "probe"), str(src), "-lm"])
    _run_checked([_mingw(), "-O2", "-static", "-o", str(d / "probe.exe"),
                  str(src)])
    _run_checked([str(d / "probe"), str(d / "probe_linux.bin")])
    _run_checked([wine_env["FFB_WINE"], str(d / "probe.exe"), _win_path(d / "probe_win.bin")],
                 env=wine_env, timeout=120)
    a = np.fromfile(d / "probe_linux.bin").view(np.int64).reshape(-1, 4)
    b = np.fromfile(d / "probe_win.bin").view(np.int64).reshape(-1, 4)
    ulp = np.abs(a - b)  # same sign and binade here, so the bit patterns count ulps
    return {n: (float((ulp[:, j] > 0).mean()), int(ulp[:, j].max()))
            for j, n in enumerate(("sin", "cos", "pow", "sqrt"))}


def test_libm_is_the_whole_difference(trajectories: dict[str, Any], wine_env: dict[str, str],
                                      fmu_path: pathlib.Path, fmu_dir: pathlib.Path,
                                      harnesses: dict[str, pathlib.Path]) -> None:
    """mingw-w64's sin/cos differ from glibc's by a few ulp on a small fraction of arguments
    (sqrt, IEEE-exact, never); and the linux64 objects linked with sin/cos/sincos computed as
    mingw-w64 does reproduce the win64 trajectory bit for bit."""
    from fmu_build.package.build import RUNTIME_SOURCES, find_compiler, linked_objects

    probe = _mingw_libm_vs_glibc(wine_env)
    print("mingw-w64 vs glibc (fraction differing, max ulp):", probe)
    assert probe["sqrt"] == (0.0, 0)
    for f in ("sin", "cos"):
        assert 0.0 < probe[f][0] < 0.01 and 1 <= probe[f][1] <= 8, probe
    # the linux64 objects of this very FMU, taken under the build lock, relinked exactly as the
    # build links them: byte-identical to the shipped .so, so they are its code
    import json

    info = json.loads((fmu_dir / "documentation" / "model_info.json").read_text())
    d = _work_dir() / "relink"
    if d.exists():
        shutil.rmtree(d)
    d.mkdir()
    with open(ROOT / "build" / ".fmu_build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        linked = linked_objects(info["model_name"], "linux64", ROOT / "build")
        names = [f"{k:02d}" for k in range(len(linked))]
        for n, o in zip(names, linked, strict=True):
            shutil.copy2(o, d / f"{n}.o")
    assert len(names) == len(info["sources"]) + len(RUNTIME_SOURCES)
    cc = find_compiler()
    objs = [str(d / f"{n}.o") for n in names]
    so = d / "FlexibleFiveBar.so"
    _run_checked([cc, "-shared", "-fvisibility=hidden", "-o", str(so), *objs, "-lm"])
    shipped = fmu_dir / "binaries" / "linux64" / "FlexibleFiveBar.so"
    if so.read_bytes() != shipped.read_bytes():
        pytest.fail("build/obj does not hold the objects of the FMU under test (rebuilt by "
                    "another build meanwhile?): rerun")
    trig = d / "ffb_x87_trig.o"
    _run_checked([cc, *WARN, "-fPIC", "-fno-builtin", "-c", str(HARNESS_DIR / "ffb_x87_trig.c"),
                  "-o", str(trig)])
    so87 = d / "FlexibleFiveBar_x87.so"
    _run_checked([cc, "-shared", "-fvisibility=hidden", "-o", str(so87), str(trig), *objs, "-lm"])
    x87 = _run_native(harnesses["linux64"], so87, fmu_dir, d / "x87.csv")
    assert (x87 != trajectories["linux64"]).any()  # the trigonometry was replaced
    np.testing.assert_array_equal(x87, trajectories["win64"])


@pytest.mark.slow
def test_fmpy_source_build_reproduces_the_shipped_binary(fmu_dir: pathlib.Path,
                                                         model_description: Any,
                                                         vr: dict[str, int],
                                                         tmp_path: pathlib.Path) -> None:
    """The FMU's sources/ alone, built the way fmpy builds a source FMU (its CMake template,
    ``fmpy.build.build_platform_binary``; Debug = -O0, gcc's default C dialect), give the
    shipped binary's 1000-step trajectory bit for bit (same IEEE operations: optimization level
    and dialect do not change SSE2 results without fast-math or contraction).

    fmpy's CMake template links no libm: the rebuilt .so leaves sin/cos/ceil... undefined and
    relies on the host process having libm loaded (true for Python; a C host must link -lm).
    """
    from fmpy.build import build_platform_binary

    work = tmp_path / "fmu"
    shutil.copytree(fmu_dir, work, ignore=shutil.ignore_patterns("binaries"))
    (tmp_path / "cmake").mkdir()
    env_before = os.environ.get("CMAKE_BUILD_PARALLEL_LEVEL")
    os.environ["CMAKE_BUILD_PARALLEL_LEVEL"] = str(os.cpu_count() or 2)
    try:
        build_platform_binary(work, build_dir=tmp_path / "cmake", configuration="Debug")
    finally:
        if env_before is None:
            os.environ.pop("CMAKE_BUILD_PARALLEL_LEVEL")
        else:
            os.environ["CMAKE_BUILD_PARALLEL_LEVEL"] = env_before
    rebuilt = work / "binaries" / "linux64" / "FlexibleFiveBar.so"
    assert rebuilt.is_file()
    assert rebuilt.read_bytes() != (fmu_dir / "binaries" / "linux64" /
                                    "FlexibleFiveBar.so").read_bytes()
    outs = []
    for d in (fmu_dir, work):
        s = make_slave(d, model_description)
        initialize(s)
        outs.append(run_impulse(s, vr, N_STEPS))
        s.terminate()
        s.freeInstance()
    np.testing.assert_array_equal(outs[1], outs[0])


def _fake_installers(tmp_path: pathlib.Path) -> tuple[dict[str, str], pathlib.Path]:
    """An environment whose PATH starts with apt-get, apt, dpkg and sudo that only record that
    they were called (into the returned file)."""
    fake = tmp_path / "fakebin"
    fake.mkdir()
    calls = tmp_path / "installer-calls.txt"
    for name in ("apt-get", "apt", "dpkg", "sudo"):
        p = fake / name
        p.write_text(f'#!/bin/sh\necho "{name} $*" >> "{calls}"\nexit 1\n')
        p.chmod(0o755)
    env = dict(os.environ, PATH=f"{fake}{os.pathsep}{os.environ.get('PATH', '')}")
    return env, calls


def _build_cli(env: dict[str, str], out: pathlib.Path) -> subprocess.CompletedProcess[str]:
    import sys

    return subprocess.run([sys.executable, "-m", "fmu_build", "--out", str(out)],
                          capture_output=True, text=True, cwd=ROOT, env=env, timeout=900,
                          check=False)


@pytest.mark.slow
def test_missing_cross_compiler_skips_the_win64_binary_in_one_line(
        tmp_path: pathlib.Path) -> None:
    """Without mingw-w64 (hidden by naming a compiler that does not exist) the build installs
    nothing, builds the linux64 FMU and says in one line that the DLL was skipped and how to
    get it."""
    env, calls = _fake_installers(tmp_path)
    env[toolchain.ENV_WIN64_CC] = "no-such-mingw-gcc-ffb"
    for k in (toolchain.ENV_NO_WIN64, toolchain.ENV_REQUIRE_WIN64):
        env.pop(k, None)
    res = _build_cli(env, tmp_path / "out")
    assert res.returncode == 0, res.stderr
    assert not calls.exists(), calls.read_text()
    notes = [ln for ln in (res.stdout + res.stderr).splitlines() if "win64" in ln
             and "skipped" in ln]
    assert len(notes) == 1, res.stdout + res.stderr
    assert "no-such-mingw-gcc-ffb not found" in notes[0] and "apt-get install mingw-w64" in notes[0]
    names = zipfile.ZipFile(tmp_path / "out" / "FlexibleFiveBar.fmu").namelist()
    assert "binaries/linux64/FlexibleFiveBar.so" in names
    assert not any(n.startswith("binaries/win64") for n in names)


def test_required_win64_toolchain_missing_is_a_one_line_error(tmp_path: pathlib.Path) -> None:
    env, calls = _fake_installers(tmp_path)
    env.update({toolchain.ENV_WIN64_CC: "no-such-mingw-gcc-ffb", toolchain.ENV_REQUIRE_WIN64: "1"})
    env.pop(toolchain.ENV_NO_WIN64, None)
    res = _build_cli(env, tmp_path / "out")
    assert res.returncode == 1
    assert not calls.exists()
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert "no-such-mingw-gcc-ffb not found" in lines[0] and "FFB_REQUIRE_WIN64=1" in lines[0]
    assert not (tmp_path / "out" / "FlexibleFiveBar.fmu").exists()


@pytest.mark.slow
def test_no_win64_option_builds_without_it(tmp_path: pathlib.Path) -> None:
    import sys

    env = {k: v for k, v in os.environ.items() if k != toolchain.ENV_REQUIRE_WIN64}
    res = subprocess.run([sys.executable, "-m", "fmu_build", "--no-win64", "--out",
                          str(tmp_path)], capture_output=True, text=True, cwd=ROOT, timeout=900,
                         env=env, check=False)
    assert res.returncode == 0, res.stderr
    assert "win64 binary skipped (--no-win64)" in res.stderr
    names = zipfile.ZipFile(tmp_path / "FlexibleFiveBar.fmu").namelist()
    assert "binaries/linux64/FlexibleFiveBar.so" in names
    assert not any(n.startswith("binaries/win64") for n in names)
