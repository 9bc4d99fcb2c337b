"""Disturbance models for offset-free estimation: integrators appended to the plant model.

Augmented state ``xa = [dx (n); d_out (no); d_in (ni)]`` (``dx`` the plant state deviation)::

    dx(k+1)    = A dx(k) + B dw(k) + B_a E_in d_in(k)    input (torque) offsets [N*m]
    d_out(k+1) = d_out(k) + noise                          output offsets (y units)
    d_in(k+1)  = d_in(k)  + noise
    dy(k)      = C dx(k) + E_out d_out(k)

``B_a`` is ``B`` unless the model has an actuation delay or a drive (then the offset acts on the
applied torque, :attr:`DiscreteModel.B_applied`, not on the held commands). ``E_out`` selects
the measured outputs that get an integrated-white-noise disturbance (MATLAB MPC Toolbox's
default output disturbance), ``E_in`` the torques that get an integrated input
disturbance. An integrator is only useful if the augmented pair stays observable; the new modes
sit at eigenvalue 1, so the check is the PBH test there. On the five-bar, integrators on the
q outputs fail it (q already is the sum of qdot: an offset on q is indistinguishable from a
shifted q), so the default is integrators on u1, u18 plus the two torque offsets.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pycontroller.linear_model import Array
from pycontroller.prediction import DiscreteModel
from pycontroller.structure import PBH_TOL, unobservable_at


class UnobservableDisturbanceError(ValueError):
    """The requested disturbance integrators make the augmented model unobservable."""


@dataclass(frozen=True)
class DisturbanceSettings:
    """Which integrators to add.

    Attributes:
        output_integrators: indices into ``y = [u1, u18, q1, q2]`` with an integrated output
            disturbance, or ``"auto"``: MATLAB-like, try each output in order and keep it only
            if the augmented model stays observable. Default ``(0, 1)``: u1, u18.
        input_integrators: torque channels with an integrated input disturbance; default
            ``(0, 1)``.
        enabled: master switch; False gives the plain plant model.
    """

    output_integrators: tuple[int, ...] | str = (0, 1)
    input_integrators: tuple[int, ...] = (0, 1)
    enabled: bool = True


@dataclass(frozen=True)
class AugmentedModel:
    """Plant model plus disturbance integrators, in deviations (see module docstring).

    Attributes:
        A: (na, na), B: (na, m), C: (p, na) augmented matrices.
        base: the plant's :class:`DiscreteModel` (holds ``x_e``, ``tau_e``, ``y_e``, ``Ts``).
        output_idx: outputs with an integrator, input_idx: torques with an integrator.
        Cz: (nz, na) controlled outputs of the MPC when they are not the measured ones:
            ``[C; C_ee 0]`` (measured outputs, then the end effector, see
            :func:`with_end_effector`); None: the MPC controls ``y`` (``C``).
    """

    A: Array
    B: Array
    C: Array
    base: DiscreteModel
    output_idx: tuple[int, ...]
    input_idx: tuple[int, ...]
    Cz: Array | None = None

    @property
    def C_ctrl(self) -> Array:
        """(nz, na) the MPC's controlled outputs ``z - z_e = C_ctrl xa``."""
        return self.C if self.Cz is None else self.Cz

    @property
    def z_e(self) -> Array:
        """(nz,) controlled outputs at the linearization point (absolute)."""
        if self.Cz is None:
            return self.base.y_e
        assert self.base.ee_e is not None
        return np.concatenate([self.base.y_e, self.base.ee_e])

    @property
    def has_end_effector(self) -> bool:
        """Whether the controlled outputs include the end effector."""
        return self.Cz is not None

    @property
    def n_plant(self) -> int:
        """Plant states ``n``."""
        return self.base.n_states

    @property
    def n_aug(self) -> int:
        """Augmented states ``na = n + no + ni``."""
        return self.A.shape[0]


def with_end_effector(model: AugmentedModel) -> AugmentedModel:
    """``model`` with the end effector appended to its controlled outputs:
    ``z = [y; C]`` (nz = p + 2), ``Cz = [C; C_ee 0]`` (the disturbance states do not move the
    end effector; an input disturbance does, through the plant state).

    Raises:
        ValueError: the model has no end-effector rows (a stand-in model).
    """
    C_ee = model.base.C_ee
    if C_ee is None:
        raise ValueError("the model has no end-effector rows (LinearModel.H_ee)")
    rows = np.zeros((C_ee.shape[0], model.n_aug))
    rows[:, :model.n_plant] = C_ee
    return replace(model, Cz=np.vstack([model.C, rows]))


