"""The outcome of one co-simulation run, apart from the loop that makes it and the files that
show it (``cosim.master`` makes a :class:`RunResult`; ``cosim.outputs``, ``cosim.plots``, the
runner and the cache read it; none of them imports another through it).

A run ends in one of two *outcomes of the simulation*: ``"ok"`` (it reached its end) or
``"failed"`` with a :data:`FAILURES` kind (the FMU refused a step, the loop diverged, ...). Both
are a deterministic function of the settings and the code, so both may be cached. An exception
of the machine (:data:`ENVIRONMENT_ERRORS`, or an interrupt) is not an outcome: it propagates out
of the run and is never cached.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from cosim.trajectories import Array
from fmu_build.model.layout import DEFAULT_LAYOUT, StateLayout

#: Outcomes of a run (``RunResult.status``).
STATUSES: tuple[str, ...] = ("ok", "failed")

#: Kinds of run failure (``RunResult.failure`` of a failed run), each a result of the simulation:
#: the FMU answered fmi2Discard/fmi2Error (``fmu``), the observer estimate left its bound or is
#: not finite (``observer``), the closed loop left its bounds (``diverged``), the controller
#: raised (``controller``), the QP solver failed repeatedly (``solver``).
FAILURES: tuple[str, ...] = ("fmu", "observer", "diverged", "controller", "solver")

#: Exceptions of the machine a run is on, not of the simulation (disk full, out of memory, a
#: missing file): they end the run with an exception, are never turned into a failed run and are
#: never cached. ``KeyboardInterrupt`` is not an ``Exception`` and propagates as well.
ENVIRONMENT_ERRORS: tuple[type[BaseException], ...] = (OSError, MemoryError)


@dataclass
class RunResult:
    """Outcome of ``cosim.master.run``.

    Attributes:
        settings: the settings of the run (``cosim.settings.Settings``).
        status: ``"ok"`` or ``"failed"`` (:data:`STATUSES`), or ``"interrupted"`` when a stop
            request (SIGINT/SIGTERM, ``cosim.stop``) ended the run: not an outcome of the
            simulation, never cached (``failure`` is then ``"interrupted"`` too).
        failure: failure kind (:data:`FAILURES`) or None. message: human-readable outcome.
        columns: recorded signal names (``t`` first). data: (rows, columns) array.
        merit: figures of merit. meta: versions, FMU hash, wall times, real-time figures.
        layout: state layout of the plant the run used (``true_*``/``est_*`` columns).
    """

    settings: Any
    status: str
    failure: str | None
    message: str
    columns: list[str]
    data: Array
    merit: dict[str, Any]
    meta: dict[str, Any] = field(default_factory=dict)
    layout: StateLayout = DEFAULT_LAYOUT

    @property
    def ok(self) -> bool:
        """True if the run reached its end."""
        return self.status == "ok"

    def signals(self) -> dict[str, Array]:
        """Column name -> (rows,) array."""
        return {c: self.data[:, i] for i, c in enumerate(self.columns)}
