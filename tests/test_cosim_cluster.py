"""Batches on a real Dask: a LocalCluster of 2 worker processes, a ``dask scheduler`` with 2
``dask worker`` processes started here on 127.0.0.1, the FMU sent to the workers by content
hash, a worker killed in the middle of a batch."""

from __future__ import annotations

import hashlib
import os
import pathlib
import re
import signal
import threading
import time
import types
import zipfile
from typing import Any

import pytest
from cluster_support import dask_cluster

from cosim import cache, cluster
from cosim.fmu_transfer import FmuFile, FmuTransferError, plugin_name
from cosim.master import run
from cosim.runner import RunRecord, RunSpec, run_specs
from cosim.settings import DEFAULT_FMU, make_settings

pytestmark = pytest.mark.cluster

SHORT = {"scenario": "joint", "duration": 0.1, "frozen_check": False}



@pytest.fixture(scope="module", autouse=True)
def _fmu() -> None:
    if not DEFAULT_FMU.is_file():  # make test builds it first; build here when run alone
        from fmu_build.package.build import build

        build((1, 2, 2, 1), DEFAULT_FMU.parent, DEFAULT_FMU.parent.parent / "build")


def _sha(p: pathlib.Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _other_fmu(tmp_path: pathlib.Path) -> pathlib.Path:
    """The same FMU with other bytes (a zip comment): another content hash, same plant."""
    f = tmp_path / "client-only" / "Other.fmu"
    f.parent.mkdir()
    f.write_bytes(DEFAULT_FMU.read_bytes())
    with zipfile.ZipFile(f, "a") as z:
        z.comment = b"another build of the same plant"
    return f


def _worker_fmus(dask_worker: Any) -> dict[str, tuple[str, str]]:
    """On a worker: plugin name -> (FMU path, SHA-256 of the file) of every FMU it holds."""
    out = {}
    for name, p in dask_worker.plugins.items():
        if name.startswith("ffb-fmu-"):
            out[name] = (p.path, hashlib.sha256(open(p.path, "rb").read()).hexdigest())
    out["local_directory"] = (dask_worker.local_directory, "")
    return out


def _figures(merit: dict[str, float]) -> dict[str, str]:
    """Every figure of merit but the controller's timing, exactly (NaN equal to NaN)."""
    return {k: float(v).hex() for k, v in merit.items() if not k.startswith("latency")}


def _same_figures(rec: RunRecord, serial: Any) -> None:
    assert rec.ok and serial.ok, (rec.message, serial.message)
    assert _figures(rec.merit) == _figures(serial.merit), rec.spec.label
    assert {"k1", "k2", "ee_error_max"} <= set(rec.merit)


# ----------------------------------------------------------------------- local cluster --
@pytest.mark.slow
def test_local_cluster_of_two_workers_runs_a_batch_with_two_fmus(tmp_path: pathlib.Path) -> None:
    """Two worker processes share a batch; the two FMU files (different bytes) each reach each
    worker once, by hash, into the worker's own directory; figures equal an in-process run."""
    from distributed import get_task_stream

    other = _other_fmu(tmp_path)
    a = make_settings(SHORT)
    specs = [RunSpec("default", a)] + [RunSpec(f"Hc={hc}", a.replace(Hc=hc)) for hc in (2, 3)]
    specs += [RunSpec("other FMU", a.replace(fmu=str(other)))]
    client = cluster.client(2)
    assert cluster.worker_count(client) == 2
    pids = cluster.worker_pids(client)
    assert len(set(pids.values())) == 2 and os.getpid() not in pids.values()
    with get_task_stream(client) as ts:
        recs, st = run_specs(specs, tmp_path / "cache", jobs=2, progress=False)
    assert st.errors == [] and st.computed == 4
    ran_on = {t["worker"] for t in ts.data if str(t["key"]).startswith("cosim-run-")}
    assert ran_on == set(pids), "both worker processes computed runs"
    # the run with the other FMU file is the same plant: the same numbers, another key
    assert recs[3].key != cache.run_key(a) and _figures(recs[3].merit) == _figures(
        recs[0].merit)
    assert recs[3].info.keys() == recs[0].info.keys()
    for r in recs[:3]:
        _same_figures(r, run(r.spec.settings))
    held = client.run(_worker_fmus)
    shas = {_sha(DEFAULT_FMU), _sha(other)}
    for addr, fmus in held.items():
        local = fmus.pop("local_directory")[0]
        assert {plugin_name(s) for s in shas} <= set(fmus), addr
        for name in (plugin_name(s) for s in shas):
            path, digest = fmus[name]
            assert name == plugin_name(digest) and path.startswith(local)  # worker-local copy
            assert path != str(DEFAULT_FMU) and path != str(other)
    # the record names the client's FMU file, not the worker's copy
    entry = cache.load(tmp_path / "cache", recs[3].key, None) or cache.read_entry(
        cache.entry_path(tmp_path / "cache", recs[3].key), recs[3].key)
    assert entry.meta["fmu"]["path"] == str(other)
    # a second batch of the same FMU sends nothing: the scheduler keeps one plugin per hash
    plugins = client.run_on_scheduler(lambda dask_scheduler: sorted(
        n for n in dask_scheduler.worker_plugins if n.startswith("ffb-fmu-")))
    assert sorted(plugin_name(s) for s in shas) == [p for p in plugins
                                                    if p in {plugin_name(s) for s in shas}]


def test_one_progress_bar_covers_the_batch(tmp_path: pathlib.Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    """The bar counts the cached runs as done from the start: 1/3 then 3/3, with an ETA and the
    number of workers; one failed run is counted."""
    a = make_settings(SHORT)
    run_specs([RunSpec("a", a)], tmp_path, jobs=2, progress=False)
    specs = [RunSpec("a", a), RunSpec("b", a.replace(Hc=2)),
             RunSpec("c", a.replace(elastic_bound=1e-4))]  # c diverges: a failed run
    capsys.readouterr()
    recs, st = run_specs(specs, tmp_path, jobs=2, progress=True, desc="demo-batch")
    assert (st.cached, st.computed) == (1, 2) and recs[2].failure == "diverged"
    err = capsys.readouterr().err
    frames = [f for f in re.split(r"[\r\n]+", err) if f.startswith("demo-batch")]
    assert "1/3" in frames[0] and "3/3" in frames[-1], frames
    assert re.search(r"\d\d:\d\d<\d\d:\d\d", frames[-1]) and "2 workers" in frames[-1]
    assert "1 failed" in frames[-1]


def test_fmu_bytes_are_checked_against_their_hash(tmp_path: pathlib.Path) -> None:
    data = DEFAULT_FMU.read_bytes()
    sha = hashlib.sha256(data).hexdigest()
    with pytest.raises(FmuTransferError):
        FmuFile(sha, data[:-1])  # the client refuses to send other bytes under the hash
    worker = types.SimpleNamespace(local_directory=str(tmp_path))
    good = FmuFile(sha, data)
    good.setup(worker)
    assert good.path is not None and _sha(pathlib.Path(good.path)) == sha and good.data == b""
    damaged = FmuFile(sha, data)
    damaged.data = data[:100] + b"\0" + data[101:]  # damaged on the way
    with pytest.raises(FmuTransferError, match="damaged"):
        damaged.setup(types.SimpleNamespace(local_directory=str(tmp_path / "w2")))
    assert not (tmp_path / "w2" / "ffb-fmu" / f"{sha}.fmu").exists()
    pathlib.Path(good.path).write_bytes(b"stale")  # a wrong file in place is rewritten
    FmuFile(sha, data).setup(worker)
    assert _sha(pathlib.Path(good.path)) == sha
    good.teardown(worker)
    assert not pathlib.Path(str(tmp_path / "ffb-fmu" / f"{sha}.fmu")).exists()


def _wait_processing(client: Any, want: str | None, timeout: float = 120.0
                     ) -> tuple[str, list[str]]:
    """(worker, its keys) of a worker processing a run (``want``: that run's key)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for addr, keys in client.processing().items():
            keys = [str(k) for k in keys if str(k).startswith("cosim-run-")]
            if keys and (want is None or want in keys):
                return addr, keys
        time.sleep(0.02)
    raise TimeoutError("no worker took the run")


def _lost_runs(client: Any) -> int:
    """Times the scheduler saw a run's worker die while it held the run (all batches)."""
    def count(dask_scheduler: Any) -> int:
        tp = dask_scheduler.task_prefixes.get("cosim-run")
        return int(tp.suspicious) if tp is not None else 0

    return int(client.run_on_scheduler(count))


def _kill(client: Any, addr: str) -> None:
    os.kill(cluster.worker_pids(client)[addr], signal.SIGKILL)


def _batch_in_thread(specs: list[RunSpec], cache_dir: pathlib.Path) -> tuple[
        threading.Thread, dict[str, Any]]:
    out: dict[str, Any] = {}

    def go() -> None:
        try:
            out["records"], out["stats"] = run_specs(specs, cache_dir, jobs=2, progress=False)
        except BaseException as exc:  # the test reports it
            out["raised"] = exc

    th = threading.Thread(target=go, daemon=True)
    th.start()
    return th, out


@pytest.mark.slow
def test_a_worker_killed_mid_batch_loses_only_its_runs_which_are_retried_once(
        tmp_path: pathlib.Path) -> None:
    """SIGKILL of a worker process while it computes: its runs go to another worker and
    complete; every run of the batch completes; the nanny brings the worker back."""
    base = make_settings({**SHORT, "duration": 0.3})
    specs = [RunSpec(f"Hc={hc}", base.replace(Hc=hc)) for hc in (1, 2, 3, 4)]
    client = cluster.client(2)
    client.wait_for_workers(2, timeout=60)
    lost0 = _lost_runs(client)
    th, out = _batch_in_thread(specs, tmp_path)
    addr, lost = _wait_processing(client, None)
    _kill(client, addr)
    th.join(300)
    assert not th.is_alive() and "raised" not in out, out.get("raised")
    assert _lost_runs(client) > lost0  # the kill did take runs away from the batch
    recs, st = out["records"], out["stats"]
    assert st.errors == [] and all(r.ok for r in recs)
    assert {f"cosim-run-{r.key}" for r in recs} >= set(lost)
    assert len(list(tmp_path.glob("*.npz"))) == len(specs)
    client.wait_for_workers(2, timeout=60)  # restarted by its nanny


@pytest.mark.slow
def test_a_run_whose_workers_die_twice_is_reported_and_the_rest_completes(
        tmp_path: pathlib.Path) -> None:
    base = make_settings({**SHORT, "duration": 0.3})
    # the target runs long (1.5 s simulated, about 0.5 s of work) so that a worker seen
    # processing it is still computing it when it is killed: a run that finished just before
    # the kill is a lost result (recomputed), not a run whose worker died while it ran
    specs = [RunSpec(f"Hc={hc}", base.replace(Hc=hc, duration=1.5 if hc == 1 else 0.3))
             for hc in (1, 2, 3)]
    target = f"cosim-run-{cache.run_key(specs[0].settings)}"
    client = cluster.client(2)
    client.wait_for_workers(2, timeout=60)
    lost0 = _lost_runs(client)
    th, out = _batch_in_thread(specs, tmp_path)
    killed: set[str] = set()
    for _ in range(cluster.RETRIES + 1):
        addr, _keys = _wait_processing(client, target)
        killed |= set(_keys)
        _kill(client, addr)
        time.sleep(0.2)
    th.join(300)
    assert not th.is_alive() and "raised" not in out, out.get("raised")
    assert _lost_runs(client) >= lost0 + 2  # the target, twice
    recs, st = out["records"], out["stats"]
    by_key = {f"cosim-run-{r.key}": r for r in recs}
    assert by_key[target].error and "died 2 times" in by_key[target].message
    for k, r in by_key.items():  # every run either completed or is reported
        assert r.ok or (r.error and k in killed and (r.spec.label, r.message) in st.errors)
    stored = {p.stem for p in tmp_path.glob("*.npz")}
    assert stored == {r.key for r in recs if r.ok}  # nothing stored for the lost runs
    client.wait_for_workers(2, timeout=60)
    again, st2 = run_specs(specs, tmp_path, jobs=2, progress=False)  # computed next time
    assert all(r.ok for r in again) and st2.computed == sum(not r.ok for r in recs)


# -------------------------------------------------------------- a cluster started by hand --
@pytest.mark.slow
def test_reduced_study_on_a_dask_scheduler_with_two_workers_equals_a_serial_run(
        tmp_path: pathlib.Path) -> None:
    """``dask scheduler`` + 2 ``dask worker`` on 127.0.0.1 (their own directories, no
    PYTHONPATH: the installed package only); ``python -m cosim study --scheduler`` computes
    the reduced study there; its figures are those of the same runs made one by one here."""
    from cosim.cli import main
    from cosim.studies.report import study_specs

    with dask_cluster(tmp_path / "cluster") as address:
        cdir = tmp_path / "cache"
        code = main(["study", "lookahead", "--reduced", "--scheduler", address,
                     "--cache", str(cdir), "--fig-dir", str(tmp_path / "fig"), "--quiet"])
        assert code == 0
        sha = _sha(DEFAULT_FMU)
        for i in range(2):  # each worker received the FMU into its own directory
            copies = list((tmp_path / "cluster" / f"worker{i}").rglob(f"{sha}.fmu"))
            assert len(copies) == 1 and _sha(copies[0]) == sha
    specs = study_specs("lookahead", "reduced")
    recs, st = run_specs(specs, cdir, progress=False)  # now all from the cache
    assert st.cached == len({r.key for r in recs}) and st.computed == 0
    for r in recs:
        _same_figures(r, run(r.spec.settings))


def test_the_scheduler_comes_from_the_option_else_the_environment(
        tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    """``$FFB_DASK_SCHEDULER`` names the cluster, ``--scheduler`` wins over it; a scheduler
    that does not answer stops the command before any run (exit 2, one line)."""
    import dask

    from cosim.cli import main

    monkeypatch.setenv(cluster.SCHEDULER_ENV, "tcp://127.0.0.1:9")
    assert cluster.scheduler_address() == "tcp://127.0.0.1:9"
    with cluster.use_scheduler("tcp://127.0.0.1:7"):
        assert cluster.scheduler_address() == "tcp://127.0.0.1:7"
    with cluster.use_scheduler(None):
        assert cluster.scheduler_address() == "tcp://127.0.0.1:9"
    argv = ["study", "lookahead", "--reduced", "--quiet", "--cache", str(tmp_path / "c"),
            "--fig-dir", str(tmp_path / "f")]
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: cannot reach the Dask scheduler at tcp://127.0.0.1:9"), err
        assert main([*argv, "--scheduler", "tcp://127.0.0.1:7"]) == 2
        assert "at tcp://127.0.0.1:7" in capsys.readouterr().err
    assert not list((tmp_path / "c").glob("*.npz"))
    monkeypatch.delenv(cluster.SCHEDULER_ENV)
    assert cluster.scheduler_address() is None
    with pytest.raises(cluster.ClusterError):
        with cluster.use_scheduler("  "):
            pass
