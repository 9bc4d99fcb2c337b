"""Build the FlexibleFiveBar FMI 2.0 co-simulation FMU.

Usage: ``python -m fmu_build [--elements 1,2,2,1] [--out dist] [--no-win64]``

Steps: generate the model's C code from the symbolic definition
(``fmu_build.generate.c_code``), write ``modelDescription.xml`` and ``ffb_fmu_config.h``,
compile the generated and the hand-written C (``fmu_build/runtime``) for every available
platform (linux64 with gcc; win64 with the mingw-w64 cross compiler when it is on PATH,
:mod:`fmu_build.package.toolchain`) through one compile cache (:mod:`fmu_build.package.objects`),
link and check ``binaries/<platform>/<id>.so|.dll``, copy the sources (so that other platforms
can compile the FMU from ``sources/``), add a documentation page and zip everything
reproducibly into ``<out>/<id>.fmu``: the same sources give the same bytes (no wall-clock date;
see :func:`source_date_epoch`). The FMI 2.0 headers are taken from the installed fmpy package.
Nothing is installed: a missing tool is an error (gcc) or a skip (mingw-w64) that says what to
install. Environment: ``CC``, ``FFB_WIN64_CC``, ``FFB_NO_WIN64``, ``FFB_REQUIRE_WIN64``,
``SOURCE_DATE_EPOCH``.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import pathlib
import shutil
import subprocess
import sys
import time
import uuid
import zipfile
from typing import Any

from fmu_build import interface as fv
from fmu_build.generate import fmu_tables
from fmu_build.generate.model_description import documentation_html, model_description
from fmu_build.package import toolchain, win64
from fmu_build.package.inputs import DATE_INPUTS
from fmu_build.package.objects import Source, compile_objects, link
from fmu_build.package.toolchain import (  # noqa: F401  (re-exported: the build's public API)
    BuildError,
    Target,
    find_compiler,
    fmi_headers_dir,
)

ROOT = pathlib.Path(__file__).resolve().parents[2]
PKG_DIR = pathlib.Path(__file__).resolve().parents[1]
C_DIR = PKG_DIR / "runtime"
HARNESS_DIR = PKG_DIR / "harness"
#: Hand-written runtime sources (compiled with warnings as errors).
#: Generic FMI 2.0 glue (fmi2_glue, fmu_state, fmu_log, fmu_variables), this model behind it
#: (ffb_fmu_model), the integrator, linear algebra and the access to the generated functions.
RUNTIME_SOURCES = ("fmi2_glue.c", "fmu_state.c", "fmu_log.c", "fmu_variables.c",
                   "ffb_fmu_model.c", "ffb_integrator.c", "ffb_linalg.c", "ffb_model_glue.c")
RUNTIME_HEADERS = ("fmu_glue.h", "fmu_model.h", "fmu_variables.h", "ffb_fmu_model.h",
                   "ffb_integrator.h", "ffb_linalg.h", "ffb_model_glue.h")
#: The compile cache every build uses unless told otherwise.
DEFAULT_CACHE = ROOT / "build" / "cache"
#: Unix permissions of every file in the FMU archive.
ZIP_MODE = 0o644
#: The earliest time a zip entry can hold (1980-01-01T00:00:00Z).
ZIP_EPOCH_MIN = 315532800


def _log(msg: str) -> None:
    print(f"[fmu_build] {msg}", flush=True)


def source_date_epoch() -> tuple[int, str]:
    """The FMU's date (seconds since 1970, UTC) and where it comes from.

    ``SOURCE_DATE_EPOCH`` when set (the reproducible-builds convention); otherwise the commit
    time of the last git commit that changed :data:`DATE_INPUTS`; without git, the newest
    modification time among those files. Never the wall clock: the same sources give the
    same FMU, byte for byte.
    """
    env = os.environ.get("SOURCE_DATE_EPOCH", "").strip()
    if env:
        if not env.isdigit():
            raise BuildError(f"SOURCE_DATE_EPOCH={env!r} is not a number of seconds since "
                             "1970-01-01 (a non-negative integer)")
        return int(env), "SOURCE_DATE_EPOCH"
    git = shutil.which("git")
    if git is not None:
        try:
            res = subprocess.run([git, "log", "-1", "--format=%ct", "--", *DATE_INPUTS],
                                 cwd=ROOT, capture_output=True, text=True, timeout=60,
                                 check=False)
            if res.returncode == 0 and res.stdout.strip().isdigit():
                return int(res.stdout.strip()), "last commit of the build inputs"
        except (OSError, subprocess.TimeoutExpired):
            pass
    newest = 0.0
    for name in DATE_INPUTS:
        p = ROOT / name
        files = [p] if p.is_file() else [f for f in p.rglob("*") if f.is_file()
                                         and "__pycache__" not in f.parts]
        newest = max([newest, *(f.stat().st_mtime for f in files)])
    return int(newest), "newest build input file"


def iso_date(epoch: int) -> str:
    """``YYYY-MM-DDThh:mm:ssZ`` (the form of generationDateAndTime)."""
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(epoch))


def _guid(files: list[pathlib.Path], variables: list[fv.Variable]) -> str:
    h = hashlib.sha256()
    for f in sorted(files, key=lambda p: p.name):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    for v in variables:
        h.update(repr((v.name, v.vr, v.type, v.causality, v.variability, v.start)).encode())
    return "{" + str(uuid.UUID(bytes=h.digest()[:16])) + "}"


def exported_symbols(so: pathlib.Path) -> list[str]:
    """Dynamic symbols defined by a shared library (via nm)."""
    nm = shutil.which("nm")
    if nm is None:
        return []
    res = subprocess.run([nm, "-D", "--defined-only", str(so)], capture_output=True, text=True,
                         check=True)
    syms = []
    for line in res.stdout.splitlines():
        parts = line.split()
        if len(parts) >= 3 and parts[1] in "TtDdBbRrVvWw":
            syms.append(parts[2])
    return syms


def generate_sources(elements: tuple[int, int, int, int], build_dir: pathlib.Path
                     ) -> tuple[dict[str, Any], pathlib.Path, list[fv.Variable], str]:
    """Run the model code generator and write the FMU config header.

    Returns (model info, generated-sources directory, variables, GUID).
    """
    from fmu_build.generate import c_code as codegen

    name = codegen.model_name(elements)
    gen_dir = build_dir / "gen" / name
    if gen_dir.exists():
        shutil.rmtree(gen_dir)
    info = codegen.generate(gen_dir, elements)
    variables = fv.variables(info)
    # the C tables from the interface table: value references, enumerations, variable table
    tables = fmu_tables.write_tables(gen_dir, variables, C_DIR)
    # the generated C the FMU compiles: the model functions and the variable table
    info["sources"] = [*info["sources"], *fmu_tables.TABLE_SOURCES]
    files = [gen_dir / s for s in info["sources"]] + [gen_dir / "ffb_model_info.h", *tables]
    files += [C_DIR / s for s in (*RUNTIME_SOURCES, *RUNTIME_HEADERS)]
    guid = _guid(files, variables)
    fmu_tables.write_config(gen_dir, info["model_name"], guid)
    return info, gen_dir, variables, guid


def zip_date_time(epoch: int) -> tuple[int, int, int, int, int, int]:
    """The zip entry time of ``epoch``: (year, month, day, hour, minute, even second), UTC."""
    t = time.gmtime(max(epoch, ZIP_EPOCH_MIN))
    return (t.tm_year, t.tm_mon, t.tm_mday, t.tm_hour, t.tm_min, t.tm_sec - t.tm_sec % 2)


def write_fmu_archive(stage: pathlib.Path, fmu: pathlib.Path, epoch: int) -> None:
    """Zip ``stage`` into ``fmu`` reproducibly: entries sorted by name, every entry dated
    ``epoch`` (clamped to the zip format's 1980 minimum, rounded down to its 2 s resolution),
    mode 0644, deflate level 9; written to a temporary name and renamed into place."""
    stamp = zip_date_time(epoch)
    files = sorted((f.relative_to(stage).as_posix(), f) for f in stage.rglob("*") if f.is_file())
    tmp = fmu.with_name(f".{fmu.name}.{os.getpid()}.tmp")
    try:
        with zipfile.ZipFile(tmp, "w") as z:
            for name, f in files:
                zi = zipfile.ZipInfo(name, date_time=stamp)
                zi.compress_type = zipfile.ZIP_DEFLATED
                zi.create_system = 3  # Unix: external_attr holds the mode
                zi.external_attr = (0o100000 | ZIP_MODE) << 16
                z.writestr(zi, f.read_bytes(), compresslevel=9)
        os.replace(tmp, fmu)
    finally:
        tmp.unlink(missing_ok=True)


def linked_objects(model: str, platform: str = "linux64",
                   build_dir: pathlib.Path = ROOT / "build") -> list[pathlib.Path]:
    """The object files the last build of ``model`` linked into its ``platform`` binary, in
    link order (for C masters linked with the FMU's code, e.g. ``fmu_build.bench``)."""
    manifest = build_dir / "obj" / f"{model}.{platform}.objects"
    if not manifest.is_file():
        return []
    return [pathlib.Path(p) for p in manifest.read_text().splitlines() if p]


def _check_binary(target: Target, lib: pathlib.Path) -> str:
    """Check what a linked binary exports (and, for win64, imports); a one-line summary."""
    if target.platform == "win64":
        exports = win64.check_dll(lib)
        return (f"{len(exports)} exported fmi2 functions, imports "
                f"{', '.join(win64.pe_imports(lib))}")
    if shutil.which("nm") is None:
        raise BuildError("nm not found: install binutils (it comes with gcc)")
    syms = exported_symbols(lib)
    bad = [s for s in syms if not s.startswith("fmi2")]
    if bad:
        raise BuildError(f"{lib.name} exports non-FMI symbols: {', '.join(bad[:10])}")
    return f"{len(syms)} exported fmi2 symbols"


@dataclasses.dataclass(frozen=True)
class BuildResult:
    """What a build produced: the FMU, its platforms, and the compile cache's work."""

    fmu: pathlib.Path
    platforms: tuple[str, ...]
    compiled: int
    cached: int
    win64_skipped: str
    date: str


def build(elements: tuple[int, int, int, int] = (1, 2, 2, 1),
          out_dir: pathlib.Path = ROOT / "dist",
          build_dir: pathlib.Path = ROOT / "build",
          cache_dir: pathlib.Path | None = None, no_win64: bool = False) -> pathlib.Path:
    """Build the FMU; return the path of the .fmu file (see :func:`build_fmu`)."""
    return build_fmu(elements, out_dir, build_dir, cache_dir, no_win64).fmu


def build_fmu(elements: tuple[int, int, int, int] = (1, 2, 2, 1),
              out_dir: pathlib.Path = ROOT / "dist",
              build_dir: pathlib.Path = ROOT / "build",
              cache_dir: pathlib.Path | None = None, no_win64: bool = False) -> BuildResult:
    """Build the FMU for linux64, and win64 when the mingw-w64 cross compiler is on PATH.

    Objects go to the compile cache ``cache_dir`` (default ``build/cache`` of the repository,
    whatever ``build_dir``: one store for every build). Concurrent
    builds (e.g. pytest-xdist workers) are serialized with a lock file in ``build_dir``; the
    second one then finds every object cached.
    """
    import fcntl

    # absolute: the compilers and the linker run in other directories
    out_dir, build_dir = out_dir.resolve(), build_dir.resolve()
    cache_dir = (cache_dir or DEFAULT_CACHE).resolve()
    for d, what in ((out_dir, "output"), (build_dir, "build")):
        if d.exists() and not d.is_dir():
            raise BuildError(f"{what} directory {d} exists and is not a directory")
    build_dir.mkdir(parents=True, exist_ok=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    if not os.access(out_dir, os.W_OK):
        raise BuildError(f"output directory {out_dir} is not writable")
    with open(build_dir / ".fmu_build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            return _build_locked(elements, out_dir, build_dir, cache_dir, no_win64)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _build_locked(elements: tuple[int, int, int, int], out_dir: pathlib.Path,
                  build_dir: pathlib.Path, cache_dir: pathlib.Path,
                  no_win64: bool) -> BuildResult:
    t0 = time.perf_counter()
    targets = [toolchain.linux64()]
    win, skipped = toolchain.find_win64(skip=no_win64)
    if win is not None:
        targets.append(win)
    fmi = fmi_headers_dir()
    epoch, origin = source_date_epoch()
    date = iso_date(epoch)
    _log(f"generating model code for mesh {','.join(map(str, elements))}")
    info, gen_dir, variables, guid = generate_sources(elements, build_dir)
    mid = info["model_name"]
    _log(f"{mid}: {info['n_u']} elastic DOFs, {info['n_x']} states, GUID {guid}, date {date} "
         f"({origin}) ({time.perf_counter() - t0:.1f} s)")
    gen_c = list(info["sources"])
    sources = ([Source(gen_dir / n, generated=True) for n in gen_c]
               + [Source(C_DIR / n, generated=False) for n in RUNTIME_SOURCES])
    compiled = compile_objects([(t, s) for t in targets for s in sources],
                               [gen_dir, C_DIR, fmi], cache_dir, log=_log)
    stage = build_dir / "fmu" / mid
    if stage.exists():
        shutil.rmtree(stage)
    for t in targets:
        lib = stage / "binaries" / t.platform / t.binary_name(mid)
        objs = [compiled.objects[(t.platform, s.path)] for s in sources]
        link(t, objs, lib)
        summary = _check_binary(t, lib)
        manifest = build_dir / "obj" / f"{mid}.{t.platform}.objects"
        manifest.parent.mkdir(parents=True, exist_ok=True)
        manifest.with_suffix(".tmp").write_text("".join(f"{o}\n" for o in objs))
        manifest.with_suffix(".tmp").replace(manifest)
        _log(f"linked {lib.relative_to(build_dir)} ({lib.stat().st_size / 1e6:.1f} MB, "
             f"{summary})")
    if skipped:
        print(f"[fmu_build] note: {skipped}", file=sys.stderr, flush=True)
    # sources/
    src_dir = stage / "sources"
    src_dir.mkdir(parents=True)
    headers = sorted(p.name for p in gen_dir.glob("*.h"))
    for n in gen_c + headers:
        shutil.copyfile(gen_dir / n, src_dir / n)
    for n in (*RUNTIME_SOURCES, *RUNTIME_HEADERS):
        shutil.copyfile(C_DIR / n, src_dir / n)
    source_list = list(RUNTIME_SOURCES) + gen_c
    (stage / "modelDescription.xml").write_text(
        model_description(info, variables, guid, source_list, date))
    (stage / "documentation").mkdir()
    (stage / "documentation" / "index.html").write_text(documentation_html(info, variables))
    (stage / "documentation" / "model_info.json").write_text(json.dumps(info, indent=2))
    fmu = out_dir / f"{mid}.fmu"
    write_fmu_archive(stage, fmu, epoch)
    platforms = tuple(t.platform for t in targets)
    _log(f"wrote {fmu} ({fmu.stat().st_size / 1e6:.1f} MB, {' + '.join(platforms)}) in "
         f"{time.perf_counter() - t0:.1f} s")
    return BuildResult(fmu, platforms, compiled.compiled, compiled.cached, skipped, date)


def main(argv: list[str] | None = None) -> int:
    """Command line entry point: 0 on success; a failure is one line ``error: ...`` on stderr
    and exit code 1 (2 for a bad argument)."""
    ap = argparse.ArgumentParser(prog="python -m fmu_build", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--elements", default="1,2,2,1",
                    help="elements per link n1,n2,n3,n4 (default 1,2,2,1)")
    ap.add_argument("--out", type=pathlib.Path, default=ROOT / "dist",
                    help="output directory of the .fmu (default dist/)")
    ap.add_argument("--build-dir", type=pathlib.Path, default=ROOT / "build",
                    help="directory for generated code and objects (default build/)")
    ap.add_argument("--cache-dir", type=pathlib.Path, default=None,
                    help="compile cache shared by all builds (default build/cache)")
    ap.add_argument("--no-win64", action="store_true",
                    help=f"skip the win64 binary (or {toolchain.ENV_NO_WIN64}=1)")
    args = ap.parse_args(argv)
    from fmu_build.model.mesh import parse_elements

    try:
        elements = parse_elements(args.elements)
    except ValueError as exc:
        print(f"error: --elements {exc}", file=sys.stderr)
        return 2
    try:
        build_fmu(elements, args.out, args.build_dir, args.cache_dir, args.no_win64)
    except BuildError as exc:
        msg = str(exc)
        if exc.detail:
            log = args.build_dir / "fmu_build-error.log"
            try:
                log.parent.mkdir(parents=True, exist_ok=True)
                log.write_text(exc.detail)
                msg += f" (full output in {log})"
            except OSError:
                pass
        print(f"error: {msg}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
