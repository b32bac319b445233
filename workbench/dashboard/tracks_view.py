"""The track list, player selection and track corrections (merge, split, swap, delete, undo)."""

from __future__ import annotations

import html

import panel as pn

from workbench.dashboard.events import subscribe, while_playing

__all__ = ["TracksView"]


def _hex(rgb) -> str:
    r, g, b = (int(c) for c in rgb)
    return f"#{r:02x}{g:02x}{b:02x}"


class TracksView:
    """The track list (redrawn on a frame step, a new selection or method, new labels or data)
    and the re-match progress (on the model's ``job`` event and new data)."""

    def __init__(self, model, width: int = 380):
        self.model = model
        self.width = width
        self.players = pn.widgets.Select(label="selected player", options={}, width=170,
                                         css_classes=["wb-player-select"])
        self.other = pn.widgets.Select(label="other track (B)", options={}, width=170, css_classes=["wb-other-select"])
        self.merge = pn.widgets.Button(label="merge B into selected", width=180, css_classes=["wb-merge"])
        self.split = pn.widgets.Button(label="split at this frame", width=180, css_classes=["wb-split"])
        self.swap = pn.widgets.Button(label="swap with B from here", width=180, css_classes=["wb-swap"])
        self.delete = pn.widgets.Button(label="delete selected", width=180, color="danger",
                                        css_classes=["wb-delete"])
        self.undo = pn.widgets.Button(label="undo", width=180, css_classes=["wb-undo"], disabled=True)
        # every correction undo can go back through, newest first (the tracks document's log)
        self.history = pn.pane.HTML("", width=width - 190, css_classes=["wb-undo-history"])
        # the selected track's class: the classifier's, or the analyst's override (saved, undoable)
        self.klass = pn.widgets.Select(label="class of the selected track", options={}, width=250,
                                       css_classes=["wb-class-select"])
        self.klass.param.watch(self._set_class, "value")
        self.progress = pn.indicators.Progress(value=-1, active=False, width=width - 20, height=12, visible=False,
                                               css_classes=["wb-progress"])
        self.job = pn.pane.HTML("", width=width, css_classes=["wb-job"])
        self.table = pn.pane.HTML("", width=width, css_classes=["wb-track-table"])
        self._lock = False
        self.players.param.watch(self._pick, "value")
        self.merge.on_click(lambda e: self._do("merge"))
        self.split.on_click(lambda e: self._do("split"))
        self.swap.on_click(lambda e: self._do("swap"))
        self.delete.on_click(lambda e: self._do("delete"))
        self.undo.on_click(lambda e: self._undo())
        subscribe(model.timeline, "frame", "tracks", while_playing(model.timeline, self.update_list), model.status)
        # not while playing; where playback stops
        subscribe(model.timeline, "playing", "tracks", lambda: None if model.timeline.playing else self.update_list(),
                  model.status)
        subscribe(model, ("selected", "method", "data", "annotations"), "tracks", self.update_list, model.status)
        subscribe(model, "data", "job", self.update_job, model.status)
        subscribe(model, "job", "job", self.update_job, model.status, with_info=True)
        self.panel = pn.Column(
            pn.pane.HTML("<b>Tracks</b> <span style='color:#666;font-size:12px'>(bold: selected; ? = no hull "
                         "this frame)</span>"),
            pn.Row(self.players, self.other), self.table,
            pn.Row(self.merge, self.split), pn.Row(self.swap, self.delete), pn.Row(self.undo, self.history), self.klass,
            self.progress, self.job, width=width + 10)

    def _pick(self, e) -> None:
        if self._lock or e.new is None:
            return
        self.model.select(int(e.new))

    def _do(self, kind: str) -> None:
        m = self.model
        b = self.other.value
        try:
            m.correct(kind, None, None if b is None else int(b))
        except (ValueError, KeyError, IndexError) as err:
            m.status(f"{kind}: {err}", "danger")

    def _set_class(self, e) -> None:
        if self._lock or e.new is None:
            return
        m = self.model
        cl = m.class_of(m.selected) if m.selected is not None else None
        want = None if e.new == "auto" else str(e.new)
        if cl is not None and want == cl.override:
            return
        try:
            m.set_class(want)
        except (ValueError, KeyError) as err:
            m.status(f"class: {err}", "danger")

    def _undo(self) -> None:
        try:
            self.model.undo()
        except ValueError as err:
            self.model.status(str(err), "warning")

    def update_list(self) -> None:
        """The track list at the current frame and the selectors (after a step, a correction, a re-match)."""
        m = self.model
        rows = m.track_rows()
        self._lock = True
        try:
            opts = {f"track {r['id']}" + ("" if r["kind"] == "player" else f" ({r['kind']})"): r["id"] for r in rows}
            if self.players.options != opts:
                self.players.options = opts
            if self.players.value != m.selected:
                self.players.value = m.selected
            others = {k: v for k, v in opts.items() if v != m.selected}
            if self.other.options != others:
                keep = self.other.value if self.other.value in others.values() else None
                self.other.options = others
                self.other.value = keep if keep is not None else (next(iter(others.values())) if others else None)
            sel = next((r for r in rows if r["selected"]), None)
            if sel is not None and sel["class_auto"] is not None:
                auto = f"auto ({sel['class_auto']}: {sel['class_reason']})"[:60]
                kopts = {auto: "auto", "player": "player", "ball": "ball", "clutter": "clutter"}
                if self.klass.options != kopts:
                    self.klass.options = kopts
                self.klass.value = sel["class_override"] or "auto"
                self.klass.disabled = False
            else:
                self.klass.options, self.klass.disabled = {"-": None}, True
        finally:
            self._lock = False
        head = ("<tr style='background:#eef'><th></th><th>id</th><th>class</th><th>this frame</th><th>obs.</th>"
                "<th>merged</th>"
                f"<th>matched ({html.escape(m.method)})</th><th>label</th></tr>")
        body = []
        for r in rows:
            style = "font-weight:bold;background:#fff6cc" if r["selected"] else ("color:#999" if r["kind"] != "player"
                                                                                  else "")
            klass = r["kind"] + ("*" if r.get("class_override") else "")
            body.append(
                f"<tr class='wb-track-row' data-track='{r['id']}' style='{style}'>"
                f"<td><span style='display:inline-block;width:11px;height:11px;background:{_hex(r['colour'])};"
                f"border-radius:2px'></span></td><td>{r['id']}</td><td class='wb-class'>{klass}</td>"
                f"<td>{r['at_frame']}</td><td>{r['observed']}</td>"
                f"<td>{r['merged']}</td><td>{html.escape(str(r['matched']))}</td><td>{r['label'] or ''}</td></tr>")
        n = len(rows)
        self.table.object = (f"<div style='max-height:230px;overflow-y:auto'><table class='wb-tracks' data-count='{n}' "
                             "style='font-size:12px;border-collapse:collapse;width:100%'>"
                             f"{head}{''.join(body)}</table></div>"
                             f"<div style='font-size:11px;color:#666'>{n} tracks · frame {m.frame}</div>")
        self.split.label = f"split at frame {m.frame}"
        self.swap.label = f"swap with B from {m.frame}"
        u = m.can_undo
        self.undo.disabled = u is None
        self.undo.label = "undo" if u is None else f"undo: {u[:40]}"
        self.undo.description = u or "nothing to undo"
        h = m.undo_history
        items = "".join(f"<li>{html.escape(d)}</li>" for d in h[:8]) + ("<li>…</li>" if len(h) > 8 else "")
        self.history.object = (f"<div class='wb-undo-depth' data-depth='{len(h)}' style='font-size:11px;color:#555'>"
                               + (f"{len(h)} to undo, newest first:<ol style='margin:0;padding-left:16px;"
                                  f"max-height:64px;overflow-y:auto'>{items}</ol>" if h else "nothing to undo")
                               + "</div>")

    def update_job(self, info: dict | None = None) -> None:
        info = info or self.model.shared.job.snapshot()
        st = info["state"]
        if st == "running":
            self.progress.visible = True
            self.progress.active = True
            if info["total"] > 1:
                self.progress.value = int(100 * info["done"] / max(info["total"], 1))
            else:
                self.progress.value = -1
            self.job.object = (f"<div class='wb-job-state' data-state='running' style='font-size:12px;color:#1f5fbf'>"
                               f"{html.escape(info['message'])} · {info['done']} of {info['total']} · "
                               f"{info['elapsed_s']:.0f} s</div>")
        else:
            self.progress.visible = False
            self.progress.active = False
            colour = "#b00020" if st == "failed" else "#2e7d32"
            self.job.object = (f"<div class='wb-job-state' data-state='{st}' style='font-size:12px;color:{colour}'>"
                               f"{html.escape(info['message'])}</div>") if info["message"] else \
                f"<div class='wb-job-state' data-state='{st}'></div>"
