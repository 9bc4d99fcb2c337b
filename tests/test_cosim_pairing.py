"""Any plant against any controller model: the plant FMU finder/cache, the pairing checks, the
measurement mapping and the closed loop with a refined plant.

The closed-loop comparison (plant 2,2,2,2 against model 1,2,2,1, versus the matched pairing) is
run with the detuned controller of the spillover study (path schedule, unsquared weights,
observer measurement-noise std 3e-4 rad): the paper's tuning diverges on any refined plant
within a few milliseconds (docs/results.md, spillover), so it has no figures to compare.

Bounds of the comparison, relative to the matched pairing: k1 and the max end-effector error
within 2 %, k2 within 10 %, the peak gauge rotations within 3 %. Why: the figures are made by
the rigid motion and the two lowest elastic modes (38 and 47 Hz); below 60 Hz the sampled
responses of the two meshes from torque to gauges agree to 0.2 % (checked here), while the
169-190 Hz cluster is 6 % lower on 2,2,2,2, where the loop has little gain left. k2 is a
residual of a few tenths of a mrad after the motion, set by what is left of those higher
modes, hence the wider bound. Measured: k1, e within 0.3 %, k2 within 5 %. The negative
control reads u1 at the link-1 midpoint (u[4] = theta_1.1 on 2,2,2,2): k2 of the joint test
grows twelvefold and k1 of the line by 27 %, both far outside the bounds.
"""

from __future__ import annotations

import math
import pathlib
import shutil
import threading
import time
import zipfile
from typing import Any

import numpy as np
import pytest

from cosim import cache, plant_fmu
from cosim.master import run
from cosim.result import RunResult
from cosim.settings import DEFAULT_FMU, SettingsError, make_settings
from fmu_build.model.layout import GAUGE_LABELS, layout_for, state_map

DETUNED = {"schedule": "path", "weight_convention": "unsquared", "obs_meas_std": 3e-4,
           "frozen_check": False}
#: Relative bounds of the refined-plant figures against the matched pairing (module doc).
BOUNDS = {"k1": 0.02, "ee_error_max": 0.02, "k2": 0.10, "peak_u1": 0.03, "peak_u18": 0.03}
#: A wrong mapping: u1 read at the midpoint node of link 1 of the 2,2,2,2 mesh.
WRONG_U1 = "u[4]"
REFINED = (2, 2, 2, 2)


@pytest.fixture(scope="module")
def refined_fmu() -> pathlib.Path:
    """The 2,2,2,2 plant FMU from the cache (built once if missing, ~40 s)."""
    if not DEFAULT_FMU.is_file():
        pytest.fail(f"{DEFAULT_FMU} is missing: run `make fmu` first")
    return plant_fmu.ensure_fmu(REFINED)


_RUNS: dict[tuple[Any, ...], RunResult] = {}


def _run(scenario: str, plant: str, measured: tuple[str, ...] | None = None) -> RunResult:
    key = (scenario, plant, measured)
    if key not in _RUNS:
        _RUNS[key] = run(make_settings({"scenario": scenario, "plant_elements": plant,
                                        **DETUNED}), measured=measured)
    return _RUNS[key]


def mismatches(ref: RunResult, res: RunResult) -> list[str]:
    """Figures of ``res`` outside :data:`BOUNDS` of ``ref`` (or not completed)."""
    if not res.ok:
        return [f"run {res.status}: {res.message}"]
    out = []
    for k, rel in BOUNDS.items():
        a, b = ref.merit[k], res.merit[k]
        if not (math.isfinite(b) and abs(b - a) <= rel * abs(a)):
            out.append(f"{k} = {b:.4g} vs {a:.4g} matched (> {rel:.0%})")
    return out


# ------------------------------------------------------------------------- state mapping --
def test_state_map_is_the_identity_on_the_same_mesh() -> None:
    lay = layout_for((1, 2, 2, 1))
    assert np.array_equal(state_map(lay, lay), np.arange(lay.n_x))


