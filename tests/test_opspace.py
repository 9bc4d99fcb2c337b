"""The operational-space MPC: end-effector rows of the linear model, the controlled outputs,
the reference mapping, the preset (its loop at the test poses and its T = 1 s figure on the
FMU), the gain margin and the offline bound."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim import control
from cosim.presets import PRESETS, preset_values
from cosim.settings import DEFAULT_FMU, SettingsError, make_settings
from fmu_build.model.kinematics import forward_kinematics
from fmu_build.model.plant import Plant, home_q
from pycontroller import Controller, ControllerSettings, MpcSettings
from pycontroller.linear_model import plant_model
from pycontroller.margins import gain_margin, loop_radius
from pycontroller.prediction import discretize
from pycontroller.preview_bound import preview_bound, simulate


@pytest.fixture(scope="module")
def home():
    return plant_model()


def test_end_effector_rows_are_the_derivative_of_the_end_effector(home) -> None:
    """H_ee against central differences of the plant's end-effector output (an independent
    evaluation: the numeric output function, not its derivative): relative 1e-7."""
    plant = Plant()
    x0 = home.x_e.copy()
    rng = np.random.default_rng(0)
    x0[home.layout.u] = 1e-3 * rng.standard_normal(home.layout.n_u)
    J = plant.end_effector_jacobian(x0)
    h = 1e-6
    num = np.empty_like(J)
    for i in range(x0.size):
        e = np.zeros_like(x0)
        e[i] = h
        num[:, i] = (plant.end_effector(x0 + e) - plant.end_effector(x0 - e)) / (2 * h)
    assert np.max(np.abs(J - num)) <= 1e-7 * np.max(np.abs(J))
    # at rest the rows are the rigid Jacobian on q and a selection of two elastic DOFs on u
    assert np.allclose(home.ee_e, forward_kinematics(home_q()), atol=1e-15)
    assert np.count_nonzero(home.H_ee[:, home.layout.u]) == 2


def test_default_controller_controls_the_measured_outputs_only(home) -> None:
    ctrl = Controller(home, ControllerSettings())
    assert not ctrl.design.model.has_end_effector and ctrl.mpc.nz == home.n_outputs
    op = Controller(home, ControllerSettings(mpc=MpcSettings(w_ee=(1e4, 1e4))))
    assert op.design.model.has_end_effector and op.mpc.nz == home.n_outputs + 2
    # the observer still sees the measured outputs only
    assert op.observer.model.C.shape[0] == home.n_outputs


def test_end_effector_prediction_matches_the_discrete_model(home) -> None:
    """The condensed prediction of the end-effector rows equals a simulation of the discrete
    model's C_ee over the horizon (free response from a random state, random moves)."""
    from pycontroller.condensing import condense

    s = MpcSettings(Hp=8, Hc=4, w_ee=(1.0, 1.0))
    ctrl = Controller(home, ControllerSettings(mpc=s))
    model = ctrl.design.model
    pred = condense(model, s.Hp, s.Hc)
    rng = np.random.default_rng(1)
    xa = 1e-3 * rng.standard_normal(model.n_aug)
    dW = 0.1 * rng.standard_normal(s.Hc * 2)
    w_prev = 0.05 * rng.standard_normal(2)
    Z = pred.Psi @ xa + pred.Upsilon @ w_prev + pred.Theta @ dW
    x, w = xa.copy(), w_prev.copy()
    nz = model.C_ctrl.shape[0]
    for i in range(s.Hp):
        if i < s.Hc:
            w = w + dW[2 * i:2 * i + 2]
        x = model.A @ x + model.B @ w
        ee = model.base.C_ee @ x[:model.n_plant]
        assert np.allclose(Z[i * nz + nz - 2:(i + 1) * nz], ee, rtol=1e-9, atol=1e-15)


def test_reference_maps_the_desired_end_effector_into_the_design_frame() -> None:
    """On the reference (q = q_D, u = 0) the linear model's end effector equals the mapped
    reference: the weighed error is zero there, at every step of both tests, although C_D
    itself is far from the design pose's linearization."""
    from cosim.scenarios import build

    for scenario in ("joint", "cartesian"):
        s = make_settings({"scenario": scenario, "w_ee": 1e4}, check_fmu=False)
        sc = build(s)
        table = control.setpoint_table(s, sc)
        lin = control.linear_model_at(control.design_pose(s))
        n = sc.C_D.shape[0]
        x = np.zeros((sc.q_D.shape[0], lin.n_x))
        x[:, lin.layout.q] = sc.q_D - lin.q_e
        predicted = lin.ee_e + x @ lin.H_ee.T
        assert np.allclose(table[:, -2:], predicted, atol=1e-12)
        # and the mapping is a first-order one: at the design pose it is C_D itself
        k0 = int(np.argmin(np.linalg.norm(sc.q_D[:n] - lin.q_e, axis=1)))
        assert np.linalg.norm(table[k0, -2:] - sc.C_D[k0]) < 1e-3
    assert control.setpoint_table(make_settings({}, check_fmu=False),
                                  build(make_settings({}, check_fmu=False))).shape[1] == 4


