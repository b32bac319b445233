"""The review grid: per-player crops from the footage beside their matched poses (FiftyOne-style).

One cell per (player track, due frame) of the current method: the player cut out of a
camera's frame by the track's projected box, and the matched library pose drawn from the
side beside it, with the manual label and the automatic judge's verdict. The grid is
filtered by the manual label, the judge's verdict, and "disagreement" (both labelled,
differently) or "miss" (either says miss). A click on a cell opens that player-frame
(selects the track, seeks to the frame).

:func:`review_rows` and :func:`filter_rows` are plain Python over a
:class:`~workbench.dashboard.model.DashboardModel`; :func:`player_crop` and
:func:`pose_sketch` draw the thumbnails; :class:`ReviewView` is the panel (it draws only
while its tab is shown).
"""

from __future__ import annotations

import html

import numpy as np
import panel as pn
import param

from workbench.dashboard.events import subscribe
from workbench.dashboard.lru import LRU
from workbench.dashboard.scene import track_colour
from workbench.dashboard.widgets import data_url
from workbench.session.annotations import LABELS, due_frames

__all__ = ["review_rows", "filter_rows", "player_box", "player_crop", "pose_sketch", "ReviewGrid", "ReviewView",
           "LABEL_FILTERS", "SHOW_FILTERS", "CELL"]

LABEL_FILTERS = ("any", "unlabelled", *LABELS)
"""Choices of the manual-label and judge filters: ``any``, ``unlabelled`` (no label) or one label."""
SHOW_FILTERS = ("all", "disagreement", "miss")
"""``disagreement``: the analyst and the judge both labelled the cell, differently;
``miss``: either of them said ``miss``."""
CELL = (72, 120)
"""(width, height) of each thumbnail, pixels: the crop and the pose sketch side by side."""
PLAYER_HALF_WIDTH_M = 0.5
PLAYER_HEIGHT_M = 2.0
LEFT, RIGHT, MID = (31, 119, 180), (214, 39, 40), (40, 40, 40)
LABEL_COLOURS = {"exact": "#2e7d32", "near": "#1565c0", "mirror": "#b26a00", "miss": "#b00020", None: "#888"}


def review_rows(model, method: str | None = None) -> list[dict]:
    """Every (player track, due frame) of ``method`` (default: the model's) with its labels.

    Returns
    -------
    list of dict
        ``track_id``, ``t`` (frame), ``label`` (the analyst's, or None), ``judge`` (the
        automatic judge's, or None), ``disagree`` (both given, different), ``miss`` (either
        is ``miss``), ``observed`` (the track has a hull at ``t``); by frame, then track.
    """
    method = method or model.method
    tr = model.tracks
    if tr is None:
        return []
    labels = {(int(r["track_id"]), int(r["t"])): r["label"] for r in model.shared.annotations.rows(method)}
    judge = {}
    j = model.shared.judge() or {}
    for e in (j.get("methods") or {}).get(method, []):
        if e.get("track_id") is not None and e.get("label") in LABELS:
            judge[(int(e["track_id"]), int(e["t"]))] = e["label"]
    out = []
    for t in due_frames(model.timeline.n_frames, model.every):
        for tid in model.player_ids:
            p = tr.index(tid)
            lab, jud = labels.get((tid, t)), judge.get((tid, t))
            out.append({"track_id": tid, "t": int(t), "label": lab, "judge": jud,
                        "disagree": lab is not None and jud is not None and lab != jud,
                        "miss": "miss" in (lab, jud), "observed": bool(tr.label[t, p] >= 0)})
    return out


def filter_rows(rows: list[dict], label: str = "any", judge: str = "any", show: str = "all") -> list[dict]:
    """The rows a filter keeps.

    Parameters
    ----------
    label, judge : str
        One of :data:`LABEL_FILTERS`: the analyst's and the judge's label (``unlabelled``:
        none given).
    show : str
        One of :data:`SHOW_FILTERS`.

    Raises
    ------
    ValueError
        A choice that is not one of those.
    """
    for name, v, ok in (("label", label, LABEL_FILTERS), ("judge", judge, LABEL_FILTERS), ("show", show, SHOW_FILTERS)):
        if v not in ok:
            raise ValueError(f"review filter {name}={v!r} is not one of {', '.join(ok)}")

    def keep(r):
        for key, v in (("label", label), ("judge", judge)):
            if v == "unlabelled" and r[key] is not None:
                return False
            if v not in ("any", "unlabelled") and r[key] != v:
                return False
        return show == "all" or (show == "disagreement" and r["disagree"]) or (show == "miss" and r["miss"])

    return [r for r in rows if keep(r)]


