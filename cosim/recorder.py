"""Preallocated per-step signal record of a run; truncated to what was reached on failure.

The state columns follow the plant's :class:`~fmu_build.model.layout.StateLayout`
(``x = [udot; qdot; u; q]``), the measured ones its output names (``u1, u18, q1, q2`` on the
default mesh).
"""

from __future__ import annotations

import numpy as np

from cosim.trajectories import Array
from fmu_build.model.layout import DEFAULT_LAYOUT, StateLayout


def state_labels(layout: StateLayout = DEFAULT_LAYOUT) -> list[str]:
    """Names of the ``n_x`` states in the layout's order [ud1..udn, qd1, qd2, u1..un, q1, q2]."""
    u = list(layout.u_names())
    labels = [""] * layout.n_x
    for sl, names in ((layout.ud, [f"ud{n[1:]}" for n in u]),
                      (layout.qd, [f"qd{i + 1}" for i in range(layout.n_q)]),
                      (layout.u, u), (layout.q, [f"q{i + 1}" for i in range(layout.n_q)])):
        labels[sl] = names
    return labels


def column_groups(layout: StateLayout = DEFAULT_LAYOUT) -> dict[str, list[str]]:
    """Signal groups (group -> column names) in CSV order; ``t`` comes first."""
    st = state_labels(layout)
    g1, g2 = layout.gauge_names
    return {
        "time": ["t"],
        "reference": ["q1D", "q2D", "qd1D", "qd2D", "qdd1D", "qdd2D", "xCD", "yCD"],
        "measured": [f"meas_{n}" for n in layout.output_names],
        "end_effector": ["xC", "yC", "ee_error", "path_error"],
        "torque": ["tau1", "tau2", "tau1_applied", "tau2_applied"],
        "true_state": [f"true_{c}" for c in st],
        "estimate": [f"est_{c}" for c in st],
        "disturbance_estimate": [f"dist_{g1}_int", f"dist_{g2}_int", "dist_tau1", "dist_tau2"],
        "timing": ["t_controller", "t_controller_cpu", "t_observer", "t_mpc", "t_fmu",
                   "mpc_iterations", "mpc_ok", "design_index", "deadline_miss"],
        # the torque as it acted over [t_k, t_k+1): tau_held on [t_k, t_switch), then
        # tau_applied (cosim.master.actuation_columns)
        "actuation": ["actuation_delay", "t_switch", "tau1_held", "tau2_held"],
    }


class Recorder:
    """Rows ``k = 0..N`` of every signal; :meth:`arrays` returns the rows filled so far.

    Args:
        n_rows: N + 1. layout: state layout of the plant (the default mesh's unless given).
    """

    def __init__(self, n_rows: int, layout: StateLayout = DEFAULT_LAYOUT) -> None:
        self.groups = column_groups(layout)
        self.columns = [c for g in self.groups.values() for c in g]
        self.index = {c: i for i, c in enumerate(self.columns)}
        self.data = np.full((n_rows, len(self.columns)), np.nan)
        self.rows = 0
        self._slices: dict[str, slice] = {}
        i = 0
        for g, cols in self.groups.items():
            self._slices[g] = slice(i, i + len(cols))
            i += len(cols)

    def group_slice(self, group: str) -> slice:
        """Columns of ``group`` in :attr:`data`."""
        return self._slices[group]

    def row(self, k: int) -> Array:
        """Row ``k`` (a view to write into; counts as reached)."""
        if k + 1 > self.rows:
            self.rows = k + 1
        return self.data[k]

    def put(self, k: int, group: str, values: Array | float) -> None:
        """Write ``values`` into row ``k`` of ``group`` (scalar groups accept floats)."""
        self.data[k, self._slices[group]] = values
        if k + 1 > self.rows:
            self.rows = k + 1

    def set(self, k: int, column: str, value: float) -> None:
        """Write one column of row ``k``."""
        self.data[k, self.index[column]] = value
        if k + 1 > self.rows:
            self.rows = k + 1

    def arrays(self) -> dict[str, Array]:
        """Column name -> (rows,) array of the rows filled so far (views)."""
        d = self.data[:self.rows]
        return {c: d[:, i] for i, c in enumerate(self.columns)}

    def matrix(self) -> Array:
        """(rows, columns) array of the rows filled so far."""
        return self.data[:self.rows]
