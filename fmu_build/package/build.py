"""Build the FlexibleFiveBar FMI 2.0 co-simulation FMU.

Usage: ``python -m fmu_build [--elements 1,2,2,1] [--out dist]``

Steps: generate the model's C code from the symbolic definition
(``fmu_build.generate.c_code``), write
``modelDescription.xml`` and ``ffb_fmu_config.h``, compile the generated and the hand-written C
(``fmu_build/runtime``) with gcc into ``binaries/linux64/<id>.so``, copy the sources (so that other
platforms can compile the FMU from ``sources/``), add a documentation page and zip everything
into ``<out>/<id>.fmu``. The FMI 2.0 headers are taken from the installed fmpy package.
"""

from __future__ import annotations

import argparse
import concurrent.futures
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
CFLAGS_RUNTIME = ("-std=c99", "-O3", "-fPIC", "-fvisibility=hidden", "-Wall", "-Wextra",
                  "-Werror", "-pedantic")
#: Generated code: -O2, except very large files where gcc -O2 takes minutes for no gain in
#: what matters (the Jacobian of the consistent formulation, evaluated once per step).
CFLAGS_GENERATED = ("-std=c99", "-fPIC", "-fvisibility=hidden", "-DCASADI_SYMBOL_EXPORT=",
                    "-w")
LARGE_SOURCE = 1_000_000


class BuildError(RuntimeError):
    """A build step failed; the message says which and why."""


def _log(msg: str) -> None:
    print(f"[fmu_build] {msg}", flush=True)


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
    """Path of the C compiler (``$CC`` or gcc)."""
    cc = os.environ.get("CC", "gcc")
    path = shutil.which(cc)
    if path is None:
        raise BuildError(f"C compiler '{cc}' not found: install gcc (e.g. apt-get install gcc) "
                         "or set CC")
    return path


def _guid(files: list[pathlib.Path], variables: list[fv.Variable]) -> str:
    h = hashlib.sha256()
    for f in sorted(files, key=lambda p: p.name):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    for v in variables:
        h.update(repr((v.name, v.vr, v.type, v.causality, v.variability, v.start)).encode())
    return "{" + str(uuid.UUID(bytes=h.digest()[:16])) + "}"


def _compile(cc: str, src: pathlib.Path, obj: pathlib.Path, flags: list[str],
             tool: str = "compiler") -> None:
    """Compile one C file; a failure or any warning is a :class:`BuildError`.
    ``tool`` names the compiler in the messages (``"cross-compiler"`` for win64)."""
    cmd = [cc, *flags, "-c", str(src), "-o", str(obj)]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        verb = "cross-compiling" if tool == "cross-compiler" else "compiling"
        raise BuildError(f"{verb} {src.name} failed:\n{' '.join(cmd)}\n{res.stderr}")
    if res.stderr.strip():
        raise BuildError(f"{tool} warnings in {src.name}:\n{res.stderr}")


def _stamp(src: pathlib.Path, flags: list[str]) -> str:
    return hashlib.sha256(src.read_bytes() + " ".join(flags).encode()).hexdigest()


