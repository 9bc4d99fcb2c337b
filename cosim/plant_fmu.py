"""The plant's FMU for a run: found for the plant mesh, or built once into a content-keyed cache,
and paired with the controller's design model.

- :func:`resolve` gives the settings a run actually uses: ``fmu`` the file of the plant mesh
  (``plant_elements``) and ``plant_elements`` the mesh of that file. With the default ``fmu``
  (``dist/FlexibleFiveBar.fmu``), a plant mesh other than that file's is taken from the cache
  (:func:`ensure_fmu`, built there when missing). An ``fmu`` set to another file is used as it
  is: its mesh is the plant's, and ``plant_elements``, if set as well, must name that mesh.
- :func:`check_pairing` refuses, before anything runs, a plant the controller's model cannot be
  paired with: other link lengths, or a missing output, input or state variable. The reason is
  one line (:class:`~cosim.settings.SettingsError`).
- :func:`measured_names` maps the model's measured outputs ``[gauge 1, gauge 2, q1, q2]`` to
  the plant FMU's variables at the same physical points: the elastic rotations at the tip of
  link 1 and of link 4 (``theta_B(1)``, ``theta_D(4)``: u1, u18 on the 1,2,2,1 mesh, u1, u48 on
  4,4,4,4) and the crank angles.

**FMU cache.** ``build/plant-fmus/<model name>-<key>/<model name>.fmu``, the key being the
SHA-256 of what the build reads (:func:`fmu_key`): every file of the inputs the packaging dates
the FMU by (``fmu_build.package.build.DATE_INPUTS``: the model definition, the generators, the
C runtime, the packaging, the pinned versions), the mesh and the build options (this host's
binary only, never a win64 one). A build holds a lock file next to its directory, so two runs (or
workers) asking for the same FMU build it once; the second finds it. ``build.json`` beside the
FMU records the build's wall and CPU time and the machine load.
"""

from __future__ import annotations

import dataclasses
import fcntl
import functools
import hashlib
import json
import os
import pathlib
import sys
import time
import zipfile
from typing import Any

from cosim.settings import DEFAULT_FMU, DEFAULT_MESH, ROOT, Settings, SettingsError, parse_mesh
from fmu_build.model.layout import GAUGE_LABELS, StateLayout, layout_for
from fmu_build.model.mesh import make_mesh

#: Where built plant FMUs are kept.
FMU_CACHE = ROOT / "build" / "plant-fmus"
#: Member of the FMU archive that states its mesh and DOF numbering (written by fmu_build).
MODEL_INFO = "documentation/model_info.json"
#: Parameters that must be equal in the plant and the controller's model (the geometry: the
#: trajectories, the kinematics and the linearization depend on them).
GEOMETRY = ("L1", "L2", "L3", "L4", "L5")
#: Relative difference of a geometry parameter that refuses a pairing.
GEOMETRY_RTOL = 1e-12


def _mesh_text(elements: tuple[int, ...]) -> str:
    return ",".join(map(str, elements))


def _file_version(path: str | os.PathLike[str]) -> tuple[str, int, int, int]:
    p = pathlib.Path(path).resolve()
    st = p.stat()
    return str(p), st.st_ino, st.st_mtime_ns, st.st_size


@functools.lru_cache(maxsize=32)
def _model_info(path: str, ino: int, mtime_ns: int, size: int) -> dict[str, Any]:
    del ino, mtime_ns, size  # the memo key: one file version
    try:
        with zipfile.ZipFile(path) as z:
            raw = z.read(MODEL_INFO)
    except KeyError:
        raise SettingsError(f"{path} has no {MODEL_INFO}: not an FMU built by "
                            "`python -m fmu_build`, its mesh is unknown") from None
    except (zipfile.BadZipFile, OSError):
        return {}  # not an archive: loading it fails the run (cosim.fmu_plant), as for any FMU
    try:
        info = json.loads(raw)
        elements = tuple(int(e) for e in info["elements"])
        labels = [str(d["label"]) for d in info["dofs"]]
    except (ValueError, KeyError, TypeError) as exc:
        raise SettingsError(f"{path}: {MODEL_INFO} does not state the mesh ({exc!r})") from None
    return {"elements": elements, "labels": labels, "params": info.get("params", [])}


