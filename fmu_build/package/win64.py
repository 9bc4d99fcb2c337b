"""Cross-compile the FMU's Windows binary ``binaries/win64/<id>.dll`` with mingw-w64.

Called by ``python -m fmu_build`` after the linux64 build (skip it with ``--no-win64`` or
``FFB_NO_WIN64=1``). The same sources (generated model C + hand-written runtime) are compiled
with ``x86_64-w64-mingw32-gcc`` (Debian package ``mingw-w64``) and the same optimization levels
as the linux64 build, in parallel, each object cached by a hash of its source, flags and the
headers it depends on (``build/obj-win64/<id>/``). The DLL is linked statically against libgcc
and the mingw runtime (``-static``), so it imports only Windows system DLLs (KERNEL32.dll and
msvcrt.dll), and exports only the ``fmi2*`` functions (``FMI2_Export`` is
``__declspec(dllexport)`` on Windows, and with explicit exports GNU ld exports nothing else);
both are checked on the linked DLL with ``x86_64-w64-mingw32-objdump -p``.

Missing tools are installed like the rest of ``make`` does: when the cross compiler or wine
(needed by the tests, ``tests/test_fmu_win64.py``) is absent and we are root,
``apt-get install -y mingw-w64 wine64 wine`` (after ``apt-get update`` if the first attempt
fails; ``wine`` provides /usr/bin/wine and is only recommended by wine64); otherwise a
:class:`~fmu_build.package.build.BuildError` says what to install.
"""

from __future__ import annotations

import concurrent.futures
import hashlib
import os
import pathlib
import re
import shutil
import subprocess
import time

MINGW_CC = "x86_64-w64-mingw32-gcc"
MINGW_OBJDUMP = "x86_64-w64-mingw32-objdump"
#: Debian packages providing the cross compiler and the wine loader used by the tests
#: (``wine`` provides /usr/bin/wine; it is only a Recommends of wine64, named so that an apt
#: configured without recommends installs it too).
APT_PACKAGES = ("mingw-w64", "wine64", "wine")
#: The 64-bit loader itself, used when no ``wine`` is on PATH.
WINE64_LOADER = pathlib.Path("/usr/lib/wine/wine64")
#: Environment variable that disables the win64 build when set to a non-empty value but "0".
ENV_SKIP = "FFB_NO_WIN64"
#: DLLs present on every Windows installation; the FMU may import from these only.
SYSTEM_DLLS = frozenset({"kernel32.dll", "msvcrt.dll"})
#: Compile flags: those of the linux64 build without -fPIC/-fvisibility (meaningless for PE;
#: exports come from __declspec(dllexport)). -ffp-contract=off is gcc's default for -std=c99
#: anyway and x86-64 has no FMA without -mfma: stated so that both builds round alike.
CFLAGS_RUNTIME = ("-std=c99", "-O3", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror",
                  "-pedantic")
CFLAGS_GENERATED = ("-std=c99", "-ffp-contract=off", "-DCASADI_SYMBOL_EXPORT=", "-w")
#: Link flags: no libgcc_s/libwinpthread DLLs, deterministic output (no PE time stamp).
LDFLAGS = ("-shared", "-static", "-static-libgcc", "-Wl,--no-insert-timestamp")


def _log(msg: str) -> None:
    print(f"[fmu_build win64] {msg}", flush=True)


def _error(msg: str) -> Exception:
    from fmu_build.package.build import BuildError

    return BuildError(msg)


def enabled() -> bool:
    """Whether the win64 binary is built (yes unless ``FFB_NO_WIN64`` is set, e.g. to 1)."""
    return os.environ.get(ENV_SKIP, "") in ("", "0")


def find_wine() -> str | None:
    """Path of the wine loader (``wine``, or ``wine64`` where only that is installed)."""
    found = shutil.which("wine") or shutil.which("wine64")
    if found is None and os.access(WINE64_LOADER, os.X_OK):
        found = str(WINE64_LOADER)
    return found


