"""``workbench batch`` and the Dask executor on a real LocalCluster of 2 worker processes."""

import json
import logging
import os
import select
import signal
import time
from pathlib import Path

import pytest

import workbench.executor  # noqa: F401 - reads the analyst's MALLOC_TRIM_THRESHOLD_ before a Nanny here writes one
from workbench.cli import main

pytest.importorskip("distributed")


@pytest.fixture
def environ_kept():
    """This process's environment as it was, after the test: a Nanny of distributed's defaults
    writes its pre-spawn variables (MALLOC_TRIM_THRESHOLD_, OMP_NUM_THREADS, PYTHONHASHSEED...)
    into ``os.environ`` of the process that starts it."""
    saved = dict(os.environ)
    yield
    os.environ.clear()
    os.environ.update(saved)

_STATE = {}


def _init(k):
    _STATE["k"] = k


def _slow_times_k(x):
    time.sleep(0.2)
    return x * _STATE["k"]


def _state():
    return dict(_STATE)


def _kill_plugin(marker: str, frame: int):
    """A WorkerPlugin that makes ``reconstruct_frame`` SIGKILL its worker at frame ``frame``,
    once per marker file (whichever worker gets there first)."""
    from distributed.diagnostics.plugin import WorkerPlugin

    class KillOnce(WorkerPlugin):
        name = "test-kill-once"

        def __init__(self, marker, frame):
            self.marker, self.frame = marker, frame

        def setup(self, worker):
            import workbench.reconstruct.run as run

            real = getattr(run, "_real_reconstruct_frame", run.reconstruct_frame)
            run._real_reconstruct_frame = real
            marker, frame = self.marker, self.frame

            def reconstruct_frame(t, *a, **k):
                if (t if isinstance(t, int) else t[0]) == frame:
                    try:
                        os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
                    except FileExistsError:
                        pass
                    else:
                        os.kill(os.getpid(), signal.SIGKILL)     # mid-task: the worker process dies
                return real(t, *a, **k)

            run.reconstruct_frame = reconstruct_frame

    return KillOnce(marker, frame)


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    saved = dict(os.environ)                     # its Nannies write theirs (environ_kept)
    c = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                     silence_logs=logging.CRITICAL)
    yield c
    c.close()
    os.environ.clear()
    os.environ.update(saved)


@pytest.fixture(scope="module")
def serial_and_dask(tiny_session, cluster, tmp_path_factory):
    """Two copies of a tiny session through `workbench batch` on the cluster (a worker killed
    at frame 2 of the first carve), and a third copy through the serial executor."""
    from distributed import Client

    from workbench.batch import run_batch
    from workbench.executor import SerialExecutor
    from workbench.pipeline import load_params

    params = tmp_path_factory.mktemp("params") / "p.toml"
    params.write_text("[reconstruct.cvh]\nvoxel = 0.05\n")   # coarse voxels: a fast carve, same on both sides
    ref = tiny_session(copy=True)
    serial = run_batch([str(ref.resolve())], load_params(params), executor=SerialExecutor(), progress=False, log=None)
    a, b = tiny_session(copy=True), tiny_session(copy=True)
    marker = tmp_path_factory.mktemp("kill") / "killed"
    with Client(cluster.scheduler_address) as c:
        c.register_plugin(_kill_plugin(str(marker), 2), name="test-kill-once")
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        status = main(["batch", str(a), str(b), "--executor", f"dask:{cluster.scheduler_address}", "--json",
                       "--params", str(params)])
    with Client(cluster.scheduler_address) as c:
        c.unregister_worker_plugin("test-kill-once")
    return {"ref": ref, "serial": serial, "params": load_params(params), "a": a, "b": b, "status": status,
            "killed": marker.exists(),
            "json": json.loads(out.getvalue().strip().splitlines()[-1])}


def test_dask_batch_gives_the_serial_table_one(serial_and_dask):
    r = serial_and_dask
    assert r["status"] == 0, r["json"]
    ref = r["serial"]["sessions"][str(r["ref"].resolve())]
    assert ref["table1"] is not None and ref["stages_run"] == ["reconstruct", "match", "evaluate"]
    doc = r["json"]
    assert doc["executor"].startswith("dask:") and doc["workers"] == 2
    assert set(doc["sessions"]) == {str(r["a"].resolve()), str(r["b"].resolve())}
    for entry in doc["sessions"].values():
        assert entry["stages_run"] == ref["stages_run"]
        assert entry["table1"] == ref["table1"]       # identical, not close
        assert entry["seconds"] > 0
    from workbench.session import open_session

    s_ref = open_session(r["ref"])
    ref_tracks = s_ref.json("matches")["per_track"]
    for p in (r["a"], r["b"]):                         # the products under Table 1, too
        s = open_session(p)
        assert s.json("cvh_frames") == s_ref.json("cvh_frames")
        assert set(s.json("matches")["per_track"]) == set(ref_tracks)   # match floats differ at ~1e-15 (BLAS)
    assert doc["tasks"] == 2 * r["serial"]["tasks"]   # frames and tracks of both sessions


