"""The per-process caches of a batch worker (designs, linearizations, frozen-loop radii, the
path's inverse kinematics, the unpacked FMU): a run served from them is the run computed
afresh, bit for bit, and runs whose settings differ where a cached object depends on them do
not share it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cosim import control
from cosim.master import run
from cosim.recorder import column_groups
from cosim.settings import Settings, make_settings
from fmu_build.model.plant import home_q

#: Columns that measure the machine (compute times), not the simulation.
TIMING = set(column_groups()["timing"]) - {"mpc_iterations", "mpc_ok", "design_index"}


def _numbers(s: Settings) -> tuple[np.ndarray, list[str], dict[str, float]]:
    """The run's recorded signals without the timing columns, and its figures of merit
    without the latency ones."""
    res = run(s)
    keep = [i for i, c in enumerate(res.columns) if c not in TIMING]
    merit = {k: v for k, v in res.merit.items() if not k.startswith("latency")}
    return res.data[:, keep], [res.columns[i] for i in keep], merit


@pytest.mark.parametrize("extra", [{}, {"schedule": "path"}], ids=["fixed", "path"])
def test_a_cached_design_gives_the_fresh_run_bit_for_bit(extra: dict[str, object]) -> None:
    """200 steps of the joint test with every cache cold, then again served from the caches
    (and after a run with other settings in between): identical records, and the controller's
    state is new in each run."""
    s = make_settings({"scenario": "joint", "duration": 0.2, **extra})
    control.clear_caches()
    fresh, cols, m_fresh = _numbers(s)
    assert fresh.shape[0] == 201
    _numbers(make_settings({"scenario": "joint", "duration": 0.05, "w_q1": 1e3}))
    cached, cols2, m_cached = _numbers(s)
    assert cols == cols2
    assert np.array_equal(fresh, cached, equal_nan=True)
    assert m_fresh == m_cached


def test_runs_with_other_design_inputs_do_not_share_a_design() -> None:
    """The observer's noise model and the design model's damping enter the design: another
    value is a cache miss (another gain, other matrices); an MPC weight does not enter it
    (the same design object), but it changes the closed loop, whose radius is cached under
    every controller setting."""
    base = make_settings({"scenario": "joint"})
    q = control.design_pose(base)
    cs = control.controller_settings(base)
    d0 = control.design_at(q, cs)
    assert control.design_at(q, control.controller_settings(base)) is d0  # a hit
    other_noise = control.controller_settings(dataclasses.replace(base, obs_meas_std=3e-4))
    d1 = control.design_at(q, other_noise)
    assert d1 is not d0 and not np.allclose(d1.gain[0], d0.gain[0])
    other_weight = dataclasses.replace(base, w_q1=base.w_q1 * 10)
    assert control.design_at(q, control.controller_settings(other_weight)) is d0
    q_end = q + np.radians([45.0, 30.0])
    r0 = control.frozen_spectral_radius(base, q, q_end)
    r1 = control.frozen_spectral_radius(other_weight, q, q_end)
    assert r0 != r1
    damped = dataclasses.replace(base, design_damping_scale=2.0)  # the design model's own
    d2 = control.design_at(q, cs, damping_scale=2.0)
    assert d2 is not d0 and not np.array_equal(d2.model.A, d0.model.A)
    assert control.frozen_spectral_radius(damped, q, q_end) != r0
    control.clear_caches()
    assert control.frozen_spectral_radius(other_weight, q, q_end) == r1  # computed afresh


def test_the_design_key_holds_every_setting_the_design_reads() -> None:
    """``Design.build_key`` against ``Design.build`` itself: settings that differ only outside
    the key build the same matrices; each part of the key changes them."""
    from pycontroller import ControllerSettings, Design, MpcSettings, NoiseSettings
    from pycontroller.disturbance import DisturbanceSettings
    from pycontroller.linear_model import plant_model

    lin = plant_model(home_q())
    base = ControllerSettings()

    def arrays(d: Design) -> list[np.ndarray]:
        m = d.model
        return [m.A, m.B, m.C, m.C_ctrl, *d.gain]

    ref = arrays(Design.build(lin, base))
    outside = [dataclasses.replace(base, mpc=MpcSettings(Hp=7, Hc=3, w_z=(1.0, 2.0, 3.0, 4.0),
                                                         tau_max=(0.5, 0.5))),
               dataclasses.replace(base, observer_time_varying=True)]
    for cs in outside:
        assert Design.build_key(cs) == Design.build_key(base)
        assert all(np.array_equal(a, b) for a, b in zip(arrays(Design.build(lin, cs)), ref,
                                                          strict=True))
    inside = [dataclasses.replace(base, Ts=2e-3),
              dataclasses.replace(base, noise=NoiseSettings(torque_var=(0.2, 0.2))),
              dataclasses.replace(base, disturbance=DisturbanceSettings(input_integrators=())),
              dataclasses.replace(base, mpc=MpcSettings(w_ee=(1.0, 1.0)))]
    for cs in inside:
        assert Design.build_key(cs) != Design.build_key(base)
        got = arrays(Design.build(lin, cs))
        assert any(a.shape != b.shape or not np.array_equal(a, b)
                   for a, b in zip(got, ref, strict=True))


def test_cached_objects_are_read_only() -> None:
    """A run cannot change what the next one is served: the cached design's and
    linearization's arrays refuse writes."""
    s = make_settings({"scenario": "joint"})
    d = control.design_at(control.design_pose(s), control.controller_settings(s))
    for a in (d.model.A, d.gain[0], d.linear.F, d.model.base.x_e):
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 1.0
    lin = control.linear_model_at(home_q())
    with pytest.raises(ValueError, match="read-only"):
        lin.G[0, 0] = 1.0


def test_the_path_inverse_kinematics_is_served_as_a_new_copy() -> None:
    """The memoized inverse kinematics equal a fresh solution and belong to the caller."""
    from cosim import trajectories
    from cosim.scenarios import build

    s = make_settings({"scenario": "cartesian"})
    a = build(s)
    trajectories._IK_MEMO.clear()
    b = build(s)  # computed afresh
    c = build(s)  # served
    for x, y in ((a.q_D, b.q_D), (b.q_D, c.q_D), (b.qdd_D, c.qdd_D)):
        assert np.array_equal(x, y)
    c.q_D[0, 0] = 99.0
    assert build(s).q_D[0, 0] == b.q_D[0, 0]


def test_the_schedule_poses_are_served_as_a_new_copy() -> None:
    """The memoized poses along a path equal a fresh computation and belong to the caller."""
    from cosim.scenarios import build

    q_ref = build(make_settings({"scenario": "cartesian"})).q_D
    control.clear_caches()
    fresh = control.path_poses(q_ref, 0.05)
    served = control.path_poses(q_ref, 0.05)
    assert np.array_equal(fresh, served) and served is not fresh
    served[0, 0] = 99.0
    assert control.path_poses(q_ref, 0.05)[0, 0] == fresh[0, 0]