def fmu_elements(path: str | os.PathLike[str]) -> tuple[int, ...] | None:
    """The mesh (n1, n2, n3, n4) the FMU at ``path`` was built for (its ``model_info.json``);
    None for a file that is not a zip archive (its load fails the run).

    Raises:
        SettingsError: an archive that does not state its mesh (not an FMU of this project).
    """
    return _model_info(*_file_version(path)).get("elements")


def build_options() -> dict[str, Any]:
    """The build options that make a different FMU. A plant FMU of the cache is loaded by the
    runs of this machine only, so it holds this host's binary alone: no win64 binary, whatever
    ``FFB_NO_WIN64``/``FFB_REQUIRE_WIN64`` say for the distributed FMU (``python -m fmu_build``
    builds that one; the cross build would double or triple a refined plant's build time)."""
    return {"win64": False}


@functools.lru_cache(maxsize=1)
def _inputs_digest() -> str:
    """SHA-256 of every file the FMU build reads from the repository (path and content)."""
    from fmu_build.package.inputs import DATE_INPUTS

    h = hashlib.sha256()
    for name in DATE_INPUTS:
        p = ROOT / name
        files = [p] if p.is_file() else sorted(f for f in p.rglob("*") if f.is_file()
                                               and "__pycache__" not in f.parts
                                               and f.suffix != ".pyc")
        for f in files:
            h.update(f.relative_to(ROOT).as_posix().encode() + b"\0")
            h.update(f.read_bytes())
            h.update(b"\0")
    return h.hexdigest()


