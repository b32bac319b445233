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

__all__ = ["KeyListener", "FrameImage", "BokehCursor", "data_url", "HUB_JS", "BUFFER_CAP"]

BOUND_KEYS = ["ArrowLeft", "ArrowRight", " ", "1", "2", "3", "0", "n"]

HUB_JS = """
    const hub = (window.__wbHub = window.__wbHub || {
      target: null, at: 0, playing: false, subs: new Set(),
      // the frame the analyst asked for in this page (a key press), before the server answered:
      // every panel with that frame's content in its buffer shows it at once
      seek(f) { this.target = f; this.at = performance.now();
        for (const s of [...this.subs]) { try { s(f); } catch (e) { console.error(e); } } },
      // the server's answer for frame f is stale while the analyst has asked for another one
      // (and while the page plays: it shows only its own frames, the server's lag behind)
      stale(f) { return this.playing || (this.target !== null && f !== this.target && performance.now() - this.at < 3000); },
      // the server has answered every key: a panel that passed over its answers as stale
      // shows the last one (subscribers get null)
      done() { this.target = null; for (const s of [...this.subs]) { try { s(null); } catch (e) { console.error(e); } } }});
"""
"""The page's frame hub (JavaScript, shared by the components of one page): a key press
seeks every panel to the new frame from its buffer of pre-sent frames, before the server
answers; the server's answer for an older frame is then stale and not shown."""

