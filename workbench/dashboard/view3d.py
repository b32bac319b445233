"""The 3-D view (hulls, proxies, pitch and camera frusta of the frame) and the matched pose
beside the hull: both client-side WebGL (:class:`~workbench.dashboard.webgl.GLView`), orbited,
panned and zoomed in the browser, their actors re-filled in place on a frame step."""

from __future__ import annotations

import numpy as np
import panel as pn

from workbench.dashboard.events import subscribe
from workbench.dashboard.scene import SELECTED
from workbench.dashboard.timeline_view import caption
from workbench.dashboard.webgl import GLView, bone_prisms, frustum_lines, lines_actor, mesh_actor, orbit_view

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
        Camera frusta (:func:`~workbench.dashboard.webgl.frustum_lines`).

    Returns
    -------
    dict
        ``hull:<id>``, ``proxy:<id>``, ``frustum:<k>`` actors. The selected player's hull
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
    for k, (P, S) in enumerate(frusta):
        out[f"frustum:{k}"] = lines_actor(P, S, FRUSTUM, 0.8)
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


class SceneView:
    """The frame's hulls (coarse or fine), proxies, pitch and frusta; actors re-sent on a
    frame step, a new selection or method, new data. A click on a hull or proxy selects it."""

    def __init__(self, model, size=SCENE_SIZE):
        self.model = model
        self.size = size
        self.follow = pn.widgets.Checkbox(name="follow selected", value=False, width=120)
        self.level = pn.widgets.RadioButtonGroup(options=["coarse", "fine"], value="coarse", width=110,
                                                 css_classes=["wb-3d-level"], button_type="light")
        self.frusta = pn.widgets.Checkbox(name="cameras", value=True, width=75)
        self.reset = pn.widgets.Button(name="reset view", width=80, css_classes=["wb-3d-reset"])
        self.view = GLView(css_name="wb-3d", width=size[0], height=size[1])
        self.cap = pn.pane.HTML("", width=size[0])
        self._token = 0
        self._bounds = None
        self.follow.param.watch(lambda e: (self._aim(), self.update()), "value")
        self.level.param.watch(lambda e: self.update(), "value")
        self.frusta.param.watch(lambda e: self.update(), "value")
        self.reset.on_click(lambda e: self._aim(force=True))
        self.view.on_pick(self._pick)
        subscribe(model.timeline, "frame", "3-D view", self.update, model.status)
        subscribe(model, ("selected", "method"), "3-D view", self.update, model.status)
        subscribe(model, "data", "3-D view", self._new_data, model.status)
        self.panel = pn.Column(
            pn.pane.HTML("<b>3-D: hulls, proxies, cameras</b>", width=size[0]),
            pn.Row(self.level, self.frusta, self.follow, self.reset, width=size[0]),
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
        self.update()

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

    def update(self) -> None:
        m = self.model
        t = m.frame
        items = m.scene_items(t, level="detail" if self.level.value == "fine" else "overview")
        tr = m.tracks
        kinds = {} if tr is None else {int(i): m.kind_of(int(i)) for i in tr.ids}
        frusta = []
        if self.frusta.value:
            s = m.session
            for c in range(s.n_cameras):
                try:
                    frusta.append(frustum_lines(s.camera(c, t), depth=2.5))
                except Exception:         # a camera without a calibration at this frame: no frustum
                    continue
        if self.follow.value:
            self._aim()
        self.view.show(scene_actors(items, kinds, frusta), t)
        dim = sum(1 for k in kinds.values() if k != "player")
        self.cap.object = caption(
            f"frame {t} · {len(items['meshes'])} hulls ({self.level.value}), {len(items['proxies'])} proxies"
            + (f", {dim} non-player tracks dimmed" if dim else "")
            + " · drag: orbit, right-drag: pan, wheel: zoom, click: select", t, "wb-3d-caption")


class PoseView:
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
        subscribe(model.timeline, "frame", "pose view", self.update, model.status)
        subscribe(model, ("selected", "method", "data"), "pose view", self.update, model.status)

    def update(self) -> None:
        m = self.model
        t = m.frame
        items = m.pose_items(None, t)
        names = None
        if m.matches is not None:
            names = m.shared.poses(m.matches.library_params).skeleton.names
        if items is not None and (self._yaw is None or self._yaw[0] != items["track_id"]):
            # a new player: look from its right side (a gait's scissor shows best); then keep the analyst's orbit
            self._token += 1
            self._yaw = (items["track_id"], items["yaw"])
            self.view.view = orbit_view((0.55 * np.cos(items["yaw"]), 0.55 * np.sin(items["yaw"]), 0.9),
                                        np.rad2deg(items["yaw"]) - 90, 8, 5.2, token=self._token)
        self.view.show(pose_actors(items, names), t)
        if items is None:
            text = f"frame {t} · no player selected"
        else:
            hull = "hull" if items["hull"] is not None else "no hull this frame"
            text = f"track {items['track_id']} · frame {t} · {hull} | {items['label']} ({items['method']})"
        self.cap.object = caption(text, t, "wb-pose-caption")
