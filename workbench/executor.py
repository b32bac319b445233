"""One interface for mapping a stage over frames or tracks: serial, local processes, Dask.

Stages never create pools themselves; they call ``executor.map(fn, items, ...)`` and get
the results back in the order of ``items``. ``fn`` and the initializer must be importable
module-level functions (they are pickled to the workers). Worker state is set up once per
worker by ``initializer(*initargs)`` (e.g. opening the session), which is what keeps a
frame's task small: only its index travels.

- :class:`SerialExecutor`: in this process (tests, debugging, ``--workers 1``).
- :class:`ProcessExecutor`: a local process pool, the default: forked where the platform
  can, spawned once this process has rendered off screen (Mesa's GL state does not survive
  a fork). Its workers die with their parent (a parent-death signal on Linux, and a
  watchdog on the parent's pid everywhere), ignore Ctrl-C (the parent handles it and
  stops them), and are stopped at once when the map ends early (an error, Ctrl-C).
- :class:`DaskExecutor`: a ``dask.distributed`` client (``--executor dask[:ADDRESS]``); the
  initializer runs on every worker first (``Client.run``). Dask is optional: without it
  this executor says how to install it.

Examples
--------
>>> ex = get_executor("serial")
>>> list(ex.map(abs, [-1, 2, -3]))
[1, 2, 3]
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from typing import Protocol

__all__ = ["Executor", "SerialExecutor", "ProcessExecutor", "DaskExecutor", "get_executor", "default_workers"]


def _rendered() -> bool:
    """Whether this process has made GL contexts (then workers are spawned, not forked:
    Mesa's state does not survive a fork)."""
    import sys

    off = sys.modules.get("workbench.render.offscreen")
    return bool(off is not None and off.gl_used())


def default_workers() -> int:
    """Processes for a local pool: the usable cores (at most 4)."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:
        n = os.cpu_count() or 1
    return max(1, min(n, 4))


class Executor(Protocol):
    """What a stage needs: an ordered map with a per-worker initializer and a progress bar."""

    workers: int

    def map(self, fn: Callable, items: Iterable, *, initializer: Callable | None = None, initargs: tuple = (),
            desc: str | None = None, unit: str = "it", progress: bool = True) -> Iterator: ...


def _bar(total, desc, unit, progress):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, disable=not progress)


class SerialExecutor:
    """Runs every task in this process, in order."""

    workers = 1

    def map(self, fn, items, *, initializer=None, initargs=(), desc=None, unit="it", progress=True):
        items = list(items)
        if initializer is not None:
            initializer(*initargs)
        with _bar(len(items), desc, unit, progress) as bar:
            for x in items:
                r = fn(x)
                bar.update(1)
                yield r


WATCHDOG_S = 1.0   # how often a worker checks that its parent is alive


def _set_parent_death_signal() -> bool:
    """Ask Linux to SIGKILL this process when its parent dies (``prctl(PR_SET_PDEATHSIG)``)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        return libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent_pid: int, period_s: float) -> None:
    """Kill this process once its parent is gone (it is then re-parented: ``getppid`` changes)."""
    import time

    while True:
        if os.getppid() != parent_pid:
            os._exit(1)
        time.sleep(period_s)


def _worker_init(parent_pid: int, initializer, initargs) -> None:
    """Pool initializer: tie the worker's life to the parent's, then the stage's own initializer."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)      # Ctrl-C is the parent's to handle
    _set_parent_death_signal()
    if os.getppid() != parent_pid:                    # the parent died before the signal was armed
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent_pid, WATCHDOG_S), daemon=True,
                     name="workbench-parent-watchdog").start()
    if initializer is not None:
        initializer(*initargs)


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Cancel what is queued and kill the running workers (the map ended early)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        try:
            p.kill()
        except (OSError, ValueError, AttributeError):
            pass
    for p in procs:
        try:
            p.join(5)
        except (OSError, ValueError, AssertionError, AttributeError):
            pass


class ProcessExecutor:
    """A local process pool (``fork`` start where the platform has it, else ``spawn``).

    Parameters
    ----------
    workers : int, optional
        Processes (default :func:`default_workers`).
    """

    def __init__(self, workers: int | None = None):
        self.workers = int(workers or default_workers())

    def map(self, fn, items, *, initializer=None, initargs=(), desc=None, unit="it", progress=True):
        items = list(items)
        if self.workers <= 1 or len(items) <= 1:
            yield from SerialExecutor().map(fn, items, initializer=initializer, initargs=initargs, desc=desc,
                                            unit=unit, progress=progress)
            return
        ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() and not _rendered() else "spawn")
        pool = ProcessPoolExecutor(min(self.workers, len(items)), mp_context=ctx, initializer=_worker_init,
                                   initargs=(os.getpid(), initializer, initargs))
        finished = False
        try:
            with _bar(len(items), desc, unit, progress) as bar:
                for r in pool.map(fn, items, chunksize=1):
                    bar.update(1)
                    yield r
            finished = True
        finally:
            if finished:
                pool.shutdown(wait=True, cancel_futures=True)
            else:
                _stop_workers(pool)


class DaskExecutor:
    """A ``dask.distributed`` cluster (a local one when no address is given).

    Parameters
    ----------
    address : str, optional
        Scheduler address, e.g. ``tcp://10.0.0.5:8786``.
    """

    def __init__(self, address: str | None = None):
        try:
            from dask.distributed import Client
        except ImportError:
            raise RuntimeError("the Dask executor needs dask[distributed]: pip install 'dask[distributed]'") from None
        self.client = Client(address) if address else Client(processes=True)
        self.workers = max(1, len(self.client.scheduler_info().get("workers", {})))

    def map(self, fn, items, *, initializer=None, initargs=(), desc=None, unit="it", progress=True):
        from dask.distributed import as_completed

        items = list(items)
        if initializer is not None:
            self.client.run(initializer, *initargs)
        futures = self.client.map(fn, items, pure=False)
        done = {}
        order = {f.key: i for i, f in enumerate(futures)}
        nxt = 0
        with _bar(len(items), desc, unit, progress) as bar:
            for f in as_completed(futures):
                done[order[f.key]] = f.result()
                bar.update(1)
                while nxt in done:
                    yield done.pop(nxt)
                    nxt += 1


def get_executor(spec: str | None = None, workers: int | None = None) -> Executor:
    """An executor from a short spec: 'local' (default), 'serial', 'dask' or 'dask:ADDRESS'."""
    spec = (spec or "local").strip()
    if spec == "serial" or (spec == "local" and workers == 1):
        return SerialExecutor()
    if spec == "local":
        return ProcessExecutor(workers)
    if spec == "dask" or spec.startswith("dask:"):
        return DaskExecutor(spec.partition(":")[2] or None)
    raise ValueError(f"executor is 'local', 'serial', 'dask' or 'dask:ADDRESS', got {spec!r}")