@pytest.mark.slow
@pytest.mark.parametrize("plant", [(2, 2, 2, 2), (4, 4, 4, 4), (2, 4, 4, 2)])
def test_refined_plant_dofs_respond_like_the_model_dofs_they_map_to(plant: tuple) -> None:
    """Physical check of the mapping: at 2 Hz (quasi-static, far below every elastic mode) the
    response of each mapped plant DOF to each torque equals that of the model DOF to within 1 %
    of the largest response of its kind (rotations, translations); a mapping shifted by one DOF
    does not."""
    from pycontroller.linear_model import plant_model

    model, lay_p = layout_for((1, 2, 2, 1)), layout_for(plant)
    m = state_map(lay_p, model)
    assert np.all(m >= 0)  # nested refinements: every model DOF has its plant counterpart

    def response(elements: tuple) -> np.ndarray:
        lin = plant_model(elements=elements)
        n = lin.F.shape[0]
        return np.linalg.solve(2j * np.pi * 2.0 * np.eye(n) - lin.F, lin.G).real

    gm, gp = response((1, 2, 2, 1)), response(plant)
    rot = np.array([lab.startswith("theta") for lab in model.mesh.labels])

    def worst(mapping: np.ndarray) -> float:
        err = 0.0
        for kind in (rot, ~rot):
            idx = np.arange(model.u.start, model.u.stop)[kind]
            scale = np.max(np.abs(gm[idx]))
            err = max(err, float(np.max(np.abs(gp[mapping[idx]] - gm[idx])) / scale))
        return err

    assert worst(m) < 0.01
    shifted = m.copy()
    shifted[model.u] = np.roll(m[model.u], 1)
    assert worst(shifted) > 0.1


def test_measured_outputs_are_the_link_tips_on_every_mesh() -> None:
    model = layout_for((1, 2, 2, 1))
    for e in ((1, 2, 2, 1), (2, 2, 2, 2), (4, 4, 4, 4), (3, 1, 2, 5)):
        p = layout_for(e)
        names = plant_fmu.measured_names(p, model)
        assert [p.mesh.labels[int(n[1:]) - 1] for n in names[:2]] == list(GAUGE_LABELS)
        assert names[2:] == ("q1", "q2")
    assert plant_fmu.measured_names(layout_for((4, 4, 4, 4)), model)[:2] == ("u1", "u48")


@pytest.mark.slow
def test_refined_fmu_outputs_are_the_states_at_the_link_tips(refined_fmu: pathlib.Path) -> None:
    """In the FMU itself: after a torque pulse, the outputs u1 and u24 of the 2,2,2,2 FMU equal
    its states u[1] (theta_B(1)) and u[24] (theta_D(4)), and the alias u18 equals u24."""
    from cosim.fmu_plant import FmuPlant
    from fmu_build.model.plant import home_q

    lay = layout_for(REFINED)
    assert lay.mesh.labels[0] == "theta_B(1)" and lay.mesh.labels[23] == "theta_D(4)"
    p = FmuPlant(str(refined_fmu), home_q(), layout=lay,
                 measured=("u1", "u24", "u18", "q1"))
    try:
        for _ in range(5):
            p.step(np.array([0.3, -0.2]))
        y, _, x = p.read()
    finally:
        p.close()
    assert abs(y[0]) > 1e-5
    assert y[0] == x[lay.u.start] and y[1] == x[lay.u.start + 23] and y[2] == y[1]


# ------------------------------------------------------------------------ finding the FMU --
def test_resolve_finds_the_default_fmu_and_the_cached_refined_one(
        refined_fmu: pathlib.Path) -> None:
    s = make_settings({})
    assert plant_fmu.resolve(s) == s
    r = plant_fmu.resolve(make_settings({"plant_elements": "2, 2,2,2"}))
    assert pathlib.Path(r.fmu) == refined_fmu and r.plant_elements == "2,2,2,2"
    # an FMU given by path: its mesh is the plant's
    g = plant_fmu.resolve(make_settings({"fmu": str(refined_fmu)}))
    assert g.plant_elements == "2,2,2,2" and g.fmu == str(refined_fmu)
    with pytest.raises(SettingsError, match="is the mesh 2,2,2,2, plant_elements is 4,4,4,4"):
        plant_fmu.resolve(make_settings({"fmu": str(refined_fmu),
                                         "plant_elements": "4,4,4,4"}))


