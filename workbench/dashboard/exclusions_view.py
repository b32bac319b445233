"""The *Cameras* tab: the analyst leaves a camera out of a range of frames (and takes it back).

What :meth:`~workbench.dashboard.model.DashboardModel.exclude_camera` keeps in the session
(``camera_exclusions``, :mod:`~workbench.reconstruct.exclusions`): the dashboard's part of
issue 18's per-camera, per-frame-range exclusion, beside ``reconstruct --exclude`` and a
parameter file's ``[reconstruct] exclude``. The hull is carved again by the next
``workbench run``; the tab says so.
"""

from __future__ import annotations

import html

import panel as pn

from workbench.dashboard.events import subscribe
from workbench.errors import DataError

__all__ = ["ExclusionsView"]


class ExclusionsView:
    """A camera, a frame range (stop exclusive; it starts at the frame shown), *leave out*;
    the kept exclusions, one to pick and *use again*."""

    def __init__(self, model, width: int = 380):
        self.model = model
        s = model.session
        T = model.timeline.n_frames
        self.camera = pn.widgets.Select(label="camera", options=list(s.camera_names), width=120,
                                        value=s.camera_names[model.camera], css_classes=["wb-excl-camera"])
        self.frames = pn.widgets.IntRangeSlider(label="frames (stop exclusive)", start=0, end=T, step=1,
                                                value=(model.frame, min(T, model.frame + 1)), width=width - 140,
                                                css_classes=["wb-excl-frames"])
        self.leave_out = pn.widgets.Button(label="leave out", width=120, css_classes=["wb-excl-add"])
        self.kept = pn.widgets.Select(label="kept exclusions", options=[], width=200, css_classes=["wb-excl-kept"])
        self.use_again = pn.widgets.Button(label="use again", width=120, css_classes=["wb-excl-remove"])
        self.table = pn.pane.HTML("", width=width, css_classes=["wb-excl-table"])
        self.leave_out.on_click(lambda e: self._leave_out())
        self.use_again.on_click(lambda e: self._use_again())
        subscribe(model, ("exclusions", "data"), "cameras", self.update, model.status)
        subscribe(model, "camera", "cameras", self._follow_camera, model.status)
        subscribe(model.timeline, "frame", "cameras", self._follow_frame, model.status)
        self.panel = pn.Column(
            pn.pane.HTML("<b>Camera exclusions</b> <span style='color:#666;font-size:12px'>(a camera left out "
                         "of frames; kept in the session, used by the next reconstruct)</span>"),
            pn.Row(self.camera, self.frames), self.leave_out, pn.Row(self.kept, self.use_again), self.table,
            width=width + 10)
        self.update()

    def _follow_camera(self) -> None:
        self.camera.value = self.model.session.camera_names[self.model.camera]

    def _follow_frame(self) -> None:
        a, b = self.frames.value
        if b - a <= 1:                              # a one-frame range moves with the frame shown
            f = self.model.frame
            self.frames.value = (f, min(self.frames.end, f + 1))

    def _leave_out(self) -> None:
        a, b = (int(v) for v in self.frames.value)
        try:
            self.model.exclude_camera(self.camera.value, a, b)
        except (DataError, KeyError, IndexError) as err:
            self.model.status(f"leave out: {err}", "danger")

    def _use_again(self) -> None:
        if self.kept.value is None:
            self.model.status("no exclusion picked", "warning")
            return
        try:
            self.model.include_camera(self.kept.value)
        except (DataError, KeyError) as err:
            self.model.status(f"use again: {err}", "danger")

    def update(self) -> None:
        """The kept exclusions, in the selector and the table."""
        try:
            have = list(self.model.exclusions)
        except DataError as err:
            have = []
            self.model.status(str(err), "danger")
        self.kept.options = have
        self.kept.value = have[-1] if have else None
        self.use_again.disabled = not have
        rows = "".join(f"<tr class='wb-excl-row'><td>{html.escape(e)}</td></tr>" for e in have)
        note = (f"{len(have)} kept; carve again with <code>workbench run {html.escape(str(self.model.session.path))}"
                "</code>" if have else "none kept: the camera check alone decides")
        self.table.object = (f"<table class='wb-excl' data-count='{len(have)}' style='font-size:12px'>{rows}</table>"
                             f"<div style='font-size:11px;color:#666'>{note}</div>")
