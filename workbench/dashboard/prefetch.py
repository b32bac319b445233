"""Work ahead in one background thread: the mesh prefetch of a shared session.

A :class:`Prefetcher` runs ``work(*task)`` for the tasks of its latest :meth:`~Prefetcher.want`
in order, in a daemon thread; a new ``want`` replaces the tasks not yet done (the analyst
moved on), and the thread ends when none are left. It fills a cache ahead of the tab
(:meth:`~workbench.dashboard.hulls.TrackHulls.mesh`), so a frame step finds its meshes made.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

__all__ = ["Prefetcher"]


class Prefetcher:
    """One background thread working through the latest list of tasks.

    Parameters
    ----------
    work : callable
        Called as ``work(*task)``; its result is dropped (it fills a cache). The first
        exception stops the thread (the tab computes what it needs itself).
    name : str
        The thread's name.
    """

    def __init__(self, work: Callable, name: str = "prefetch"):
        self.work = work
        self.name = name
        self._lock = threading.Lock()
        self._want: list[tuple] = []
        self._thread: threading.Thread | None = None

    def want(self, tasks) -> None:
        """Work through ``tasks`` (tuples of ``work``'s arguments), replacing any not yet done."""
        with self._lock:
            self._want = [tuple(task) for task in tasks]
            if self._thread is not None:      # running: it picks the new tasks up
                return
            self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
            self._thread.start()

    def pending(self) -> int:
        """Tasks not yet started."""
        with self._lock:
            return len(self._want)

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the thread ends (tests); True if it did."""
        t = self._thread
        if t is not None:
            t.join(timeout)
            return not t.is_alive()
        return True

    def _run(self) -> None:
        while True:
            with self._lock:
                if not self._want:
                    self._thread = None       # under the lock: a later want() starts a new thread
                    return
                task = self._want.pop(0)
            try:
                self.work(*task)
            except Exception:
                with self._lock:
                    self._want.clear()
                    self._thread = None
                return