def test_preset_is_applied_and_overridden_by_set() -> None:
    from cosim.cli import _settings_from

    s = _settings_from("cartesian", ["Hp=30"], None, "opspace")
    values = preset_values("opspace")
    assert s.Hp == 30 and s.w_ee == values["w_ee"] and s.w_ee > 0
    assert _settings_from("cartesian", [], None, None).w_ee == 0.0
    with pytest.raises(SettingsError):
        preset_values("nope")
    with pytest.raises(SettingsError):
        make_settings({"w_ee": 1e4, "schedule": "path"}, check_fmu=False)
    assert set(PRESETS) >= {"opspace"}


def test_gain_margin_brackets_the_stable_range(home) -> None:
    """Inside the reported range the loop is stable, just outside it is not (or the range is
    open at the search limit)."""
    ctrl = Controller(home, ControllerSettings())
    plant = discretize(home)
    g = gain_margin(ctrl, plant)
    assert g.stable and g.low < 1.0 < g.high
    for inside in (g.low * 1.01, g.high / 1.01):
        if 0 < inside < 20:
            assert loop_radius(ctrl, plant, inside) < 1.0
    if g.low > 0:
        assert loop_radius(ctrl, plant, g.low / 1.01) >= 1.0
    if math.isfinite(g.high):
        assert loop_radius(ctrl, plant, g.high * 1.01) >= 1.0


@pytest.mark.parametrize("preset", ["opspace", "opspace-adaptive"])
def test_preset_loop_is_stable_at_the_test_poses(preset: str) -> None:
    """The preset's frozen loop (design at home, unconstrained law, steady-state observer; the
    bank's nominal design for ``opspace-adaptive``) on the nominal plant at home, the joint
    test's end pose and the line's two ends."""
    from cosim.studies.opspace_margins import margins

    mg = margins(preset_values(preset), with_gain=False)
    assert all(rho < 1.0 for rho in mg.nominal.values()), mg.nominal


