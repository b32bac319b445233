"""Two small browser components the dashboard needs and Panel does not have.

- :class:`KeyListener`: document-wide keys (arrows, space, 1 / 2 / 3 / 0, n) sent to
  Python, ignored while the analyst types in an input;
- :class:`FrameImage`: an image whose ``<img>`` carries ``data-frame`` once the frame's
  picture has loaded in the browser (what the latency measurement waits for), and that
  reports clicks (normalised x, y) to Python.

Both are :class:`panel.custom.JSComponent` with inline ES modules and no imports: nothing
is fetched from outside the server.
"""

from __future__ import annotations

import base64

import panel as pn
import param

__all__ = ["KeyListener", "FrameImage", "data_url"]

BOUND_KEYS = ["ArrowLeft", "ArrowRight", " ", "1", "2", "3", "0", "n"]


def data_url(data: bytes, mime: str = "image/jpeg") -> str:
    return f"data:{mime};base64," + base64.b64encode(data).decode("ascii")


class KeyListener(pn.custom.JSComponent):
    """Sends bound key presses anywhere on the page to Python (``on_key(callback)``).

    Arrow keys pressed (or held) while the previous step is still being drawn are not queued:
    they add up, and go as one step of several frames once Python has answered (an ``ack``
    message),
    so the display jumps to where the analyst is rather than replaying every frame.
    """

    keys = param.List(default=BOUND_KEYS)

    _esm = """
    export function render({ model, el }) {
      const handler = (e) => {
        if (e.ctrlKey || e.metaKey || e.altKey) return;
        const path = e.composedPath ? e.composedPath() : [e.target];
        for (const n of path) {
          const tag = (n && n.tagName) ? n.tagName.toUpperCase() : '';
          if (tag === 'INPUT' || tag === 'TEXTAREA' || tag === 'SELECT' || (n && n.isContentEditable)) return;
        }
        if (!model.keys.includes(e.key)) return;
        e.preventDefault();
        e.stopPropagation();
        const d = e.key === 'ArrowRight' ? 1 : (e.key === 'ArrowLeft' ? -1 : 0);
        if (d !== 0 && inflight) { pending += d; return; }
        send(e.key, 1);
      };
      let inflight = false, pending = 0, guard = null;
      const send = (key, n) => {
        inflight = key === 'ArrowRight' || key === 'ArrowLeft';
        clearTimeout(guard);
        if (inflight) guard = setTimeout(() => release(), 3000);   // no answer: do not hold keys forever
        model.send_msg({key: key, n: n, t: performance.now()});
      };
      const release = () => {
        inflight = false;
        if (pending !== 0) { const n = pending; pending = 0; send(n > 0 ? 'ArrowRight' : 'ArrowLeft', Math.abs(n)); }
      };
      model.on('msg:custom', (msg) => { if (msg && msg.ack) release(); });
      document.addEventListener('keydown', handler, true);
      model.on('remove', () => document.removeEventListener('keydown', handler, true));
      const mark = document.createElement('span');
      mark.className = 'wb-keys-ready';
      return mark;
    }
    """

    def __init__(self, **params):
        super().__init__(**params)
        self._callbacks = []

    def on_key(self, callback) -> None:
        """``callback(key, n)``: ``n`` > 1 for arrow presses that added up while a step was drawn."""
        self._callbacks.append(callback)

    def _handle_msg(self, msg):
        try:
            n = max(1, int(msg.get("n", 1)))
        except (TypeError, ValueError):
            n = 1
        try:
            for cb in self._callbacks:
                cb(str(msg.get("key", "")), n)
        finally:
            self._send_msg({"ack": True})      # after the step's panel updates: the next keys may go


class FrameImage(pn.custom.JSComponent):
    """An image for one frame: ``image = {"src": data URL, "frame": int, "alt": str}``.

    The ``<img>`` (class ``wb-image``, plus ``css_name``) gets ``data-frame`` when the picture
    of that frame has loaded. Clicks call ``on_click(callback)`` with (x, y) in 0..1 of the
    picture. With ``zoomable`` the wheel zooms (1 to 8 times) about the pointer, a drag pans
    and a double click resets, all in the browser; clicks still map to the picture.
    """

    image = param.Dict(default={})
    css_name = param.String(default="")
    clickable = param.Boolean(default=False)
    zoomable = param.Boolean(default=False, doc="wheel zooms about the pointer, drag pans, double-click resets")

    _esm = """
    export function render({ model, el }) {
      const box = document.createElement('div');
      box.style.overflow = 'hidden'; box.style.borderRadius = '3px'; box.style.position = 'relative';
      const img = document.createElement('img');
      img.className = 'wb-image ' + model.css_name;
      img.style.width = '100%';
      img.style.display = 'block';
      img.style.transformOrigin = '0 0';
      img.draggable = false;
      if (model.clickable) img.style.cursor = 'crosshair';
      box.appendChild(img);
      const show = () => {
        const d = model.image || {};
        if (!d.src) return;
        const f = String(d.frame);
        img.alt = d.alt || '';
        img.onload = () => { img.dataset.frame = f; };
        if (img.src === d.src && img.complete) { img.dataset.frame = f; } else { img.src = d.src; }
      };
      show();
      model.on('image', show);
      // zoom and pan in the browser: a CSS transform of the picture (clicks still map to it)
      const z = {s: 1, x: 0, y: 0};
      const apply = () => { img.style.transform = `translate(${z.x}px, ${z.y}px) scale(${z.s})`;
                            img.dataset.zoom = z.s.toFixed(2); };
      let drag = null;
      if (model.zoomable) {
        box.addEventListener('wheel', (e) => {
          e.preventDefault();
          const r = box.getBoundingClientRect(), px = e.clientX - r.left, py = e.clientY - r.top;
          const s1 = Math.max(1, Math.min(8, z.s * Math.exp(-0.0015 * e.deltaY)));
          z.x = px - (px - z.x) * s1 / z.s; z.y = py - (py - z.y) * s1 / z.s; z.s = s1;
          if (z.s === 1) { z.x = 0; z.y = 0; }
          apply(); }, {passive: false});
        box.addEventListener('pointerdown', (e) => { if (z.s > 1) drag = {x: e.clientX, y: e.clientY, moved: false}; });
        box.addEventListener('pointermove', (e) => { if (!drag) return;
          const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
          if (Math.abs(dx) + Math.abs(dy) > 2) drag.moved = true;
          drag.x = e.clientX; drag.y = e.clientY; z.x += dx; z.y += dy; apply(); });
        box.addEventListener('pointerup', () => { setTimeout(() => { drag = null; }, 0); });
        box.addEventListener('dblclick', () => { z.s = 1; z.x = 0; z.y = 0; apply(); });
      }
      img.addEventListener('click', (e) => {
        if (!model.clickable || (drag && drag.moved)) return;
        const r = img.getBoundingClientRect();
        model.send_msg({x: (e.clientX - r.left) / r.width, y: (e.clientY - r.top) / r.height});
      });
      return box;
    }
    """

    def __init__(self, **params):
        super().__init__(**params)
        self._callbacks = []

    def on_click(self, callback) -> None:
        self._callbacks.append(callback)

    def _handle_msg(self, msg):
        for cb in self._callbacks:
            cb(float(msg.get("x", 0)), float(msg.get("y", 0)))

    def show(self, data: bytes, frame: int, alt: str = "", mime: str = "image/jpeg") -> None:
        self.image = {"src": data_url(data, mime), "frame": int(frame), "alt": alt}
