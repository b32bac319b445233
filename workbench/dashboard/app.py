"""The dashboard page: every panel of one tab, driven by one model and one timeline.

:func:`make_app` returns the function the Panel server calls for every new browser tab:
it resolves ``?session=NAME`` under the sessions root (refusing anything outside it),
opens (or reuses) the :class:`~workbench.dashboard.shared.SharedSession`, and lays out
the panels around a :class:`~workbench.dashboard.model.DashboardModel`. A refused path,
a missing or malformed session, or any failure while building the page gives an error
page that says what is wrong, never a traceback (that goes to the server's log).

Every view subscribes itself to the model's events it shows; the page sets the model's
and the timeline's ``batch`` to Panel's ``hold()``, so all updates of one event (a frame
step) reach the browser as one message.
"""

from __future__ import annotations

import html
import os
import sys
import threading
import time
import traceback

import panel as pn
from panel.io import hold

from workbench.dashboard.roots import NotASession, Refused, SessionRoot
from workbench.errors import DataError

__all__ = ["make_app", "Dashboard", "error_page", "TIMING"]

TIMING = bool(os.environ.get("WB_DASH_TIMING"))
"""``WB_DASH_TIMING=1`` in the server's environment: each key's time goes to the server's log."""

CSS = """
.wb-header h2 { margin: 2px 0; font-size: 18px; }
table.wb-tracks td, table.wb-tracks th, table.wb-table-one td, table.wb-table-one th,
table.wb-agree td, table.wb-agree th { padding: 1px 5px; border-bottom: 1px solid #e3e3e3; text-align: left; }
"""


def _post(doc, callback) -> bool:
    """Run ``callback`` on ``doc``'s next tick, from another thread; False when the document
    is gone (its tab closed or reloaded: Bokeh tears a destroyed document's callback manager
    down, and adding to it raises AttributeError), so a pre-sending thread stops quietly."""
    try:
        doc.add_next_tick_callback(callback)
    except (AttributeError, RuntimeError):
        return False
    return True


def error_page(title: str, message: str, root: SessionRoot | None = None) -> pn.viewable.Viewable:
    """A page that says what is wrong (and lists the sessions that can be opened)."""
    items = ""
    if root is not None:
        try:
            names = root.sessions()
        except OSError:
            names = []
        if names:
            links = "".join(f"<li><a href='?session={html.escape(n)}'>{html.escape(n)}</a></li>" for n in names)
            items = f"<p>Sessions under the sessions root:</p><ul>{links}</ul>"
    body = (f"<div class='wb-error' style='font-family:sans-serif;max-width:900px'>"
            f"<h2 class='wb-error-title'>{html.escape(title)}</h2>"
            f"<pre class='wb-error-message' style='white-space:pre-wrap;background:#fff3f3;border:1px solid #e0b4b4;"
            f"padding:10px;border-radius:4px'>{html.escape(message)}</pre>{items}</div>")
    return pn.Column(pn.pane.HTML(body, sizing_mode="stretch_width"), sizing_mode="stretch_width")