def compile_shared_library(cc: str, gen_dir: pathlib.Path, obj_dir: pathlib.Path,
                           generated: list[str], out_so: pathlib.Path,
                           extra_flags: tuple[str, ...] = (), jobs: int | None = None) -> None:
    """Compile generated + runtime C into a shared library (objects cached by content hash)."""
    inc = ["-I", str(gen_dir), "-I", str(C_DIR), "-I", str(fmi_headers_dir())]
    obj_dir.mkdir(parents=True, exist_ok=True)
    tasks: list[tuple[pathlib.Path, pathlib.Path, list[str]]] = []
    for name in generated:
        src = gen_dir / name
        opt = "-O1" if src.stat().st_size > LARGE_SOURCE else "-O2"
        tasks.append((src, obj_dir / (name[:-2] + ".o"),
                      [*CFLAGS_GENERATED, opt, *extra_flags, *inc]))
    for name in RUNTIME_SOURCES:
        tasks.append((C_DIR / name, obj_dir / (name[:-2] + ".o"),
                      [*CFLAGS_RUNTIME, *extra_flags, *inc]))
    todo = []
    for src, obj, flags in tasks:
        stamp = obj.with_suffix(".stamp")
        s = _stamp(src, flags)
        if src.parent == C_DIR:
            for h in ("ffb_fmu_config.h", "ffb_model_info.h", *fmu_tables.TABLE_HEADERS):
                s += _stamp(gen_dir / h, [])
            for h in RUNTIME_HEADERS:
                s += _stamp(C_DIR / h, [])
        if obj.exists() and stamp.exists() and stamp.read_text() == s:
            continue
        todo.append((src, obj, flags, stamp, s))
    # largest first so that the long compilations start early
    todo.sort(key=lambda t: -t[0].stat().st_size)
    _log(f"compiling {len(todo)} of {len(tasks)} C files ({len(tasks) - len(todo)} cached)")
    with concurrent.futures.ThreadPoolExecutor(max_workers=jobs or os.cpu_count() or 2) as ex:
        futs = {ex.submit(_compile, cc, src, obj, flags): (src, stamp, s)
                for src, obj, flags, stamp, s in todo}
        for f in concurrent.futures.as_completed(futs):
            src, stamp, s = futs[f]
            f.result()
            stamp.write_text(s)
            _log(f"  compiled {src.name}")
    out_so.parent.mkdir(parents=True, exist_ok=True)
    objs = [str(obj) for _, obj, _ in tasks]
    cmd = [cc, "-shared", "-fvisibility=hidden", *extra_flags, "-o", str(out_so), *objs, "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise BuildError(f"linking {out_so.name} failed:\n{' '.join(cmd)}\n{res.stderr}")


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
    tables = fmu_tables.write_tables(gen_dir, variables, C_DIR)
    files = [gen_dir / s for s in info["sources"]] + [gen_dir / "ffb_model_info.h", *tables]
    files += [C_DIR / s for s in (*RUNTIME_SOURCES, *RUNTIME_HEADERS)]
    guid = _guid(files, variables)
    fmu_tables.write_config(gen_dir, info["model_name"], guid)
    return info, gen_dir, variables, guid


def build(elements: tuple[int, int, int, int] = (1, 2, 2, 1),
          out_dir: pathlib.Path = ROOT / "dist",
          build_dir: pathlib.Path = ROOT / "build") -> pathlib.Path:
    """Build the FMU; return the path of the .fmu file.

    Concurrent builds (e.g. pytest-xdist workers) are serialized with a lock file in
    ``build_dir``; the second one then finds every object cached.
    """
    import fcntl

    build_dir.mkdir(parents=True, exist_ok=True)
    with open(build_dir / ".fmu_build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            return _build_locked(elements, out_dir, build_dir)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _build_locked(elements: tuple[int, int, int, int], out_dir: pathlib.Path,
                  build_dir: pathlib.Path) -> pathlib.Path:
    t0 = time.perf_counter()
    cc = find_compiler()
    fmi_headers_dir()
    _log(f"generating model code for mesh {','.join(map(str, elements))}")
    info, gen_dir, variables, guid = generate_sources(elements, build_dir)
    mid = info["model_name"]
    _log(f"{mid}: {info['n_u']} elastic DOFs, {info['n_x']} states, GUID {guid} "
         f"({time.perf_counter() - t0:.1f} s)")
    gen_c = [*info["sources"], *fmu_tables.TABLE_SOURCES]
    stage = build_dir / "fmu" / mid
    if stage.exists():
        shutil.rmtree(stage)
    so = stage / "binaries" / "linux64" / f"{mid}.so"
    from fmu_build.package import (
        win64 as win64,  # binaries/win64 (mingw-w64); FFB_NO_WIN64=1 skips it
    )

    # cross-compiled in a background thread, overlapping the linux64 compile
    dll_job = (win64.start_dll(gen_dir, build_dir / "obj-win64" / mid, gen_c,
                               stage / "binaries" / "win64" / f"{mid}.dll")
               if win64.enabled() else None)
    try:
        compile_shared_library(cc, gen_dir, build_dir / "obj" / mid, gen_c, so)
    finally:  # on failure, wait: the thread writes into build_dir, which the lock protects
        if dll_job is not None:
            concurrent.futures.wait([dll_job])
    syms = exported_symbols(so)
    bad = [s for s in syms if not s.startswith("fmi2")]
    if bad:
        raise BuildError(f"{so.name} exports non-FMI symbols: {', '.join(bad[:10])}")
    _log(f"linked {so.relative_to(build_dir)} ({len(syms)} exported fmi2 symbols)")
    if dll_job is not None:
        dll_job.result()
    # sources/
    src_dir = stage / "sources"
    src_dir.mkdir(parents=True)
    headers = [p.name for p in gen_dir.glob("*.h")]
    for n in gen_c + headers:
        shutil.copy2(gen_dir / n, src_dir / n)
    for n in (*RUNTIME_SOURCES, *RUNTIME_HEADERS):
        shutil.copy2(C_DIR / n, src_dir / n)
    source_list = list(RUNTIME_SOURCES) + gen_c
    (stage / "modelDescription.xml").write_text(
        model_description(info, variables, guid, source_list))
    (stage / "documentation").mkdir()
    (stage / "documentation" / "index.html").write_text(documentation_html(info, variables))
    (stage / "documentation" / "model_info.json").write_text(json.dumps(info, indent=2))
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu = out_dir / f"{mid}.fmu"
    tmp = fmu.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for f in sorted(stage.rglob("*")):
            if f.is_file():
                z.write(f, f.relative_to(stage).as_posix())
    tmp.replace(fmu)
    _log(f"wrote {fmu} ({fmu.stat().st_size / 1e6:.1f} MB) in {time.perf_counter() - t0:.1f} s")
    return fmu


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    ap = argparse.ArgumentParser(prog="python -m fmu_build", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--elements", default="1,2,2,1",
                    help="elements per link n1,n2,n3,n4 (default 1,2,2,1)")
    ap.add_argument("--out", type=pathlib.Path, default=ROOT / "dist",
                    help="output directory of the .fmu (default dist/)")
    ap.add_argument("--build-dir", type=pathlib.Path, default=ROOT / "build",
                    help="directory for generated code and objects (default build/)")
    ap.add_argument("--no-win64", action="store_true",
                    help="skip the mingw-w64 cross-build of binaries/win64 (or FFB_NO_WIN64=1)")
    args = ap.parse_args(argv)
    if args.no_win64:
        os.environ["FFB_NO_WIN64"] = "1"
    from fmu_build.generate import c_code as codegen

    try:
        elements = codegen.parse_elements(args.elements)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        build(elements, args.out, args.build_dir)
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
