"""The plant side of the bench: one FMU2Slave instance of the FlexibleFiveBar FMU (fmpy).

Instantiated once per run: ``setupExperiment``, ``enterInitializationMode``, parameters (plant
mismatch, start pose, formulation), ``exitInitializationMode``, then one ``doStep`` per control
period. Variable names follow ``fmu_build/interface.py``.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import pathlib
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

from cosim.result import ENVIRONMENT_ERRORS
from cosim.trajectories import Array
from fmu_build.model.layout import DEFAULT_LAYOUT, StateLayout

#: Nominal parameters set on the instance when scaled (name -> settings scale field).
SCALED_PARAMS = {"E": "plant_E_scale", "m": "plant_m_scale", "alpha": "plant_alpha_scale",
                 "beta": "plant_beta_scale"}


class FmuError(RuntimeError):
    """The FMU returned fmi2Discard/fmi2Error (or worse) or could not be loaded."""


#: Names of the FMI 2.0 status codes above fmi2Warning (a call's failure in messages).
_STATUS = {2: "fmi2Discard", 3: "fmi2Error", 4: "fmi2Fatal"}


def fmu_sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 (hex) of the FMU file's content: the plant's identity in every cache key.

    Memoized per file version (path, inode, modification time, size), so a rebuilt FMU is hashed
    again and an identical rebuild keeps its hash.
    """
    st = os.stat(path)
    return _sha256_of(str(pathlib.Path(path).resolve()), st.st_ino, st.st_mtime_ns, st.st_size)


