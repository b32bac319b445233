"""The timeline bar: play / pause / step buttons, the frame slider, the loop range."""

from __future__ import annotations

import panel as pn

from workbench.dashboard.events import Gate, subscribe

__all__ = ["TimelineView", "caption"]


def caption(text: str, t: int, css: str = "") -> str:
    """A panel caption that also marks the frame it shows (``span.wb-frame[data-frame]``)."""
    return (f'<div class="wb-caption {css}" style="font-size:12px;color:#333;margin:0 0 2px 0">'
            f'<span class="wb-frame" data-frame="{int(t)}"></span>{text}</div>')


class TimelineView:
    """Widgets bound to a :class:`~workbench.dashboard.timeline.Timeline` (both ways).

    Shows the timeline's state after each of its ``frame``, ``playing`` and ``loop`` events.
    """

    def __init__(self, model):
        self.model = model
        tl = model.timeline
        T = tl.n_frames
        self.first = pn.widgets.Button(label="|◀◀", width=54, description="first frame of the range")
        self.prev = pn.widgets.Button(label="◀", width=44, description="previous frame (←)")
        self.play = pn.widgets.Button(label="play", width=84, color="primary", description="play / pause (space)",
                                      css_classes=["wb-play"])
        self.next = pn.widgets.Button(label="▶", width=44, description="next frame (→)")
        self.last = pn.widgets.Button(label="▶▶|", width=54, description="last frame of the range")
        self.slider = pn.widgets.IntSlider(label="frame", start=0, end=max(T - 1, 1), value=tl.frame, width=420,
                                           disabled=T < 2, css_classes=["wb-slider"])
        self.loop = pn.widgets.Checkbox(label="loop", value=tl.loop_enabled, width=60)
        self.loop_range = pn.widgets.IntRangeSlider(label="loop range", start=0, end=max(T - 1, 1),
                                                    value=(tl.loop_start, tl.loop_stop), width=260)
        self.info = pn.pane.HTML(self._info(), width=250, css_classes=["wb-timeline-info"])
        self.first.on_click(lambda e: tl.set_frame(tl.range[0]))
        self.last.on_click(lambda e: tl.set_frame(tl.range[1]))
        self.prev.on_click(lambda e: (tl.pause(), tl.step(-1)))
        self.next.on_click(lambda e: (tl.pause(), tl.step(1)))
        self.play.on_click(lambda e: tl.toggle())
        self.slider.param.watch(lambda e: tl.set_frame(e.new), "value_throttled" if False else "value")
        self.loop.param.watch(lambda e: tl.set_loop(*self.loop_range.value, enabled=e.new), "value")
        self.loop_range.param.watch(lambda e: tl.set_loop(*e.new), "value")
        # while playing, nothing (each rewrite lays the page out again in the browser, up to
        # half a second on a loaded box: the page writes the frame number, the play state and
        # the button's label itself); every change when paused, and where playback stops
        self._gate = Gate(tl)
        subscribe(tl, "frame", "timeline", lambda: self.sync() if self._gate() else None, model.status)
        tl.connect("playing", lambda playing: None if playing else self.sync())
        tl.connect("loop", lambda start, stop, enabled: self.sync())
        self.panel = pn.FlexBox(self.first, self.prev, self.play, self.next, self.last, self.slider, self.info,
                                self.loop, self.loop_range, flex_wrap="wrap", sizing_mode="stretch_width",
                                css_classes=["wb-timeline"],
                            styles={"background": "#f3f4f6", "border-radius": "4px", "padding": "2px 4px"})

    def _info(self) -> str:
        tl = self.model.timeline
        state = "playing" if tl.playing else "paused"
        return (f'<div style="font-size:14px;padding-top:6px"><b class="wb-frame-number" data-frame="{tl.frame}">'
                f'frame {tl.frame}</b> / {tl.n_frames - 1} &nbsp; {tl.time_s:.2f} s &nbsp;'
                f'<span class="wb-play-state" style="color:#666">{state}</span></div>')

    def sync(self) -> None:
        """Show the timeline's state (after every frame change, play / pause, loop change)."""
        tl = self.model.timeline
        if self.slider.value != tl.frame:
            self.slider.value = tl.frame
        # the label while playing is the page's ("pause"); the server's stays "play"
        if self.loop.value != tl.loop_enabled:
            self.loop.value = tl.loop_enabled
        if tuple(self.loop_range.value) != (tl.loop_start, tl.loop_stop):
            self.loop_range.value = (tl.loop_start, tl.loop_stop)
        self.info.object = self._info()
