"""A run says what shaped it: the preset and every setting that differs from the paper's
configuration (the defaults) reach the summary, the plot titles and the JSON, and the observer
scenario does not show the MPC settings it does not use; a plant FMU build relays its
progress to stderr."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from cosim import plant_fmu
from cosim.outputs import summary_text, write_json
from cosim.plots import settings_text
from cosim.presets import PRESETS, preset_values
from cosim.provenance import EXECUTION, provenance, recognise_preset
from cosim.result import RunResult
from cosim.settings import CLOSED_LOOP as CLOSED_LOOP_SCENARIOS
from cosim.settings import FIELDS, SCENARIOS, Settings, applies_to, make_settings, settings_hash

#: The settings only the closed-loop scenarios read (as their fields declare).
CLOSED_LOOP = tuple(n for n in FIELDS if applies_to(n) == CLOSED_LOOP_SCENARIOS)


def _other_value(name: str) -> object:
    """A value of setting ``name`` other than its default (validity is not needed here)."""
    f = FIELDS[name]
    d = f.default
    allowed = f.metadata.get("allowed")
    if allowed is not None and allowed.choices:
        return next(c for c in allowed.choices if c != d)
    if isinstance(d, bool):
        return not d
    if isinstance(d, int):
        return d + 1
    if isinstance(d, float):
        return 0.5 if not math.isfinite(d) or d == 0 else d * 0.5
    return "2,2,2,2" if d == "1,2,2,1" else d + "x"


def _flat(text: str) -> str:
    """``text`` with its line breaks and indents as single spaces (the summary is wrapped)."""
    return " ".join(text.split())


def _result(s: Settings) -> RunResult:
    t = np.arange(0.0, 0.01 + 1e-12, 1e-3)
    return RunResult(s, "ok", None, "completed", ["t"], t[:, None], {}, {"motion_end": 0.5})


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_every_setting_that_differs_is_named_in_its_place(scenario: str) -> None:
    """Each setting changed alone from the defaults lands in exactly one of the lists: the
    ones that shape the run, those the scenario ignores (another scenario's, or the MPC's in
    the open-loop test) and those that do not change the numbers."""
    for name in FIELDS:
        if name == "scenario":
            continue
        s = dataclasses.replace(Settings(scenario=scenario), **{name: _other_value(name)})
        p = provenance(s)
        where = [k for k, d in (("changed", p.changed), ("unused", p.unused),
                                ("execution", p.execution)) if name in d]
        assert len(where) == 1, (name, where)
        expected = ("execution" if name in EXECUTION else
                    "changed" if scenario in applies_to(name) else "unused")
        assert where == [expected], name
        assert len(p.changed) + len(p.unused) + len(p.execution) == 1, name
    assert provenance(Settings(scenario=scenario)).paper


def test_summary_title_and_json_name_the_differing_settings(tmp_path) -> None:
    s = make_settings({"scenario": "cartesian", "w_ee": 5e4, "tau_max": 1.5, "model_bank": 2,
                       "plant_elements": "2,2,2,2", "plant_integrator_tol": 1e-9,
                       "realtime": True}, check_fmu=False)
    res = _result(s)
    named = ("w_ee=50000", "tau_max=1.5", "model_bank=2", "plant_elements=2,2,2,2",
             "plant_integrator_tol=1e-09")
    summary, title = _flat(summary_text(res)), settings_text(res)
    for text in named:
        assert text in summary and text in title, text
    assert "realtime=true" in summary and "realtime" not in title  # said apart, not in titles
    assert "the paper's configuration" not in summary
    assert max(len(ln) for ln in summary_text(res).splitlines()[1:4]) <= 100
    write_json(res, tmp_path / "r.json", [])
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["shaped_by"]["differs_from_paper"] == {
        "w_ee": 5e4, "tau_max": 1.5, "model_bank": 2, "plant_elements": "2,2,2,2",
        "plant_integrator_tol": 1e-9}
    assert doc["shaped_by"]["not_shaping"] == {"realtime": True}
    # derived from the settings: the key of the cache is the same as before
    assert settings_hash(s) == settings_hash(dataclasses.replace(s))
    assert "shaped_by" not in doc["settings"]


def test_default_runs_say_they_are_the_papers_configuration() -> None:
    for sc in SCENARIOS:
        res = _result(make_settings({"scenario": sc}, check_fmu=False))
        assert "the paper's configuration (every setting at its default)" in _flat(
            summary_text(res))


def test_the_observer_summary_and_title_show_no_mpc_settings() -> None:
    for values in ({}, preset_values("opspace")):
        res = _result(make_settings({"scenario": "observer", **values}, check_fmu=False))
        summary, title = _flat(summary_text(res)), settings_text(res)
        for text in (summary, title):
            assert "open loop" in text
            for mpc in ("Hp=", "Hc=", "lookahead", "w_u1=", "w_ee=", "tau_max="):
                assert mpc not in text, (mpc, text)
    # the preset's one observer setting is what shaped it; its MPC settings are only named
    assert "preset opspace (obs_meas_std=0.00089)" in summary
    assert "ignored (not used by the observer scenario): Hp, Hc," in summary
    joint = summary_text(_result(make_settings({"scenario": "joint", "Hp": 12},
                                               check_fmu=False)))
    assert "Hp=12" in joint


def test_presets_are_recognised_by_their_values() -> None:
    for name in PRESETS:
        s = make_settings({"scenario": "cartesian", **preset_values(name)}, check_fmu=False)
        assert recognise_preset(s) == name
        p = provenance(s)
        assert set(p.from_preset) == {k for k, v in PRESETS[name].values.items()
                                      if v != FIELDS[k].default}
        assert f"preset {name} (" in settings_text(_result(s))
    # opspace-adaptive holds most of opspace's values but not its Hp: not opspace
    s = make_settings({"scenario": "joint", **preset_values("opspace"), "Hp": 20},
                      check_fmu=False)
    assert recognise_preset(s) is None and provenance(s).changed["Hp"] == 20
    assert recognise_preset(Settings()) is None


@pytest.mark.slow
def test_a_plant_build_relays_the_builders_progress_to_stderr(monkeypatch, capsys) -> None:
    monkeypatch.setattr(plant_fmu, "HEARTBEAT", 0.3)
    code = ("import time; print('[fmu_build] generating', flush=True); time.sleep(1.5); "
            "print('[fmu_build]   compiled a.c (linux64)', flush=True)")
    with subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True) as child:
        lines = plant_fmu._relay(child, "[cosim] plant FMU 2,2,2,2: ")
    out, err = capsys.readouterr()
    assert out == ""  # stdout stays the run's summary
    err_lines = err.splitlines()
    assert err_lines[0] == "[cosim] plant FMU 2,2,2,2: generating"
    assert err_lines[-1] == "[cosim] plant FMU 2,2,2,2: compiled a.c (linux64)"
    assert any(ln.startswith("[cosim] plant FMU 2,2,2,2: still building (")
               for ln in err_lines[1:-1])  # the silence between them is filled
    assert lines == ["[fmu_build] generating", "[fmu_build]   compiled a.c (linux64)"]
    with subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True) as child:
        plant_fmu._relay(child, None)  # quiet: nothing written
    assert capsys.readouterr() == ("", "")


def test_the_observer_scenario_does_not_read_the_closed_loop_settings() -> None:
    """Every setting of :data:`CLOSED_LOOP` changed at once leaves the open-loop record as it
    is (time, reference, measurements, true state, estimate, torques; not the wall times), so
    the observer's summary is right to leave them out."""
    from cosim.master import run
    from cosim.recorder import column_groups

    base = make_settings({"scenario": "observer", "duration": 0.03})
    changed = {"Hp": 20, "Hc": 3, "w_u1": 1.0, "w_u18": 2.0, "w_q1": 3.0, "w_q2": 4.0,
               "w_tau": 0.5, "w_dtau": 0.0, "w_ee": 100.0, "weight_convention": "unsquared",
               "lookahead": False, "T_ref": 0.01, "tau_max": 0.1, "dtau_max": 0.01,
               "schedule": "fixed", "schedule_step_deg": 2.0, "schedule_from": "reference",
               "schedule_interpolate": True, "deformation_ff": True, "model_bank": 1,
               "model_bank_ratio": 1.2, "model_bank_memory": 0.02, "model_bank_warmup": 0.0,
               "model_bank_switch": 1.1, "joint_error_bound": 0.1, "k2_start": 0.01,
               "k2_end": 0.02, "frozen_check": False}
    assert set(changed) == set(CLOSED_LOOP)
    other = base.replace(**changed)
    a, b = run(base), run(other)
    assert a.ok and b.ok and a.columns == b.columns
    timing = set(column_groups(a.layout)["timing"])
    keep = [i for i, c in enumerate(a.columns) if c not in timing]
    np.testing.assert_array_equal(a.data[:, keep], b.data[:, keep])
    assert provenance(other).changed == {"duration": 0.03} and provenance(other).unused
