"""The dashboard in Debian's headless Chromium, driven by Playwright (RECIPES.md).

One demo session (:mod:`workbench.dashboard.demo`, with the real matching) under a
temporary sessions root, one ``workbench serve`` for the module. Skipped, with the
reason, only when Chromium or Playwright is not installed (``scripts/setup.sh --test``
installs both).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import statistics
import time
from pathlib import Path

import pytest

from workbench.dashboard.browser import CHROMIUM, FIND_ALL_JS, launch_args, server, step_latency_ms, wait_frame

if not Path(CHROMIUM).exists():
    pytest.skip(f"Debian's Chromium is not installed at {CHROMIUM} (scripts/setup.sh --test installs it)",
                allow_module_level=True)
pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install -e .[test])")

pytestmark = pytest.mark.browser  # needs Debian's Chromium and playwright; `-m 'not browser'` leaves it out


# A tab an earlier test closed while Panel still sent it an update: tornado's "Task exception
# was never retrieved" for the closed socket. That is the client going away, not a server error.
CLIENT_GONE = {"tornado.websocket.WebSocketClosedError", "tornado.iostream.StreamClosedError"}
GROUP_PREFIX = re.compile(r"^\s*\| ")     # the frame of an exception group's sub-traceback


def server_errors(log):
    """The errors a ``workbench serve`` log shows, a client's closed websocket left out.

    Every traceback's exception line (the first line after ``Traceback (most recent call
    last):`` that is not indented, inside an exception group's ``|`` frame too) counts,
    whatever the exception's name, unless it is one of ``CLIENT_GONE``; so does any other
    line naming ``KeyError`` or ``DataError``.

    Parameters
    ----------
    log : str
        The server's log.

    Returns
    -------
    list of str
        Each error's line with the six lines before it.
    """
    lines = log.splitlines()
    errors = []
    in_tb = False
    for i, line in enumerate(lines):
        body = GROUP_PREFIX.sub("", line)
        if "Traceback (most recent call last):" in line:
            in_tb = True
            continue
        if in_tb and body and not body[0].isspace():
            in_tb = False
            if body.split(":")[0].strip() in CLIENT_GONE:
                continue
            errors.append("\n".join(lines[max(0, i - 6):i + 1]))
        elif "KeyError" in line or "DataError" in line:
            errors.append("\n".join(lines[max(0, i - 6):i + 1]))
    return errors

OUT = Path(__file__).resolve().parents[1] / "out" / "dashboard"
SHOTS = Path("/tmp/dash")          # screenshots at 1280 x 800 and 1920 x 1080, to look at


def test_server_errors_leaves_out_only_a_closed_socket():
    """The log check passes tornado's closed-socket tracebacks and nothing else."""
    gone = ("Task exception was never retrieved\nfuture: <Task finished exception=WebSocketClosedError()>\n"
            "Traceback (most recent call last):\n  File \"tornado/websocket.py\", line 1140, in wrapper\n"
            "tornado.iostream.StreamClosedError: Stream is closed\n\nDuring handling of the above exception,"
            " another exception occurred:\n\nTraceback (most recent call last):\n  File \"x.py\"\n"
            "tornado.websocket.WebSocketClosedError\n")
    assert server_errors(gone) == []
    for bad in ("KeyError: 'track'", "workbench.errors.DataError: tracks.zarr: bad", "ValueError: x"):
        found = server_errors(gone + "Traceback (most recent call last):\n  File \"y.py\"\n" + bad + "\n")
        assert len(found) == 1 and found[0].endswith(bad), found
    assert server_errors("INFO a DataError shown to the analyst\n")       # a line naming one counts too
    # any exception name counts, and an exception group's sub-traceback (found by review)
    for bad in ("StopIteration", "ExceptionGroup: two (2 sub-exceptions)"):
        assert len(server_errors("Traceback (most recent call last):\n  File \"y.py\"\n" + bad + "\n")) == 1
    group = ("  + Exception Group Traceback (most recent call last):\n  |   File \"z.py\", line 3\n"
             "  | ExceptionGroup: one (1 sub-exception)\n  +-+---------------- 1 ----------------\n"
             "    | Traceback (most recent call last):\n    |   File \"z.py\", line 2\n    | ValueError: inner\n"
             "    +------------------------------------\n")
    found = server_errors(group)
    assert len(found) == 2 and found[0].endswith("ExceptionGroup: one (1 sub-exception)") and found[1].endswith("inner")


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    from workbench.dashboard.demo import make_demo_session

    base = tmp_path_factory.mktemp("dashroot")
    r = base / "sessions"
    r.mkdir()
    s = make_demo_session(r / "demo", n_frames=30)
    if s.meta["demo"]["match"] != "matched":
        pytest.skip(f"matching is not available: {s.meta['demo']['match']}")
    broken = r / "broken"
    shutil.copytree(r / "demo", broken)
    text = (broken / "session.json").read_text()
    (broken / "session.json").write_text(text.replace('"rate_hz": 25.0', '"rate_hz": -1', 1))
    outside = base / "outside"
    shutil.copytree(r / "demo", outside)
    os.symlink(outside, r / "escape")
    return r


