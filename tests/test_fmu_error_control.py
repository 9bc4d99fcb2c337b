# ruff: noqa: F401, F811  (pytest fixtures imported from fmu_support are used as parameters)
"""The default integrator's accuracy and cost on the impulse test, bounded close to measurement.

The accuracy bar of the impulse test (tests/test_fmu_accuracy.py) sits 5x above what the
default settings achieve, so an error estimate that is several times too small still passes it.
Here the bounds are about 2x the measured values (measured: dq 2.1e-7 rad, du1 6.8e-6 and du18
8.1e-6 of their peaks, dC 3.9e-8 m, 1743 accepted and 50 rejected substeps over 1 s; gcc, x86-64,
deterministic), so an error norm off by a factor 2 or more fails. The substep count is bounded on
both sides: with a fifth-order method the error per substep scales as h^5, so halving or
doubling the count means the error estimate is off by a factor of about 30.
"""

from __future__ import annotations

import numpy as np
from fmu_support import (
    fmu_dir,
    fmu_path,
    initialize,
    make_slave,
    model_description,
    reference,
    run_impulse,
    vr,
)

from fmu_build.reference import compare

#: Measured with the default settings (see the module docstring).
MEASURED = {"dq": 2.08e-7, "du1_rel": 6.75e-6, "dutip_rel": 8.05e-6, "dC": 3.86e-8}
SUBSTEPS = 1743


def test_default_accuracy_and_substeps_close_to_measurement(fmu_dir, model_description, vr,
                                                            reference) -> None:
    s = make_slave(fmu_dir, model_description)
    initialize(s)
    first = s.getReal([vr[k] for k in ("q1", "q2", "u1", "u18", "xC", "yC")])
    out = np.vstack([first, run_impulse(s, vr, 1000)])
    n_sub, n_rej = s.getReal([vr["integrator_substeps"], vr["integrator_rejected"]])
    s.terminate()
    s.freeInstance()
    err = compare(reference, out[:, 0:2], out[:, 2], out[:, 3], out[:, 4:6])
    for k, measured in MEASURED.items():
        assert err[k] <= 2.0 * measured, (k, err[k], measured)
    assert 0.5 * SUBSTEPS <= n_sub <= 2.0 * SUBSTEPS, n_sub
    # rejections are the exception (input jumps of the impulses), not the rule
    assert n_rej <= 0.1 * n_sub, (n_rej, n_sub)
