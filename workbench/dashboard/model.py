"""The model of one dashboard tab: timeline, selection, and what each panel shows.

A :class:`DashboardModel` is plain Python over a
:class:`~workbench.dashboard.shared.SharedSession`. It holds the tab's state (the
:class:`~workbench.dashboard.timeline.Timeline`, the selected player, camera and method),
computes the content of every panel as arrays and dicts (:meth:`camera_overlay`,
:meth:`scene_items`, :meth:`psi`, :meth:`emission_crop`, :meth:`keypose`,
:meth:`pose_items`, :meth:`track_rows`, :meth:`annotation_status`, :meth:`table`), and
takes the analyst's edits (:meth:`annotate`, :meth:`next_unannotated`, :meth:`correct`,
:meth:`undo`). Views draw what it returns and call its methods; tests drive it without a
browser.

Events (``connect(name, callback)``): ``selected(track_id)``, ``camera(index)``,
``method(name)``, ``data()`` (tracks or matches changed; :meth:`DashboardModel.refresh`
emits it for a new page), ``annotations()``, ``job(info)``, ``status(text, level)``; the
timeline has its own (``frame``, ``playing``, ``loop``). Every view subscribes to the
events it shows (:func:`~workbench.dashboard.events.subscribe`).
"""

from __future__ import annotations

import numpy as np

from workbench.dashboard.events import Observable, subscribe
from workbench.dashboard.lru import LRU
from workbench.dashboard.scene import bones, project, track_colour
from workbench.dashboard.timeline import Timeline
from workbench.render.split import matte_source
from workbench.session.annotations import KEYS, LABELS, agreement, due_frames, next_unannotated, table_one

__all__ = ["DashboardModel", "METHOD_ORDER"]

METHOD_ORDER = ("shape", "action", "action+pose", "action+pose+smooth")
DEFAULT_METHOD = "action+pose"
POSE_OFFSET_M = 1.1
_NONE = object()          # a cached "no proxy"


