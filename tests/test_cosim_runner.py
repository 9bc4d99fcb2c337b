"""The runner and the run cache (cosim.runner, cosim.cache): single runs, parallel batches,
what the key covers, what is stored, validation of entries on load, temporary files."""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from cluster_support import run_replaced_on_workers

from cosim import cache, cluster, runner
from cosim.fmu_plant import fmu_sha256
from cosim.master import run
from cosim.runner import RunSpec, run_one, run_specs
from cosim.settings import DEFAULT_FMU, ROOT, make_settings

SHORT = {"scenario": "joint", "duration": 0.05, "frozen_check": False}


@pytest.fixture(scope="module", autouse=True)
def _fmu() -> None:
    if not DEFAULT_FMU.is_file():  # make test builds it first; build here when run alone
        from fmu_build.package.build import build

        build((1, 2, 2, 1), DEFAULT_FMU.parent, DEFAULT_FMU.parent.parent / "build")


def _files(d: pathlib.Path) -> list[str]:
    return sorted(p.name for p in d.iterdir())


# ------------------------------------------------------------------------ runs and batches --
@pytest.mark.cluster
@pytest.mark.slow
def test_run_specs_parallel_and_cached(tmp_path: pathlib.Path) -> None:
    grid = [RunSpec(f"Hc={hc}", make_settings({**SHORT, "duration": 0.1, "Hc": hc}))
            for hc in (2, 5)]
    recs, st = run_specs(grid, tmp_path, jobs=2, progress=False)
    assert [r.spec.settings.Hc for r in recs] == [2, 5]  # order of the input
    assert all(r.ok and not r.cached for r in recs) and (st.computed, st.cached) == (2, 0)
    assert st.errors == []
    files = sorted(tmp_path.glob("*.npz"))
    assert {f.stem for f in files} == {cache.run_key(sp.settings) for sp in grid}
    mtimes = [f.stat().st_mtime_ns for f in files]
    again, st2 = run_specs(grid, tmp_path, jobs=2, progress=False)  # all cached: nothing reruns
    assert (st2.computed, st2.cached) == (0, 2) and all(r.cached for r in again)
    assert [f.stat().st_mtime_ns for f in sorted(tmp_path.glob("*.npz"))] == mtimes
    for a, b in zip(recs, again, strict=True):
        assert a.merit == b.merit and a.info == b.info
        assert all(np.array_equal(a.signals[c], b.signals[c], equal_nan=True)
                   for c in runner.COMPACT_COLUMNS)
    # a cached run is the same as a direct one (deterministic, a pure function of the settings)
    direct = run(grid[1].settings)
    assert np.array_equal(again[1].signals["tau1"], direct.signals()["tau1"])
    assert again[1].merit["k1"] == direct.merit["k1"]


@pytest.mark.cluster
@pytest.mark.slow
def test_records_are_handed_over_as_they_arrive(tmp_path: pathlib.Path) -> None:
    """``on_record`` gets every spec once (duplicates included), the cached ones first, with
    the record ``run_specs`` returns for it."""
    a = make_settings({**SHORT, "Hc": 2})
    b = make_settings({**SHORT, "Hc": 3})
    run_specs([RunSpec("a", a)], tmp_path, jobs=1, progress=False)  # a is cached now
    seen: list[tuple[int, runner.RunRecord]] = []
    specs = [RunSpec("b", b), RunSpec("a", a), RunSpec("b-again", b)]
    recs, st = run_specs(specs, tmp_path, jobs=1, progress=False,
                         on_record=lambda i, r: seen.append((i, r)))
    assert (st.computed, st.cached) == (1, 1)
    assert [i for i, _ in seen] == [1, 0, 2]  # the cached one first, then the computed one
    assert all(recs[i] is r for i, r in seen) and all(r.ok for r in recs)


