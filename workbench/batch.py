"""The pipeline over many sessions at once (``workbench batch``): a season of matches.

:func:`run_batch` runs :func:`workbench.pipeline.run_pipeline` over every session on one
executor. On a Dask executor the sessions run side by side (each in a thread of this
process, at most ``in_flight`` at a time), so the frames (``reconstruct``) and tracks
(``match``) of all of them are tasks on the cluster at once: while one session tracks,
matches its library or judges in this process, the workers carve another's frames. Earlier
sessions' tasks go first (a Dask priority per session), so the sessions finish one after
another and each one's serial steps overlap the next one's tasks. On the
serial and local executors the sessions run one after another (a local pool is already as
wide as the machine). Every task of every session moves one progress bar
(:class:`~workbench.executor.TaskBar`).

A session that fails (bad data, a stage's error) is reported with its error and the others
go on; each stage commits atomically, so a failed or interrupted session keeps its last
finished stage and a rerun resumes there.

:func:`expand_sessions` turns the command line's paths and globs into session folders.
"""

from __future__ import annotations

import glob
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from contextlib import nullcontext
from pathlib import Path

from workbench.errors import DataError
from workbench.pipeline import STAGES, PipelineParams, run_pipeline

__all__ = ["expand_sessions", "run_batch", "session_in_flight"]

_GLOB_CHARS = set("*?[")


def expand_sessions(patterns: list[str]) -> list[str]:
    """Session folders from paths and globs, absolute, in the order given, each once.

    Parameters
    ----------
    patterns : list of str
        Session folders (or their ``session.json``), or globs of them (``seasons/2009/*``);
        a glob's matches that are not sessions (no ``session.json``) are left out. A
        ``file://`` URL is its folder; another fsspec URL (``memory://``, ``s3://``, a glob
        of them too) stays a URL, run through a local copy (:func:`~workbench.session.store.staged`).

    Returns
    -------
    list of str
        Absolute session folders, and URLs.

    Raises
    ------
    DataError
        A glob that matches no session folder, or a path that is not one, naming it.
    """
    from workbench.session.store import LOCAL_PROTOCOLS, local_path, url_protocol

    out: list[str] = []
    if not patterns:
        raise DataError("SESSION_OR_GLOB", "give at least one session folder or glob")
    for pat in patterns:
        proto = url_protocol(pat)
        if proto is not None and proto not in LOCAL_PROTOCOLS:
            for u in _expand_url(pat, proto):
                if u not in out:
                    out.append(u)
            continue
        if proto is not None:
            pat = str(local_path(pat))
        if _GLOB_CHARS & set(pat):
            hits = sorted(glob.glob(pat))
            found = [Path(h).resolve() for h in hits if (Path(h) / "session.json").is_file()]
            found += [Path(h).resolve().parent for h in hits if Path(h).name == "session.json" and Path(h).is_file()]
            if not found:
                why = (f"matches {len(hits)} path(s), none a session folder (no session.json)" if hits
                       else "matches nothing")
                raise DataError(pat, f"the glob {why}")
        else:
            p = Path(pat)
            if p.name == "session.json" and p.is_file():
                p = p.parent
            if not p.is_dir():
                raise DataError(p, "session folder does not exist")
            if not (p / "session.json").is_file():
                raise DataError(p / "session.json", "does not exist: not a session folder")
            found = [p.resolve()]
        for f in found:
            if str(f) not in out:
                out.append(str(f))
    return out


def _expand_url(pat: str, proto: str) -> list[str]:
    """Sessions at an fsspec URL or URL glob (``memory://season/*``), as URLs."""
    from workbench.session.store import SESSION_FILE, _fs

    fs, root = _fs(pat)
    cands = fs.glob(root) if _GLOB_CHARS & set(root) else [root]
    found = [f"{proto}://{c.split('://', 1)[-1].lstrip('/')}" if proto == "memory" else f"{proto}://{c}"
             for c in sorted(cands) if fs.exists(f"{c.rstrip('/')}/{SESSION_FILE}")]
    if not found:
        if _GLOB_CHARS & set(root):
            raise DataError(pat, f"the glob {'matches nothing' if not cands else 'matches no session (no session.json)'}")
        raise DataError(f"{pat.rstrip('/')}/{SESSION_FILE}", "does not exist: not a session")
    return found


def session_in_flight(executor, n_sessions: int) -> int:
    """How many sessions run at once: twice the workers (at least 2) on a Dask executor, so a
    session's serial steps overlap another's tasks; one otherwise."""
    from workbench.executor import DaskExecutor

    if not isinstance(executor, DaskExecutor):
        return 1
    return max(1, min(n_sessions, max(2, 2 * executor.workers)))