@lru_cache(maxsize=16)
def _sha256_of(path: str, ino: int, mtime_ns: int, size: int) -> str:
    del ino, mtime_ns, size  # the memo key: one file version
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@dataclass
class FmuPlant:
    """One running FMU instance.

    Args:
        path: FMU file. q_start: (2,) start pose [rad]. params: parameter name -> value set
            on the instance (plant mismatch), e.g. ``{"E": 1.6e11}``. integers: Integer
            parameters, e.g. ``{"formulation": 1}``. Ts: communication step [s].
        layout: state layout of the FMU's mesh (names of the measured outputs and the state
            variables); the default mesh's when not given.
        measured: the FMU variables read as ``y`` (4,), default ``layout.output_names``
            (``cosim.plant_fmu.measured_names`` pairs them with a model of another mesh).
    """

    path: str
    q_start: Array
    params: dict[str, float] = field(default_factory=dict)
    integers: dict[str, int] = field(default_factory=dict)
    Ts: float = 1e-3
    layout: StateLayout = DEFAULT_LAYOUT
    measured: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        from fmpy.fmi2 import FMU2Slave

        from cosim import fmu_unpack

        p = pathlib.Path(self.path)
        if not p.is_file():
            raise FmuError(f"FMU not found at {p}: build it with `python -m fmu_build`")
        try:
            sha = fmu_sha256(p)
            self.unpacked = fmu_unpack.acquire(p, sha)  # once per process and FMU content
        except fmu_unpack.UnpackError as exc:
            raise FmuError(str(exc)) from exc
        md = self.unpacked
        self.vr: dict[str, int] = {v.name: v.value_reference for v in md.variables}
        self.n_u = sum(1 for v in md.variables if v.name.startswith("u["))
        if self.n_u != self.layout.n_u:
            raise FmuError(f"{p} has {self.n_u} elastic DOFs, the controller's model "
                           f"{self.layout.n_u} (mesh "
                           f"{','.join(map(str, self.layout.mesh.elements))}): build the FMU "
                           "for that mesh")
        self.measured = tuple(self.measured or self.layout.output_names)
        self.state_names = list(self.layout.fmu_state_names())
        for name in (*self.measured, "tau1", "tau2", "xC", "yC", *self.state_names):
            if name not in self.vr:
                raise FmuError(f"{p} has no variable {name!r}: not the FlexibleFiveBar FMU?")
        if md.model_identifier is None:
            raise FmuError(f"{p} has no co-simulation interface")
        self._alive = False
        try:
            self.slave = FMU2Slave(guid=md.guid, unzipDirectory=md.directory,
                                   modelIdentifier=md.model_identifier,
                                   instanceName="cosim")
        except Exception as exc:  # fmpy raises plain exceptions (no binary, wrong binary)
            fmu_unpack.discard(sha)
            # (the archive's member, not the process's temporary extraction directory)
            raise FmuError(f"cannot load {p}: {str(exc).replace(md.directory, p.name)}"
                           ) from exc
        self._vr_y = [self.vr[n] for n in self.measured]
        self._vr_tau = [self.vr["tau1"], self.vr["tau2"]]
        self._vr_C = [self.vr["xC"], self.vr["yC"]]
        self._vr_x = [self.vr[nm] for nm in self.state_names]
        self._vr_all = self._vr_y + self._vr_C + self._vr_x
        self._fast_io()
        self.t = 0.0
        # Keep the FMU's own log messages (warnings, errors) so a failure can say why.
        self.log: list[str] = []
        self._callbacks = self._make_callbacks()
        try:
            self.slave.instantiate(loggingOn=False, callbacks=self._callbacks)
            self._alive = True
            self._component = ctypes.c_void_p(self.slave.component)
            self.slave.setupExperiment(startTime=0.0)
            self.slave.enterInitializationMode()
            real = {"q1_start": float(self.q_start[0]), "q2_start": float(self.q_start[1]),
                    **self.params}
            for k in real:
                if k not in self.vr:
                    raise FmuError(f"FMU has no parameter {k!r}")
            self.slave.setReal([self.vr[k] for k in real], list(real.values()))
            if self.integers:
                self.slave.setInteger([self.vr[k] for k in self.integers],
                                      list(self.integers.values()))
            self.slave.exitInitializationMode()
        except (FmuError, *ENVIRONMENT_ERRORS):
            self.close()
            raise
        except Exception as exc:
            self.close()
            raise FmuError(f"FMU initialization failed: {exc}") from exc

    def _make_callbacks(self):  # -> fmpy.fmi2.fmi2CallbackFunctions
        """FMI callbacks whose logger records the FMU's messages in :attr:`log` (last 50)."""
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        def logger(env, instance, status, category, message) -> None:  # noqa: ANN001
            text = (message or b"").decode("utf-8", "replace")
            cat = (category or b"").decode("utf-8", "replace")
            self.log.append(f"[{cat}] {text}")
            del self.log[:-50]

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        return cb

    def _fast_io(self) -> None:
        """Preallocated arguments of the per-step calls: the value references as C arrays
        and the values in numpy buffers the C calls write into (no list per call)."""
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference

        n = len(self._vr_all)
        self._c_vr_all = (fmi2ValueReference * n)(*self._vr_all)
        self._c_vr_tau = (fmi2ValueReference * 2)(*self._vr_tau)
        self._values = np.zeros(n)
        self._c_values = self._values.ctypes.data_as(ctypes.POINTER(fmi2Real))
        self._tau = (fmi2Real * 2)()  # the torques of the next doStep (a C array)
        # own function objects without argtypes (the arguments are C objects already; saves
        # the conversion, about 1 us per call)
        dll = self.slave.dll
        self._get_real, self._set_real, self._do_step = (
            dll["fmi2GetReal"], dll["fmi2SetReal"], dll["fmi2DoStep"])
        for fn in (self._get_real, self._set_real, self._do_step):
            fn.restype = ctypes.c_int
        self._n_all = ctypes.c_size_t(n)
        self._n_tau = ctypes.c_size_t(2)
        self._h = ctypes.c_double(self.Ts)
        self._c_t = ctypes.c_double(0.0)  # the doStep's start time (its value set per step)
        self._true = ctypes.c_int(1)
        n_y = len(self._vr_y)
        self._views = (self._values[:n_y], self._values[n_y:n_y + 2], self._values[n_y + 2:])

    def read(self) -> tuple[Array, Array, Array]:
        """Current ``(y, C, x)``: y (n_y,) = [u1, u18, q1, q2] [rad]; C (2,) = (xC, yC) [m];
        x (2 n_u + 4,) full state in the paper's order. One fmi2GetReal for all of them; the
        arrays are views of one buffer the next :meth:`read` overwrites (copy to keep).

        Raises:
            FmuError: the FMU answered fmi2Discard, fmi2Error or fmi2Fatal.
        """
        status = self._get_real(self._component, self._c_vr_all, self._n_all, self._c_values)
        if status > 1:
            raise FmuError(f"FMU fmi2GetReal at t = {self.t:.4f} s returned "
                           f"{_STATUS.get(status, f'status {status}')}.{self._last_log()}")
        return self._views

    def step(self, tau: Array | tuple[float, float]) -> None:
        """Hold ``tau`` (2,) [N m] (an array or two floats) over one communication step and
        advance.

        Raises:
            FmuError: the FMU answered fmi2Discard, fmi2Error or fmi2Fatal.
        """
        self._set_tau(tau, self.t)
        c_t = self._c_t
        c_t.value = self.t
        status = self._do_step(self._component, c_t, self._h, self._true)
        if status > 1:
            raise FmuError(f"FMU fmi2DoStep at t = {self.t:.4f} s (step {self.Ts:g} s) "
                           f"returned {_STATUS.get(status, f'status {status}')}."
                           f"{self._last_log()}")
        self.t += self.Ts

    def step_split(self, before: tuple[float, float], after: tuple[float, float],
                   f: float) -> None:
        """One communication step ``Ts`` with a torque switch ``f`` [s] after its start:
        ``before`` (2,) [N m] over ``[t, t + f)``, ``after`` over ``[t + f, t + Ts)``; two
        ``doStep`` calls (of ``f`` and ``Ts - f``) with the torques set before each, or one
        :meth:`step` when ``f <= 0`` (``after`` throughout) or ``f >= Ts`` (``before``). The
        step ends at the same time as :meth:`step`'s.

        Raises:
            FmuError: the FMU answered fmi2Discard, fmi2Error or fmi2Fatal.
        """
        if f <= 0.0:
            self.step(after)
            return
        if f >= self.Ts:
            self.step(before)
            return
        t, t_end = self.t, self.t + self.Ts
        self._advance(before, t, f)
        self._advance(after, t + f, t_end - (t + f))
        self.t = t_end

    def _set_tau(self, tau: Array | tuple[float, float], t: float) -> None:
        """Set the torques ``tau`` (2,) [N m] of the next ``doStep`` (at time ``t`` [s], for
        the message).

        Raises:
            FmuError: the FMU answered fmi2Discard, fmi2Error or fmi2Fatal.
        """
        u = self._tau
        u[0], u[1] = tau
        status = self._set_real(self._component, self._c_vr_tau, self._n_tau, u)
        if status > 1:
            raise FmuError(f"FMU fmi2SetReal of tau1, tau2 = {u[0]:.6g}, {u[1]:.6g} N m at "
                           f"t = {t:.4f} s returned "
                           f"{_STATUS.get(status, f'status {status}')}.{self._last_log()}")

    def _advance(self, tau: tuple[float, float], t: float, h: float) -> None:
        """Set ``tau`` and ``doStep`` from ``t`` over ``h`` [s] (``self.t`` is not moved)."""
        self._set_tau(tau, t)
        status = self._do_step(self._component, ctypes.c_double(t), ctypes.c_double(h),
                               self._true)
        if status > 1:
            raise FmuError(f"FMU fmi2DoStep at t = {t:.6f} s (step {h:g} s) returned "
                           f"{_STATUS.get(status, f'status {status}')}.{self._last_log()}")

    def _last_log(self) -> str:
        """`` FMU log: <last message>`` or empty."""
        return f" FMU log: {self.log[-1]}" if self.log else ""

    def close(self) -> None:
        """Terminate and free the instance (idempotent). The extracted files stay for the
        next instance of this FMU in the process (``cosim.fmu_unpack``)."""
        if self._alive:
            try:
                self.slave.terminate()
            except Exception:  # noqa: S110 - a failed instance may refuse terminate
                pass
            try:
                self.slave.freeInstance()
            except Exception:  # noqa: S110
                pass
            self._alive = False

    def info(self) -> dict[str, Any]:
        """GUID, generation date, content hash of the FMU and the unit of each u[i]."""
        md = self.unpacked
        units = {v.name: v.unit for v in md.variables}
        return {"path": str(self.path), "guid": md.guid, "generated": md.generated,
                "sha256": md.sha256,
                "dof_units": [units.get(f"u[{i + 1}]") or "" for i in range(self.n_u)]}