@pytest.fixture(scope="module")
def url(root):
    OUT.mkdir(parents=True, exist_ok=True)
    with server(root / "demo", log=OUT / "server.log") as (u, _):
        yield u


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(**launch_args())
        yield b
        b.close()


@pytest.fixture
def page(browser):
    ctx = browser.new_context(viewport={"width": 1700, "height": 1150})
    p = ctx.new_page()
    p.errors = []
    p.on("pageerror", lambda e: p.errors.append(str(e)))
    yield p
    ctx.close()


def _open(page, url, query="", frame=0):
    page.goto(url + query, timeout=90000)
    wait_frame(page, frame, timeout_ms=90000)


def _text(page, css):
    return page.locator(css).first.inner_text()


def _select_player(page, tid):
    page.locator(".wb-player-select select").select_option(label=f"track {tid}")
    page.wait_for_function(
        "([f, id]) => eval(f)('.wb-pose-caption').some(e => e.textContent.includes('track ' + id + ' '))",
        arg=[FIND_ALL_JS, tid], timeout=20000)


def _wait_job_done(page, timeout_s=120):
    t0 = time.time()
    while time.time() - t0 < timeout_s:
        st = page.locator(".wb-job-state").get_attribute("data-state")
        if st in ("done", "failed"):
            text = page.locator(".wb-job-state").inner_text()
            assert st == "done", text
            return text
        page.wait_for_timeout(250)
    raise AssertionError(f"re-matching still {st} after {timeout_s} s: {page.locator('.wb-job-state').inner_text()}")


def _label_at(page):
    return page.locator(".wb-current-label").first.get_attribute("data-label")


