"""Matching panels for the selected player: Psi, the emission crop with Viterbi paths
(the paper's Figure 6), and the key-pose score lambda(t) with the detector's hits.

Bokeh figures whose data sources the model fills; a frame step moves only the frame
markers and the emission crop's window (the track's whole emission matrix is sent once
per player and method, with each frame's window: a key press moves the markers and the
window in the browser, :class:`~workbench.dashboard.widgets.BokehCursor`, before the
server answers).
"""

from __future__ import annotations

import numpy as np
import panel as pn
from bokeh.events import Tap
from bokeh.models import (
    ColorBar,
    ColumnDataSource,
    CustomJSHover,
    CustomJSTickFormatter,
    FixedTicker,
    HoverTool,
    LinearColorMapper,
    Range1d,
    Span,
)
from bokeh.palettes import Viridis256
from bokeh.plotting import figure

from workbench.dashboard.events import Gate, subscribe
from workbench.dashboard.timeline_view import caption
from workbench.dashboard.widgets import BokehCursor

__all__ = ["MatchingView", "METHOD_COLOURS"]

METHOD_COLOURS = {"shape": "#7f7f7f", "action": "#1f77b4", "action+pose": "#d62728", "action+pose+smooth": "#ff7f0e"}
SIDE_COLOURS = {"left": "#1f77b4", "right": "#d62728"}
PALETTE = list(reversed(Viridis256))


def _fig(title, width, height, **kw):
    f = figure(title=title, width=width, height=height, tools="pan,wheel_zoom,box_zoom,reset",
               toolbar_location="right", **kw)
    f.title.text_font_size = "12px"
    f.toolbar.logo = None
    f.min_border_left = 50
    return f


def _legend_above(fig) -> None:
    """A one-line legend above the plot, where it hides no data."""
    leg = fig.legend[0]
    leg.orientation = "horizontal"
    leg.label_text_font_size = "11px"
    leg.spacing = 4
    leg.padding = 1
    leg.glyph_width = 14
    leg.margin = 0
    leg.border_line_alpha = 0
    fig.add_layout(leg, "above")


