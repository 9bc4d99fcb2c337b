"""Kalman state observer (paper, section 3.2, Eq. 9) on ``filterpy``'s ``KalmanFilter``.

The filter runs on the augmented model of :mod:`pycontroller.disturbance` in deviations from
the current model's linearization point; the *estimate handed out* is absolute (physical
coordinates, ``q`` as absolute angles), so the model can be swapped at run time without a jump:
``x_abs = x_e_old + dx_old = x_e_new + dx_new``.

Time convention, one call per control period ``k``::

    predict:  xa(k|k-1) = A xa(k-1|k-1) + B (w(k-1) - tau_e)   (w(k-1): the torque actually
                                                                 applied over [k-1, k])
    update:   xa(k|k)   = xa(k|k-1) + K (y(k) - y_e - C xa(k|k-1))

Steady-state mode (default, the paper's asymptotic estimator): ``K`` from the a-priori
covariance of ``scipy.linalg.solve_discrete_are``; the step is filterpy's
``predict_steadystate`` then ``update_steadystate``, computed as one fused product
(:func:`fused_step_matrix`) on the filter's own state vector, ``kf.x`` and the innovation
``kf.y`` updated in place. Time-varying mode: filterpy's full ``predict`` / ``update``.

Noise model (all variances per sample at ``Ts``):

- process noise enters through the torques (``B Sigma_tau B^T``), default variance
  ``PSD / Ts = 1e-4 / 1e-3 = 0.1 (N m)^2`` per motor: the co-simulation's torque noise;
- each disturbance integrator is driven by white noise (random-walk increments);
- measurement noise, white, per output (switchable; off leaves a tiny floor so the Riccati
  equation stays regular).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from filterpy.kalman import KalmanFilter

from pycontroller.disturbance import AugmentedModel
from pycontroller.linear_model import Array


@dataclass(frozen=True)
class NoiseSettings:
    """Covariances of the observer's noise model (defaults documented in docs/controller.md).

    Attributes:
        torque_var: (m,) variance of white noise on each torque [(N m)^2].
        state_var: variance of white noise on every plant state (model-error allowance,
            default 0) [state units^2].
        output_disturbance_var: increment variance of each output integrator per sample
            [(y units)^2].
        input_disturbance_var: increment variance of each torque integrator per sample
            [(N m)^2].
        measurement_noise: switch of the measurement-noise model.
        measurement_std: (p,) standard deviation of the measurement noise on
            ``y = [u1, u18, q1, q2]`` [rad].
        measurement_floor_std: std used for every output when ``measurement_noise`` is off
            [rad].
    """

    torque_var: tuple[float, ...] = (0.1, 0.1)
    state_var: float = 0.0
    output_disturbance_var: float = (1.0e-6) ** 2
    input_disturbance_var: float = (1.0e-2) ** 2
    measurement_noise: bool = True
    measurement_std: tuple[float, ...] = (1.0e-5, 1.0e-5, 1.0e-5, 1.0e-5)
    measurement_floor_std: float = 1.0e-9


def noise_covariances(model: AugmentedModel, noise: NoiseSettings) -> tuple[Array, Array]:
    """Process (na, na) and measurement (p, p) covariances of ``noise`` for ``model``."""
    n, na = model.n_plant, model.n_aug
    no = len(model.output_idx)
    base = model.base
    Bp = base.B if base.B_applied is None else base.B_applied
    tv = np.asarray(noise.torque_var, dtype=float)
    if tv.shape != (Bp.shape[1],):
        raise ValueError(f"torque_var must have {Bp.shape[1]} entries")
    Q = np.zeros((na, na))
    S = noise.state_var * np.eye(n)
    S[base.n_model_states:] = 0.0  # drive and held torques: known, no model error
    Q[:n, :n] = Bp @ np.diag(tv) @ Bp.T + S
    Q[n:n + no, n:n + no] = noise.output_disturbance_var * np.eye(no)
    Q[n + no:, n + no:] = noise.input_disturbance_var * np.eye(na - n - no)
    p = model.C.shape[0]
    if noise.measurement_noise:
        std = np.asarray(noise.measurement_std, dtype=float)
        if std.shape != (p,):
            raise ValueError(f"measurement_std must have {p} entries")
    else:
        std = np.full(p, noise.measurement_floor_std)
    R = np.diag(std**2)
    return Q, R


def _filter_dare(A: Array, C: Array, Q: Array, R: Array) -> Array:
    """A-priori filter Riccati solution ``P = A P A' - A P C' (C P C' + R)^-1 C P A' + Q``.

    scipy's QZ reordering occasionally refuses the pencil as too ill-conditioned (measured:
    one pose of 13 along the joint test and some on the q1 x q2 grid with a 1e-6 rad
    measurement std). Fallbacks, in order: the same equation in diagonally balanced state
    coordinates ``x = D x~`` (powers of two from ``scipy.linalg.matrix_balance``, so exact),
    mapped back by ``P = D P~ D``; then the doubling algorithm. A relative residual of at most
    1e-6 guards the result.
    """
    try:
        return sla.solve_discrete_are(A.T, C.T, Q, R)
    except (ValueError, np.linalg.LinAlgError):
        pass
    _, (d, _) = sla.matrix_balance(A, permute=False, separate=True)
    try:
        At = A * (1.0 / d)[:, None] * d[None, :]
        Pt = sla.solve_discrete_are(At.T, (C * d[None, :]).T,
                                    Q * (1.0 / d)[:, None] * (1.0 / d)[None, :], R)
        P = Pt * d[:, None] * d[None, :]
    except (ValueError, np.linalg.LinAlgError):
        P = _filter_dare_doubling(A, C, Q, R)
    if _dare_residual(A, C, Q, R, P) > 1e-6:
        P = _filter_dare_doubling(A, C, Q, R)
    if not _dare_residual(A, C, Q, R, P) <= 1e-6:
        raise ValueError("filter Riccati equation: no accurate solution (fallback residual "
                         "too large)")
    return P


def _dare_residual(A: Array, C: Array, Q: Array, R: Array, P: Array) -> float:
    """Relative residual max|A P A' - A P C' (C P C' + R)^-1 C P A' + Q - P| / max|P|."""
    S = C @ P @ C.T + R
    res = A @ P @ A.T - A @ P @ C.T @ np.linalg.solve(S, C @ P @ A.T) + Q - P
    return float(np.abs(res).max() / max(np.abs(P).max(), 1e-300))


def _filter_dare_doubling(A: Array, C: Array, Q: Array, R: Array,
                          max_iter: int = 60) -> Array:
    """Structure-preserving doubling algorithm (Chu, Fan, Lin 2005) for the filter DARE, i.e.
    the control-form DARE with ``(a, b) = (A', C')``; no QZ. Converges quadratically, as
    ``rho(A - K C A)^(2^k)``: residual 1e-14 after 14 iterations at home."""
    n = A.shape[0]
    Ak = A.T.copy()
    Gk = C.T @ np.linalg.solve(R, C)
    Hk = Q.copy()
    eye = np.eye(n)
    for _ in range(max_iter):
        W = eye + Gk @ Hk
        WA = np.linalg.solve(W, Ak)               # (I + G H)^-1 A
        WG = np.linalg.solve(W, Gk)               # (I + G H)^-1 G
        H_new = Hk + Ak.T @ Hk @ WA
        Gk = Gk + Ak @ WG @ Ak.T
        Ak = Ak @ WA
        Gk = 0.5 * (Gk + Gk.T)
        H_new = 0.5 * (H_new + H_new.T)
        done = np.abs(H_new - Hk).max() <= 1e-15 * np.abs(H_new).max()
        Hk = H_new
        if done:
            break
    return Hk


def steady_state_gain(model: AugmentedModel, noise: NoiseSettings) -> tuple[Array, Array]:
    """Steady-state Kalman gain of the current-estimate form.

    Returns:
        ``(K, P)``: (na, p) gain for ``x(k|k) = x(k|k-1) + K (y - C x(k|k-1))`` and the
        (na, na) a-priori covariance ``P`` solving the filter DARE.

    Raises:
        ValueError (or np.linalg.LinAlgError from scipy) if no stabilizing solution exists,
        e.g. for an unobservable disturbance model: the error dynamics ``A - K C A`` are
        checked to have spectral radius < 1.
    """
    Q, R = noise_covariances(model, noise)
    A, C = model.A, model.C
    P = _filter_dare(A, C, Q, R)
    P = 0.5 * (P + P.T)
    S = C @ P @ C.T + R
    K = np.linalg.solve(S, C @ P).T
    if not np.all(np.isfinite(K)):
        raise ValueError("Kalman gain is not finite: the Riccati equation has no solution")
    rho = float(np.max(np.abs(np.linalg.eigvals(A - K @ C @ A))))
    if rho >= 1.0 - 1.0e-12:
        raise ValueError(
            f"the Riccati solution is not stabilizing (observer spectral radius {rho:.12f}); "
            "the (augmented) model is not detectable from the measured outputs")
    return K, P


def fused_step_matrix(A: Array, B: Array, C: Array, K: Array, predict: bool = True) -> Array:
    """The steady-state step as one product: ``[x(k|k); y - C x(k|k-1)] = W [x; u; z]``.

    ``x(k|k) = (I - K C)(A x + B u) + K z`` and the innovation ``z - C (A x + B u)``, with
    ``x = x(k-1|k-1)`` (na,), ``u`` the applied input deviation (m,) and ``z = y - y_e`` (p,).
    Without the predict (first step) ``A = I``, ``B = 0``.

    Returns:
        W: (na + p, na + m + p).
    """
    na, m, p = A.shape[0], B.shape[1], C.shape[0]
    if not predict:
        A, B = np.eye(na), np.zeros((na, m))
    IKC = np.eye(na) - K @ C
    W = np.empty((na + p, na + m + p))
    W[:na, :na] = IKC @ A
    W[:na, na:na + m] = IKC @ B
    W[:na, na + m:] = K
    W[na:, :na] = -C @ A
    W[na:, na:na + m] = -C @ B
    W[na:, na + m:] = np.eye(p)
    return W


class KalmanObserver:
    """Kalman observer on a filterpy ``KalmanFilter``; absolute estimates, swappable model.

    Args:
        model: augmented discrete model (deviations).
        noise: noise settings.
        time_varying: run the full Kalman recursion instead of the steady-state gain.
        x0: (n,) initial absolute plant state estimate; default the linearization state.
        gain: optional precomputed ``(K, P)`` from :func:`steady_state_gain`.
    """

    def __init__(self, model: AugmentedModel, noise: NoiseSettings | None = None,
                 time_varying: bool = False, x0: Array | None = None,
                 gain: tuple[Array, Array] | None = None) -> None:
        self.noise = noise if noise is not None else NoiseSettings()
        self.time_varying = bool(time_varying)
        na, p, m = model.n_aug, model.C.shape[0], model.B.shape[1]
        self.kf = KalmanFilter(dim_x=na, dim_z=p, dim_u=m)
        # steady-state work vector [x; u; z] and output [x(k|k); innovation]; kf.x and kf.y
        # are views into them
        self._xi = np.zeros(na + m + p)
        self._out = np.zeros(na + p)
        self._W = self._W0 = np.zeros((na + p, na + m + p))
        self._model = model
        self._install(model, gain)
        self.kf.P = self._P_ss.copy()
        self._started = False
        self._u = np.zeros((m, 1))
        self.reset(x0)

    def _install(self, model: AugmentedModel, gain: tuple[Array, Array] | None) -> None:
        K, P = gain if gain is not None else steady_state_gain(model, self.noise)
        Q, R = noise_covariances(model, self.noise)
        kf = self.kf
        kf.F, kf.B, kf.H = model.A, model.B, model.C
        kf.K, kf.Q, kf.R = K, Q, R
        self._P_ss = P
        self._model = model
        self._n = model.n_plant
        self._x_e = model.base.x_e
        # x_e, then -0.0 for the disturbances: adding -0.0 changes no number (not even the
        # sign of a zero), so one addition gives [x_abs; disturbances] (estimate_into)
        self._x_e_aug = np.concatenate([model.base.x_e, np.full(model.n_aug - self._n, -0.0)])
        # estimate_into skips the drive and held-torque states (None: none to skip)
        n_x = model.base.n_model_states
        self._record_idx = None if n_x == self._n else np.r_[0:n_x, self._n:model.n_aug]
        self._tau_e = model.base.tau_e.reshape(-1, 1)
        self._y_e = model.base.y_e.reshape(-1, 1)
        self._tau_e1 = model.base.tau_e
        self._y_e1 = model.base.y_e
        self._set_fused(model.A, model.B, K)

    def _set_fused(self, A: Array, B: Array, K: Array) -> None:
        C = self._model.C
        self._W = fused_step_matrix(A, B, C, K)
        self._W0 = fused_step_matrix(A, B, C, K, predict=False)

    def _bind_state(self, x: Array) -> None:
        """Make ``x`` (na, 1) the estimate: copied into the work vector (steady-state mode,
        ``kf.x`` a view of it) or given to the filter (time-varying mode)."""
        if self.time_varying:
            self.kf.x = x
            return
        na = self._model.n_aug
        self._xi[:na] = x[:, 0]
        self.kf.x = self._xi[:na].reshape(na, 1)
        self.kf.y = self._out[na:].reshape(-1, 1)

    @property
    def model(self) -> AugmentedModel:
        """The augmented model in use."""
        return self._model

    @property
    def started(self) -> bool:
        """True once :meth:`step` ran since construction or the last reset."""
        return self._started

    def reset(self, x0: Array | None = None, disturbances: Array | None = None,
              P0: Array | None = None) -> None:
        """Set the estimate: ``x0`` (n,) absolute plant state (or only the continuous
        model's states, the drive and held torques then at ``tau_e``), ``disturbances``
        (na - n,), and (time-varying mode) the a-priori covariance ``P0`` (na, na), default
        the steady-state one."""
        n, na = self._model.n_plant, self._model.n_aug
        x = np.zeros((na, 1))
        if x0 is not None:
            x0 = np.asarray(x0, dtype=float)
            k = self._model.base.n_model_states if x0.shape != (n,) else n
            x[:k, 0] = x0 - self._x_e[:k]
        if disturbances is not None:
            x[n:, 0] = disturbances
        self._bind_state(x)
        self.kf.P = self._P_ss.copy() if P0 is None else np.array(P0, dtype=float)
        self._started = False

    def step(self, y: Array, tau_prev: Array | None) -> Array:
        """Predict with the applied torque ``tau_prev`` (m,) [N m], correct with ``y`` (p,).

        On the first call after construction/reset, or with ``tau_prev=None``, the predict is
        skipped (the estimate is taken as ``x(k|k-1)``). Returns the (na,) deviation estimate
        ``xa(k|k)`` (a view: copy it to keep it).
        """
        if not self.time_varying:
            return self._step_fused(y, tau_prev)
        kf = self.kf
        if self._started and tau_prev is not None:
            self._u[:, 0] = tau_prev
            self._u -= self._tau_e
            if self.time_varying:
                kf.predict(u=self._u)
            else:
                kf.predict_steadystate(u=self._u)
        self._started = True
        z = np.asarray(y, dtype=float).reshape(-1, 1) - self._y_e
        if self.time_varying:
            kf.update(z)
        else:
            kf.update_steadystate(z)
        return kf.x[:, 0]

    def _step_fused(self, y: Array, tau_prev: Array | None) -> Array:
        """The steady-state step: one product with :func:`fused_step_matrix`."""
        xi, out = self._xi, self._out
        na, m = self._model.n_aug, self._tau_e1.size
        np.subtract(y, self._y_e1, out=xi[na + m:])
        if self._started and tau_prev is not None:
            np.subtract(tau_prev, self._tau_e1, out=xi[na:na + m])
            np.dot(self._W, xi, out=out)
        else:
            np.dot(self._W0, xi, out=out)
        self._started = True
        xi[:na] = out[:na]
        return xi[:na]

    @property
    def innovation(self) -> Array:
        """(p,) innovation ``y(k) - y_hat(k|k-1)`` of the last step (a view)."""
        return self.kf.y[:, 0]

    @property
    def x_dev(self) -> Array:
        """(na,) current augmented estimate in deviations from the model's ``x_e``."""
        return self.kf.x[:, 0]

    @property
    def x_abs(self) -> Array:
        """(n,) current absolute plant-state estimate (physical coordinates)."""
        return self._x_e + self.kf.x[:self._n, 0]

    @property
    def disturbances(self) -> Array:
        """(na - n,) estimated output then input disturbances."""
        return self.kf.x[self._n:, 0].copy()

    def estimate_into(self, out: Array) -> Array:
        """Write ``[x_abs; disturbances]`` (na,) into ``out`` (e.g. a record's row: one
        addition, no array made) and return it. With drive or held-torque states (which the
        controller knows) only the continuous model's states and the disturbances are
        written (na minus those)."""
        idx = self._record_idx
        if idx is None:
            return np.add(self._x_e_aug, self.kf.x[:, 0], out=out)
        return np.add(self._x_e_aug[idx], self.kf.x[idx, 0], out=out)

    def set_estimate(self, x_dev: Array) -> None:
        """Replace the estimate by ``x_dev`` (na,) (deviations from this model's ``x_e``,
        disturbances last), e.g. another observer's estimate on the same model; unlike
        :meth:`reset` the next step still predicts, and ``P`` is kept."""
        x = np.asarray(x_dev, dtype=float)
        na = self._model.n_aug
        if x.shape != (na,) or not np.all(np.isfinite(x)):
            raise ValueError(f"expected a finite ({na},) estimate, got shape {x.shape}")
        self._bind_state(x.reshape(na, 1).copy())

    def z_estimate(self) -> Array:
        """(p,) estimated outputs ``y_e + C xa`` (absolute, including output disturbances)."""
        return self._y_e[:, 0] + self._model.C @ self.kf.x[:, 0]

    def set_matrices(self, A: Array, B: Array, K: Array,
                     fused: tuple[Array, Array] | None = None) -> None:
        """Swap the transition, input and gain matrices in the current frame.

        The estimate is not touched at all (same ``x_e``, ``tau_e``, ``y_e``, same state
        vector), so there is no jump by construction. Meant for models of the same plant at
        another pose, blended or not (on the five-bar the discrete model does not depend on
        the frame: nothing depends on q itself). In time-varying mode the process noise is
        rebuilt from the new ``B``; ``P`` is kept.

        Args:
            A: (na, na) augmented transition. B: (na, m). K: (na, p) gain.
            fused: the steady-state step's :func:`fused_step_matrix` of ``(A, B, C, K)``
                with and without the predict, if precomputed (else formed here, ~10 us).
        """
        na, p, m = self._model.n_aug, self._model.C.shape[0], self._model.B.shape[1]
        if A.shape != (na, na) or B.shape != (na, m) or K.shape != (na, p):
            raise ValueError(f"expected A ({na}, {na}), B ({na}, {m}), K ({na}, {p}); got "
                             f"{A.shape}, {B.shape}, {K.shape}")
        kf = self.kf
        kf.F, kf.B, kf.K = A, B, K
        if fused is None:
            self._set_fused(A, B, K)
        else:
            self._W, self._W0 = fused
        if self.time_varying and self._model.base.B_applied is None:
            # (with a drive or a delay B is not how the noise enters: Q is kept)
            n = self._model.n_plant
            Bp = B[:n]
            tv = np.asarray(self.noise.torque_var, dtype=float)
            kf.Q[:n, :n] = Bp @ np.diag(tv) @ Bp.T + self.noise.state_var * np.eye(n)

    def set_model(self, model: AugmentedModel, gain: tuple[Array, Array] | None = None) -> None:
        """Swap the model (and gain) keeping the absolute estimate unchanged.

        The disturbance states are carried over where both models have the same integrator
        (same output or torque index), else started at zero. In time-varying mode the plant
        block of ``P`` is kept, disturbance blocks follow the same mapping.
        """
        old = self._model
        n_old, n_new = old.n_plant, model.n_plant
        if n_old != n_new:
            raise ValueError("the plant state dimension must not change")
        if self.kf.dim_x != model.n_aug:
            raise ValueError("the augmented dimension must not change (same disturbance count)")
        x_abs = self.x_abs
        x_old = self.kf.x[:, 0]
        P_old = self.kf.P
        keep_old = list(range(n_old))
        keep_new = list(range(n_new))
        for j, i in enumerate(model.output_idx):
            if i in old.output_idx:
                keep_new.append(n_new + j)
                keep_old.append(n_old + old.output_idx.index(i))
        no_new, no_old = len(model.output_idx), len(old.output_idx)
        for j, i in enumerate(model.input_idx):
            if i in old.input_idx:
                keep_new.append(n_new + no_new + j)
                keep_old.append(n_old + no_old + old.input_idx.index(i))
        x_new = np.zeros((model.n_aug, 1))
        x_new[keep_new, 0] = x_old[keep_old]
        self._install(model, gain)
        x_new[:n_new, 0] = x_abs - self._x_e
        P_new = self._P_ss.copy()
        if self.time_varying:
            P_new[np.ix_(keep_new, keep_new)] = P_old[np.ix_(keep_old, keep_old)]
        self._bind_state(x_new)
        self.kf.P = P_new
