"""The server process's one :class:`~workbench.dashboard.shared.SharedSession` per session folder.

Every tab of a session, and the warm-up before the first tab, gets the same shared session
from :func:`shared_session`, so they share its caches, undo stack and re-match job.
"""

from __future__ import annotations

import threading
from pathlib import Path

from workbench.dashboard.shared import SharedSession

__all__ = ["shared_session"]

_REGISTRY: dict[Path, SharedSession] = {}
_REGISTRY_LOCK = threading.Lock()


def shared_session(path: str | Path) -> SharedSession:
    """The process's :class:`SharedSession` of a session folder (opened on first use).

    Raises
    ------
    DataError
        If the session is malformed (nothing is registered then).
    """
    p = Path(path).resolve()
    with _REGISTRY_LOCK:
        sh = _REGISTRY.get(p)
        if sh is None:
            sh = _REGISTRY[p] = SharedSession(p)
        return sh
