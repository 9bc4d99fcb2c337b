"""Cache of finished study runs, keyed by everything that can change a run's numbers.

Key = SHA-256 of (``settings_hash(s)``, the FMU's SHA-256, the code version, :data:`SCHEMA`).
The code version
is the SHA-256 of the Python sources a run executes (``cosim/*.py`` except the CLI, plots,
outputs and bench modules, ``pycontroller/*.py`` and ``fmu_build/model/plant.py``/``params.py``/
``kinematics.py`` used for the references), so editing the controller or the master
invalidates the cache while editing a study's table or figure code does not.

An entry is one compressed ``.npz`` per run in the cache directory (default
``build/study-cache/``): the figures of merit and status as JSON text plus the compact signals
(:data:`SIGNALS`), written atomically (temp file + ``os.replace``).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import pathlib
from typing import Any

import numpy as np

from cosim.settings import ROOT, Settings, settings_hash

#: Default cache directory.
CACHE_DIR = ROOT / "build" / "study-cache"

#: Recorded columns kept per run (rad, rad/s, rad/s^2, m, N m; ``t`` in s).
SIGNALS: tuple[str, ...] = (
    "t", "q1D", "q2D", "qd1D", "qd2D", "qdd1D", "qdd2D", "true_q1", "true_q2", "true_qd1",
    "true_qd2", "true_u1", "true_u18", "ee_error", "path_error", "tau1", "tau2",
)

#: Version of the cached record's layout (bump when the runner stores something new).
SCHEMA = 2

_EXCLUDED = {"cli.py", "plots.py", "outputs.py", "bench.py", "batch.py", "__main__.py"}


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """SHA-256 prefix (16 hex) of the sources that determine a run's numbers."""
    files = [p for p in sorted((ROOT / "cosim").glob("*.py")) if p.name not in _EXCLUDED]
    files += sorted((ROOT / "pycontroller").glob("*.py"))
    files += [ROOT / "fmu_build" / n for n in ("plant.py", "params.py", "kinematics.py")]
    h = hashlib.sha256()
    for p in files:
        if p.is_file():
            h.update(p.name.encode())
            h.update(p.read_bytes())
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=8)
def _fmu_sha(path: str, mtime_ns: int, size: int) -> str:
    return hashlib.sha256(pathlib.Path(path).read_bytes()).hexdigest()


def fmu_sha(path: str) -> str:
    """SHA-256 of the FMU file (memoized on path, mtime and size)."""
    st = os.stat(path)
    return _fmu_sha(str(path), st.st_mtime_ns, st.st_size)


def run_key(s: Settings) -> str:
    """Cache key (24 hex) of a run: settings hash + FMU content + code version."""
    blob = f"{settings_hash(s)}|{fmu_sha(s.fmu)}|{code_version()}|{SCHEMA}".encode()
    return hashlib.sha256(blob).hexdigest()[:24]


def entry_path(cache_dir: pathlib.Path, key: str) -> pathlib.Path:
    """File of the entry ``key``."""
    return cache_dir / f"{key}.npz"


def load(cache_dir: pathlib.Path, key: str) -> dict[str, Any] | None:
    """The cached record (``info`` dict + ``signals`` dict of arrays) or None if absent/corrupt."""
    p = entry_path(cache_dir, key)
    if not p.is_file():
        return None
    try:
        with np.load(p, allow_pickle=False) as z:
            info = json.loads(str(z["info"]))
            cols = [str(c) for c in z["columns"]]
            data = np.array(z["data"])
    except Exception:  # a damaged entry is recomputed
        return None
    return {"info": info, "signals": {c: data[:, i] for i, c in enumerate(cols)}}


def store(cache_dir: pathlib.Path, key: str, info: dict[str, Any],
          signals: dict[str, np.ndarray]) -> None:
    """Write an entry atomically."""
    cache_dir.mkdir(parents=True, exist_ok=True)
    cols = list(signals)
    n = max((len(v) for v in signals.values()), default=0)
    data = np.full((n, len(cols)), np.nan)
    for i, c in enumerate(cols):
        data[:len(signals[c]), i] = signals[c]
    tmp = cache_dir / f".{key}.{os.getpid()}.npz"
    np.savez_compressed(tmp, info=np.array(json.dumps(info, default=_json_default)),
                        columns=np.array(cols), data=data)
    os.replace(tmp, entry_path(cache_dir, key))


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)
