"""A model finer than its plant: the recorded true state at model DOFs the plant has no node for
is NaN, and every other column is the plant's state at the node with the same label.

The pairing is the 1,2,2,1 plant (the FMU in dist/, no other build) with the 2,2,2,2 model: the
model's link-1 and link-4 midpoint DOFs (``x_1.1 ... theta_4.1``) have no plant node. The
observer scenario applies prescribed torques, so the plant's motion does not depend on the
model: the matched run (1,2,2,1 model) records the same plant trajectory in the plant's own
numbering, which is the reference for every column.
"""

from __future__ import annotations

import numpy as np

from cosim.master import run
from cosim.settings import make_settings

DURATION = 0.03


def test_model_dofs_the_plant_lacks_are_nan_and_the_others_are_the_plants() -> None:
    base = {"scenario": "observer", "duration": DURATION}
    matched = run(make_settings(base))
    finer = run(make_settings({**base, "model_elements": "2,2,2,2"}))
    assert matched.ok and finer.ok, (matched.message, finer.message)
    assert finer.meta["plant_mesh"] == [1, 2, 2, 1] and finer.meta["model_mesh"] == [2, 2, 2, 2]
    plant_labels = list(matched.layout.mesh.labels)
    model_labels = list(finer.layout.mesh.labels)
    missing = [lab for lab in model_labels if lab not in plant_labels]
    assert sorted(missing) == sorted(f"{c}_{link}.1" for c in ("x", "y", "theta")
                                     for link in (1, 4))
    dp, dm = matched.signals(), finer.signals()
    for j, lab in enumerate(model_labels):
        for stem in ("u", "ud"):
            col = dm[f"true_{stem}{j + 1}"]
            if lab in missing:
                assert np.all(np.isnan(col)), f"{stem}{j + 1} ({lab}) is not NaN"
            else:
                ref = dp[f"true_{stem}{plant_labels.index(lab) + 1}"]
                assert np.array_equal(col, ref), f"{stem}{j + 1} ({lab}) is not the plant's"
    for name in ("q1", "q2", "qd1", "qd2"):
        assert np.array_equal(dm[f"true_{name}"], dp[f"true_{name}"])
    # the comparison means something: the plant moved and every mapped DOF responded
    mapped = [j for j, lab in enumerate(model_labels) if lab not in missing]
    assert all(np.max(np.abs(dm[f"true_u{j + 1}"])) > 0 for j in mapped)
    # the observer estimates every model DOF, and its worst relative error skips the NaN ones
    assert all(np.all(np.isfinite(dm[f"est_u{j + 1}"])) for j in range(len(model_labels)))
    assert np.isfinite(finer.merit["est_u_error_rel_worst"])
