"""Per-process memo stores: values built once per key and shared, read-only, by the runs of a
process (designs, linearizations, discretizations, inverse kinematics...)."""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

import numpy as np

from fmu_build.numerics import one_blas_thread

_T = TypeVar("_T")
_V = TypeVar("_V")


def frozen(obj: _T) -> _T:
    """``obj`` with every numpy array it holds (through dataclass fields, tuples and lists)
    made read-only, so that an object shared by the runs of a process cannot be changed by
    one of them; returns ``obj``."""
    seen: set[int] = set()

    def walk(o: object) -> None:
        if id(o) in seen:
            return
        seen.add(id(o))
        if isinstance(o, np.ndarray):
            o.flags.writeable = False
        elif isinstance(o, tuple | list):
            for v in o:
                walk(v)
        elif dataclasses.is_dataclass(o) and not isinstance(o, type):
            for f in dataclasses.fields(o):
                walk(getattr(o, f.name))

    walk(obj)
    return obj


def content_key(*arrays: np.ndarray, extra: object = None) -> str:
    """SHA-256 (hex) of the shapes and float64 contents of ``arrays`` and ``repr(extra)``: a
    memo key for inputs that are arrays."""
    h = hashlib.sha256(repr(extra).encode())
    for a in arrays:
        a = np.ascontiguousarray(a, dtype=float)
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


class Memo(Generic[_V]):
    """Values by key, each built once by :meth:`get` (on one BLAS thread, like the runs
    that share it: :func:`fmu_build.numerics.one_blas_thread`) and made read-only
    (:func:`frozen`).
    The store is emptied when it would hold more than ``limit`` values (a bound on memory;
    a process's batches use far fewer keys). ``freeze=False`` keeps the values as built (for
    objects that are not plain data)."""

    def __init__(self, limit: int, freeze: bool = True) -> None:
        self.limit = limit
        self.freeze = freeze
        self._store: dict[Hashable, _V] = {}

    def get(self, key: Hashable, build: Callable[[], _V]) -> _V:
        """The value of ``key``, built by ``build()`` the first time."""
        got = self._store.get(key)
        if got is None:
            with one_blas_thread():  # shared by later runs: computed as they compute
                got = build()
            if self.freeze:
                got = frozen(got)
            if len(self._store) >= self.limit:
                self._store.clear()
            self._store[key] = got
        return got

    def clear(self) -> None:
        """Forget every value."""
        self._store.clear()

    def __len__(self) -> int:
        return len(self._store)
