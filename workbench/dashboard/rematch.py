"""The background re-match after track corrections: one :class:`RematchJob` per session.

The job re-matches the corrected tracks one at a time in a thread of the server process,
so every tab shows its progress ("k of n tracks"); the :class:`SharedSession` it works for
is told of each step (:meth:`SharedSession.touch`, :meth:`SharedSession.refresh`).
"""

from __future__ import annotations

import threading
import time
import traceback

__all__ = ["RematchJob"]


class RematchJob:
    """Background re-matching of tracks after corrections; one per session.

    Tracks are matched one at a time (:func:`~workbench.matching.match.match_session` with
    ``track_ids=[id]`` and the stored parameters), in a fresh
    :func:`~workbench.session.open_session` of the folder, so the progress is "k of n
    tracks"; ids asked for while a run is going join it.
    """

    def __init__(self, shared):
        self.shared = shared
        self._lock = threading.Lock()
        self._pending: list[int] = []
        self._thread: threading.Thread | None = None
        self.state = "idle"              # idle | running | done | failed
        self.done = 0
        self.total = 0
        self.current: int | None = None
        self.message = ""
        self.started = 0.0
        self.finished = 0.0
        self.counter = 0                 # grows at every change of the snapshot

    def snapshot(self) -> dict:
        with self._lock:
            return {"state": self.state, "done": self.done, "total": self.total, "current": self.current,
                    "pending": list(self._pending), "message": self.message,
                    "elapsed_s": (time.time() - self.started) if self.state == "running" else
                    (self.finished - self.started if self.started else 0.0), "counter": self.counter}

    @property
    def running(self) -> bool:
        return self.state == "running"

    def start(self, track_ids) -> None:
        """Re-match ``track_ids`` (joins a running job)."""
        ids = [int(i) for i in track_ids]
        if not ids:
            return
        with self._lock:
            for i in ids:
                if i not in self._pending:
                    self._pending.append(i)
            if self._thread is not None and self._thread.is_alive():
                self.total = self.done + len(self._pending) + (1 if self.current is not None else 0)
                self.counter += 1
                return
            self.state, self.done, self.total, self.current = "running", 0, len(self._pending), None
            self.message, self.started = "starting", time.time()
            self.counter += 1
            self._thread = threading.Thread(target=self._run, name="rematch", daemon=True)
            self._thread.start()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the job ends (tests); True if it did."""
        t = self._thread
        if t is not None:
            t.join(timeout)
            return not t.is_alive()
        return True

    def _set(self, **kw) -> None:
        with self._lock:
            for k, v in kw.items():
                setattr(self, k, v)
            self.counter += 1
        self.shared.touch()

    def _run(self) -> None:
        try:
            from workbench.matching.match import MatchParams, match_session
        except Exception as e:  # matching not available (yet)
            self._set(state="failed", message=f"matching is not available: {e}", finished=time.time())
            with self._lock:
                self._pending.clear()
            return
        from workbench.reconstruct.tracks import load_tracks
        from workbench.session import open_session
        from workbench.session.store import SessionConflict

        while True:
            with self._lock:
                if not self._pending:
                    self.state, self.current, self.finished = "done", None, time.time()
                    self.message = f"re-matched {self.done} track(s) in {self.finished - self.started:.1f} s"
                    self.counter += 1
                    break
                tid = self._pending.pop(0)
                self.current = tid
                self.message = f"re-matching track {tid}"
                self.counter += 1
            self.shared.touch()
            for attempt in range(4):
                try:
                    s = open_session(self.shared.path)
                    players = set()
                    if s.has("tracks"):
                        tr = load_tracks(s)
                        players = {int(tr.ids[p]) for p in tr.players()}
                    if tid not in players:
                        break               # deleted since: nothing to match
                    params = MatchParams()
                    if s.has("matches"):
                        try:
                            params = MatchParams.from_dict(s.json("matches")["params"])
                        except Exception:
                            params = MatchParams()
                    match_session(s, params=params, track_ids=[tid], progress=False)
                    break
                except SessionConflict:
                    time.sleep(0.2 * (attempt + 1))
                    continue
                except Exception as e:
                    self._set(state="failed", current=None, finished=time.time(),
                              message=f"re-matching track {tid} failed: {type(e).__name__}: {e}")
                    traceback.print_exc()
                    with self._lock:
                        self._pending.clear()
                    return
            with self._lock:
                self.done += 1
                self.counter += 1
            self.shared.refresh(force=True)
