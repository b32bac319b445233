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
- :class:`DaskExecutor`: a ``dask.distributed`` client (``--executor dask[:ADDRESS]``), on a
  local cluster of worker processes or an existing scheduler. A map's initializer is a
  ``WorkerPlugin`` (so a worker that joins later is set up too); its state is kept per map,
  so the maps of many sessions share the workers at once (``workbench batch``). Without
  dask.distributed, an unreachable scheduler or one without workers, it raises an
  :class:`ExecutorError` saying what to do.

An initializer keeps its worker state in its module's ``_W`` dict (every stage's does): a
Dask worker saves and restores that dict when it goes from one session's tasks to
another's. Every executor is a context manager; :attr:`bar` set to a :class:`TaskBar` makes
every map update that one bar (a batch's).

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
from contextlib import contextmanager
from typing import Protocol

__all__ = ["Executor", "SerialExecutor", "ProcessExecutor", "DaskExecutor", "ExecutorError", "TaskBar", "get_executor",
           "default_workers", "LOCAL_CLUSTER_CONFIG"]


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


class _Closing:
    """Executors are context managers (a Dask one closes its client on exit)."""

    bar = None   # a TaskBar shared by every map (a batch), or None: one bar per map
    tasks = 0    # tasks mapped so far
    retries = 0  # tasks run again (a Dask worker lost); none here

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SerialExecutor(_Closing):
    """Runs every task in this process, in order."""

    workers = 1

    def map(self, fn, items, *, initializer=None, initargs=(), desc=None, unit="it", progress=True):
        items = list(items)
        self.tasks += len(items)
        if initializer is not None:
            initializer(*initargs)
        with _map_bar(self, len(items), desc, unit, progress) as bar:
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


def _worker_init(parent_pid: int, forked: bool, initializer, initargs) -> None:
    """Pool initializer: tie the worker's life to the parent's, one library thread (set here
    only when not ``forked``; a forked worker inherits it: :mod:`workbench.threads`), then the
    stage's own initializer."""
    from workbench.interrupts import ignore_sigint

    ignore_sigint()                                   # Ctrl-C is the parent's to handle (blocked since the fork)
    _set_parent_death_signal()
    if os.getppid() != parent_pid:                    # the parent died before the signal was armed
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent_pid, WATCHDOG_S), daemon=True,
                     name="workbench-parent-watchdog").start()
    if not forked:                                    # a forked worker inherits its parent's (workbench.threads)
        from workbench.threads import one_library_thread

        one_library_thread()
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


class ProcessExecutor(_Closing):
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
            serial = SerialExecutor()
            serial.bar = self.bar
            yield from serial.map(fn, items, initializer=initializer, initargs=initargs, desc=desc,
                                            unit=unit, progress=progress)
            self.tasks += serial.tasks
            return
        self.tasks += len(items)
        ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() and not _rendered() else "spawn")
        forked = ctx.get_start_method() == "fork"
        pool = ProcessPoolExecutor(min(self.workers, len(items)), mp_context=ctx, initializer=_worker_init,
                                   initargs=(os.getpid(), forked, initializer, initargs))
        finished = False
        try:
            from workbench.interrupts import sigint_deferred
            from workbench.threads import single_threaded_libraries

            # a fork pool starts all its workers at the first submit, and map submits every item;
            # a Ctrl-C meanwhile is raised after it (in an at-fork hook CPython drops it, and a
            # worker not yet ignoring it died of it: workbench.interrupts)
            with sigint_deferred(spawning=not forked), single_threaded_libraries(forked):
                results = pool.map(fn, items, chunksize=1)
            with _map_bar(self, len(items), desc, unit, progress) as bar:
                for r in results:
                    bar.update(1)
                    yield r
            finished = True
        finally:
            if finished:
                pool.shutdown(wait=True, cancel_futures=True)
            else:
                _stop_workers(pool)