def test_long_runs_go_first_then_the_order_of_the_specs() -> None:
    """Runs estimated above LONG_RUN x the median go first, longest first; the others keep
    the order of their specs (a study's runs together)."""
    short = [make_settings({**SHORT, "Hc": hc}, check_fmu=False) for hc in (1, 2, 3, 4)]
    refined = make_settings({"scenario": "joint", "plant_elements": "4,4,4,4",
                             "plant_formulation": "consistent"}, check_fmu=False)
    longer = make_settings({"scenario": "cartesian", "plant_elements": "2,2,2,2"},
                           check_fmu=False)
    todo = {"s0": short[0], "L1": longer, "s1": short[1], "s2": short[2], "L0": refined,
            "s3": short[3]}
    assert runner._cost(refined) > runner._cost(longer) > runner.LONG_RUN * max(
        runner._cost(x) for x in short)
    assert runner.submission_order(todo) == ["L0", "L1", "s0", "s1", "s2", "s3"]


def test_run_one_serves_single_runs_from_the_same_cache(tmp_path: pathlib.Path) -> None:
    s = make_settings(SHORT)
    first, cached = run_one(s, tmp_path)
    assert not cached and first.ok
    again, cached = run_one(s, tmp_path)
    assert cached and again.columns == first.columns and again.layout == first.layout
    assert np.array_equal(again.data, first.data, equal_nan=True)
    assert again.merit == json.loads(json.dumps(first.merit))
    # the complete entry also serves a batch asking for the study columns
    (rec,), st = run_specs([RunSpec("one", s)], tmp_path, jobs=1, progress=False)
    assert st.cached == 1 and rec.cached and rec.merit == again.merit
    # no cache: always computed, nothing stored
    n = len(_files(tmp_path))
    _, cached = run_one(s)
    assert not cached and len(_files(tmp_path)) == n


@pytest.mark.cluster
def test_failed_runs_are_outcomes_and_cached(tmp_path: pathlib.Path) -> None:
    s = make_settings({**SHORT, "duration": 0.3, "elastic_bound": 1e-4})
    (rec,), st = run_specs([RunSpec("tiny-bound", s)], tmp_path, jobs=1, progress=False)
    assert rec.status == "failed" and rec.failure == "diverged" and st.errors == []
    (again,), st = run_specs([RunSpec("tiny-bound", s)], tmp_path, jobs=1, progress=False)
    assert st.cached == 1 and again.failure == "diverged" and again.t_end == rec.t_end