def _missing() -> list[str]:
    missing = []
    if shutil.which(MINGW_CC) is None or shutil.which(MINGW_OBJDUMP) is None:
        missing.append(MINGW_CC)
    if find_wine() is None:
        missing.append("wine")
    return missing


def _apt_install() -> None:
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    cmd = ["apt-get", "install", "-y", *APT_PACKAGES]
    _log(f"running: {' '.join(cmd)}")
    res = subprocess.run(cmd, env=env, check=False)
    if res.returncode != 0:
        _log("apt-get install failed; running apt-get update and trying again")
        subprocess.run(["apt-get", "update"], env=env, check=False)
        res = subprocess.run(cmd, env=env, check=False)
    if res.returncode != 0:
        raise _error(f"'{' '.join(cmd)}' failed (exit code {res.returncode})")


def ensure_toolchain() -> str:
    """Path of the mingw-w64 C compiler; installs mingw-w64 and wine64 when missing (as root).

    Raises BuildError when something is missing and cannot be installed.
    """
    missing = _missing()
    if missing:
        pkgs = " ".join(APT_PACKAGES)
        what = " and ".join(missing)
        is_root = hasattr(os, "geteuid") and os.geteuid() == 0
        if not is_root or shutil.which("apt-get") is None:
            raise _error(
                f"{what} not found: the win64 binary needs the mingw-w64 cross compiler and its "
                f"tests need wine; install them (Debian/Ubuntu: sudo apt-get install -y {pkgs}) "
                f"or build without it (python -m fmu_build --no-win64, or {ENV_SKIP}=1)")
        _log(f"{what} not found: installing the Debian packages {pkgs} (we are root)")
        _apt_install()
        missing = _missing()
        if missing:
            raise _error(f"{' and '.join(missing)} still not found after installing {pkgs}")
    cc = shutil.which(MINGW_CC)
    assert cc is not None
    return cc


def _key(cc: str, src: pathlib.Path, flags: list[str], deps: list[pathlib.Path]) -> str:
    h = hashlib.sha256()
    h.update(cc.encode() + b"\0" + " ".join(flags).encode() + b"\0")
    for f in (src, *deps):
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


def _compile(cc: str, src: pathlib.Path, obj: pathlib.Path, flags: list[str]) -> None:
    from fmu_build.package.build import _compile as compile_one  # the linux build's, same rules

    compile_one(cc, src, obj, flags, tool="cross-compiler")


