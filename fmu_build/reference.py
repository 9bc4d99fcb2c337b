"""Python reference for the FMU: the impulse test solved with scipy's Radau.

The reference integrates the *same equations* (``fmu_build.model.plant.Plant.rhs``/``.jacobian``,
evaluated through the same generated code) with ``solve_ivp(method="Radau", rtol=1e-10)``, the
input held piecewise constant exactly as an FMI master does over 1 ms communication steps.
Used by the tests (cached under ``build/``) and by ``fmu_build.bench``.
"""

from __future__ import annotations

import hashlib
import pathlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from fmu_build.model.layout import N_Q

ROOT = pathlib.Path(__file__).resolve().parents[1]

#: Impulse test (the observer check of docs/cosim.md): (t_start, t_end, tau1, tau2).
IMPULSES: tuple[tuple[float, float, float, float], ...] = (
    (0.000, 0.010, 0.5, 0.0),
    (0.020, 0.030, 0.0, -0.5),
)
T_END = 1.0
DT = 1e-3


def impulse_torque(t: float) -> tuple[float, float]:
    """Torques (tau1, tau2) [N.m] of the impulse test at time t (intervals closed-open)."""
    tau1 = tau2 = 0.0
    for t0, t1, a, b in IMPULSES:
        if t0 - 1e-12 <= t < t1 - 1e-12:
            tau1 += a
            tau2 += b
    return tau1, tau2


def impulse_input_table(t_end: float = T_END, dt: float = DT) -> np.ndarray:
    """Input table (structured array with fields time, tau1, tau2), one row per step.

    fmpy interpolates inputs linearly between rows; repeating each break time with the old and
    the new value makes the table a clean step function on the communication grid.
    """
    rows: list[tuple[float, float, float]] = []
    n = int(round(t_end / dt))
    prev = impulse_torque(0.0)
    rows.append((0.0, *prev))
    for k in range(1, n + 1):
        t = k * dt
        cur = impulse_torque(t)
        if cur != prev:
            rows.append((t, *prev))
        rows.append((t, *cur))
        prev = cur
    return np.array(rows, dtype=[("time", np.float64), ("tau1", np.float64),
                                 ("tau2", np.float64)])


@dataclass
class Reference:
    """Reference trajectory on the communication grid."""

    t: np.ndarray  # (n+1,)
    x: np.ndarray  # (n+1, n_x) states
    C: np.ndarray  # (n+1, 2) end effector
    seconds: float  # time to compute

    @property
    def n_u(self) -> int:
        """Number of elastic DOFs."""
        return (self.x.shape[1] - 2 * N_Q) // 2


def _breaks(t_end: float) -> list[float]:
    pts = {0.0, t_end}
    for t0, t1, _, _ in IMPULSES:
        for t in (t0, t1):
            if 0.0 < t < t_end:
                pts.add(t)
    return sorted(pts)


def impulse_breaks(t_end: float) -> list[float]:
    """Times [s] in [0, t_end] where the impulse torques switch (with 0 and t_end), sorted."""
    return _breaks(t_end)


def solve_impulse(plant: Any, x0: np.ndarray, t_end: float = T_END, dt: float = DT,
                  params: Any = None, rtol: float = 1e-10) -> np.ndarray:
    """States (n + 1, n_x) on the grid k dt, k = 0..n, of ``plant`` driven by the impulse
    torques from ``x0``: scipy Radau between the switching times, the torque held in each."""
    return solve_held(plant, x0, _breaks(t_end), impulse_torque, t_end, dt, params, rtol)