def test_step_select_annotate_reload(page, url):
    _open(page, url)
    assert page.locator(".wb-session-name").inner_text() == "demo"
    page.keyboard.press("ArrowRight")
    page.keyboard.press("ArrowRight")
    wait_frame(page, 2)
    page.keyboard.press("ArrowLeft")
    wait_frame(page, 1)
    assert page.locator(".wb-frame-number").get_attribute("data-frame") == "1"
    frame_now = lambda: int(page.locator(".wb-frame-number").get_attribute("data-frame"))  # noqa: E731
    page.keyboard.press(" ")                       # play ...
    t0 = time.time()
    while frame_now() < 4 and time.time() - t0 < 20:
        page.wait_for_timeout(100)
    page.keyboard.press(" ")                       # ... and pause
    t_paused, t1 = frame_now(), time.time()        # the display may still catch up with frames
    while time.time() - t1 < 8:                    # already sent (a loaded box): let it settle,
        page.wait_for_timeout(500)                 # and fail if playback never stops
        if frame_now() == t_paused:
            break
        t_paused = frame_now()
    assert t_paused >= 4
    page.wait_for_timeout(600)
    assert frame_now() == t_paused
    page.get_by_role("button", name="|◀◀").click()
    wait_frame(page, 0)
    page.keyboard.press("ArrowRight")
    wait_frame(page, 1)
    _select_player(page, 2)
    page.keyboard.press("n")                       # the player's next due frame
    wait_frame(page, 10)
    page.keyboard.press("1")
    page.wait_for_function("(f) => eval(f)('.wb-current-label').some(e => e.dataset.label === 'exact')",
                           arg=FIND_ALL_JS, timeout=10000)
    page.keyboard.press("ArrowRight")
    wait_frame(page, 11)
    page.locator(".bk-tab", has_text="Annotate").click()
    page.locator(".wb-label-miss button").click()  # the button does what the key does
    page.wait_for_function("(f) => eval(f)('.wb-current-label').some(e => e.dataset.label === 'miss')",
                           arg=FIND_ALL_JS, timeout=10000)
    page.reload()                                  # the URL keeps the frame and the player
    wait_frame(page, 11, timeout_ms=90000)
    page.wait_for_function("(f) => eval(f)('.wb-pose-caption').some(e => e.textContent.includes('track 2 '))",
                           arg=FIND_ALL_JS, timeout=20000)
    page.get_by_role("button", name="|◀◀").click()
    wait_frame(page, 0)
    row = page.locator("table.wb-table-one tr", has_text="action+pose").first.inner_text().split()
    assert row[:7] == ["action+pose", "1", "0", "0", "1", "1", "2"], row   # exact, near, mirror, hit, miss, n
    _select_player(page, 2)
    for _ in range(10):
        page.keyboard.press("ArrowRight")
    wait_frame(page, 10)
    assert _label_at(page) == "exact"
    assert not page.errors


def test_two_tabs_annotate_at_once(browser, url, root):
    ctx = browser.new_context(viewport={"width": 1700, "height": 1150})
    a, b = ctx.new_page(), ctx.new_page()
    for p in (a, b):
        _open(p, url)
    _select_player(a, 1)
    _select_player(b, 3)
    for _ in range(3):                             # interleaved labels from two tabs
        for p, key in ((a, "2"), (b, "3")):
            p.keyboard.press(key)
        for p in (a, b):
            p.keyboard.press("ArrowRight")
    for p in (a, b):
        wait_frame(p, 3, timeout_ms=60000)
    from workbench.session.annotations import AnnotationStore

    st = AnnotationStore(root / "demo" / "annotations.sqlite")
    deadline = time.time() + 10
    while time.time() < deadline:
        got = {(r["track_id"], r["t"], r["label"]) for r in st.rows("action+pose")}
        want = {(1, t, "near") for t in range(3)} | {(3, t, "mirror") for t in range(3)}
        if want <= got:
            break
        time.sleep(0.2)
    assert want <= got
    ctx.close()