class Dashboard:
    """All panels of one tab over a :class:`DashboardModel`."""

    def __init__(self, shared, root: SessionRoot | None = None, author: str = "", args: dict | None = None):
        from workbench.dashboard.annotate_view import AnnotateView
        from workbench.dashboard.camera_view import CameraView
        from workbench.dashboard.exclusions_view import ExclusionsView
        from workbench.dashboard.matching_view import MatchingView
        from workbench.dashboard.model import DashboardModel
        from workbench.dashboard.review import ReviewView
        from workbench.dashboard.timeline_lanes import TimelineLanes
        from workbench.dashboard.timeline_view import TimelineView
        from workbench.dashboard.tracks_view import TracksView
        from workbench.dashboard.view3d import PoseView, SceneView
        from workbench.dashboard.widgets import KeyListener

        self.model = m = DashboardModel(shared, author=author, prefetch=True)
        m.batch = m.timeline.batch = hold      # one event's panel updates: one message to the browser
        self.root = root
        restored = self._restore(args or {})   # ?frame=&player=&camera=&method= before the views draw
        # each view subscribes to the model's events it shows
        self.timeline = TimelineView(m)
        self.lanes = TimelineLanes(m)
        self.camera = CameraView(m)
        self.scene = SceneView(m)
        self.pose = PoseView(m)
        self.matching = MatchingView(m)
        self.tracks = TracksView(m)
        self.exclusions = ExclusionsView(m)
        self.annotate = AnnotateView(m)
        self.review = ReviewView(m)
        self.keys = KeyListener(width=0, height=0, margin=0)
        self.keys.on_key(self._key)
        self.keys.follow(m.timeline)            # what a key press predicts from, in the browser
        # the pre-sending of frames to the browser's buffers (:meth:`_fill`)
        self._filling = False
        self._fill_lock = threading.Lock()
        self._fill_slots = threading.Semaphore(self.FILL_IN_FLIGHT)
        self._making: set = set()
        self._fill_pause = 0.0                  # after a failure, no pre-sending until then (perf_counter s)
        self.status = pn.pane.HTML("", sizing_mode="stretch_width", css_classes=["wb-status"])
        self.header = pn.pane.HTML(self._header(), sizing_mode="stretch_width", css_classes=["wb-header"])
        self._doc = None
        self._status_at = None                  # when the status line was written (time.time s)
        # the page's own parts: the header, the status line, the playback clock
        m.connect("data", lambda: self._update_header())
        # the frame, player, camera and method go to the URL (a link or a reload restores them)
        m.timeline.connect("frame", lambda frame, previous: None if m.timeline.playing else self._url())
        m.timeline.connect("playing", lambda playing: None if playing else self._url())
        for ev in ("selected", "camera", "method"):
            m.connect(ev, lambda **info: self._url())
        m.connect("status", self._status)
        m.connect("job", self._job)
        # 1280 to 1920 px: three fixed-width columns that wrap as the window narrows (the
        # matching panels go below at 1280 px, Table 1 stays beside the camera); the side column holds tracks and annotation
        # as tabs under Table 1, which stays in view
        left = pn.Column(self.camera.panel, pn.Row(self.scene.panel, self.pose.panel), width=740,
                         css_classes=["wb-left"])
        self.side = pn.Tabs(("Tracks", self.tracks.panel), ("Annotate", self.annotate.panel),
                            ("Review", self.review.panel), ("Cameras", self.exclusions.panel), dynamic=False,
                            css_classes=["wb-side-tabs"], width=400)
        # the review grid draws only while its tab is shown
        self.side.param.watch(lambda e: self.review.set_active(e.new == 2), "active")
        side = pn.Column(self.annotate.table, self.side, pn.layout.Divider(), self.annotate.agree, width=410,
                         css_classes=["wb-side"])
        main = pn.FlexBox(left, side, self.matching.panel, flex_wrap="wrap", align_content="flex-start",
                          align_items="flex-start", sizing_mode="stretch_width", css_classes=["wb-main"])
        self.panel = pn.Column(
            pn.pane.HTML(f"<style>{CSS}</style>", width=0, height=0, margin=0),
            self.keys, self.header, self.timeline.panel, self.lanes.panel, self.status, main,
            css_classes=["wb-dashboard"], styles={"font-family": "sans-serif"}, sizing_mode="stretch_width")
        m.refresh()                             # every view draws itself
        if restored:
            self._status(restored, "warning")

    # ------------------------------------------------------------------ the URL

    URL_KEYS = ("frame", "player", "camera", "method")

    def _restore(self, args: dict) -> str:
        """Apply ``frame``, ``player``, ``camera`` and ``method`` of the page's query; returns
        what could not be applied ("" when all could)."""
        m = self.model
        bad = []

        def get(k):
            v = args.get(k)
            if not v:
                return None
            v = v[0]
            return (v.decode("utf-8", "replace") if isinstance(v, bytes) else str(v)).strip()

        v = get("frame")
        if v is not None:
            if v.isdigit() and int(v) < m.timeline.n_frames:
                m.timeline.set_frame(int(v))
            else:
                bad.append(f"frame {v!r} (0..{m.timeline.n_frames - 1})")
        v = get("player")
        if v is not None:
            if v.lstrip("-").isdigit() and int(v) in m.track_ids:
                m.select(int(v))
            else:
                bad.append(f"player {v!r} (tracks {m.track_ids})")
        v = get("camera")
        if v is not None:
            try:
                m.set_camera(int(v) if v.isdigit() else v)
            except (KeyError, ValueError, IndexError):
                bad.append(f"camera {v!r}")
        v = get("method")
        if v is not None:
            if v in m.methods:
                m.set_method(v)
            else:
                bad.append(f"method {v!r} ({', '.join(m.methods) or 'none matched'})")
        return ("the link's " + "; ".join(bad) + " cannot be shown: showing the defaults") if bad else ""

    def _url(self) -> None:
        """Write the tab's frame, player, camera and method into the page's URL (no reload)."""
        loc = pn.state.location if self._doc is not None else None
        if loc is None:
            return
        m = self.model
        q = {"frame": m.frame, "camera": m.session.camera_names[m.camera], "method": m.method}
        if m.selected is not None:
            q["player"] = m.selected
        try:
            loc.update_query(**{k: str(v) for k, v in q.items()})
        except Exception as e:           # the URL is a convenience: never break a step for it
            print(f"URL update failed: {type(e).__name__}: {e}", file=sys.stderr)

    # ------------------------------------------------------------------ the page's own parts

    def _header(self) -> str:
        m = self.model
        s = m.session
        tr = m.tracks
        n_tr = 0 if tr is None else tr.n_tracks
        mat = m.shared.matches_entry()
        mtxt = f"matched by {', '.join(m.methods)}" if mat[1] is not None else html.escape(mat[2])
        others = ""
        if self.root is not None:
            names = [n for n in self.root.sessions() if n != self.root.name_of(s.path)]
            if names:
                others = " · other sessions: " + ", ".join(
                    f"<a href='?session={html.escape(n)}'>{html.escape(n)}</a>" for n in names[:8])
        keys = "keys: ← → step · space play/pause · 1 exact · 2 near · 3 mirror · 0 miss · n next unannotated"
        return (f"<div class='wb-header'><h2>workbench · session <span class='wb-session-name'>{html.escape(s.name)}</span>"
                f"</h2><div style='font-size:12px;color:#444'>{s.n_frames} frames at {s.rate_hz:g} Hz · "
                f"{s.n_cameras} cameras · {n_tr} tracks · {mtxt}{others}</div>"
                f"<div style='font-size:11px;color:#777'>{keys}</div></div>")

    def _update_header(self) -> None:
        try:
            self.header.object = self._header()
        except Exception as e:
            traceback.print_exc(file=sys.stderr)
            self._status(f"header: {type(e).__name__}: {e}", "danger")

    STATUS_S = 15.0
    """Seconds a status line stays before it clears (a stale message misleads)."""

    def _status(self, text: str, level: str = "info") -> None:
        colour = {"success": "#2e7d32", "warning": "#8a5a00", "danger": "#b00020"}.get(level, "#333")
        self._status_at = time.time() if text else None
        self.status.object = (f"<div class='wb-status-line' data-level='{level}' style='font-size:13px;"
                              f"color:{colour};min-height:18px'>{html.escape(text)}</div>")

    def _job(self, info: dict) -> None:
        """A re-match that ends replaces the status line (an error from mid re-match is stale then)."""
        if info.get("state") == "done":
            self._status(info.get("message", "re-match done"), "success")
        elif info.get("state") == "failed":
            self._status(info.get("message", "re-match failed"), "danger")

    # ------------------------------------------------------------------ input

    def _key(self, key: str, n: int = 1, at: int | None = None) -> None:
        from workbench.session.annotations import KEYS

        t0 = time.perf_counter()
        tl = self.model.timeline
        with hold():
            if at is not None and key in ("at", "end", " ", "play"):
                tl.set_frame(at)                    # where the page's playback is
                if key == "end":
                    tl.pause()
                if key == "play":                   # the page plays from ``at`` already
                    tl.play()
                if key == " ":
                    self.model.key(key, n)
            elif key in ("at", "end"):
                pass
            elif key in KEYS:
                self.annotate.label(KEYS[key])
            else:
                self.model.key(key, n)
            t1 = time.perf_counter()
        if TIMING:        # the step's time in Python, and with its message made (on leaving hold)
            print(f"wb-timing key {key!r} x{n}: views {1000 * (t1 - t0):.1f} ms, with the message "
                  f"{1000 * (time.perf_counter() - t0):.1f} ms", file=sys.stderr, flush=True)
        self._kick()

    # ------------------------------------------------------------------ the browser's frame buffers

    FILL_IN_FLIGHT = 2
    """Frames made by the pre-sending thread and not yet sent by the document's loop."""

    def _kick(self) -> None:
        """Start the pre-sending of frames the browser does not have yet (:meth:`_fill`),
        unless it is running."""
        with self._fill_lock:
            if self._doc is None or self._filling or time.perf_counter() < self._fill_pause:
                return
            self._filling = True
        threading.Thread(target=self._fill, name="wb-presend", daemon=True).start()

    def _want(self):
        """(view, frame, gen) the browser's buffers want next, the nearest first; or None."""
        tl = self.model.timeline
        views = (self.camera, self.scene, self.pose)
        order = views[0].feed.order(tl.frame, tl.n_frames, tl.playing)
        for f in order:
            for v in views:
                if f not in v.feed.sent and (v, f, v.feed.gen) not in self._making:
                    return v, f, v.feed.gen
        return None

    def _fill(self) -> None:
        """The pre-sending thread: make the next wanted frames of the camera, 3-D and pose
        views (:meth:`CameraView.make`... which only read the model) and hand each to the
        document's loop, which sends it to the browser's buffer (``deliver``); at most
        :attr:`FILL_IN_FLIGHT` made and not yet sent. Ends when every wanted frame is there
        (the next step, tick or poll starts it again)."""
        doc = self._doc
        try:
            while True:
                job = self._want()
                if job is None:
                    return
                if not self._fill_slots.acquire(timeout=10):
                    return                        # the page is gone (nothing was sent)
                v, f, gen = job
                self._making.add(job)
                try:
                    t1 = time.perf_counter()
                    made = v.make(f)
                    if TIMING:
                        print(f"wb-timing made {type(v).__name__} frame {f}: {1000 * (time.perf_counter() - t1):.1f} ms",
                              file=sys.stderr, flush=True)
                except Exception as e:           # a frame that cannot be made: say so, retry later
                    traceback.print_exc(file=sys.stderr)
                    self._making.discard(job)
                    self._fill_slots.release()
                    self._fill_pause = time.perf_counter() + 5.0
                    _post(doc, lambda e=e, f=f: self._status(f"pre-sending frame {f}: {type(e).__name__}: {e}", "danger"))
                    return

                def deliver(v=v, f=f, gen=gen, made=made, job=job):
                    try:
                        v.deliver(f, gen, made)
                    finally:
                        self._making.discard(job)
                        self._fill_slots.release()
                if not _post(doc, deliver):
                    return                        # the tab closed: its document is gone
        except Exception:                        # anything else: said in the server's log
            traceback.print_exc(file=sys.stderr)
        finally:
            with self._fill_lock:
                self._filling = False

    def start(self) -> None:
        """Attach to the current Bokeh document: playback timer and the poll for outside changes."""
        self._doc = pn.state.curdoc
        pn.state.add_periodic_callback(self._poll, period=700)
        self._kick()

    def _poll(self) -> None:
        # a cheap check every period; the panel updates, when there is something new, run as
        # a next-tick callback of the document, like a user event
        if self._status_at is not None and time.time() - self._status_at > self.STATUS_S:
            self._status("")
        if self._doc is not None and self.model.pending():
            self._doc.add_next_tick_callback(self._poll_now)
        self._kick()                    # after a new selection, camera, method or data: pre-send again

    def _poll_now(self) -> None:
        try:
            self.model.poll()
        except Exception as e:
            traceback.print_exc(file=sys.stderr)
            self._status(f"refresh: {type(e).__name__}: {e}", "danger")