def fmu_key(elements: tuple[int, ...], options: dict[str, Any] | None = None) -> str:
    """Content key (16 hex) of the FMU of ``elements``: the build's inputs, the mesh and
    ``options`` (default :func:`build_options`)."""
    opts = build_options() if options is None else options
    blob = json.dumps({"inputs": _inputs_digest(), "elements": list(elements),
                       "options": opts}, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def cached_fmu_path(elements: tuple[int, ...], cache_dir: pathlib.Path = FMU_CACHE
                    ) -> pathlib.Path:
    """Where the cache keeps the FMU of ``elements`` for the current sources and options."""
    from fmu_build.model.mesh import DEFAULT_ELEMENTS

    name = "FlexibleFiveBar" if tuple(elements) == DEFAULT_ELEMENTS else \
        "FlexibleFiveBar_" + "_".join(map(str, elements))
    return cache_dir / f"{name}-{fmu_key(elements)}" / f"{name}.fmu"


def ensure_fmu(elements: tuple[int, ...], cache_dir: pathlib.Path = FMU_CACHE,
               log: bool = True) -> pathlib.Path:
    """The cached FMU of ``elements`` for the current sources, built when missing.

    The build (``fmu_build.package.build.build_fmu``, this host's binary only) runs under an
    exclusive lock on ``<dir>.lock``: concurrent callers wait and then find the FMU. Its wall
    and CPU time and the load average are written to ``build.json`` beside it.
    """
    fmu = cached_fmu_path(tuple(elements), cache_dir)
    if fmu.is_file():
        return fmu
    fmu.parent.parent.mkdir(parents=True, exist_ok=True)
    with open(fmu.parent.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if fmu.is_file():  # built by another process while this one waited
                return fmu
            if log:
                print(f"[cosim] building the plant FMU for mesh {_mesh_text(elements)} into "
                      f"{fmu.parent} (once; later runs find it; a few minutes)",
                      file=sys.stderr, flush=True)
            load = os.getloadavg()
            t0, c0 = time.perf_counter(), _cpu_seconds()
            built = build(tuple(elements), fmu.parent, not build_options()["win64"],
                          progress=log)
            wall, cpu = time.perf_counter() - t0, _cpu_seconds() - c0
            if built != fmu:
                built.replace(fmu)
            record = {"elements": list(elements), "wall_seconds": wall, "cpu_seconds": cpu,
                      "win64": build_options()["win64"], "loadavg_before": list(load),
                      "loadavg_after": list(os.getloadavg()), "key": fmu_key(elements)}
            tmp = fmu.parent / f".build.json.{os.getpid()}.tmp"
            tmp.write_text(json.dumps(record, indent=1))
            tmp.replace(fmu.parent / "build.json")
            return fmu
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


#: Seconds without a line from the builder after which the relay says it is still at work.
HEARTBEAT = 30.0


def build(elements: tuple[int, ...], out_dir: pathlib.Path, no_win64: bool,
          progress: bool = False) -> pathlib.Path:
    """Build the FMU of ``elements`` into ``out_dir`` with ``python -m fmu_build`` in a child
    process (the run never imports the packaging); return its path.

    With ``progress``, the builder's own progress lines are relayed to stderr as they come,
    prefixed ``[cosim] plant FMU <mesh>:``, with a line of the elapsed time after each
    :data:`HEARTBEAT` seconds without one (stdout stays the run's summary).

    Raises:
        SettingsError: the build failed (its last output lines are in the message, e.g. a
            missing compiler).
    """
    import subprocess

    from fmu_build.model.mesh import DEFAULT_ELEMENTS
    from fmu_build.package.toolchain import ENV_REQUIRE_WIN64

    mesh = _mesh_text(elements)
    cmd = [sys.executable, "-m", "fmu_build", "--elements", mesh, "--out",
           str(out_dir)] + (["--no-win64"] if no_win64 else [])
    env = dict(os.environ)
    if no_win64:  # the requirement is the distributed FMU's, not a run's plant
        env.pop(ENV_REQUIRE_WIN64, None)
    env["PYTHONUNBUFFERED"] = "1"  # its lines as they are printed
    with subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True, env=env) as child:
        lines = _relay(child, f"[cosim] plant FMU {mesh}: " if progress else None)
    if child.returncode != 0:
        tail = " | ".join(ln.strip() for ln in lines[-3:])
        raise SettingsError(f"building the plant FMU for mesh {mesh} failed "
                            f"(exit {child.returncode}): {tail}")
    name = "FlexibleFiveBar" if tuple(elements) == DEFAULT_ELEMENTS else \
        "FlexibleFiveBar_" + "_".join(map(str, elements))
    return out_dir / f"{name}.fmu"


def _relay(child: Any, prefix: str | None) -> list[str]:
    """Read ``child``'s output to its end; with a ``prefix``, write each line to stderr with
    it, and the elapsed time after :data:`HEARTBEAT` s of silence. Returns the lines."""
    import queue
    import threading

    lines: list[str] = []
    q: queue.Queue[str | None] = queue.Queue()

    def read() -> None:
        for ln in child.stdout:
            q.put(ln)
        q.put(None)

    threading.Thread(target=read, daemon=True).start()
    t0 = last = time.monotonic()
    while True:
        try:
            ln = q.get(timeout=1.0)
        except queue.Empty:
            now = time.monotonic()
            if prefix is not None and now - last >= HEARTBEAT:
                print(f"{prefix}still building ({now - t0:.0f} s)", file=sys.stderr, flush=True)
                last = now
            continue
        if ln is None:
            break
        lines.append(ln.rstrip("\n"))
        if prefix is not None and ln.strip():
            print(prefix + ln.strip().removeprefix("[fmu_build]").strip(), file=sys.stderr,
                  flush=True)
            last = time.monotonic()
    child.wait()
    return lines


def _cpu_seconds() -> float:
    """CPU time of this process and its finished children (the compilers) [s]."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def build_record(fmu: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The ``build.json`` of a cached FMU (None for an FMU not built by the cache)."""
    p = pathlib.Path(fmu).parent / "build.json"
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return None


def is_default_fmu(path: str) -> bool:
    """``path`` names the distributed FMU, ``dist/FlexibleFiveBar.fmu``."""
    try:
        return pathlib.Path(path).resolve() == DEFAULT_FMU.resolve()
    except OSError:
        return False


@functools.lru_cache(maxsize=32)
def _archive_problem(path: str, ino: int, mtime_ns: int, size: int) -> str | None:
    """Why the file ``path`` cannot be loaded as an FMU on this machine, or None."""
    del ino, mtime_ns, size  # the memo key: one file version
    import xml.etree.ElementTree as ET
    import zlib

    from fmpy import platform, sharedLibraryExtension

    try:
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
            for n in names:
                parts = pathlib.PurePosixPath(n.replace("\\", "/")).parts
                if n.startswith(("/", "\\")) or ".." in parts or (parts and ":" in parts[0]):
                    return f"has the member {n!r} outside its directory: refused"
            if "modelDescription.xml" not in names:
                return "has no modelDescription.xml: not an FMU"
            broken = z.testzip()
            if broken is not None:
                return f"is corrupt: its member {broken} fails the CRC check"
            root = ET.fromstring(z.read("modelDescription.xml"))
    except zipfile.BadZipFile as exc:
        return f"is not a zip archive, or a truncated one ({exc}): not a loadable FMU"
    except (zlib.error, EOFError) as exc:
        return f"is corrupt: a member does not decompress ({exc})"
    except ET.ParseError as exc:
        return f"has a modelDescription.xml that is not XML ({exc})"
    except OSError as exc:
        return f"cannot be read: {exc.strerror or exc}"
    cs = root.find("CoSimulation")
    if cs is None or not cs.get("modelIdentifier"):
        return "has no co-simulation interface"
    binary = f"binaries/{platform}/{cs.get('modelIdentifier')}{sharedLibraryExtension}"
    if binary not in names:
        return f"has no binary for this platform ({binary})"
    return None


def check_archive(path: str | os.PathLike[str]) -> None:
    """Refuse (one-line :class:`SettingsError`) a file that cannot be loaded as an FMU here:
    not a zip archive or truncated, a member with a bad CRC or that does not decompress, a
    member outside the archive's directory, no model description, no co-simulation interface
    or no binary for this platform. Checked once per file version."""
    try:
        problem = _archive_problem(*_file_version(path))
    except OSError as exc:
        problem = f"cannot be read: {exc.strerror or exc}"
    if problem:
        raise SettingsError(f"fmu {path} {problem}")


def resolve(s: Settings, allow_build: bool = True, mesh_given: bool = False) -> Settings:
    """The settings a run uses: ``fmu`` the plant's FMU file, ``plant_elements`` its mesh.

    Args:
        s: validated settings.
        allow_build: build a missing cached FMU (False: raise instead).
        mesh_given: ``plant_elements`` was given explicitly (also when it is the default
            mesh), so an ``fmu`` file of another mesh is refused.

    Raises:
        SettingsError: ``fmu`` names a file of another mesh than ``plant_elements``, the file
            is not a loadable FMU (:func:`check_archive`) or does not state its mesh, the FMU
            of the mesh cannot be built, or (``allow_build`` False) is not built yet.
    """
    out = _resolve(s, allow_build, mesh_given)
    check_archive(out.fmu)
    return out


def _resolve(s: Settings, allow_build: bool, mesh_given: bool) -> Settings:
    """:func:`resolve` without the archive check."""
    wanted = parse_mesh(s.plant_elements)
    default = is_default_fmu(s.fmu)
    exists = pathlib.Path(s.fmu).is_file()
    if default and s.plant_elements != DEFAULT_MESH:
        if exists and fmu_elements(s.fmu) == wanted:
            return s
        return _cached(s, wanted, allow_build)
    if not exists:
        raise SettingsError(f"FMU not found at {s.fmu}: build it with "
                            "`.venv/bin/python -m fmu_build` (or `make fmu`)")
    has = fmu_elements(s.fmu)
    if has is None or has == wanted:  # (None: not an archive, its load fails the run)
        return s
    if default:  # dist/FlexibleFiveBar.fmu rebuilt for another mesh: the cache has this one
        return _cached(s, wanted, allow_build)
    if s.plant_elements != DEFAULT_MESH or mesh_given:
        raise SettingsError(f"fmu {s.fmu} is the mesh {_mesh_text(has)}, plant_elements "
                            f"is {s.plant_elements}: set one of them")
    return dataclasses.replace(s, plant_elements=_mesh_text(has))


def _cached(s: Settings, elements: tuple[int, ...], allow_build: bool) -> Settings:
    """``s`` with the cached FMU of ``elements`` (built when missing and ``allow_build``)."""
    fmu = cached_fmu_path(elements)
    if not fmu.is_file():
        if not allow_build:
            raise SettingsError(f"no FMU of the mesh {s.plant_elements} is built yet")
        fmu = ensure_fmu(elements)
    return dataclasses.replace(s, fmu=str(fmu))


@functools.lru_cache(maxsize=32)
def _description(path: str, ino: int, mtime_ns: int, size: int) -> dict[str, tuple[str, Any]]:
    """Variable name -> (causality, start) of an FMU's modelDescription.xml."""
    del ino, mtime_ns, size
    from fmpy import read_model_description

    try:
        md = read_model_description(path)
    except Exception as exc:  # fmpy raises plain exceptions for bad archives
        raise SettingsError(f"cannot read the model description of {path}: {exc}") from None
    return {v.name: (v.causality, v.start) for v in md.modelVariables}


def measured_names(plant: StateLayout, model: StateLayout) -> tuple[str, str, str, str]:
    """The plant FMU's variables the model's measured outputs ``[gauge 1, gauge 2, q1, q2]``
    are read from: the plant's outputs at the model's gauge points (the same labels,
    :data:`~fmu_build.model.layout.GAUGE_LABELS`, on every mesh), then q1, q2."""
    names = []
    for k in range(2):
        label = model.mesh.labels[model.gauge_u[k]]
        if label != GAUGE_LABELS[k] or plant.mesh.labels[plant.gauge_u[k]] != label:
            raise SettingsError(f"gauge {k + 1} is not at {GAUGE_LABELS[k]} on both meshes")
        names.append(plant.gauge_names[k])
    return (names[0], names[1], "q1", "q2")


def check_pairing(s: Settings, measured: tuple[str, ...] | None = None) -> StateLayout:
    """Refuse (one-line :class:`SettingsError`) a plant FMU the controller's model cannot be
    paired with; return the plant's state layout.

    Checks, for resolved settings (:func:`resolve`): the FMU states the DOF numbering of its
    mesh (as ``fmu_build.model.mesh`` numbers it); its link lengths equal the controller's
    model's (:data:`GEOMETRY`); it has the measured outputs (``measured``, default
    :func:`measured_names`), the torque inputs, the end effector and every state variable.
    """
    from fmu_build.model.params import DEFAULT_PARAMS, PARAM_NAMES

    nominal = dict(zip(PARAM_NAMES, DEFAULT_PARAMS.vector(), strict=True))
    elements = parse_mesh(s.plant_elements)
    ver = _file_version(s.fmu)
    info = _model_info(*ver)
    plant = layout_for(elements)
    if not info:  # not an archive: loading it fails the run, as for any broken FMU
        return plant
    if tuple(info["elements"]) != elements or list(info["labels"]) != \
            list(make_mesh(elements).labels):
        raise SettingsError(f"{s.fmu}: its DOF numbering is not the one of the mesh "
                            f"{s.plant_elements} (built by other sources?)")
    from cosim.control import state_layout

    model = state_layout(s)
    names = measured if measured is not None else measured_names(plant, model)
    variables = _description(*ver)
    for p in GEOMETRY:
        ours = float(nominal[p])
        theirs = variables.get(p, (None, None))[1]
        if theirs is None:
            raise SettingsError(f"{s.fmu} has no parameter {p}: cannot pair it")
        if abs(float(theirs) - ours) > GEOMETRY_RTOL * abs(ours):
            raise SettingsError(f"{s.fmu} has {p} = {float(theirs):g} m, the controller's "
                                f"model {ours:g} m: other link lengths cannot be paired")
    for n in names[:2]:
        if variables.get(n, (None,))[0] != "output" and not n.startswith("u["):
            raise SettingsError(f"{s.fmu} has no output {n!r} (a gauge of mesh "
                                f"{s.plant_elements}): cannot pair it with the model")
    needed = [*names, "tau1", "tau2", "xC", "yC", *plant.fmu_state_names()]
    missing = [n for n in needed if n not in variables]
    if missing:
        raise SettingsError(f"{s.fmu} has no variable {missing[0]!r}"
                            + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else "")
                            + ": cannot pair it with the controller's model")
    return plant