#: Seconds a client waits for a scheduler address to answer (``--executor dask:ADDRESS``).
DASK_CONNECT_TIMEOUT_S = 5.0
#: Seconds a client waits for a scheduler with no workers to get one.
DASK_WORKER_WAIT_S = 30.0


class ExecutorError(ValueError):
    """An executor that cannot run: dask missing, a scheduler unreachable or without workers."""


def _distributed():
    """``dask.distributed``, or an :class:`ExecutorError` saying how to install it."""
    try:
        import distributed
    except ImportError:
        raise ExecutorError("the dask executor needs dask.distributed, which is not installed: "
                            "pip install 'dask[distributed]' (or use --executor local)") from None
    return distributed


def _scheduler_address(address: str) -> str:
    """``HOST:PORT`` as ``tcp://HOST:PORT``; a URL as given."""
    address = address.strip()
    if not address:
        raise ExecutorError("dask:ADDRESS needs an address, e.g. dask:tcp://10.0.0.5:8786")
    return address if "://" in address else f"tcp://{address}"


#: The analyst's own ``MALLOC_TRIM_THRESHOLD_`` (None: not set), read when this module is
#: imported: before any Nanny of this process wrote distributed's default into ``os.environ``
#: (a Nanny does, before spawning its worker).
ANALYST_MALLOC_TRIM = os.environ.get("MALLOC_TRIM_THRESHOLD_")
#: Set in a local cluster's workers when ``MALLOC_TRIM_THRESHOLD_`` is the analyst's: the
#: :class:`~workbench.dask_worker.WorkbenchWorker` plugin then keeps malloc's thresholds.
KEEP_MALLOC_VAR = "WORKBENCH_KEEP_MALLOC_TRIM"


def _restore_analyst_malloc_trim() -> None:
    """``MALLOC_TRIM_THRESHOLD_`` in this process back to the analyst's (or unset), undoing
    what an earlier cluster's Nanny left there: the new workers inherit this environment."""
    if os.environ.get("MALLOC_TRIM_THRESHOLD_") == ANALYST_MALLOC_TRIM:
        return
    if ANALYST_MALLOC_TRIM is None:
        del os.environ["MALLOC_TRIM_THRESHOLD_"]
    else:
        os.environ["MALLOC_TRIM_THRESHOLD_"] = ANALYST_MALLOC_TRIM


def worker_environ() -> dict:
    """The environment a local Dask cluster's worker processes start with.

    Distributed's default (``distributed.nanny.pre-spawn-environ``) without its
    ``MALLOC_TRIM_THRESHOLD_`` (65536): setting that variable fixes glibc's mmap threshold at
    128 kB, so every larger numpy temporary is mapped and faulted in afresh. On
    ``bench/batch.py`` (4 sessions, 2 workers, quiet box) a task took 2.1 s on a worker
    against 0.6 s without it, and the batch was slower than the serial run (efficiency 0.34
    against 0.92). A value the analyst set in their own environment
    (:data:`ANALYST_MALLOC_TRIM`) is kept, with :data:`KEEP_MALLOC_VAR`. One BLAS thread a
    worker stays: the tasks are the parallelism.

    Returns
    -------
    dict
        Variable name -> value.
    """
    import dask

    env = dict(dask.config.get("distributed.nanny.pre-spawn-environ", default={}) or {})
    env.pop("MALLOC_TRIM_THRESHOLD_", None)
    if ANALYST_MALLOC_TRIM is not None:
        env["MALLOC_TRIM_THRESHOLD_"] = ANALYST_MALLOC_TRIM
        env[KEEP_MALLOC_VAR] = "1"
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, 1)
    return env


def _sigint_blocked_loop():
    """A started ``distributed`` event-loop runner whose thread has SIGINT blocked, for a
    local cluster: the Nannies spawn their workers from it (from threads it starts), so the
    workers inherit SIGINT blocked and a Ctrl-C at the terminal (the whole process group)
    reaches only this process, which closes the cluster (:mod:`workbench.interrupts`). Without
    it the workers died of the signal (SIGINT sent to both at be8b4ca: neither came back, and
    ``client.run`` waited on them for over 11 minutes)."""
    from distributed.utils import LoopRunner

    from workbench.interrupts import sigint_deferred

    runner = LoopRunner(asynchronous=False)
    try:
        with sigint_deferred(spawning=True):
            runner.start()
    except BaseException:
        runner.stop()
        raise
    return runner


