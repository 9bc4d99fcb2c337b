"""Many runs in parallel processes, cached by settings (for studies and parameter sweeps).

A run is a pure function of its :class:`~cosim.settings.Settings` and of the FMU's content, so
its cache key is ``settings_hash(s)`` + the FMU's SHA-256 prefix. Each cached run is two files
in ``cache_dir``: ``<key>.json`` (the run's JSON document, as ``cosim.outputs.write_json``
writes it) and ``<key>.npz`` (``data`` (rows, columns) and ``columns``). A rerun only computes
the keys that are missing.

Example::

    from cosim.batch import run_many
    from cosim.settings import make_settings
    grid = [make_settings({"scenario": "joint", "Hp": hp, "Hc": hc})
            for hp in range(3, 21) for hc in range(1, hp + 1)]
    docs = run_many(grid, "build/cosim-cache", jobs=2)      # list of JSON docs, same order
    k1 = [d["figures_of_merit"]["k1"] for d in docs]
"""

from __future__ import annotations

import json
import os
import pathlib
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

import numpy as np

from cosim.fmu_plant import fmu_sha256
from cosim.settings import Settings, from_dict, settings_hash, to_dict


def cache_key(s: Settings) -> str:
    """``<settings hash>-<FMU sha256[:12]>``: changes when a setting or the FMU changes."""
    return f"{settings_hash(s)}-{fmu_sha256(s.fmu)[:12]}"


def load_cached(s: Settings, cache_dir: str | pathlib.Path) -> dict[str, Any] | None:
    """The cached JSON document of ``s``, or None."""
    p = pathlib.Path(cache_dir) / f"{cache_key(s)}.json"
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError:
        return None


def load_signals(s: Settings, cache_dir: str | pathlib.Path) -> dict[str, np.ndarray]:
    """The cached signals of ``s``: column name -> (rows,) array."""
    with np.load(pathlib.Path(cache_dir) / f"{cache_key(s)}.npz") as z:
        cols = [str(c) for c in z["columns"]]
        data = z["data"]
    return {c: data[:, i] for i, c in enumerate(cols)}


def _worker(settings: dict[str, Any], cache_dir: str) -> dict[str, Any]:
    from cosim.master import run
    from cosim.outputs import write_json

    s = from_dict(settings, check_fmu=True)
    res = run(s)
    key = cache_key(s)
    d = pathlib.Path(cache_dir)
    tmp = d / f".{key}.{os.getpid()}"
    np.savez_compressed(f"{tmp}.npz", data=res.data, columns=np.array(res.columns))
    write_json(res, pathlib.Path(f"{tmp}.json"), [f"{key}.npz"])
    os.replace(f"{tmp}.npz", d / f"{key}.npz")  # atomic: no half-written cache entries
    os.replace(f"{tmp}.json", d / f"{key}.json")
    return json.loads((d / f"{key}.json").read_text())


def run_many(settings: list[Settings], cache_dir: str | pathlib.Path, jobs: int | None = None,
             progress: bool = True) -> list[dict[str, Any]]:
    """Run every settings object not in the cache, ``jobs`` processes at a time.

    Args:
        settings: runs to do (validated Settings). cache_dir: cache directory (created).
        jobs: worker processes (default: CPU count). progress: tqdm bar.

    Returns:
        The JSON document of each run (``status``, ``figures_of_merit``, ``meta``, ...), in the
        order of ``settings``.
    """
    d = pathlib.Path(cache_dir)
    d.mkdir(parents=True, exist_ok=True)
    docs: list[dict[str, Any] | None] = [load_cached(s, d) for s in settings]
    todo = [i for i, doc in enumerate(docs) if doc is None]
    if todo:
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(todo), desc="runs", unit="run")
        n = jobs or os.cpu_count() or 1
        with ProcessPoolExecutor(max_workers=min(n, len(todo))) as ex:
            futs = {ex.submit(_worker, to_dict(settings[i]), str(d)): i for i in todo}
            for f in as_completed(futs):
                docs[futs[f]] = f.result()
                if bar is not None:
                    bar.update(1)
        if bar is not None:
            bar.close()
    return [doc for doc in docs if doc is not None]
