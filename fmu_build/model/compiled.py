"""Compiled evaluation of the model functions for fast numeric Python (reference solutions, tests).

The same generated C as the FMU's (:func:`fmu_build.generate.c_code.generate`) is compiled into
a shared library and called through ctypes; results are identical to the symbolic functions
to rounding. The library is cached under ``build/pycompiled/<hash>/`` keyed by the sources.
"""

from __future__ import annotations

import concurrent.futures as cf
import ctypes
import hashlib
import os
import pathlib
import shutil
import subprocess
import tempfile
from functools import lru_cache

import casadi as ca
import numpy as np

from fmu_build.generate.c_code import PREFIX, generate
from fmu_build.model.mesh import DEFAULT_ELEMENTS
from fmu_build.model.symbolic import PY_COMPILED_FUNCTIONS, symbolic_model

ROOT = pathlib.Path(__file__).resolve().parents[2]
CACHE = ROOT / "build" / "pycompiled"


def _compile(src: pathlib.Path, obj: pathlib.Path) -> None:
    # casadi.external expects 64-bit casadi_int; the FMU build keeps the generated default (int).
    cmd = ["gcc", "-O1", "-fPIC", "-Dcasadi_int=long long int", "-c", str(src), "-o", str(obj)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"compiling {src.name} failed:\n{res.stderr}")


@lru_cache(maxsize=8)
def library(elements: tuple[int, ...] = DEFAULT_ELEMENTS) -> pathlib.Path:
    """Path of the compiled shared library for ``elements`` (built when missing)."""
    if shutil.which("gcc") is None:
        raise RuntimeError("gcc is needed to compile the model functions")
    with tempfile.TemporaryDirectory() as tmp:
        gen = pathlib.Path(tmp)
        info = generate(gen, tuple(elements), PY_COMPILED_FUNCTIONS)
        h = hashlib.sha256()
        for src in sorted(info["sources"]):
            h.update((gen / src).read_bytes())
        out = CACHE / f"{info['model_name']}_{h.hexdigest()[:16]}"
        lib = out / "libffb_model.so"
        if lib.exists():
            return lib
        out.mkdir(parents=True, exist_ok=True)
        objs = [gen / (src[:-2] + ".o") for src in info["sources"]]
        with cf.ThreadPoolExecutor(max_workers=os.cpu_count() or 2) as pool:
            list(pool.map(_compile, [gen / s for s in info["sources"]], objs))
        tmp_lib = out / f"libffb_model.{os.getpid()}.so"
        res = subprocess.run(["gcc", "-shared", "-o", str(tmp_lib), *map(str, objs)],
                             capture_output=True, text=True)
        if res.returncode != 0:
            raise RuntimeError(f"linking the model library failed:\n{res.stderr}")
        tmp_lib.replace(lib)
        return lib


class CFunction:
    """Direct ctypes call of one generated function: ``fn(*inputs) -> output`` (dense arrays).

    Same calling convention as a :class:`casadi.Function`, at a few microseconds per call: one
    output array (or a tuple for several), in the function's dense output shapes.
    """

    def __init__(self, lib: ctypes.CDLL, name: str, reference: ca.Function) -> None:
        self._f = getattr(lib, name)
        self._f.restype = ctypes.c_int
        work = getattr(lib, name + "_work")
        sz = [ctypes.c_longlong() for _ in range(4)]
        if work(*[ctypes.byref(v) for v in sz]) != 0:
            raise RuntimeError(f"{name}_work failed")
        n_arg, n_res, n_iw, n_w = (max(int(v.value), 1) for v in sz)
        self.name = name
        self._in_sizes = [reference.size_in(i) for i in range(reference.n_in())]
        self._out_shapes = [reference.size_out(i) for i in range(reference.n_out())]
        self._ins = [np.zeros(r * c) for r, c in self._in_sizes]
        self._outs = [np.zeros(r * c) for r, c in self._out_shapes]
        self._iw = (ctypes.c_longlong * n_iw)()
        self._w = (ctypes.c_double * n_w)()
        dptr = ctypes.POINTER(ctypes.c_double)
        self._arg = (dptr * n_arg)()
        for i, buf in enumerate(self._ins):
            self._arg[i] = buf.ctypes.data_as(dptr)
        self._res = (dptr * n_res)()
        for i, buf in enumerate(self._outs):
            self._res[i] = buf.ctypes.data_as(dptr)

    def __call__(self, *args: np.ndarray) -> np.ndarray | tuple[np.ndarray, ...]:
        for buf, a in zip(self._ins, args, strict=True):
            buf[:] = np.asarray(a, dtype=float).reshape(-1, order="F")
        if self._f(self._arg, self._res, self._iw, self._w, 0) != 0:
            raise RuntimeError(f"{self.name} failed")
        outs = tuple(buf.reshape((r, c), order="F").copy() if c > 1 else buf.copy()
                     for buf, (r, c) in zip(self._outs, self._out_shapes, strict=True))
        return outs[0] if len(outs) == 1 else outs


def functions(elements: tuple[int, ...] = DEFAULT_ELEMENTS) -> dict[str, CFunction]:
    """The model functions of :data:`fmu_build.model.symbolic.PY_COMPILED_FUNCTIONS`, compiled,
    by short name."""
    lib = ctypes.CDLL(str(library(tuple(elements))))
    ref = symbolic_model(tuple(elements)).functions
    return {name: CFunction(lib, PREFIX + name, ref[name]) for name in PY_COMPILED_FUNCTIONS}
