"""The state layout of the plant, derived from the mesh: the one place that knows where things sit.

The state of every formulation is ``x = [udot (n_u); qdot (2); u (n_u); q (2)]`` (m, rad and their
rates), with ``n_u`` the number of free elastic DOFs of the mesh (18 for the default 1,2,2,1 mesh).
The two strain-gauge sites are the elastic rotation at the tip (B end) of link 1, ``theta_B(1)``,
and at the tip (D end) of link 4, ``theta_D(4)``; on the default mesh they are u1 and u18. The
measured outputs are ``y = [u_gauge1, u_gauge2, q1, q2]``.

Every layer (generated C, FMU wrapper, master, recorder, observer, scheduling, tests) takes its
indices from :class:`StateLayout`; none writes a state index or a DOF count of its own.

Example::

    from fmu_build.model.layout import layout_for
    lay = layout_for((1, 2, 2, 1))
    lay.n_x            # 40
    x[lay.q]           # the two crank angles
    x[lay.y_index]     # measured outputs (4,)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from fmu_build.model.mesh import DEFAULT_ELEMENTS, Mesh, make_mesh

#: Labels (see :mod:`fmu_build.model.mesh`) of the two strain-gauge sites, in output order.
GAUGE_LABELS: tuple[str, str] = ("theta_B(1)", "theta_D(4)")
#: Number of rigid DOFs (crank angles q1, q2).
N_Q = 2


@dataclass(frozen=True)
class StateLayout:
    """Where each part of the state sits, for one mesh.

    Attributes:
        mesh: the mesh the layout is derived from.
        n_u: number of free elastic DOFs.
        gauge_u: 0-based indices in ``u`` of the two strain-gauge DOFs.
    """

    mesh: Mesh
    n_u: int
    gauge_u: tuple[int, int]

    # sizes ---------------------------------------------------------------------------------
    @property
    def n_q(self) -> int:
        """Number of rigid DOFs (the two crank angles)."""
        return N_Q

    @property
    def n_z(self) -> int:
        """Number of second-order DOFs ``z = [u; q]``."""
        return self.n_u + N_Q

    @property
    def n_x(self) -> int:
        """Number of states."""
        return 2 * self.n_z

    @property
    def n_y(self) -> int:
        """Number of measured outputs."""
        return 2 + N_Q

    # blocks of x ---------------------------------------------------------------------------
    @property
    def ud(self) -> slice:
        """Elastic velocities in ``x`` (n_u,)."""
        return slice(0, self.n_u)

    @property
    def qd(self) -> slice:
        """Crank angular velocities in ``x`` (2,)."""
        return slice(self.n_u, self.n_z)

    @property
    def zd(self) -> slice:
        """All velocities ``[udot; qdot]`` in ``x`` (n_z,)."""
        return slice(0, self.n_z)

    @property
    def u(self) -> slice:
        """Elastic displacements in ``x`` (n_u,)."""
        return slice(self.n_z, self.n_z + self.n_u)

    @property
    def q(self) -> slice:
        """Crank angles in ``x`` (2,)."""
        return slice(self.n_z + self.n_u, self.n_x)

    @property
    def z(self) -> slice:
        """All positions ``[u; q]`` in ``x`` (n_z,)."""
        return slice(self.n_z, self.n_x)

    # points of interest --------------------------------------------------------------------
    @property
    def gauge_x(self) -> tuple[int, int]:
        """Indices in ``x`` of the two strain-gauge rotations."""
        return (self.n_z + self.gauge_u[0], self.n_z + self.gauge_u[1])

    @property
    def gauge_names(self) -> tuple[str, str]:
        """Variable names of the two gauge DOFs (``u1``, ``u18`` on the default mesh)."""
        return (f"u{self.gauge_u[0] + 1}", f"u{self.gauge_u[1] + 1}")

    @property
    def y_index(self) -> np.ndarray:
        """Indices in ``x`` of the measured outputs ``[gauge1, gauge2, q1, q2]`` (4,) int."""
        q0 = self.q.start
        return np.array([*self.gauge_x, q0, q0 + 1], dtype=int)

    @property
    def output_names(self) -> tuple[str, str, str, str]:
        """Names of the measured outputs, in the order of :attr:`y_index`."""
        return (*self.gauge_names, "q1", "q2")

    def u_names(self) -> tuple[str, ...]:
        """Names ``u1..u<n_u>`` of the elastic DOFs."""
        return tuple(f"u{i + 1}" for i in range(self.n_u))

    def fmu_state_names(self) -> tuple[str, ...]:
        """The FMU's variable names of the state entries, in the order of ``x`` (n_x,)."""
        names = [""] * self.n_x
        for block, fmt in ((self.ud, "ud[{}]"), (self.u, "u[{}]")):
            for i, k in enumerate(range(block.start, block.stop)):
                names[k] = fmt.format(i + 1)
        for block, stem in ((self.qd, "qd"), (self.q, "q")):
            for i, k in enumerate(range(block.start, block.stop)):
                names[k] = f"{stem}{i + 1}"
        return tuple(names)

    # helpers -------------------------------------------------------------------------------
    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(udot, qdot, u, q)`` views of a state ``x`` of shape (..., n_x)."""
        x = np.asarray(x)
        self._check(x)
        return x[..., self.ud], x[..., self.qd], x[..., self.u], x[..., self.q]

    def join(self, udot: np.ndarray | None = None, qdot: np.ndarray | None = None,
             u: np.ndarray | None = None, q: np.ndarray | None = None) -> np.ndarray:
        """Assemble a state (n_x,) from its parts; a part left out is zero."""
        x = np.zeros(self.n_x)
        for part, sl, n in ((udot, self.ud, self.n_u), (qdot, self.qd, N_Q),
                            (u, self.u, self.n_u), (q, self.q, N_Q)):
            if part is not None:
                arr = np.asarray(part, dtype=float).reshape(-1)
                if arr.size != n:
                    raise ValueError(f"state part of size {arr.size}, expected {n}")
                x[sl] = arr
        return x

    def outputs(self, x: np.ndarray) -> np.ndarray:
        """Measured outputs ``[gauge1, gauge2, q1, q2]`` of a state (..., n_x) -> (..., 4)."""
        x = np.asarray(x)
        self._check(x)
        return x[..., self.y_index]

    def _check(self, x: np.ndarray) -> None:
        if x.shape[-1] != self.n_x:
            raise ValueError(f"state of length {x.shape[-1]} does not fit the mesh "
                             f"{','.join(map(str, self.mesh.elements))} ({self.n_x} states)")

    def c_defines(self, prefix: str = "FFB_") -> str:
        """The layout as C preprocessor definitions (0-based offsets into x)."""
        rows = [
            ("N_U", self.n_u), ("N_Q", N_Q), ("N_Z", self.n_z), ("N_X", self.n_x),
            ("N_Y", self.n_y),
            ("X_UD", self.ud.start), ("X_QD", self.qd.start), ("X_U", self.u.start),
            ("X_Q", self.q.start),
            ("U_GAUGE1", self.gauge_u[0]), ("U_GAUGE2", self.gauge_u[1]),
            ("X_GAUGE1", self.gauge_x[0]), ("X_GAUGE2", self.gauge_x[1]),
        ]
        return "\n".join(f"#define {prefix}{name} {value}" for name, value in rows) + "\n"


def state_map(plant: StateLayout, model: StateLayout) -> np.ndarray:
    """Where each state of ``model`` sits in a state of ``plant`` (another mesh of the same
    mechanism): (model.n_x,) int indices into the plant's ``x``, -1 where the plant has no DOF
    at that physical point (:meth:`Mesh.point`). ``x_model = x_plant[map]`` where map >= 0;
    identity for equal meshes. On nested refinements (1,2,2,1 -> 2,2,2,2 -> 4,4,4,4) every
    model DOF has its plant counterpart; the gauges and the crank angles always have."""
    where = {plant.mesh.point(lab): i for i, lab in enumerate(plant.mesh.labels)}
    u_map = [where.get(model.mesh.point(lab), -1) for lab in model.mesh.labels]
    out = np.full(model.n_x, -1, dtype=int)
    for p_block, m_block in ((plant.ud, model.ud), (plant.u, model.u)):
        for j, i in enumerate(u_map):
            if i >= 0:
                out[m_block.start + j] = p_block.start + i
    for p_block, m_block in ((plant.qd, model.qd), (plant.q, model.q)):
        out[m_block] = np.arange(p_block.start, p_block.stop)
    return out


def layout_of(mesh: Mesh) -> StateLayout:
    """The state layout of ``mesh``."""
    gauge = (mesh.index(GAUGE_LABELS[0]), mesh.index(GAUGE_LABELS[1]))
    return StateLayout(mesh=mesh, n_u=mesh.n_u, gauge_u=gauge)


@lru_cache(maxsize=32)
def layout_for(elements: tuple[int, ...] = DEFAULT_ELEMENTS) -> StateLayout:
    """The state layout of the mesh with ``elements`` = (n1, n2, n3, n4) beam elements per link."""
    return layout_of(make_mesh(tuple(int(n) for n in elements)))


#: Layout of the default mesh (1, 2, 2, 1): n_u = 18, n_x = 40.
DEFAULT_LAYOUT: StateLayout = layout_for(DEFAULT_ELEMENTS)