BUFFER_CAP = 400
"""Frames of pre-sent content a panel keeps in the browser (beyond them, the farthest from
the current frame go first)."""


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
    frame = param.Integer(default=-1, doc="the timeline's frame (the server's)")
    lo = param.Integer(default=0, doc="first frame that stepping stays in (the loop's when on)")
    hi = param.Integer(default=0, doc="last frame that stepping stays in")
    loop = param.Boolean(default=False, doc="stepping wraps inside lo..hi")
    playing = param.Boolean(default=False, doc="the page plays (the timeline's play state)")
    rate = param.Number(default=25.0, doc="playback rate, frames per second")

    _esm = """
    export function render({ model, el }) {
      HUB
      // the frame a key press goes to, as Timeline.step computes it: panels with that
      // frame pre-sent show it at once (the hub), the server confirms
      let local = model.frame;
      const predict = (d) => {
        if (local < 0) return;
        const lo = model.lo, hi = model.hi;
        let t = local + d;
        if (model.loop && (local < lo || local > hi)) t = d >= 0 ? lo : hi;
        else if (model.loop) { const span = hi - lo + 1; t = lo + (((t - lo) % span) + span) % span; }
        t = Math.min(Math.max(t, lo), hi);
        if (t !== local) { local = t; hub.seek(t); }
      };
      model.on('frame', () => { if (!inflight && pending === 0 && !play) local = model.frame; });
      // playback in the page, by the clock at the session's rate, from the buffers: the
      // frame due is shown (the ones whose time passed while drawing are dropped, not
      // queued); the server hears where playback is four times a second (it pre-sends the
      // frames ahead) and where it ended
      let play = null, numbers = null;
      // the timeline's frame number, play state and play button, written by the page while
      // it plays (the server's rewrites would lay the page out again, a freeze of up to half a
      // second on a loaded box); the server rewrites them when playback stops
      const number = (f, state) => {
        if (!numbers || numbers.some(e => !e.isConnected)) {
          numbers = [];
          const walk = (root) => {
            numbers.push(...root.querySelectorAll('.wb-frame-number, .wb-play-state'));
            for (const e of root.querySelectorAll('*')) if (e.shadowRoot) {
              if (e.classList.contains('wb-play')) numbers.push(...e.shadowRoot.querySelectorAll('button'));
              walk(e.shadowRoot); } };
          walk(document);
        }
        for (const e of numbers) {
          if (e.classList.contains('wb-frame-number')) {
            if (f !== null) { e.textContent = 'frame ' + f; e.dataset.frame = String(f); } }
          else if (state !== undefined) {
            if (e.tagName === 'BUTTON') e.textContent = state === 'playing' ? 'pause' : 'play';
            else e.textContent = state; }
        }
      };
      const tick = () => {
        if (!play) return;
        const now = performance.now(), lo = model.lo, hi = model.hi;
        let due = play.f0 + Math.floor((now - play.t0) * model.rate / 1000), end = false;
        if (model.loop) { const span = hi - lo + 1; due = lo + (((due - lo) % span) + span) % span; }
        else if (due >= hi) { due = hi; end = true; }
        if (due !== local) { local = due; hub.seek(due); hub.target = null; number(due); }
        if (end) { stop(); model.send_msg({key: 'end', n: 1, at: due}); return; }
        if (now - play.sent > 250) { play.sent = now; model.send_msg({key: 'at', n: 1, at: due}); }
        requestAnimationFrame(tick);
      };
      // f: the frame to play from (the server's when it started playback)
      const start = (f) => { if (play) return; if (f === undefined) f = model.frame;
        play = {t0: performance.now(), f0: f, sent: performance.now()}; local = f; hub.playing = true;
        number(null, 'playing'); requestAnimationFrame(tick); };
      // where playback stops, every panel shows that frame (the plots' markers, which move
      // at most five times a second while playing, too)
      const stop = () => { if (!play) return; play = null; hub.playing = false; number(null, 'paused');
        hub.seek(local); hub.target = null; };
      // the server paused (the play button): the page stops where it is, and says where
      model.on('playing', () => { if (model.playing) start();
        else if (play) { const at = local; stop(); model.send_msg({key: 'at', n: 1, at: at}); } });
      if (model.playing) start();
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
        if (play) {      // a key while the page plays: it stops where the page is
          const at = local; stop();
          if (e.key === ' ') { model.send_msg({key: ' ', n: 1, at: at}); return; }
          model.send_msg({key: 'at', n: 1, at: at});
        } else if (e.key === ' ' && !inflight && pending === 0 && local >= 0) {
          // space while paused: the page plays at once from its buffers (from the start when
          // at the end), the server hears where from
          const lo = model.lo, hi = model.hi;
          const f = local >= hi && !model.loop ? lo : local;
          start(f); hub.seek(f); hub.target = null; number(f);
          model.send_msg({key: 'play', n: 1, at: f});
          return;
        }
        if (d !== 0) predict(d);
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
        if (play) return;                  // the page plays: it keeps its own frame
        if (pending !== 0) { const n = pending; pending = 0; send(n > 0 ? 'ArrowRight' : 'ArrowLeft', Math.abs(n)); return; }
        // answered, nothing pending: the server's frame is the page's (shown from the buffers)
        const f = model.frame;
        if (hub.target !== null && hub.target !== f) { local = f; hub.seek(f); }
        local = f; hub.done();
      };
      model.on('msg:custom', (msg) => { if (msg && msg.ack) release(); });
      document.addEventListener('keydown', handler, true);
      model.on('remove', () => document.removeEventListener('keydown', handler, true));
      const mark = document.createElement('span');
      mark.className = 'wb-keys-ready';
      return mark;
    }
    """.replace("HUB", HUB_JS.strip())

    def __init__(self, **params):
        super().__init__(**params)
        self._callbacks = []

    def follow(self, timeline) -> None:
        """Keep ``frame``, ``lo``, ``hi``, ``loop``, ``playing`` and ``rate`` those of
        ``timeline`` (what a key press predicts from, and what the page plays)."""
        def sync(**_):
            lo, hi = timeline.range
            self.param.update(frame=timeline.frame, lo=lo, hi=hi, loop=timeline.loop_enabled,
                              playing=timeline.playing, rate=timeline.rate_hz)
        for ev in ("frame", "loop", "playing"):
            timeline.connect(ev, sync)
        sync()

    def on_key(self, callback) -> None:
        """``callback(key, n, at)``: ``n`` > 1 for arrow presses that added up while a step
        was drawn; ``at`` the frame the page shows while it plays (keys ``"at"``: where it
        is, ``"end"``: where it ended, ``" "``: where it was paused), else None."""
        self._callbacks.append(callback)

    def _handle_msg(self, msg):
        try:
            n = max(1, int(msg.get("n", 1)))
        except (TypeError, ValueError):
            n = 1
        at = msg.get("at")
        try:
            at = None if at is None else int(at)
        except (TypeError, ValueError):
            at = None
        try:
            for cb in self._callbacks:
                cb(str(msg.get("key", "")), n, at)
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
      HUB
      // pictures pre-sent for frames ahead ({gen, frames: {frame: {src, alt}}}): a key press
      // shows the frame's picture from here at once; gen counts the server's changes of what
      // the pictures show (camera, selection...), an older gen's pictures are dropped
      const buf = new Map();
      let gen = -1, shown = null;
      const keep = (g, f, d) => {
        if (g < gen) return false;
        if (g > gen) { buf.clear(); gen = g; img.dataset.gen = String(g); }
        buf.set(f, d);
        img.dataset.buffered = String(buf.size);
        if (buf.size > CAP) {
          const far = [...buf.keys()].sort((a, b) => Math.abs(b - shown) - Math.abs(a - shown));
          for (const k of far.slice(0, buf.size - CAP)) buf.delete(k);
        }
        return true;
      };
      const display = (d, f) => {
        const fs = String(f);
        img.alt = d.alt || '';
        shown = f;
        img.onload = () => { if (shown === f) img.dataset.frame = fs; };
        if (img.src === d.src && img.complete) { img.dataset.frame = fs; } else { img.src = d.src; }
      };
      const show = () => {
        const d = model.image || {};
        if (d.frame === undefined) return;
        if (d.src) { if (d.gen !== undefined) keep(d.gen, d.frame, {src: d.src, alt: d.alt}); }
        if (hub.stale(d.frame)) return;
        const x = d.src ? d : (d.gen === gen ? buf.get(d.frame) : null);
        if (x) display(x, d.frame);
        else model.send_msg({missing: d.frame});      // a cue for a picture this page does not have
      };
      const seek = (f) => {
        if (f === null) { if ((model.image || {}).frame !== shown) show(); return; }   // the server's last word
        const x = buf.get(f); if (x) display(x, f); };
      hub.subs.add(seek);
      model.on('msg:custom', (msg) => {
        if (!msg || !msg.frames) return;
        for (const [f, d] of Object.entries(msg.frames)) keep(msg.gen, Number(f), d);
        if (hub.target !== null && hub.target !== shown) seek(hub.target);
      });
      model.on('remove', () => hub.subs.delete(seek));
      show();
      model.on('image', show);
      model.send_msg({ready: true});     // an empty buffer: the server pre-sends again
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
    """.replace("HUB", HUB_JS.strip()).replace("CAP", str(BUFFER_CAP))

    def __init__(self, **params):
        super().__init__(**params)
        self._callbacks = []
        self._missing = []
        self._n = 0

    def on_click(self, callback) -> None:
        self._callbacks.append(callback)

    def on_missing(self, callback) -> None:
        """``callback(frame)`` when the browser got a cue (:meth:`cue`) for a picture it does
        not have; ``callback(None)`` when the picture was (re)drawn in the page, with an empty buffer."""
        self._missing.append(callback)

    def _handle_msg(self, msg):
        if "ready" in msg:
            for cb in self._missing:
                cb(None)
            return
        if "missing" in msg:
            for cb in self._missing:
                cb(int(msg["missing"]))
            return
        for cb in self._callbacks:
            cb(float(msg.get("x", 0)), float(msg.get("y", 0)))

    def show(self, data: bytes, frame: int, alt: str = "", mime: str = "image/jpeg", gen: int | None = None) -> None:
        """Show ``data`` as frame ``frame``'s picture (kept in the browser's buffer under ``gen``)."""
        self._n += 1
        d = {"src": data_url(data, mime), "frame": int(frame), "alt": alt, "n": self._n}
        if gen is not None:
            d["gen"] = int(gen)
        self.image = d

    def cue(self, frame: int, gen: int) -> None:
        """Show frame ``frame``'s picture from the browser's buffer (sent with :meth:`send_frames`)."""
        self._n += 1
        self.image = {"frame": int(frame), "gen": int(gen), "n": self._n}

    def send_frames(self, gen: int, frames: dict) -> None:
        """Pre-send pictures: ``frames`` {frame: (data, alt)} (JPEG bytes) for the buffer under ``gen``."""
        self._send_msg({"gen": int(gen), "frames": {str(int(f)): {"src": data_url(d), "alt": a}
                                                    for f, (d, a) in frames.items()}})


class BokehCursor(pn.custom.JSComponent):
    """Moves frame markers of Bokeh plots in the browser on a key press (the page's frame
    hub), before the server answers: ``spans`` [[Span id, offset], ...] go to the frame +
    offset; ``emission`` (optional) crops an image plot to the frame's window:
    ``{"x_range", "y_range", "mapper", "span", "title"}`` model ids, ``"scissors"`` ids of
    sources whose ``x`` / ``x1`` columns mark the window's left and right edges, and
    ``"table"`` per frame ``[t0, t1, s0, s1, low, high]`` (the window's frames and states,
    inclusive, and the colour range) with ``"titles"`` per frame. The server sets the same
    values when it answers (the page's changes are not echoed to it). While the page plays,
    the markers move five times a second, and the emission crop follows where it stops."""

    spans = param.List(default=[])
    emission = param.Dict(default={})

    _esm = """
    export function render({ model, el, view }) {
      HUB
      const get = (id) => { const d = view.model.document; return d ? d.get_model_by_id(id) : null; };
      // every change is the page's own (sync: false): not echoed to the server, which sets
      // the same values when it answers (and where playback stops)
      const put = (m, attrs) => m.setv(attrs, {sync: false});
      const column = (src, changes) => {
        const isMap = src.data instanceof Map;
        const out = isMap ? new Map(src.data) : Object.assign({}, src.data);
        for (const [k, v] of Object.entries(changes)) isMap ? out.set(k, v) : (out[k] = v);
        put(src, {data: out});
      };
      // while the page plays, the markers (overlays: a cheap repaint) move five times a second,
      // and the emission crop stays (new ranges lay the plot's axes out again and a new colour
      // range recolours the whole image: 50 to 250 ms each in Chromium's trace at load 8); it
      // follows where playback stops; every step when paused
      let last = 0;
      const seek = (f) => {
        if (f === null) return;           // the server's values are the ones shown
        const now = performance.now();
        if (hub.playing && now - last < 200) return;
        last = now;
        for (const [id, off] of model.spans || []) { const s = get(id); if (s) put(s, {location: f + off}); }
        const e = model.emission || {};
        const row = e.table ? e.table[f] : null;
        if (!row) return;
        const sp = get(e.span);
        if (sp) put(sp, {location: f + 0.5});
        if (hub.playing) return;
        const [t0, t1, s0, s1, lo, hi] = row;
        const xr = get(e.x_range), yr = get(e.y_range), mp = get(e.mapper), ti = get(e.title);
        if (mp) put(mp, {low: lo, high: hi});
        if (xr) put(xr, {start: t0, end: t1 + 1});
        if (yr) put(yr, {start: s0, end: s1 + 1});
        if (ti && e.titles) put(ti, {text: e.titles[f]});
        for (const id of e.scissors || []) {
          const src = get(id); if (!src) continue;
          const n = src.get_length ? (src.get_length() || 0) : 0;
          column(src, {x: new Array(n).fill(t0 + 0.25), x1: new Array(n).fill(t1 + 1)});
        }
      };
      hub.subs.add(seek);
      model.on('remove', () => hub.subs.delete(seek));
      const mark = document.createElement('span');
      mark.className = 'wb-cursor';
      return mark;
    }
    """.replace("HUB", HUB_JS.strip())