def player_box(camera, position) -> tuple[np.ndarray, bool]:
    """The pixel box of a player standing at ``position`` in ``camera``.

    Parameters
    ----------
    camera : Camera
    position : array_like, shape (3,)
        The track's centroid, world metres (Z up; the box spans the ground to
        :data:`PLAYER_HEIGHT_M`, :data:`PLAYER_HALF_WIDTH_M` either side).

    Returns
    -------
    box : ndarray, shape (4,)
        ``x0, y0, x1, y1`` pixels (float; may reach outside the image).
    visible : bool
        All eight corners are in front of the camera and the box overlaps the image.
    """
    c = np.asarray(position, float)
    h = PLAYER_HALF_WIDTH_M
    corners = np.array([[c[0] + dx, c[1] + dy, z] for dx in (-h, h) for dy in (-h, h) for z in (0.0, PLAYER_HEIGHT_M)])
    uv, z = camera.project(corners)
    W, H = camera.size
    if not np.all(np.asarray(z) > 0) or not np.isfinite(uv).all():
        return np.zeros(4), False
    x0, y0 = uv.min(0)
    x1, y1 = uv.max(0)
    return np.array([x0, y0, x1, y1]), bool(x1 > 0 and y1 > 0 and x0 < W and y0 < H)


def _fit(img: np.ndarray, size) -> np.ndarray:
    """``img`` scaled into ``size`` (W, H), aspect kept, on a dark background."""
    import cv2

    W, H = size
    out = np.full((H, W, 3), 38, np.uint8)
    h, w = img.shape[:2]
    if h == 0 or w == 0:
        return out
    s = min(W / w, H / h)
    nw, nh = max(1, int(round(w * s))), max(1, int(round(h * s)))
    small = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_AREA)
    x, y = (W - nw) // 2, (H - nh) // 2
    out[y:y + nh, x:x + nw] = small
    return out


def player_crop(model, track_id: int, t: int, camera: int | None = None, size=CELL,
                frames: dict | None = None) -> tuple[np.ndarray, str]:
    """The player cut out of a camera's frame by its projected box.

    The model's camera when the player is in its view and it has footage, else the camera
    with footage where the player's box is tallest. ``frames``: a dict {(t, camera): frame}
    the frames read are kept in (the players of one frame share one read).

    Returns
    -------
    image : ndarray of uint8, shape (size[1], size[0], 3)
        The crop, scaled into ``size`` (aspect kept); a dark square with "not in view" when
        no camera with footage sees the player.
    camera : str
        The camera's name ("" when none).
    """
    import cv2

    from workbench.dashboard.render import placeholder

    s = model.session
    tr = model.tracks
    pos = tr.centroid[int(t), tr.index(int(track_id))]
    if not np.isfinite(pos).all():
        return placeholder(size, "no\nposition"), ""
    order = [model.camera if camera is None else int(camera)]
    order += [c for c in range(s.n_cameras) if c not in order]
    best = None
    for k, c in enumerate(order):
        if not s.has_footage(c):
            continue
        box, vis = player_box(s.camera(c, int(t)), pos)
        if not vis:
            continue
        tall = box[3] - box[1]
        if k == 0:                       # the camera shown: when the player is in it, that one
            best = (c, box)
            break
        if best is None or tall > best[1][3] - best[1][1]:
            best = (c, box)
    if best is None:
        return placeholder(size, "not in\nview"), ""
    c, box = best
    frame = None if frames is None else frames.get((int(t), c))
    if frame is None:
        with model.shared.frames_lock:
            frame = s.frame(int(t), c)
        if frames is not None:
            frames[(int(t), c)] = frame
    H, W = frame.shape[:2]
    x0, y0, x1, y1 = box
    pad = 0.08 * (y1 - y0)
    x0, y0 = int(max(0, np.floor(x0 - pad))), int(max(0, np.floor(y0 - pad)))
    x1, y1 = int(min(W, np.ceil(x1 + pad))), int(min(H, np.ceil(y1 + pad)))
    if x1 <= x0 or y1 <= y0:
        return placeholder(size, "not in\nview"), ""
    img = _fit(frame[y0:y1, x0:x1], size)
    cv2.rectangle(img, (0, 0), (size[0] - 1, size[1] - 1), track_colour(int(track_id)), 2)
    return img, s.camera_names[c]


