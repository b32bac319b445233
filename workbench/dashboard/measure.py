"""The dashboard's latency: time from a frame step until each panel shows the new frame's content.

    python -m workbench.dashboard.measure SESSION [--steps 10] [--play 4] [--viewport 1600x1000]
                                          [--in-place] [--log FILE] [--trace FILE] [--json]

Copies ``SESSION`` to a temporary folder (``--in-place``: serve it as it is), serves it with
``workbench serve`` on a free loopback port, opens it in Debian's Chromium (Playwright) and:

- steps ``--steps`` frames with the right-arrow key, at an analyst's pace (0.25 s apart),
  after one warm-up step. Each step is timed in the page from the key event until every
  panel's *content* differs from what it showed before the key: the camera view's picture
  (its data), and the pixels of the 3-D view, the pose view and the Psi, emission and
  lambda plots (each canvas drawn at a quarter of its size, half for small ones, into a 2-D
  canvas and hashed, on every animation frame; each panel's elements are looked up once,
  not on every frame). Attributes such as ``data-frame`` are not looked at. A panel whose
  content has not changed after 15 s counts as unchanged for that step;
- plays from the first frame (space) for ``--play`` seconds or until playback stops at the
  last frame (the page's play state, ``window.__wbHub.playing``), and counts the distinct
  pictures the camera view and the 3-D view showed: ``play_fps`` is the smaller of the two
  rates.

The last line of stdout (with ``--json``) is one JSON object: ``step_ms_median``,
``step_ms_p95`` (ms, over the steps, each the time of its slowest panel),
``panels_changed`` ({camera, 3d, pose, psi, emission, lambda}: True when the panel's
content changed on every step), ``play_fps``; and, for the record, ``panel_ms_median``
per panel, ``samples_ms``, ``load_s``, ``steps``, ``timeline_fps`` (frames the timeline
advanced a second while playing), ``play_s`` (the seconds counted over),
``buffered_at_play`` (frames each pre-sent buffer held when playback began: the page plays
only those), ``session``.
``--trace FILE`` writes a Chromium performance trace of the playback. The box is shared: compare figures within
one run.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from workbench.dashboard.browser import FIND_ALL_JS, current_frame, launch_args, server, wait_frame

__all__ = ["PANELS", "measure", "main", "CONTENT_JS"]

PANELS = ("camera", "3d", "pose", "psi", "emission", "lambda")

CONTENT_JS = """
(() => {
  const findAll = FIND_ALL;
  const within = (el, sel) => {
    const out = [...el.querySelectorAll(sel)];
    const walk = (root) => { for (const n of root.querySelectorAll('*')) if (n.shadowRoot) {
      out.push(...n.shadowRoot.querySelectorAll(sel)); walk(n.shadowRoot); } };
    if (el.shadowRoot) { out.push(...el.shadowRoot.querySelectorAll(sel)); walk(el.shadowRoot); }
    walk(el);
    return out;
  };
  const small = document.createElement('canvas');
  const g = small.getContext('2d', {willReadFrequently: true});
  const digest = (canvases) => {
    let h = 0, n = 0;
    for (const c of canvases) {
      if (!c.width || !c.height) continue;
      // a quarter of each side (half for small canvases): a moved marker or a new picture
      // still changes the hash, at a sixteenth of the pixels read on every animation frame
      const k = c.width >= 160 && c.height >= 160 ? 2 : 1;
      const w = Math.max(1, c.width >> k), hh = Math.max(1, c.height >> k);
      small.width = w; small.height = hh; g.drawImage(c, 0, 0, w, hh);
      const d = g.getImageData(0, 0, w, hh).data;
      for (let i = 0; i < d.length; i += 4) h = (Math.imul(h, 16777619) ^ (d[i] | (d[i + 1] << 8) | (d[i + 2] << 16))) | 0;
      n++;
    }
    return n ? String(h) : null;
  };
  // the plots' panes carry wb-psi / wb-emission / wb-lambda; an older page without them: its
  // three Bokeh figures in page order
  const order = ['wb-psi', 'wb-emission', 'wb-lambda'];
  const host = (cls) => findAll('.' + cls)[0] || findAll('.bk-Figure')[order.indexOf(cls)];
  // each panel's elements are looked up once (walking every shadow root on every animation
  // frame cost the page more than the dashboard's own drawing), and again only when one of
  // them has left the page (a panel that rebuilt itself)
  const find = {
    camera: () => findAll('img.wb-camera').slice(0, 1),
    '3d': () => findAll('canvas.wb-3d'),
    pose: () => findAll('canvas.wb-pose'),
    psi: () => { const h = host('wb-psi'); return h ? within(h, 'canvas') : []; },
    emission: () => { const h = host('wb-emission'); return h ? within(h, 'canvas') : []; },
    lambda: () => { const h = host('wb-lambda'); return h ? within(h, 'canvas') : []; },
  };
  const els = {};
  const get = (k) => {
    let e = els[k];
    if (!e || !e.length || e.some(x => !x.isConnected)) e = els[k] = find[k]();
    return e;
  };
  const C = {camera: () => { const i = get('camera')[0]; return i && i.complete && i.naturalWidth ? i.src : null; }};
  for (const k of ['3d', 'pose', 'psi', 'emission', 'lambda']) C[k] = () => digest(get(k));
  return C;
})()
""".replace("FIND_ALL", FIND_ALL_JS.strip())

_STEP_JS = """
async ([key, timeoutMs]) => {
  const C = CONTENT;
  const names = Object.keys(C);
  const before = {}, ms = {};
  for (const k of names) before[k] = C[k]();
  const t0 = performance.now();
  document.dispatchEvent(new KeyboardEvent('keydown', {key: key, bubbles: true, composed: true}));
  while (true) {
    await new Promise(r => requestAnimationFrame(r));
    const now = performance.now() - t0;
    for (const k of names) if (!(k in ms)) { const v = C[k](); if (v !== null && v !== before[k]) ms[k] = now; }
    if (Object.keys(ms).length === names.length || now > timeoutMs) break;
  }
  return ms;
}
""".replace("CONTENT", CONTENT_JS.strip())

_PLAY_JS = """
async ([seconds]) => {
  const C = CONTENT;
  // the page's own play state (its frame hub): the timeline's text is rendered inside a
  // shadow root, and rewritten only when playback stops
  const playing = () => !!(window.__wbHub && window.__wbHub.playing);
  let last = {camera: C.camera(), '3d': C['3d']()}, changes = {camera: 0, '3d': 0};
  const press = () => document.dispatchEvent(new KeyboardEvent('keydown', {key: ' ', bubbles: true, composed: true}));
  press();
  const t0 = performance.now();
  let started = false;
  // from the key until playback ends (the last frame) or the time is up
  while (performance.now() - t0 < seconds * 1000) {
    await new Promise(r => requestAnimationFrame(r));
    for (const k of ['camera', '3d']) { const v = C[k](); if (v !== null && v !== last[k]) { changes[k]++; last[k] = v; } }
    if (playing()) started = true; else if (started) break;
  }
  const dt = (performance.now() - t0) / 1000;
  if (playing()) press();
  return {camera: changes.camera / dt, '3d': changes['3d'] / dt, seconds: dt};
}
""".replace("CONTENT", CONTENT_JS.strip())


TRACE_CATEGORIES = ["devtools.timeline", "disabled-by-default-devtools.timeline",
                    "disabled-by-default-devtools.timeline.frame", "toplevel", "v8.execute", "blink", "cc", "gpu",
                    "disabled-by-default-v8.cpu_profiler"]
"""Chromium trace categories of ``--trace``: the main thread's tasks, the frames, the GPU
process, and JavaScript samples (what DevTools' performance panel shows)."""


_BUFFERED_JS = """(f) => { const n = (e) => e ? +(e.dataset.buffered || 0) : null; const fa = eval(f);
  return {camera: n(fa('img.wb-camera')[0]), '3d': n(fa('canvas.wb-3d')[0]), pose: n(fa('canvas.wb-pose')[0])}; }"""


def measure(session: str | Path, steps: int = 10, play_s: float = 4.0, viewport=(1600, 1000), log=None,
            in_place: bool = False, timeout_ms: float = 15000.0, trace: str | Path | None = None) -> dict:
    """Serve ``session`` and measure the steps and the playback in Chromium (see the module docstring).

    ``trace``: a file for a Chromium performance trace of the playback (JSON, DevTools'
    performance panel opens it; tracing slows the page, so ``play_fps`` of such a run is
    lower).

    Returns
    -------
    dict
        The JSON object the command prints.
    """
    from playwright.sync_api import sync_playwright

    session = Path(session)
    if not (session / "session.json").is_file():
        raise FileNotFoundError(f"{session}: no session.json (not a session folder)")
    with tempfile.TemporaryDirectory(prefix="wb-measure-") as tmp:
        if not in_place:
            copy = Path(tmp) / session.name
            shutil.copytree(session, copy, symlinks=True, ignore=shutil.ignore_patterns(".session.lock"))
            session = copy
        per = {k: [] for k in PANELS}
        samples = []
        with server(session, log=log, timeout=300) as (url, _), sync_playwright() as pw:
            browser = pw.chromium.launch(**launch_args())
            page = browser.new_page(viewport={"width": int(viewport[0]), "height": int(viewport[1])})
            t0 = time.time()
            page.goto(url)
            wait_frame(page, 0, timeout_ms=300000)
            load_s = time.time() - t0
            page.wait_for_timeout(1000)
            page.evaluate(_STEP_JS, ["ArrowRight", timeout_ms])           # warm-up
            for _ in range(steps):
                page.wait_for_timeout(250)                                  # an analyst's pace
                ms = page.evaluate(_STEP_JS, ["ArrowRight", timeout_ms])
                for k in PANELS:
                    per[k].append(ms.get(k))
                samples.append(max(ms.values()) if ms else timeout_ms)
            page.get_by_role("button", name="|◀◀").click()          # play from the first frame
            wait_frame(page, 0, timeout_ms=60000)
            page.wait_for_timeout(500)
            f0 = current_frame(page)
            buffered = page.evaluate(_BUFFERED_JS, FIND_ALL_JS)
            if trace:
                browser.start_tracing(page=page, path=str(trace), categories=TRACE_CATEGORIES)
            play = page.evaluate(_PLAY_JS, [float(play_s)])
            if trace:
                browser.stop_tracing()
            page.wait_for_timeout(800)
            f1 = current_frame(page)
            browser.close()
    return {"session": str(session if in_place else session.name), "steps": steps, "load_s": round(load_s, 2),
            "step_ms_median": round(statistics.median(samples), 1),
            "step_ms_p95": round(float(np.percentile(samples, 95)), 1),
            "panel_ms_median": {k: (round(statistics.median([v for v in per[k] if v is not None]), 1)
                                    if any(v is not None for v in per[k]) else None) for k in PANELS},
            "samples_ms": [round(s, 1) for s in samples],
            "timeline_fps": round((f1 - f0) / max(play["seconds"], 1e-9), 1),
            "panels_changed": {k: all(v is not None for v in per[k]) for k in PANELS},
            "play_s": round(play["seconds"], 2), "buffered_at_play": buffered,
            "play_fps": round(min(play["camera"], play["3d"]), 1)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m workbench.dashboard.measure", description=__doc__.split("\n\n")[0])
    p.add_argument("session", help="session folder (copied to a temporary folder unless --in-place)")
    p.add_argument("--steps", type=int, default=10, help="timed frame steps (default 10)")
    p.add_argument("--play", type=float, default=4.0, help="seconds of playback to count frames over (default 4)")
    p.add_argument("--viewport", default="1600x1000", help="browser window WxH (default 1600x1000)")
    p.add_argument("--in-place", action="store_true", help="serve the session itself, not a copy")
    p.add_argument("--log", default=None, help="server log file")
    p.add_argument("--trace", default=None, help="write a Chromium performance trace of the playback to this file")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    a = p.parse_args(argv)
    if a.steps < 1:
        p.error(f"--steps must be at least 1, not {a.steps}")
    if a.play <= 0:
        p.error(f"--play must be positive, not {a.play}")
    try:
        vw, vh = (int(v) for v in a.viewport.lower().split("x"))
    except ValueError:
        p.error(f"--viewport must be WxH, e.g. 1600x1000, not {a.viewport!r}")
    if not (Path(a.session) / "session.json").is_file():
        p.error(f"{a.session}: no session.json there (not a session folder)")
    r = measure(a.session, a.steps, a.play, (vw, vh), log=a.log, in_place=a.in_place, trace=a.trace)
    ch = ", ".join(k for k, v in r["panels_changed"].items() if not v)
    print(f"{r['session']}: page loaded in {r['load_s']:.1f} s; step until every panel's content changed: median "
          f"{r['step_ms_median']:.0f} ms, p95 {r['step_ms_p95']:.0f} ms over {r['steps']} steps; playback "
          f"{r['play_fps']:.1f} fps shown ({r['timeline_fps']:.1f} frames/s on the timeline)"
          + (f"; unchanged on some step: {ch}" if ch else ""))
    if a.json:
        print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
