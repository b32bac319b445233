"""``workbench batch`` and the Dask executor on a real LocalCluster of 2 worker processes."""

import logging
import time
from pathlib import Path

import pytest

from workbench.cli import main

pytest.importorskip("distributed")

_STATE = {}


def _init(k):
    _STATE["k"] = k


def _slow_times_k(x):
    time.sleep(0.2)
    return x * _STATE["k"]


def _state():
    return dict(_STATE)


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    c = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                     silence_logs=logging.CRITICAL)
    yield c
    c.close()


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
