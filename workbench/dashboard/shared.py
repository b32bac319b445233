"""What every browser tab of one session shares: the session, its caches, undo, re-matching.

One :class:`SharedSession` per session folder per server process (:func:`shared_session`).
It holds the :class:`~workbench.session.model.Session` and reopens it when another process
(the pipeline, the lead's judge, a second server) changes ``session.json``; it caches what
is costly to read (tracks, matches, Psi, hull meshes); it applies track corrections
(saved to the session at once, with an undo stack) and re-matches the affected tracks in
a background thread (:class:`RematchJob`) whose progress every tab shows.

Tabs notice changes by polling :attr:`SharedSession.revision` (and the annotation store's
revision): no tab's callback ever runs in another tab's document.
"""

from __future__ import annotations

import hashlib
import os
import threading
import time
import traceback
from collections import OrderedDict
from pathlib import Path

import numpy as np

from workbench.errors import DataError
from workbench.session.annotations import AnnotationStore

__all__ = ["SharedSession", "RematchJob", "shared_session", "changed_track_ids", "CORRECTIONS"]

CORRECTIONS = ("merge", "split", "swap", "delete")

_REGISTRY: dict[Path, "SharedSession"] = {}
_REGISTRY_LOCK = threading.Lock()


def shared_session(path: str | Path) -> "SharedSession":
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


def changed_track_ids(old, new) -> list[int]:
    """Identities whose observations differ between two :class:`Tracks` (or that exist in one only)."""
    a = {int(i): k for k, i in enumerate(old.ids)}
    b = {int(i): k for k, i in enumerate(new.ids)}
    out = set(a) ^ set(b)
    for i in set(a) & set(b):
        if not np.array_equal(old.label[:, a[i]], new.label[:, b[i]]) or not np.allclose(
                old.centroid[:, a[i]], new.centroid[:, b[i]], equal_nan=True):
            out.add(i)
    return sorted(out)


def _stamp(path: Path):
    try:
        st = os.stat(path / "session.json")
        return (st.st_mtime_ns, st.st_size, st.st_ino)
    except OSError:
        return None


class RematchJob:
    """Background re-matching of tracks after corrections; one per session.

    Tracks are matched one at a time (:func:`~workbench.matching.match.match_session` with
    ``track_ids=[id]`` and the stored parameters), in a fresh
    :func:`~workbench.session.open_session` of the folder, so the progress is "k of n
    tracks"; ids asked for while a run is going join it.
    """

    def __init__(self, shared: "SharedSession"):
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
        from workbench.reconstruct.tracking import load_tracks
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


