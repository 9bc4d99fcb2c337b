"""cosim settings: validation before anything runs, TOML/--set sources, hashing, CLI errors."""

from __future__ import annotations

import pathlib

import pytest

from cosim.cli import main
from cosim.settings import (
    FIELDS,
    Settings,
    SettingsError,
    load_toml,
    make_settings,
    settings_hash,
    to_dict,
)


def test_defaults_are_the_papers_tuning() -> None:
    s = Settings()
    assert (s.Hp, s.Hc) == (10, 5)
    assert (s.w_u1, s.w_u18, s.w_q1, s.w_q2, s.w_tau, s.w_dtau) == (3000, 2000, 4000, 7000,
                                                                    0.1, 0.1)
    assert s.weight_convention == "matlab" and s.Ts == 1e-3 and s.order == 3 and s.T == 1.0


@pytest.mark.parametrize(("values", "fragment"), [
    ({"Hcc": "3"}, "unknown setting 'Hcc' (did you mean Hc"),
    ({"Hp": "4", "Hc": "5"}, "must not exceed the prediction horizon"),
    ({"Hp": "-3"}, "'Hp' must be an integer >= 1"),
    ({"Hc": "0"}, "'Hc' must be an integer >= 1"),
    ({"scenario": "circle"}, "'scenario' must be one of observer, joint, cartesian, got 'circle'"),
    ({"Hp": "ten"}, "'Hp' must be of type int"),
    ({"order": "4"}, "'order' must be one of 3, 5, 7"),
    ({"lookahead": "maybe"}, "'lookahead' must be of type bool"),
    ({"C0_x": "-0.6"}, "out of reach"),
    ({"plant_E_scale": "0"}, "'plant_E_scale' must be a finite number > 0"),
    ({"schedule": "adaptive"}, "'schedule' must be one of"),
])
def test_bad_settings_are_rejected_with_a_clear_message(values: dict[str, str],
                                                        fragment: str) -> None:
    with pytest.raises(SettingsError, match=None) as exc:
        make_settings({"scenario": "cartesian", **values}, check_fmu=False)
    assert fragment in str(exc.value)


def test_missing_fmu_says_how_to_build_it(tmp_path: pathlib.Path) -> None:
    with pytest.raises(SettingsError) as exc:
        make_settings({"fmu": str(tmp_path / "none.fmu")})
    assert "python -m fmu_build" in str(exc.value)


@pytest.mark.parametrize("argv", [
    ["run", "joint", "--set", "Hcc=3"],
    ["run", "joint", "--set", "Hc=12"],
    ["run", "joint", "--set", "Hp=-1"],
    ["run", "spiral"],
    ["run", "joint", "--set", "fmu=/nonexistent/FlexibleFiveBar.fmu"],
])
def test_cli_rejects_before_running(argv: list[str], tmp_path: pathlib.Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ")
    assert not out.exists()  # nothing ran, nothing written


def test_help_lists_scenarios_and_every_setting(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    for sc in ("observer", "joint", "cartesian"):
        assert sc in text
    for name in FIELDS:
        assert f"  {name} " in text


@pytest.mark.parametrize("argv", [["--help"], ["settings"], ["run", "--help"],
                                  ["study", "--help"], ["report", "--help"], ["demo", "--help"]])
def test_help_fits_a_100_column_terminal(argv: list[str], monkeypatch: pytest.MonkeyPatch,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    """No line of the help (argparse's own wrapping at COLUMNS=100, and the settings, scenario
    and preset tables laid out by cosim.cli) is wider than 100 columns."""
    monkeypatch.setenv("COLUMNS", "100")
    try:
        main(argv)
    except SystemExit:
        pass
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) > 5
    wide = [ln for ln in lines if len(ln) > 100]
    assert not wide, wide[:3]


def test_study_and_demo_help_say_what_they_write(capsys: pytest.CaptureFixture[str]) -> None:
    for argv, words in ((["study", "--help"], ("stdout", "figure", "build/studies/figures")),
                        (["demo", "--help"], ("--out", "joint_nolookahead", "cartesian"))):
        with pytest.raises(SystemExit):
            main(argv)
        text = " ".join(capsys.readouterr().out.split())
        assert all(w in text for w in words), (argv, text)


def test_config_file_then_set(tmp_path: pathlib.Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text("Hp = 12\n[plant]\nplant_E_scale = 0.8\nplant_m_scale = 0.8\n")
    values = load_toml(cfg)
    assert values == {"Hp": 12, "plant_E_scale": 0.8, "plant_m_scale": 0.8}
    s = make_settings({**values, "Hp": "14"}, check_fmu=False)
    assert (s.Hp, s.plant_E_scale) == (14, 0.8)
    cfg.write_text("Hpp = 3\n")
    with pytest.raises(SettingsError, match="unknown setting 'Hpp'"):
        make_settings(load_toml(cfg), check_fmu=False)


def test_hash_is_stable_and_tracks_what_changes_results() -> None:
    a = make_settings({"scenario": "joint"}, check_fmu=False)
    b = make_settings(to_dict(a), check_fmu=False)  # round trip through the JSON form
    assert b == a and settings_hash(a) == settings_hash(b)
    assert settings_hash(a.replace(Hp=11)) != settings_hash(a)
    assert settings_hash(a.replace(seed=1)) != settings_hash(a)
    assert settings_hash(a.replace(realtime=True)) == settings_hash(a)
