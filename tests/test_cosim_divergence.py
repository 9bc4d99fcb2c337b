"""A closed loop that diverges until the FMU gives up is reported as a divergence (what grew,
how fast, and the FMU's message); an FMU failure of a loop that was not growing stays an FMU
failure."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest

from cosim.cli import main
from cosim.divergence import GROWTH, growth
from cosim.fmu_plant import FmuError, FmuPlant
from cosim.master import run
from cosim.settings import DEFAULT_FMU, make_settings

TS = 1e-3


def test_growth_finds_an_exponential_and_not_a_steady_oscillation() -> None:
    t = np.arange(400) * TS
    steady = np.sin(2 * np.pi * 40 * t)  # same amplitude in both windows
    rate = 30.0  # 1/s: x e^(30 * 0.05) = x4.5 over a 50-step window
    growing = np.exp(rate * t) * np.sin(2 * np.pi * 40 * t)
    assert growth(t, {"tau1": (steady, "N m")}) is None
    text = growth(t, {"tau1": (steady, "N m"), "tau2": (growing, "N m")})
    assert text is not None and text.startswith("|tau2| grew x")
    factor = float(text.split(" grew x")[1].split()[0])
    assert factor == pytest.approx(np.exp(rate * 0.05), rel=0.15)
    # just below the threshold: not a divergence
    slow = np.exp(np.log(GROWTH * 0.9) / 0.05 * t) * np.sin(2 * np.pi * 40 * t)
    assert growth(t, {"tau1": (slow, "N m")}) is None
    assert growth(t[:3], {"tau1": (growing[:3], "N m")}) is None  # too few rows to tell


@pytest.fixture(scope="module")
def fmu() -> str:
    if not DEFAULT_FMU.is_file():
        pytest.fail("dist/FlexibleFiveBar.fmu missing: run `make fmu` first")
    return str(DEFAULT_FMU)


def test_a_diverging_joint_move_is_reported_as_a_divergence(
        fmu: str, tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The README's example: the FMU discards a step at 0.911 s after the torque grew."""
    code = main(["run", "joint", "--set", "dq1_deg=70", "--set", "dq2_deg=50", "--out",
                 str(tmp_path), "--no-plots", "--quiet"])
    assert code == 1
    err = capsys.readouterr().err
    assert err.startswith("RUN FAILED (diverged): closed loop diverged at t = 0.91"), err
    assert "|tau1| grew x" in err and "then the FMU gave up: FMU fmi2DoStep" in err, err
    assert "elastic displacement exceeds" in err  # the FMU's own message is kept
    doc = json.loads((tmp_path / "joint.json").read_text())
    assert doc["status"] == "failed" and doc["failure"] == "diverged"


def _failing_step(monkeypatch: pytest.MonkeyPatch, at: float) -> None:
    real = FmuPlant.step

    def step(self, tau):  # noqa: ANN001, ANN202
        if self.t >= at - 1e-9:
            raise FmuError(f"FMU fmi2DoStep at t = {self.t:.4f} s returned fmi2Discard")
        return real(self, tau)

    monkeypatch.setattr(FmuPlant, "step", step)


@pytest.mark.parametrize("scenario", ["joint", "observer"])
def test_an_fmu_failure_of_a_loop_that_does_not_grow_stays_an_fmu_failure(
        scenario: str, fmu: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Negative control: the paper's joint move (torques settled by 0.3 s) and the open-loop
    observer test, with the FMU failing at 0.3 s."""
    _failing_step(monkeypatch, 0.3)
    res = run(make_settings({"scenario": scenario, "duration": 0.4, "frozen_check": False,
                             "fmu": fmu}))
    assert res.status == "failed" and res.failure == "fmu", res.message
    assert res.message.startswith("FMU fmi2DoStep at t = 0.3")


@pytest.mark.parametrize(("e_scale", "kind"), [(0.8, "diverged"), (1.0, "fmu")])
def test_an_fmu_failure_too_early_to_watch_a_growth_asks_the_frozen_loop(
        e_scale: float, kind: str, fmu: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The FMU failing at 2 ms (three rows: too few to compare two windows) of a joint run:
    with the plant's E 20 % low the frozen loop is unstable from the start (radius 1.59): a
    divergence, both said; on the nominal plant (radius 0.9993): an FMU failure (control)."""
    _failing_step(monkeypatch, 0.002)
    res = run(make_settings({"scenario": "joint", "duration": 0.05, "frozen_check": False,
                             "plant_E_scale": e_scale, "fmu": fmu}))
    assert res.status == "failed" and res.failure == kind, res.message
    assert res.data.shape[0] == 3
    if kind == "diverged":
        assert res.message.startswith("closed loop diverged at t = 0.002 s: its frozen loop "
                                      "is unstable from the start (spectral radius 1.589")
        assert "then the FMU gave up: FMU fmi2DoStep at t = 0.0020 s" in res.message
    else:
        assert res.message.startswith("FMU fmi2DoStep at t = 0.0020 s"), res.message