@pytest.mark.slow
def test_run_cache_key_holds_the_plant_fmu_content(refined_fmu: pathlib.Path) -> None:
    from cosim.fmu_plant import fmu_sha256

    a, b = make_settings({}), make_settings({"plant_elements": "2,2,2,2"})
    assert cache.run_key(a) != cache.run_key(b)
    assert cache.run_key(b) == cache.run_key(plant_fmu.resolve(b))
    assert fmu_sha256(plant_fmu.resolve(b).fmu) != fmu_sha256(a.fmu)


def test_fmu_key_follows_the_mesh_and_the_build_options() -> None:
    k = plant_fmu.fmu_key((2, 2, 2, 2), {"win64": False})
    assert k == plant_fmu.fmu_key((2, 2, 2, 2), {"win64": False})
    assert k != plant_fmu.fmu_key((2, 2, 2, 1), {"win64": False})
    assert k != plant_fmu.fmu_key((2, 2, 2, 2), {"win64": True})


def test_concurrent_requests_build_the_fmu_once(tmp_path: pathlib.Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """Two callers asking for the same missing FMU at once: one build, both get the file."""
    calls = []

    def fake_build(elements: tuple, out_dir: pathlib.Path, no_win64: bool,
                   progress: bool = False) -> pathlib.Path:
        calls.append(elements)
        time.sleep(0.3)
        out_dir.mkdir(parents=True, exist_ok=True)
        fmu = out_dir / "x.fmu"
        fmu.write_bytes(b"fmu")
        return fmu

    monkeypatch.setattr(plant_fmu, "build", fake_build)
    got: list[pathlib.Path] = []
    threads = [threading.Thread(target=lambda: got.append(
        plant_fmu.ensure_fmu((3, 3, 3, 3), tmp_path, log=False))) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(calls) == 1 and len(got) == 2 and got[0] == got[1] and got[0].is_file()
    rec = plant_fmu.build_record(got[0])
    assert rec is not None and rec["elements"] == [3, 3, 3, 3] and rec["wall_seconds"] >= 0.3


# ------------------------------------------------------------------------------- refusals --
def _edited_fmu(src: pathlib.Path, dst: pathlib.Path, edit: Any) -> str:
    """A copy of the FMU ``src`` whose modelDescription.xml is ``edit(text)``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = edit(data.decode()).encode()
            zout.writestr(item, data)
    return str(dst)


def _refused(fmu: str) -> str:
    s = make_settings({"fmu": fmu, "duration": 0.01})
    with pytest.raises(SettingsError) as exc:
        run(s)
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


@pytest.mark.slow
def test_other_link_lengths_are_refused_before_the_run(refined_fmu: pathlib.Path,
                                                       tmp_path: pathlib.Path) -> None:
    import re

    def longer_l1(text: str) -> str:
        return re.sub(r'(name="L1".*?start=")0\.3"', r'\g<1>0.35"', text, count=1,
                      flags=re.S)

    msg = _refused(_edited_fmu(refined_fmu, tmp_path / "long.fmu", longer_l1))
    assert "L1 = 0.35 m" in msg and "other link lengths" in msg


@pytest.mark.slow
def test_a_missing_gauge_output_is_refused_before_the_run(refined_fmu: pathlib.Path,
                                                          tmp_path: pathlib.Path) -> None:
    def drop_u24(text: str) -> str:
        return text.replace('name="u24"', 'name="gauge_renamed"', 1)

    msg = _refused(_edited_fmu(refined_fmu, tmp_path / "nogauge.fmu", drop_u24))
    assert "'u24'" in msg


def test_an_fmu_without_its_mesh_is_refused(tmp_path: pathlib.Path) -> None:
    bare = tmp_path / "bare.fmu"
    with zipfile.ZipFile(DEFAULT_FMU) as zin, zipfile.ZipFile(bare, "w") as zout:
        for item in zin.infolist():
            if item.filename != plant_fmu.MODEL_INFO:
                zout.writestr(item, zin.read(item.filename))
    assert "mesh is unknown" in _refused(str(bare))


def test_mesh_settings_are_validated() -> None:
    for bad in ("1,2,2", "0,2,2,1", "1,2,2,x", "9,9,9,9"):
        with pytest.raises(SettingsError, match="plant_elements"):
            make_settings({"plant_elements": bad})
    assert make_settings({"model_elements": " 1,2, 2,1"}).model_elements == "1,2,2,1"


# ---------------------------------------------------------------------------- closed loop --
@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["joint", "cartesian"])
def test_refined_plant_gives_the_matched_figures_within_bounds(refined_fmu: pathlib.Path,
                                                               scenario: str) -> None:
    ref, res = _run(scenario, "1,2,2,1"), _run(scenario, "2,2,2,2")
    assert ref.ok and res.meta["plant_mesh"] == list(REFINED)
    assert res.meta["model_mesh"] == [1, 2, 2, 1]
    assert res.meta["measured_variables"] == ["u1", "u24", "q1", "q2"]
    assert mismatches(ref, res) == []


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["joint", "cartesian"])
def test_negative_control_wrong_measurement_node_fails_the_bounds(refined_fmu: pathlib.Path,
                                                                  scenario: str) -> None:
    """u1 read at the link-1 midpoint instead of its tip: the comparison above must fail."""
    ref = _run(scenario, "1,2,2,1")
    wrong = _run(scenario, "2,2,2,2", (WRONG_U1, "u24", "q1", "q2"))
    assert layout_for(REFINED).mesh.labels[3] == "theta_1.1"
    assert mismatches(ref, wrong) != []


def test_paper_tuning_on_the_refined_plant_is_unstable_as_a_frozen_loop() -> None:
    """The spillover finding in one figure: the paper's design is stable on its own model at
    home (rho < 1) and not on the refined plant's linearization there (rho > 1)."""
    from cosim import control

    s = make_settings({})
    q = control.design_pose(s)
    assert control.frozen_spectral_radius(s, q, q) < 1.0
    r = make_settings({"plant_elements": "2,2,2,2"})
    assert control.frozen_spectral_radius(r, q, q) > 1.5


@pytest.mark.slow
def test_cached_fmu_dir_is_removable(refined_fmu: pathlib.Path, tmp_path: pathlib.Path) -> None:
    """The cache is a plain directory: a copy of an FMU found there runs as a given ``fmu``."""
    copy = tmp_path / "copy.fmu"
    shutil.copyfile(refined_fmu, copy)
    res = run(make_settings({"fmu": str(copy), "duration": 0.01, **DETUNED}))
    assert res.ok and res.meta["plant_mesh"] == list(REFINED)


# -------------------------------------------------------------------- studies and report --
@pytest.mark.cluster
@pytest.mark.slow
def test_a_study_runs_with_another_pairing(refined_fmu: pathlib.Path,
                                           tmp_path: pathlib.Path) -> None:
    """``study --set``: a study's runs take the pairing (here a refined model on the refined
    plant); its compact records hold the gauges under the default names (true_u18 = the
    run's tip gauge u24), so the renderers read the same signals on any model mesh."""
    from cosim.studies.report import run_study

    pairing = {"plant_elements": "2,2,2,2", "model_elements": "2,2,2,2"}
    res, recs, stats = run_study("lookahead", "reduced", tmp_path / "fig", tmp_path / "cache",
                                 jobs=1, progress=False, pairing=pairing)
    assert stats.errors == [] and res.table and recs
    r = recs[0]
    assert r.spec.settings.model_elements == "2,2,2,2" and r.spec.settings.plant_elements == \
        "2,2,2,2"
    full = run(r.spec.settings)
    d = full.signals()
    n = r.signals["t"].size
    assert "true_u24" in d and np.array_equal(r.signals["true_u18"], d["true_u24"][:n])
    assert np.array_equal(r.signals["true_u1"], d["true_u1"][:n])


def test_study_pairing_takes_only_the_pairing_settings() -> None:
    from cosim.studies.common import with_pairing
    from cosim.studies.report import study_specs

    with pytest.raises(SettingsError, match="pairing settings"):
        with_pairing(study_specs("lookahead", "reduced"), {"Hp": "5"})
    own = study_specs("spillover", "reduced", {"plant_elements": "4,4,4,4"})
    assert [sp.settings.plant_elements for sp in own] == ["1,2,2,1", "2,2,2,2"]