def make_app(root: SessionRoot, default: str | None = None):
    """The function the Panel server calls for every new tab.

    Parameters
    ----------
    root : SessionRoot
        Only sessions under it are opened.
    default : str, optional
        The session shown without ``?session=``.
    """
    from workbench.dashboard.registry import shared_session

    def app():
        args = pn.state.session_args or {}
        raw = args.get("session", [default.encode() if default else b""])[0]
        name = raw.decode("utf-8", "replace") if isinstance(raw, bytes) else str(raw)
        pn.state.curdoc.title = f"workbench · {name}" if name else "workbench"
        if not name:
            return error_page("No session given", "Open a session with ?session=NAME.", root)
        try:
            path = root.resolve(name)
        except Refused as e:
            return error_page("Refused", f"{e}. The dashboard opens only sessions under its sessions root.", root)
        except NotASession as e:
            return error_page("No such session", str(e), root)
        try:
            shared = shared_session(path)
        except DataError as e:
            return error_page("This session cannot be opened", str(e), root)
        except Exception as e:
            traceback.print_exc(file=sys.stderr)
            return error_page("This session cannot be opened", f"{type(e).__name__}: {e}", root)
        try:
            d = Dashboard(shared, root=root, author=f"tab-{id(pn.state.curdoc):x}", args=args)
            d.start()
            return d.panel
        except Exception as e:
            traceback.print_exc(file=sys.stderr)
            return error_page("The dashboard could not be built for this session", f"{type(e).__name__}: {e}", root)

    return app
