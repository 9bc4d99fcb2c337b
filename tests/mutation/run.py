"""Curated mutation testing: apply each named one-line edit in a scratch copy, rebuild, test.

Usage::

    python tests/mutation/run.py            # every mutant of tests/mutation/mutants.toml
    python tests/mutation/run.py --check    # only verify that every edit applies exactly once
    python tests/mutation/run.py --only merit-rms-without-sqrt integrator-error-norm-6x-too-small
    python tests/mutation/run.py --list

The working tree is never edited: the tracked and untracked (not ignored) files are copied into
a scratch directory together with the build caches (``build/``, ``dist/``), and every mutant is
applied there, rebuilt (see ``build`` in the list), tested with its own tests (pytest ``-x``) and
reverted. A first, unmutated pass builds the scratch copy and runs the union of all selected
tests: they must pass, or every mutant would look killed.

Verdicts:

* ``killed``: a test that checks behaviour failed (an assertion, or the code under test raising
  where it must not); the first such test is reported.
* ``non-behavioural``: stopped only by something that is not a behavioural test: the build
  failed, a test could not be set up or collected (fixture or import error), the test process
  crashed or timed out, or only a staleness check (``non_behavioural`` in the list) noticed.
* ``survived``: every selected test passed and no staleness check noticed.

Score = killed / all mutants. The report is also written to ``build/mutation/report.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import tomllib
import xml.etree.ElementTree as ET
from typing import Any

ROOT = pathlib.Path(__file__).resolve().parents[2]
LIST = pathlib.Path(__file__).resolve().parent / "mutants.toml"
BUILDS = ("none", "pymodel", "fmu")
#: Build caches copied into the scratch tree (objects, compiled model library, reference).
CACHE_DIRS = ("build/pycompiled", "build/reference", "build/cache", "build/plant-fmus", "dist")
FMU_REL = pathlib.Path("dist") / "FlexibleFiveBar.fmu"


@dataclasses.dataclass(frozen=True)
class Mutant:
    """One named edit: ``original`` (exactly once in ``file``) becomes ``replacement``."""

    name: str
    file: str
    original: str
    replacement: str
    build: str
    tests: tuple[str, ...]


@dataclasses.dataclass
class Outcome:
    """Result of one mutant: verdict, what decided it, seconds spent."""

    name: str
    verdict: str
    by: str
    seconds: float


def load(path: pathlib.Path = LIST) -> tuple[list[Mutant], list[str]]:
    """Mutants and non-behavioural test ids of the list; the fields are validated."""
    data = tomllib.loads(path.read_text())
    out: list[Mutant] = []
    seen: set[str] = set()
    for i, m in enumerate(data.get("mutant", [])):
        missing = {"name", "file", "original", "replacement", "build", "tests"} - set(m)
        if missing:
            raise SystemExit(f"{path}: mutant #{i + 1} lacks {sorted(missing)}")
        if m["name"] in seen:
            raise SystemExit(f"{path}: duplicate mutant name {m['name']!r}")
        seen.add(m["name"])
        if m["build"] not in BUILDS:
            raise SystemExit(f"{path}: {m['name']}: build must be one of {BUILDS}")
        if "\n" in m["original"] or "\n" in m["replacement"]:
            raise SystemExit(f"{path}: {m['name']}: a mutant is a one-line edit")
        if m["original"] == m["replacement"] or not m["tests"]:
            raise SystemExit(f"{path}: {m['name']}: no change, or no tests")
        out.append(Mutant(m["name"], m["file"], m["original"], m["replacement"], m["build"],
                          tuple(m["tests"])))
    return out, list(data.get("non_behavioural", []))


def check(mutants: list[Mutant], root: pathlib.Path = ROOT) -> list[str]:
    """Problems of mutants that do not apply: file missing, snippet absent or not unique."""
    problems = []
    for m in mutants:
        f = root / m.file
        if not f.is_file():
            problems.append(f"{m.name}: file {m.file} does not exist")
            continue
        n = f.read_text().count(m.original)
        if n != 1:
            problems.append(f"{m.name}: snippet occurs {n} times in {m.file} (must be 1): "
                            f"{m.original!r}")
        for t in m.tests:
            if not (root / t.split("::")[0]).is_file():
                problems.append(f"{m.name}: test file {t.split('::')[0]} does not exist")
    return problems


def _log(msg: str) -> None:
    print(f"[mutate] {msg}", flush=True)


def _env(scratch: pathlib.Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(scratch)
    env["FFB_NO_WIN64"] = "1"  # the cross build tests nothing the mutants change
    env.pop("PYTEST_ADDOPTS", None)
    return env


def make_scratch(base: pathlib.Path | None) -> pathlib.Path:
    """Copy the tree (tracked + untracked, not ignored) and the build caches."""
    scratch = pathlib.Path(tempfile.mkdtemp(prefix="ffb_mutate_", dir=base))
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT,
                           capture_output=True, check=True).stdout.decode().split("\0")
    for rel in filter(None, files):
        src = ROOT / rel
        if src.is_file():
            dst = scratch / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst)
    for rel in CACHE_DIRS:
        if (ROOT / rel).is_dir():
            shutil.copytree(ROOT / rel, scratch / rel, dirs_exist_ok=True)
    return scratch


def _run(cmd: list[str], cwd: pathlib.Path, timeout: float) -> tuple[int | None, str]:
    """(return code or None on timeout, combined output); the process group is killed on
    timeout."""
    p = subprocess.Popen(cmd, cwd=cwd, env=_env(cwd), stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        out, _ = p.communicate(timeout=timeout)
        return p.returncode, out
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, _ = p.communicate()
        return None, out


def rebuild(kind: str, scratch: pathlib.Path, timeout: float) -> tuple[bool, str]:
    """Rebuild what depends on the edit; (ok, last lines of the output)."""
    py = sys.executable
    if kind == "none":
        return True, ""
    if kind == "pymodel":
        cmd = [py, "-c", "from fmu_build.model.compiled import library; print(library())"]
    else:
        cmd = [py, "-m", "fmu_build", "--out", "dist"]
    rc, out = _run(cmd, scratch, timeout)
    return rc == 0, "\n".join(out.strip().splitlines()[-5:])


def _failures(junit: pathlib.Path) -> tuple[list[str], list[str]]:
    """(test ids with a failure, test ids with a setup/collection error) from a junit file."""
    failed, errored = [], []
    root = ET.parse(junit).getroot()
    for case in root.iter("testcase"):
        tid = f"{case.get('classname', '')}::{case.get('name', '')}"
        if case.find("failure") is not None:
            failed.append(tid)
        if case.find("error") is not None:
            errored.append(tid)
    return failed, errored


def run_tests(tests: list[str], scratch: pathlib.Path, deselect: list[str], timeout: float,
              stop_first: bool = True) -> tuple[str, str]:
    """Run ``tests`` in the scratch tree: ("pass" | "fail" | "error" | "crash" | "timeout",
    detail)."""
    junit = scratch / "build" / "mutation" / "junit.xml"
    junit.parent.mkdir(parents=True, exist_ok=True)
    junit.unlink(missing_ok=True)
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-n", "0",
           f"--junitxml={junit}", *(["-x"] if stop_first else []), *tests]
    for d in deselect:
        cmd += ["--deselect", d]
    rc, out = _run(cmd, scratch, timeout)
    if rc is None:
        return "timeout", f"no result after {timeout:.0f} s"
    if rc == 0:
        return "pass", ""
    if not junit.is_file() or rc < 0:
        return "crash", f"pytest exit {rc}: " + " | ".join(out.strip().splitlines()[-3:])
    failed, errored = _failures(junit)
    if failed:
        return "fail", failed[0]
    if errored:
        return "error", errored[0]
    return "crash", f"pytest exit {rc}: " + " | ".join(out.strip().splitlines()[-3:])


def _nodeids_in(tests: tuple[str, ...], ids: list[str]) -> list[str]:
    files = {t.split("::")[0] for t in tests}
    return [i for i in ids if i.split("::")[0] in files]


def mutate_one(m: Mutant, scratch: pathlib.Path, non_behavioural: list[str],
               timeout: float) -> Outcome:
    """Apply, rebuild, test, restore; the verdict of one mutant."""
    t0 = time.perf_counter()
    f = scratch / m.file
    text = f.read_text()
    if text.count(m.original) != 1:
        raise SystemExit(f"{m.name}: snippet occurs {text.count(m.original)} times in "
                         f"{m.file}; run --check and re-target it")
    saved_fmu = scratch / "build" / "mutation" / "FlexibleFiveBar.fmu.orig"
    if m.build == "fmu":
        saved_fmu.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(scratch / FMU_REL, saved_fmu)
    f.write_text(text.replace(m.original, m.replacement))
    try:
        ok, out = rebuild(m.build, scratch, timeout)
        if not ok:
            return Outcome(m.name, "non-behavioural", f"build failed: {out[-200:]}",
                           time.perf_counter() - t0)
        status, detail = run_tests(list(m.tests), scratch, non_behavioural, timeout)
        if status == "fail":
            verdict, by = "killed", detail
        elif status == "pass":
            stale = _nodeids_in(m.tests, non_behavioural)
            st2, d2 = (run_tests(stale, scratch, [], timeout, stop_first=False)
                       if stale else ("pass", ""))
            verdict, by = (("non-behavioural", f"only {d2}") if st2 != "pass"
                           else ("survived", ""))
        else:
            verdict, by = "non-behavioural", f"{status}: {detail}"
        return Outcome(m.name, verdict, by, time.perf_counter() - t0)
    finally:
        f.write_text(text)
        if m.build == "fmu":
            shutil.copy2(saved_fmu, scratch / FMU_REL)


def _check_imports(scratch: pathlib.Path) -> None:
    rc, out = _run([sys.executable, "-c",
                    "import cosim, fmu_build, pycontroller; "
                    "print(cosim.__file__, fmu_build.__file__, pycontroller.__file__)"],
                   scratch, 120)
    if rc != 0 or any(not p.startswith(str(scratch)) for p in out.split()):
        raise SystemExit(f"the scratch tree's packages are not the ones imported:\n{out}")


def report(outcomes: list[Outcome], wall: float, path: pathlib.Path) -> float:
    """Print the table and the score; write the JSON report atomically; return the score."""
    w = max([len(o.name) for o in outcomes] + [10])
    print()
    for o in outcomes:
        print(f"{o.name:<{w}}  {o.verdict:<15}  {o.seconds:6.0f} s  {o.by}")
    killed = sum(o.verdict == "killed" for o in outcomes)
    nb = sum(o.verdict == "non-behavioural" for o in outcomes)
    surv = [o.name for o in outcomes if o.verdict == "survived"]
    score = killed / len(outcomes) if outcomes else float("nan")
    print(f"\n{len(outcomes)} mutants: {killed} killed by a behavioural test, {nb} only by a "
          f"non-behavioural check, {len(surv)} survived{': ' + ', '.join(surv) if surv else ''}")
    print(f"score {100 * score:.1f} % (behavioural kills / mutants); {wall / 60:.1f} min")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"score": score, "wall_seconds": wall,
                               "mutants": [dataclasses.asdict(o) for o in outcomes]}, indent=2))
    tmp.replace(path)
    return score


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true",
                    help="only verify that every edit applies exactly once in the working tree")
    ap.add_argument("--list", action="store_true", help="print the mutants and exit")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="run only these mutants")
    ap.add_argument("--skip-baseline", action="store_true",
                    help="do not run the unmutated tests first")
    ap.add_argument("--timeout", type=float, default=900.0,
                    help="seconds per build and per test run (default 900)")
    ap.add_argument("--min-score", type=float, default=0.9,
                    help="exit 1 below this score (default 0.9)")
    ap.add_argument("--keep", action="store_true", help="keep the scratch tree")
    args = ap.parse_args(argv)

    mutants, non_behavioural = load()
    if args.list:
        for m in mutants:
            print(f"{m.name:<55} {m.file:<36} build={m.build}")
        return 0
    problems = check(mutants)
    if problems:
        print("mutants that do not apply (re-target them):", *problems, sep="\n  ")
        return 1
    if args.check:
        print(f"all {len(mutants)} mutants apply exactly once")
        return 0
    if args.only:
        unknown = set(args.only) - {m.name for m in mutants}
        if unknown:
            raise SystemExit(f"unknown mutants: {sorted(unknown)}")
        mutants = [m for m in mutants if m.name in args.only]

    t0 = time.perf_counter()
    scratch = make_scratch(None)
    _log(f"scratch tree {scratch}")
    outcomes: list[Outcome] = []
    interrupted = False

    def _stop(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _stop)
    try:
        _check_imports(scratch)
        _log("building the unmutated FMU and model library in the scratch tree")
        for kind in ("fmu", "pymodel"):
            ok, out = rebuild(kind, scratch, args.timeout)
            if not ok:
                raise SystemExit(f"unmutated {kind} build failed:\n{out}")
        if not args.skip_baseline:
            union = list(dict.fromkeys(t for m in mutants for t in m.tests))
            _log(f"baseline: {len(union)} test selections on the unmutated tree")
            status, detail = run_tests(union, scratch, non_behavioural, args.timeout * 2,
                                       stop_first=True)
            if status != "pass":
                raise SystemExit(f"the unmutated tree fails its tests ({status}: {detail}); "
                                 "fix that first")
            _log(f"baseline passed ({(time.perf_counter() - t0) / 60:.1f} min so far)")
        for i, m in enumerate(mutants):
            _log(f"[{i + 1}/{len(mutants)}] {m.name} ({m.file}, build {m.build})")
            o = mutate_one(m, scratch, non_behavioural, args.timeout)
            _log(f"    {o.verdict} {o.by} ({o.seconds:.0f} s)")
            outcomes.append(o)
    except KeyboardInterrupt:
        interrupted = True
        _log("interrupted: reporting the mutants done so far")
    finally:
        if not args.keep:
            shutil.rmtree(scratch, ignore_errors=True)
    score = report(outcomes, time.perf_counter() - t0, ROOT / "build" / "mutation" /
                   "report.json")
    if interrupted:
        return 130
    return 0 if score >= args.min_score else 1


if __name__ == "__main__":
    sys.exit(main())