def _one(path: str, params: PipelineParams, executor, from_stage, out, log, priority: int = 0) -> dict:
    """Run the pipeline over one session; its entry of the batch report. ``priority``: its
    tasks' on a Dask executor (:meth:`~workbench.executor.DaskExecutor.prioritised`)."""
    from workbench.session import open_session
    from workbench.session.store import LOCAL_PROTOCOLS, check_writable, staged, url_protocol

    t0 = time.perf_counter()
    name = Path(path).name
    proto = url_protocol(path)
    ranked = getattr(executor, "prioritised", None)
    try:
        with staged(path) if proto not in (None, *LOCAL_PROTOCOLS) else nullcontext(path) as local, \
                ranked(priority) if ranked is not None else nullcontext():
            session = open_session(local)
            check_writable(session.path)
            rep = run_pipeline(session, params, from_stage=from_stage, out=out, executor=executor, progress=False,
                               log=lambda msg: log(f"{name}: {msg}"))
    except Exception as e:  # noqa: BLE001 - one session's failure is its entry; the batch goes on
        why = str(e.args[0]) if isinstance(e, KeyError) and e.args else str(e)
        if not isinstance(e, (ValueError, KeyError, OSError)):
            why = f"{type(e).__name__}: {why}"
        return {"seconds": round(time.perf_counter() - t0, 2), "stages_run": [], "table1": None, "error": why}
    return {"seconds": round(time.perf_counter() - t0, 2),
            "stages_run": [s for s, how in rep["stages"].items() if how == "ran"], "table1": rep.get("table")}


def run_batch(paths: list[str], params: PipelineParams | None = None, executor=None,
              from_stage: str | None = None, out: str | Path | None = None, progress: bool = True, log=print,
              in_flight: int | None = None) -> dict:
    """Run the pipeline over many sessions on one executor.

    Parameters
    ----------
    paths : list of str
        Session folders (:func:`expand_sessions`).
    params : PipelineParams, optional
        Every session's parameters (default the paper's).
    executor : workbench.executor.Executor, optional
        Default: a local process pool. Not closed here.
    from_stage : str, optional
        Force this stage and every later one to run, in every session.
    out : path-like, optional
        Folder of the render stages: each session's figures go to ``out/<session name>``.
    progress : bool
        One progress bar over the tasks of all sessions.
    log : callable or None
        Where one-line stage messages go, each prefixed with its session's name.
    in_flight : int, optional
        Sessions run at once (default :func:`session_in_flight`).

    Returns
    -------
    dict
        ``sessions``: path -> ``{"seconds", "stages_run", "table1"}`` (and ``"error"``
        for a session that failed: the message, its stages not committed), in the order
        of ``paths``; ``tasks`` and ``retries`` of the executor during the batch;
        ``seconds`` the batch's wall time.
    """
    from workbench.executor import TaskBar, get_executor

    if from_stage is not None and from_stage not in STAGES:
        raise ValueError(f"from_stage is one of {STAGES}, got {from_stage!r}")
    executor = executor or get_executor("local")
    params = params if params is not None else PipelineParams()
    n = in_flight or session_in_flight(executor, len(paths))
    tasks0, retries0 = getattr(executor, "tasks", 0), getattr(executor, "retries", 0)
    t0 = time.perf_counter()
    results: dict[str, dict] = {}
    bar = TaskBar(progress=progress, desc="tasks")
    lock = threading.Lock()

    def say(msg: str) -> None:
        if log is not None:
            with lock:
                bar.write(msg) if progress else log(msg)

    def out_of(p: str):
        return None if out is None else Path(out) / Path(p).name

    old_bar = getattr(executor, "bar", None)
    executor.bar = bar
    try:
        if n <= 1:
            for p in paths:
                results[p] = _one(p, params, executor, from_stage, out_of(p), say)
        else:
            pool = ThreadPoolExecutor(n, thread_name_prefix="workbench-batch")
            pending: dict = {}
            todo = list(paths)
            try:
                while todo or pending:
                    while todo and len(pending) < n:
                        p = todo.pop(0)           # earlier sessions first: they finish one after another
                        pending[pool.submit(_one, p, params, executor, from_stage, out_of(p), say,
                                            len(todo))] = p
                    done, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for f in done:
                        results[pending.pop(f)] = f.result()
            except BaseException:
                cancel = getattr(executor, "cancel_all", None)
                if cancel is not None:       # the sessions' threads then end at their next task
                    cancel()
                pool.shutdown(wait=True, cancel_futures=True)
                raise
            pool.shutdown(wait=True)
    finally:
        executor.bar = old_bar
        bar.close()
    return {"sessions": {p: results[p] for p in paths},
            "tasks": getattr(executor, "tasks", 0) - tasks0, "retries": getattr(executor, "retries", 0) - retries0,
            "seconds": round(time.perf_counter() - t0, 2)}
