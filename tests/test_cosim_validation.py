"""Every setting is checked before anything runs, from the settings' one description; FMU load
files that cannot be loaded are refused before anything runs and leave nothing behind."""

from __future__ import annotations

import math
import os
import pathlib
import re
import tempfile
import typing
import zipfile

import numpy as np
import pytest

from cosim.cli import main
from cosim.settings import (
    DEFAULT_FMU,
    FIELDS,
    MAX_DESIGNS,
    Allowed,
    Settings,
    SettingsError,
    load_toml,
    make_settings,
    parse_assignments,
    validate,
)

HINTS = typing.get_type_hints(Settings)
NUMERIC = [n for n in FIELDS if HINTS[n] in (int, float)]


def test_every_number_and_word_declares_what_it_accepts() -> None:
    """The accepted values live on each field; free text is only the FMU path."""
    for name, f in FIELDS.items():
        allowed = f.metadata.get("allowed")
        if HINTS[name] in (int, float) or (HINTS[name] is str and name != "fmu"):
            assert isinstance(allowed, Allowed), name
            assert allowed.problem(f.default) is None, f"default of {name} is not accepted"


@pytest.mark.parametrize("name", [n for n in NUMERIC if HINTS[n] is float])
def test_non_finite_floats_are_refused_unless_inf_means_none(name: str) -> None:
    allowed = FIELDS[name].metadata["allowed"]
    for bad in (math.nan, -math.inf) + (() if allowed.inf_ok else (math.inf,)):
        with pytest.raises(SettingsError) as exc:
            make_settings({name: bad}, check_fmu=False)
        msg = str(exc.value)
        assert f"setting {name!r} must be" in msg and "\n" not in msg, msg


@pytest.mark.parametrize("name", NUMERIC)
def test_limits_are_enforced_at_the_edges(name: str) -> None:
    """Just outside a declared bound is refused; the bound itself follows ``lo_open``."""
    allowed: Allowed = FIELDS[name].metadata["allowed"]
    if allowed.choices or allowed.lo == -math.inf:
        return
    integer = HINTS[name] is int
    outside = allowed.lo - (1 if integer else max(1e-9, abs(allowed.lo) * 1e-9))
    with pytest.raises(SettingsError, match=f"setting {name!r} must be"):
        make_settings({name: outside}, check_fmu=False)
    assert (allowed.problem(allowed.lo) is None) == (not allowed.lo_open)


