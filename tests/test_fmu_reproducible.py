"""The FMU build is reproducible and its compile cache is exact.

- The same sources give the same FMU, byte for byte: a second build in another build
  directory, later, compiles nothing and writes identical bytes (no wall-clock date, no path,
  normalized archive), so every cache keyed by the FMU's hash stays valid.
- ``SOURCE_DATE_EPOCH`` sets the date (modelDescription.xml and every zip entry) and nothing
  else: GUID and binaries do not change.
- Objects do not depend on where they are compiled: the FMU's own ``sources/`` compiled in
  another directory into an empty cache give the same keys and the same object bytes.
- The cache key follows the headers a file includes, and only those.
- A build failure is one line ``error: ...`` with the full compiler output in a log file.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
import sys
import zipfile

import pytest
from fmu_support import ROOT

from fmu_build.package import objects, toolchain
from fmu_build.package.build import (
    RUNTIME_SOURCES,
    ZIP_MODE,
    build_fmu,
    fmi_headers_dir,
    iso_date,
    source_date_epoch,
    zip_date_time,
)

CACHE = ROOT / "build" / "cache"


def _xml(fmu: pathlib.Path) -> str:
    return zipfile.ZipFile(fmu).read("modelDescription.xml").decode()


def _attr(xml: str, name: str) -> str:
    return xml.split(f'{name}="', 1)[1].split('"', 1)[0]


@pytest.mark.slow
def test_rebuild_elsewhere_is_byte_identical_and_compiles_nothing(
        fmu_path: pathlib.Path, tmp_path: pathlib.Path) -> None:
    res = build_fmu((1, 2, 2, 1), tmp_path / "out", tmp_path / "build", cache_dir=CACHE)
    assert res.compiled == 0 and res.cached > 0
    assert res.fmu.read_bytes() == fmu_path.read_bytes()


def test_archive_is_normalized(fmu_path: pathlib.Path) -> None:
    """Sorted entries, one fixed date (the source date), mode 0644, files only; the XML
    carries the same date."""
    epoch, _ = source_date_epoch()
    infos = zipfile.ZipFile(fmu_path).infolist()
    names = [i.filename for i in infos]
    assert names == sorted(names) and len(set(names)) == len(names)
    assert not any(n.endswith("/") for n in names)
    stamp = zip_date_time(epoch)
    assert stamp[:5] == tuple(int(x) for x in iso_date(epoch)[:16].replace("T", "-")
                              .replace(":", "-").split("-"))
    for i in infos:
        assert i.date_time == stamp, i.filename
        assert i.external_attr >> 16 == 0o100000 | ZIP_MODE, i.filename
        assert i.compress_type == zipfile.ZIP_DEFLATED
    assert _attr(_xml(fmu_path), "generationDateAndTime") == iso_date(epoch)


@pytest.mark.slow
def test_source_date_epoch_sets_the_date_and_nothing_else(
        fmu_path: pathlib.Path, tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    res = build_fmu((1, 2, 2, 1), tmp_path / "out", tmp_path / "build", cache_dir=CACHE)
    assert res.compiled == 0
    xml, ref = _xml(res.fmu), _xml(fmu_path)
    assert _attr(xml, "generationDateAndTime") == "2023-11-14T22:13:20Z"
    assert _attr(xml, "guid") == _attr(ref, "guid")
    assert xml.replace("2023-11-14T22:13:20Z", "") == ref.replace(
        _attr(ref, "generationDateAndTime"), "")
    z, zr = zipfile.ZipFile(res.fmu), zipfile.ZipFile(fmu_path)
    assert {i.date_time for i in z.infolist()} == {(2023, 11, 14, 22, 13, 20)}
    assert z.namelist() == zr.namelist()
    for n in z.namelist():
        if n != "modelDescription.xml":
            assert z.read(n) == zr.read(n), n


def test_bad_source_date_epoch_is_a_one_line_error(tmp_path: pathlib.Path) -> None:
    env = dict(os.environ, SOURCE_DATE_EPOCH="yesterday")
    res = subprocess.run([sys.executable, "-m", "fmu_build", "--out", str(tmp_path / "o"),
                          "--build-dir", str(tmp_path / "b")], capture_output=True, text=True,
                         cwd=ROOT, env=env, timeout=600, check=False)
    assert res.returncode == 1
    assert res.stderr.splitlines() == [res.stderr.strip()]
    assert res.stderr.startswith("error: SOURCE_DATE_EPOCH='yesterday'")


def _targets() -> list[toolchain.Target]:
    out = [toolchain.linux64()]
    cc = toolchain.find_mingw()
    if cc is not None:
        out.append(toolchain.win64_target(cc))
    return out


@pytest.mark.slow
def test_objects_do_not_depend_on_where_they_are_compiled(fmu_dir: pathlib.Path,
                                                           tmp_path: pathlib.Path) -> None:
    """The runtime from the FMU's sources/ (one flat directory, unlike the build's two),
    compiled into an empty cache: same keys as the build's objects, same bytes."""
    src = tmp_path / "elsewhere" / "sources"
    shutil.copytree(fmu_dir / "sources", src)
    inc = [src, fmi_headers_dir()]
    jobs = [(t, objects.Source(src / n, generated=False)) for t in _targets()
            for n in RUNTIME_SOURCES]
    fresh = objects.compile_objects(jobs, inc, tmp_path / "cache", workers=2)
    assert fresh.compiled == len(jobs)
    for (_, _), obj in fresh.objects.items():
        cached = CACHE / obj.parent.name / obj.name
        assert cached.is_file(), f"{obj.name} is not the key of an object the build made"
        assert obj.read_bytes() == cached.read_bytes()


