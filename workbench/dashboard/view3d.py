"""The 3-D view (hulls, proxies, pitch and camera frusta of the frame) and the matched pose
beside the hull: both client-side WebGL (:class:`~workbench.dashboard.webgl.GLView`), orbited,
panned and zoomed in the browser, their actors re-filled in place on a frame step."""

from __future__ import annotations

import numpy as np
import panel as pn

from workbench.dashboard.events import Gate, subscribe
from workbench.dashboard.feed import Feed, PreSent
from workbench.dashboard.scene import SELECTED
from workbench.dashboard.timeline_view import caption
from workbench.dashboard.webgl import (
    GLView,
    bone_prisms,
    camera_marker,
    fit_view,
    frustum_lines,
    lines_actor,
    mesh_actor,
    orbit_view,
)

__all__ = ["SceneView", "PoseView", "SCENE_SIZE", "POSE_SIZE", "scene_actors", "pose_actors", "LEFT", "RIGHT",
           "DIM"]

SCENE_SIZE = (440, 300)
POSE_SIZE = (270, 300)
LEFT, RIGHT = (31, 119, 180), (214, 39, 40)
"""Left and right limbs of the matched pose (the matching panels' scissor colours)."""
DIM = 0.25
"""Opacity of a track that is not a player (clutter, a steward): shown, but dimmed."""
PITCH = (150, 190, 140)
FRUSTUM = (90, 90, 110)
CAMERA = (60, 60, 80)


def _pale(colour, k: float = 0.45):
    return tuple(int(k * c + (1 - k) * 215) for c in colour)


def scene_actors(items: dict, kinds: dict | None = None, frusta=()) -> dict:
    """The actors of the 3-D view from :meth:`DashboardModel.scene_items`.

    Parameters
    ----------
    items : dict
        ``meshes`` and ``proxies`` of the frame.
    kinds : dict, optional
        Track id -> class (``"player"``, ``"ball"``, ``"clutter"``...): tracks that are not
        players are drawn at opacity :data:`DIM`, and pick nothing.
    frusta : iterable of (points, segments)
        Camera frusta (:func:`~workbench.dashboard.webgl.frustum_lines`): each drawn as
        lines from the camera to the part of the pitch it looks at, with a solid pyramid at
        the camera (:func:`~workbench.dashboard.webgl.camera_marker`).

    Returns
    -------
    dict
        ``hull:<id>``, ``proxy:<id>`` actors, and ``frusta`` (lines) and ``cameras`` (the
        pyramids) of every camera. The selected player's hull
        is in its colour, the others pale; the selected proxy is in :data:`SELECTED`.
    """
    kinds = kinds or {}
    out = {}
    for m in items["meshes"]:
        player = kinds.get(m["id"], "player") == "player"
        col = m["colour"] if m["selected"] else _pale(m["colour"])
        out[f"hull:{m['id']}"] = mesh_actor(m["points"], m["faces"], col, 1.0 if player else DIM,
                                            pick=m["id"] if player else None)
    for p in items["proxies"]:
        if kinds.get(p["id"], "player") != "player":
            continue
        pts, faces = bone_prisms(p["joints"], p["bones"], 0.035 if p["selected"] else 0.025)
        col = SELECTED if p["selected"] else p["colour"]
        out[f"proxy:{p['id']}"] = mesh_actor(pts, faces, col, 1.0, pick=p["id"])
    # every camera in one line actor and one mesh actor (a draw call each: software WebGL
    # pays for every call)
    lines, segs, marks, faces = [], [], [], []
    for P, S in frusta:
        segs.append(np.asarray(S) + sum(len(x) for x in lines))
        lines.append(np.asarray(P, float))
        M, F = camera_marker(P)
        faces.append(F + sum(len(x) for x in marks))
        marks.append(M)
    if lines:
        out["frusta"] = lines_actor(np.vstack(lines), np.vstack(segs), FRUSTUM, 0.35)
        out["cameras"] = mesh_actor(np.vstack(marks), np.vstack(faces), CAMERA, 1.0)
    return out


