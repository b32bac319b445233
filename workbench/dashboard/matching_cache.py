"""The stored matching products of a shared session as the matching panels read them, cached.

A :class:`MatchingCache` belongs to one :class:`~workbench.dashboard.shared.SharedSession`:
the matches (with a line saying why there are none or that they are stale), the matrices
of one matched track (Psi, emissions, lambda, paths; :meth:`MatchingCache.track_matrices`),
the shape libraries the matches were made against, and the automatic judge's rows. Every
cache is an :class:`~workbench.dashboard.lru.LRU` keyed by the products' versions.
"""

from __future__ import annotations

import numpy as np

from workbench.dashboard.lru import LRU

__all__ = ["MatchingCache"]


class MatchingCache:
    """Matches, per-track matrices, libraries and judge of one shared session.

    Parameters
    ----------
    shared : SharedSession
        Whose session is read; its :meth:`~SharedSession.matches_entry` and
        :meth:`~SharedSession.tracks` are the ones used (so a test may replace them).
    """

    matrices_cache_size = 32
    library_cache_size = 8

    def __init__(self, shared):
        self.shared = shared
        self._matches = LRU(1)                            # {(matches v, tracks v): entry}
        self._matrices = LRU(self.matrices_cache_size)    # {(matches key, track id): dict}
        self._library = LRU(self.library_cache_size)      # {repr(LibraryParams): ShapeLibrary}
        self._judge = LRU(1)                              # {judge version: doc or None}
        self._good = None                                 # the last entry whose matches could be read
        self._last = LRU(self.matrices_cache_size)        # {track id: the last matrices read, any version}

    def entry(self):
        """(key, Matches or None, note): the stored matches and a line about them.

        The note says why there are none, or that they were made from older tracks
        (a re-match is due or running).
        """
        sh = self.shared
        s = sh.session
        if not s.has("matches"):
            return (None, None, "no matches in this session yet (run `workbench match`)")
        try:
            key = (s.version("matches"), s.version("tracks") if s.has("tracks") else 0)
        except KeyError:
            key = None
        with sh.lock:
            hit = self._matches.get(key) if key is not None else None
            if hit is not None:
                return hit
            try:
                from workbench.matching.match import load_matches

                m = load_matches(s, sh.tracks())
                note = ""
                from workbench.session.staleness import stale_inputs

                why = stale_inputs(s, "matches")
                if why:
                    _, inp, v, now = why[0]
                    note = (f"matches were made from an earlier version of the {inp} (v{v}, now "
                            f"{f'v{now}' if now is not None else 'gone'}): run `workbench match {s.path}` to bring "
                            f"them up to date")
            except Exception as e:     # a malformed or half-updated matches product
                m, note = None, f"matches cannot be read: {type(e).__name__}: {e}"
                if self._good is not None and sh.job.running:
                    # mid re-match: keep showing the previous matches, marked pending, rather
                    # than an error that the next write will make stale
                    return (self._good[0], self._good[1], "re-matching: showing the previous matches")
            e = (key, m, note)
            if key is not None:
                self._matches.put(key, e)
            if m is not None:
                self._good = e
            self._matrices.clear()
            return e

    def library(self, params):
        """The :class:`ShapeLibrary` of a matches' library parameters (cached)."""
        from workbench.library.build import build_library

        with self.shared.lock:
            return self._library.get_or_compute(repr(params), lambda: build_library(params))

    def track_matrices(self, track_id: int) -> dict | None:
        """Psi, emissions and lambda of one matched track (cached until the matches change).

        While the track waits for (or is in) a background re-match, or when its stored
        matrices cannot be read because a re-match is rewriting them, the last matrices read
        for it are returned with ``pending`` True (the old match stays on screen, marked),
        rather than an error: the window between a correction and its re-match shows no
        ``KeyError`` or ``DataError``. None when the track was never matched.
        """
        tid = int(track_id)
        mkey, m, _ = self.shared.matches_entry()
        job = self.shared.job.snapshot()
        waiting = job["state"] == "running" and (tid in job["pending"] or tid == job["current"])
        if m is None or tid not in {int(i) for i in m.track_ids}:
            return self._pending(tid, job["state"] == "running")
        try:
            out = self._matrices.get_or_compute((mkey, tid), lambda: _matrices(m, tid))
        except Exception:              # rewritten under us (a version gone, a column moved)
            if job["state"] != "running" and self._last.get(tid) is None:
                raise
            return self._pending(tid, True)
        if out["n_frames"] != self.shared.session.n_frames:
            return self._pending(tid, True)
        self._last.put(tid, out)
        return dict(out, pending=True) if waiting else out

    def _pending(self, tid: int, running: bool) -> dict | None:
        last = self._last.get(tid) if running else None
        return None if last is None else dict(last, pending=True)

    def judge(self) -> dict | None:
        """The automatic judge's rows (``session.json("judge")``), or None."""
        s = self.shared.session
        if not s.has("judge"):
            return None
        v = s.version("judge")

        def read():
            try:
                return s.json("judge")
            except Exception:
                return None

        with self.shared.lock:
            return self._judge.get_or_compute(v, read)


def _matrices(m, track_id: int) -> dict:
    """The matching matrices of one track of a :class:`Matches` (what :meth:`track_matrices` caches)."""
    out = {"kld": np.asarray(m.kld(track_id), np.float32), "lambda": np.asarray(m.keypose_score(track_id)),
           "hits": m.hits(track_id), "emission": {}, "paths": {}, "observed": m.observed(track_id),
           "n_frames": int(m.n_frames), "pending": False}
    for meth in m.methods:
        out["paths"][meth] = np.asarray(m.state(meth, track_id), int)
        if meth != "shape":
            key_e = "action+pose" if "+pose" in meth else "action"
            if key_e not in out["emission"]:
                try:
                    out["emission"][key_e] = np.asarray(m.log_emission(meth, track_id), np.float32)
                except KeyError:
                    pass
    try:
        out["yaw"] = np.asarray(m.yaw(track_id), float)
    except Exception:
        out["yaw"] = np.zeros(m.n_frames)
    return out
