"""A rerun-style timeline: one lane per track under the timeline bar.

Each lane shows, over the frames of the sequence, where the track is observed (its colour),
bridged or held (pale), the key-pose detector's scissor hits (triangles, left / right
colours), the labels given for the current method (circles, one colour per label), the
frames where the automatic judge disagrees with the label (black crosses), the due frames
of the annotation pass (faint lines) and the frames of the logged track corrections (dashed
marks). A click on a lane seeks to that frame and selects that track. A frame step moves
only the cursor.
"""

from __future__ import annotations

import numpy as np
import panel as pn
from bokeh.events import Tap
from bokeh.models import ColumnDataSource, FixedTicker, HoverTool, Range1d, Span
from bokeh.plotting import figure

from workbench.dashboard.events import subscribe
from workbench.dashboard.scene import track_colour
from workbench.dashboard.widgets import BokehCursor

__all__ = ["TimelineLanes", "lane_data", "LABEL_COLOURS"]

LABEL_COLOURS = {"exact": "#2e7d32", "near": "#1565c0", "mirror": "#ef6c00", "miss": "#c62828"}
SIDE_COLOURS = {"left": "#1f77b4", "right": "#d62728"}


def _hex(c) -> str:
    r, g, b = (int(v) for v in c[:3])
    return f"#{r:02x}{g:02x}{b:02x}"


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) frame ranges, stop exclusive, of the True runs of ``mask`` (T,)."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.flatnonzero(np.diff(m.astype(np.int8)))
    return list(zip(d[::2].tolist(), d[1::2].tolist()))


def lane_data(model) -> dict:
    """What the lanes draw, from a :class:`DashboardModel`.

    Returns
    -------
    dict
        ``ids`` (lane order: lane k is track ``ids[k]``, top first), ``spans`` {left, right,
        lane, colour, alpha, what}, ``hits`` {x, lane, colour, side}, ``labels`` {x, lane,
        colour, label}, ``disagree`` {x, lane, judge, label}, ``due`` (frames),
        ``corrections`` {x, lane, what}.
    """
    from workbench.reconstruct.tracks import BRIDGED, HELD
    from workbench.session.annotations import due_frames

    tr = model.tracks
    out = {"ids": [], "spans": {k: [] for k in ("left", "right", "lane", "colour", "alpha", "what")},
           "hits": {k: [] for k in ("x", "lane", "colour", "side")},
           "labels": {k: [] for k in ("x", "lane", "colour", "label")},
           "disagree": {k: [] for k in ("x", "lane", "judge", "label")},
           "due": due_frames(model.timeline.n_frames, model.every), "corrections": {"x": [], "lane": [], "what": []}}
    if tr is None:
        return out
    ids = [int(i) for i in tr.ids]
    out["ids"] = ids
    lane = {tid: len(ids) - 1 - k for k, tid in enumerate(ids)}           # first track on top
    for p, tid in enumerate(ids):
        col = _hex(track_colour(tid))
        obs = tr.label[:, p] >= 0
        f = tr.flags[:, p]
        for mask, alpha, what in ((obs, 0.9, "observed"), (~obs & ((f & (BRIDGED | HELD)) > 0), 0.3, "bridged or held")):
            for a, b in _runs(mask):
                for k, v in (("left", a), ("right", b), ("lane", lane[tid]), ("colour", col), ("alpha", alpha),
                             ("what", f"track {tid} {what} {a}-{b - 1}" + (f" ({tr.kinds[p]})" if tr.kinds[p] != "player"
                                                                            else ""))):
                    out["spans"][k].append(v)
        kp = model.keypose(tid) if model.matches is not None else None
        for h in (kp or {}).get("hits", []):
            out["hits"]["x"].append(h["frame"] + 0.5)
            out["hits"]["lane"].append(lane[tid] + 0.2)
            out["hits"]["colour"].append(SIDE_COLOURS.get(h["side"], "#555"))
            out["hits"]["side"].append(h["side"])
    manual = {}
    for r in model.shared.annotations.rows(model.method):
        if r["track_id"] in lane:
            manual[(r["track_id"], r["t"])] = r["label"]
            out["labels"]["x"].append(r["t"] + 0.5)
            out["labels"]["lane"].append(lane[r["track_id"]] - 0.2)
            out["labels"]["colour"].append(LABEL_COLOURS.get(r["label"], "#555"))
            out["labels"]["label"].append(r["label"])
    j = model.shared.judge()
    for r in ((j or {}).get("methods") or {}).get(model.method, []):
        key = (r.get("track_id"), int(r.get("t", -1)))
        if key in manual and r.get("label") != manual[key]:
            out["disagree"]["x"].append(key[1] + 0.5)
            out["disagree"]["lane"].append(lane[key[0]] - 0.2)
            out["disagree"]["judge"].append(str(r.get("label")))
            out["disagree"]["label"].append(manual[key])
    try:
        from workbench.reconstruct.tracks import corrections

        log = corrections(model.session)
    except Exception:
        log = []
    for e in log:
        for who in (e.get("a"), e.get("b")):
            if who is None or int(who) not in lane:
                continue
            t = e.get("t")
            out["corrections"]["x"].append((int(t) if t is not None else 0) + 0.5)
            out["corrections"]["lane"].append(lane[int(who)])
            out["corrections"]["what"].append(str(e.get("description", e.get("kind", ""))))
    return out