def test_merge_updates_track_list_and_matching(page, url, root):
    _open(page, url)
    n0 = int(page.locator("table.wb-tracks").get_attribute("data-count"))
    _select_player(page, 0)
    page.locator(".wb-other-select select").select_option(label="track 5")      # the demo's broken-off half
    page.locator(".wb-merge button").click()
    page.wait_for_function(
        "([f, n]) => eval(f)('table.wb-tracks').some(e => e.dataset.count === String(n))",
        arg=[FIND_ALL_JS, n0 - 1], timeout=60000)
    # the status line says so until the re-match's end replaces it (a few seconds on a loaded
    # box: it may be gone already); the undo button keeps it
    status = _text(page, ".wb-status-line")
    assert "merged track 5 into track 0" in status or "re-matched" in status, status
    assert "merged track 5 into track 0" in _text(page, ".wb-undo button")
    # the re-match runs in the background, then the matching panels and the list update
    job = _wait_job_done(page)
    assert "re-matched 1 track" in job
    row = page.locator("tr.wb-track-row[data-track='0']").inner_text().split()
    assert row[3] == "30", row                    # observed frames: the two halves together
    assert not page.locator("tr.wb-track-row[data-track='5']").count()
    page.wait_for_function(
        "(f) => eval(f)('.wb-matching-caption').some(e => e.textContent.includes('track 0 matched'))",
        arg=FIND_ALL_JS, timeout=20000)
    from workbench.matching.match import load_matches
    from workbench.session import open_session

    s = open_session(root / "demo")
    m = load_matches(s)
    assert 5 not in m.track_ids.tolist() and m.doc["tracks_version"] == s.version("tracks")
    assert m.observed(0).all()                    # matched from the merged track's 30 frames
    page.locator(".wb-undo button").click()       # and back
    page.wait_for_function(
        "([f, n]) => eval(f)('table.wb-tracks').some(e => e.dataset.count === String(n))",
        arg=[FIND_ALL_JS, n0], timeout=60000)
    _wait_job_done(page)
    page.wait_for_function(                       # the status line says it is done, not a stale error
        "(f) => eval(f)('.wb-status-line').some(e => e.dataset.level !== 'danger')", arg=FIND_ALL_JS, timeout=10000)
    assert not page.errors
    errors = server_errors((OUT / "server.log").read_text())
    assert not errors, "\n".join(errors)[-3000:]


def test_malformed_session_gives_error_page(page, url):
    page.goto(url + "?session=broken")
    page.wait_for_selector(".wb-error-title", timeout=30000)
    assert page.locator(".wb-error-title").inner_text() == "This session cannot be opened"
    msg = page.locator(".wb-error-message").inner_text()
    assert "session.json" in msg and "rate_hz" in msg
    body = page.locator(".wb-error").inner_text()
    assert "Traceback" not in body and "demo" in body            # lists the sessions that do open


@pytest.mark.parametrize("name", ["../outside", "/etc", "escape", "demo/../../outside"])
def test_path_outside_root_refused(page, url, name):
    from urllib.parse import quote

    page.goto(url + "?session=" + quote(name))
    page.wait_for_selector(".wb-error-title", timeout=30000)
    assert page.locator(".wb-error-title").inner_text() == "Refused"
    assert "outside the sessions root" in page.locator(".wb-error-message").inner_text()


def test_screenshot_and_step_latency(page, url):
    _open(page, url)
    _select_player(page, 1)
    step_latency_ms(page)                          # warm-up
    samples = []
    for _ in range(6):
        samples.append(step_latency_ms(page))
        time.sleep(0.2)
    med = statistics.median(samples)
    (OUT / "latency_demo.json").write_text(json.dumps({"median_ms": med, "samples_ms": samples}))
    print(f"step to all panels updated (demo session): median {med:.0f} ms, samples {[round(s) for s in samples]}")
    assert med < 5000
    page.wait_for_timeout(300)
    page.screenshot(path=str(OUT / "dashboard.png"), full_page=True)
    assert (OUT / "dashboard.png").stat().st_size > 50_000


def test_killing_the_server_loses_no_saved_label(browser, root):
    from workbench.session.annotations import AnnotationStore

    ctx = browser.new_context(viewport={"width": 1700, "height": 1150})
    page = ctx.new_page()
    shutil.copytree(root / "demo", root / "kill", symlinks=True,
                    ignore=shutil.ignore_patterns("annotations.sqlite*"))
    with server(root / "kill", log=OUT / "server_kill.log") as (u, proc):
        _open(page, u)
        saved = []
        for t, key in zip(range(4), "1230"):
            page.keyboard.press(key)
            page.wait_for_function("([f, t]) => eval(f)('.wb-status-line').some(e => e.textContent.includes("
                                   "'frame ' + t + ','))", arg=[FIND_ALL_JS, t], timeout=30000)
            saved.append(t)
            page.keyboard.press("ArrowRight")
            wait_frame(page, t + 1)
        os.kill(proc.pid, signal.SIGKILL)         # no shutdown, mid-session
        proc.wait()
    st = AnnotationStore(root / "kill" / "annotations.sqlite")
    got = {r["t"]: r["label"] for r in st.rows("action+pose")}
    assert got == {0: "exact", 1: "near", 2: "mirror", 3: "miss"}
    ctx.close()


