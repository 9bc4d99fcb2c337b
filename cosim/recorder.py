"""Preallocated per-step signal record of a run; truncated to what was reached on failure."""

from __future__ import annotations

import numpy as np

from cosim.trajectories import Array

#: Elastic DOFs of the default mesh (u1..u18).
N_U = 18


def state_labels(n_u: int = N_U) -> list[str]:
    """Names of the 2 n_u + 4 states in the paper's order [ud1..udn, qd1, qd2, u1..un, q1, q2]."""
    return ([f"ud{i + 1}" for i in range(n_u)] + ["qd1", "qd2"]
            + [f"u{i + 1}" for i in range(n_u)] + ["q1", "q2"])


def column_groups(n_u: int = N_U) -> dict[str, list[str]]:
    """Signal groups (group -> column names) in CSV order; ``t`` comes first."""
    st = state_labels(n_u)
    return {
        "time": ["t"],
        "reference": ["q1D", "q2D", "qd1D", "qd2D", "qdd1D", "qdd2D", "xCD", "yCD"],
        "measured": ["meas_u1", "meas_u18", "meas_q1", "meas_q2"],
        "end_effector": ["xC", "yC", "ee_error", "path_error"],
        "torque": ["tau1", "tau2", "tau1_applied", "tau2_applied"],
        "true_state": [f"true_{c}" for c in st],
        "estimate": [f"est_{c}" for c in st],
        "disturbance_estimate": ["dist_u1_int", "dist_u18_int", "dist_tau1", "dist_tau2"],
        "timing": ["t_controller", "t_controller_cpu", "t_observer", "t_mpc", "t_fmu",
                   "mpc_iterations", "mpc_ok", "design_index", "deadline_miss"],
    }


class Recorder:
    """Rows ``k = 0..N`` of every signal; :meth:`arrays` returns the rows filled so far.

    Args:
        n_rows: N + 1. n_u: elastic DOFs (18).
    """

    def __init__(self, n_rows: int, n_u: int = N_U) -> None:
        self.groups = column_groups(n_u)
        self.columns = [c for g in self.groups.values() for c in g]
        self.index = {c: i for i, c in enumerate(self.columns)}
        self.data = np.full((n_rows, len(self.columns)), np.nan)
        self.rows = 0
        self._slices: dict[str, slice] = {}
        i = 0
        for g, cols in self.groups.items():
            self._slices[g] = slice(i, i + len(cols))
            i += len(cols)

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
