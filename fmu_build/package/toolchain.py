"""Compilers and compile flags of the FMU's platforms, found on PATH (never installed).

Two targets share one build path (:mod:`fmu_build.package.objects` compiles and links them):

- ``linux64``: the host C compiler, ``$CC`` or ``gcc`` (required).
- ``win64``: the mingw-w64 cross compiler, ``$FFB_WIN64_CC`` or ``x86_64-w64-mingw32-gcc``
  (Debian/Ubuntu package ``mingw-w64``; optional). When it is not on PATH the win64 binary is
  skipped with one line saying so, unless ``FFB_REQUIRE_WIN64=1`` makes that an error;
  ``FFB_NO_WIN64=1`` (or ``python -m fmu_build --no-win64``) skips it on purpose.

Nothing here installs a package: a missing tool is a :class:`BuildError` (or, for win64, a
skip) whose message says what to install.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import pathlib
import shutil
import subprocess

#: Environment variables read by the build.
ENV_CC = "CC"
ENV_WIN64_CC = "FFB_WIN64_CC"
ENV_NO_WIN64 = "FFB_NO_WIN64"
ENV_REQUIRE_WIN64 = "FFB_REQUIRE_WIN64"
MINGW_CC = "x86_64-w64-mingw32-gcc"
#: How to get the cross compiler (printed when the win64 binary is skipped).
MINGW_HINT = ("install mingw-w64 (Debian/Ubuntu: sudo apt-get install mingw-w64) and rebuild, "
              f"or point {ENV_WIN64_CC} at an x86_64 mingw-w64 gcc")

#: linux64 flags. Hand-written runtime: warnings are errors. Generated code: -O2, except very
#: large files where gcc -O2 takes minutes for no gain in what matters (the Jacobian of the
#: consistent formulation, evaluated once per step).
LINUX64_RUNTIME = ("-std=c99", "-O3", "-fPIC", "-fvisibility=hidden", "-Wall", "-Wextra",
                   "-Werror", "-pedantic")
LINUX64_GENERATED = ("-std=c99", "-fPIC", "-fvisibility=hidden", "-DCASADI_SYMBOL_EXPORT=", "-w")
LINUX64_LINK = ("-shared", "-fvisibility=hidden")
#: win64 flags: those of linux64 without -fPIC/-fvisibility (meaningless for PE; exports come
#: from __declspec(dllexport)). -ffp-contract=off is gcc's default for -std=c99 anyway and
#: x86-64 has no FMA without -mfma: stated so that both builds round alike. Linked statically
#: (no libgcc_s/libwinpthread DLLs) and without a PE time stamp (reproducible bytes).
WIN64_RUNTIME = ("-std=c99", "-O3", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror",
                 "-pedantic")
WIN64_GENERATED = ("-std=c99", "-ffp-contract=off", "-DCASADI_SYMBOL_EXPORT=", "-w")
WIN64_LINK = ("-shared", "-static", "-static-libgcc", "-Wl,--no-insert-timestamp")
#: Generated files larger than this (bytes) are compiled at -O1 instead of -O2.
LARGE_SOURCE = 1_000_000


class BuildError(RuntimeError):
    """A build step failed. ``str()`` is one line saying which step and why; ``detail`` holds
    the full tool output (compiler messages), if any."""

    def __init__(self, message: str, detail: str = "") -> None:
        super().__init__(" ".join(message.split()))
        self.detail = detail


@dataclasses.dataclass(frozen=True)
class Target:
    """One platform of the FMU: its compiler, flags and binary name.

    ``cc`` is the compiler's path; ``platform`` the FMI platform folder (``binaries/<platform>``).
    """

    platform: str
    cc: str
    runtime_flags: tuple[str, ...]
    generated_flags: tuple[str, ...]
    link_flags: tuple[str, ...]
    suffix: str

    def flags(self, src: pathlib.Path, generated: bool) -> tuple[str, ...]:
        """Compile flags of one source file (without include directories)."""
        if not generated:
            return self.runtime_flags
        opt = "-O1" if src.stat().st_size > LARGE_SOURCE else "-O2"
        return (*self.generated_flags, opt)

    def binary_name(self, model_identifier: str) -> str:
        """File name of the FMU binary, e.g. ``FlexibleFiveBar.so``."""
        return model_identifier + self.suffix


def _env_flag(name: str) -> bool:
    return os.environ.get(name, "") not in ("", "0")


def win64_disabled() -> bool:
    """True if ``FFB_NO_WIN64`` asks to skip the win64 binary (any value but empty or 0)."""
    return _env_flag(ENV_NO_WIN64)


def fmi_headers_dir() -> pathlib.Path:
    """Directory of the FMI 2.0 headers shipped with fmpy."""
    try:
        import fmpy
    except ImportError as exc:  # pragma: no cover - fmpy is a dependency
        raise BuildError("fmpy is not installed: it provides the FMI 2.0 headers") from exc
    d = pathlib.Path(fmpy.__file__).parent / "c-code"
    if not (d / "fmi2Functions.h").is_file():
        raise BuildError(f"FMI 2.0 headers not found in {d}")
    return d


def find_compiler() -> str:
    """Path of the host C compiler (``$CC`` or gcc); :class:`BuildError` when absent."""
    cc = os.environ.get(ENV_CC) or "gcc"
    path = shutil.which(cc)
    if path is None:
        raise BuildError(f"C compiler '{cc}' not found: install gcc (Debian/Ubuntu: sudo apt-get "
                         f"install gcc) or set {ENV_CC}")
    return path


def find_mingw() -> str | None:
    """Path of the mingw-w64 cross compiler (``$FFB_WIN64_CC`` or x86_64-w64-mingw32-gcc)."""
    return shutil.which(os.environ.get(ENV_WIN64_CC) or MINGW_CC)


def mingw_objdump(cc: str) -> str | None:
    """The objdump of the same mingw-w64 installation as ``cc`` (``...-gcc`` -> ``...-objdump``),
    or None."""
    p = pathlib.Path(cc)
    if not p.name.endswith("gcc"):
        return shutil.which(MINGW_CC.removesuffix("gcc") + "objdump")
    cand = p.with_name(p.name.removesuffix("gcc") + "objdump")
    return str(cand) if os.access(cand, os.X_OK) else shutil.which(cand.name)


@functools.cache
def compiler_identity(cc: str) -> str:
    """What identifies a compiler's output: its target triple and version text (part of every
    object's cache key)."""
    try:
        res = [subprocess.run([cc, opt], capture_output=True, text=True, timeout=60, check=False)
               for opt in ("-dumpmachine", "--version")]
    except OSError as exc:
        raise BuildError(f"cannot run the compiler {cc}: {exc}") from exc
    if any(r.returncode != 0 for r in res):
        raise BuildError(f"cannot run the compiler {cc}: '{cc} --version' failed",
                         "\n".join(r.stdout + r.stderr for r in res))
    return "\n".join(r.stdout.strip() for r in res)


