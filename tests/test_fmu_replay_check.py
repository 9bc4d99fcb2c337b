"""fmu_build.replay_check: the held-input Radau reference against the impulse reference (the
same equations and solver, restarted at every 1 ms step against at the four switching times,
the torques indexed by step against taken from the impulse profile), and its input checks."""

from __future__ import annotations

import numpy as np
import pytest

from fmu_build import reference
from fmu_build.replay_check import DT, held_input_reference


@pytest.mark.slow
def test_held_input_reference_agrees_with_the_impulse_reference(tmp_path) -> None:
    """The impulse torques fed step by step (Radau restarted at every 1 ms step) reproduce the
    impulse reference (Radau across each 10 ms torque interval) over 25 ms: both solve to rtol
    1e-10, so they agree to far below the FMU's bar (1e-6 rad, 2 um); 1e-8 rad / 1e-8 m
    leaves room for the restarts' different error paths."""
    n = 25
    tau = np.array([reference.impulse_torque(k * DT) for k in range(n)])
    got = held_input_reference(tau, cache_dir=tmp_path)
    want = reference.cached_reference()
    assert got.x.shape == (n + 1, want.x.shape[1])
    n_z = want.x.shape[1] // 2
    dq = np.max(np.abs(got.x[:, -2:] - want.x[:n + 1, -2:]))
    du = np.max(np.abs(got.x[:, n_z:-2] - want.x[:n + 1, n_z:-2]))
    dC = np.max(np.abs(got.C - want.C[:n + 1]))
    assert dq < 1e-8 and du < 1e-8 and dC < 1e-8, (dq, du, dC)
    # cached: the second call reads the file (same numbers, no recomputation)
    again = held_input_reference(tau, cache_dir=tmp_path)
    assert np.array_equal(again.x, got.x) and again.seconds == got.seconds


@pytest.mark.parametrize("tau, match", [(np.zeros((3, 3)), "shape"), (np.zeros((0, 2)), "shape"),
                                        (np.array([[0.0, np.nan]]), "finite")])
def test_bad_torques_are_refused(tau: np.ndarray, match: str, tmp_path) -> None:
    with pytest.raises(ValueError, match=match):
        held_input_reference(tau, cache_dir=tmp_path)
