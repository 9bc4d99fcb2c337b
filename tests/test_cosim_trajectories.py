"""Time laws, scenario references and noise sequences (no FMU)."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.master import noise_sequences
from cosim.scenarios import build
from cosim.settings import make_settings
from cosim.trajectories import (
    impulse_torques,
    joint_ramps,
    poly_time_law,
    rigid_forward_kinematics,
)


@pytest.mark.parametrize("order", [3, 5, 7])
def test_poly_time_law_boundary_conditions(order: int) -> None:
    T = 0.8
    t = np.linspace(0.0, T, 8001)
    s, sd, sdd = poly_time_law(t, T, order)
    assert s[0] == 0.0 and s[-1] == pytest.approx(1.0, abs=1e-12)
    assert np.all(np.diff(s) >= -1e-15)  # monotone: no overshoot of the end point
    # derivatives consistent with the position (central differences, O(h^2) error)
    h = t[1] - t[0]
    assert np.max(np.abs(np.gradient(s, h)[1:-1] - sd[1:-1])) < 1e-4 * np.max(sd)
    assert np.max(np.abs(np.gradient(sd, h)[2:-2] - sdd[2:-2])) < 1e-3 * np.max(np.abs(sdd))
    assert sd[0] == pytest.approx(0.0, abs=1e-12) and sd[-1] == pytest.approx(0.0, abs=1e-9)
    if order >= 5:
        assert abs(sdd[0]) < 1e-9 and abs(sdd[-1]) < 1e-6
    if order == 7:  # zero jerk at both ends: sdd grows like t^2 near t = 0
        assert abs(sdd[10]) < 1e-2 * np.max(np.abs(sdd))
    # mean velocity is 1/T whatever the order; the peak grows with the order (paper Fig. 24)
    assert np.trapezoid(sd, t) == pytest.approx(1.0, rel=1e-6)
    peak = {3: 1.5, 5: 1.875, 7: 2.1875}[order] / T
    assert np.max(sd) == pytest.approx(peak, rel=1e-4)


def test_joint_ramps() -> None:
    t = np.arange(0, 1001) * 1e-3
    q, qd = joint_ramps(t, np.array([1.0, 2.0]), np.deg2rad([45.0, 30.0]), 0.5)
    assert np.allclose(q[500:], [1.0 + np.pi / 4, 2.0 + np.pi / 6])
    assert np.allclose(q[250], [1.0 + np.pi / 8, 2.0 + np.pi / 12])
    assert np.allclose(qd[:500], np.deg2rad([90.0, 60.0])) and np.all(qd[500:] == 0)


def test_cartesian_reference_follows_the_paper() -> None:
    from fmu_build.model.plant import forward_kinematics, home_q

    s = make_settings({"scenario": "cartesian"}, check_fmu=False)
    sc = build(s)
    assert sc.t.size == 1201 and sc.motion_end == 1.0  # T + 0.2 s
    # the desired C lies on the segment, starts at C0, ends at Cf; its midpoint is home
    assert np.allclose(sc.C_D[0], [-0.1, 0.46]) and np.allclose(sc.C_D[1000], [0.4, 0.46])
    assert np.allclose(sc.C_D[:, 1], 0.46)
    assert np.allclose(sc.q_D[500], home_q(), atol=1e-9)
    # IK consistent with FK, and each crank sweeps about 79 deg (docs/cosim.md)
    for k in (0, 333, 777, 1000):
        assert np.allclose(forward_kinematics(sc.q_D[k]), sc.C_D[k], atol=1e-12)
    sweep = np.rad2deg(np.abs(sc.q_D[1000] - sc.q_D[0]))
    assert np.all((sweep > 75) & (sweep < 83))
    # joint velocities/accelerations are the time derivatives of the joint positions
    h = s.Ts
    num_v = np.gradient(sc.q_D[:1001], h, axis=0)
    assert np.max(np.abs(num_v[1:-1] - sc.qd_D[1:1000])) < 1e-4 * np.max(np.abs(sc.qd_D))
    num_a = np.gradient(sc.qd_D[:1001], h, axis=0)
    assert np.max(np.abs(num_a[2:-2] - sc.qdd_D[2:999])) < 2e-2 * np.max(np.abs(sc.qdd_D))


def test_rigid_forward_kinematics_matches_the_model() -> None:
    from fmu_build.model.plant import forward_kinematics, home_q

    rng = np.random.default_rng(0)
    q = home_q()[None, :] + rng.uniform(-0.7, 0.7, size=(50, 2))
    ok = []
    for qi in q:
        try:
            ok.append((qi, forward_kinematics(qi)))
        except Exception:  # outside the elbow-out working mode: not a reference pose
            continue
    assert len(ok) > 25
    mine = rigid_forward_kinematics(np.array([a for a, _ in ok]))
    assert np.allclose(mine, np.array([b for _, b in ok]), atol=1e-12)


def test_observer_impulses() -> None:
    t = np.arange(0, 100) * 1e-3
    tau = impulse_torques(t, 0.5)
    assert np.all(tau[:10, 0] == 0.5) and np.all(tau[10:, 0] == 0)
    assert np.all(tau[20:30, 1] == -0.5) and np.sum(tau[:, 1] != 0) == 10


def test_torque_noise_statistics_and_seeding() -> None:
    s = make_settings({"torque_noise": True, "seed": 3}, check_fmu=False)
    tau, meas = noise_sequences(s, 200_000)
    var = s.torque_psd / s.Ts  # torque noise: variance = PSD / Ts = 0.1 N^2 m^2
    # sample variance of n normal draws: relative standard error sqrt(2/n) = 0.3 %
    assert np.allclose(tau.var(axis=0), var, rtol=0.015)
    assert abs(np.corrcoef(tau.T)[0, 1]) < 0.01  # independent motors
    assert np.all(meas == 0)
    again, _ = noise_sequences(s, 200_000)
    assert np.array_equal(tau, again)
    other, _ = noise_sequences(s.replace(seed=4), 200_000)
    assert not np.allclose(tau, other)
    off, _ = noise_sequences(s.replace(torque_noise=False), 10)
    assert np.all(off == 0)