def _build(dm: DiscreteModel, out_idx: tuple[int, ...],
           in_idx: tuple[int, ...]) -> tuple[Array, Array, Array]:
    n, m, p = dm.n_states, dm.n_inputs, dm.n_outputs
    no, ni = len(out_idx), len(in_idx)
    na = n + no + ni
    A = np.eye(na)
    A[:n, :n] = dm.A
    B = np.zeros((na, m))
    B[:n] = dm.B
    C = np.zeros((p, na))
    C[:, :n] = dm.C
    for j, i in enumerate(out_idx):
        C[i, n + j] = 1.0
    B_in = dm.B if dm.B_applied is None else dm.B_applied  # offsets on the applied torque
    for j, i in enumerate(in_idx):
        A[:n, n + no + j] = B_in[:, i]
    return A, B, C


def _check_indices(idx: tuple[int, ...], size: int, what: str) -> tuple[int, ...]:
    idx = tuple(int(i) for i in idx)
    if len(set(idx)) != len(idx) or any(i < 0 or i >= size for i in idx):
        raise ValueError(f"{what} indices {idx} must be distinct and in [0, {size})")
    return idx


def augment(dm: DiscreteModel, settings: DisturbanceSettings,
            output_names: tuple[str, ...] | None = None,
            tol: float = PBH_TOL) -> AugmentedModel:
    """Append the disturbance integrators of ``settings`` to ``dm``.

    ``output_names`` (for messages) default to the layout's output names (``u1, u18, q1, q2``
    on the default mesh), or ``y0, y1, ...`` for a model without a layout.

    Raises:
        UnobservableDisturbanceError: the augmented pair is unobservable at eigenvalue 1; the
            message names the integrators that are unobservable on their own.
    """
    if not settings.enabled:
        return AugmentedModel(dm.A.copy(), dm.B.copy(), dm.C.copy(), dm, (), ())
    in_idx = _check_indices(settings.input_integrators, dm.n_inputs, "input_integrators")
    if output_names is None and dm.layout is not None:
        output_names = dm.layout.output_names
    names = output_names if output_names is not None and len(output_names) == dm.n_outputs \
        else tuple(f"y{i}" for i in range(dm.n_outputs))
    if isinstance(settings.output_integrators, str):
        if settings.output_integrators != "auto":
            raise ValueError("output_integrators must be a tuple of indices or 'auto'")
        A, _, C = _build(dm, (), in_idx)
        if unobservable_at(A, C, 1.0, tol):
            raise UnobservableDisturbanceError(
                f"input integrators {in_idx} alone make the model unobservable")
        chosen: tuple[int, ...] = ()
        for i in range(dm.n_outputs):
            A, _, C = _build(dm, (*chosen, i), in_idx)
            if not unobservable_at(A, C, 1.0, tol):
                chosen = (*chosen, i)
        out_idx = chosen
    else:
        out_idx = _check_indices(settings.output_integrators, dm.n_outputs,
                                 "output_integrators")
    A, B, C = _build(dm, out_idx, in_idx)
    if unobservable_at(A, C, 1.0, tol):
        culprits = [names[i] for i in out_idx
                    if unobservable_at(*_build(dm, (i,), ())[::2], 1.0, tol)]
        hint = (f" integrators on {', '.join(culprits)} are unobservable on their own"
                if culprits else " the combination of integrators is unobservable")
        raise UnobservableDisturbanceError(
            f"disturbance model (output integrators on {[names[i] for i in out_idx]}, input "
            f"integrators on torques {list(in_idx)}) is unobservable at eigenvalue 1:{hint}. "
            "On the five-bar q = sum of qdot, so an offset on q1/q2 cannot be told apart from q; "
            "use integrators on u1, u18 and input (torque) integrators, or output_integrators="
            "'auto'.")
    return AugmentedModel(A, B, C, dm, out_idx, in_idx)
