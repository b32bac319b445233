"""What runs on a Dask worker for :class:`workbench.executor.DaskExecutor`.

Imported by the executor only once dask.distributed is there (this module imports it), and
on the workers when they unpickle a task or a plugin. Each map of a Dask executor registers
a :class:`StageSetup` plugin under a token: the worker records the map's initializer and
runs it at once in a thread of its own (after the task it may be running: neither its event
loop nor the client registering the map wait), and a worker joining later gets the plugin (and so the set-up) when it
registers with the scheduler. A task (:func:`dask_task`) carries the token and its item;
before running, the worker makes the token's state the active one (:func:`activate`).

An initializer keeps its worker state in its module's ``_W`` dict (the convention of every
stage's initializer): going from one map's tasks to another's, a worker saves the dict of
the one it leaves and restores the one it comes back to (at most :data:`STATES_KEPT`), so
the maps of many sessions (``workbench batch``) share the workers without opening their
sessions again at every switch.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
import threading
from collections.abc import Callable

from distributed.diagnostics.plugin import WorkerPlugin

__all__ = ["StageSetup", "WorkbenchWorker", "activate", "dask_task", "worker_setup", "suspicious", "STATES_KEPT",
           "restore_malloc_thresholds"]

#: Setups (sessions) a worker keeps the state of, for going back and forth between them.
STATES_KEPT = 8
#: Seconds :func:`worker_setup` waits for the set-ups plugins started to finish.
SETUP_WAIT_S = 60.0

_SETUPS: dict = {}           # token -> (initializer, initargs), registered by a StageSetup plugin
_SAVED: dict = {}            # token -> a copy of the initializer's module state (its ``_W`` dict)
_ACTIVE: list = [None]       # [token] whose state the modules hold now
_TASK_LOCK = threading.RLock()   # one task (or set-up) at a time touches the module state of a worker process
_REG = threading.Condition()     # guards _SETUPS, _SAVED, _ACTIVE, _PENDING: held only briefly, never over a task
_PENDING: set = set()        # tokens whose set-up a StageSetup plugin started and that has not finished
_MALLOC: dict = {}           # what restore_malloc_thresholds did in this process

#: distributed's default ``MALLOC_TRIM_THRESHOLD_`` (``distributed.nanny.pre-spawn-environ``).
NANNY_TRIM_THRESHOLD = "65536"
#: glibc's ``mallopt`` parameters (``<malloc.h>``).
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
#: The mmap threshold glibc's dynamic adjustment stops at on 64-bit (``DEFAULT_MMAP_THRESHOLD_MAX``,
#: 4 MiB * sizeof(long)), and the trim threshold it pairs with it (twice that), in bytes.
MMAP_THRESHOLD_BYTES = 32 * 1024 * 1024
TRIM_THRESHOLD_BYTES = 2 * MMAP_THRESHOLD_BYTES


def restore_malloc_thresholds() -> dict:
    """Undo, in this running process, what distributed's ``MALLOC_TRIM_THRESHOLD_=65536`` does.

    A Nanny starts its worker with that variable by default. Setting any malloc threshold
    turns off glibc's dynamic mmap threshold, which then stays at 128 kB: every larger numpy
    temporary is mapped afresh and its pages faulted in on first touch, and a pipeline task
    ran ~3.5 times slower on such a worker than in the serial run (``bench/batch.py``). The
    executor's own local cluster starts its workers without the variable
    (:func:`workbench.executor.worker_environ`); a worker an analyst starts by hand
    (``dask worker ADDRESS``) has it, and gets the thresholds glibc's dynamic adjustment
    would reach instead (:data:`MMAP_THRESHOLD_BYTES`, :data:`TRIM_THRESHOLD_BYTES`) through
    ``mallopt``, when the :class:`WorkbenchWorker` plugin sets the worker up.

    Only distributed's own value (:data:`NANNY_TRIM_THRESHOLD`) is undone: a threshold an
    analyst chose is kept, also 65536 when the executor's local cluster says it is the
    analyst's (``WORKBENCH_KEEP_MALLOC_TRIM=1``; set it on a worker started by hand to keep
    a 65536 of your own). Idempotent.

    Returns
    -------
    dict
        ``{"restored": bool, "reason": str}``, and with ``restored`` the two thresholds set
        (``mmap_threshold``, ``trim_threshold``, bytes).
    """
    if _MALLOC:
        return dict(_MALLOC)
    value = os.environ.get("MALLOC_TRIM_THRESHOLD_")
    if value != NANNY_TRIM_THRESHOLD:
        out = {"restored": False, "reason": "MALLOC_TRIM_THRESHOLD_ not distributed's default"
               if value is not None else "MALLOC_TRIM_THRESHOLD_ not set"}
    elif os.environ.get("WORKBENCH_KEEP_MALLOC_TRIM") == "1":
        out = {"restored": False, "reason": "MALLOC_TRIM_THRESHOLD_ set by the analyst"}
    elif not sys.platform.startswith("linux") or not ctypes.util.find_library("c"):
        out = {"restored": False, "reason": "not glibc"}
    else:
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c"))
            ok = (libc.mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) == 1
                  and libc.mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES) == 1)
        except (OSError, AttributeError) as e:      # a libc without mallopt (musl has one that ignores it)
            out = {"restored": False, "reason": f"mallopt unavailable: {e}"}
        else:
            out = ({"restored": True, "reason": "distributed's MALLOC_TRIM_THRESHOLD_",
                    "mmap_threshold": MMAP_THRESHOLD_BYTES, "trim_threshold": TRIM_THRESHOLD_BYTES}
                   if ok else {"restored": False, "reason": "mallopt refused"})
    _MALLOC.update(out)
    return dict(out)


def _module_state(initializer) -> dict | None:
    """The dict an initializer keeps its worker state in (its module's ``_W``), or None."""
    mod = sys.modules.get(getattr(initializer, "__module__", "") or "")
    w = getattr(mod, "_W", None)
    return w if isinstance(w, dict) else None


def activate(token: str) -> None:
    """Make ``token``'s setup the worker's state: restore its saved state, or run its initializer.

    The state of the setup left is saved first (at most :data:`STATES_KEPT` kept, the
    oldest dropped), so coming back to it does not run its initializer again.

    Raises
    ------
    RuntimeError
        If no plugin registered ``token`` on this worker.

    Notes
    -----
    Called with ``_TASK_LOCK`` held (a task, or a plugin's set-up).
    """
    if _ACTIVE[0] == token:
        return
    with _REG:
        entry = _SETUPS.get(token)
        prev = _ACTIVE[0]
        prev_entry = _SETUPS.get(prev)
    if entry is None:
        raise RuntimeError(f"this Dask worker (pid {os.getpid()}) has no setup {token!r}: its WorkerPlugin "
                           "did not reach it (was the map cancelled?)")
    if prev_entry is not None:
        w = _module_state(prev_entry[0])
        if w is not None:
            with _REG:
                if prev in _SETUPS:            # not torn down meanwhile
                    _SAVED[prev] = dict(w)
    initializer, initargs = entry
    w = _module_state(initializer)
    with _REG:
        _ACTIVE[0] = None
        saved = _SAVED.pop(token, None) if w is not None else None
    if saved is not None:
        w.clear()
        w.update(saved)
    else:
        initializer(*initargs)
    with _REG:
        _ACTIVE[0] = token
        while len(_SAVED) > STATES_KEPT:
            _SAVED.pop(next(iter(_SAVED)))


def dask_task(token: str | None, fn: Callable, x):
    """One task: the map's setup made active (``token``; None: no initializer), then ``fn(x)``."""
    with _TASK_LOCK:
        if token is not None:
            activate(token)
        return fn(x)


async def worker_setup() -> dict:
    """What this worker holds (for ``client.run``): ``pid``, the ``setups`` registered, the
    ``active`` one, whether the :class:`WorkbenchWorker` plugin ran (``workbench``), and
    what it did to malloc's thresholds (``malloc``: :func:`restore_malloc_thresholds`'s
    result, or None before the plugin ran).

    A coroutine: ``client.run`` runs it on the worker's event loop, so it waits for the set-ups
    plugins started (up to ``SETUP_WAIT_S``) by polling, not by blocking the loop (heartbeats
    and messages go on meanwhile)."""
    import asyncio
    import time

    deadline = time.monotonic() + SETUP_WAIT_S
    while True:
        with _REG:                             # the set-ups started by plugins finished first
            if not _PENDING or time.monotonic() >= deadline:
                setups, active = sorted(_SETUPS), _ACTIVE[0]
                break
        await asyncio.sleep(0.02)
    return {"pid": os.getpid(), "setups": setups, "active": active,
            "workbench": os.environ.get("WORKBENCH_DASK_WORKER") == "1", "malloc": dict(_MALLOC) or None}


def suspicious(dask_scheduler=None, keys=()) -> int:
    """On the scheduler (``client.run_on_scheduler``): how many times the tasks ``keys`` were
    lost with a worker that died (each such loss is a retry)."""
    total = 0
    for k in keys:
        ts = dask_scheduler.tasks.get(k)
        if ts is not None:
            total += int(ts.suspicious)
    return total


class WorkbenchWorker(WorkerPlugin):
    """Every worker, also one that joins later: one BLAS and one OpenCV thread per worker
    process (the tasks are the parallelism, :func:`workbench.threads.one_library_thread`),
    glibc's malloc thresholds back from distributed's default (:func:`restore_malloc_thresholds`:
    a worker started by hand with ``dask worker``), and
    the package imported (a worker that cannot import it fails here, by name)."""

    name = "workbench"

    def setup(self, worker):
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")
        from workbench.threads import one_library_thread

        one_library_thread()
        restore_malloc_thresholds()
        import workbench  # noqa: F401

        os.environ["WORKBENCH_DASK_WORKER"] = "1"


class StageSetup(WorkerPlugin):
    """One map's worker set-up: ``initializer(*initargs)`` registered under ``token`` and run
    at once on every worker, and on each worker that joins while the plugin stands.

    Parameters
    ----------
    token : str
    initializer : callable
        An importable module-level function.
    initargs : tuple
    """

    def __init__(self, token: str, initializer: Callable, initargs: tuple):
        self.token, self.initializer, self.initargs = token, initializer, tuple(initargs)
        self.name = f"workbench-setup-{token}"

    def setup(self, worker):
        # registered at once; the initializer runs in a thread of its own, once the task
        # running now (another map's) is done: waiting for it here, on the worker's event loop,
        # held up the worker's messages and the client registering the map (a task's length,
        # at every stage of every session)
        with _REG:
            _SETUPS[self.token] = (self.initializer, self.initargs)
            _PENDING.add(self.token)
        threading.Thread(target=self._set_up, name=f"workbench-setup-{self.token[:8]}", daemon=True).start()

    def _set_up(self) -> None:
        try:
            with _TASK_LOCK:
                with _REG:
                    wanted = self.token in _SETUPS and self.token not in _SAVED
                if wanted:
                    activate(self.token)
        except Exception:  # noqa: BLE001 - the map's first task runs the initializer again and reports it
            pass
        finally:
            with _REG:
                _PENDING.discard(self.token)
                _REG.notify_all()

    def teardown(self, worker):
        with _REG:                             # not the task lock: a task of another map may be running
            _SETUPS.pop(self.token, None)
            _SAVED.pop(self.token, None)
            if _ACTIVE[0] == self.token:
                _ACTIVE[0] = None
