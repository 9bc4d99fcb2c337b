"""The FMU's Windows binary ``binaries/win64/<id>.dll``: checks of the linked DLL, and wine.

The DLL is compiled and linked by the same build path as the linux64 binary
(:mod:`fmu_build.package.objects`, flags in :mod:`fmu_build.package.toolchain`) with the
mingw-w64 cross compiler ``x86_64-w64-mingw32-gcc`` (Debian/Ubuntu package ``mingw-w64``,
optional: without it the build skips the DLL and says so). It is linked statically against
libgcc and the mingw runtime (``-static``), so it imports only Windows system DLLs
(KERNEL32.dll and msvcrt.dll), and exports only the ``fmi2*`` functions (``FMI2_Export`` is
``__declspec(dllexport)`` on Windows, and with explicit exports GNU ld exports nothing else);
:func:`check_dll` verifies both with ``x86_64-w64-mingw32-objdump -p``.

wine (Debian/Ubuntu packages ``wine64``, ``wine``) is not needed by the build; the tests
(``tests/test_fmu_win64.py``) run the DLL under it when it is installed (:func:`find_wine`).
"""

from __future__ import annotations

import os
import pathlib
import re
import shutil
import subprocess

from fmu_build.package.toolchain import MINGW_CC, BuildError, find_mingw, mingw_objdump

MINGW_OBJDUMP = MINGW_CC.removesuffix("gcc") + "objdump"
#: The 64-bit loader itself, used when no ``wine`` is on PATH.
WINE64_LOADER = pathlib.Path("/usr/lib/wine/wine64")
#: DLLs present on every Windows installation; the FMU may import from these only.
SYSTEM_DLLS = frozenset({"kernel32.dll", "msvcrt.dll"})


def find_wine() -> str | None:
    """Path of the wine loader (``wine``, or ``wine64`` where only that is installed)."""
    found = shutil.which("wine") or shutil.which("wine64")
    if found is None and os.access(WINE64_LOADER, os.X_OK):
        found = str(WINE64_LOADER)
    return found


def _objdump(dll: pathlib.Path) -> str:
    cc = find_mingw()
    objdump = mingw_objdump(cc) if cc else shutil.which(MINGW_OBJDUMP)
    if objdump is None:
        raise BuildError(f"{MINGW_OBJDUMP} not found: install mingw-w64")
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
        raise BuildError(f"{dll.name}: no fmi2 functions in the export table")
    bad = [e for e in exports if not e.startswith("fmi2")]
    if bad:
        raise BuildError(f"{dll.name} exports non-FMI symbols: {', '.join(bad[:10])}")
    foreign = [d for d in pe_imports(dll) if d.lower() not in SYSTEM_DLLS]
    if foreign:
        raise BuildError(f"{dll.name} depends on non-system DLLs: {', '.join(foreign)} "
                     "(the runtime must be linked statically)")
    return exports