def pose_sketch(joints: np.ndarray | None, bones: np.ndarray, names, yaw: float, size=CELL) -> np.ndarray:
    """The matched pose drawn from its right side (a gait's scissor shows best): left limbs
    blue, right limbs red.

    Parameters
    ----------
    joints : ndarray, shape (J, 3) or None
        World joints (metres, Z up); None draws "no match".
    bones : ndarray of int, shape (K, 2)
        (joint, parent) pairs.
    names : sequence of str
        Joint names (``left_*`` / ``right_*`` give a bone's side).
    yaw : float
        The track's heading, radians.
    """
    import cv2

    from workbench.dashboard.render import placeholder

    if joints is None:
        return placeholder(size, "no\nmatch", bg=(238, 238, 235))
    W, H = size
    img = np.full((H, W, 3), 244, np.uint8)
    J = np.asarray(joints, float)
    ahead = np.array([np.cos(yaw), np.sin(yaw)])
    u = (J[:, :2] - J[:, :2].mean(0)) @ ahead          # along the heading: left to right on the picture
    v = J[:, 2]
    span = max(float(np.ptp(v)), float(np.ptp(u)) * H / W, 0.5)
    sc = 0.86 * H / span
    px = np.stack([W / 2 + sc * u, H - 0.07 * H - sc * (v - v.min())], 1)
    cv2.line(img, (0, int(H - 0.07 * H)), (W, int(H - 0.07 * H)), (150, 190, 140), 1)
    for j, p in np.asarray(bones, int).reshape(-1, 2):
        n = names[j] if j < len(names) else ""
        col = LEFT if n.startswith("left") else RIGHT if n.startswith("right") else MID
        cv2.line(img, tuple(np.rint(px[j]).astype(int)), tuple(np.rint(px[p]).astype(int)), col, 2, cv2.LINE_AA)
    return img


class ReviewGrid(pn.custom.JSComponent):
    """A grid of cells ``{"crop", "pose"}`` (data URLs) with a caption; a click reports the
    cell's ``track_id`` and ``t`` (:meth:`on_open`). Each cell is a ``div.wb-review-cell``
    with ``data-track`` and ``data-frame``."""

    cells = param.List(default=[])

    _esm = """
    export function render({ model, el }) {
      const grid = document.createElement('div');
      grid.className = 'wb-review-grid';
      grid.style.display = 'flex'; grid.style.flexWrap = 'wrap'; grid.style.gap = '4px';
      grid.style.maxHeight = '520px'; grid.style.overflowY = 'auto';
      const draw = () => {
        grid.replaceChildren();
        for (const c of model.cells) {
          const d = document.createElement('div');
          d.className = 'wb-review-cell'; d.dataset.track = String(c.track_id); d.dataset.frame = String(c.t);
          d.dataset.label = c.label || ''; d.dataset.judge = c.judge || '';
          d.style.cursor = 'pointer'; d.style.border = '1px solid ' + (c.disagree ? '#b00020' : '#ddd');
          d.style.borderRadius = '3px'; d.style.padding = '2px'; d.style.background = c.selected ? '#fff3d6' : '#fff';
          d.title = c.title;
          const row = document.createElement('div'); row.style.display = 'flex';
          for (const src of [c.crop, c.pose]) { const i = document.createElement('img'); i.src = src;
            i.style.display = 'block'; i.draggable = false; row.appendChild(i); }
          const cap = document.createElement('div');
          cap.style.fontSize = '10px'; cap.style.lineHeight = '12px'; cap.style.whiteSpace = 'nowrap';
          cap.innerHTML = c.caption;
          d.appendChild(row); d.appendChild(cap);
          d.addEventListener('click', () => model.send_msg({track_id: c.track_id, t: c.t}));
          grid.appendChild(d);
        }
      };
      draw();
      model.on('cells', draw);
      return grid;
    }
    """

    def __init__(self, **params):
        super().__init__(**params)
        self._callbacks = []

    def on_open(self, callback) -> None:
        """``callback(track_id, t)`` when the analyst clicks a cell."""
        self._callbacks.append(callback)

    def _handle_msg(self, msg):
        try:
            tid, t = int(msg["track_id"]), int(msg["t"])
        except (KeyError, TypeError, ValueError):
            return
        for cb in self._callbacks:
            cb(tid, t)