def compile_dll(gen_dir: pathlib.Path, obj_dir: pathlib.Path, generated: list[str],
                out_dll: pathlib.Path, jobs: int | None = None) -> float:
    """Cross-compile generated + runtime C into ``out_dll``; returns the seconds it took.

    Objects are compiled in parallel (``jobs`` threads, default all cores, largest first) and
    cached in ``obj_dir``; the DLL is then checked (:func:`check_dll`).
    """
    from fmu_build.package.build import (
        C_DIR,
        LARGE_SOURCE,
        RUNTIME_HEADERS,
        RUNTIME_SOURCES,
        fmi_headers_dir,
    )

    t0 = time.perf_counter()
    cc = ensure_toolchain()
    inc = ["-I", str(gen_dir), "-I", str(C_DIR), "-I", str(fmi_headers_dir())]
    runtime_deps = [gen_dir / "ffb_fmu_config.h", gen_dir / "ffb_model_info.h",
                    *(C_DIR / h for h in RUNTIME_HEADERS)]
    obj_dir.mkdir(parents=True, exist_ok=True)
    tasks: list[tuple[pathlib.Path, pathlib.Path, list[str], str]] = []
    for name in generated:
        src = gen_dir / name
        opt = "-O1" if src.stat().st_size > LARGE_SOURCE else "-O2"
        flags = [*CFLAGS_GENERATED, opt, *inc]
        tasks.append((src, obj_dir / (name[:-2] + ".o"), flags, _key(cc, src, flags, [])))
    for name in RUNTIME_SOURCES:
        src = C_DIR / name
        flags = [*CFLAGS_RUNTIME, *inc]
        tasks.append((src, obj_dir / (name[:-2] + ".o"), flags,
                      _key(cc, src, flags, runtime_deps)))
    todo = [t for t in tasks
            if not (t[1].exists() and t[1].with_suffix(".stamp").exists()
                    and t[1].with_suffix(".stamp").read_text() == t[3])]
    todo.sort(key=lambda t: -t[0].stat().st_size)
    _log(f"cross-compiling {len(todo)} of {len(tasks)} C files ({len(tasks) - len(todo)} cached)")
    with concurrent.futures.ThreadPoolExecutor(max_workers=jobs or os.cpu_count() or 2) as ex:
        futs = {ex.submit(_compile, cc, src, obj, flags): (src, obj, key)
                for src, obj, flags, key in todo}
        for f in concurrent.futures.as_completed(futs):
            src, obj, key = futs[f]
            f.result()
            obj.with_suffix(".stamp").write_text(key)
    out_dll.parent.mkdir(parents=True, exist_ok=True)
    cmd = [cc, *LDFLAGS, "-o", str(out_dll), *(str(t[1]) for t in tasks), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise _error(f"linking {out_dll.name} failed:\n{' '.join(cmd)}\n{res.stderr}")
    exports = check_dll(out_dll)
    dt = time.perf_counter() - t0
    _log(f"linked {out_dll.name} ({out_dll.stat().st_size / 1e6:.1f} MB, {len(exports)} exported "
         f"fmi2 functions, imports {', '.join(pe_imports(out_dll))}) in {dt:.1f} s")
    return dt


def start_dll(gen_dir: pathlib.Path, obj_dir: pathlib.Path, generated: list[str],
              out_dll: pathlib.Path) -> concurrent.futures.Future[float]:
    """:func:`compile_dll` in a background thread, so that a fresh cross-compile overlaps the
    linux64 compile (both start with their largest file; on two cores the pair of generated
    Jacobians is the critical path either way). ``result()`` returns the seconds or raises.

    The toolchain is checked (and installed) first, in the calling thread, so that apt-get
    output is not interleaved with the compiler's.
    """
    ensure_toolchain()
    ex = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="win64")
    fut = ex.submit(compile_dll, gen_dir, obj_dir, generated, out_dll)
    ex.shutdown(wait=False)
    return fut


def _objdump(dll: pathlib.Path) -> str:
    objdump = shutil.which(MINGW_OBJDUMP)
    if objdump is None:
        raise _error(f"{MINGW_OBJDUMP} not found: install mingw-w64")
    return subprocess.run([objdump, "-p", str(dll)], capture_output=True, text=True,
                          check=True).stdout


def pe_exports(dll: pathlib.Path) -> list[str]:
    """Names in the export table of a PE DLL (``objdump -p``, "[Ordinal/Name Pointer] Table")."""
    text = _objdump(dll)
    m = re.search(r"\[Ordinal/Name Pointer\] Table.*?\n(.*?)(?:\n\s*\n|\Z)", text, re.S)
    if m is None:
        return []
    names = []
    for line in m.group(1).splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith("["):
            names.append(parts[-1])
    return names


def pe_imports(dll: pathlib.Path) -> list[str]:
    """DLLs a PE file imports from (``DLL Name:`` lines of ``objdump -p``)."""
    return re.findall(r"DLL Name:\s*(\S+)", _objdump(dll))


def check_dll(dll: pathlib.Path) -> list[str]:
    """Check a linked FMU DLL: exports only ``fmi2*``, imports only system DLLs.

    Returns the exported names; raises BuildError otherwise.
    """
    exports = pe_exports(dll)
    if not exports or not any(e == "fmi2DoStep" for e in exports):
        raise _error(f"{dll.name}: no fmi2 functions in the export table")
    bad = [e for e in exports if not e.startswith("fmi2")]
    if bad:
        raise _error(f"{dll.name} exports non-FMI symbols: {', '.join(bad[:10])}")
    foreign = [d for d in pe_imports(dll) if d.lower() not in SYSTEM_DLLS]
    if foreign:
        raise _error(f"{dll.name} depends on non-system DLLs: {', '.join(foreign)} "
                     "(the runtime must be linked statically)")
    return exports
