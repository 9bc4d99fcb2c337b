"""Co-simulation behaviour: fmpy.simulate_fmu vs a hand-written master, FMU state round trips,
independent instances, reset, variable communication step sizes."""

from __future__ import annotations

import numpy as np
from fmu_support import initialize, make_slave, run_impulse

from fmu_build.reference import BAR, impulse_input_table, impulse_torque

OUTS = ("q1", "q2", "u1", "u18", "xC", "yC")


def test_simulate_fmu_with_input_table_equals_python_master(fmu_path, fmu_dir, model_description,
                                                            vr) -> None:
    """fmpy's own master with an input table reproduces the hand-written doStep loop exactly
    (same doStep sequence and held inputs, so the same floating-point operations)."""
    from fmpy import simulate_fmu

    t_end = 0.2
    res = simulate_fmu(str(fmu_path), start_time=0.0, stop_time=t_end, output_interval=1e-3,
                       input=impulse_input_table(t_end), output=list(OUTS))
    s = make_slave(fmu_dir, model_description)
    initialize(s)
    first = s.getReal([vr[k] for k in OUTS])
    mine = np.vstack([first, run_impulse(s, vr, int(round(t_end / 1e-3)))])
    s.freeInstance()
    theirs = np.column_stack([res[k] for k in OUTS])
    assert theirs.shape == mine.shape
    np.testing.assert_allclose(res["time"], np.arange(mine.shape[0]) * 1e-3, atol=1e-12)
    np.testing.assert_array_equal(theirs, mine)


def test_simulate_fmu_with_csv_input(fmu_path, tmp_path) -> None:
    """The same through a CSV input file (fmpy's command-line route)."""
    from fmpy import simulate_fmu
    from fmpy.util import read_csv, write_csv

    t_end = 0.05
    csv = tmp_path / "input.csv"
    write_csv(str(csv), impulse_input_table(t_end))
    a = simulate_fmu(str(fmu_path), stop_time=t_end, output_interval=1e-3, input=read_csv(str(csv)),
                     output=list(OUTS))
    b = simulate_fmu(str(fmu_path), stop_time=t_end, output_interval=1e-3,
                     input=impulse_input_table(t_end), output=list(OUTS))
    for k in OUTS:
        np.testing.assert_array_equal(a[k], b[k])
    assert np.max(np.abs(a["u1"])) > 1e-3  # the input did act


def test_get_set_fmu_state_reproduces_trajectory_bit_for_bit(fmu_dir, model_description,
                                                             vr) -> None:
    s = make_slave(fmu_dir, model_description)
    initialize(s)
    run_impulse(s, vr, 15)  # inside the impulses: a non-trivial state
    st = s.getFMUstate()
    first = run_impulse(s, vr, 40, k0=15)
    s.setFMUstate(st)
    again = run_impulse(s, vr, 40, k0=15)
    np.testing.assert_array_equal(again, first)
    # serialize -> deserialize, restored into a *fresh* instance
    blob = s.serializeFMUstate(st)
    s.freeFMUstate(st)
    s2 = make_slave(fmu_dir, model_description, name="other")
    st2 = s2.deSerializeFMUstate(blob)
    s2.setFMUstate(st2)
    third = run_impulse(s2, vr, 40, k0=15)
    np.testing.assert_array_equal(third, first)
    s2.freeFMUstate(st2)
    s2.freeInstance()
    s.freeInstance()


def test_reset_reproduces_the_run(fmu_dir, model_description, vr) -> None:
    s = make_slave(fmu_dir, model_description)
    initialize(s)
    a = run_impulse(s, vr, 50)
    s.reset()
    initialize(s)
    b = run_impulse(s, vr, 50)
    s.freeInstance()
    np.testing.assert_array_equal(a, b)


def test_two_instances_with_different_parameters_do_not_interfere(fmu_dir, model_description,
                                                                  vr) -> None:
    p_b = {vr["E"]: 150e9, vr["L2"]: 0.62, vr["beta"]: 4e-5}
    alone = []
    for reals in (None, p_b):
        s = make_slave(fmu_dir, model_description)
        initialize(s, reals=reals)
        alone.append(run_impulse(s, vr, 60))
        s.freeInstance()
    a = make_slave(fmu_dir, model_description, name="a")
    b = make_slave(fmu_dir, model_description, name="b")
    initialize(a)
    initialize(b, reals=p_b)
    ia, ib = [], []
    for k in range(60):  # interleaved stepping in one process
        ia.append(run_impulse(a, vr, 1, k0=k)[0])
        ib.append(run_impulse(b, vr, 1, k0=k)[0])
    a.freeInstance()
    b.freeInstance()
    np.testing.assert_array_equal(np.array(ia), alone[0])
    np.testing.assert_array_equal(np.array(ib), alone[1])
    assert np.max(np.abs(alone[0][:, 2] - alone[1][:, 2])) > 1e-4  # they really differ


def test_variable_communication_step_sizes(fmu_dir, model_description, vr, reference) -> None:
    """Alternating 0.5 ms / 1.5 ms steps land on every 2 ms grid point (and on the impulse
    edges); there the FMU must still meet the accuracy bar against the reference."""
    s = make_slave(fmu_dir, model_description)
    initialize(s)
    t = 0.0
    ovr = [vr[k] for k in OUTS]
    got = {}
    k = 0
    while t < 1.0 - 1e-12:
        h = 0.5e-3 if k % 2 == 0 else 1.5e-3
        s.setReal([vr["tau1"], vr["tau2"]], list(impulse_torque(t)))
        s.doStep(t, h)
        t = round(t + h, 12)
        k += 1
        if k % 2 == 0:
            got[int(round(t * 1000))] = s.getReal(ovr)
    s.freeInstance()
    idx = np.array(sorted(got))
    out = np.array([got[i] for i in idx])
    n_z = reference.n_u + 2
    q_ref = reference.x[idx, n_z + reference.n_u:]
    assert np.max(np.abs(out[:, 0:2] - q_ref)) <= BAR["dq"]
    u1_ref = reference.x[idx, n_z]
    assert np.max(np.abs(out[:, 2] - u1_ref)) <= BAR["du1_rel"] * np.max(np.abs(u1_ref))
    assert np.max(np.linalg.norm(out[:, 4:6] - reference.C[idx], axis=1)) <= BAR["dC"]


def test_last_successful_time_and_status(fmu_dir, model_description, vr) -> None:
    from fmpy.fmi2 import fmi2LastSuccessfulTime, fmi2Terminated

    s = make_slave(fmu_dir, model_description)
    initialize(s)
    run_impulse(s, vr, 7)
    assert abs(s.getRealStatus(fmi2LastSuccessfulTime) - 7e-3) < 1e-15
    assert s.getBooleanStatus(fmi2Terminated) is False
    s.freeInstance()