@pytest.mark.cluster
def test_environment_errors_are_reported_not_cached(tmp_path: pathlib.Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """A disk-full error inside a run (put into the Dask workers' processes, and into this one
    for the single run) gives an error record, no entry; once the fault is gone the run
    computes."""
    s = make_settings(SHORT)

    def disk_full(*_a, **_k):
        raise OSError(28, "No space left on device")

    with run_replaced_on_workers(cluster.client(1), disk_full):
        (rec,), st = run_specs([RunSpec("a", s)], tmp_path, jobs=1, progress=False)
    assert rec.status == "error" and rec.error and "No space left" in rec.message
    assert st.errors == [("a", rec.message)] and rec.signals["t"].size == 0
    assert list(tmp_path.glob("*.npz")) == [] and list(tmp_path.glob(".*")) == []
    monkeypatch.setattr(runner, "run", disk_full)
    with pytest.raises(OSError):  # a single run: the error propagates, nothing is stored
        run_one(s, tmp_path)
    assert _files(tmp_path) == []
    monkeypatch.undo()
    (rec,), st = run_specs([RunSpec("a", s)], tmp_path, jobs=1, progress=False)
    assert rec.ok and (st.computed, st.cached) == (1, 0) and st.errors == []


def test_machine_errors_are_not_turned_into_controller_failures(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The master turns a controller exception into a failed run, but not MemoryError/OSError."""
    import pycontroller

    def out_of_memory(self, y, ref, tau_prev):
        raise MemoryError("injected")

    monkeypatch.setattr(pycontroller.Controller, "step", out_of_memory)
    with pytest.raises(MemoryError):
        run(make_settings(SHORT))


@pytest.mark.cluster
def test_a_study_with_an_errored_run_exits_nonzero_and_names_it(
        tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    from cosim.studies import report
    from cosim.studies.cli import EXIT_RUN_ERRORS
    from cosim.studies.cli import main as study_main

    def flaky(s, progress=False):
        import cosim.master

        if not s.lookahead:
            raise MemoryError("injected: out of memory")
        return cosim.master.run(s, progress=progress)

    short = dataclasses.replace(report.STUDIES["lookahead"], specs=lambda size: [
        RunSpec(f"fixed/lookahead={la}", make_settings({**SHORT, "lookahead": la}),
                {"config": "fixed", "lookahead": la}) for la in (True, False)])
    monkeypatch.setitem(report.STUDIES, "lookahead", short)
    args = type("A", (), {"cmd": "study", "name": "lookahead", "reduced": True, "jobs": 1,
                          "cache": str(tmp_path / "c"), "quiet": True,
                          "fig_dir": str(tmp_path / "f")})()
    with run_replaced_on_workers(cluster.client(1), flaky):
        assert study_main(args) == EXIT_RUN_ERRORS
    err = capsys.readouterr().err
    assert "1 run(s) produced no result" in err
    assert "fixed/lookahead=False: MemoryError: injected: out of memory" in err
    assert len(list((tmp_path / "c").glob("*.npz"))) == 1  # only the completed run


# -------------------------------------------------------------------------------- the key --
def test_fmu_hash_follows_the_file_content(tmp_path: pathlib.Path) -> None:
    f = tmp_path / "plant.fmu"
    shutil.copyfile(DEFAULT_FMU, f)
    h0 = fmu_sha256(f)
    assert h0 == fmu_sha256(DEFAULT_FMU)  # by content, not by path
    with open(f, "ab") as fh:
        fh.write(b"\0")
    assert fmu_sha256(f) != h0  # a rebuilt file is hashed again (same path, same process)
    shutil.copyfile(DEFAULT_FMU, f)
    assert fmu_sha256(f) == h0  # an identical rebuild keeps every key


def _copy_tree(dst: pathlib.Path) -> pathlib.Path:
    for pkg in cache.PACKAGES:
        shutil.copytree(ROOT / pkg, dst / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    return dst


@pytest.mark.slow
@pytest.mark.parametrize("path", [
    "fmu_build/model/beam.py", "fmu_build/model/symbolic.py", "fmu_build/model/mesh.py",
    "fmu_build/model/kinematics.py", "cosim/runner.py", "cosim/cache.py", "cosim/master.py",
    "pycontroller/mpc.py", "fmu_build/runtime/ffb_integrator.c",
])
def test_editing_code_a_run_executes_changes_the_key(tmp_path: pathlib.Path, path: str) -> None:
    tree = _copy_tree(tmp_path)
    s = make_settings(SHORT)
    v0 = cache.compute_code_version(tree)
    assert v0 == cache.code_version()  # the copy is this checkout
    f = tree / path
    text = f.read_text()
    # a change of a result-relevant kind: one more statement/definition in the file
    f.write_text(text + ("\n/* edited */\n" if f.suffix == ".c" else "\n_EDITED = 1.0\n"))
    v1 = cache.compute_code_version(tree)
    assert v1 != v0
    assert cache.run_key(s, code=v1) != cache.run_key(s, code=v0)
    f.write_text(text)
    assert cache.compute_code_version(tree) == v0


def test_beam_edit_changes_the_key_of_a_study_run(tmp_path: pathlib.Path) -> None:
    """The stale-result case: a stiffer bending term in the beam element (2 EI) in a copy of
    the tree gives a study's run a new key, so the old result is not served."""
    tree = _copy_tree(tmp_path)
    beam = tree / "fmu_build" / "model" / "beam.py"
    text = beam.read_text()
    term = "EI * ca.mtimes(kt.T, kt)"
    assert text.count(term) == 1
    s = make_settings({"scenario": "cartesian"})
    key0 = cache.run_key(s, code=cache.compute_code_version(tree))
    beam.write_text(text.replace(term, "2 * " + term))
    assert cache.run_key(s, code=cache.compute_code_version(tree)) != key0


@pytest.mark.slow
@pytest.mark.parametrize("path", ["cosim/plots.py", "cosim/studies/report.py",
                                  "cosim/cli.py", "fmu_build/package/build.py"])
def test_code_a_run_never_executes_leaves_the_key(tmp_path: pathlib.Path, path: str) -> None:
    tree = _copy_tree(tmp_path)
    v0 = cache.compute_code_version(tree)
    f = tree / path
    f.write_text(f.read_text() + "\n_EDITED = 1.0\n")
    assert cache.compute_code_version(tree) == v0


@pytest.mark.slow
def test_the_hashed_modules_cover_what_runs_import(tmp_path: pathlib.Path) -> None:
    """Every module of the packages loaded while the runner computes runs of all three
    scenarios (and a scheduled one) is in the statically derived set, and plots, outputs,
    command line and studies are not loaded."""
    script = textwrap.dedent("""
        import json, sys
        from cosim import cache, runner
        from cosim.fmu_plant import fmu_sha256
        from cosim.settings import make_settings
        for v in ({"scenario": "observer"}, {"scenario": "joint", "schedule": "path"},
                  {"scenario": "cartesian", "deformation_ff": True}):
            s = make_settings({**v, "duration": 0.01})
            runner.compute(s, cache.run_key(s), fmu_sha256(s.fmu), None)
        print(json.dumps(sorted(m for m in sys.modules
                                if m.split(".")[0] in cache.PACKAGES)))
    """)
    out = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True,
                         text=True, timeout=600, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr
    loaded = set(json.loads(out.stdout.strip().splitlines()[-1]))
    static = set(cache.run_modules())
    assert loaded <= static, loaded - static
    for m in ("cosim.plots", "cosim.outputs", "cosim.cli", "cosim.studies"):
        assert m not in loaded and m not in static


# ----------------------------------------------------------------------- entries on disk --
def _entry_parts(p: pathlib.Path) -> dict[str, np.ndarray]:
    with np.load(p) as z:
        return {k: z[k] for k in z.files}


def _write(p: pathlib.Path, **arrays: np.ndarray) -> None:
    with open(p, "wb") as fh:
        np.savez(fh, **arrays)


def _doc_with(parts: dict[str, np.ndarray], **changes: object) -> dict[str, np.ndarray]:
    doc = json.loads(str(parts["doc"]))
    doc.update(changes)
    return {**parts, "doc": np.array(json.dumps(doc))}


@pytest.mark.cluster
def test_entries_are_validated_and_bad_ones_recomputed(tmp_path: pathlib.Path) -> None:
    s = make_settings(SHORT)
    spec = [RunSpec("a", s)]
    (good,), _ = run_specs(spec, tmp_path, jobs=1, progress=False)
    key = cache.run_key(s)
    path = cache.entry_path(tmp_path, key)
    parts = _entry_parts(path)
    raw = path.read_bytes()
    doc = json.loads(str(parts["doc"]))
    cols, data = parts["columns"], parts["data"]
    bad = {
        "truncated file": lambda: path.write_bytes(raw[:len(raw) // 2]),
        "not a zip": lambda: path.write_bytes(b"garbage"),
        "no doc": lambda: _write(path, columns=cols, data=data),
        "doc not JSON": lambda: _write(path, **{**parts, "doc": np.array("{status")}),
        "doc without status": lambda: _write(path, **{**parts, "doc": np.array(json.dumps(
            {k: v for k, v in doc.items() if k != "status"}))}),
        "an error entry": lambda: _write(path, **_doc_with(parts, status="error")),
        "unknown failure": lambda: _write(path, **_doc_with(parts, status="failed",
                                                            failure="disk")),
        "other key": lambda: _write(path, **_doc_with(parts, key="0" * 24)),
        "old schema": lambda: _write(path, **_doc_with(parts, schema=cache.SCHEMA - 1)),
        "merit not numbers": lambda: _write(path, **_doc_with(parts, merit={"k1": "x"})),
        "rows missing": lambda: _write(path, **{**parts, "data": data[:-3]}),
        "columns and data disagree": lambda: _write(path, **{**parts, "data": data[:, :-1]}),
        "integer data": lambda: _write(path, **{**parts,
                                                "data": np.nan_to_num(data).astype(np.int64)}),
        "time not increasing": lambda: _write(path, **{**parts, "data": data[::-1].copy()}),
        "column missing": lambda: _write(path, **{**parts, "columns": cols[:-1],
                                                  "data": data[:, :-1]}),
        "pickled object": lambda: _write(path, **{**parts, "doc": np.array([doc], dtype=object)}),
    }
    for why, damage in bad.items():
        damage()
        with pytest.raises(cache.CacheEntryError):
            cache.read_entry(path, key, runner.COMPACT_COLUMNS)
        assert cache.load(tmp_path, key, runner.COMPACT_COLUMNS) is None, why
    # the last damaged entry is recomputed, not served and not a crash
    (again,), st = run_specs(spec, tmp_path, jobs=1, progress=False)
    assert (st.computed, st.cached) == (1, 0) and again.ok
    assert again.merit["k1"] == good.merit["k1"]
    assert cache.read_entry(path, key, runner.COMPACT_COLUMNS).status == "ok"
    # a compact entry is not enough for a single run, which needs every column: recomputed
    with pytest.raises(cache.CacheEntryError, match="only some columns"):
        cache.read_entry(path, key, None)
    _, cached = run_one(s, tmp_path)
    assert not cached and cache.read_entry(path, key, None).complete


def test_temporary_files_are_removed(tmp_path: pathlib.Path,
                                     monkeypatch: pytest.MonkeyPatch) -> None:
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()  # a finished process
    left = tmp_path / f".{'a' * 24}.{dead}.0123abcd.tmp"
    live = tmp_path / f".{'b' * 24}.{os.getpid()}.4567cdef.tmp"
    left.write_bytes(b"half an entry")
    live.write_bytes(b"being written")
    assert cache.remove_temporaries(tmp_path) == [left]
    assert not left.exists() and live.exists()
    live.unlink()
    # a failed write (disk full at the rename) leaves neither an entry nor a temp file
    s = make_settings(SHORT)
    entry, _ = runner.compute(s, cache.run_key(s), fmu_sha256(s.fmu), None)

    def full(*_a, **_k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(cache.os, "replace", full)
    with pytest.raises(OSError):
        cache.store(tmp_path, entry)
    assert _files(tmp_path) == []


# ----------------------------------------------------------------------- master messages --
def test_a_refused_torque_is_reported_as_a_setreal_error() -> None:
    """A non-finite torque is refused by fmi2SetReal: the message names that call, not doStep."""
    from cosim.fmu_plant import FmuError, FmuPlant
    from fmu_build.model.kinematics import home_q

    plant = FmuPlant(str(DEFAULT_FMU), home_q())
    try:
        with pytest.raises(FmuError) as err:
            plant.step(np.array([np.nan, 0.0]))
        msg = str(err.value)
        assert msg.startswith("FMU fmi2SetReal of tau1, tau2 = nan, 0 N m at t = 0.0000 s "
                              "returned fmi2Error"), msg
        assert "doStep" not in msg
    finally:
        plant.close()


# ---------------------------------------------------------------------------- structure --
def test_no_import_cycle_between_the_cosim_modules() -> None:
    """The master, the result, the outputs and the plots (and every other cosim module) import
    each other without a cycle, counting imports inside functions too; a package importing its
    own submodules (``from cosim import merit``) is not a cycle."""
    mods = cache._modules(ROOT)
    graph = {}
    for name, path in mods.items():
        if name.startswith("cosim."):
            deps = cache._imports(path, name, path.name == "__init__.py")
            graph[name] = {d for d in deps if d in mods and d.startswith("cosim.") and d != name
                           and not name.startswith(d + ".")}
    state: dict[str, int] = {}

    def visit(n: str, path: list[str]) -> None:
        state[n] = 1
        for m in sorted(graph.get(n, ())):
            assert state.get(m) != 1, " -> ".join([*path, m])
            if m not in state:
                visit(m, [*path, m])
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [n])
    assert {"cosim.master", "cosim.outputs", "cosim.plots", "cosim.result"} <= set(graph)