def pose_actors(items: dict | None, parents_names=None) -> dict:
    """The actors of the pose view from :meth:`DashboardModel.pose_items`: the hull in grey
    and the matched pose beside it, left limbs :data:`LEFT`, right limbs :data:`RIGHT`.

    Parameters
    ----------
    parents_names : sequence of str, optional
        The skeleton's joint names (``left_*`` / ``right_*`` give a bone's side).
    """
    if items is None:
        return {}
    out = {}
    if items["hull"] is not None:
        pts, faces = items["hull"]
        out["hull"] = mesh_actor(pts, faces, (175, 180, 190), 1.0, pick=None)
    if items["joints"] is not None:
        names = list(parents_names or [])
        B = np.asarray(items["bones"], int).reshape(-1, 2)
        side = np.array([("left" if names[j].startswith("left") else "right" if names[j].startswith("right")
                          else "mid") if j < len(names) else "mid" for j in B[:, 0]])
        for s, col in (("left", LEFT), ("right", RIGHT), ("mid", (40, 40, 40))):
            sel = B[side == s]
            if len(sel):
                pts, faces = bone_prisms(items["joints"], sel, 0.03)
                out[f"pose:{s}"] = mesh_actor(pts, faces, col, 1.0)
    ground = np.array([[-1.5, -1.5, 0], [2.5, -1.5, 0], [2.5, 1.5, 0], [-1.5, 1.5, 0]], np.float32)
    out["ground"] = mesh_actor(ground, [[0, 1, 2], [0, 2, 3]], PITCH, 1.0, lit=False)
    return out


def pitch_actor(positions: np.ndarray | None, margin: float = 3.0) -> dict:
    """The ground under every track position of the sequence (a flat rectangle at z = 0)."""
    P = np.zeros((1, 3)) if positions is None else np.asarray(positions, float).reshape(-1, 3)
    P = P[np.isfinite(P).all(1)]
    if len(P) == 0:
        P = np.zeros((1, 3))
    (x0, y0), (x1, y1) = P.min(0)[:2] - margin, P.max(0)[:2] + margin
    quad = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], np.float32)
    return mesh_actor(quad, [[0, 1, 2], [0, 2, 3]], PITCH, 1.0, lit=False)


def deliver_actors(view, t: int, gen: int, made) -> None:
    """Send frame ``t``'s actors, made under ``gen``, to ``view``'s browser buffer (unless
    stale or there already) and keep its caption's ``info``."""
    if gen != view.feed.gen or t in view.feed.sent:
        return
    actors, info = made
    view.feed.info[t] = info
    view.view.send_frames(gen, {t: actors})
    view.feed.sent.add(t)


class GLPreSent(PreSent):
    """A WebGL view (``self.view``, a :class:`GLView`) whose frames' actors are pre-sent:
    the 3-D scene and the pose view. The subclass has ``make(t) -> (actors, info)``."""

    def deliver(self, t: int, gen: int, made) -> None:
        """Pre-send frame ``t``'s actors (``made`` by :meth:`make` under ``gen``) to the browser's buffer."""
        deliver_actors(self, t, gen, made)

    def _cue_or_show(self, t: int):
        """Frame ``t`` on screen: cued when the browser holds its actors (not while playing: the
        page shows its own then), else made and sent now. Returns its ``info``."""
        if t in self.feed.sent and t in self.feed.info:
            if not self.model.timeline.playing:
                self.view.cue(t, self.feed.gen)
        else:
            actors, self.feed.info[t] = self.make(t)
            self.view.show(actors, t, gen=self.feed.gen)
            self.feed.sent.add(t)
        return self.feed.info[t]


