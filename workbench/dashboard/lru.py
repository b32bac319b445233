"""The one bounded cache of the dashboard: a thread-safe least-recently-used mapping.

Every cache of a :class:`~workbench.dashboard.shared.SharedSession` is an :class:`LRU`:
hull voxels and meshes per (tracks version, frame, component), the matching matrices per
(matches key, track), the libraries, and the one-entry caches of the current matches,
judge and undoable correction (keyed by the product's version, so a new version replaces
the old entry).
:func:`functools.lru_cache` does not fit: the keys carry the product versions, some caches
are filled ahead by another thread (:meth:`LRU.put`), and the matrices are dropped when the
matches change (:meth:`LRU.clear`).

Examples
--------
>>> c = LRU(2)
>>> c.put("a", 1); c.put("b", 2)
>>> c.get("a")                 # a is now the most recently used
1
>>> c.put("c", 3)              # over the bound: the least recently used (b) goes
>>> c.keys()
['a', 'c']
>>> c.get("b", "gone")
'gone'
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any

__all__ = ["LRU"]

_MISSING = object()


class LRU:
    """A mapping of at most ``maxsize`` entries that drops the least recently used first.

    Parameters
    ----------
    maxsize : int
        Entries kept, >= 1. A :meth:`get` hit and a :meth:`put` both make the key the most
        recently used.

    Notes
    -----
    Every method takes the cache's own lock, so threads may share one cache (the mesh
    prefetch fills the mesh cache while a tab reads it). Values are stored as given (not
    copied): callers must not modify them.
    """

    def __init__(self, maxsize: int):
        if int(maxsize) < 1:
            raise ValueError(f"an LRU cache holds at least one entry, not maxsize={maxsize}")
        self.maxsize = int(maxsize)
        self._data: OrderedDict = OrderedDict()
        self._lock = threading.Lock()
        self._inflight: dict = {}         # key -> Event set when its computation ends

    def get(self, key: Hashable, default: Any = None) -> Any:
        """The value of ``key`` (now the most recently used), or ``default``."""
        with self._lock:
            v = self._data.get(key, _MISSING)
            if v is _MISSING:
                return default
            self._data.move_to_end(key)
            return v

    def put(self, key: Hashable, value: Any) -> None:
        """Store ``value`` as the most recently used; drop the least recently used over the bound."""
        with self._lock:
            self._data[key] = value
            self._data.move_to_end(key)
            while len(self._data) > self.maxsize:
                self._data.popitem(last=False)

    def get_or_compute(self, key: Hashable, compute: Callable[[], Any]) -> Any:
        """The cached value of ``key``, or ``compute()`` stored under it.

        ``compute`` runs outside the lock, once per key at a time: a thread that asks for a
        key another thread is computing waits for that value instead of computing it again
        (the pre-sending thread and the mesh prefetch ask for the same meshes; on the 2-core
        box a second computation only slows the first). If that computation fails, the
        waiting thread computes the value itself.
        """
        while True:
            with self._lock:
                v = self._data.get(key, _MISSING)
                if v is not _MISSING:
                    self._data.move_to_end(key)
                    return v
                ev = self._inflight.get(key)
                mine = ev is None
                if mine:
                    ev = self._inflight[key] = threading.Event()
            if not mine:
                ev.wait()
                continue
            try:
                v = compute()
                self.put(key, v)
                return v
            finally:
                with self._lock:
                    self._inflight.pop(key, None)
                ev.set()

    def clear(self) -> None:
        with self._lock:
            self._data.clear()

    def keys(self) -> list:
        """Keys from the least to the most recently used."""
        with self._lock:
            return list(self._data)

    def __contains__(self, key: Hashable) -> bool:
        with self._lock:
            return key in self._data

    def __len__(self) -> int:
        with self._lock:
            return len(self._data)

    def __repr__(self) -> str:
        return f"LRU({len(self)}/{self.maxsize})"