def test_cache_key_follows_the_included_headers(fmu_dir: pathlib.Path,
                                                tmp_path: pathlib.Path) -> None:
    src = tmp_path / "sources"
    shutil.copytree(fmu_dir / "sources", src)
    inc = [src, fmi_headers_dir()]
    lin = toolchain.linux64()
    files = sorted(p.name for p in src.glob("*.c"))
    generated = [n for n in files if n not in RUNTIME_SOURCES]
    assert generated

    def keys() -> dict[str, str]:
        return {n: objects.object_key(lin, objects.Source(src / n, n in generated), inc)
                for n in files}

    before = keys()
    # the GUID header: the files that include it change, no generated file does
    cfg = src / "ffb_fmu_config.h"
    cfg.write_text(cfg.read_text().replace("#define FMU_GUID", "#define FMU_GUID_X 1\n"
                                           "#define FMU_GUID"))
    after = keys()
    direct = [n for n in files if '"ffb_fmu_config.h"' in (src / n).read_text()]
    assert direct
    for n in files:
        if n in direct:
            assert after[n] != before[n], n
        if n in generated:
            assert after[n] == before[n], n
    # a header no file includes changes nothing
    (src / "unused.h").write_text("#define X 1\n")
    assert keys() == after
    # other flags, another key
    other = toolchain.Target("linux64", lin.cc, (*lin.runtime_flags, "-DX"),
                             lin.generated_flags, lin.link_flags, lin.suffix)
    n = RUNTIME_SOURCES[0]
    assert (objects.object_key(other, objects.Source(src / n, False), inc) != after[n])


@pytest.mark.slow
def test_compile_failure_is_one_line_with_the_output_in_a_log(tmp_path: pathlib.Path) -> None:
    """A compiler that fails (a script standing in for gcc): one line naming the file and the
    compiler's first error, exit 1, no traceback; the full output is in the log it names."""
    cc = tmp_path / "failing-cc"
    cc.write_text('#!/bin/sh\ncase "$1" in -dumpmachine) echo x86_64-linux-gnu;;\n'
                  '--version) echo "failing-cc 1.0";;\n'
                  '*) echo "somefile.c:1:1: error: boom" >&2; exit 1;;\nesac\n')
    cc.chmod(0o755)
    env = dict(os.environ, CC=str(cc), FFB_NO_WIN64="1")
    env.pop("FFB_REQUIRE_WIN64", None)
    res = subprocess.run([sys.executable, "-m", "fmu_build", "--out", str(tmp_path / "o"),
                          "--build-dir", str(tmp_path / "b")], capture_output=True, text=True,
                         cwd=ROOT, env=env, timeout=900, check=False)
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert lines[0].startswith("error: compiling ") and "error: boom" in lines[0]
    log = tmp_path / "b" / "fmu_build-error.log"
    assert str(log) in lines[0] and "failing-cc" in log.read_text()
    assert not (tmp_path / "o" / "FlexibleFiveBar.fmu").exists()
