"""The plant's continuous-time linear model, as the controller receives it.

The type is the model's own :class:`fmu_build.model.linear.LinearModel` (``F, G, H`` in
deviations from ``x_e, tau_e``, with the mesh's state layout); this module only adds
:func:`plant_model`, the linearization of the project's plant at a pose, for any mesh and
formulation. Units: elastic coordinates ``u`` in m or rad, ``q`` in rad, derivatives per second,
torques in N m. Angles ``q`` are absolute everywhere outside the deviation arithmetic.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from fmu_build.model.layout import StateLayout
from fmu_build.model.linear import Array, LinearModel
from fmu_build.model.mesh import DEFAULT_ELEMENTS

if TYPE_CHECKING:
    from fmu_build.model.params import Params

__all__ = ["Array", "LinearModel", "output_slices", "plant_model"]


def plant_model(q_e: Array | None = None, params: Params | None = None,
                elements: tuple[int, ...] = DEFAULT_ELEMENTS,
                formulation: str = "erls") -> LinearModel:
    """Linearize the project's plant (``fmu_build.model.plant``) at rest at pose ``q_e``.

    Args:
        q_e: (2,) crank angles [rad], or None for the home pose.
        params: the plant parameters, or None for the nominal ones.
        elements: beam elements per link (n1, n2, n3, n4) of the mesh.
        formulation: the plant's formulation (the linearization at rest is the same for all).
    """
    from fmu_build.model.plant import Plant  # lazily: the controller works without the plant

    return Plant(tuple(elements), formulation).linearize(q_e=q_e, params=params)


def output_slices(layout: StateLayout) -> tuple[slice, slice]:
    """Positions in the measured outputs ``y`` (order of ``layout.y_index``) of the strain
    gauges and of the crank angles: ``(gauges, q)``."""
    n_gauges = len(layout.gauge_x)
    return slice(0, n_gauges), slice(n_gauges, layout.n_y)