class SceneView(GLPreSent):
    """The frame's hulls (coarse or fine), proxies, pitch and frusta; actors re-sent on a
    frame step, a new selection or method, new data. A click on a hull or proxy selects it."""

    def __init__(self, model, size=SCENE_SIZE):
        self.model = model
        self.size = size
        # the row's widths and margins (5 px a side) add up to less than the view's width:
        # a wider row wraps, and the pose view's column beside it then covers the last button
        self.follow = pn.widgets.Checkbox(label="follow", value=False, width=64, css_classes=["wb-3d-follow"])
        self.level = pn.widgets.RadioButtonGroup(options=["coarse", "fine"], value="coarse", width=100,
                                                 css_classes=["wb-3d-level"], color="light")
        self.frusta = pn.widgets.Checkbox(label="cameras", value=True, width=72)
        self.reset = pn.widgets.Button(label="players", width=64, css_classes=["wb-3d-reset"],
                                       description="the view over every track (the default)")
        self.fit = pn.widgets.Button(label="fit all", width=60, css_classes=["wb-3d-fit"],
                                     description="the view over every track and every camera's frustum")
        self.view = GLView(css_name="wb-3d", width=size[0], height=size[1])
        self.cap = pn.pane.HTML("", width=size[0])
        self._token = 0
        self._bounds = None
        self.follow.param.watch(lambda e: (self._aim(), self.update()), "value")
        self.level.param.watch(lambda e: self.changed(), "value")
        self.frusta.param.watch(lambda e: self.changed(), "value")
        self.reset.on_click(lambda e: self._aim(force=True))
        self.fit.on_click(lambda e: self.fit_all())
        self.view.on_pick(self._pick)
        self.view.on_missing(self._missing)
        self.feed = Feed()
        self._gate = Gate(model.timeline)          # the caption: not while playing
        subscribe(model.timeline, "frame", "3-D view", self.update, model.status)
        subscribe(model.timeline, "playing", "3-D view", self.update, model.status)
        subscribe(model, ("selected", "method"), "3-D view", self.changed, model.status)
        subscribe(model, "data", "3-D view", self._new_data, model.status)
        self.panel = pn.Column(
            pn.pane.HTML("<b>3-D: hulls, proxies, cameras</b>", width=size[0]),
            pn.Row(self.level, self.frusta, self.follow, self.reset, self.fit, width=size[0]),
            self.view, self.cap, width=size[0] + 10)

    def _pick(self, track_id: int) -> None:
        if track_id in self.model.track_ids:
            self.model.select(track_id)

    def _new_data(self) -> None:
        tr = self.model.tracks
        pos = None if tr is None else tr.centroid
        self.view.static = {"pitch": pitch_actor(pos)}
        if self._bounds is None:
            self._aim(force=True)
        self.changed()

    def _aim(self, force: bool = False) -> None:
        """Point the orbit: at the selected player when following, else over every track."""
        m = self.model
        tr = m.tracks
        self._token += 1
        follow = self.follow.value and m.selected is not None and tr is not None
        if follow:
            c = tr.centroid[m.frame, tr.index(m.selected)]
            if np.isfinite(c).all():
                self.view.view = orbit_view((c[0], c[1], 0.9), -65, 25, 9.0, token=self._token, keep_orbit=not force)
                return
        P = np.zeros((1, 3)) if tr is None else tr.centroid.reshape(-1, 3)
        P = P[np.isfinite(P).all(1)]
        if len(P) == 0:
            P = np.zeros((1, 3))
        lo, hi = P.min(0), P.max(0)
        c = 0.5 * (lo + hi)
        r = max(2.5, 0.5 * float(np.linalg.norm((hi - lo)[:2])) + 1.5)
        self._bounds = (lo, hi)
        self.view.view = orbit_view((c[0], c[1], 0.9), -65, 35, r / np.tan(np.deg2rad(15)) * 0.8, token=self._token)

    def fit_all(self) -> dict:
        """Point the orbit over every track and every camera's frustum (the cameras stand
        outside the default view, which is over the players); returns the orbit."""
        m = self.model
        tr = m.tracks
        pts = [np.zeros((0, 3))] if tr is None else [tr.centroid.reshape(-1, 3)]
        for c in range(m.session.n_cameras):
            try:
                pts.append(frustum_lines(m.session.camera(c, m.frame))[0])
            except Exception:             # a camera without a calibration at this frame
                continue
        self._token += 1
        v = fit_view(np.vstack(pts), -65, 35, 30.0, aspect=self.size[0] / self.size[1], token=self._token)
        self.view.view = v
        return v

    def changed(self) -> None:
        """What the actors show changed (selection, method, data, level, frusta): the
        browser's pre-sent actors are stale; redraw."""
        self.feed.reset()
        self.update()

    def make(self, t: int) -> tuple[dict, tuple]:
        """Frame ``t``'s actors and its caption's figures. Reads the model only: the
        pre-sending thread calls it."""
        m = self.model
        items = m.scene_items(t, level="detail" if self.level.value == "fine" else "overview")
        tr = m.tracks
        kinds = {} if tr is None else {int(i): m.kind_of(int(i)) for i in tr.ids}
        frusta = []
        if self.frusta.value:
            s = m.session
            for c in range(s.n_cameras):
                try:
                    frusta.append(frustum_lines(s.camera(c, t)))
                except Exception:         # a camera without a calibration at this frame: no frustum
                    continue
        dim = sum(1 for k in kinds.values() if k != "player")
        return scene_actors(items, kinds, frusta), (len(items["meshes"]), len(items["proxies"]), dim)

    def update(self) -> None:
        m = self.model
        t = m.frame
        if self.follow.value:
            self._aim()
        n_mesh, n_proxy, dim = self._cue_or_show(t)
        if not self._gate():
            return
        self.cap.object = caption(
            f"frame {t} · {n_mesh} hulls ({self.level.value}), {n_proxy} proxies"
            + (f", {dim} non-player tracks dimmed" if dim else "")
            + " · drag: orbit, right-drag: pan, wheel: zoom, click: select", t, "wb-3d-caption")


