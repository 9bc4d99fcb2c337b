"""The MPC's constrained step compiled: gate and exact active-set solve in C (``native/``).

:class:`CompiledActiveSet` runs, in one call, what :class:`~pycontroller.mpc.CondensedMpc`
does per step after the unconstrained moves ``dW = Lunc v``: the excess of every hard-bound row
at ``dW``, and when a row is violated the dual active-set method of
:mod:`pycontroller.active_set` on the reduced rows (same algorithm and the same warm start,
without the per-set caches: the active set's matrix is factored afresh, at most n^3/6 flops),
then the first move clipped to the hard bounds. The numpy implementation stays the reference
(and the fallback when no C compiler is found).

The library is compiled once with the detected C compiler (``$CC``, else ``cc``, else
``gcc``; C99, ``-Wall -Wextra``) into ``build/pyqp/<hash of the source>/`` (``make`` builds
it; a missing library is built on first use, atomically, so parallel processes do not race).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import pathlib
import shutil
import subprocess
from functools import lru_cache

import numpy as np

from pycontroller.linear_model import Array
from pycontroller.per_owner import PerOwner

SOURCE = pathlib.Path(__file__).resolve().parent / "native" / "qp_kernel.c"
ROOT = pathlib.Path(__file__).resolve().parents[1]
CACHE = ROOT / "build" / "pyqp"
CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-fPIC", "-shared")

_dptr = ctypes.POINTER(ctypes.c_double)
_iptr = ctypes.POINTER(ctypes.c_int)
_bptr = ctypes.POINTER(ctypes.c_ubyte)


class _Problem(ctypes.Structure):
    """Mirror of ``ffb_qp`` in ``native/qp_kernel.c`` (checked against its ``sizeof``)."""

    _fields_ = [
        ("n", ctypes.c_int), ("m", ctypes.c_int), ("r4", ctypes.c_int), ("r", ctypes.c_int),
        ("npar", ctypes.c_int), ("max_iter", ctypes.c_int), ("use_shift", ctypes.c_int),
        ("pad_", ctypes.c_int), ("tol", ctypes.c_double),
        ("rows", _dptr), ("b4", _dptr), ("M", _dptr), ("G", _dptr),
        ("keep", _iptr), ("par_pos", _iptr), ("par_inc", _iptr), ("par_tor", _iptr),
        ("shift1", _iptr), ("shift2", _iptr),
        ("dmin", _dptr), ("dmax", _dptr), ("tmin", _dptr), ("tmax", _dptr),
        ("dW", _dptr), ("w_prev", _dptr),
        ("x", _dptr), ("d0", _dptr), ("e4", _dptr), ("nu", _dptr), ("active", _iptr),
        ("warm", _bptr), ("n_active", ctypes.c_int), ("iterations", ctypes.c_int),
        ("work", _dptr), ("bwork", _bptr),
    ]


def compiler() -> str | None:
    """The C compiler used: ``$CC``, else ``cc``, else ``gcc`` on PATH (None: none found)."""
    for cand in (os.environ.get("CC"), "cc", "gcc"):
        if cand and shutil.which(cand.split()[0]):
            return cand
    return None


def build() -> pathlib.Path:
    """Path of the compiled kernel (built when missing).

    Raises:
        RuntimeError: no C compiler, or the compilation failed (with the compiler's output).
    """
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler found ($CC, cc, gcc) for the MPC's QP kernel")
    src = SOURCE.read_bytes()
    key = hashlib.sha256(src + " ".join((cc, *CFLAGS)).encode()).hexdigest()[:16]
    out = CACHE / key
    lib = out / "libffb_qp.so"
    if lib.exists():
        return lib
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / f"libffb_qp.{os.getpid()}.so"
    res = subprocess.run([*cc.split(), *CFLAGS, "-o", str(tmp), str(SOURCE), "-lm"],
                         capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"compiling {SOURCE.name} failed:\n{res.stderr}")
    tmp.replace(lib)
    return lib


@lru_cache(maxsize=1)
def load() -> ctypes.CDLL | None:
    """The kernel library, or None when it cannot be built (the numpy method is used then)."""
    try:
        lib = ctypes.CDLL(str(build()))
    except (RuntimeError, OSError):
        return None
    lib.ffb_qp_size.restype = ctypes.c_size_t
    if lib.ffb_qp_size() != ctypes.sizeof(_Problem):
        raise RuntimeError("the QP kernel's struct differs from its ctypes mirror")
    lib.ffb_qp_step.restype = ctypes.c_int  # (no argtypes: called with a byref, ~1 us less)
    lib.ffb_qp_gate.restype = ctypes.c_int
    lib.ffb_qp_finish.restype = ctypes.c_int
    lib.ffb_qp_solve.restype = ctypes.c_int
    lib.ffb_qp_solve.argtypes = [ctypes.POINTER(_Problem), _dptr]
    return lib


def _ptr(a: Array, kind=_dptr):  # noqa: ANN001, ANN202
    return a.ctypes.data_as(kind)


class CompiledActiveSet:
    """Gate and exact solve of one MPC's hard-bounded QP, in C.

    Args:
        rows: (r4, n + m) gate rows over ``[dW; w(k-1)]``
            (:func:`pycontroller.mpc.hard_bound_rows`).
        keep: (r,) gate row of each row of the exact solve. par_pos, par_inc, par_tor: (2 m,)
            the merged first-move rows: exact row, its increment and its torque gate rows (the
            exact row's excess is the larger of the two).
        shift: warm-start maps ``(src1, src2)`` (r,) of
            :class:`~pycontroller.active_set.ActiveSetQp`, or None.
        max_iter: dual steps per solve. tol: a row counts as violated above ``tol`` [N m].

    Raises:
        RuntimeError: the library is not available (:func:`load` returned None).
    """

    def __init__(self, rows: Array, keep: Array, par_pos: Array, par_inc: Array,
                 par_tor: Array, shift: tuple[Array, Array] | None,
                 max_iter: int = 60, tol: float = 1e-11) -> None:
        lib = load()
        if lib is None:
            raise RuntimeError("the QP kernel could not be built (no C compiler?)")
        self._step = lib.ffb_qp_step
        self._gate = lib.ffb_qp_gate
        self._finish = lib.ffb_qp_finish
        self._solve = lib.ffb_qp_solve
        n_rows, nc = rows.shape
        r = int(keep.size)
        m = int(par_pos.size) // 2
        n = nc - m
        self.n, self.m, self.r = n, m, r
        ints = np.intc
        self._keep_alive: list[Array] = []

        def keep_alive(a: Array, dtype=float) -> Array:  # noqa: ANN001
            a = np.ascontiguousarray(a, dtype=dtype)
            self._keep_alive.append(a)
            return a

        self.rows = keep_alive(rows)
        self.b4 = np.zeros(n_rows)
        self.dW = np.zeros(n)
        self.w_prev = np.zeros(m)
        self.x = np.zeros(n)
        self.d0 = np.zeros(m)
        self.e4 = np.zeros(n_rows)
        self._nu = np.zeros(r)
        self._active = np.zeros(r, dtype=ints)
        self._warm = np.zeros(r, dtype=np.uint8)
        self._work = np.zeros(r * r + 6 * r)
        self._bwork = np.zeros(2 * r + 1, dtype=np.uint8)
        self._bounds = [np.zeros(m) for _ in range(4)]
        p = _Problem()
        p.n, p.m, p.r4, p.r, p.npar = n, m, n_rows, r, int(par_pos.size)
        p.max_iter, p.tol = int(max_iter), float(tol)
        p.rows, p.b4 = _ptr(self.rows), _ptr(self.b4)
        p.keep = _ptr(keep_alive(keep, ints), _iptr)
        p.par_pos = _ptr(keep_alive(par_pos, ints), _iptr)
        p.par_inc = _ptr(keep_alive(par_inc, ints), _iptr)
        p.par_tor = _ptr(keep_alive(par_tor, ints), _iptr)
        if shift is not None:
            p.use_shift = 1
            p.shift1 = _ptr(keep_alive(shift[0], ints), _iptr)
            p.shift2 = _ptr(keep_alive(shift[1], ints), _iptr)
        p.dmin, p.dmax, p.tmin, p.tmax = (_ptr(b) for b in self._bounds)
        p.dW, p.w_prev = _ptr(self.dW), _ptr(self.w_prev)
        p.x, p.d0, p.e4, p.nu = _ptr(self.x), _ptr(self.d0), _ptr(self.e4), _ptr(self._nu)
        p.active = _ptr(self._active, _iptr)
        p.warm = _ptr(self._warm, _bptr)
        p.work, p.bwork = _ptr(self._work), _ptr(self._bwork, _bptr)
        self._p = p
        self._pref = ctypes.byref(p)
        self._A = np.ascontiguousarray(rows[keep, :n])
        self._hessians: PerOwner[tuple[Array, Array]] = PerOwner()
        self._owner: object = None

    @classmethod
    def for_rows(cls, A: Array, max_iter: int = 60, tol: float = 1e-11) -> CompiledActiveSet:
        """The exact solve for plain rows ``A x <= b`` (r, n): no merged rows, no shift (use
        :meth:`solve`)."""
        A = np.asarray(A, dtype=float)
        none = np.zeros(0, dtype=np.intc)
        return cls(A, np.arange(A.shape[0]), none, none, none, None, max_iter, tol)

    def set_bounds(self, b4: Array, dmin: Array, dmax: Array, tau_min: Array,
                   tau_max: Array) -> None:
        """Right-hand sides (r4,) of the gate rows and the first move's increment and torque
        bounds (m,) [N m], in the frame of the installed model."""
        self.b4[:] = b4
        for buf, val in zip(self._bounds, (dmin, dmax, tau_min, tau_max), strict=True):
            buf[:] = val

    def bind_w_prev(self, view: Array) -> None:
        """Read the previous torque deviation (m,) from ``view`` (a contiguous float array the
        caller keeps current, e.g. a slice of its work vector) instead of :attr:`w_prev`."""
        if view.shape != (self.m,) or view.dtype != np.float64 or not view.flags.c_contiguous:
            raise ValueError(f"w_prev view must be a contiguous float64 ({self.m},) array")
        self.w_prev = view
        self._p.w_prev = _ptr(view)

    def add_hessian_inverse(self, Pinv: Array, owner: object) -> None:
        """Form and keep, for ``owner`` (an MPC law), ``G = P^-1 A'`` and ``M = A P^-1 A'``
        from ``P^-1`` (n, n), without switching to them (up to 64 owners; ~50 us, so a
        design's first constrained step does not pay it)."""
        G = np.ascontiguousarray(Pinv @ self._A.T)
        M = np.ascontiguousarray(self._A @ G)
        self._hessians.put(owner, (M, G))

    def set_hessian_inverse(self, Pinv: Array, owner: object) -> None:
        """:meth:`add_hessian_inverse`, then switch to ``owner``'s data."""
        self.add_hessian_inverse(Pinv, owner)
        self._install(owner, *self._hessians.get(owner))

    def use_would_hit(self, owner: object) -> bool:
        """Whether data for ``owner`` are kept (:meth:`use` would switch without forming)."""
        return self._hessians.get(owner) is not None

    def use(self, owner: object) -> bool:
        """Switch to the data installed for ``owner``; False if there are none."""
        if owner is self._owner:
            return True
        ent = self._hessians.get(owner)
        if ent is None:
            return False
        self._install(owner, *ent)
        return True

    def _install(self, owner: object, M: Array, G: Array) -> None:
        self._owner = owner
        self._M, self._G = M, G
        self._p.M, self._p.G = _ptr(M), _ptr(G)

    def reset_warm_start(self) -> None:
        """Start the next solve from the violated rows (no previous active set)."""
        self._warm[:] = 0

    def step(self) -> int:
        """The step on :attr:`dW` (n,) and :attr:`w_prev` (m,) written by the caller:
        0 no row violated (:attr:`x` = dW), 1 solved (:attr:`x` the optimum, :attr:`d0` its
        first move clipped to the hard bounds), -1 infeasible rows, -2 no optimum within
        ``max_iter`` dual steps."""
        return self._step(self._pref)

    def gate(self) -> int:
        """The first half of :meth:`step`: 0 no row violated (:attr:`x` = dW, as
        :meth:`step`), 1 a row is violated (call :meth:`finish`). It does not read the
        Hessian data, so they may be installed after it, only when it returns 1."""
        return self._gate(self._pref)

    def finish(self) -> int:
        """The second half of :meth:`step` after :meth:`gate` returned 1 (codes as there)."""
        return self._finish(self._pref)

    def solve(self, x_u: Array, e: Array) -> Array | None:
        """The exact solve alone for the unconstrained minimizer ``x_u`` (n,) and the rows'
        excess ``e`` (r,) there: the optimum (a copy) or None (infeasible, or no optimum
        within ``max_iter``); as :meth:`pycontroller.active_set.ActiveSetQp.solve`."""
        self.dW[:] = x_u
        e = np.ascontiguousarray(e, dtype=float)
        if self._solve(self._pref, _ptr(e)) != 1:
            return None
        return self.x.copy()

    @property
    def iterations(self) -> int:
        """Dual steps of the last solve (0: the warm set was optimal)."""
        return int(self._p.iterations)

    @property
    def active(self) -> Array:
        """The active rows of the last solve (ascending)."""
        return self._active[:self._p.n_active].astype(np.intp)

    @property
    def nu(self) -> Array:
        """Multipliers (>= 0) of :attr:`active`."""
        return self._nu[:self._p.n_active].copy()