class DashboardModel(Observable):
    """One tab's state over a shared session.

    Parameters
    ----------
    shared : SharedSession
    author : str
        Written with every label (which tab or analyst made it).
    prefetch : bool
        Warm the mesh cache in the background after every frame step and new selection,
        method or data (:meth:`prefetch`; a live page turns it on), after the views.
    """

    def __init__(self, shared, author: str = "", prefetch: bool = False):
        super().__init__()
        self.shared = shared
        s = shared.session
        self.session_name = s.name
        self.timeline = Timeline(s.n_frames, s.rate_hz)
        # the first camera with footage (a matte alone on black tells an analyst little)
        self.camera = next((c for c in range(s.n_cameras) if s.has_footage(c)), 0)
        self.author = author
        self.selected: int | None = None
        self.method = DEFAULT_METHOD
        self._seen = (shared.revision, shared.annotations.revision(), shared.job.counter)
        # placed proxies: {(matches key, pending, method, track, frame): (J, 3) or _NONE}; a
        # frame step needs each twice (the camera view and the 3-D view)
        self._proxies = LRU(4096)
        tr = shared.tracks()
        if tr is not None and tr.n_tracks:
            self.selected = self.player_ids[0] if self.player_ids else int(tr.ids[0])
        ms = self.methods
        if ms and self.method not in ms:
            self.method = ms[0]
        if prefetch:
            warm = lambda: self.prefetch(self.frame)  # noqa: E731
            subscribe(self.timeline, "frame", "prefetch", warm, self.status, last=True)
            subscribe(self, ("selected", "method", "data"), "prefetch", warm, self.status, last=True)

    # ------------------------------------------------------------------ basics

    @property
    def session(self):
        return self.shared.session

    @property
    def frame(self) -> int:
        return self.timeline.frame

    @property
    def tracks(self):
        return self.shared.tracks()

    @property
    def matches(self):
        return self.shared.matches()

    @property
    def methods(self) -> list[str]:
        m = self.matches
        if m is None:
            return []
        return [x for x in METHOD_ORDER if x in m.methods] + [x for x in m.methods if x not in METHOD_ORDER]

    @property
    def track_ids(self) -> list[int]:
        tr = self.tracks
        return [] if tr is None else [int(i) for i in tr.ids]

    def kind_of(self, track_id: int) -> str:
        """A track's class in force: ``player``, ``ball`` or ``clutter`` (the stored or
        classified class, the analyst's override first); the tracks' kind when no class
        can be read."""
        c = self.shared.classes().get(int(track_id))
        if c is not None:
            return c.category
        tr = self.tracks
        return tr.kinds[tr.index(int(track_id))] if tr is not None and int(track_id) in self.track_ids else "player"

    def class_of(self, track_id: int):
        """The :class:`~workbench.reconstruct.track_class.TrackClass` of a track, or None."""
        return self.shared.classes().get(int(track_id))

    @property
    def player_ids(self) -> list[int]:
        """Tracks whose class is ``player`` (matched, given a proxy, counted in Table 1)."""
        tr = self.tracks
        if tr is None:
            return []
        return [int(tr.ids[p]) for p in self._player_columns()]

    def _player_columns(self) -> list[int]:
        tr = self.tracks
        classes = self.shared.classes()
        if classes and all(int(i) in classes for i in tr.ids):
            return [p for p, i in enumerate(tr.ids) if classes[int(i)].is_player]
        return [int(p) for p in tr.players()]

    @property
    def every(self) -> int:
        j = self.shared.judge()
        try:
            return int(j.get("every", 10)) if j else 10
        except (TypeError, ValueError, AttributeError):
            return 10

    def status(self, text: str, level: str = "info") -> None:
        self._emit("status", text=text, level=level)

    def refresh(self) -> None:
        """Emit ``data``: every view redraws all it shows (a new page)."""
        self._emit("data")

    # ------------------------------------------------------------------ selection

    def select(self, track_id: int | None) -> None:
        """Select a player (None: nobody)."""
        if track_id is not None:
            track_id = int(track_id)
            if track_id not in self.track_ids:
                raise KeyError(f"no track {track_id}; tracks: {self.track_ids}")
        if track_id != self.selected:
            self.selected = track_id
            self._emit("selected", track_id=track_id)

    def set_camera(self, camera: int | str) -> None:
        c = self.session.camera_index(camera)
        if c != self.camera:
            self.camera = c
            self._emit("camera", index=c)

    def set_method(self, method: str) -> None:
        if method not in self.methods:
            raise KeyError(f"no method {method!r}; matched: {self.methods}")
        if method != self.method:
            self.method = method
            self._emit("method", name=method)

    def key(self, key: str, n: int = 1) -> str | None:
        """Handle a key press: arrows step (``n`` frames: presses that added up while the
        browser waited), space plays / pauses, 1 / 2 / 3 / 0 label.

        Returns what was done (for tests), or None for an unbound key.
        """
        n = max(1, int(n))
        if key == "ArrowRight":
            self.timeline.pause()
            self.timeline.step(n)
            return f"step+{n}"
        if key == "ArrowLeft":
            self.timeline.pause()
            self.timeline.step(-n)
            return f"step-{n}"
        if key in (" ", "Space", "Spacebar"):
            self.timeline.toggle()
            return "toggle"
        if key in KEYS:
            self.annotate(KEYS[key])
            return KEYS[key]
        if key in ("n", "N"):
            self.next_unannotated()
            return "next"
        return None

    # ------------------------------------------------------------------ polling

    def pending(self) -> bool:
        """Whether :meth:`poll` has something to pick up (cheap: a stat and two counters)."""
        sh = self.shared
        sh.refresh()
        return (sh.revision, sh.annotations.revision(), sh.job.counter) != self._seen

    def poll(self) -> set[str]:
        """Pick up changes made elsewhere (other tabs, the re-match thread, other processes).

        Emits ``data``, ``annotations`` and ``job`` as needed and returns their names.
        """
        sh = self.shared
        sh.refresh()
        rev, arev, jc = sh.revision, sh.annotations.revision(), sh.job.counter
        changed = set()
        if rev != self._seen[0]:
            changed.add("data")
        if arev != self._seen[1]:
            changed.add("annotations")
        if jc != self._seen[2]:
            changed.add("job")
        self._seen = (rev, arev, jc)
        if "data" in changed:
            if self.selected is not None and self.selected not in self.track_ids:
                self.selected = self.player_ids[0] if self.player_ids else None
                self._emit("selected", track_id=self.selected)
            if self.methods and self.method not in self.methods:
                self.method = self.methods[0]
            self._emit("data")
        if "annotations" in changed:
            self._emit("annotations")
        if "job" in changed:
            self._emit("job", info=sh.job.snapshot())
        return changed

    # ------------------------------------------------------------------ panel content: tracks

    def matched_state(self, track_id: int, t: int, method: str | None = None) -> int | None:
        """The library state matched to a track at a frame, or None."""
        mats = self.shared.track_matrices(track_id)
        if mats is None:
            return None
        path = mats["paths"].get(method or self.method)
        if path is None or not 0 <= t < len(path):
            return None
        return int(path[t])

    def state_label(self, state: int | None) -> str:
        if state is None:
            return "-"
        m = self.matches
        lib = self.shared.library(m.library_params)
        return lib.state_label(int(state))

    def track_rows(self, t: int | None = None) -> list[dict]:
        """The track list at frame ``t``: one dict per track (id, kind, colour, frame flags, counts,
        the state matched by the current method, the label given)."""
        from workbench.reconstruct.tracks import BRIDGED, HELD, MERGED

        t = self.frame if t is None else int(t)
        tr = self.tracks
        if tr is None:
            return []
        m = self.matches
        labels = {(r["track_id"], r["t"]): r["label"] for r in self.shared.annotations.rows(self.method)}
        rows = []
        summ = {d["id"]: d for d in tr.summary()["tracks"]}
        for p, tid in enumerate(tr.ids):
            tid = int(tid)
            f = int(tr.flags[t, p])
            state = "observed" if tr.label[t, p] >= 0 else ("bridged" if f & BRIDGED else ("held" if f & HELD else "-"))
            if f & MERGED:
                state = "merged"
            mats = self.shared.track_matrices(tid) if m is not None else None
            st = self.matched_state(tid, t) if mats is not None else None
            pending = " (re-match pending)" if mats is not None and mats.get("pending") else ""
            cl = self.class_of(tid)
            rows.append({"id": tid, "kind": self.kind_of(tid), "colour": track_colour(tid), "at_frame": state,
                         "class_auto": None if cl is None else cl.auto,
                         "class_override": None if cl is None else cl.override,
                         "class_reason": "" if cl is None else str(cl.reason),
                         "observed": summ[tid]["observed"], "merged": summ[tid]["merged"],
                         "matched": (self.state_label(st) + pending) if st is not None else
                         ("-" if m is None else ("re-match pending" if tid in self.pending_ids else "not matched")),
                         "pending": bool(pending),
                         "label": labels.get((tid, t)), "selected": tid == self.selected,
                         "position": tr.centroid[t, p].tolist()})
        return rows

    # ------------------------------------------------------------------ panel content: camera view

    def proxy(self, track_id: int, t: int, method: str | None = None) -> np.ndarray | None:
        """World joints (J, 3) of the track's matched library pose at frame ``t``, or None.

        Placed as the workbench's proxies are (:func:`workbench.render.proxies.place_proxy`,
        ``anchor="centroid"``: the pose's volume centroid on the track's hull centroid,
        facing the track's heading).
        """
        mkey = self.shared.matches_entry()[0]
        mats = self.shared.track_matrices(track_id)
        key = (mkey, None if mats is None else bool(mats.get("pending")), method or self.method, int(track_id), int(t))
        hit = self._proxies.get(key)
        if hit is not None:
            return None if hit is _NONE else hit
        st = self.matched_state(track_id, t, method)
        if st is None:
            self._proxies.put(key, _NONE)
            return None
        m = self.matches
        poses = self.shared.poses(m.library_params)
        tr = self.tracks
        p = tr.index(track_id)
        yaw = mats["yaw"][t]
        from workbench.render.proxies import place_proxy

        fr = place_proxy(poses, [st], tr.centroid[t:t + 1, p], [yaw], anchor="centroid")
        J = np.asarray(fr.positions[0], float)
        J.flags.writeable = False          # shared by the views (a cache entry)
        self._proxies.put(key, J)
        return J

    def _proxy_ids(self, t: int) -> list[int]:
        """Player tracks that get a proxy at frame ``t``: not before their first or after their
        last observation (a held position is no player)."""
        from workbench.reconstruct.tracks import HELD

        tr = self.tracks
        return [int(tr.ids[p]) for p in self._player_columns() if not tr.flags[t, p] & HELD]

    def skeleton_bones(self) -> np.ndarray:
        m = self.matches
        if m is None:
            return np.zeros((0, 2), int)
        return bones(self.shared.poses(m.library_params).skeleton.parents)

    def camera_overlay(self, t: int | None = None, camera: int | None = None, proxies: bool = True,
                       pixels: bool = True) -> dict:
        """What the camera view draws at frame ``t``.

        Returns
        -------
        dict
            ``frame`` (H, W, 3) uint8 or None, ``matte`` (H, W) bool or None, ``size``
            (W, H), ``camera`` name and ``kind``, ``labels``: list of ``{"id", "uv",
            "colour", "selected", "visible"}`` (the label sits above the track's
            position), ``skeletons``: list of ``{"id", "uv" (J, 2), "bones" (K, 2),
            "colour", "selected"}`` (the projected proxies). With ``pixels`` False,
            ``frame`` and ``matte`` are None (not read: the view takes its picture from
            :meth:`SharedSession.camera_base`).
        """
        t = self.frame if t is None else int(t)
        c = self.camera if camera is None else int(camera)
        s = self.session
        with self.shared.frames_lock:
            frame = None
            try:
                if pixels and (s.frames is not None or s.has_video()):
                    frame = s.frame(t, c)
            except Exception as e:
                self.status(f"frame {t} of camera {s.camera_names[c]} cannot be read: {e}", "warning")
            matte = None
            src = matte_source(s)          # the mattes the hull was carved from (keyed by default)
            if pixels and s.has(src):
                arr = s.array(src)
                matte = np.asarray(arr[t, c]) > (0 if arr.dtype == bool else 127)
        cam = s.camera(c, t)
        out = {"frame": frame, "matte": matte, "size": tuple(cam.size), "camera": s.camera_names[c],
               "kind": s.cameras[c].kind, "labels": [], "skeletons": [], "t": t}
        tr = self.tracks
        if tr is None:
            return out
        heads = tr.centroid[t] + [0.0, 0.0, 1.05]
        uv, vis = project(cam, heads, margin=-4)
        feet = tr.centroid[t] * [1, 1, 0]
        uvf, _ = project(cam, feet)
        for p, tid in enumerate(tr.ids):
            tid = int(tid)
            out["labels"].append({"id": tid, "uv": uv[p].tolist(), "foot": uvf[p].tolist(), "colour": track_colour(tid),
                                  "selected": tid == self.selected, "visible": bool(vis[p]),
                                  "observed": bool(tr.label[t, p] >= 0), "player": self.kind_of(tid) == "player"})
        if proxies and self.matches is not None:
            B = self.skeleton_bones()
            for tid in self._proxy_ids(t):
                J = self.proxy(tid, t)
                if J is None:
                    continue
                juv, jvis = project(cam, J)
                if not jvis.any():
                    continue
                out["skeletons"].append({"id": tid, "uv": juv, "visible": jvis, "bones": B,
                                         "colour": track_colour(tid), "selected": tid == self.selected})
        return out

    # ------------------------------------------------------------------ panel content: 3-D

    def scene_items(self, t: int | None = None, proxies: bool = True, level: str = "overview") -> dict:
        """The 3-D view at frame ``t``: hull meshes per track (at ``level``, ``"overview"`` or
        ``"detail"``) and the proxies.

        Returns
        -------
        dict
            ``meshes``: list of ``{"id", "points", "faces", "colour", "selected"}`` (a merged
            component once, with the first track's id), ``proxies``: list of ``{"id",
            "joints", "bones", "colour", "selected"}``, ``positions`` (T, P, 3) of all
            tracks (for a fixed viewpoint).
        """
        t = self.frame if t is None else int(t)
        tr = self.tracks
        out = {"meshes": [], "proxies": [], "t": t, "positions": None}
        if tr is None:
            return out
        out["positions"] = tr.centroid
        seen = {}
        for p, tid in enumerate(tr.ids):
            lab = int(tr.label[t, p])
            tid = int(tid)
            if lab < 0:
                continue
            if lab in seen:
                if tid == self.selected:
                    seen[lab]["selected"] = True
                continue
            pts, faces = self.shared.mesh(t, lab, level)
            if len(faces) == 0:
                continue
            seen[lab] = {"id": tid, "points": pts, "faces": faces, "colour": track_colour(tid),
                         "selected": tid == self.selected}
            out["meshes"].append(seen[lab])
        if proxies and self.matches is not None:
            B = self.skeleton_bones()
            for tid in self._proxy_ids(t):
                J = self.proxy(tid, t)
                if J is not None:
                    out["proxies"].append({"id": tid, "joints": J, "bones": B, "colour": track_colour(tid),
                                           "selected": tid == self.selected})
        return out

    PREFETCH_WINDOW = 12
    """Frames either side of the current one (beyond ``ahead``) whose overview meshes
    :meth:`prefetch` makes: not the whole sequence, whose meshes a background thread would
    go on making during the next steps, competing with them for the CPU (on the 2-core box,
    a step in the server took 3-4 times its time in a quiet process)."""

    def prefetch(self, t: int, ahead: int = 3) -> None:
        """Warm the mesh cache in the background: for the next frames and the one before,
        the overview meshes of every component and the selected player's for the pose view;
        then the overview meshes of the frames within :attr:`PREFETCH_WINDOW` (more ahead
        while playing), outward from ``t``."""
        tr = self.tracks
        if tr is None:
            return
        T = self.timeline.n_frames
        sel = tr.index(self.selected) if self.selected in self.track_ids else None
        tasks = []
        for f in [(t + k) % T for k in range(1, ahead + 1)] + [(t - 1) % T]:
            if sel is not None and tr.label[f, sel] >= 0:
                tasks.append((f, int(tr.label[f, sel]), "pose"))
            tasks += [(f, int(lab), "overview") for lab in sorted({int(v) for v in tr.label[f] if v >= 0})]
        window = 2 * self.PREFETCH_WINDOW if self.timeline.playing else self.PREFETCH_WINDOW
        for k in range(ahead + 1, min(T, ahead + 1 + window)):
            for f in ((t + k) % T, (t - k + 1) % T):
                tasks += [(f, int(lab), "overview") for lab in sorted({int(v) for v in tr.label[f] if v >= 0})]
        self.shared.prefetch_meshes(tasks)

    # ------------------------------------------------------------------ panel content: matching

    def _track_matrices(self, track_id: int | None) -> tuple:
        """(track id, its stored matching matrices) for ``track_id`` or the selected
        player; the matrices are None when no track is selected or it is not matched."""
        tid = self.selected if track_id is None else track_id
        return tid, (None if tid is None else self.shared.track_matrices(tid))

    def psi(self, track_id: int | None = None) -> dict | None:
        """Psi of a matched track: ``kld`` (T, S), the state labels, clip bounds and paths."""
        tid, mats = self._track_matrices(track_id)
        if mats is None:
            return None
        m = self.matches
        lib = self.shared.library(m.library_params)
        return {"track_id": int(tid), "kld": mats["kld"], "state_labels": [lib.state_label(s) for s in range(lib.n_states)],
                "clip_labels": list(lib.clip_labels), "clip_start": np.asarray(lib.clip_start, int),
                "paths": mats["paths"], "observed": mats["observed"], "state_side": np.asarray(lib.state_side, int)}

    def emission_crop(self, track_id: int | None = None, t: int | None = None, half_window: int = 12,
                      margin: int = 6) -> dict | None:
        """A crop of the emission matrix around frame ``t`` with each method's Viterbi path (Figure 6).

        The crop spans ``t - half_window .. t + half_window`` frames and the states every
        method's path visits there, plus ``margin``; library scissor states inside it are
        listed by side.

        Returns
        -------
        dict
            ``t0``, ``t1`` (frames, inclusive), ``s0``, ``s1`` (states, inclusive),
            ``log_e`` (t1 - t0 + 1, s1 - s0 + 1) float32, ``emission_method``,
            ``paths`` {method: (t1 - t0 + 1,) states}, ``scissors``: list of ``(state,
            "left" | "right")``, ``state_labels`` of the crop's states.
        """
        from workbench.library.build import SIDE_LEFT, SIDE_RIGHT

        tid, mats = self._track_matrices(track_id)
        t = self.frame if t is None else int(t)
        if mats is None or not mats["emission"]:
            return None
        ekey = "action+pose" if "action+pose" in mats["emission"] else next(iter(mats["emission"]))
        if "+pose" not in self.method and "action" in mats["emission"] and self.method != "shape":
            ekey = "action"
        E = mats["emission"][ekey]
        T, S = E.shape
        t0, t1 = max(0, t - half_window), min(T - 1, t + half_window)
        visited = np.concatenate([p[t0:t1 + 1] for p in mats["paths"].values()])
        s0, s1 = max(0, int(visited.min()) - margin), min(S - 1, int(visited.max()) + margin)
        lib = self.shared.library(self.matches.library_params)
        side = np.asarray(lib.state_side)
        sc = [(int(s), "left" if side[s] == SIDE_LEFT else "right") for s in range(s0, s1 + 1)
              if side[s] in (SIDE_LEFT, SIDE_RIGHT)]
        return {"track_id": int(tid), "t": t, "t0": t0, "t1": t1, "s0": s0, "s1": s1,
                "log_e": E[t0:t1 + 1, s0:s1 + 1], "emission_method": ekey,
                "paths": {k: v[t0:t1 + 1] for k, v in mats["paths"].items()}, "scissors": sc,
                "state_labels": [lib.state_label(s) for s in range(s0, s1 + 1)],
                "clip_start": [int(c) for c in lib.clip_start if s0 <= c <= s1 + 1]}

    def emission_full(self, track_id: int | None = None) -> dict | None:
        """A matched track's whole emission matrix (the one :meth:`emission_crop` crops) with
        every method's path and the library's scissor states.

        Returns
        -------
        dict
            ``log_e`` (T, S) float32, ``emission_method``, ``paths`` {method: (T,) states},
            ``scissors``: list of ``(state, "left" | "right")`` over all S states,
            ``state_labels`` (S,).
        """
        from workbench.library.build import SIDE_LEFT, SIDE_RIGHT

        cr = self.emission_crop(track_id, 0)
        if cr is None:
            return None
        tid, mats = self._track_matrices(track_id)
        E = mats["emission"][cr["emission_method"]]
        lib = self.shared.library(self.matches.library_params)
        side = np.asarray(lib.state_side)
        sc = [(int(s), "left" if side[s] == SIDE_LEFT else "right") for s in range(E.shape[1])
              if side[s] in (SIDE_LEFT, SIDE_RIGHT)]
        return {"track_id": int(tid), "log_e": E, "emission_method": cr["emission_method"], "paths": mats["paths"],
                "scissors": sc, "state_labels": [lib.state_label(s) for s in range(E.shape[1])]}

    def keypose(self, track_id: int | None = None) -> dict | None:
        """lambda(t) (T,) and the detector hits (``frame``, ``side``, ``score``) of a matched track."""
        tid, mats = self._track_matrices(track_id)
        if mats is None:
            return None
        hits = [{"frame": int(h.get("frame", h.get("t", 0))), "side": str(h.get("side", "")),
                 "score": float(h.get("score", np.nan))} for h in mats["hits"]]
        return {"track_id": int(tid), "lambda": mats["lambda"], "hits": hits, "observed": mats["observed"]}

    def pose_items(self, track_id: int | None = None, t: int | None = None) -> dict | None:
        """The selected player's hull (the ``pose`` mesh level, a 4 cm step) and the matched library pose beside it.

        Both are moved to the origin, the pose :data:`POSE_OFFSET_M` ahead of the hull along
        the track's heading (seen from the side, it stands beside the hull); with the
        state's label.
        """
        tid = self.selected if track_id is None else track_id
        t = self.frame if t is None else int(t)
        tr = self.tracks
        if tid is None or tr is None or tid not in self.track_ids:
            return None
        p = tr.index(tid)
        lab = int(tr.label[t, p])
        c = tr.centroid[t, p].copy()
        out = {"track_id": int(tid), "t": t, "hull": None, "joints": None, "bones": self.skeleton_bones(),
               "label": "-", "yaw": 0.0, "observed": lab >= 0, "method": self.method}
        mats = self.shared.track_matrices(tid)
        yaw = float(mats["yaw"][t]) if mats is not None else 0.0
        out["yaw"] = yaw
        if lab >= 0:
            pts, faces = self.shared.mesh(t, lab, "pose")
            if len(faces):
                out["hull"] = (pts - np.array([c[0], c[1], 0.0], np.float32), faces)
        J = self.proxy(tid, t)
        if J is not None:
            st = self.matched_state(tid, t)
            ahead = np.array([np.cos(yaw), np.sin(yaw), 0.0])
            out["joints"] = J - [c[0], c[1], 0.0] + POSE_OFFSET_M * ahead
            out["label"] = self.state_label(st)
        return out

    # ------------------------------------------------------------------ annotation

    def annotate(self, label: str, track_id: int | None = None, t: int | None = None) -> None:
        """Label the current method's match of the selected player at the current frame (saved at once)."""
        if label not in LABELS:
            raise ValueError(f"label {label!r} is not one of {LABELS}")
        tid = self.selected if track_id is None else int(track_id)
        t = self.frame if t is None else int(t)
        if tid is None:
            self.status("select a player first", "warning")
            return
        self.shared.annotations.set(self.method, tid, t, label, author=self.author)
        self._seen = (self._seen[0], self.shared.annotations.revision(), self._seen[2])
        self.status(f"saved: track {tid}, frame {t}, {self.method}: {label}", "success")
        self._emit("annotations")

    def clear_annotation(self) -> None:
        if self.selected is None:
            return
        self.shared.annotations.clear(self.method, self.selected, self.frame, author=self.author)
        self.status(f"cleared: track {self.selected}, frame {self.frame}, {self.method}")
        self._emit("annotations")

    def current_label(self) -> str | None:
        if self.selected is None:
            return None
        return self.shared.annotations.get(self.method, self.selected, self.frame)

    def annotation_status(self) -> dict:
        """Progress of the pass: due frames labelled of all, for the current method."""
        ids = self.player_ids
        due = due_frames(self.timeline.n_frames, self.every)
        done = self.shared.annotations.labelled(self.method)
        n_done = sum((i, f) in done for i in ids for f in due)
        mine = sum((self.selected, f) in done for f in due) if self.selected is not None else 0
        auto = None
        j = self.shared.judge()
        if j and self.selected is not None:
            for r in (j.get("methods") or {}).get(self.method, []):
                if r.get("track_id") == self.selected and int(r.get("t", -1)) == self.frame:
                    auto = r.get("label")
                    break
        return {"method": self.method, "every": self.every, "due": len(due) * len(ids), "done": n_done,
                "selected_due": len(due), "selected_done": mine, "label": self.current_label(),
                "judge": auto, "is_due": self.frame % self.every == 0}

    def next_unannotated(self) -> tuple[int, int] | None:
        """Go to the next (player, due frame) without a label for the current method."""
        nxt = next_unannotated(self.shared.annotations.labelled(self.method), self.player_ids,
                               self.timeline.n_frames, self.selected, self.frame, self.every)
        if nxt is None:
            self.status(f"every {self.every}th frame of every player has a label for {self.method}", "success")
            return None
        tid, t = nxt
        self.timeline.pause()
        self.select(tid)
        self.timeline.set_frame(t)
        return nxt

    def table(self) -> dict:
        """Table 1 of the manual labels (current tracks only), methods in the paper's order."""
        return table_one(self.shared.annotations.rows(), self.methods, track_ids=self.player_ids)

    def agreement(self) -> dict:
        """Agreement of the manual labels with the automatic judge, per method ({} without a judge)."""
        return agreement(self.shared.annotations.rows(), self.shared.judge())

    # ------------------------------------------------------------------ track corrections

    def correct(self, kind: str, a: int | None = None, b: int | None = None, t: int | None = None) -> str:
        """Apply a correction (see :meth:`SharedSession.correct`); a defaults to the selected
        player and t to the current frame. Saved at once; re-matching starts in the background."""
        a = self.selected if a is None else int(a)
        if a is None:
            raise ValueError("select a track first")
        t = self.frame if t is None and kind in ("split", "swap") else t
        what = self.shared.correct(kind, a, b, t)
        self.poll()
        if kind == "split":
            self.select(a)
        self.status(what + self._job_note(), "success")
        return what

    def set_class(self, category: str | None, track_id: int | None = None) -> str:
        """The analyst's class of a track (default: the selected one): ``player``, ``ball``,
        ``clutter``, or None for the classifier's. Saved at once, undoable; a new player is
        re-matched in the background."""
        tid = self.selected if track_id is None else int(track_id)
        if tid is None:
            raise ValueError("select a track first")
        c = self.shared.set_class(tid, category)
        self.poll()
        self.status(c.description + self._job_note(), "success")
        return c.description

    def undo(self) -> str:
        what = self.shared.undo()
        self.poll()
        self.status(what + self._job_note(), "success")
        return what

    # ------------------------------------------------------------------ camera exclusions

    @property
    def exclusions(self) -> tuple[str, ...]:
        """The analyst's camera exclusions kept in the session (``CAMERA[:START[:STOP]]`` each,
        :mod:`~workbench.reconstruct.exclusions`): every later reconstruct leaves them out."""
        from workbench.reconstruct.exclusions import session_exclusions

        return session_exclusions(self.session)

    def exclude_camera(self, camera: int | str | None = None, start: int | None = None,
                       stop: int | None = None) -> str:
        """Leave a camera (default: the one shown) out of frames ``start`` to ``stop - 1`` (None:
        from the first, to the last) at every later reconstruct; saved in the session at once.

        The hull is not carved again here: the session's reconstruct stage is due
        (``workbench run SESSION`` carves it with the exclusion, and the cameras the check
        finds besides).

        Returns
        -------
        str
            The exclusion's spec, as kept.

        Raises
        ------
        DataError
            A frame past the session's end or ``start >= stop`` (nothing is saved).
        KeyError
            No such camera.
        """
        from workbench.reconstruct.exclusions import set_session_exclusions

        c = self.camera if camera is None else self.session.camera_index(camera)
        spec = self.session.camera_names[c]
        if stop is not None:
            spec += f":{'' if start is None else int(start)}:{int(stop)}"
        elif start is not None:
            spec += f":{int(start)}"
        specs = self.exclusions + (spec,)
        self.shared.edit(lambda s: set_session_exclusions(s, specs))
        self._emit("exclusions")
        self.status(f"{spec} left out of every later reconstruct: carve again with `workbench run "
                    f"{self.session.path}`", "success")
        return spec

    def include_camera(self, spec: str) -> str:
        """Take back a kept exclusion (its spec, as :attr:`exclusions` lists it); saved at once."""
        from workbench.reconstruct.exclusions import set_session_exclusions

        have = self.exclusions
        if spec not in have:
            raise KeyError(f"no exclusion {spec!r}; kept: {', '.join(have) or 'none'}")
        self.shared.edit(lambda s: set_session_exclusions(s, [e for e in have if e != spec]))
        self._emit("exclusions")
        self.status(f"{spec} is used again at the next reconstruct", "success")
        return spec

    @property
    def pending_ids(self) -> set[int]:
        """Tracks waiting for, or in, the background re-match."""
        j = self.shared.job.snapshot()
        if j["state"] != "running":
            return set()
        return {int(i) for i in j["pending"]} | ({int(j["current"])} if j["current"] is not None else set())

    def _job_note(self) -> str:
        j = self.shared.job.snapshot()
        return "; re-matching in the background" if j["state"] == "running" else ""

    @property
    def can_undo(self) -> str | None:
        """What :meth:`undo` would undo, or None."""
        return self.shared.corrections.can_undo()

    @property
    def undo_history(self) -> list[str]:
        """What successive :meth:`undo` calls would undo, newest first (the tracks document's
        log: it survives restarts, and includes corrections made from the command line)."""
        return self.shared.corrections.history()