@pytest.mark.parametrize(("sets", "fragment"), [
    (["ramp_time=inf"], "'ramp_time' must be a finite number > 0"),
    (["duration=nan"], "'duration' must be a finite number"),
    (["k2_start=nan"], "'k2_start' must be a finite number >= 0"),
    (["dq1_deg=nan"], "'dq1_deg' must be a finite number >= -180"),
    (["T_ref=nan"], "'T_ref' must be a finite number >= 0"),
    (["torque_psd=inf"], "'torque_psd' must be a finite number > 0"),
    (["design_dq1_deg=nan"], "'design_dq1_deg' must be a finite number"),
    (["seed=-1"], "'seed' must be an integer >= 0"),
    (["w_tau=0", "w_dtau=0"], "needs w_tau > 0 or w_dtau > 0"),
    (["schedule=grid", "schedule_step_deg=0.05"], f"more than the limit of {MAX_DESIGNS}"),
    (["schedule=path", "schedule_step_deg=0.01"], f"more than the limit of {MAX_DESIGNS}"),
    (["Ts=1e-7"], "more than the limit of"),
    (["dq1_deg=170"], "leaves the workspace"),
    (["design_dq1_deg=170"], "design pose"),
    (["Hp=1e3"], "'Hp' must be of type int"),
    (["ramp_time=1e400"], "'ramp_time' must be a finite number > 0"),
    (["plant_integrator_tol=0"], "'plant_integrator_tol' must be < 0 (the FMU's default) or "
                                 "in [1e-14, 0.01], got 0.0"),
    (["plant_integrator_tol=0.5"], "'plant_integrator_tol' must be < 0"),
    (["plant_integrator_hmin=2"], "'plant_integrator_hmin' must be < 0 (the FMU's default) or "
                                  "in [0, 1], got 2.0"),
    (["plant_integrator_hmin=nan"], "'plant_integrator_hmin' must be a finite number"),
])
def test_cli_refuses_bad_values_in_one_line(sets: list[str], fragment: str,
                                            tmp_path: pathlib.Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    argv = ["run", "joint", "--out", str(out), "--quiet"]
    for s in sets:
        argv += ["--set", s]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert fragment in err
    assert not out.exists()  # refused before anything ran or was written


def test_cartesian_line_through_the_unreachable_core_is_refused(
        capsys: pytest.CaptureFixture[str], tmp_path: pathlib.Path) -> None:
    """Both end points are reachable, the middle of the line is not (closer than L1 to A)."""
    argv = ["run", "cartesian", "--out", str(tmp_path / "o")]
    for s in ("C0_x=-0.35", "C0_y=0.2", "Cf_x=0.6", "Cf_y=0.2"):
        argv += ["--set", s]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: cartesian line") and "leaves the workspace" in err


@pytest.mark.parametrize(("content", "fragment"), [
    (b"\x00\x01\xff\xfe\x80binary", "is not UTF-8 text"),
    (b"Hp = = 3\n", "is not valid TOML"),
    (b"Hp = [1, 2]\n", "'Hp' must be an integer"),
    (b"ramp_time = nan\n", "'ramp_time' must be a finite number > 0"),
    (b"[a]\nHp = 3\n[b]\nHp = 4\n", "given twice"),
    # TOML is typed: a string is no number or boolean, a float no integer
    (b'duration = "0.01"\n', "'duration' must be a number (no quotes"),
    (b'lookahead = "false"\n', "'lookahead' must be a boolean (true or false), got 'false'"),
    (b"Hp = 12.0\n", "'Hp' must be an integer (no quotes, no decimal point), got 12.0"),
    (b"seed = true\n", "'seed' must be an integer"),
    (b"plant_elements = 2\n", "'plant_elements' must be a string"),
    (b"T = 0.5\n", "'T' does not apply to the joint scenario"),
])
def test_cli_refuses_bad_config_files(content: bytes, fragment: str, tmp_path: pathlib.Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_bytes(content)
    assert main(["run", "joint", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and fragment in err, err
    assert not (tmp_path / "o").exists()


def test_typed_toml_values_of_the_right_type_are_taken(tmp_path: pathlib.Path) -> None:
    """An integer where a number is expected, inf and a mesh string are TOML values of the
    right type; ``--set`` values stay text, coerced."""
    cfg = tmp_path / "c.toml"
    cfg.write_text('duration = 1\ntau_max = inf\nHp = 12\nlookahead = false\n'
                   'model_elements = "1,2,2,1"\n')
    values = load_toml(cfg)
    s = make_settings(values, check_fmu=False)
    assert (s.duration, s.tau_max, s.Hp, s.lookahead) == (1.0, math.inf, 12, False)
    s = make_settings(parse_assignments(["Hp=12", "lookahead=false"]), check_fmu=False)
    assert (s.Hp, s.lookahead) == (12, False)


@pytest.mark.parametrize("schedule", ["grid", "path", "ltv"])
@pytest.mark.parametrize("scenario", ["joint", "cartesian"])
@pytest.mark.parametrize("step", [2.0, 5.0, 10.0])
def test_design_count_is_the_number_the_schedule_builds(schedule: str, scenario: str,
                                                         step: float) -> None:
    """The limit counts the designs without building them: same count as the pose lists the
    schedule is built from."""
    from cosim.control import design_count, grid_poses, path_poses
    from cosim.scenarios import build

    s = Settings(scenario=scenario, schedule=schedule, schedule_step_deg=step)
    sc = build(s)
    q = sc.q_D[:sc.n_steps + 1]
    poses = grid_poses if schedule == "grid" else path_poses
    assert design_count(s) == len(poses(q, math.radians(step)))


def test_help_states_the_accepted_values(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["settings"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "prediction horizon [samples]; an integer >= 1 and <= 200" in text
    assert "a number > 0 or inf" in text  # tau_max


def test_defaults_still_validate() -> None:
    for scenario in ("observer", "joint", "cartesian"):
        validate(Settings(scenario=scenario), check_fmu=False)


# --- FMU load failures -------------------------------------------------------------------------

def _rewrite(src: pathlib.Path, dst: pathlib.Path, drop: str = "", extra: str = "") -> None:
    """Copy the FMU ``src`` to ``dst`` without the members starting with ``drop`` and with an
    extra member named ``extra``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            if drop and item.filename.startswith(drop):
                continue
            zout.writestr(item, zin.read(item.filename))
        if extra:
            zout.writestr(zipfile.ZipInfo(extra), b"outside the unzip directory")


def _stored_copy(src: pathlib.Path, dst: pathlib.Path) -> None:
    """Copy the FMU ``src`` to ``dst`` uncompressed, then flip a byte inside the binary's
    data: the archive stays readable and its member fails its CRC check."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_STORED) as zout:
        for item in zin.infolist():
            zout.writestr(item.filename, zin.read(item.filename), zipfile.ZIP_STORED)
    with zipfile.ZipFile(dst) as z:
        info = next(i for i in z.infolist() if i.filename.startswith("binaries/linux64/"))
    raw = bytearray(dst.read_bytes())
    head = raw[info.header_offset:info.header_offset + 30]
    start = info.header_offset + 30 + int.from_bytes(head[26:28], "little") + \
        int.from_bytes(head[28:30], "little")
    raw[start + info.file_size // 2] ^= 0xFF
    dst.write_bytes(bytes(raw))


#: Each broken FMU and what its one-line refusal says.
BAD_FMUS = {"absolute path": "outside its directory",
            "no linux64 binary": "has no binary for this platform (binaries/linux64/",
            "not a zip": "is not a zip archive",
            "truncated": "is not a zip archive, or a truncated one",
            "bad CRC": "fails the CRC check",
            "bad deflate": "does not decompress"}


@pytest.fixture()
def bad_fmus(tmp_path: pathlib.Path) -> dict[str, pathlib.Path]:
    if not DEFAULT_FMU.is_file():
        pytest.fail("dist/FlexibleFiveBar.fmu missing: run `make fmu` first")
    out = {k: tmp_path / f"{k.replace(' ', '_')}.fmu" for k in BAD_FMUS}
    _rewrite(DEFAULT_FMU, out["absolute path"], extra="/tmp/cosim-evil/x.txt")
    _rewrite(DEFAULT_FMU, out["no linux64 binary"], drop="binaries/linux64/")
    out["not a zip"].write_text("this is not an FMU\n")
    good = DEFAULT_FMU.read_bytes()
    out["truncated"].write_bytes(good[:len(good) * 2 // 3])
    _stored_copy(DEFAULT_FMU, out["bad CRC"])
    with zipfile.ZipFile(DEFAULT_FMU) as z:  # a byte of the compressed binary flipped
        info = next(i for i in z.infolist() if i.filename.startswith("binaries/linux64/"))
    raw = bytearray(good)
    raw[info.header_offset + 30 + len(info.filename) + len(info.extra) + 100] ^= 0xFF
    out["bad deflate"].write_bytes(bytes(raw))
    return out


@pytest.mark.parametrize("kind", list(BAD_FMUS))
def test_a_broken_fmu_file_is_refused_before_anything_runs(
        kind: str, bad_fmus: dict[str, pathlib.Path], tmp_path: pathlib.Path,
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """One line ``error: fmu FILE ...`` naming the problem, exit 2, no summary, no temporary
    path; an earlier record of the same name is kept and nothing is extracted."""
    from cosim.master import run

    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    with pytest.raises(SettingsError, match=re.escape(BAD_FMUS[kind])):
        run(make_settings({"scenario": "joint", "duration": 0.01, "frozen_check": False,
                           "fmu": str(bad_fmus[kind])}))
    assert list(scratch.iterdir()) == []
    out = tmp_path / "out"
    out.mkdir()
    good = {"joint.csv": b"t\n0\n", "joint.json": b"{}"}  # stands for an earlier record
    for n, b in good.items():
        (out / n).write_bytes(b)
    code = main(["run", "joint", "--set", f"fmu={bad_fmus[kind]}", "--set", "duration=0.01",
                 "--out", str(out), "--quiet", "--no-plots"])
    assert code == 2
    cap = capsys.readouterr()
    assert cap.out == ""  # no summary of placeholders
    assert cap.err == f"error: fmu {bad_fmus[kind]} " + cap.err.split(" ", 3)[3], cap.err
    assert cap.err.count("\n") == 1 and BAD_FMUS[kind] in cap.err, cap.err
    assert str(scratch) not in cap.err and tempfile.gettempdir() not in cap.err.replace(
        str(tmp_path), "")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == good
    assert list(scratch.iterdir()) == []
    assert not pathlib.Path("/tmp/cosim-evil").exists()


@pytest.mark.parametrize("kind", ["absolute path", "no linux64 binary", "not a zip"])
def test_the_plant_removes_what_it_extracted_from_a_broken_fmu(
        kind: str, bad_fmus: dict[str, pathlib.Path], tmp_path: pathlib.Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Loaded without the check (``FmuPlant`` directly), a broken FMU fails with FmuError
    and leaves no extraction directory."""
    from cosim.fmu_plant import FmuError, FmuPlant
    from fmu_build.model.plant import home_q

    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    with pytest.raises(FmuError) as err:
        FmuPlant(str(bad_fmus[kind]), home_q())
    assert str(scratch) not in str(err.value)  # no temporary path in the message
    assert list(scratch.iterdir()) == []
    assert not pathlib.Path("/tmp/cosim-evil").exists()


def test_validation_is_cheap_for_the_default_and_bounded_for_schedules() -> None:
    """Validation runs for every settings object of a study: it must not build designs."""
    import time

    from cosim.control import design_count

    t0 = time.perf_counter()
    for _ in range(20):
        make_settings({"scenario": "cartesian", "schedule": "path"}, check_fmu=False)
    assert (time.perf_counter() - t0) / 20 < 0.25
    assert np.isfinite(design_count(Settings(scenario="cartesian", schedule="grid")))


@pytest.mark.slow
def test_extraction_is_shared_by_the_instances_of_a_process_and_removed_at_exit(
        tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """One extraction per FMU content and process: a second instance (after the first one
    closed, or beside it) loads the same directory; another FMU content gets its own; the
    process's exit hook (``fmu_unpack.clear``) removes them; directories of dead processes
    are swept on the first extraction, those of live ones are not."""
    from cosim import fmu_unpack
    from cosim.fmu_plant import FmuPlant
    from fmu_build.model.plant import home_q

    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    fmu_unpack.clear()
    monkeypatch.setattr(fmu_unpack, "_swept", [])
    dead = scratch / f"{fmu_unpack.PREFIX}999999999-x"  # no such pid
    live = scratch / f"{fmu_unpack.PREFIX}1-x"  # init: alive
    other = scratch / "cosim_fmu_1234_abc"  # another naming: never touched
    for d in (dead, live, other):
        d.mkdir()
    p = FmuPlant(str(DEFAULT_FMU), home_q())
    made = sorted(set(scratch.iterdir()) - {live, other})
    assert len(made) == 1 and made[0].name.startswith(f"{fmu_unpack.PREFIX}{os.getpid()}-")
    p.close()
    assert made[0].is_dir()  # kept for the next instance
    p2 = FmuPlant(str(DEFAULT_FMU), home_q())
    p3 = FmuPlant(str(DEFAULT_FMU), home_q())
    assert p2.unpacked is p3.unpacked and p2.unpacked.directory == str(made[0])
    y2, y3 = (np.array(q.read()[0]) for q in (p2, p3))
    p2.step(np.array([0.5, 0.0]))
    assert np.array_equal(p3.read()[0], y3) and np.array_equal(y2, y3)  # separate instances
    p2.close()
    p3.close()
    copy = tmp_path / "copy.fmu"
    _rewrite(DEFAULT_FMU, copy, extra="documentation/extra.txt")  # another content
    p4 = FmuPlant(str(copy), home_q())
    assert p4.unpacked.directory != str(made[0])
    p4.close()
    assert len(set(scratch.iterdir()) - {live, other}) == 2
    fmu_unpack.clear()
    assert set(scratch.iterdir()) == {live, other}
