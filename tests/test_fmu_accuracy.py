"""FMU against the Python reference (scipy Radau, rtol 1e-10) on the impulse test.

The bar (docs/fmu.md): over 1 s in 1 ms communication steps, max |dq| <= 1e-6 rad, max |du1|,
|du18| <= 2 % of their peaks, max |dC| <= 2 um. The reference integrates the same generated
equations (fmu_build.model.plant) with an independent, adaptive, fifth-order implicit method at a
tolerance 1e4 times tighter than the bar, so the comparison measures the FMU's integrator.
"""

from __future__ import annotations

import numpy as np
import pytest
from fmu_support import initialize, make_slave, run_impulse

from fmu_build.reference import BAR, compare


def _run(fmu_dir, md, vr, ints=None, reals=None):
    s = make_slave(fmu_dir, md)
    initialize(s, reals=reals, ints=ints)
    first = s.getReal([vr[k] for k in ("q1", "q2", "u1", "u18", "xC", "yC")])
    out = run_impulse(s, vr, 1000)
    s.terminate()
    s.freeInstance()
    return np.vstack([first, out])


def test_default_settings_meet_the_accuracy_bar(fmu_dir, model_description, vr,
                                                reference) -> None:
    out = _run(fmu_dir, model_description, vr)
    err = compare(reference, out[:, 0:2], out[:, 2], out[:, 3], out[:, 4:6])
    for k, bar in BAR.items():
        assert err[k] <= bar, (k, err[k], bar)
    # the test is not trivially met: the response is large compared with the bar
    assert np.max(np.abs(out[:, 2])) > 1e-3
    assert np.ptp(out[:, 0]) > 0.1


def test_a_coarse_integrator_setting_fails_the_bar(fmu_dir, model_description, vr,
                                                   reference) -> None:
    """One 3rd-order step per 1 ms: the comparison is sensitive enough to reject it."""
    out = _run(fmu_dir, model_description, vr,
               ints={vr["integrator_method"]: 0, vr["jacobian_interval"]: 1,
                     vr["integrator_error_control"]: 0},
               reals={vr["integrator_hmax"]: 1e-3})
    err = compare(reference, out[:, 0:2], out[:, 2], out[:, 3], out[:, 4:6])
    assert err["dq"] > BAR["dq"] and err["du1_rel"] > BAR["du1_rel"]


def test_w_method_is_insensitive_to_jacobian_freezing(fmu_dir, model_description, vr,
                                                      reference) -> None:
    """ROS34PW2 is a W-method: its order does not depend on the Jacobian, so refreshing it
    every 5 communication steps changes the error little (a Rosenbrock method would not)."""
    errs = []
    for jac in (1, 5):
        out = _run(fmu_dir, model_description, vr,
                   ints={vr["integrator_method"]: 0, vr["jacobian_interval"]: jac,
                         vr["integrator_error_control"]: 0},
                   reals={vr["integrator_hmax"]: 2.5e-4})
        errs.append(compare(reference, out[:, 0:2], out[:, 2], out[:, 3], out[:, 4:6]))
    assert errs[1]["du1_rel"] < 1.5 * errs[0]["du1_rel"]
    assert errs[1]["dq"] < 1.5 * errs[0]["dq"]


def test_initial_outputs_are_home(fmu_dir, model_description, vr) -> None:
    s = make_slave(fmu_dir, model_description)
    initialize(s)
    xc, yc, q1, q2 = s.getReal([vr["xC"], vr["yC"], vr["q1"], vr["q2"]])
    s.freeInstance()
    assert abs(xc - 0.15) < 1e-9 and abs(yc - 0.46) < 1e-9
    assert abs(q1 - 2.950359) < 1e-6 and abs(q2 - 0.191234) < 1e-6


def test_consistent_formulation_conserves_energy(fmu_dir, model_description, vr) -> None:
    """Formulation 1 with damping and torques off: the energy-consistent model conserves the
    mechanical energy, so the FMU's energy output must stay constant to integrator accuracy
    after an initial crank rate (a physics check of the second formulation in the FMU)."""
    s = make_slave(fmu_dir, model_description)
    initialize(s, ints={vr["formulation"]: 1},
               reals={vr["alpha"]: 0.0, vr["beta"]: 0.0, vr["qd1_start"]: 2.0,
                      vr["qd2_start"]: -1.0})
    e = [s.getReal([vr["energy"]])[0]]
    for k in range(200):
        s.doStep(k * 1e-3, 1e-3)
        e.append(s.getReal([vr["energy"]])[0])
    s.freeInstance()
    e = np.array(e)
    assert e[0] > 1e-3
    assert np.max(np.abs(e - e[0])) < 1e-6 * e[0]


def test_error_control_converges_with_the_tolerance(fmu_dir, model_description, vr,
                                                    reference) -> None:
    """Tightening integrator_tol by 20x reduces the error at least 5x (fifth-order method,
    error ~ tol^(5/5) .. tol^(4/5)), so the default's accuracy comes from the controller."""
    errs = []
    for tol in (2e-8, 1e-9):
        out = _run(fmu_dir, model_description, vr, reals={vr["integrator_tol"]: tol})
        errs.append(compare(reference, out[:, 0:2], out[:, 2], out[:, 3], out[:, 4:6]))
    assert errs[1]["dq"] < errs[0]["dq"] / 5
    assert errs[1]["du1_rel"] < errs[0]["du1_rel"] / 5


@pytest.mark.slow
def test_noisy_input_accuracy_and_bounded_cost(fmu_dir, model_description, vr) -> None:
    """Torque noise as docs/cosim.md defines it (sigma 0.316 N.m, a jump at every step): the default
    stays within 1e-6 rad of a much tighter run (tol 1e-10), while fixed 0.2 ms substeps are off
    by more (the jumps excite fast transients every step); integrator_hmin bounds the cost."""
    rng = np.random.default_rng(3)
    tau = 0.316 * rng.standard_normal((300, 2))

    def run(reals, ints=None):
        s = make_slave(fmu_dir, model_description)
        initialize(s, reals=reals, ints=ints)
        for k in range(300):
            s.setReal([vr["tau1"], vr["tau2"]], list(tau[k]))
            s.doStep(k * 1e-3, (k + 1) * 1e-3 - k * 1e-3)
        q = np.array(s.getReal([vr["q1"], vr["q2"]]))
        n_sub = s.getInteger([vr["integrator_substeps"]])[0]
        s.freeInstance()
        return q, n_sub

    q_ref, n_ref = run({vr["integrator_tol"]: 1e-10, vr["integrator_hmin"]: 0.0})
    q_def, n_def = run({})
    q_fix, _ = run({vr["integrator_hmax"]: 2e-4}, {vr["integrator_error_control"]: 0})
    assert np.max(np.abs(q_def - q_ref)) < 1e-6
    assert np.max(np.abs(q_fix - q_ref)) > np.max(np.abs(q_def - q_ref))
    # hmin = 0.1 ms bounds the work: about 13 substeps per step (accepted substeps shrink by
    # 0.9 each from 0.1 ms until the next jump), against 52 with no threshold
    assert n_def <= 300 * 20 and n_def < 0.5 * n_ref