_DIGEST_JS = """([f, sel]) => { const c = eval(f)(sel)[0]; const s = document.createElement('canvas');
  s.width = c.width; s.height = c.height; const g = s.getContext('2d'); g.drawImage(c, 0, 0);
  const d = g.getImageData(0, 0, s.width, s.height).data; let h = 0;
  for (let i = 0; i < d.length; i += 4) h = (Math.imul(h, 16777619) ^ (d[i] | d[i + 1] << 8 | d[i + 2] << 16)) | 0;
  return [h, c.dataset.frame, c.dataset.azimuth, c.dataset.names || '']; }"""


def _gl(page, css):
    return page.evaluate(_DIGEST_JS, [FIND_ALL_JS, f"canvas.{css}"])


def _wait_gl(page, css, frame):
    page.wait_for_function("([f, sel, t]) => eval(f)(sel).some(c => c.dataset.frame === String(t))",
                           arg=[FIND_ALL_JS, f"canvas.{css}", frame], timeout=30000)


def test_3d_view_frames_rotate_pick_and_url(page, url):
    """Two frames give different 3-D content; the view rotates; a click selects; the URL
    keeps the frame, player, camera and method across a reload."""
    _open(page, url, "?frame=3&player=2&camera=cam01&method=action", frame=3)
    page.wait_for_function("(f) => eval(f)('.wb-pose-caption').some(e => e.textContent.includes('track 2 '))",
                           arg=FIND_ALL_JS, timeout=20000)
    assert "cam01" in _text(page, ".wb-camera-caption") and "(action)" in _text(page, ".wb-pose-caption")
    _wait_gl(page, "wb-3d", 3)
    a, pa = _gl(page, "wb-3d"), _gl(page, "wb-pose")
    assert "proxy:2" in a[3] and "hull:2" in a[3]
    page.keyboard.press("ArrowRight")
    wait_frame(page, 4)
    _wait_gl(page, "wb-3d", 4)
    _wait_gl(page, "wb-pose", 4)
    b, pb = _gl(page, "wb-3d"), _gl(page, "wb-pose")
    assert a[0] != b[0] and pa[0] != pb[0]                     # new content, not only a new attribute
    box = page.locator("canvas.wb-3d").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(cx, cy)
    page.mouse.down()
    page.mouse.move(cx + 60, cy + 20, steps=4)
    page.mouse.up()
    page.wait_for_function("([f, az]) => eval(f)('canvas.wb-3d').some(c => c.dataset.azimuth !== az)",
                           arg=[FIND_ALL_JS, b[2]], timeout=10000)
    c = _gl(page, "wb-3d")
    assert c[0] != b[0] and c[1] == "4"                        # rotated: new pixels, same frame
    # a click on another player's hull or proxy selects it
    hit = page.evaluate("""(f) => { const c = eval(f)('canvas.wb-3d')[0];
        for (let y = 4; y < c.height; y += 6) for (let x = 4; x < c.width; x += 6) {
          const id = c.wbPick(x, y); if (id >= 0 && id !== 2) return [x, y, id]; }
        return null; }""", FIND_ALL_JS)
    assert hit is not None, "no other player under any pixel of the 3-D view"
    x, y, tid = hit
    page.mouse.click(box["x"] + x, box["y"] + y)             # the canvas is drawn at its CSS size
    page.wait_for_function("([f, id]) => eval(f)('.wb-pose-caption').some(e => e.textContent.includes('track ' + id + ' '))",
                           arg=[FIND_ALL_JS, tid], timeout=20000)
    page.wait_for_function("(id) => location.search.includes('player=' + id)", arg=tid, timeout=10000)
    q = page.evaluate("() => location.search")
    assert "frame=4" in q and "camera=cam01" in q and "method=action&" in q + "&"
    page.reload()
    wait_frame(page, 4, timeout_ms=60000)
    page.wait_for_function("([f, id]) => eval(f)('.wb-pose-caption').some(e => e.textContent.includes('track ' + id + ' '))",
                           arg=[FIND_ALL_JS, tid], timeout=20000)
    assert "cam01" in _text(page, ".wb-camera-caption")
    assert not page.errors