class SharedSession:
    """One session as every tab of a server process sees it.

    Parameters
    ----------
    path : path-like
        The session folder.

    Raises
    ------
    DataError
        If the session cannot be opened (the caller shows an error page).
    """

    mesh_cache_size = 4096
    _by_frame: dict = {}

    def __init__(self, path: str | Path):
        from workbench.session import open_session

        self.path = Path(path)
        self.lock = threading.RLock()
        self._session = open_session(self.path)
        self._stamp = _stamp(self.path)
        self.revision = 0
        self.error = ""
        self.annotations = AnnotationStore.for_session(self._session)
        self.undo_stack: list[dict] = []
        self.job = RematchJob(self)
        self._tracks = None
        self._matches = None
        self._psi: OrderedDict = OrderedDict()
        self._meshes: OrderedDict = OrderedDict()
        self._voxels: OrderedDict = OrderedDict()
        self._judge = None
        self._library = {}
        self._prefetch: threading.Thread | None = None
        self._prefetch_want: list = []
        self.last_correction = ""

    # ------------------------------------------------------------------ the session

    def touch(self) -> None:
        """Mark a change every tab should pick up."""
        with self.lock:
            self.revision += 1

    def refresh(self, force: bool = False) -> bool:
        """Reopen the session if ``session.json`` changed on disk (another writer); True if it did."""
        from workbench.session import open_session

        st = _stamp(self.path)
        if st == self._stamp and not force:
            return False
        with self.lock:
            try:
                data = (self.path / "session.json").read_bytes()
            except OSError as e:
                self.error = f"session.json cannot be read: {e}"
                return False
            if hashlib.sha256(data).hexdigest() == getattr(self._session, "_disk_sha", None):
                self._stamp = st      # our own write
                if force:
                    self.revision += 1
                return force
            try:
                s = open_session(self.path)
            except DataError as e:
                self.error = str(e)   # keep the last good state; the tabs show the error
                return False
            self._session, self._stamp, self.error = s, st, ""
            self.revision += 1
            return True

    @property
    def session(self):
        """The current :class:`Session` (reopened first if another process changed it)."""
        self.refresh()
        return self._session

    def _put_json(self, name: str, doc) -> None:
        from workbench.session.store import SessionConflict

        for attempt in range(3):
            try:
                with self.lock:
                    self._session.put_json(name, doc)
                    self._stamp = _stamp(self.path)
                    self.revision += 1
                return
            except SessionConflict:
                if attempt == 2:
                    raise
                self.refresh(force=True)

    # ------------------------------------------------------------------ tracks

    def tracks_entry(self):
        """(version, Tracks, voxel info, {(t, label): (start, stop)}) or None when there are no tracks."""
        from workbench.reconstruct.tracking import Tracks

        s = self.session
        if not s.has("tracks"):
            return None
        v = s.version("tracks")
        with self.lock:
            if self._tracks is not None and self._tracks[0] == v:
                return self._tracks
            doc = s.json("tracks")
            tr = Tracks.from_json(doc)
            vox = doc.get("voxels")
            index = {(int(t), int(lab)): (int(a), int(b)) for t, lab, a, b in vox["index"]} if vox else {}
            by_t: dict = {}
            for (t, lab), (a, b) in index.items():
                by_t.setdefault(t, []).append((lab, a, b))
            self._tracks = (v, tr, vox, index)
            self._by_frame = by_t
            return self._tracks

    def tracks(self):
        """The current :class:`~workbench.reconstruct.tracking.Tracks`, or None."""
        e = self.tracks_entry()
        return None if e is None else e[1]

    def component_voxels(self, t: int, label: int) -> np.ndarray:
        """Lattice voxels (n, 3) of component ``label`` of frame ``t`` (empty if not stored).

        The first request of a frame reads all its components in one go (they are stored
        one after the other) and keeps them for the meshes that follow.
        """
        e = self.tracks_entry()
        if e is None or e[2] is None or label < 0:
            return np.zeros((0, 3), np.int32)
        key = (e[0], int(t), int(label))
        with self.lock:
            hit = self._voxels.get(key)
            if hit is not None:
                self._voxels.move_to_end(key)
                return hit
        if (int(t), int(label)) not in e[3]:
            return np.zeros((0, 3), np.int32)
        rows = sorted(self._by_frame.get(int(t), []), key=lambda r: r[1])
        lo, hi = rows[0][1], rows[-1][2]
        if hi - lo == sum(b - a for _, a, b in rows):        # contiguous: one read
            block = np.asarray(self.session.array(e[2]["array"])[lo:hi], np.int32)
            parts = {lab: block[a - lo:b - lo] for lab, a, b in rows}
        else:
            a, b = e[3][(int(t), int(label))]
            parts = {int(label): np.asarray(self.session.array(e[2]["array"])[a:b], np.int32)}
        with self.lock:
            for lab, vox in parts.items():
                self._voxels[(e[0], int(t), int(lab))] = vox
            while len(self._voxels) > 256:
                self._voxels.popitem(last=False)
        return parts[int(label)]

    @property
    def voxel(self) -> float:
        e = self.tracks_entry()
        return float(e[2]["voxel"]) if e is not None and e[2] else 0.02

    #: lattice steps of the two mesh levels, for components up to / above LARGE voxels
    #: (a hull of several players merged, or a phantom, needs no 2 cm surface)
    LEVELS = {"overview": (3, 4), "detail": (1, 2)}
    LARGE = 120_000

    def mesh(self, t: int, label: int, level: str = "overview"):
        """(points, faces) of a component's surface at a level of detail, cached
        (:func:`~workbench.dashboard.scene.voxel_mesh`; ``overview``: 3 or 4 voxels a
        step, ``detail``: 1 or 2, the coarser for components over :attr:`LARGE` voxels)."""
        from workbench.dashboard.scene import voxel_mesh

        e = self.tracks_entry()
        key = (e[0] if e else 0, int(t), int(label), level)
        with self.lock:
            hit = self._meshes.get(key)
            if hit is not None:
                self._meshes.move_to_end(key)
                return hit
        vox = self.component_voxels(t, label)
        small, large = self.LEVELS[level]
        pts, faces = voxel_mesh(vox, self.voxel, small if len(vox) <= self.LARGE else large)
        m = (pts, faces.astype(np.int32))
        with self.lock:
            self._meshes[key] = m
            while len(self._meshes) > self.mesh_cache_size:
                self._meshes.popitem(last=False)
        return m

    def prefetch_meshes(self, tasks) -> None:
        """Compute meshes ahead in a background thread: ``tasks`` is a list of
        (frame, label, level), replacing any not yet done."""
        with self.lock:
            self._prefetch_want = [(int(t), int(lab), str(lev)) for t, lab, lev in tasks]
            if self._prefetch is not None and self._prefetch.is_alive():
                return
            self._prefetch = threading.Thread(target=self._prefetch_run, name="meshes", daemon=True)
            self._prefetch.start()

    def _prefetch_run(self) -> None:
        while True:
            with self.lock:
                if not self._prefetch_want:
                    return
                t, lab, level = self._prefetch_want.pop(0)
            try:
                self.mesh(t, lab, level)
            except Exception:
                return

    # ------------------------------------------------------------------ corrections

    def correct(self, kind: str, a: int, b: int | None = None, t: int | None = None) -> str:
        """Apply a track correction, save it at once, push undo, and re-match in the background.

        Parameters
        ----------
        kind : {'merge', 'split', 'swap', 'delete'}
            ``merge``: track ``b`` is the same person as ``a`` (``a`` takes ``b``'s frames,
            ``b`` goes); ``split``: ``a`` becomes two tracks at frame ``t``; ``swap``: ``a``
            and ``b`` exchange identities from frame ``t`` on; ``delete``: ``a`` is spurious.
        a, b : int
            Track identities.
        t : int
            Frame (split, swap).

        Returns
        -------
        str
            What was done, for the status line.

        Raises
        ------
        ValueError, KeyError, IndexError
            If the correction does not apply (nothing is saved).
        """
        if kind not in CORRECTIONS:
            raise ValueError(f"unknown correction {kind!r}; one of {CORRECTIONS}")
        with self.lock:
            e = self.tracks_entry()
            if e is None:
                raise ValueError("this session has no tracks to correct")
            old = e[1]
            doc_old = self.session.json("tracks")
            pa = old.index(a)
            if kind == "merge":
                if b is None:
                    raise ValueError("merge needs two tracks")
                new = old.merge(pa, old.index(b))
                what = f"merged track {b} into track {a}"
            elif kind == "split":
                if t is None:
                    raise ValueError("split needs a frame")
                obs = old.label[:, pa] >= 0
                if not 0 < int(t) < old.n_frames or not obs[:int(t)].any() or not obs[int(t):].any():
                    raise ValueError(f"track {a} has no hull before frame {t} or none from it on: nothing to split")
                new = old.split(pa, int(t))
                what = f"split track {a} at frame {t} (frames {t}+ are now track {int(new.ids[-1])})"
            elif kind == "swap":
                if b is None or t is None:
                    raise ValueError("swap needs two tracks and a frame")
                if a == b:
                    raise ValueError("cannot swap a track with itself")
                new = old.swap(pa, old.index(b), int(t))
                what = f"swapped tracks {a} and {b} from frame {t} on"
            else:
                new = old.delete(pa)
                what = f"deleted track {a}"
            doc = new.to_json()
            if doc_old.get("voxels") is not None:
                doc["voxels"] = doc_old["voxels"]
            doc.setdefault("corrections", list(doc_old.get("corrections", [])))
            doc["corrections"] = list(doc_old.get("corrections", [])) + [
                {"kind": kind, "a": int(a), "b": None if b is None else int(b), "t": None if t is None else int(t),
                 "time": time.strftime("%Y-%m-%dT%H:%M:%S")}]
            self._put_json("tracks", doc)
            changed = changed_track_ids(old, new)
            self.undo_stack.append({"description": what, "doc": doc_old})
            del self.undo_stack[:-50]
            self.last_correction = what
        players = {int(new.ids[p]) for p in new.players()}
        self.job.start([i for i in changed if i in players])
        return what

    def undo(self) -> str:
        """Restore the tracks before the last correction (saved at once) and re-match what changed."""
        from workbench.reconstruct.tracking import Tracks

        with self.lock:
            if not self.undo_stack:
                raise ValueError("nothing to undo")
            rec = self.undo_stack.pop()
            cur = self.tracks()
            self._put_json("tracks", rec["doc"])
            new = Tracks.from_json(rec["doc"])
            changed = changed_track_ids(cur, new) if cur is not None else [int(i) for i in new.ids]
            what = f"undid: {rec['description']}"
            self.last_correction = what
        players = {int(new.ids[p]) for p in new.players()}
        self.job.start([i for i in changed if i in players])
        return what

    # ------------------------------------------------------------------ matches

    def matches_entry(self):
        """(key, Matches or None, note): the stored matches and a line about them.

        The note says why there are none, or that they were made from older tracks
        (a re-match is due or running).
        """
        s = self.session
        if not s.has("matches"):
            return (None, None, "no matches in this session yet (run `workbench match`)")
        try:
            key = (s.version("matches"), s.version("tracks") if s.has("tracks") else 0)
        except KeyError:
            key = None
        with self.lock:
            if self._matches is not None and self._matches[0] == key and key is not None:
                return self._matches
            try:
                from workbench.matching.match import load_matches

                m = load_matches(s, self.tracks())
                note = ""
                from workbench.session.staleness import stale_inputs

                why = stale_inputs(s, "matches")
                if why:
                    _, inp, v, now = why[0]
                    note = (f"matches were made from an earlier version of the {inp} (v{v}, now "
                            f"{'v%d' % now if now is not None else 'gone'}): run `workbench match {s.path}` to bring "
                            f"them up to date")
            except Exception as e:     # a malformed or half-updated matches product
                m, note = None, f"matches cannot be read: {type(e).__name__}: {e}"
            self._matches = (key, m, note)
            self._psi.clear()
            return self._matches

    def matches(self):
        return self.matches_entry()[1]

    def library(self, params):
        """The :class:`ShapeLibrary` of a matches' library parameters (cached)."""
        from workbench.library.build import build_library

        with self.lock:
            key = repr(params)
            if key not in self._library:
                self._library[key] = build_library(params)
            return self._library[key]

    def poses(self, params):
        from workbench.library.poses import library_poses

        return library_poses(params)

    def track_matrices(self, track_id: int) -> dict | None:
        """Psi, emissions and lambda of one matched track (cached until the matches change)."""
        mkey, m, _ = self.matches_entry()
        if m is None or int(track_id) not in {int(i) for i in m.track_ids}:
            return None
        key = (mkey, int(track_id))
        with self.lock:
            hit = self._psi.get(key)
            if hit is not None:
                return hit
        out = {"kld": np.asarray(m.kld(track_id), np.float32), "lambda": np.asarray(m.keypose_score(track_id)),
               "hits": m.hits(track_id), "emission": {}, "paths": {}, "observed": m.observed(track_id)}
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
        with self.lock:
            self._psi[key] = out
            while len(self._psi) > 32:
                self._psi.popitem(last=False)
        return out

    def judge(self) -> dict | None:
        """The automatic judge's rows (``session.json("judge")``), or None."""
        s = self.session
        if not s.has("judge"):
            return None
        v = s.version("judge")
        with self.lock:
            if self._judge is None or self._judge[0] != v:
                try:
                    self._judge = (v, s.json("judge"))
                except Exception:
                    self._judge = (v, None)
            return self._judge[1]