class TimelineLanes:
    """The per-track lanes (:func:`lane_data`) as one Bokeh figure; redrawn on new data,
    annotations or method, the cursor moved on a frame step; a click seeks and selects."""

    def __init__(self, model, lane_px: int = 17):
        self.model = model
        self.lane_px = lane_px
        T = model.timeline.n_frames
        self.spans = ColumnDataSource({k: [] for k in ("left", "right", "bottom", "top", "lane", "colour", "alpha",
                                                       "what")})
        self.hits = ColumnDataSource({k: [] for k in ("x", "lane", "colour", "side")})
        self.labels = ColumnDataSource({k: [] for k in ("x", "lane", "colour", "label")})
        self.disagree = ColumnDataSource({k: [] for k in ("x", "lane", "judge", "label")})
        self.corr = ColumnDataSource({"x": [], "lane": [], "what": []})
        self.due = ColumnDataSource({"x": [], "y0": [], "y1": []})
        self.sel = ColumnDataSource({"left": [], "right": [], "bottom": [], "top": []})
        f = figure(height=60, sizing_mode="stretch_width", x_range=Range1d(0, T), y_range=Range1d(-0.5, 0.5),
                   tools="xpan,xwheel_zoom,reset", toolbar_location="right", min_border_left=70, min_border_top=4,
                   min_border_bottom=18)
        f.toolbar.logo = None
        f.quad(left="left", right="right", bottom="bottom", top="top", source=self.sel, fill_color="#ffb000",
               fill_alpha=0.18, line_alpha=0)
        f.segment(x0="x", x1="x", y0="y0", y1="y1", source=self.due, color="#999", alpha=0.35, line_width=1)
        r = f.quad(left="left", right="right", bottom="bottom", top="top", source=self.spans, fill_color="colour",
                   fill_alpha="alpha", line_alpha=0)
        f.scatter("x", "lane", source=self.hits, marker="triangle", size=8, color="colour")
        f.scatter("x", "lane", source=self.labels, marker="circle", size=7, color="colour", line_color="white")
        f.scatter("x", "lane", source=self.disagree, marker="x", size=9, color="black", line_width=2)
        f.scatter("x", "lane", source=self.corr, marker="dash", size=14, angle=np.pi / 2, color="#444", line_width=2)
        self.cursor = Span(location=0.5, dimension="height", line_color="#ff3b30", line_width=1.5, level="overlay")
        f.add_layout(self.cursor)
        f.add_tools(HoverTool(renderers=[r], tooltips=[("", "@what")]))
        f.xaxis.axis_label = None
        f.xaxis.major_label_text_font_size = "10px"
        f.yaxis.major_label_text_font_size = "10px"
        f.ygrid.grid_line_alpha = 0
        f.on_event(Tap, self._tap)
        self.fig = f
        self.pane = pn.pane.Bokeh(f, sizing_mode="stretch_width", css_classes=["wb-lanes"])
        # a key press moves the cursor in the browser before the server answers
        self.cursor_js = BokehCursor(spans=[[self.cursor.id, 0.5]], width=0, height=0, margin=0)
        self.panel = pn.Column(self.pane, self.cursor_js, sizing_mode="stretch_width")
        self._ids: list[int] = []
        subscribe(model.timeline, "frame", "lanes", self.update_frame, model.status)
        subscribe(model.timeline, "playing", "lanes", self.update_frame, model.status)
        subscribe(model, ("data", "annotations", "method"), "lanes", self.update, model.status)
        subscribe(model, "selected", "lanes", self.update_selected, model.status)

    def _tap(self, e) -> None:
        if e.x is None or e.y is None or not self._ids:
            return
        k = int(round(float(e.y)))
        tl = self.model.timeline
        tl.pause()
        if 0 <= k < len(self._ids):
            tid = self._ids[len(self._ids) - 1 - k]
            if tid != self.model.selected:
                self.model.select(tid)
        tl.set_frame(int(min(max(np.floor(e.x), 0), tl.n_frames - 1)))

    def update(self) -> None:
        d = lane_data(self.model)
        self._ids = d["ids"]
        n = max(1, len(d["ids"]))
        sp = dict(d["spans"])
        sp["bottom"] = [v - 0.36 for v in sp["lane"]]
        sp["top"] = [v + 0.36 for v in sp["lane"]]
        self.spans.data = sp
        self.hits.data = d["hits"]
        self.labels.data = d["labels"]
        self.disagree.data = d["disagree"]
        self.corr.data = d["corrections"]
        self.due.data = {"x": [t + 0.5 for t in d["due"]], "y0": [-0.5] * len(d["due"]), "y1": [n - 0.5] * len(d["due"])}
        f = self.fig
        f.y_range.start, f.y_range.end = -0.5, n - 0.5
        f.yaxis.ticker = FixedTicker(ticks=list(range(n)))
        f.yaxis.major_label_overrides = {len(d["ids"]) - 1 - k: f"track {tid}" for k, tid in enumerate(d["ids"])}
        f.height = 26 + self.lane_px * n
        self.update_selected()
        self.update_frame()

    def update_selected(self) -> None:
        ids, sel = self._ids, self.model.selected
        if sel in ids:
            k = len(ids) - 1 - ids.index(sel)
            self.sel.data = {"left": [0], "right": [self.model.timeline.n_frames], "bottom": [k - 0.5], "top": [k + 0.5]}
        else:
            self.sel.data = {"left": [], "right": [], "bottom": [], "top": []}

    def update_frame(self) -> None:
        """The cursor to the frame (not while the page plays: it moves the cursor itself;
        where playback stops, the ``playing`` event)."""
        if not self.model.timeline.playing:
            self.cursor.location = self.model.frame + 0.5