class MatchingView:
    """Psi, the emission crop and lambda of the selected player: refilled for a new player,
    method or data (:meth:`update_track`), the markers moved on a frame step (:meth:`update_frame`)."""

    def __init__(self, model, width: int = 520):
        self.model = model
        self.width = width
        self.note = pn.pane.HTML("", width=width)
        self.cap = pn.pane.HTML("", width=width)
        # --- Psi
        self.psi_src = ColumnDataSource({"image": [np.zeros((1, 1), np.float32)], "dw": [1], "dh": [1]})
        self.psi_labels = ColumnDataSource({"labels": [""], "s0": [0]})
        self.psi_path = ColumnDataSource({"x": [], "y": []})
        self.psi_mapper = LinearColorMapper(palette=PALETTE, low=0, high=1)
        f = _fig("Psi: symmetric KLD of track frames (rows) to library states (columns); bright = similar",
                 width, 310, x_range=Range1d(0, 1), y_range=Range1d(0, 1))
        psi_img = f.image(image="image", x=0, y=0, dw="dw", dh="dh", source=self.psi_src, color_mapper=self.psi_mapper)
        f.add_layout(ColorBar(color_mapper=self.psi_mapper, width=8, title="KLD (nats)", title_text_font_size="10px",
                              major_label_text_font_size="10px", padding=2), "right")
        f.line("x", "y", source=self.psi_path, color="#ff2fd0", line_width=1.5, alpha=0.9,
               legend_label="matched path (current method)")
        _legend_above(f)
        self.psi_span = Span(location=0.5, dimension="width", line_color="#ff3b30", line_width=1.5, level="overlay")
        f.add_layout(self.psi_span)
        state_fmt = CustomJSHover(args={"src": self.psi_labels},
                                  code="const i = Math.floor(value) - src.data.s0[0]; return src.data.labels[i] ?? '';")
        frame_fmt = CustomJSHover(code="return String(Math.floor(value));")
        f.add_tools(HoverTool(tooltips=[("frame", "$y{custom}"), ("state", "$x{custom}"), ("KLD", "@image{0.000}")],
                              formatters={"$x": state_fmt, "$y": frame_fmt}, renderers=[psi_img]))
        f.yaxis.axis_label = "track frame"
        f.xaxis.axis_label = "library state (clip)"
        self.psi_fig = f
        # --- emission crop
        self.em_src = ColumnDataSource({"image": [np.zeros((1, 1), np.float32)], "x": [0], "y": [0], "dw": [1],
                                        "dh": [1]})
        self.em_labels = ColumnDataSource({"labels": [""], "s0": [0]})
        self.em_mapper = LinearColorMapper(palette=list(reversed(PALETTE)), low=-10, high=0)
        g = _fig("Emission crop (log e) with each method's Viterbi path", width, 290,
                 x_range=Range1d(0, 1), y_range=Range1d(0, 1))
        em_img = g.image(image="image", x="x", y="y", dw="dw", dh="dh", source=self.em_src, color_mapper=self.em_mapper)
        g.add_layout(ColorBar(color_mapper=self.em_mapper, width=8, title="log e", title_text_font_size="10px",
                              major_label_text_font_size="10px", padding=2), "right")
        self.em_paths = {}
        for meth, col in METHOD_COLOURS.items():
            src = ColumnDataSource({"x": [], "y": []})
            dash = "dashed" if meth == "shape" else "solid"
            g.line("x", "y", source=src, color=col, line_width=2.2 if meth == "action+pose" else 1.6,
                   line_dash=dash, legend_label=meth)
            self.em_paths[meth] = src
        # one source per side with a fixed legend label (a legend_field over changing data
        # made BokehJS draw legend entries for rows that no longer exist)
        self.em_sc = {}
        for side, col in SIDE_COLOURS.items():
            src = ColumnDataSource({"x": [], "y": [], "x1": []})
            g.segment(x0="x", y0="y", x1="x1", y1="y", source=src, color=col, alpha=0.35, line_width=1)
            g.scatter("x", "y", source=src, marker="triangle", size=9, color=col, legend_label=f"{side} scissor state")
            self.em_sc[side] = src
        self.em_span = Span(location=0.5, dimension="height", line_color="black", line_width=1, line_dash="dotted",
                            level="overlay")
        g.add_layout(self.em_span)
        _legend_above(g)
        em_state = CustomJSHover(args={"src": self.em_labels},
                                 code="const i = Math.floor(value) - src.data.s0[0]; return src.data.labels[i] ?? '';")
        g.add_tools(HoverTool(tooltips=[("frame", "$x{custom}"), ("state", "$y{custom}"), ("log e", "@image{0.00}")],
                              formatters={"$y": em_state, "$x": frame_fmt}, renderers=[em_img]))
        g.xaxis.axis_label = "track frame"
        g.yaxis.axis_label = "library state (clip:frame)"
        # states as clip:frame, not raw indices
        g.yaxis.formatter = CustomJSTickFormatter(args={"src": self.em_labels}, code=(
            "const i = Math.round(tick) - src.data.s0[0]; const l = src.data.labels[i]; return l === undefined ? '' : l;"))
        g.yaxis.major_label_text_font_size = "10px"
        self.em_fig = g
        # --- lambda
        self.lam_src = ColumnDataSource({"x": [], "y": []})
        h = _fig("Key-pose score lambda(t) and the detector's hits", width, 195)
        h.line("x", "y", source=self.lam_src, color="#333", line_width=1.5)
        self.hit_src = {}
        for side, col in SIDE_COLOURS.items():
            src = ColumnDataSource({"x": [], "y": []})
            h.scatter("x", "y", source=src, size=9, color=col, legend_label=f"{side} hit")
            self.hit_src[side] = src
        self.lam_span = Span(location=0, dimension="height", line_color="#ff3b30", line_width=1.5, level="overlay")
        h.add_layout(self.lam_span)
        h.add_tools(HoverTool(tooltips=[("frame", "@x"), ("lambda", "@y{0.00}")]))
        _legend_above(h)
        h.xaxis.axis_label = "track frame"
        h.yaxis.axis_label = "nats"
        self.lam_fig = h
        # a click on a plot seeks: Psi's rows and the other two's x axis are track frames
        f.on_event(Tap, lambda e: self._seek(e.y))
        g.on_event(Tap, lambda e: self._seek(e.x))
        h.on_event(Tap, lambda e: self._seek(e.x + 0.5))
        self.panes = [pn.pane.Bokeh(f, css_classes=[c]) for f, c in
                      ((self.psi_fig, "wb-psi"), (self.em_fig, "wb-emission"), (self.lam_fig, "wb-lambda"))]
        self.cursor = BokehCursor(spans=[[self.psi_span.id, 0.5], [self.lam_span.id, 0.0]],
                                  width=0, height=0, margin=0)
        self.panel = pn.Column(pn.pane.HTML("<b>Matching of the selected player</b>"), self.note, *self.panes,
                               self.cap, self.cursor, width=width + 10)
        self._track = None
        self._table = None                 # per frame: the emission crop's window (t0, t1, s0, s1, low, high)
        self._titles = None
        self._gate = Gate(model.timeline)          # the caption and title: not while playing
        subscribe(model.timeline, "frame", "matching", self.update_frame, model.status)
        subscribe(model.timeline, "playing", "matching", self.update_frame, model.status)
        subscribe(model, ("selected", "method", "data"), "matching", self.update_track, model.status)
        subscribe(model, ("selected", "method", "data"), "matching", self.update_frame, model.status)

    # ------------------------------------------------------------------ updates

    def update_track(self) -> None:
        """New player, method or matches: refill Psi and lambda."""
        m = self.model
        psi = m.psi()
        have = psi is not None
        for p in self.panes:
            p.visible = have
        if not have:
            note = self.model.shared.matches_entry()[2]
            if m.tracks is None:
                note = "no tracks in this session yet (run `workbench reconstruct`)"
            elif m.selected is None:
                note = "select a player"
            elif m.matches is not None and not note:
                note = f"track {m.selected} has no match yet" + (
                    " (re-matching)" if m.shared.job.running else "")
            self.note.object = f'<div style="color:#8a5a00;font-size:13px">{note}</div>'
            self._track = None
            return
        note = m.shared.matches_entry()[2]
        self.note.object = f'<div style="color:#8a5a00;font-size:12px">{note}</div>' if note else ""
        K = psi["kld"]
        T, S = K.shape
        lo, hi = np.nanpercentile(K, [1, 99]) if K.size else (0, 1)
        self.psi_mapper.low, self.psi_mapper.high = float(lo), float(max(hi, lo + 1e-6))
        self.psi_src.data = {"image": [np.array(K, np.float32, order="C", copy=True)], "dw": [S], "dh": [T]}
        self.psi_labels.data = {"labels": psi["state_labels"], "s0": [0] * len(psi["state_labels"])}
        self.psi_fig.x_range.start, self.psi_fig.x_range.end = 0, S
        self.psi_fig.y_range.start, self.psi_fig.y_range.end = 0, T
        cs = psi["clip_start"]
        centres = [(cs[i] + cs[i + 1]) / 2 for i in range(len(cs) - 1)]
        self.psi_fig.xaxis.ticker = FixedTicker(ticks=centres)
        self.psi_fig.xaxis.major_label_overrides = {c: lab for c, lab in zip(centres, psi["clip_labels"])}
        self.psi_fig.xaxis.major_label_orientation = 0.6
        self.psi_fig.title.text = (f"Psi of track {psi['track_id']}: KLD of track frames (rows) to library states; "
                                   "bright = similar")
        path = psi["paths"].get(m.method)
        if path is not None:
            self.psi_path.data = {"x": (path + 0.5).tolist(), "y": (np.arange(T) + 0.5).tolist()}
        kp = m.keypose()
        lam = np.asarray(kp["lambda"], float)
        self.lam_src.data = {"x": list(range(len(lam))), "y": lam.tolist()}
        for side, src in self.hit_src.items():
            hs = [h for h in kp["hits"] if h["side"] == side and 0 <= h["frame"] < len(lam)]
            src.data = {"x": [h["frame"] for h in hs], "y": [float(lam[h["frame"]]) for h in hs]}
        self.lam_fig.title.text = f"Key-pose score lambda(t) of track {psi['track_id']}: {len(kp['hits'])} hits"
        self._track = psi["track_id"]
        self._emission()

    def _emission(self) -> None:
        """The selected track's whole emission matrix with every method's path and the
        library's scissor states, and each frame's crop window: a frame step moves the window."""
        m = self.model
        full = m.emission_full()
        if full is None:
            self._table = self._titles = None
            self.cursor.emission = {}
            return
        E = full["log_e"]
        T, S = E.shape
        self.em_src.data = {"image": [np.array(E.T, np.float32, order="C", copy=True)], "x": [0], "y": [0],
                            "dw": [T], "dh": [S]}
        self.em_labels.data = {"labels": full["state_labels"], "s0": [0] * len(full["state_labels"])}
        x = (np.arange(T) + 0.5).tolist()
        for meth, src in self.em_paths.items():
            p = full["paths"].get(meth)
            src.data = {"x": x, "y": (np.asarray(p) + 0.5).tolist()} if p is not None else {"x": [], "y": []}
        for side, src in self.em_sc.items():
            sc = [st for st, d in full["scissors"] if d == side]
            src.data = {"x": [0.25] * len(sc), "y": [st + 0.5 for st in sc], "x1": [T] * len(sc)}
        table, titles = [], []
        for t in range(T):
            cr = m.emission_crop(None, t)
            crop = cr["log_e"]
            finite = crop[np.isfinite(crop)]
            lo = float(np.percentile(finite, 2)) if finite.size else -10.0
            hi = float(finite.max()) if finite.size else 0.0
            table.append([cr["t0"], cr["t1"], cr["s0"], cr["s1"], lo, max(hi, lo + 1e-6)])
            titles.append(f"Emission crop ({cr['emission_method']}, log e), frames {cr['t0']}-{cr['t1']}, "
                          f"states {cr['state_labels'][0]}..{cr['state_labels'][-1]}")
        self._table, self._titles = table, titles
        g = self.em_fig
        self.cursor.emission = {"x_range": g.x_range.id, "y_range": g.y_range.id, "mapper": self.em_mapper.id,
                                "span": self.em_span.id, "title": g.title.id,
                                "scissors": [src.id for src in self.em_sc.values()], "table": table, "titles": titles}

    def _seek(self, frame) -> None:
        if frame is None or not np.isfinite(frame):
            return
        tl = self.model.timeline
        tl.pause()
        tl.set_frame(int(min(max(np.floor(frame), 0), tl.n_frames - 1)))

    def update_frame(self) -> None:
        """Frame step: move the markers, recrop the emission (not while the page plays: it
        moves them itself; where playback stops, the ``playing`` event)."""
        m = self.model
        t = m.frame
        if m.timeline.playing:
            return
        if self._track is None:
            self.cap.object = caption(f"frame {t}", t, "wb-matching-caption")
            return
        self.psi_span.location = t + 0.5
        self.lam_span.location = t
        if self._table is not None and 0 <= t < len(self._table):
            t0, t1, s0, s1, lo, hi = self._table[t]
            self.em_mapper.low, self.em_mapper.high = lo, hi
            for src in self.em_sc.values():
                n = len(src.data["y"])
                src.data = {"x": [t0 + 0.25] * n, "y": src.data["y"], "x1": [t1 + 1] * n}
            self.em_fig.x_range.start, self.em_fig.x_range.end = t0, t1 + 1
            self.em_fig.y_range.start, self.em_fig.y_range.end = s0, s1 + 1
            self.em_span.location = t + 0.5
        if not self._gate():
            return
        if self._titles is not None and 0 <= t < len(self._titles):
            self.em_fig.title.text = self._titles[t]
        st = m.matched_state(self._track, t)
        mats = m.shared.track_matrices(self._track)
        pending = (" · <span class='wb-pending' style='color:#8a5a00'>previous match: re-match pending</span>"
                   if mats is not None and mats.get("pending") else "")
        self.cap.object = caption(f"frame {t} · track {self._track} matched <b>{m.state_label(st)}</b> "
                                  f"({m.method}){pending} · hover the matrices for clip and frame", t,
                                  "wb-matching-caption")
