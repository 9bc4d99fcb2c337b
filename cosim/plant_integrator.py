"""The plant FMU's integrator settings of a run: the FMU's own defaults unless a run sets them.

The FMU's defaults (``integrator_tol`` 5e-8 and a substep acceptance threshold
``integrator_hmin`` of 0.1 ms on the default mesh, smaller on finer meshes:
``fmu_build.interface.integrator_defaults``, docs/fmu.md) are chosen by the open-loop accuracy
bar of the impulse test, and every run keeps them unless it sets ``plant_integrator_tol`` or
``plant_integrator_hmin`` (each < 0 by default: the FMU's value;
:func:`cosim.master.integrator_parameters` turns them into the instance's parameters). What
other values cost and gain in the closed loop is measured in docs/fmu.md ("Looser settings in
the closed loop"): a looser tolerance makes the loop faster (``plant_integrator_tol=1e-6``:
the paper's joint test at about twice the speed), at an accuracy that is enough for some
figures and not for others.
"""

from __future__ import annotations

from fmu_build.interface import HMIN_RANGE, TOL_RANGE

#: Setting -> (FMU parameter set on the plant's instance, its accepted range).
SETTINGS: dict[str, tuple[str, tuple[float, float]]] = {
    "plant_integrator_tol": ("integrator_tol", TOL_RANGE),
    "plant_integrator_hmin": ("integrator_hmin", HMIN_RANGE),
}


def problem(value: float, accepted: tuple[float, float]) -> str | None:
    """Why ``value`` of one of :data:`SETTINGS` cannot be used (it is < 0, or in ``accepted``),
    or None."""
    if value < 0 or accepted[0] <= value <= accepted[1]:
        return None
    return f"must be < 0 (the FMU's default) or in [{accepted[0]:g}, {accepted[1]:g}]"

