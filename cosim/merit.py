"""Figures of merit of a run (paper Eq. 30 and the observer, vibration and latency figures).

All take the recorded columns (``Recorder.arrays()``); angles in rad, lengths in m, times in s.
Values that a scenario does not define (e.g. the path error without a straight segment) are NaN.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cosim.trajectories import Array
from fmu_build.model.layout import DEFAULT_LAYOUT, StateLayout


def segment_distance(P: Array, A: Array, B: Array) -> Array:
    """Distance [m] of points ``P`` (N, 2) to the segment A-B (2,), (2,)."""
    d = B - A
    lam = np.clip(((P - A) @ d) / float(d @ d), 0.0, 1.0)
    return np.linalg.norm(P - (A[None, :] + lam[:, None] * d[None, :]), axis=1)


def _max(x: Array) -> float:
    x = x[np.isfinite(x)]
    return float(np.max(x)) if x.size else math.nan


def _rms(x: Array) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x**2))) if x.size else math.nan


def joint_error_norm(d: dict[str, Array]) -> Array:
    """(N,) ``||q_D - q||`` with the true crank angles [rad]."""
    return np.hypot(d["q1D"] - d["true_q1"], d["q2D"] - d["true_q2"])


def tracking(d: dict[str, Array], k2_window: tuple[float, float]) -> dict[str, float]:
    """k1, k2 (paper Eq. 30), end-effector and path error [m] (max, RMS, time of max)."""
    t = d["t"]
    e = joint_error_norm(d)
    w = (t >= k2_window[0] - 1e-9) & (t <= k2_window[1] + 1e-9)
    ee = d["ee_error"]
    out = {
        "k1": _max(e),
        "k2": _max(e[w]) if np.any(w) else math.nan,
        "ee_error_max": _max(ee),
        "ee_error_rms": _rms(ee),
        "ee_error_t_max": float(t[int(np.nanargmax(ee))]) if np.any(np.isfinite(ee)) else
        math.nan,
        "path_error_max": _max(d["path_error"]),
        "q1_error_max": _max(np.abs(d["q1D"] - d["true_q1"])),
        "q2_error_max": _max(np.abs(d["q2D"] - d["true_q2"])),
    }
    return out


def vibration(d: dict[str, Array], motion_end: float,
              layout: StateLayout = DEFAULT_LAYOUT) -> dict[str, float]:
    """Peak |u1|, |u18| [rad] and their RMS after the motion ends (t >= ``motion_end``).

    u1 and u18 name the two strain-gauge rotations (``layout.gauge_names``; u1 and u18 on the
    default mesh)."""
    t = d["t"]
    after = t >= motion_end - 1e-9
    u1, u18 = (d[f"true_{g}"] for g in layout.gauge_names)
    return {
        "peak_u1": _max(np.abs(u1)),
        "peak_u18": _max(np.abs(u18)),
        "residual_rms_u1": _rms(u1[after]) if np.any(after) else math.nan,
        "residual_rms_u18": _rms(u18[after]) if np.any(after) else math.nan,
    }


def torques(d: dict[str, Array]) -> dict[str, float]:
    """Peak commanded torques [N m]."""
    return {"peak_tau1": _max(np.abs(d["tau1"])), "peak_tau2": _max(np.abs(d["tau2"]))}


def latency(d: dict[str, Array], Ts: float) -> dict[str, float]:
    """Controller compute time per step [s]: median, p99, p99.9, max; steps over ``Ts``."""
    c = d["t_controller"]
    c = c[np.isfinite(c)]
    if c.size == 0:
        return {"latency_median": math.nan, "latency_p99": math.nan,
                "latency_p999": math.nan, "latency_max": math.nan, "latency_over_Ts": 0}
    return {"latency_median": float(np.median(c)), "latency_p99": float(np.percentile(c, 99)),
            "latency_p999": float(np.percentile(c, 99.9)), "latency_max": float(c.max()),
            "latency_over_Ts": int(np.sum(c > Ts)),
            "latency_cpu_median": float(np.nanmedian(d["t_controller_cpu"])),
            "latency_cpu_p999": float(np.nanpercentile(d["t_controller_cpu"], 99.9))}


EARLY = 0.1
"""Length [s] of the early window of the observer figures (mechanism still near its start)."""


def estimation(d: dict[str, Array], n_u: int = DEFAULT_LAYOUT.n_u) -> dict[str, float]:
    """Observer accuracy: max |q - q_hat| [rad], max |u8 - u8_hat| relative to max |u8|, and
    the largest relative max error over all elastic displacements u1..u_n; the same for u8 and
    q over the first :data:`EARLY` s (suffix ``_early``)."""
    early = d["t"] <= EARLY + 1e-9
    u8e = d["true_u8"][early]
    out: dict[str, float] = {
        "est_q_error_max_early": max(_max(np.abs(d["true_q1"] - d["est_q1"])[early]),
                                     _max(np.abs(d["true_q2"] - d["est_q2"])[early])),
        "est_u8_error_rel_early": _max(np.abs(u8e - d["est_u8"][early]))
        / max(_max(np.abs(u8e)), 1e-30),
        "est_q1_error_max": _max(np.abs(d["true_q1"] - d["est_q1"])),
        "est_q2_error_max": _max(np.abs(d["true_q2"] - d["est_q2"])),
    }
    u8 = d["true_u8"]
    out["est_u8_error_max"] = _max(np.abs(u8 - d["est_u8"]))
    out["est_u8_error_rel"] = out["est_u8_error_max"] / max(_max(np.abs(u8)), 1e-30)
    rel = []
    for i in range(1, n_u + 1):
        u = d[f"true_u{i}"]
        peak = _max(np.abs(u))
        if peak > 0:
            rel.append(_max(np.abs(u - d[f"est_u{i}"])) / peak)
    out["est_u_error_rel_worst"] = max(rel) if rel else math.nan
    return out


def figures_of_merit(d: dict[str, Array], scenario: str, motion_end: float,
                     k2_window: tuple[float, float], Ts: float,
                     layout: StateLayout = DEFAULT_LAYOUT) -> dict[str, Any]:
    """Every figure of merit that applies to ``scenario`` (``layout``: the plant's states)."""
    out: dict[str, Any] = {}
    if d["t"].size == 0:
        return out
    if scenario != "observer":
        out.update(tracking(d, k2_window))
        out.update(torques(d))
    out.update(vibration(d, motion_end, layout))
    out.update(estimation(d, layout.n_u))
    out.update(latency(d, Ts))
    return out
