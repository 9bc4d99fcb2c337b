"""Numeric Python API of the plant, evaluated from the one symbolic definition.

Shapes (default mesh, n = 18 elastic DOFs): state ``x`` (40,) = [udot (n), qdot (2), u (n), q (2)]
in m, rad and their rates; torques ``tau`` (2,) in N.m; mass matrix (20, 20).

Example::

    from fmu_build.model.plant import Plant, Params, home_q
    plant = Plant()                      # formulation "erls", mesh (1, 2, 2, 1)
    x0 = plant.state(q=home_q())
    xdot = plant.rhs(x0, [0.5, 0.0])
    lin = plant.linearize()              # F_lin, G_lin, H_lin at home
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import scipy.linalg as sla

from fmu_build.model import formulations
from fmu_build.model.kinematics import forward_kinematics, home_q, inverse_kinematics  # noqa: F401
from fmu_build.model.layout import StateLayout, layout_of
from fmu_build.model.linear import LinearModel
from fmu_build.model.mesh import DEFAULT_ELEMENTS, Mesh
from fmu_build.model.params import DEFAULT_PARAMS, Params
from fmu_build.model.symbolic import symbolic_model

__all__ = [
    "LinearModel", "Params", "Plant", "forward_kinematics", "home_q", "inverse_kinematics", "rhs",
]




class Plant:
    """The nonlinear ERLS-FEM plant for one mesh and one formulation.

    Args:
        elements: beam elements per link (n1, n2, n3, n4); default (1, 2, 2, 1) gives 18 DOFs.
        formulation: ``"erls"`` (the paper's published equations, default) or ``"consistent"``
            (energy-consistent Lagrangian of the same kinematics).
        compiled: evaluate through the generated C compiled into a shared library (same
            results, ~50x faster calls; the first use compiles it, ~15 s, then it is cached).
    """

    def __init__(self, elements: tuple[int, ...] = DEFAULT_ELEMENTS,
                 formulation: str = "erls", compiled: bool = False) -> None:
        if formulation not in formulations.names():
            raise ValueError(f"formulation must be one of {formulations.names()}, "
                             f"got {formulation!r}")
        self.formulation = formulation
        elements = tuple(int(e) for e in elements)
        self.model = symbolic_model(elements)
        self.mesh: Mesh = self.model.mesh
        self.layout: StateLayout = layout_of(self.mesh)
        f = self.model.functions
        if compiled:
            from fmu_build.model.compiled import functions as compiled_functions

            f = {**f, **compiled_functions(elements)}
        self._mass = f[f"{formulation}_mass"]
        self._force = f[f"{formulation}_force"]
        self._massforce = f[f"{formulation}_massforce"]
        self._resjac = f[f"{formulation}_resjac"]
        self._energy = f[f"{formulation}_energy"]
        self._outputs = f["outputs"]
        self._outputs_jacobian = self.model.functions["outputs_jacobian"]

    # sizes -------------------------------------------------------------------------------
    @property
    def n_u(self) -> int:
        """Number of elastic DOFs."""
        return self.layout.n_u

    @property
    def n_z(self) -> int:
        """Number of second-order DOFs (n_u + 2)."""
        return self.layout.n_z

    @property
    def n_x(self) -> int:
        """Number of states (2 n_z)."""
        return self.layout.n_x

    # helpers -----------------------------------------------------------------------------
    def state(self, q: np.ndarray | None = None, qd: np.ndarray | None = None,
              u: np.ndarray | None = None, ud: np.ndarray | None = None) -> np.ndarray:
        """Assemble a state vector x (n_x,); missing parts are zero, q defaults to home."""
        return self.layout.join(udot=ud, qdot=qd, u=u, q=home_q() if q is None else q)

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Split x into (udot, qdot, u, q)."""
        return self.layout.split(np.asarray(x, float))

    def _check(self, x: np.ndarray, tau: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.size != self.n_x:
            raise ValueError(f"state must have {self.n_x} entries, got {x.size}")
        if tau is None:
            return (x,)
        tau = np.asarray(tau, dtype=float).reshape(-1)
        if tau.size != 2:
            raise ValueError(f"tau must have 2 entries (tau1, tau2), got {tau.size}")
        return x, tau

    # model functions ---------------------------------------------------------------------
    def mass_matrix(self, x: np.ndarray, params: Params = DEFAULT_PARAMS) -> np.ndarray:
        """Mass matrix M(x) of ``M zdd = f``, shape (n_z, n_z) [kg, kg m, kg m^2 blocks]."""
        (x,) = self._check(x)
        return np.array(self._mass(x, params._vec))

    def force(self, x: np.ndarray, tau: np.ndarray,
              params: Params = DEFAULT_PARAMS) -> np.ndarray:
        """Right-hand side f(x, tau) of ``M zdd = f``, shape (n_z,)."""
        x, tau = self._check(x, tau)
        return np.array(self._force(x, tau, params._vec)).reshape(-1)

    def accelerations(self, x: np.ndarray, tau: np.ndarray,
                      params: Params = DEFAULT_PARAMS) -> np.ndarray:
        """zdd = M^-1 f, shape (n_z,)."""
        x, tau = self._check(x, tau)
        M, f = self._massforce(x, tau, params._vec)
        return np.linalg.solve(np.asarray(M), np.asarray(f).reshape(-1))

    def rhs(self, x: np.ndarray, tau: np.ndarray, params: Params = DEFAULT_PARAMS) -> np.ndarray:
        """State derivative xdot = [zdd; zd], shape (n_x,)."""
        x, tau = self._check(x, tau)
        return np.concatenate([self.accelerations(x, tau, params), x[self.layout.zd]])

    def jacobian(self, x: np.ndarray, tau: np.ndarray,
                 params: Params = DEFAULT_PARAMS) -> np.ndarray:
        """Exact Jacobian d xdot / dx, shape (n_x, n_x), by automatic differentiation."""
        x, tau = self._check(x, tau)
        p = params._vec
        M = np.array(self._mass(x, p))
        cf = sla.cho_factor(M)
        a = sla.cho_solve(cf, np.array(self._force(x, tau, p)).reshape(-1))
        Jr = np.array(self._resjac(x, tau, a, p))
        nz = self.n_z
        top = -sla.cho_solve(cf, Jr)
        bottom = np.hstack([np.eye(nz), np.zeros((nz, nz))])
        return np.vstack([top, bottom])

    def energy(self, x: np.ndarray, params: Params = DEFAULT_PARAMS) -> float:
        """Total energy: kinetic + elastic (+ gravity potential) [J]."""
        (x,) = self._check(x)
        return float(np.asarray(self._energy(x, params._vec)).reshape(-1)[0])

    def end_effector(self, x: np.ndarray, params: Params = DEFAULT_PARAMS) -> np.ndarray:
        """End-effector position C(q) + elastic displacement of C, shape (2,) [m]."""
        (x,) = self._check(x)
        return np.array(self._outputs(x, params._vec)).reshape(2)

    def end_effector_jacobian(self, x: np.ndarray,
                              params: Params = DEFAULT_PARAMS) -> np.ndarray:
        """``d C / d x`` (2, n_x) of :meth:`end_effector` at ``x`` [m per state unit]: zero on
        the velocities, ``dC/du`` on the elastic DOFs, ``dC/dq`` [m/rad] on the crank angles
        (automatic differentiation of the one symbolic definition)."""
        (x,) = self._check(x)
        return np.array(self._outputs_jacobian(x, params._vec))

    def outputs(self, x: np.ndarray) -> np.ndarray:
        """Measured outputs y = (u1, u_n, q1, q2), shape (4,)."""
        (x,) = self._check(x)
        return x[self.output_indices()]

    def output_indices(self) -> np.ndarray:
        """Indices in x of the measured outputs (u1, u_n, q1, q2)."""
        return self.layout.y_index.copy()

    # linearization -----------------------------------------------------------------------
    def linearize(self, q_e: np.ndarray | None = None,
                  params: Params | None = None) -> LinearModel:
        """Linearized model (Eqs. 4-8) at rest at pose ``q_e`` (default home).

        ``F = [[-M^-1 D, -M^-1 K], [I, 0]]``, ``G = [M^-1 [0; I]; 0]``, with D and K the exact
        Jacobians of -f with respect to zdot and z at rest (identical for both formulations).
        ``params=None`` means the nominal parameters.
        """
        params = DEFAULT_PARAMS if params is None else params
        q_e = home_q(params) if q_e is None else np.asarray(q_e, float).reshape(2)
        x_e = self.state(q=q_e)
        lay = self.layout
        nz = lay.n_z
        p = params._vec
        M = np.array(self._mass(x_e, p))
        cf = sla.cho_factor(M)
        tau0 = np.zeros(lay.n_q)
        a = sla.cho_solve(cf, np.array(self._force(x_e, tau0, p)).reshape(-1))
        Jr = np.array(self._resjac(x_e, tau0, a, p))
        D, K = Jr[:, :nz], Jr[:, nz:]
        F = np.zeros((2 * nz, 2 * nz))
        F[:nz, :] = -sla.cho_solve(cf, Jr)
        F[nz:, :nz] = np.eye(nz)
        B = np.zeros((nz, lay.n_q))
        B[lay.n_u:, :] = np.eye(lay.n_q)  # torques act on the q rows of z = [u; q]
        G = np.zeros((2 * nz, lay.n_q))
        G[:nz, :] = sla.cho_solve(cf, B)
        H = np.zeros((lay.n_y, 2 * nz))
        H[np.arange(lay.n_y), lay.y_index] = 1.0
        return LinearModel(F=F, G=G, H=H, x_e=x_e, tau_e=np.zeros(lay.n_q), layout=lay,
                           M=M, K=K, D=D, H_ee=self.end_effector_jacobian(x_e, params),
                           ee_e=self.end_effector(x_e, params))

    def natural_frequencies(self, q_e: np.ndarray | None = None,
                            params: Params = DEFAULT_PARAMS) -> np.ndarray:
        """Undamped elastic natural frequencies [Hz] at pose q_e: eig(K_lin, M_lin) without the
        two rigid (zero) modes, ascending, shape (n_u,)."""
        lin = self.linearize(q_e, params)
        w2 = sla.eigh(0.5 * (lin.K + lin.K.T), lin.M, eigvals_only=True)
        w2 = np.sort(w2)[self.layout.n_q:]  # without the rigid (zero) modes
        return np.sqrt(np.maximum(w2, 0.0)) / (2 * np.pi)


@lru_cache(maxsize=8)
def _plant(formulation: str, elements: tuple[int, ...]) -> Plant:
    return Plant(elements, formulation)


def rhs(x: np.ndarray, tau: np.ndarray, params: Params = DEFAULT_PARAMS,
        formulation: str = "erls", elements: tuple[int, ...] = DEFAULT_ELEMENTS) -> np.ndarray:
    """State derivative xdot (n_x,) of the plant; see :meth:`Plant.rhs`."""
    return _plant(formulation, tuple(elements)).rhs(x, tau, params)
