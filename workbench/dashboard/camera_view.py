"""The camera view: one camera's frame with its matte, the track labels and the projected proxies."""

from __future__ import annotations

import numpy as np
import panel as pn

from workbench.dashboard.events import Gate, subscribe
from workbench.dashboard.feed import Feed, PreSent
from workbench.dashboard.render import compose_camera_image, encode_jpeg
from workbench.dashboard.timeline_view import caption
from workbench.dashboard.widgets import FrameImage

__all__ = ["CameraView"]


class CameraView(PreSent):
    """One camera's frame with the matte, labels and proxies; redrawn on a frame step, a new
    selection, camera or method, and new data."""

    def __init__(self, model, width: int = 640):
        self.model = model
        self.width = width
        s = model.session
        opts = {f"{n} ({c.kind})": i for i, (n, c) in enumerate(zip(s.camera_names, s.cameras))}
        self.select = pn.widgets.Select(label="camera", options=opts, value=model.camera, width=170)
        self.show_matte = pn.widgets.Checkbox(label="matte", value=True, width=70)
        self.show_labels = pn.widgets.Checkbox(label="labels", value=True, width=70)
        self.show_proxies = pn.widgets.Checkbox(label="proxies", value=True, width=80)
        self.image = FrameImage(css_name="wb-camera", clickable=True, zoomable=True, width=width,
                                height=int(round(width * (s.cameras[0].size[1] / s.cameras[0].size[0]))))
        self.cap = pn.pane.HTML("", width=width)
        self.select.param.watch(lambda e: model.set_camera(e.new), "value")
        for w in (self.show_matte, self.show_labels, self.show_proxies):
            w.param.watch(lambda e: self.changed(), "value")
        self.image.on_click(self._click)
        self.image.on_missing(self._missing)
        self.feed = Feed()
        self._last = None
        self._gate = Gate(model.timeline)          # the caption: not while playing
        subscribe(model.timeline, "frame", "camera view", self.update, model.status)
        subscribe(model.timeline, "playing", "camera view", self.update, model.status)
        subscribe(model, ("selected", "camera", "method", "data"), "camera view", self.changed, model.status)
        self.panel = pn.Column(
            pn.Row(pn.pane.HTML("<b>Camera view</b>", width=100), self.select, self.show_matte, self.show_labels,
                   self.show_proxies),
            self.image, self.cap, width=width + 10)

    def changed(self) -> None:
        """What the pictures show changed (selection, camera, method, data, a switch): the
        browser's pre-sent pictures are stale; redraw."""
        self.feed.reset()
        self.update()

    def make(self, t: int) -> tuple[tuple[bytes, str], dict]:
        """Frame ``t``'s picture, (JPEG bytes, alt text), and what its caption needs (the
        overlay, the note). Reads the model only: the pre-sending thread calls it."""
        m = self.model
        # the picture under the overlay (the frame scaled, the matte tinted) comes from the
        # shared cache, made ahead in the background for the next frames
        ov = m.camera_overlay(t, proxies=self.show_proxies.value, pixels=False)
        base, note = m.shared.camera_base(t, m.camera, self.width, self.show_matte.value)
        img = compose_camera_image(ov, self.width, matte=self.show_matte.value, labels=self.show_labels.value,
                                   proxies=self.show_proxies.value, base=base.copy())
        return (encode_jpeg(img, 85), f"{ov['camera']} frame {t}"), {"overlay": ov, "note": note}

    def deliver(self, t: int, gen: int, made) -> None:
        """Pre-send frame ``t``'s picture (``made`` by :meth:`make` under ``gen``) to the browser's buffer."""
        if gen != self.feed.gen or t in self.feed.sent:
            return
        (jpeg, alt), info = made
        self.feed.info[t] = info
        self.image.send_frames(gen, {t: (jpeg, alt)})
        self.feed.sent.add(t)

    def update(self) -> None:
        m = self.model
        t = m.frame
        if t in self.feed.sent and t in self.feed.info:
            if not m.timeline.playing:                     # (while playing the page shows its own)
                self.image.cue(t, self.feed.gen)           # the browser has this picture
        else:
            (jpeg, alt), self.feed.info[t] = self.make(t)
            self.image.show(jpeg, t, alt=alt, gen=self.feed.gen)
            self.feed.sent.add(t)
        info = self.feed.info[t]
        ov, note = info["overlay"], info["note"]
        self._last = ov
        if note and note != "no footage":
            m.status(note, "warning")
        m.shared.prefetch_camera(t, m.camera, self.width, self.show_matte.value,
                                 ahead=12 if m.timeline.playing else 4)
        if not self._gate():
            return
        n_vis = sum(1 for lab in ov["labels"] if lab["visible"])
        sel = "" if m.selected is None else f" · selected <b>track {m.selected}</b>"
        what = "frame" if not note else note
        self.cap.object = caption(
            f"{ov['camera']} ({ov['kind']}) · frame {t} · {what}, matte in magenta, {n_vis} tracks in view, "
            f"{len(ov['skeletons'])} proxies ({m.method}){sel} · click a player to select, wheel to zoom", t,
            "wb-camera-caption")
        if self.select.value != m.camera:
            self.select.value = m.camera

    def _click(self, x: float, y: float) -> None:
        ov = self._last
        if ov is None:
            return
        W, H = ov["size"]
        px = np.array([x * W, y * H])
        best, dist = None, 1e9
        for lab in ov["labels"]:
            if not lab["visible"]:
                continue
            # distance to the segment from the label (above the head) to the feet
            a, b = np.asarray(lab["uv"]), np.asarray(lab["foot"])
            ab = b - a
            u = np.clip(np.dot(px - a, ab) / max(np.dot(ab, ab), 1e-9), 0, 1)
            d = float(np.linalg.norm(px - (a + u * ab)))
            if d < dist:
                best, dist = lab["id"], d
        if best is not None and dist < 0.06 * W:
            self.model.select(best)