def solve_held(plant: Any, x0: np.ndarray, breaks: list[float],
               torque: Callable[[float], tuple[float, float]], t_end: float, dt: float,
               params: Any = None, rtol: float = 1e-10) -> np.ndarray:
    """States (n + 1, n_x) on the grid k dt, k = 0..n = t_end / dt, of ``plant`` from ``x0``
    with the torques [N m] held between consecutive ``breaks`` [s] (sorted, from 0 to t_end;
    ``torque(t)`` at each interval's midpoint): scipy Radau restarted at every break."""
    from scipy.integrate import solve_ivp

    from fmu_build.model.params import DEFAULT_PARAMS

    params = DEFAULT_PARAMS if params is None else params
    n_z = plant.n_z
    # Absolute tolerances per state: displacements are ~1e-5 m / rad, velocities ~1e-2..1e0;
    # atol far below the bar (1e-6 rad, 2 um) so that rtol governs.
    atol = np.empty(plant.n_x)
    atol[:n_z] = 1e-10
    atol[n_z:] = 1e-13
    n = int(round(t_end / dt))
    t_grid = np.arange(n + 1) * dt
    xs = np.empty((n + 1, plant.n_x))
    xs[0] = x = np.asarray(x0, dtype=float)
    for a, b in zip(breaks[:-1], breaks[1:], strict=True):
        tau = np.array(torque(0.5 * (a + b)))
        idx = np.nonzero((t_grid > a + 1e-12) & (t_grid <= b + 1e-12))[0]
        sol = solve_ivp(lambda _t, y, tau=tau: plant.rhs(y, tau, params),
                        (a, b), x, method="Radau", rtol=rtol, atol=atol,
                        jac=lambda _t, y, tau=tau: plant.jacobian(y, tau, params),
                        t_eval=t_grid[idx], dense_output=False)
        if not sol.success:
            raise RuntimeError(f"reference failed on [{a}, {b}]: {sol.message}")
        xs[idx] = sol.y.T
        x = sol.y[:, -1]
    return xs


def compute_reference(elements: tuple[int, ...] = (1, 2, 2, 1), formulation: str = "erls",
                      t_end: float = T_END, dt: float = DT, rtol: float = 1e-10) -> Reference:
    """Solve the impulse test from home at rest with Radau (tolerances documented inline)."""
    from fmu_build.model.plant import Plant

    plant = Plant(elements, formulation, compiled=True)
    t0 = time.perf_counter()
    xs = solve_impulse(plant, plant.state(), t_end, dt, rtol=rtol)
    n = int(round(t_end / dt))
    t_grid = np.arange(n + 1) * dt
    secs = time.perf_counter() - t0
    C = np.array([plant.end_effector(xi) for xi in xs])
    return Reference(t_grid, xs, C, secs)


def model_digest(solver: pathlib.Path, *extra: bytes) -> str:
    """SHA-256 (hex) of what a cached reference solution depends on: the model definition
    (every module of fmu_build/model, the formulations included), the module ``solver`` that
    computes the solution, and ``extra`` (e.g. the mesh, the inputs)."""
    h = hashlib.sha256()
    here = pathlib.Path(__file__).resolve().parent
    for p in sorted((here / "model").rglob("*.py")) + [solver.resolve()]:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    for b in extra:
        h.update(b)
    return h.hexdigest()


def cached_reference(elements: tuple[int, ...] = (1, 2, 2, 1), formulation: str = "erls",
                     cache_dir: pathlib.Path | None = None) -> Reference:
    """``compute_reference`` with an on-disk cache under build/ keyed by the model sources."""
    cache_dir = cache_dir or ROOT / "build" / "reference"
    cache_dir.mkdir(parents=True, exist_ok=True)
    digest = model_digest(pathlib.Path(__file__), repr((tuple(elements), formulation)).encode())
    f = cache_dir / f"impulse_{formulation}_{'_'.join(map(str, elements))}_{digest[:12]}.npz"
    if f.exists():
        d = np.load(f)
        return Reference(d["t"], d["x"], d["C"], float(d["seconds"]))
    ref = compute_reference(elements, formulation)
    tmp = f.with_suffix(".tmp.npz")
    np.savez(tmp, t=ref.t, x=ref.x, C=ref.C, seconds=ref.seconds)
    tmp.replace(f)
    return ref


def compare(ref: Reference, q: np.ndarray, u1: np.ndarray, utip: np.ndarray,
            C: np.ndarray) -> dict[str, float]:
    """Errors of an FMU run against the reference, in the units of the accuracy bar.

    Returns max |dq| [rad], max |du1| and |du_tip| relative to their reference peaks, max |dC|
    [m].
    """
    n_u = ref.n_u
    n_z = n_u + 2
    q_ref = ref.x[:, n_z + n_u:]
    u1_ref = ref.x[:, n_z]
    ut_ref = ref.x[:, n_z + n_u - 1]
    return {
        "dq": float(np.max(np.abs(q - q_ref))),
        "du1_rel": float(np.max(np.abs(u1 - u1_ref)) / np.max(np.abs(u1_ref))),
        "dutip_rel": float(np.max(np.abs(utip - ut_ref)) / np.max(np.abs(ut_ref))),
        "dC": float(np.max(np.linalg.norm(C - ref.C, axis=1))),
    }


#: The accuracy bar of the FMU against the reference (docs/fmu.md).
BAR = {"dq": 1e-6, "du1_rel": 0.02, "dutip_rel": 0.02, "dC": 2e-6}
