"""Parallel runs with a settings-keyed cache (cosim.batch)."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest

from cosim.batch import cache_key, load_signals, run_many
from cosim.master import run
from cosim.settings import DEFAULT_FMU, make_settings


def test_run_many_parallel_and_cached(tmp_path: pathlib.Path) -> None:
    if not DEFAULT_FMU.is_file():  # make test builds it first; build here when run alone
        from fmu_build.package.build import build

        build((1, 2, 2, 1), DEFAULT_FMU.parent, DEFAULT_FMU.parent.parent / "build")
    grid = [make_settings({"scenario": "joint", "duration": 0.1, "Hc": hc,
                           "frozen_check": False}) for hc in (2, 5)]
    docs = run_many(grid, tmp_path, jobs=2, progress=False)
    assert [d["settings"]["Hc"] for d in docs] == [2, 5]  # order of the input
    assert all(d["status"] == "ok" for d in docs)
    files = sorted(tmp_path.glob("*.json"))
    assert len(files) == 2 and {f.stem for f in files} == {cache_key(s) for s in grid}
    mtimes = [f.stat().st_mtime_ns for f in files]
    again = run_many(grid, tmp_path, jobs=2, progress=False)  # all cached: nothing reruns
    assert [f.stat().st_mtime_ns for f in sorted(tmp_path.glob("*.json"))] == mtimes
    assert again == docs
    # a cached run is the same as a direct one (deterministic, pure function of settings)
    direct = run(grid[1])
    sig = load_signals(grid[1], tmp_path)
    assert np.array_equal(sig["tau1"], direct.signals()["tau1"])
    assert docs[1]["figures_of_merit"]["k1"] == pytest.approx(direct.merit["k1"], rel=1e-12)