def test_key_press_and_playback_from_the_pre_sent_frames(page, url):
    """The server pre-sends the frames around the current one: a key press shows the next
    frame's picture and 3-D actors in the same JavaScript task (before any answer of the
    server could arrive), and playback runs in the page to the last frame."""
    _open(page, url)
    gens_js = "(f) => [eval(f)('img.wb-camera')[0].dataset.gen, ...eval(f)('canvas.wb-gl').map(c => c.dataset.gen)]"
    for attempt in range(3):
        page.wait_for_function("""(f) => { const i = eval(f)('img.wb-camera')[0]; const g = eval(f)('canvas.wb-gl');
            return i && +(i.dataset.buffered || 0) >= 5 && g.length === 2 && g.every(c => +(c.dataset.buffered || 0) >= 5); }""",
                               arg=FIND_ALL_JS, timeout=60000)
        ready = page.evaluate(gens_js, FIND_ALL_JS)
        r = page.evaluate("""(f) => { const i = eval(f)('img.wb-camera')[0], g = eval(f)('canvas.wb-gl'); const src = i.src;
            document.dispatchEvent(new KeyboardEvent('keydown', {key: 'ArrowRight', bubbles: true, composed: true}));
            return [i.src !== src, g.map(c => c.dataset.seek), window.__wbHub.target]; }""", FIND_ALL_JS)
        if r == [True, ["1", "1"], 1]:
            break
        # the one allowed miss: the server began a new generation around the key (a panel drawn
        # afresh on a loaded box asks for everything again, and the page drops the older
        # frames); the next frame of a settled generation must show at once
        page.wait_for_timeout(1500)
        after = page.evaluate(gens_js, FIND_ALL_JS)
        assert after != ready and attempt < 2, (r, ready, after)
        wait_frame(page, 1)
        page.keyboard.press("ArrowLeft")
        wait_frame(page, 0)
    wait_frame(page, 1)                            # and the server agrees
    page.wait_for_function("""(f) => eval(f)('img.wb-camera')[0].dataset.buffered >= 30""", arg=FIND_ALL_JS,
                           timeout=60000)        # the whole 30-frame demo is in the page
    shown = page.evaluate("""async (f) => { const i = eval(f)('img.wb-camera')[0]; const seen = new Set([i.src]);
        document.dispatchEvent(new KeyboardEvent('keydown', {key: ' ', bubbles: true, composed: true}));
        const t0 = performance.now();
        while (performance.now() - t0 < 4000 && i.dataset.frame !== '29') {
          await new Promise(r => requestAnimationFrame(r)); seen.add(i.src); }
        return [seen.size, i.dataset.frame]; }""", FIND_ALL_JS)
    assert shown[0] >= 3 and shown[1] == "29", shown
    wait_frame(page, 29)                           # the server heard where playback ended
    page.wait_for_function("(f) => eval(f)('.wb-timeline-info')[0].shadowRoot.textContent.includes('paused')",
                           arg=FIND_ALL_JS, timeout=20000)
    assert not page.errors


_OUTSIDE_JS = """(f) => { const W = window.innerWidth; const out = [];
  for (const e of eval(f)('button, select, input, canvas, img.wb-image, table, .bk-tab, .noUi-handle')) {
    const r = e.getBoundingClientRect();
    if (r.width === 0 && r.height === 0) continue;           // in a tab not shown
    if (e.classList.contains('bk-glyph')) continue;          // Bokeh's legend glyph sprites, drawn off the page
    if (r.right > W + 1 || r.left < -1)
      out.push((e.className || e.tagName) + ' ' + Math.round(r.left) + '..' + Math.round(r.right));
  }
  return [out, document.documentElement.scrollWidth, W]; }"""


