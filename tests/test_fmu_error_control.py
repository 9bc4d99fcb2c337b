"""The default integrator's accuracy and cost on the impulse test, bounded close to measurement.

The accuracy bar of the impulse test (tests/test_fmu_accuracy.py) sits 5x above what the
default settings achieve, so an error estimate that is several times too small still passes it.
Here the bounds are about 2x the measured values (measured: dq 3.2e-7 rad, du1 2.5e-5 and du18
3.2e-5 of their peaks, dC 6.0e-8 m, 1482 accepted and 32 rejected substeps over 1 s; gcc, x86-64,
deterministic), so an error norm off by a factor 2 or more fails. The substep count is bounded on
both sides: with a fifth-order method the error per substep scales as h^5, so halving or
doubling the count means the error estimate is off by a factor of about 30.

Also the documented substep rules, exactly: fixed substeps are ceil(H/hmax) per step plus L after
an input jump (graded start), and the error control restarts from hmax/2^L after a jump.
"""

from __future__ import annotations

import numpy as np
from fmu_support import initialize, make_slave, run_impulse

from fmu_build.reference import compare

#: Measured with the default settings (see the module docstring).
MEASURED = {"dq": 3.22e-7, "du1_rel": 2.55e-5, "dutip_rel": 3.16e-5, "dC": 5.97e-8}
SUBSTEPS = 1482


def test_default_accuracy_and_substeps_close_to_measurement(fmu_dir, model_description, vr,
                                                            reference) -> None:
    s = make_slave(fmu_dir, model_description)
    initialize(s)
    first = s.getReal([vr[k] for k in ("q1", "q2", "u1", "u18", "xC", "yC")])
    out = np.vstack([first, run_impulse(s, vr, 1000)])
    n_sub, n_rej = s.getInteger([vr["integrator_substeps"], vr["integrator_rejected"]])
    s.terminate()
    s.freeInstance()
    err = compare(reference, out[:, 0:2], out[:, 2], out[:, 3], out[:, 4:6])
    for k, measured in MEASURED.items():
        assert err[k] <= 2.0 * measured, (k, err[k], measured)
    assert 0.5 * SUBSTEPS <= n_sub <= 2.0 * SUBSTEPS, n_sub
    # rejections are the exception (input jumps of the impulses), not the rule
    assert n_rej <= 0.1 * n_sub, (n_rej, n_sub)


def _per_step(s, vr, torques) -> tuple[list[int], list[int]]:
    """Accepted and rejected substeps in each 1 ms communication step, tau1 = ``torques[k]``."""
    acc, rej, prev = [], [], (0.0, 0.0)
    for k, t1 in enumerate(torques):
        s.setReal([vr["tau1"]], [t1])
        s.doStep(k * 1e-3, (k + 1) * 1e-3 - k * 1e-3)
        n, r = s.getInteger([vr["integrator_substeps"], vr["integrator_rejected"]])
        acc.append(int(n - prev[0]))
        rej.append(int(r - prev[1]))
        prev = (n, r)
    return acc, rej


def test_fixed_substeps_are_ceil_h_over_hmax_plus_the_graded_start(fmu_dir, model_description,
                                                                   vr) -> None:
    """integrator_error_control = 0 (docs/fmu.md): each step H is split into ceil(H/hmax) equal
    substeps (no extra one from round-off at H/hmax = 4 or 3), and after an input jump larger than
    integrator_restart_dtau the first one is replaced by h/2^L, h/2^L, ..., h/2: L more."""
    torques = [0.0] * 5 + [0.5] * 5 + [0.0] * 5   # jumps at steps 5 and 10
    for hmax, n in ((2.5e-4, 4), (3e-4, 4), (1e-3 / 3, 3), (1e-3, 1), (1.5e-3, 1)):
        for levels in (0, 3):
            s = make_slave(fmu_dir, model_description)
            initialize(s, reals={vr["integrator_hmax"]: hmax},
                       ints={vr["integrator_restart_levels"]: levels,
                             vr["integrator_error_control"]: 0})
            counts, _ = _per_step(s, vr, torques)
            s.freeInstance()
            expected = [n + (levels if k in (5, 10) else 0) for k in range(len(torques))]
            assert counts == expected, (hmax, levels, counts)


def test_error_control_restarts_from_hmax_over_2_to_the_levels(fmu_dir, model_description,
                                                               vr) -> None:
    """Error control after an input jump starts from hmax/2^L (docs/fmu.md) and grows at most
    4x per substep: with L = 20 and no floor (integrator_hmin = 0) the jump step needs at least
    n substeps with (4^n - 1)/3 >= 2^20, i.e. n >= 11, while at rest before the jump the
    controller has grown the substep to hmax (1 per step). The point of the graded start is
    that the controller does not first try a large substep across the jump and reject it: it
    rejects fewer substeps than without it (L = 0; measured 0 vs 3 at 0.2 N m, 1 vs 4 at
    0.5 N m)."""
    n_min = next(n for n in range(1, 40) if (4**n - 1) / 3 >= 2**20)
    for jump in (0.2, 0.5):
        torques = [0.0] * 30 + [jump]
        rejected = {}
        for levels in (20, 0):
            s = make_slave(fmu_dir, model_description)
            initialize(s, reals={vr["integrator_hmin"]: 0.0},
                       ints={vr["integrator_restart_levels"]: levels})
            counts, rej = _per_step(s, vr, torques)
            s.freeInstance()
            assert counts[25:30] == [1] * 5 and rej[25:30] == [0] * 5, (counts, rej)
            rejected[levels] = rej[30]
            if levels == 20:
                assert counts[30] >= n_min, counts
        assert rejected[20] < rejected[0], (jump, rejected)


def test_small_input_changes_start_from_the_remembered_first_substep(fmu_dir, model_description,
                                                                      vr) -> None:
    """An input that changes by less than integrator_restart_dtau at every step (a 5 Hz sine
    of 0.3 N m plus a +-0.03 N m alternation, steps of at most 0.07 N m, like a controller's
    moves): each step's first substep starts from what the previous change's first substep
    proposed, so the new transient rarely rejects it. Measured (tol 5e-8, raw estimate): 7.0
    accepted and 0.02 rejected substeps per step; starting from the quiet end's proposal
    instead, 10.4 and 3.4."""
    k = np.arange(200)
    torques = 0.3 * np.sin(2 * np.pi * 5 * k * 1e-3) + 0.03 * (-1.0) ** k
    assert np.abs(np.diff(torques)).max() < 0.1  # below integrator_restart_dtau: no restart
    s = make_slave(fmu_dir, model_description)
    initialize(s, reals={vr["integrator_tol"]: 5e-8}, ints={vr["integrator_error_norm"]: 0})
    acc, rej = _per_step(s, vr, list(torques))
    s.freeInstance()
    assert np.mean(rej[20:]) <= 0.5, np.mean(rej[20:])
    assert np.mean(acc[20:]) <= 9.0, np.mean(acc[20:])
