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
import sys
import time
import traceback

import panel as pn
from panel.io import hold

from workbench.dashboard.roots import NotASession, Refused, SessionRoot
from workbench.errors import DataError

__all__ = ["make_app", "Dashboard", "error_page"]

CSS = """
.wb-header h2 { margin: 2px 0; font-size: 18px; }
table.wb-tracks td, table.wb-tracks th, table.wb-table-one td, table.wb-table-one th,
table.wb-agree td, table.wb-agree th { padding: 1px 5px; border-bottom: 1px solid #e3e3e3; text-align: left; }
"""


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

    def __init__(self, shared, root: SessionRoot | None = None, author: str = ""):
        from workbench.dashboard.annotate_view import AnnotateView
        from workbench.dashboard.camera_view import CameraView
        from workbench.dashboard.matching_view import MatchingView
        from workbench.dashboard.model import DashboardModel
        from workbench.dashboard.timeline_view import TimelineView
        from workbench.dashboard.tracks_view import TracksView
        from workbench.dashboard.view3d import PoseView, SceneView
        from workbench.dashboard.widgets import KeyListener

        self.model = m = DashboardModel(shared, author=author, prefetch=True)
        m.batch = m.timeline.batch = hold      # one event's panel updates: one message to the browser
        self.root = root
        # each view subscribes to the model's events it shows
        self.timeline = TimelineView(m)
        self.camera = CameraView(m)
        self.scene = SceneView(m)
        self.pose = PoseView(m)
        self.matching = MatchingView(m)
        self.tracks = TracksView(m)
        self.annotate = AnnotateView(m)
        self.keys = KeyListener(width=0, height=0, margin=0)
        self.keys.on_key(self._key)
        self.status = pn.pane.HTML("", sizing_mode="stretch_width", css_classes=["wb-status"])
        self.header = pn.pane.HTML(self._header(), sizing_mode="stretch_width", css_classes=["wb-header"])
        self._doc = None
        # the page's own parts: the header, the status line, the playback clock
        m.connect("data", lambda: self._update_header())
        m.connect("status", self._status)
        m.timeline.connect("playing", self._playing)
        # 1280 to 1920 px: three fixed-width columns that wrap as the window narrows (the
        # matching panels go below at 1280 px, Table 1 stays beside the camera); the side column holds tracks and annotation
        # as tabs, Table 1 always visible below them
        left = pn.Column(self.camera.panel, pn.Row(self.scene.panel, self.pose.panel), width=740,
                         css_classes=["wb-left"])
        self.side = pn.Tabs(("Tracks", self.tracks.panel), ("Annotate", self.annotate.panel), dynamic=False,
                            css_classes=["wb-side-tabs"], width=400)
        side = pn.Column(self.side, pn.layout.Divider(), self.annotate.tables, width=410, css_classes=["wb-side"])
        main = pn.FlexBox(left, side, self.matching.panel, flex_wrap="wrap", align_content="flex-start",
                          align_items="flex-start", sizing_mode="stretch_width", css_classes=["wb-main"])
        self.panel = pn.Column(
            pn.pane.HTML(f"<style>{CSS}</style>", width=0, height=0, margin=0),
            self.keys, self.header, self.timeline.panel, self.status, main,
            css_classes=["wb-dashboard"], styles={"font-family": "sans-serif"}, sizing_mode="stretch_width")
        m.refresh()                             # every view draws itself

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

    def _status(self, text: str, level: str = "info") -> None:
        colour = {"success": "#2e7d32", "warning": "#8a5a00", "danger": "#b00020"}.get(level, "#333")
        self.status.object = (f"<div class='wb-status-line' data-level='{level}' style='font-size:13px;"
                              f"color:{colour};min-height:18px'>{html.escape(text)}</div>")

    # ------------------------------------------------------------------ input

    def _key(self, key: str) -> None:
        from workbench.session.annotations import KEYS

        with hold():
            if key in KEYS:
                self.annotate.label(KEYS[key])
            else:
                self.model.key(key)

    def _playing(self, playing: bool) -> None:
        if playing and self._doc is not None:
            self._doc.add_timeout_callback(self._tick, 1)

    def _tick(self) -> None:
        tl = self.model.timeline
        if not tl.playing:
            return
        t0 = time.perf_counter()
        go = tl.tick()
        if go and self._doc is not None:
            spent = 1000 * (time.perf_counter() - t0)
            self._doc.add_timeout_callback(self._tick, max(5, int(1000 / tl.rate_hz - spent)))

    def start(self) -> None:
        """Attach to the current Bokeh document: playback timer and the poll for outside changes."""
        self._doc = pn.state.curdoc
        pn.state.add_periodic_callback(self._poll, period=700)

    def _poll(self) -> None:
        # a cheap check every period; the panel updates, when there is something new, run as
        # a next-tick callback of the document, like a user event
        if self._doc is not None and self.model.pending():
            self._doc.add_next_tick_callback(self._poll_now)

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
            d = Dashboard(shared, root=root, author=f"tab-{id(pn.state.curdoc):x}")
            d.start()
            return d.panel
        except Exception as e:
            traceback.print_exc(file=sys.stderr)
            return error_page("The dashboard could not be built for this session", f"{type(e).__name__}: {e}", root)

    return app