def test_a_worker_killed_mid_task_is_retried_and_counted(serial_and_dask):
    r = serial_and_dask
    assert r["killed"], "the fault plugin never killed a worker"
    assert r["json"]["retries"] >= 1                  # the lost task(s), counted by the scheduler
    from workbench.session import open_session

    for p in (r["a"], r["b"]):                         # consistent: opens, every stage recorded
        s = open_session(p)
        assert {"reconstruct", "match", "evaluate"} <= set(s.stages)


def test_a_late_joining_worker_is_set_up(cluster):
    from workbench.dask_worker import worker_setup
    from workbench.executor import DaskExecutor

    with DaskExecutor(cluster.scheduler_address) as ex:
        before = set(ex.client.scheduler_info()["workers"])
        gen = ex.map(_slow_times_k, range(6), initializer=_init, initargs=(5,), progress=False)
        first = next(gen)                              # the map's plugin registered, its tasks submitted
        cluster.scale(3)
        try:
            ex.client.wait_for_workers(3, timeout=120)
            new = sorted(set(ex.client.scheduler_info()["workers"]) - before)
            assert len(new) == 1
            info = ex.client.run(worker_setup, workers=new)[new[0]]
            assert info["workbench"] and len(info["setups"]) == 1 and info["active"] == info["setups"][0]
            assert ex.client.run(_state, workers=new)[new[0]] == {"k": 5}   # the initializer ran
            assert [first, *gen] == [5 * i for i in range(6)]
            assert ex.client.run(worker_setup, workers=new)[new[0]]["setups"] == []      # unregistered at the end
        finally:
            cluster.scale(2)