#: The Dask configuration of the executor's own local cluster (its scheduler, nannies and
#: workers): the background work every process does whatever the tasks, cut down. With
#: distributed's defaults an idle 2-worker cluster took 11 % of a core (the worker's
#: statistical profiler sampling every thread's stack at 100 Hz, the event-loop tick at 50 Hz
#: in every server, the system monitor at 2 Hz), 3.7 % with the profiler off, a 1 s tick and a
#: 2 s monitor (measured once by hand on an idle cluster, session 8; the 500 ms tick here was
#: not measured); on the 2 cores of the bench box that was CPU taken from the tasks. The
#: dashboard keeps its task stream and progress; only its profile page stays empty. A cluster
#: started by hand (``--executor dask:ADDRESS``) keeps its own configuration: start one to
#: profile the workers.
LOCAL_CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "500ms",
    "distributed.admin.system-monitor.interval": "2s",
}


class DaskExecutor(_Closing):
    """A ``dask.distributed`` cluster: a :class:`~distributed.LocalCluster` of worker
    processes, or an existing scheduler.

    Each map registers a ``WorkerPlugin`` carrying its initializer: it runs on every worker
    at once, and on every worker that joins the cluster while the map stands (a worker
    started later, or one the nanny restarts after a crash); it is unregistered when the map
    ends. A task carries only the map's token and its item; on a worker it makes the map's
    state active first (:func:`workbench.dask_worker.activate`), so the maps of many sessions can share the
    workers at once. A task lost with a worker that died is run again by the scheduler
    (up to ``distributed.scheduler.allowed-failures`` times); :attr:`retries` counts them.

    Use it as a context manager (or call :meth:`close`): the client, and the local cluster,
    are closed on exit, on an error and on Ctrl-C.

    Parameters
    ----------
    address : str, optional
        A scheduler's address (``tcp://10.0.0.5:8786`` or ``10.0.0.5:8786``); default: a new
        local cluster.
    workers : int, optional
        Worker processes of the local cluster (one thread each); default
        :func:`default_workers`. Ignored with an address.
    connect_timeout_s : float, optional
        How long to wait for the scheduler at ``address`` to answer (default
        :data:`DASK_CONNECT_TIMEOUT_S`).

    Attributes
    ----------
    client : distributed.Client
    cluster : distributed.LocalCluster or None
    tasks : int
        Tasks submitted so far.
    retries : int
        Tasks run again because their worker died (the scheduler's ``suspicious`` counts).
    dashboard_link : str or None
        The Dask dashboard's address.
    bar : TaskBar or None
        A progress bar shared by every map (a batch); None: one bar per map.

    Raises
    ------
    ExecutorError
        Without dask.distributed (saying how to install it), when the scheduler does not
        answer within ``connect_timeout_s``, or when it has no worker within
        :data:`DASK_WORKER_WAIT_S`.
    """

    def __init__(self, address: str | None = None, workers: int | None = None, *,
                 connect_timeout_s: float | None = None):
        _distributed()
        if connect_timeout_s is None:
            connect_timeout_s = DASK_CONNECT_TIMEOUT_S
        import logging

        import dask
        from distributed import Client, LocalCluster

        from workbench.dask_worker import WorkbenchWorker

        self.cluster = None
        self.client = None
        self._loop_runner = None
        self.tasks = 0
        self.retries = 0
        self.bar = None
        self._live: set = set()          # futures of the maps running now (cancel_all)
        self._local = threading.local()  # this thread's task priority (prioritised)
        self._cancelled = False
        self.address = None if address is None else _scheduler_address(address)
        if self.address is None:
            n = int(workers or default_workers())
            _restore_analyst_malloc_trim()
            try:
                self._loop_runner = _sigint_blocked_loop()
                with dask.config.set({"distributed.nanny.pre-spawn-environ": worker_environ(),
                                      **LOCAL_CLUSTER_CONFIG}):
                    self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                dashboard_address=":0", silence_logs=logging.ERROR,
                                                loop=self._loop_runner.loop)
                    self.client = Client(self.cluster)
            except BaseException:
                self.close()
                raise
        else:
            try:
                self.client = Client(self.address, timeout=connect_timeout_s)
            except (OSError, TimeoutError) as e:
                raise ExecutorError(f"cannot reach the Dask scheduler at {self.address} within "
                                    f"{connect_timeout_s:g} s ({type(e).__name__}: {e}); start one with "
                                    "`dask scheduler` and workers with `dask worker ADDRESS`, or check the "
                                    "address and the firewall") from None
        try:
            if not self.client.scheduler_info().get("workers"):
                try:
                    self.client.wait_for_workers(1, timeout=DASK_WORKER_WAIT_S)
                except TimeoutError:
                    raise ExecutorError(f"the Dask scheduler at {self.address} has no worker after "
                                        f"{DASK_WORKER_WAIT_S:g} s: start some with `dask worker {self.address}`"
                                        ) from None
            self.client.register_plugin(WorkbenchWorker(), name="workbench")
        except BaseException:
            self.close()
            raise

    @property
    def workers(self) -> int:
        """Workers the scheduler has now (at least 1)."""
        if self.client is None:
            return 1
        return max(1, len(self.client.scheduler_info().get("workers", {})))

    @property
    def dashboard_link(self) -> str | None:
        return None if self.client is None else self.client.dashboard_link

    @contextmanager
    def prioritised(self, priority: int):
        """Within this block, this thread's maps get Dask priority ``priority`` (higher runs first).

        A batch gives each session its own, earlier sessions higher: a session's later maps
        (the temporal re-carve, the match) then run ahead of the frames of the sessions after
        it, so the sessions finish one after another and the serial steps of one (tracking,
        saving) overlap the tasks of the next, instead of all sessions reaching their serial
        steps together at the end with the workers idle. The order of the results is not
        changed, nor are they.

        Parameters
        ----------
        priority : int
        """
        old = getattr(self._local, "priority", 0)
        self._local.priority = int(priority)
        try:
            yield
        finally:
            self._local.priority = old

    def cancel_all(self) -> None:
        """Cancel the tasks of every map running now (in any thread), and refuse new maps:
        a batch interrupted (Ctrl-C). The maps raise; nothing of their stages is committed."""
        self._cancelled = True
        live = list(self._live)
        if live and self.client is not None:
            try:
                self.client.cancel(live, force=True)
            except Exception:  # noqa: BLE001
                pass

    def close(self) -> None:
        """Close the client (and the local cluster); safe to call twice."""
        client, cluster, self.client, self.cluster = self.client, self.cluster, None, None
        runner, self._loop_runner = getattr(self, "_loop_runner", None), None
        if client is not None:
            try:
                client.close(timeout=10)
            except Exception:  # noqa: BLE001 - closing must not mask what ended the run
                pass
        if cluster is not None:
            try:
                cluster.close(timeout=10)
            except Exception:  # noqa: BLE001
                pass
        if runner is not None:
            try:
                runner.stop()
            except Exception:  # noqa: BLE001
                pass

    def __del__(self):
        if getattr(self, "client", None) is not None or getattr(self, "_loop_runner", None) is not None:
            self.close()

    def map(self, fn, items, *, initializer=None, initargs=(), desc=None, unit="it", progress=True):
        import uuid

        from distributed import KilledWorker, as_completed

        from workbench.dask_worker import StageSetup, dask_task, suspicious

        if self.client is None or self._cancelled:
            raise ExecutorError("this Dask executor is closed" if self.client is None else "the batch was interrupted")
        items = list(items)
        if not items:
            return
        token = None
        client = self.client
        if initializer is not None:
            token = uuid.uuid4().hex
            plugin = StageSetup(token, initializer, initargs)
            client.register_plugin(plugin, name=plugin.name)
        name = (desc or getattr(fn, "__name__", "task")).replace(" ", "-")
        keys = [f"{name}-{uuid.uuid4().hex[:12]}-{i}" for i in range(len(items))]
        futures = []
        try:
            futures = client.map(dask_task, [token] * len(items), [fn] * len(items), items, key=keys, pure=False,
                                 priority=getattr(self._local, "priority", 0))
            self._live.update(futures)
            self.tasks += len(items)
            order = {f.key: i for i, f in enumerate(futures)}
            done = {}
            nxt = 0
            with _map_bar(self, len(items), desc, unit, progress) as bar:
                for f in as_completed(futures):
                    try:
                        done[order[f.key]] = f.result()
                    except KilledWorker as e:
                        raise RuntimeError(f"task {f.key} was lost with every worker that ran it ({e}): it "
                                           "kills its worker (out of memory?); run it with --executor serial to "
                                           "see its error") from None
                    bar.update(1)
                    while nxt in done:
                        yield done.pop(nxt)
                        nxt += 1
        finally:
            if self.client is not None:
                try:
                    self.retries += int(client.run_on_scheduler(suspicious, keys=keys))
                except Exception:  # noqa: BLE001 - the count must not mask what ended the map
                    pass
                self._live.difference_update(futures)
                if futures:
                    try:
                        client.cancel(futures)
                    except Exception:  # noqa: BLE001
                        pass
                if token is not None:
                    try:
                        client.unregister_worker_plugin(f"workbench-setup-{token}")
                    except Exception:  # noqa: BLE001
                        pass


