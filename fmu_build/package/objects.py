"""The one compile cache of the FMU build, and the link.

Every object file is stored under a key that covers everything its bytes depend on: the
target platform, the compiler (target triple and version text), the flags, the source file's
name and bytes, and the name and bytes of every header it includes with ``#include "..."``,
followed recursively. Objects live in ``<cache>/<key[:2]>/<key>.o``; linux64 and win64, every
mesh and every build directory use the same store, so switching back and forth recompiles
nothing, and a change recompiles exactly the files that see it (a runtime header: the runtime
files that include it; the GUID in ``ffb_fmu_config.h``: only ``fmi2_ffb.c``).

Compilers run in the source's directory on its bare file name, so no absolute path reaches an
object file: the same sources give byte-identical objects wherever they are compiled.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import hashlib
import os
import pathlib
import re
import shutil
import subprocess
import threading
from collections.abc import Callable

from fmu_build.package.toolchain import BuildError, Target, compiler_identity

_INCLUDE = re.compile(rb'^[ \t]*#[ \t]*include[ \t]*"([^"]+)"', re.M)


@dataclasses.dataclass(frozen=True)
class Source:
    """A C file to compile; ``generated`` selects the generated-code flags."""

    path: pathlib.Path
    generated: bool


@dataclasses.dataclass(frozen=True)
class CompileResult:
    """Objects by (platform, source path), and how many were compiled (the rest were cached)."""

    objects: dict[tuple[str, pathlib.Path], pathlib.Path]
    compiled: int
    cached: int


def header_dependencies(src: pathlib.Path, include_dirs: list[pathlib.Path]) -> list[pathlib.Path]:
    """Headers ``src`` includes with ``#include "..."``, recursively, in first-seen order.

    Each name is resolved as the compiler does: the including file's directory first, then
    ``include_dirs`` in order. Names not found there (none in this project) are left out; the
    compiler then fails on them anyway.
    """
    seen: dict[pathlib.Path, None] = {}
    stack = [src]
    while stack:
        f = stack.pop()
        for m in _INCLUDE.finditer(f.read_bytes()):
            name = m.group(1).decode()
            for d in (f.parent, *include_dirs):
                cand = (d / name).resolve()
                if cand.is_file():
                    if cand not in seen:
                        seen[cand] = None
                        stack.append(cand)
                    break
    return list(seen)


def object_key(target: Target, src: Source, include_dirs: list[pathlib.Path]) -> str:
    """Cache key of the object of ``src`` for ``target`` (hex SHA-256); independent of where
    the files are, dependent on everything the object's bytes depend on."""
    h = hashlib.sha256()

    def put(b: bytes) -> None:
        h.update(len(b).to_bytes(8, "little") + b)

    put(target.platform.encode())
    put(compiler_identity(target.cc).encode())
    put("\0".join(target.flags(src.path, src.generated)).encode())
    for f in (src.path, *header_dependencies(src.path, include_dirs)):
        put(f.name.encode())
        put(f.read_bytes())
    return h.hexdigest()


def _first_line(text: str) -> str:
    lines = [ln for ln in text.splitlines() if ln.strip()]
    for ln in lines:
        if "error" in ln or "warning" in ln:
            return ln.strip()
    return lines[0].strip() if lines else "(no compiler output)"


def _compile_one(target: Target, src: Source, include_dirs: list[pathlib.Path],
                 obj: pathlib.Path) -> None:
    """Compile into ``obj`` atomically (temporary name, then rename); a failure or any warning
    is a :class:`BuildError`."""
    obj.parent.mkdir(parents=True, exist_ok=True)
    tmp = obj.with_name(f".{obj.stem}.{os.getpid()}.{threading.get_ident()}.tmp")
    inc = [a for d in include_dirs for a in ("-I", str(d))]
    cmd = [target.cc, *target.flags(src.path, src.generated), *inc, "-c", src.path.name,
           "-o", str(tmp)]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, check=False,
                             cwd=src.path.parent)
    except OSError as exc:
        raise BuildError(f"cannot run the {target.platform} compiler {target.cc}: {exc}") from exc
    detail = f"$ (cd {src.path.parent} && {' '.join(cmd)})\n{res.stdout}{res.stderr}"
    if res.returncode != 0:
        tmp.unlink(missing_ok=True)
        raise BuildError(f"compiling {src.path.name} for {target.platform} failed: "
                         f"{_first_line(res.stderr)}", detail)
    if res.stderr.strip():
        tmp.unlink(missing_ok=True)
        raise BuildError(f"{target.platform} compiler warnings in {src.path.name}: "
                         f"{_first_line(res.stderr)}", detail)
    os.replace(tmp, obj)


def compile_objects(jobs: list[tuple[Target, Source]], include_dirs: list[pathlib.Path],
                    cache_dir: pathlib.Path, workers: int | None = None,
                    log: Callable[[str], None] | None = None) -> CompileResult:
    """Compile what the cache lacks, in parallel (``workers`` threads, default all cores,
    largest source first), for every (target, source) pair; return all objects."""
    keyed = [(t, s, cache_dir / k[:2] / f"{k}.o")
             for t, s in jobs for k in (object_key(t, s, include_dirs),)]
    todo = [j for j in keyed if not j[2].is_file()]
    todo.sort(key=lambda j: -j[1].path.stat().st_size)
    if log is not None:
        log(f"compiling {len(todo)} of {len(keyed)} C files ({len(keyed) - len(todo)} cached)")
    with concurrent.futures.ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 2) as ex:
        futs = {ex.submit(_compile_one, t, s, include_dirs, obj): (t, s) for t, s, obj in todo}
        try:
            for f in concurrent.futures.as_completed(futs):
                f.result()
                if log is not None:
                    t, s = futs[f]
                    log(f"  compiled {s.path.name} ({t.platform})")
        except BaseException:
            for f in futs:
                f.cancel()
            raise
    return CompileResult({(t.platform, s.path): obj for t, s, obj in keyed}, len(todo),
                         len(keyed) - len(todo))


def link(target: Target, objects: list[pathlib.Path], out: pathlib.Path) -> None:
    """Link ``objects`` (in this order, absolute paths) into the shared library ``out``,
    atomically: in a private directory under the final name (a DLL records its own name in its
    export table), then renamed into place."""
    tmp_dir = out.parent / f".link-{os.getpid()}-{threading.get_ident()}"
    tmp_dir.mkdir(parents=True, exist_ok=True)
    tmp = tmp_dir / out.name
    # run in tmp_dir on the bare name: mingw's ld derives the DLL's image base from the
    # output name as given
    cmd = [target.cc, *target.link_flags, "-o", out.name, *map(str, objects), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=tmp_dir)
    if res.returncode != 0:
        shutil.rmtree(tmp_dir, ignore_errors=True)
        raise BuildError(f"linking {out.name} for {target.platform} failed: "
                         f"{_first_line(res.stderr)}", f"$ {' '.join(cmd)}\n{res.stderr}")
    os.replace(tmp, out)
    tmp_dir.rmdir()