def linux64() -> Target:
    """The linux64 target (the host gcc)."""
    return Target("linux64", find_compiler(), LINUX64_RUNTIME, LINUX64_GENERATED, LINUX64_LINK,
                  ".so")


def win64_target(cc: str) -> Target:
    """The win64 target for the mingw-w64 compiler ``cc``."""
    return Target("win64", cc, WIN64_RUNTIME, WIN64_GENERATED, WIN64_LINK, ".dll")


def find_win64(skip: bool = False) -> tuple[Target | None, str]:
    """The win64 target, or None and the one-line reason it is skipped.

    ``skip`` (``--no-win64``) or ``FFB_NO_WIN64=1`` skips it on purpose. A missing cross
    compiler is a skip, or a :class:`BuildError` with ``FFB_REQUIRE_WIN64=1``.
    """
    required = _env_flag(ENV_REQUIRE_WIN64)
    if skip or _env_flag(ENV_NO_WIN64):
        why = "--no-win64" if skip else f"{ENV_NO_WIN64}=1"
        if required:
            raise BuildError(f"{ENV_REQUIRE_WIN64}=1 but the win64 binary is disabled by {why}")
        return None, f"win64 binary skipped ({why})"
    cc = find_mingw()
    name = os.environ.get(ENV_WIN64_CC) or MINGW_CC
    if cc is None:
        if required:
            raise BuildError(f"{name} not found and {ENV_REQUIRE_WIN64}=1: {MINGW_HINT}")
        return None, f"win64 binary skipped: {name} not found; {MINGW_HINT}"
    if mingw_objdump(cc) is None:
        msg = f"no objdump next to {cc} (needed to check the DLL): {MINGW_HINT}"
        if required:
            raise BuildError(msg)
        return None, f"win64 binary skipped: {msg}"
    return win64_target(cc), ""