class PoseView(GLPreSent):
    """The selected player's hull beside its matched pose, orbitable; re-sent like :class:`SceneView`."""

    def __init__(self, model, size=POSE_SIZE):
        self.model = model
        self.size = size
        self.view = GLView(css_name="wb-pose", width=size[0], height=size[1])
        self.cap = pn.pane.HTML("", width=size[0])
        self._token = 0
        self._yaw = None
        self.panel = pn.Column(pn.pane.HTML("<b>Hull | matched pose</b> <span style='font-size:11px'>"
                                            f"<span style='color:rgb{LEFT}'>left</span> / "
                                            f"<span style='color:rgb{RIGHT}'>right</span> limbs</span>"),
                               pn.Spacer(height=31), self.view, self.cap, width=size[0] + 10)
        self.view.on_missing(self._missing)
        self.feed = Feed()
        self._gate = Gate(model.timeline)          # the caption: not while playing
        subscribe(model.timeline, "frame", "pose view", self.update, model.status)
        subscribe(model.timeline, "playing", "pose view", self.update, model.status)
        subscribe(model, ("selected", "method", "data"), "pose view", self.changed, model.status)

    def changed(self) -> None:
        """A new player, method or data: the browser's pre-sent actors are stale; redraw."""
        self.feed.reset()
        self.update()

    def make(self, t: int) -> tuple[dict, tuple]:
        """Frame ``t``'s actors, and its caption with the player's heading. Reads the model
        only: the pre-sending thread calls it."""
        m = self.model
        items = m.pose_items(None, t)
        names = None
        if m.matches is not None:
            names = m.shared.poses(m.matches.library_params).skeleton.names
        if items is None:
            info = (None, f"frame {t} · no player selected")
        else:
            hull = "hull" if items["hull"] is not None else "no hull this frame"
            info = ((items["track_id"], items["yaw"]),
                    f"track {items['track_id']} · frame {t} · {hull} | {items['label']} ({items['method']})")
        return pose_actors(items, names), info

    def update(self) -> None:
        m = self.model
        t = m.frame
        player, text = self._cue_or_show(t)
        if player is not None and (self._yaw is None or self._yaw[0] != player[0]):
            # a new player: look from its right side (a gait's scissor shows best); then keep the analyst's orbit
            self._token += 1
            self._yaw = player
            yaw = player[1]
            self.view.view = orbit_view((0.55 * np.cos(yaw), 0.55 * np.sin(yaw), 0.9),
                                        np.rad2deg(yaw) - 90, 8, 5.2, token=self._token)
        if self._gate():
            self.cap.object = caption(text, t, "wb-pose-caption")