def test_unreachable_scheduler_is_a_clear_error(tmp_path, monkeypatch, capsys):
    import socket

    import workbench.executor as executor

    monkeypatch.setattr(executor, "DASK_CONNECT_TIMEOUT_S", 1.0)
    (tmp_path / "session.json").write_text("{}")     # the executor starts before any session is opened
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert main(["batch", str(tmp_path), "--executor", f"dask:127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err
    assert f"cannot reach the Dask scheduler at tcp://127.0.0.1:{port} within 1 s" in err
    assert "Traceback" not in err


def test_a_glob_matching_nothing_is_a_clear_error(tmp_path, capsys):
    pat = str(tmp_path / "season" / "*")
    assert main(["batch", pat, "--executor", "serial"]) == 2
    assert f"{pat}: the glob matches nothing" in capsys.readouterr().err
    (tmp_path / "season" / "notes").mkdir(parents=True)
    assert main(["batch", pat]) == 2
    assert "none a session folder" in capsys.readouterr().err


def test_expand_sessions_takes_globs_paths_and_session_json(tiny_session):
    from workbench.batch import expand_sessions

    s = tiny_session()
    got = expand_sessions([str(s.parent / "*"), str(s / "session.json"), str(s)])
    assert got == [str(Path(s).resolve())]


def _to_memory(folder: Path, url_root: str) -> None:
    import fsspec

    fs = fsspec.filesystem("memory")
    for p in sorted(Path(folder).rglob("*")):
        if p.is_file():
            fs.pipe_file(f"{url_root}/{p.relative_to(folder)}", p.read_bytes())


def test_file_urls_are_their_folders(tiny_session):
    from workbench.batch import expand_sessions
    from workbench.session import open_session

    s = Path(tiny_session()).resolve()
    assert open_session(f"file://{s}").path == s
    assert expand_sessions([f"file://{s}", f"file://{s.parent}/*"]) == [str(s)]


def test_memory_session_is_staged_and_written_back(tiny_session):
    import fsspec

    from workbench.batch import expand_sessions
    from workbench.errors import DataError
    from workbench.session import open_session
    from workbench.session.store import staged

    fs = fsspec.filesystem("memory")
    _to_memory(tiny_session(), "/season-a/m1")
    assert expand_sessions(["memory://season-a/*"]) == ["memory://season-a/m1"]
    with pytest.raises(DataError, match="protocol 'memory'.*staged"):
        open_session("memory://season-a/m1")
    with pytest.raises(DataError, match="the glob matches nothing"):
        expand_sessions(["memory://season-a/nothing*"])
    before = fs.cat_file("/season-a/m1/session.json")
    with staged("memory://season-a/m1") as local:
        s = open_session(local)
        s.put_json("note", {"written": "on the local copy"})
        s.save()
    assert fs.cat_file("/season-a/m1/session.json") != before
    with staged("memory://season-a/m1") as local:            # back through the store: validated, with the product
        assert open_session(local).json("note") == {"written": "on the local copy"}
    with pytest.raises(RuntimeError, match="boom"), staged("memory://season-a/m1") as local:
        open_session(local).put_json("note", {"written": "lost"})
        raise RuntimeError("boom")
    with staged("memory://season-a/m1") as local:            # an error writes nothing back
        assert open_session(local).json("note") == {"written": "on the local copy"}


def test_batch_over_memory_sessions(serial_and_dask, cluster):
    from workbench.batch import run_batch
    from workbench.executor import DaskExecutor

    r = serial_and_dask
    _to_memory(r["ref"], "/season-b/m1")                     # a session already run: every stage current
    with DaskExecutor(cluster.scheduler_address) as ex:
        rep = run_batch(["memory://season-b/m1"], r["params"], executor=ex, progress=False, log=None)
    entry = rep["sessions"]["memory://season-b/m1"]
    assert "error" not in entry and entry["stages_run"] == []
    assert entry["table1"] == r["serial"]["sessions"][str(r["ref"].resolve())]["table1"]


def test_ctrl_c_during_a_dask_batch_closes_the_cluster_and_keeps_the_session(tiny_session, tmp_path):
    """Ctrl-C (SIGINT to the process group, as a terminal sends it) to `workbench batch
    --executor dask` mid-carve: status 130 with one line saying so and no traceback (the
    workers of its own cluster do not get the signal: they start with it blocked), every
    process it started gone within 30 s, and the session still opens with what it had (its
    synthesised arrays; no stage half-recorded).

    The signal goes once the progress bar (stderr) shows a first frame carved and others still
    to carve: tasks are running, whatever the box's load (no fixed sleep to outlast, and the
    paper's 2 cm voxels, which the memory check lets through on a busy box where 1 cm was
    refused). Should the batch not end within 60 s, its threads' stacks are in the failure
    (faulthandler, on SIGABRT)."""
    import re
    import subprocess
    import sys

    import psutil

    from workbench.session import open_session

    s = tiny_session(copy=True)
    before = json.loads((s / "session.json").read_text())
    n_frames = open_session(s).n_frames
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path), "PYTHONFAULTHANDLER": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "workbench", "batch", str(s), "--executor", "dask", "--workers", "2"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, start_new_session=True)
    err = b""
    try:
        deadline = time.monotonic() + 180
        carving = None
        while carving is None and time.monotonic() < deadline:
            # wait for output at most until the deadline (a silent stall must not hang the test)
            ready, _, _ = select.select([proc.stderr], [], [], max(0.0, deadline - time.monotonic()))
            if not ready:
                break
            chunk = os.read(proc.stderr.fileno(), 4096)     # the bar's updates end in \r, not \n
            if not chunk:
                break
            err += chunk
            if b"dask:" in err:                             # the cluster is up; then the bar
                bars = re.findall(rb"(\d+)/(\d+) \[", err.split(b"dask:", 1)[1])
                carving = next(((int(d), int(t)) for d, t in bars if 1 <= int(d) < int(t) <= n_frames), None)
        assert carving is not None and proc.poll() is None, \
            "the batch ended (or stalled) before a frame was carved: " + err.decode(errors="replace")[-3000:]
        started = psutil.Process(proc.pid).children(recursive=True)
        assert started, "no worker processes"
        os.killpg(proc.pid, signal.SIGINT)
        try:
            rc = proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGABRT)                # faulthandler prints every thread's stack
            proc.wait(timeout=30)
            raise AssertionError("the batch had not ended 60 s after Ctrl-C: "
                                 + (err + proc.stderr.read()).decode(errors="replace")[-6000:]) from None
        err = (err + proc.stderr.read()).decode(errors="replace")
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc == 130, err
    assert "workbench: interrupted" in err and "Traceback" not in err, err
    _, alive = psutil.wait_procs(started, timeout=30)
    assert not alive, [p.cmdline() for p in alive]
    after = json.loads((s / "session.json").read_text())
    assert after["stages"].keys() == before["stages"].keys(), after["stages"].keys()
    sess = open_session(s)
    assert sess.array("mattes").shape[0] == sess.n_frames


def _environ_of_worker():
    return {k: os.environ.get(k) for k in ("MALLOC_TRIM_THRESHOLD_", "OMP_NUM_THREADS")}


def test_local_cluster_workers_start_without_the_malloc_trim_threshold():
    """distributed's Nanny sets MALLOC_TRIM_THRESHOLD_=65536 by default, which made a task ~3.5
    times slower on a worker than in the serial run (bench/batch.py): the executor's own cluster
    starts its workers without it, with one BLAS thread each."""
    from workbench.executor import DaskExecutor

    with DaskExecutor(workers=1) as ex:
        envs = ex.client.run(_environ_of_worker)
    assert envs and all(e == {"MALLOC_TRIM_THRESHOLD_": None, "OMP_NUM_THREADS": "1"} for e in envs.values()), envs