class ReviewView:
    """The review grid with its filters, beside Table 1 (a tab of the side column).

    Redrawn for a new filter, method, selection, labels or data, but only while shown
    (:attr:`active`): a hidden grid costs nothing. At most :attr:`MAX_CELLS` cells.
    """

    MAX_CELLS = 60

    def __init__(self, model, width: int = 390):
        self.model = model
        self.width = width
        self.label = pn.widgets.Select(label="label", options=list(LABEL_FILTERS), value="any", width=110,
                                       css_classes=["wb-review-label"])
        self.judge = pn.widgets.Select(label="judge", options=list(LABEL_FILTERS), value="any", width=110,
                                       css_classes=["wb-review-judge"])
        self.show = pn.widgets.Select(label="show", options=list(SHOW_FILTERS), value="all", width=120,
                                      css_classes=["wb-review-show"])
        self.grid = ReviewGrid(css_classes=["wb-review"], width=width)
        self.cap = pn.pane.HTML("", width=width, css_classes=["wb-review-caption"])
        self.active = False
        self._stale = True
        self._thumbs = LRU(512)          # (tracks version, method, track, t, camera) -> (crop URL, pose URL, camera)
        for w in (self.label, self.judge, self.show):
            w.param.watch(lambda e: self.update(), "value")
        self.grid.on_open(self._open)
        subscribe(model, ("method", "data", "annotations", "selected", "camera"), "review grid", self.update,
                  model.status)
        self.panel = pn.Column(pn.Row(self.label, self.judge, self.show), self.cap, self.grid, width=width + 10)

    def set_active(self, active: bool) -> None:
        """The grid's tab was shown (draw if anything changed meanwhile) or hidden."""
        self.active = bool(active)
        if self.active and self._stale:
            self.update()

    def _open(self, track_id: int, t: int) -> None:
        m = self.model
        if track_id not in m.track_ids:
            m.status(f"track {track_id} no longer exists", "warning")
            return
        m.timeline.pause()
        m.select(track_id)
        m.timeline.set_frame(t)

    def _thumb(self, tid: int, t: int, frames: dict | None = None) -> tuple[str, str, str]:
        from workbench.dashboard.render import encode_jpeg, encode_png

        m = self.model
        key = (m.shared.session.version("tracks"), m.method, tid, t, m.camera)

        def make():
            crop, cam = player_crop(m, tid, t, size=CELL, frames=frames)
            names = []
            if m.matches is not None:
                names = list(m.shared.poses(m.matches.library_params).skeleton.names)
            mats = m.shared.track_matrices(tid)
            yaw = float(mats["yaw"][t]) if mats is not None else 0.0
            sketch = pose_sketch(m.proxy(tid, t), m.skeleton_bones(), names, yaw, size=CELL)
            return data_url(encode_jpeg(crop, 80)), data_url(encode_png(sketch), "image/png"), cam

        return self._thumbs.get_or_compute(key, make)

    def update(self) -> None:
        """Refill the grid from the filters (only while shown)."""
        if not self.active:
            self._stale = True
            return
        self._stale = False
        m = self.model
        rows = review_rows(m)
        kept = filter_rows(rows, self.label.value, self.judge.value, self.show.value)
        cells = []
        frames: dict = {}                # the full frames read for this refill: one read per frame and camera
        for r in kept[:self.MAX_CELLS]:
            crop, pose, cam = self._thumb(r["track_id"], r["t"], frames)
            lab, jud = r["label"], r["judge"]
            cap = (f"<b>{r['track_id']}</b>@{r['t']} "
                   f"<span style='color:{LABEL_COLOURS.get(lab, '#888')}'>{lab or '-'}</span>"
                   f"/<span style='color:{LABEL_COLOURS.get(jud, '#888')}'>{jud or '-'}</span>")
            cells.append({"track_id": r["track_id"], "t": r["t"], "crop": crop, "pose": pose, "label": lab,
                          "judge": jud, "disagree": r["disagree"], "selected": r["track_id"] == m.selected,
                          "caption": cap, "title": (f"track {r['track_id']}, frame {r['t']} ({cam or 'no camera'}): "
                                                    f"analyst {lab or '-'}, judge {jud or '-'}; click to open")})
        self.grid.cells = cells
        more = f", the first {self.MAX_CELLS} shown" if len(kept) > self.MAX_CELLS else ""
        self.cap.object = (f"<div style='font-size:11px;color:#444'>{len(kept)} of {len(rows)} player-frames "
                           f"({html.escape(m.method)}, every {m.every}th frame){more} · crop | matched pose · "
                           "label/judge · click to open</div>")