def test_design_damping_scale_scales_the_design_models_damping(home) -> None:
    """``design_damping_scale`` k: every elastic mode of the design model keeps its natural
    frequency and has k times its damping ratio (Rayleigh damping is linear in alpha and
    beta); k = 1 is the nominal model itself."""
    cs = control.controller_settings(make_settings({}, check_fmu=False))
    q = home_q()
    assert np.array_equal(control.design_at(q, cs, damping_scale=1.0).linear.F, home.F)

    def modes(F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ev = np.linalg.eigvals(F)
        ev = ev[ev.imag > 1.0]                            # the oscillating (elastic) modes
        ev = ev[np.argsort(np.abs(ev))]
        return np.abs(ev), -ev.real / np.abs(ev)          # natural frequency [rad/s], zeta

    w1, z1 = modes(home.F)
    w3, z3 = modes(control.design_at(q, cs, damping_scale=3.0).linear.F)
    under = 3.0 * z1 < 0.9              # modes that stay underdamped with 3x the damping
    n = int(np.sum(under))
    assert n >= 12 and under[:n].all()  # (the highest, stiffness-damped modes overdamp)
    assert np.allclose(w3[:n], w1[:n], rtol=1e-9)
    assert np.allclose(z3[:n], 3.0 * z1[:n], rtol=1e-6)


def test_loop_on_its_own_model_separates_into_law_and_observer(home) -> None:
    """Separation principle: on the design's own plant the frozen loop's eigenvalues are those
    of the law with the state known and those of the observer's error dynamics
    ``(I - K C) A``; on a mismatched plant (E -20 %) they are not."""
    from pycontroller.closed_loop import closed_loop_matrix, state_feedback_matrix

    ctrl = Controller(home, ControllerSettings())
    model = ctrl.observer.model
    obs_err = (np.eye(model.n_aug) - ctrl.observer.kf.K @ model.C) @ model.A

    def unmatched(plant) -> float:  # noqa: ANN001
        got = list(np.linalg.eigvals(closed_loop_matrix(ctrl, plant)))
        want = np.concatenate([np.linalg.eigvals(state_feedback_matrix(ctrl, plant)),
                               np.linalg.eigvals(obs_err)])
        worst = 0.0
        for z in want:                      # greedy nearest match
            i = int(np.argmin(np.abs(np.array(got) - z)))
            worst = max(worst, abs(got.pop(i) - z))
        return worst

    assert unmatched(model.base) < 1e-6
    from cosim.studies.opspace_margins import discrete_plant

    assert unmatched(discrete_plant(home_q(), 0.8, 1.0)) > 1e-3


def test_robust_preset_loop_is_stable_on_every_robustness_plant_at_the_test_poses() -> None:
    """The opspace-robust preset's frozen loop is stable on the nominal plant and on each
    robustness plant (E, m +-20 % together and apart) at the four test poses (28 loops); the
    opspace preset's is not (E -20 %)."""
    from cosim.studies.opspace_margins import ROBUSTNESS_PLANTS, loop_radii

    radii = loop_radii(preset_values("opspace-robust"))
    assert len(radii) == 4 * (1 + len(ROBUSTNESS_PLANTS))
    assert max(radii.values()) < 1.0, max(radii, key=radii.get)
    assert loop_radii(preset_values("opspace"))[("E -20 %", "home")] > 1.0


def test_screen_keeps_only_loops_stable_on_every_robustness_plant() -> None:
    """The tuning's screen rejects the opspace preset (unstable on E -20 %) and keeps the
    robust one, with its largest radius as the score."""
    from cosim.studies.opspace_margins import loop_radii
    from cosim.studies.opspace_tuning import screen

    robust = preset_values("opspace-robust")
    kept = screen([preset_values("opspace"), robust], keep=4)
    assert [c for _, c in kept] == [robust]
    assert kept[0][0] == max(loop_radii(robust).values())


def test_preview_bound_is_a_lower_bound() -> None:
    """On a short stretch of the T = 1 s line: the LP's optimum is below the error of the LP's
    own torques, which is within 1/cos(pi/n) of it, and below the error of any other torque
    sequence (here: the reference's rigid torques scaled, and zero)."""
    from cosim.scenarios import build
    from cosim.trajectories import rigid_jacobians

    s = make_settings({"scenario": "cartesian", "duration": 0.03}, check_fmu=False)
    sc = build(s)
    N = sc.n_steps
    q_D = sc.q_D[:N + 1]
    dm = discretize(control.linear_model_at(q_D[0]))
    idx = np.zeros(N, dtype=int)
    _, J = rigid_jacobians(q_D)
    x0 = dm.layout.join(q=q_D[0])
    b = preview_bound([dm], idx, x0, q_D, J, n_dir=8, tau_max=0.3)
    assert 0.0 <= b.bound <= b.achieved <= b.bound / math.cos(math.pi / 8) * (1 + 1e-6)
    assert np.all(np.abs(b.tau) <= 0.3 + 1e-7)
    lay = dm.layout
    S = dm.C_ee[:, lay.u]
    for tau in (np.zeros((N, 2)), 0.5 * b.tau, np.clip(2.0 * b.tau, -0.3, 0.3)):
        x = simulate([dm], idx, x0, tau)
        e = np.einsum("kij,kj->ki", J, x[:, lay.q] - q_D) + x[:, lay.u] @ S.T
        assert np.max(np.hypot(e[:, 0], e[:, 1])) >= b.bound * (1 - 1e-6)


@pytest.fixture(scope="module")
def fmu() -> str:
    """The FMU in dist/ (built here if missing, ~1 min)."""
    if not DEFAULT_FMU.is_file():
        from fmu_build.package.build import build

        build((1, 2, 2, 1), DEFAULT_FMU.parent, DEFAULT_FMU.parent.parent / "build")
    return str(DEFAULT_FMU)


def test_preset_meets_its_target_on_the_one_second_line(fmu: str) -> None:
    """The preset on the FMU, T = 1 s line: max |C - C_D| <= 0.3 mm (the paper's configuration
    gives 0.60 mm on the same run)."""
    from cosim.master import run

    res = run(make_settings({**preset_values("opspace"), "scenario": "cartesian", "T": 1.0,
                             "fmu": fmu, "frozen_check": False}))
    assert res.ok, res.message
    assert res.merit["ee_error_max"] <= 0.3e-3


def test_bench_runs_a_presets_controller(capsys) -> None:
    """``python -m pycontroller.bench --preset opspace-robust``: the preset's horizons and
    bounds on the benchmark loop, its end-effector set-points from the crank set-points (zero
    deviation from the design's C on the home pose)."""
    from pycontroller.bench import end_effector_columns, main

    plant = discretize(plant_model())
    lay = plant.layout
    cols = end_effector_columns(plant, np.tile(plant.x_e[lay.q], (3, 1)), lay)
    assert np.array_equal(cols, np.tile(plant.ee_e, (3, 1)))
    assert main(["--preset", "opspace-robust", "--steps", "300", "--no-reference"]) == 0
    out = capsys.readouterr().out
    assert "preset opspace-robust: Hp=30 Hc=5" in out and "|tau| <= 2 N m" in out


@pytest.mark.slow
def test_increment_std_matches_a_simulated_loop() -> None:
    """The Lyapunov prediction of the torque-increment std under white torque noise against
    the controller itself stepped on the same linear plant (paper's configuration, no bounds,
    nominal plant at home, 20,000 steps, three seeds: within 5 %)."""
    from cosim.studies.opspace_margins import discrete_plant, fixed_controller, increment_std
    from pycontroller.linear_loop import run_linear_loop

    psd = 1.0e-4
    want = increment_std({}, psd, plants=("nominal",))[("nominal", "home")]
    s = make_settings({}, check_fmu=False)
    plant = discrete_plant(home_q())
    got = []
    for seed in range(3):
        rec = run_linear_loop(fixed_controller(s), plant, lambda k: plant.y_e, 20_000,
                              torque_noise_std=math.sqrt(psd / s.Ts), seed=seed)
        got.append(np.diff(rec.tau[2000:], axis=0).std(axis=0).max())
    assert abs(np.mean(got) / want - 1.0) < 0.05, (got, want)
