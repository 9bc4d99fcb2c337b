"""The FMU in a second, independent FMI importer: libcosim (Open Simulation Platform) through
libcosimpy, which loads FMUs with the FMI Library (FMIL), not fmpy."""

from __future__ import annotations

import numpy as np
from fmu_support import initialize, make_slave


def test_libcosim_runs_the_fmu_like_fmpy(fmu_path, fmu_dir, model_description, vr) -> None:
    from libcosimpy.CosimEnums import CosimErrorCode
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    n = 100
    names = ("q1", "q2", "u1", "u18", "xC", "yC")
    ex = CosimExecution.from_step_size(step_size=1_000_000)  # 1 ms in ns
    idx = ex.add_local_slave(local_slave=CosimLocalSlave(fmu_path=str(fmu_path),
                                                         instance_name="ffb"))
    obs = CosimObserver.create_last_value()
    ex.add_observer(observer=obs)
    ex.real_initial_value(idx, vr["tau1"], 0.3)
    ex.real_initial_value(idx, vr["tau2"], -0.2)
    ex.real_initial_value(idx, vr["beta"], 3e-5)
    assert ex.step(n)
    got = np.array(obs.last_real_values(idx, [vr[k] for k in names]))
    assert CosimErrorCode(ex.status().error_code) == CosimErrorCode.SUCCESS
    # the same constant torques, parameter and steps through fmpy
    s = make_slave(fmu_dir, model_description)
    initialize(s, reals={vr["beta"]: 3e-5})
    s.setReal([vr["tau1"], vr["tau2"]], [0.3, -0.2])
    for k in range(n):
        t = k * 1e-3
        s.doStep(t, (k + 1) * 1e-3 - t)
    ref = np.array(s.getReal([vr[k] for k in names]))
    s.freeInstance()
    assert np.ptp([ref[0], got[0]]) < 1e-9  # libcosim's time arithmetic is integer ns
    np.testing.assert_allclose(got, ref, rtol=1e-8, atol=1e-11)
    assert abs(got[2]) > 1e-4  # the torques acted