@pytest.mark.parametrize("size", [(1280, 800), (1920, 1080)])
def test_layout_shows_every_control(browser, url, size):
    ctx = browser.new_context(viewport={"width": size[0], "height": size[1]})
    page = ctx.new_page()
    _open(page, url)
    _wait_gl(page, "wb-3d", 0)
    _wait_gl(page, "wb-pose", 0)
    out, scroll_w, w = page.evaluate(_OUTSIDE_JS, FIND_ALL_JS)
    SHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SHOTS / f"dashboard_{size[0]}x{size[1]}.png"))
    assert not out, f"outside the {w} px viewport: {out}"
    assert scroll_w <= w, f"the page scrolls sideways: {scroll_w} px wide in a {w} px window"
    table = page.locator("table.wb-table-one").bounding_box()
    assert table["x"] + table["width"] <= w and table["y"] < size[1], f"Table 1 not in view: {table}"
    ctx.close()


def test_a_clutter_track_has_no_proxy(page, url):
    """The demo's clutter blob (a low lump on the pitch, classed clutter) shows as a dimmed
    hull without a proxy; the players keep theirs; the track list says its class."""
    _open(page, url, "?frame=15", frame=15)
    _wait_gl(page, "wb-3d", 15)
    blob = page.locator("tr.wb-track-row", has_text="clutter")
    assert blob.count() == 1
    tid = blob.first.get_attribute("data-track")
    names = _gl(page, "wb-3d")[3].split()
    assert f"hull:{tid}" in names and f"proxy:{tid}" not in names
    assert sum(n.startswith("proxy:") for n in names) >= 3, names
    assert not page.errors


_CELLS_JS = """(f) => eval(f)('.wb-review-cell').map(c => [Number(c.dataset.track), Number(c.dataset.frame),
  c.dataset.judge, c.querySelector('img').src.length])"""


def test_review_grid_filters_and_opens_a_player_frame(page, url):
    """The review grid beside Table 1: a filter changes which crops it shows; a click on a
    cell opens that player-frame."""
    _open(page, url)
    page.locator(".bk-tab", has_text="Review").click()
    page.wait_for_function("(f) => eval(f)('.wb-review-cell').length > 0", arg=FIND_ALL_JS, timeout=60000)
    every = page.evaluate(_CELLS_JS, FIND_ALL_JS)
    judged = sorted({c[2] for c in every if c[2]})
    assert judged, "the demo's judge labelled no cell"
    assert all(c[3] > 1000 for c in every)                     # each cell shows a crop of the footage
    pick = judged[-1]
    page.locator(".wb-review-judge select").select_option(pick)
    page.wait_for_function("([f, n]) => eval(f)('.wb-review-cell').length !== n", arg=[FIND_ALL_JS, len(every)],
                           timeout=30000)
    kept = page.evaluate(_CELLS_JS, FIND_ALL_JS)
    assert kept and all(c[2] == pick for c in kept)
    assert {tuple(c[:2]) for c in kept} == {tuple(c[:2]) for c in every if c[2] == pick}
    tid, t = next((c[0], c[1]) for c in kept if c[1] != 0)
    page.locator(f".wb-review-cell[data-track='{tid}'][data-frame='{t}']").first.click()
    wait_frame(page, t, timeout_ms=30000)
    page.wait_for_function("([f, id]) => eval(f)('.wb-pose-caption').some(e => e.textContent.includes('track ' + id + ' '))",
                           arg=[FIND_ALL_JS, tid], timeout=20000)
    assert not page.errors


DEMO = os.environ.get("WB_DEMO_SESSION", "")


