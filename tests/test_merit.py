"""Figures of merit (cosim/merit.py) on synthetic signals whose answers are known in closed form.

Every signal is built on the recorder's own columns (``cosim.recorder.column_groups``), so the
functions see exactly what a run gives them. Answers: the RMS of a sine of amplitude A over whole
periods is A/sqrt(2) (the discrete mean of sin^2 over whole periods of equally spaced samples is
exactly 1/2); maxima placed on window edges; percentiles of 0..1000 us (numpy's linear rule gives
the integers 500, 990, 999).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim import merit
from cosim.recorder import column_groups

TS = 1e-3
N = 1200  # 1.2 s: the cartesian scenario's default length (motion 1 s + 0.2 s)


def signals(n: int = N) -> dict[str, np.ndarray]:
    """Every recorded column, zero, on t = 0, Ts, ..., n Ts; true and estimated state equal."""
    d = {c: np.zeros(n + 1) for cols in column_groups().values() for c in cols}
    d["t"] = np.arange(n + 1) * TS
    return d


def sine(t: np.ndarray, amplitude: float, freq: float) -> np.ndarray:
    return amplitude * np.sin(2 * np.pi * freq * t)


def test_rms_of_a_sine_is_amplitude_over_sqrt2() -> None:
    d = signals()
    A = 3e-3
    # 12 whole periods of 10 Hz, then the closing sample (sin = 0 there); |sin| has the same
    # mean square as sin
    d["ee_error"] = np.abs(sine(d["t"], A, 10.0))
    out = merit.tracking(d, (0.9, 1.0))
    assert out["ee_error_rms"] == pytest.approx(A / math.sqrt(2) * math.sqrt(N / (N + 1)),
                                                rel=1e-12)
    assert out["ee_error_max"] == pytest.approx(A, rel=1e-6)


def test_rms_of_a_constant_is_the_constant_and_nans_are_ignored() -> None:
    d = signals()
    d["ee_error"][:] = 2.5e-4
    d["ee_error"][::7] = np.nan
    out = merit.tracking(d, (0.9, 1.0))
    assert out["ee_error_rms"] == pytest.approx(2.5e-4, rel=1e-14)
    assert out["ee_error_max"] == 2.5e-4


def test_residual_vibration_rms_is_taken_after_the_motion_only() -> None:
    """u1 = 5 mrad spike during the motion, a 2 mrad sine of 50 Hz after it (whole periods):
    peak 5 mrad, residual RMS 2/sqrt(2) mrad; u18 = -sine (peak and RMS are sign-blind)."""
    d = signals()
    t = d["t"]
    motion_end = 1.0
    after = t >= motion_end - 1e-9
    d["true_u1"][after] = sine(t[after] - motion_end, 2e-3, 50.0)
    d["true_u1"][400] = 5e-3
    d["true_u18"][after] = -sine(t[after] - motion_end, 1e-3, 50.0)
    out = merit.vibration(d, motion_end)
    n_after = int(after.sum())  # 201 samples: 10 whole periods + the closing zero
    scale = math.sqrt((n_after - 1) / n_after)
    assert out["peak_u1"] == 5e-3
    assert out["peak_u18"] == pytest.approx(1e-3, rel=1e-6)
    assert out["residual_rms_u1"] == pytest.approx(2e-3 / math.sqrt(2) * scale, rel=1e-9)
    assert out["residual_rms_u18"] == pytest.approx(1e-3 / math.sqrt(2) * scale, rel=1e-9)


def joint_error(d: dict[str, np.ndarray], e1: np.ndarray, e2: np.ndarray) -> None:
    d["q1D"] = 2.9 + 0.1 * d["t"]
    d["q2D"] = 0.2 - 0.05 * d["t"]
    d["true_q1"] = d["q1D"] - e1
    d["true_q2"] = d["q2D"] - e2


def test_joint_error_norm_is_euclidean() -> None:
    d = signals(3)
    joint_error(d, np.array([3e-3, 0.0, -1e-3, 0.0]), np.array([4e-3, 1e-3, 0.0, 0.0]))
    np.testing.assert_allclose(merit.joint_error_norm(d), [5e-3, 1e-3, 1e-3, 0.0], atol=1e-15)


@pytest.mark.parametrize("edge", ["end", "start"])
def test_k2_of_an_error_peaking_on_the_window_edge(edge: str) -> None:
    """k2 (paper Eq. 30) is the max over the closed window [0.9, 1.0] s: an error whose
    in-window maximum sits on the edge sample gives exactly that value; a larger error outside
    the window (k1) does not leak in."""
    d = signals()
    t = d["t"]
    k_edge = 1000 if edge == "end" else 900  # t = 1.0 s or 0.9 s
    e1 = np.zeros_like(t)
    e1[k_edge] = 3e-3          # 3-4-5: norm 5 mrad exactly at the edge
    e2 = np.zeros_like(t)
    e2[k_edge] = 4e-3
    e1[k_edge - 50 if edge == "end" else k_edge + 50] = 1e-3   # smaller, inside the window
    e1[k_edge + 1 if edge == "end" else k_edge - 1] = 7e-3     # larger, just outside
    e1[300] = 9e-3                                             # the largest: k1
    joint_error(d, e1, e2)
    out = merit.tracking(d, (0.9, 1.0))
    assert out["k2"] == pytest.approx(5e-3, rel=1e-9)
    assert out["k1"] == pytest.approx(9e-3, rel=1e-9)
    assert out["q1_error_max"] == pytest.approx(9e-3, rel=1e-9)
    assert out["q2_error_max"] == pytest.approx(4e-3, rel=1e-9)


def test_k2_is_nan_when_the_run_ends_before_the_window() -> None:
    d = signals(500)
    joint_error(d, np.full(501, 1e-3), np.zeros(501))
    out = merit.tracking(d, (0.9, 1.0))
    assert math.isnan(out["k2"]) and out["k1"] == pytest.approx(1e-3, rel=1e-9)


def test_end_effector_peak_time_and_path_error() -> None:
    d = signals()
    d["ee_error"][:] = 1e-4
    d["ee_error"][734] = 8e-4
    d["path_error"][:] = 5e-5
    d["path_error"][100] = 3e-4
    out = merit.tracking(d, (0.9, 1.0))
    assert out["ee_error_max"] == 8e-4
    assert out["ee_error_t_max"] == pytest.approx(0.734, abs=1e-12)
    assert out["path_error_max"] == 3e-4


def test_segment_distance_interior_and_beyond_the_ends() -> None:
    A, B = np.array([-0.1, 0.46]), np.array([0.4, 0.46])
    P = np.array([[0.15, 0.47], [0.15, 0.46], [-0.13, 0.50], [0.43, 0.42], [0.4, 0.40]])
    np.testing.assert_allclose(merit.segment_distance(P, A, B),
                               [0.01, 0.0, 0.05, 0.05, 0.06], atol=1e-15)
    # a slanted segment: distance of a point on the normal through the midpoint
    A2, B2 = np.array([0.0, 0.0]), np.array([0.3, 0.4])
    mid_normal = np.array([[0.15 - 0.4 * 0.02, 0.2 + 0.3 * 0.02]])  # 0.02 * |(0.3,0.4)|
    np.testing.assert_allclose(merit.segment_distance(mid_normal, A2, B2), [0.01], rtol=1e-12)


def test_peak_torques() -> None:
    d = signals()
    d["tau1"] = sine(d["t"], 0.7, 3.0)
    d["tau2"][:] = 0.2
    d["tau2"][55] = -1.3
    out = merit.torques(d)
    assert out["peak_tau1"] == pytest.approx(0.7, rel=1e-4)
    assert out["peak_tau2"] == 1.3


def test_latency_percentiles_of_a_known_distribution() -> None:
    """Controller times 0, 1, ..., 1000 us (shuffled): median 500, p99 990, p99.9 999, max 1000
    us; 100 steps over Ts = 0.9 ms."""
    d = signals(1000)
    rng = np.random.default_rng(0)
    d["t_controller"] = rng.permutation(np.arange(1001)) * 1e-6
    d["t_controller_cpu"] = d["t_controller"] / 2
    out = merit.latency(d, 0.9e-3)
    assert out["latency_median"] == pytest.approx(500e-6, rel=1e-12)
    assert out["latency_p99"] == pytest.approx(990e-6, rel=1e-12)
    assert out["latency_p999"] == pytest.approx(999e-6, rel=1e-12)
    assert out["latency_max"] == pytest.approx(1000e-6, rel=1e-12)
    assert out["latency_over_Ts"] == 100
    assert out["latency_cpu_median"] == pytest.approx(250e-6, rel=1e-12)
    assert out["latency_cpu_p999"] == pytest.approx(499.5e-6, rel=1e-12)


def test_latency_of_an_open_loop_run_is_nan() -> None:
    d = signals(10)
    d["t_controller"][:] = np.nan
    out = merit.latency(d, 1e-3)
    assert math.isnan(out["latency_median"]) and out["latency_over_Ts"] == 0


def test_estimation_errors_absolute_relative_and_early() -> None:
    """q errors absolute, u errors relative to each DOF's own peak; the early window is
    t <= 0.1 s."""
    d = signals()
    t = d["t"]
    d["true_q1"][:] = 3.0
    d["est_q1"] = d["true_q1"].copy()
    d["est_q1"][50] += 2e-5     # early
    d["est_q1"][500] -= 4e-4    # late, larger
    d["est_q2"][80] = 3e-5      # early, the larger early q error
    for i in range(1, 19):
        d[f"true_u{i}"] = sine(t, 1e-3 * i, 5.0)
        d[f"est_u{i}"] = d[f"true_u{i}"].copy()
    d["est_u8"][20] += 0.1 * 8e-3     # early: 10 % of the peak
    d["est_u8"][700] += 0.25 * 8e-3   # late: 25 %
    d["est_u3"][900] += 0.4 * 3e-3    # the worst relative error: 40 % on u3
    u8_early_peak = np.max(np.abs(d["true_u8"][t <= merit.EARLY + 1e-9]))
    out = merit.estimation(d)
    assert out["est_q1_error_max"] == pytest.approx(4e-4, rel=1e-9)
    assert out["est_q2_error_max"] == pytest.approx(3e-5, rel=1e-9)
    assert out["est_q_error_max_early"] == pytest.approx(3e-5, rel=1e-9)
    assert out["est_u8_error_max"] == pytest.approx(0.25 * 8e-3, rel=1e-9)
    assert out["est_u8_error_rel"] == pytest.approx(0.25, rel=1e-6)
    assert out["est_u8_error_rel_early"] == pytest.approx(0.1 * 8e-3 / u8_early_peak, rel=1e-9)
    assert out["est_u_error_rel_worst"] == pytest.approx(0.4, rel=1e-6)


def test_figures_of_merit_per_scenario() -> None:
    d = signals()
    joint_error(d, np.full(N + 1, 1e-3), np.zeros(N + 1))
    d["t_controller"][:] = 1e-4
    d["t_controller_cpu"][:] = 1e-4
    joint = merit.figures_of_merit(d, "joint", 1.0, (0.9, 1.0), TS)
    assert joint["k1"] == pytest.approx(1e-3, rel=1e-9) and "peak_tau1" in joint
    assert "peak_u1" in joint and "est_q1_error_max" in joint and "latency_max" in joint
    obs = merit.figures_of_merit(d, "observer", 1.0, (0.9, 1.0), TS)
    assert "k1" not in obs and "peak_tau1" not in obs and "peak_u1" in obs
    empty = {k: v[:0] for k, v in d.items()}
    assert merit.figures_of_merit(empty, "joint", 1.0, (0.9, 1.0), TS) == {}
