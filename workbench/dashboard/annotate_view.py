"""Annotation: exact / near / mirror / miss for the selected player and frame, Table 1 of the
manual labels, agreement with the automatic judge, and "next unannotated"."""

from __future__ import annotations

import html
import math

import panel as pn

from workbench.dashboard.events import subscribe, while_playing
from workbench.dashboard.timeline_view import caption
from workbench.session.annotations import HIT_LABELS, LABELS

__all__ = ["AnnotateView"]

BUTTON = {"exact": ("1", "success"), "near": ("2", "primary"), "mirror": ("3", "warning"), "miss": ("0", "danger")}


def _pct(x) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.0f}%"


class AnnotateView:
    """The label of the selected player at this frame (redrawn on a frame step, a new
    selection, method, labels or data), the methods (new selection, method, data) and the
    tables (new method, labels or data)."""

    def __init__(self, model, width: int = 380):
        self.model = model
        self.width = width
        self.method = pn.widgets.RadioButtonGroup(label="method", options=model.methods or ["(no matches)"],
                                                  value=model.method if model.methods else "(no matches)",
                                                  color="default", width=width, css_classes=["wb-method"])
        self.buttons = {}
        for lab in LABELS:
            key, kind = BUTTON[lab]
            b = pn.widgets.Button(label=f"{key} {lab}", color=kind, width=86, css_classes=[f"wb-label-{lab}"])
            b.on_click(lambda e, lab=lab: self.label(lab))
            self.buttons[lab] = b
        self.next = pn.widgets.Button(label="next unannotated (n)", width=180, css_classes=["wb-next"])
        self.advance = pn.widgets.Checkbox(label="go to next after a label", value=False, width=180)
        self.clear = pn.widgets.Button(label="clear label", width=90)
        self.state = pn.pane.HTML("", width=width)
        self.table = pn.pane.HTML("", width=width, css_classes=["wb-table1"])
        self.agree = pn.pane.HTML("", width=width, css_classes=["wb-agreement"])
        self.method.param.watch(self._method, "value")
        self.next.on_click(lambda e: model.next_unannotated())
        self.clear.on_click(lambda e: model.clear_annotation())
        subscribe(model.timeline, "frame", "annotation", while_playing(model.timeline, self.update_state), model.status)
        # not while playing; where playback stops
        subscribe(model.timeline, "playing", "annotation", lambda: None if model.timeline.playing else self.update_state(),
                  model.status)
        subscribe(model, ("selected", "method", "data"), "annotation", self.update_methods, model.status)
        subscribe(model, ("selected", "method", "data", "annotations"), "annotation", self.update_state, model.status)
        subscribe(model, ("method", "data", "annotations"), "annotation", self.update_tables, model.status)
        self.panel = pn.Column(
            pn.pane.HTML("<b>Annotation</b> <span style='color:#666;font-size:12px'>of the selected player's proxy "
                         "for the method below</span>"),
            self.method, pn.Row(*self.buttons.values()), pn.Row(self.next, self.advance), self.clear, self.state,
            width=width + 10)
        # Table 1 (self.table) and the agreement with the judge (self.agree) are placed by the
        # page, where they stay visible

    def _method(self, e) -> None:
        if e.new in self.model.methods:
            self.model.set_method(e.new)

    def label(self, lab: str) -> None:
        """Label the selected player at this frame (button or key), then go on if asked."""
        self.model.annotate(lab)
        if self.advance.value:
            self.model.next_unannotated()

    def update_methods(self) -> None:
        ms = self.model.methods or ["(no matches)"]
        if list(self.method.options) != ms:
            self.method.options = ms
        v = self.model.method if self.model.methods else ms[0]
        if self.method.value != v:
            self.method.value = v

    def update_state(self) -> None:
        m = self.model
        st = m.annotation_status()
        t = m.frame
        lab = st["label"]
        if m.selected is None:
            text = "select a player"
        else:
            shown = (f"<b class='wb-current-label' data-label='{lab}'>{lab}</b>" if lab else
                     "<span class='wb-current-label' data-label='' style='color:#999'>no label</span>")
            judge = f" · judge: <b>{st['judge']}</b>" if st["judge"] else ""
            due = "" if st["is_due"] else f" <span style='color:#999'>(labels are due every {st['every']}th frame)</span>"
            text = f"track {m.selected} · frame {t} · {html.escape(st['method'])}: {shown}{judge}{due}"
        mine = f" (track {m.selected}: {st['selected_done']} of {st['selected_due']})" if m.selected is not None else ""
        prog = f"<div style='font-size:11px;color:#555'>pass: {st['done']} of {st['due']} due labels{mine}</div>"
        self.state.object = caption(text, t, "wb-annotation-caption") + prog
        for k, b in self.buttons.items():
            b.variant = "solid" if k == lab else "outline"

    def update_tables(self) -> None:
        m = self.model
        tab = m.table()
        head = "".join(f"<th>{h}</th>" for h in ("method", *LABELS[:3], "hit", "miss", "n", "hit %"))
        rows = []
        for meth, c in tab.items():
            bold = " style='font-weight:bold'" if meth == m.method else ""
            rows.append(f"<tr{bold}><td>{html.escape(meth)}</td>" + "".join(
                f"<td>{c[k]}</td>" for k in ("exact", "near", "mirror", "hit", "miss", "n")) +
                f"<td>{_pct(c['hit_rate'])}</td></tr>")
        self.table.object = ("<div style='font-size:12px;margin-top:4px'><b>Table 1, manual labels</b> "
                             f"(hit = {' + '.join(HIT_LABELS)})</div>"
                             "<table class='wb-table-one' style='font-size:12px;border-collapse:collapse;width:100%'>"
                             f"<tr style='background:#eef'>{head}</tr>{''.join(rows)}</table>")
        ag = m.agreement()
        if not ag:
            self.agree.object = ("<div style='font-size:12px;color:#777'>no automatic judge in this session "
                                 "(synthetic sessions: `workbench judge`)</div>")
            return
        head = "".join(f"<th>{h}</th>" for h in ("method", "both", "same label", "same hit/miss", "kappa"))
        rows = []
        for meth, a in ag.items():
            k = "-" if a["n"] == 0 or math.isnan(a["kappa"]) else f"{a['kappa']:.2f}"
            rows.append(f"<tr><td>{html.escape(meth)}</td><td>{a['n']}</td><td>{_pct(a['rate'])}</td>"
                        f"<td>{_pct(a['hit_rate'])}</td><td>{k}</td></tr>")
        self.agree.object = ("<div style='font-size:12px;margin-top:4px'><b>Agreement with the automatic judge</b></div>"
                             "<table class='wb-agree' style='font-size:12px;border-collapse:collapse;width:100%'>"
                             f"<tr style='background:#eef'>{head}</tr>{''.join(rows)}</table>")