class TaskBar:
    """One progress bar over the tasks of many maps (a batch): each map adds its tasks to the
    total as it starts. Thread-safe (the sessions of a batch run in threads).

    Parameters
    ----------
    progress : bool
        False: no bar.
    desc : str
    """

    def __init__(self, progress: bool = True, desc: str = "tasks"):
        from tqdm import tqdm

        self._bar = tqdm(total=0, desc=desc, unit="task", disable=not progress)
        self._lock = threading.Lock()

    def add(self, n: int) -> None:
        with self._lock:
            self._bar.total += n
            self._bar.refresh()

    def update(self, n: int = 1) -> None:
        with self._lock:
            self._bar.update(n)

    def write(self, msg: str) -> None:
        from tqdm import tqdm

        with self._lock:
            tqdm.write(msg)

    def close(self) -> None:
        self._bar.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _SharedBar:
    """A map's view of a :class:`TaskBar`."""

    def __init__(self, shared: TaskBar, total: int):
        self.shared = shared
        shared.add(total)

    def update(self, n: int = 1) -> None:
        self.shared.update(n)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass


def _map_bar(executor, total, desc, unit, progress):
    """The executor's shared bar if it has one (a batch), else the map's own."""
    shared = getattr(executor, "bar", None)
    if shared is not None:
        return _SharedBar(shared, total)
    return _bar(total, desc, unit, progress)


def get_executor(spec: str | None = None, workers: int | None = None) -> Executor:
    """An executor from a short spec: 'local' (default), 'serial', 'dask' or 'dask:ADDRESS'.

    ``workers`` is the local pool's processes, or the local Dask cluster's worker processes
    (ignored with an address). Every executor is a context manager; a Dask one closes its
    client (and cluster) on exit.
    """
    spec = (spec or "local").strip()
    if spec == "serial" or (spec == "local" and workers == 1):
        return SerialExecutor()
    if spec == "local":
        return ProcessExecutor(workers)
    if spec == "dask" or spec.startswith("dask:"):
        address = spec.partition(":")[2] or None
        return DaskExecutor(address, None if address else workers)
    raise ValueError(f"executor is 'local', 'serial', 'dask' or 'dask:ADDRESS', got {spec!r}")