def _page_faults_of_reallocations(n: int = 40, nbytes: int = 2 << 20) -> int:
    """Minor page faults of allocating, filling and freeing a ``nbytes`` array ``n`` times."""
    import resource

    import numpy as np

    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(n):
        a = np.ones(nbytes // 8)
        del a
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


def test_a_worker_started_with_the_nannys_malloc_threshold_gets_it_undone(environ_kept):
    """A worker started by hand (``dask worker ADDRESS``) has the Nanny's default
    MALLOC_TRIM_THRESHOLD_=65536: glibc's mmap threshold stays at 128 kB and every 2 MB
    temporary is mapped and faulted in afresh (~512 page faults each). The workbench's worker
    plugin sets the thresholds back through mallopt, so the same loop reuses the heap: measured
    here 20480+ faults before and ~520 after (the first array's pages only)."""
    from distributed import Client, LocalCluster

    from workbench.dask_worker import MMAP_THRESHOLD_BYTES, worker_setup
    from workbench.executor import DaskExecutor

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=logging.CRITICAL) as c:        # distributed's defaults, like `dask worker`
        with Client(c.scheduler_address) as client:
            assert set(client.run(_environ_of_worker)[w]["MALLOC_TRIM_THRESHOLD_"]
                       for w in client.scheduler_info()["workers"]) == {"65536"}
            before = next(iter(client.run(_page_faults_of_reallocations).values()))
        with DaskExecutor(c.scheduler_address) as ex:        # joins: its WorkbenchWorker plugin runs
            info = next(iter(ex.client.run(worker_setup).values()))
            after = next(iter(ex.client.run(_page_faults_of_reallocations).values()))
    assert info["malloc"]["restored"] and info["malloc"]["mmap_threshold"] == MMAP_THRESHOLD_BYTES, info
    pages = (2 << 20) // 4096
    assert before >= 30 * pages, before            # 40 fresh mappings of 512 pages
    assert after <= 4 * pages, after               # the heap reused: about one array's pages


def test_malloc_thresholds_are_left_alone_without_the_nannys_value(monkeypatch):
    import workbench.dask_worker as dw

    monkeypatch.setattr(dw, "_MALLOC", {})
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "1048576")         # an analyst's own choice
    assert dw.restore_malloc_thresholds() == {"restored": False,
                                              "reason": "MALLOC_TRIM_THRESHOLD_ not distributed's default"}
    monkeypatch.setattr(dw, "_MALLOC", {})
    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_")
    assert dw.restore_malloc_thresholds()["restored"] is False


def test_an_analysts_own_malloc_trim_threshold_is_kept(monkeypatch):
    """A MALLOC_TRIM_THRESHOLD_ the analyst set (read when the executor is imported) is theirs,
    even at distributed's 65536: a local cluster's workers get it (and keep malloc's thresholds),
    and one an earlier Nanny left in this process is put back to it, not deleted."""
    import workbench.dask_worker as dw
    import workbench.executor as ex

    monkeypatch.setattr(ex, "ANALYST_MALLOC_TRIM", "65536")
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "131072")          # left by a Nanny with another config
    ex._restore_analyst_malloc_trim()
    assert os.environ["MALLOC_TRIM_THRESHOLD_"] == "65536"
    env = ex.worker_environ()
    assert env["MALLOC_TRIM_THRESHOLD_"] == "65536" and env[ex.KEEP_MALLOC_VAR] == "1"
    monkeypatch.setattr(dw, "_MALLOC", {})
    monkeypatch.setenv(ex.KEEP_MALLOC_VAR, "1")                     # as in such a worker
    assert dw.restore_malloc_thresholds() == {"restored": False, "reason": "MALLOC_TRIM_THRESHOLD_ set by the analyst"}
    monkeypatch.setattr(ex, "ANALYST_MALLOC_TRIM", None)            # not the analyst's: a Nanny's, removed
    ex._restore_analyst_malloc_trim()
    assert "MALLOC_TRIM_THRESHOLD_" not in os.environ and "MALLOC_TRIM_THRESHOLD_" not in ex.worker_environ()


def test_the_batch_bench_refuses_zero_repeats_before_any_work():
    """`bench/batch.py --repeats 0` once ran every leg and then failed on an empty median."""
    import subprocess
    import sys

    bench = Path(__file__).resolve().parents[1] / "bench" / "batch.py"
    r = subprocess.run([sys.executable, str(bench), "--repeats", "0", "--json"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "--repeats must be at least 1, not 0" in r.stderr, (r.returncode, r.stderr[-500:])
