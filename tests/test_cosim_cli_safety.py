"""``cosim run`` protects what it records: outputs checked before the run, atomic files, one
writer per record, SIGINT/SIGTERM save the partial record, a reader that refuses incomplete
files; and the console stays readable."""

from __future__ import annotations

import json
import math
import os
import pathlib
import re
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from cosim.cli import main
from cosim.outputs import OutputError, Reservation, read_csv, summary_text, write_run
from cosim.recorder import Recorder
from cosim.result import RunResult
from cosim.settings import DEFAULT_FMU, Settings

ROOT = pathlib.Path(__file__).resolve().parent.parent
PY = sys.executable


def fake_result(rows: int, seed: int) -> RunResult:
    """A run's result with random data (no simulation): what the writer must keep whole."""
    rec = Recorder(rows)
    data = np.random.default_rng(seed).standard_normal((rows, len(rec.columns)))
    data[:, 0] = np.arange(rows) * 1e-3
    return RunResult(Settings(), "ok", None, f"synthetic {seed}", rec.columns, data, {}, {})


def _cli(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([PY, "-m", "cosim", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def _wait_for(cond, timeout: float, what: str) -> None:
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            pytest.fail(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.05)


def _fmu_loaded(pid: int) -> bool:
    """The run's FMU is loaded (the master instantiates it right before the loop)."""
    try:
        return "cosim_fmu_" in pathlib.Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


@pytest.fixture(scope="module")
def fmu() -> str:
    if not DEFAULT_FMU.is_file():
        pytest.fail("dist/FlexibleFiveBar.fmu missing: run `make fmu` first")
    return str(DEFAULT_FMU)


# --- checks before the run ---------------------------------------------------------------------

@pytest.mark.parametrize("name", ["../x", "a/b", "/abs", ".hidden", "", "x" * 101, "a..b"])
def test_name_outside_out_is_refused(name: str, tmp_path: pathlib.Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    t0 = time.perf_counter()
    assert main(["run", "joint", "--out", str(out), "--name", name, "--quiet"]) == 2
    assert time.perf_counter() - t0 < 5  # refused before the run, not after it
    err = capsys.readouterr().err
    assert err.startswith("error: --name") and err.count("\n") == 1, err
    assert not out.exists() and not (tmp_path / "x.csv").exists()


def test_out_that_cannot_hold_files_is_refused(tmp_path: pathlib.Path,
                                               monkeypatch: pytest.MonkeyPatch,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    a_file = tmp_path / "file"
    a_file.write_text("x")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    if os.geteuid() == 0:  # root writes anywhere: make the permission check see what a user does
        real = os.access
        monkeypatch.setattr(os, "access", lambda p, m, *a, **k: False if pathlib.Path(p) == ro
                            else real(p, m, *a, **k))
    cases = {a_file: "is not a directory", a_file / "sub": "is not a directory",
             ro: "is not writable", ro / "sub": "cannot be created"}
    for out, fragment in cases.items():
        assert main(["run", "joint", "--out", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: --out") and fragment in err and err.count("\n") == 1, err
    assert list(ro.iterdir()) == []
    ro.chmod(0o755)


# --- atomic files, checked reader ----------------------------------------------------------------

def test_reader_refuses_truncated_replaced_or_orphaned_csv(tmp_path: pathlib.Path) -> None:
    files = write_run(fake_result(300, 1), tmp_path, "rec", plots=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.csv", "rec.json"]  # no litter
    d = read_csv(files["csv"])
    assert d["t"].size == 300
    doc = json.loads(files["json"].read_text())
    assert doc["csv"]["rows"] == 300 and len(doc["csv"]["sha256"]) == 64
    good = files["csv"].read_bytes()

    files["csv"].write_bytes(good[: len(good) * 2 // 3])  # cut mid-row, as a kill would
    with pytest.raises(OutputError, match="does not match its record"):
        read_csv(files["csv"])
    cut = good[: good.rindex(b"\n", 0, len(good) // 2) + 1]  # cut at a row boundary
    files["csv"].write_bytes(cut)
    with pytest.raises(OutputError, match="does not match its record"):
        read_csv(files["csv"])
    assert read_csv(files["csv"], verify=False)["t"].size < 300  # what the check prevents

    files["csv"].write_bytes(good)
    files["json"].unlink()
    with pytest.raises(OutputError, match="no rec.json next to it"):
        read_csv(files["csv"])


def test_a_record_replaces_the_old_one_whole(tmp_path: pathlib.Path) -> None:
    """Plots of an earlier record that the new one lacks go with it (no mixed records)."""
    (tmp_path / "rec_positions.png").write_bytes(b"old plot")
    (tmp_path / "other_positions.png").write_bytes(b"another record")
    (tmp_path / "rec.json").write_text(json.dumps({"files": ["rec.csv", "rec_positions.png",
                                                             "other_positions.png", "rec.json"]}))
    write_run(fake_result(20, 2), tmp_path, "rec", plots=False)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["other_positions.png", "rec.csv", "rec.json"]


_WRITER = textwrap.dedent("""
    import sys
    sys.path.insert(0, {root!r})
    sys.path.insert(0, {tests!r})
    from test_cosim_cli_safety import fake_result
    from cosim.outputs import write_run
    res = fake_result({rows}, {seed})
    print("ready", flush=True)
    write_run(res, {out!r}, "rec", plots=False)
    print("done", flush=True)
""")


def _writer(out: pathlib.Path, rows: int, seed: int) -> subprocess.Popen:
    code = _WRITER.format(root=str(ROOT), tests=str(ROOT / "tests"), rows=rows, seed=seed,
                          out=str(out))
    return subprocess.Popen([PY, "-c", code], stdout=subprocess.PIPE, text=True)


def _sha(p: pathlib.Path) -> str:
    import hashlib

    return hashlib.sha256(p.read_bytes()).hexdigest()


@pytest.mark.slow
def test_kill_during_writing_leaves_a_complete_record_or_a_refused_one(
        tmp_path: pathlib.Path) -> None:
    """SIGKILL a writer at several points of writing record B over a complete record A: the
    files under the record's name are always whole (A's or B's), and the reader returns A or B
    exactly or refuses; never a truncated table. The next writer is not blocked."""
    rows = 12_000
    ref_b = tmp_path / "ref_b"
    p = _writer(ref_b, rows, seed=11)
    assert p.stdout.readline().strip() == "ready"
    t0 = time.perf_counter()
    assert p.stdout.readline().strip() == "done" and p.wait(60) == 0
    t_write = time.perf_counter() - t0
    sha_b = _sha(ref_b / "rec.csv")

    out = tmp_path / "out"
    res_a = fake_result(rows, seed=7)
    killed_mid_write = 0
    outcomes = set()
    for frac in (0.05, 0.3, 0.6, 0.9):
        write_run(res_a, out, "rec", plots=False)
        sha_a = _sha(out / "rec.csv")
        p = _writer(out, rows, seed=11)
        assert p.stdout.readline().strip() == "ready"
        time.sleep(frac * t_write)
        p.send_signal(signal.SIGKILL)
        p.wait(30)
        killed_mid_write += p.stdout.read().strip() != "done"
        on_disk = _sha(out / "rec.csv")
        assert on_disk in (sha_a, sha_b)  # never a half-written file under the name
        described = json.loads((out / "rec.json").read_text())["csv"]["sha256"]
        assert described in (sha_a, sha_b)
        try:
            d = read_csv(out / "rec.csv")
        except OutputError as exc:
            assert on_disk != described and "does not match its record" in str(exc)
            outcomes.add("refused")
        else:
            assert on_disk == described
            ref = res_a if on_disk == sha_a else fake_result(rows, seed=11)
            np.testing.assert_allclose(d["t"], ref.data[:, 0], rtol=1e-9)
            outcomes.add("A" if on_disk == sha_a else "B")
    assert killed_mid_write >= 1, "no kill landed during the write: the test tested nothing"
    files = write_run(fake_result(50, 3), out, "rec", plots=False)  # no stale lock blocks it
    assert read_csv(files["csv"])["t"].size == 50
    assert sorted(p.name for p in out.iterdir()) == ["rec.csv", "rec.json"]  # staging cleaned
    assert outcomes  # (which outcomes occur depends on timing; each one is checked above)


# --- one writer per record ---------------------------------------------------------------------

def test_second_writer_of_a_record_is_refused(tmp_path: pathlib.Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    with Reservation(tmp_path, ["joint"]):
        assert main(["run", "joint", "--out", str(tmp_path), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert f"another run (pid {os.getpid()}) is writing 'joint'" in err
        with pytest.raises(OutputError, match="another run"):
            write_run(fake_result(5, 0), tmp_path, "joint", plots=False)
        write_run(fake_result(5, 0), tmp_path, "other", plots=False)  # other names are free
    assert not (tmp_path / ".joint.lock").exists()


@pytest.mark.slow
def test_concurrent_runs_into_one_out_never_mix(fmu: str, tmp_path: pathlib.Path) -> None:
    """Two `cosim run joint` into the same --out at once: one runs, the other is refused
    before it starts; the record on disk is one whole run. (Without --quiet: into a pipe the
    progress bar stays off.)"""
    args = ["run", "joint", "--set", "duration=3", "--set", "frozen_check=false",
            "--set", f"fmu={fmu}", "--out", str(tmp_path), "--no-plots"]
    procs = [_cli(*args), _cli(*args)]
    outs = [p.communicate(timeout=300) for p in procs]
    codes = sorted(p.returncode for p in procs)
    assert codes == [0, 2], outs
    refused = outs[[p.returncode for p in procs].index(2)][1]
    assert "another run (pid" in refused and refused.count("\n") == 1
    ran = outs[[p.returncode for p in procs].index(0)]
    assert ran[1] == "" and "== joint  [ok]" in ran[0]  # no progress bar into a pipe or log
    d = read_csv(tmp_path / "joint.csv")
    assert d["t"].size == 3001 and np.all(np.diff(d["t"]) > 0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["joint.csv", "joint.json"]


# --- SIGINT / SIGTERM --------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_during_the_loop_saves_the_partial_record(sig: signal.Signals, fmu: str,
                                                         tmp_path: pathlib.Path) -> None:
    p = _cli("run", "joint", "--set", "duration=60", "--set", f"fmu={fmu}", "--out",
             str(tmp_path), "--no-plots", "--quiet")
    _wait_for(lambda: _fmu_loaded(p.pid) or p.poll() is not None, 120, "the FMU to load")
    # inside the loop: the master prepares its per-step views of the 60 001 rows after the
    # FMU loads (a second or more on a loaded machine); 60 s of simulated time last minutes
    time.sleep(3.0)
    t_sig = time.perf_counter()
    p.send_signal(sig)
    out, err = p.communicate(timeout=60)
    assert time.perf_counter() - t_sig < 30  # stops at the next step, not at the end
    assert p.returncode == 130, (out, err)
    assert out == ""
    assert re.fullmatch(rf"interrupted by {sig.name} at t = [0-9.]+ s: partial record "
                        r"\(\d+ rows, status \"interrupted\"\) in .*joint\.csv, .*joint\.json\n",
                        err), err
    doc = json.loads((tmp_path / "joint.json").read_text())
    assert doc["status"] == "interrupted" and doc["failure"] == "interrupted"
    d = read_csv(tmp_path / "joint.csv")
    rows = d["t"].size
    assert 0 < rows < 60_001 and doc["meta"]["rows"] == rows
    assert np.allclose(d["t"], np.arange(rows) * 1e-3)  # every row up to the stop, complete
    assert np.all(np.isfinite(d["tau1"])) and np.all(np.isfinite(d["true_q1"]))
    assert math.isclose(float(err.split("t = ")[1].split(" s")[0]), rows * 1e-3, abs_tol=1.5e-3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["joint.csv", "joint.json"]


# --- console -----------------------------------------------------------------------------------

@pytest.mark.slow
def test_progress_bar_never_glues_onto_the_summary(fmu: str, tmp_path: pathlib.Path) -> None:
    """In a terminal (a pty for stdout and stderr) the bar is drawn, then cleared before the
    summary: each summary line starts at column 0 after the last carriage return."""
    import fcntl
    import pty
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # 100 columns
    p = subprocess.Popen([PY, "-m", "cosim", "run", "joint", "--set", "duration=0.5",
                          "--set", "frozen_check=false", "--set", f"fmu={fmu}", "--out",
                          str(tmp_path), "--no-plots"], cwd=ROOT, stdout=slave, stderr=slave)
    os.close(slave)
    chunks = []
    while True:
        try:
            b = os.read(master, 65536)
        except OSError:  # the child closed the terminal
            break
        if not b:
            break
        chunks.append(b)
    os.close(master)
    assert p.wait(120) == 0
    text = b"".join(chunks).decode("utf-8", "replace")
    assert "step/s]" in text  # the bar was drawn
    lines = text.replace("\r\n", "\n").split("\n")
    summary = [ln for ln in lines if "== joint" in ln or "k1 =" in ln or "files:" in ln]
    assert len(summary) == 3
    for ln in summary:
        visible = ln.split("\r")[-1]
        assert visible.lstrip().startswith(("== joint", "k1 =", "files:")), repr(ln)
        assert "step/s" not in visible, repr(ln)


def test_summary_explains_instability_and_percentages() -> None:
    res = fake_result(10, 0)
    res.merit.update({"est_u8_error_rel": 0.2982, "est_u_error_rel_worst": 1.3853,
                      "est_u8_error_rel_early": 0.03, "k1": 7e-3})
    res.meta.update({"frozen_rho_end": 1.000402, "motion_end": 0.5})
    text = summary_text(res)
    [rho_line] = [ln for ln in text.splitlines() if "spectral radius" in ln]
    assert "1.000402 > 1 (UNSTABLE as a linear loop" in rho_line
    assert "grows x e every 2.49 s" in rho_line  # Ts / ln(rho)
    for ln in text.splitlines():
        if "%" in ln:
            assert "in % of max|u_i|" in ln, ln
    res.meta["frozen_rho_end"] = 0.9993
    assert "0.999300 <= 1 (stable as a linear loop)" in summary_text(res)


def test_studies_write_under_build_unless_asked(tmp_path: pathlib.Path) -> None:
    from cosim.cli import parser
    from cosim.settings import SettingsError
    from cosim.studies.cli import output_paths

    for argv in (["study", "lookahead"], ["report"], ["report", "--reduced"],
                 ["study", "lookahead", "--reduced"]):
        md, figs = output_paths(parser().parse_args(argv))
        assert md.is_relative_to(ROOT / "build") and figs.is_relative_to(ROOT / "build"), argv
    md, figs = output_paths(parser().parse_args(["report", "--docs"]))
    assert md == ROOT / "docs" / "results.md" and figs == ROOT / "docs" / "figures"
    with pytest.raises(SettingsError, match="--docs"):
        output_paths(parser().parse_args(["report", "--docs", "--reduced"]))


def test_libcosim_example_of_the_docs_is_quiet(fmu: str) -> None:
    """The libcosimpy snippet of docs/fmu.md runs as written and prints nothing (libcosim's
    default log level prints ~140 lines for 100 steps)."""
    text = (ROOT / "docs" / "fmu.md").read_text()
    block = text.split("libcosimpy (OSP):", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    res = subprocess.run([PY, "-c", block], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout == "" and res.stderr == "", (res.stdout + res.stderr)[:2000]


# --- bad paths, refused before any work ----------------------------------------------------------

def _root_sees(monkeypatch: pytest.MonkeyPatch, *read_only: pathlib.Path) -> None:
    """As root writes anywhere, make the permission check see what a user sees."""
    if os.geteuid() == 0:
        real = os.access
        monkeypatch.setattr(os, "access", lambda p, m, *a, **k: False if pathlib.Path(p) in
                            read_only else real(p, m, *a, **k))


def _one_line_refusal(argv: list[str], fragment: str, capsys: pytest.CaptureFixture[str]
                      ) -> None:
    t0 = time.perf_counter()
    assert main(argv) == 2, argv
    assert time.perf_counter() - t0 < 10, argv  # refused before the runs, not after them
    cap = capsys.readouterr()
    assert cap.err.startswith("error: ") and cap.err.count("\n") == 1, cap.err
    assert fragment in cap.err, cap.err
    assert cap.out == ""


@pytest.mark.slow
def test_empty_out_is_refused_and_nothing_is_written(tmp_path: pathlib.Path) -> None:
    """``--out ''`` would be the current directory: refused, nothing written there."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.run([PY, "-m", "cosim", "run", "joint", "--out", "", "--set",
                        "duration=0.01", "--quiet"], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert p.stderr == "error: --out is empty: give a directory (e.g. --out .)\n"
    assert list(tmp_path.iterdir()) == []


def test_cache_that_is_a_file_or_unwritable_is_refused(tmp_path: pathlib.Path,
                                                       monkeypatch: pytest.MonkeyPatch,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    a_file = tmp_path / "file"
    a_file.write_text("x")
    ro = tmp_path / "ro"
    ro.mkdir()
    _root_sees(monkeypatch, ro)
    out, figs = tmp_path / "out", tmp_path / "figs"
    cases = {a_file: "--cache " + str(a_file) + " exists and is not a directory",
             ro: "is not writable", ro / "sub": "cannot be created", "": "--cache is empty"}
    for cache, fragment in cases.items():
        _one_line_refusal(["run", "joint", "--out", str(out), "--cache", str(cache),
                           "--quiet"], fragment, capsys)
        _one_line_refusal(["study", "lookahead", "--reduced", "--quiet", "--cache", str(cache),
                           "--fig-dir", str(figs)], fragment, capsys)
    assert not out.exists() and not figs.exists() and list(ro.iterdir()) == []


def test_figure_dir_and_report_file_that_cannot_be_written_are_refused(
        tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    a_file = tmp_path / "file"
    a_file.write_text("x")
    ro = tmp_path / "ro"
    ro.mkdir()
    _root_sees(monkeypatch, ro)
    cache = tmp_path / "cache"
    for figs, fragment in {a_file: "--fig-dir " + str(a_file) + " exists and is not a dir",
                           ro / "f": "--fig-dir " + str(ro / "f") + " cannot be created",
                           "": "--fig-dir is empty"}.items():
        _one_line_refusal(["study", "lookahead", "--reduced", "--quiet", "--cache", str(cache),
                           "--fig-dir", str(figs)], fragment, capsys)
        _one_line_refusal(["report", "--reduced", "--quiet", "--cache", str(cache),
                           "--out", str(tmp_path / "r.md"), "--fig-dir", str(figs)], fragment,
                          capsys)
    for md, fragment in {tmp_path: "is a directory, not a file",
                         ro / "r.md": "is not writable", a_file / "r.md": "is not a directory",
                         "": "--out is empty"}.items():
        _one_line_refusal(["report", "--reduced", "--quiet", "--cache", str(cache), "--out",
                           str(md), "--fig-dir", str(tmp_path / "figs")], fragment, capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "ro"]
    assert list(ro.iterdir()) == []


def test_config_that_is_a_directory_says_so(tmp_path: pathlib.Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    _one_line_refusal(["run", "joint", "--config", str(tmp_path), "--out",
                       str(tmp_path / "out")],
                      f"config file {tmp_path} is a directory, not a TOML file", capsys)
    _one_line_refusal(["run", "joint", "--config", "", "--out", str(tmp_path / "out")],
                      "--config is empty", capsys)
    assert list(tmp_path.iterdir()) == []


def test_a_run_refused_or_interrupted_at_its_start_leaves_no_out_directory(
        tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    """A refusal found when the run starts (e.g. the FMU of a refined plant cannot be
    built) and an interrupt before the first step remove the directories the run created,
    and keep the ones that were there."""
    import cosim.runner
    from cosim.settings import SettingsError

    def refused(*a, **k):
        raise SettingsError("building the plant FMU failed")

    def interrupted(s, *a, **k):
        return RunResult(s, "interrupted", "interrupted", "interrupted by SIGINT before the "
                         "first step", Recorder(1).columns,
                         np.zeros((0, len(Recorder(1).columns))), {}, {}), False

    there = tmp_path / "there"
    there.mkdir()
    (there / "keep.txt").write_text("x")
    for fake, code in ((refused, 2), (interrupted, 130)):
        monkeypatch.setattr(cosim.runner, "run_one", fake)
        for out in (tmp_path / "new" / "deeper", there):
            assert main(["run", "joint", "--out", str(out), "--quiet"]) == code
            capsys.readouterr()
        assert sorted(p.name for p in tmp_path.iterdir()) == ["there"]
        assert [p.name for p in there.iterdir()] == ["keep.txt"]


# --- settings that do not apply ------------------------------------------------------------------

@pytest.mark.parametrize(("argv", "fragment"), [
    (["run", "joint", "--set", "T=0.5"],
     "setting 'T' does not apply to the joint scenario: it is a setting of cartesian only"),
    (["run", "joint", "--set", "impulse=-5"],
     "setting 'impulse' does not apply to the joint scenario: it is a setting of observer"),
    (["run", "observer", "--set", "w_ee=1"],
     "setting 'w_ee' does not apply to the observer scenario: it is a setting of joint, "
     "cartesian only"),
    (["run", "cartesian", "--set", "dq1_deg=10", "--set", "ramp_time=0.3"],
     "setting 'dq1_deg' (and 'ramp_time') does not apply to the cartesian scenario"),
    (["run", "observer", "--set", "Hp=12"], "'Hp' does not apply to the observer scenario"),
])
def test_settings_that_do_not_apply_are_refused(argv: list[str], fragment: str,
                                                tmp_path: pathlib.Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    _one_line_refusal([*argv, "--out", str(tmp_path / "out"), "--quiet"], fragment, capsys)
    assert not (tmp_path / "out").exists()


def test_the_help_says_where_a_setting_applies() -> None:
    from cosim.settings import applies_to, field_help

    helps = {n: h for n, _, h in field_help()}
    assert helps["T"].startswith("cartesian: ") and helps["impulse"].startswith("observer: ")
    assert helps["w_ee"].startswith("joint, cartesian: ")
    assert not helps["plant_E_scale"].startswith(("joint", "cartesian", "observer"))
    assert applies_to("plant_E_scale") == ("observer", "joint", "cartesian")


def test_a_presets_setting_that_does_not_apply_is_left_out_with_a_warning(
        fmu: str, tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--preset opspace`` (MPC settings) with the open-loop observer scenario runs, with one
    warning line, and its settings are the defaults there."""
    from cosim.presets import PRESETS
    from cosim.settings import not_applying

    code = main(["run", "observer", "--preset", "opspace", "--set", "duration=0.01",
                 "--out", str(tmp_path), "--no-plots", "--quiet"])
    assert code == 0
    err = capsys.readouterr().err
    assert err.startswith("warning: preset opspace: ") and err.count("\n") == 1, err
    ignored = not_applying("observer", PRESETS["opspace"].values)
    assert "w_ee" in ignored and all(k in err for k in ignored), err
    doc = json.loads((tmp_path / "observer.json").read_text())
    assert doc["settings"]["w_ee"] == Settings().w_ee


def test_an_explicit_plant_mesh_that_contradicts_the_fmu_is_refused(
        fmu: str, tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    """An FMU stating the mesh 2,2,2,2 with ``plant_elements`` set to the default mesh: the
    file's mesh does not silently win."""
    import zipfile

    other = tmp_path / "other.fmu"
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(other, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "documentation/model_info.json":
                info = json.loads(data)
                info["elements"] = [2, 2, 2, 2]
                data = json.dumps(info).encode()
            zout.writestr(item, data)
    out = tmp_path / "out"
    for given in (["--set", "plant_elements=1,2,2,1"], ["--config", str(tmp_path / "c.toml")]):
        (tmp_path / "c.toml").write_text('plant_elements = "1,2,2,1"\n')
        _one_line_refusal(["run", "joint", "--set", f"fmu={other}", *given, "--out", str(out),
                           "--quiet"], f"fmu {other} is the mesh 2,2,2,2, plant_elements is "
                           "1,2,2,1: set one of them", capsys)
    assert not out.exists()


# --- failures say what happened ---------------------------------------------------------------

@pytest.mark.slow
def test_an_unreachable_scheduler_is_refused_at_once(tmp_path: pathlib.Path) -> None:
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.perf_counter()
    p = subprocess.run([PY, "-m", "cosim", "study", "lookahead", "--reduced", "--quiet",
                        "--scheduler", f"tcp://127.0.0.1:{port}", "--cache",
                        str(tmp_path / "c"), "--fig-dir", str(tmp_path / "f")], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert time.perf_counter() - t0 < 20  # Dask's own connect timeout is 30 s
    assert p.returncode == 2, p.stderr
    assert p.stderr == (f"error: cannot reach the Dask scheduler at tcp://127.0.0.1:{port}: "
                        "Connection refused (start one with `dask scheduler`, see "
                        "docs/cosim.md)\n")
    assert not (tmp_path / "c").exists()


@pytest.mark.slow
def test_ctrl_c_during_a_study_prints_one_line(tmp_path: pathlib.Path) -> None:
    """SIGINT to the whole process group (what Ctrl-C does), while the local cluster's
    workers compute: one line, exit 130, no worker's traceback."""
    p = subprocess.Popen([PY, "-m", "cosim", "study", "horizon-map", "--quiet",  # minutes
                          "--cache", str(tmp_path / "c"), "--fig-dir", str(tmp_path / "f")],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))

    cache = tmp_path / "c"
    # the cluster is up and computing once the first run is stored (a Ctrl-C during the
    # cluster's start, ~2 s, can be lost: the workers are started with SIGINT ignored)
    _wait_for(lambda: any(cache.glob("*.npz")) or p.poll() is not None, 180,
              "the first run of the study")
    assert p.poll() is None, "the study ended before the interrupt"
    os.killpg(p.pid, signal.SIGINT)
    out, err = p.communicate(timeout=90)
    assert p.returncode == 130, (out, err)
    assert re.fullmatch(r"interrupted: the runs completed so far are stored in .*; the same "
                        r"command goes on from there\n", err), err