@pytest.mark.skipif(not DEMO, reason="WB_DEMO_SESSION (a `workbench demo` session folder) is not set")
def test_split_merge_and_two_undos_on_the_demo_session(browser, tmp_path):
    """On the full demo session (12 cameras, 100 frames; copied): a split, a merge of the
    pieces, each re-matched, then two undos back to the start, leave no error in the server
    log, on the page or in the status line, and the undo history goes 2, 1, 0."""
    root = tmp_path / "sessions"
    shutil.copytree(DEMO, root / "demo", symlinks=True, ignore=shutil.ignore_patterns(".session.lock"))
    log = tmp_path / "server.log"
    ctx = browser.new_context(viewport={"width": 1600, "height": 1000})
    page = ctx.new_page()
    page.errors = []
    page.on("pageerror", lambda e: page.errors.append(str(e)))

    def count():
        return int(page.locator("table.wb-tracks").get_attribute("data-count"))

    def wait_count(n):
        page.wait_for_function("([f, n]) => eval(f)('table.wb-tracks').some(e => e.dataset.count === String(n))",
                               arg=[FIND_ALL_JS, n], timeout=120000)

    def depth():
        return int(page.locator(".wb-undo-depth").get_attribute("data-depth"))

    with server(root / "demo", log=log, timeout=300) as (u, _):
        page.goto(u + "?frame=50", timeout=300000)
        wait_frame(page, 50, timeout_ms=300000)
        n0 = count()
        tid = int(page.locator(".wb-player-select select").evaluate("s => s.options[s.selectedIndex].text").split()[1])
        page.locator(".wb-split button").click()
        wait_count(n0 + 1)
        _wait_job_done(page, 300)
        newest = page.locator(".wb-undo-history li").first.inner_text()
        assert f"split track {tid} at frame 50" in newest, newest
        new = int(newest.rsplit("track", 1)[1].strip(" )"))
        page.locator(".wb-other-select select").select_option(label=f"track {new}")
        page.locator(".wb-merge button").click()
        wait_count(n0)
        _wait_job_done(page, 300)
        assert depth() == 2
        for want_count, want_depth in ((n0 + 1, 1), (n0, 0)):
            page.locator(".wb-undo button").click()
            wait_count(want_count)
            _wait_job_done(page, 300)
            page.wait_for_function("([f, d]) => eval(f)('.wb-undo-depth').some(e => e.dataset.depth === String(d))",
                                   arg=[FIND_ALL_JS, want_depth], timeout=30000)
        page.wait_for_function(
            "(f) => eval(f)('.wb-status-line').some(e => e.dataset.level !== 'danger')", arg=FIND_ALL_JS, timeout=10000)
    ctx.close()
    assert not page.errors, page.errors
    errors = server_errors(log.read_text())
    assert not errors, "\n".join(errors)[-3000:]


def test_cameras_tab_leaves_a_camera_out_and_takes_it_back(page, url, root):
    """The Cameras tab in the browser: the camera and frame of the URL, *leave out*, the row
    shown and kept in the session (the next reconstruct's), *use again*."""
    from workbench.reconstruct.exclusions import session_exclusions
    from workbench.session import open_session

    cam = open_session(root / "demo").camera_names[1]
    _open(page, url, f"?frame=5&camera={cam}", frame=5)
    page.get_by_text("Cameras", exact=True).click()
    page.locator(".wb-excl-add button").click()
    page.wait_for_function("([f]) => eval(f)('table.wb-excl').some(e => e.dataset.count === '1')",
                           arg=[FIND_ALL_JS], timeout=20000)
    rows = page.evaluate("([f]) => eval(f)('tr.wb-excl-row').map(e => e.textContent)", [FIND_ALL_JS])
    assert rows == [f"{cam}:5:6"], rows
    assert session_exclusions(open_session(root / "demo")) == (f"{cam}:5:6",)
    page.locator(".wb-excl-remove button").click()
    page.wait_for_function("([f]) => eval(f)('table.wb-excl').some(e => e.dataset.count === '0')",
                           arg=[FIND_ALL_JS], timeout=20000)
    assert session_exclusions(open_session(root / "demo")) == ()
    assert not page.errors, page.errors
