"""The three test scenarios, defined here once as sampled reference tables: ``observer`` (the
impulse test of ``fmu_build.reference``), ``joint`` (ramps of both cranks) and ``cartesian``
(straight line of the end effector). Their parameters are settings (``cosim.settings``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cosim.settings import Settings, default_duration
from cosim.trajectories import (
    Array,
    impulse_end,
    impulse_torques,
    joint_ramps,
    joint_references_from_path,
    rigid_forward_kinematics,
    straight_line,
)


@dataclass(frozen=True)
class Scenario:
    """Everything a run needs to know about its test, sampled at ``Ts``.

    Attributes:
        name: scenario name.
        t: (N + 1,) sample times [s], ``t[k] = k Ts``; the loop does N doSteps.
        q_start: (2,) initial crank angles [rad] (mechanism at rest, undeformed).
        q_D, qd_D, qdd_D: (N + 1 + lookahead, 2) joint references [rad, rad/s, rad/s^2]; rows
            beyond N hold the final value (the MPC's lookahead window at the end).
        C_D: (N + 1, 2) desired end-effector position [m] (rigid forward kinematics of q_D).
        open_loop: (N + 1, 2) prescribed torques [N m] (observer test) or None (closed loop).
        motion_end: time [s] after which the reference holds (for the residual vibration).
        segment: ((2,), (2,)) desired straight segment [m] for the path error, or None.
    """

    name: str
    t: Array
    q_start: Array
    q_D: Array
    qd_D: Array
    qdd_D: Array
    C_D: Array
    open_loop: Array | None
    motion_end: float
    segment: tuple[Array, Array] | None

    @property
    def n_steps(self) -> int:
        """Number of doSteps N."""
        return self.t.size - 1

    def setpoints(self) -> Array:
        """(rows, 4) controller set-points ``s(k) = [0, 0, q1D, q2D]`` (absolute)."""
        s = np.zeros((self.q_D.shape[0], 4))
        s[:, 2:] = self.q_D
        return s


def build(s: Settings) -> Scenario:
    """Sample the scenario of ``s`` (Hp extra rows for the lookahead window)."""
    from fmu_build.model.kinematics import forward_kinematics, home_q  # (checked, one point)

    duration = default_duration(s)
    N = int(round(duration / s.Ts))
    extra = s.Hp + 1
    t_all = np.arange(N + 1 + extra) * s.Ts
    t = t_all[:N + 1]
    if s.scenario == "joint":
        q0 = home_q()
        dq = np.deg2rad([s.dq1_deg, s.dq2_deg])
        q_D, qd_D = joint_ramps(t_all, q0, dq, s.ramp_time)
        qdd_D = np.zeros_like(q_D)  # impulses at the ramp ends (velocity steps)
        C_D = rigid_forward_kinematics(q_D[:N + 1])
        return Scenario("joint", t, q0, q_D, qd_D, qdd_D, C_D, None, s.ramp_time, None)
    if s.scenario == "cartesian":
        C0 = np.array([s.C0_x, s.C0_y])
        Cf = np.array([s.Cf_x, s.Cf_y])
        C, Cd, Cdd = straight_line(t_all, C0, Cf, s.T, s.order)
        q_D, qd_D, qdd_D = joint_references_from_path(C, Cd, Cdd)
        return Scenario("cartesian", t, q_D[0].copy(), q_D, qd_D, qdd_D, C[:N + 1], None, s.T,
                        (C0, Cf))
    if s.scenario == "observer":
        q0 = home_q()
        q_D = np.tile(q0, (t_all.size, 1))
        zeros = np.zeros_like(q_D)
        C_D = np.tile(forward_kinematics(q0), (N + 1, 1))
        return Scenario("observer", t, q0, q_D, zeros, zeros, C_D,
                        impulse_torques(t, s.impulse), impulse_end(), None)
    raise ValueError(f"unknown scenario {s.scenario!r}")  # validated earlier
