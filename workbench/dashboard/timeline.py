"""The frame stepper: the one timeline every panel of a tab follows (napari's ``dims``).

A plain model: the current frame, whether it is playing, and a loop range. Views bind to
it (a slider, buttons, keys) and subscribe to its ``frame`` event; nothing here knows a
widget or a clock: playback is the view calling :meth:`Timeline.tick` at the frame rate.

Examples
--------
>>> tl = Timeline(n_frames=60, rate_hz=25.0)
>>> seen = []
>>> tl.connect("frame", lambda frame, previous: seen.append(frame))
>>> _ = tl.step(); _ = tl.step(-2); tl.frame
0
>>> tl.set_loop(10, 12, enabled=True); tl.frame     # entering a loop moves into it
10
>>> [tl.tick() or tl.frame for _ in range(4)]       # playing wraps inside the loop
[11, 12, 10, 11]
>>> seen
[1, 0, 10, 11, 12, 10, 11]
"""

from __future__ import annotations

from workbench.dashboard.events import Observable

__all__ = ["Timeline"]


class Timeline(Observable):
    """Current frame, play state and loop range of a sequence.

    Parameters
    ----------
    n_frames : int
        T; frames are 0 .. T - 1.
    rate_hz : float
        Playback rate, frames per second.

    Events
    ------
    frame(frame, previous)
        The current frame changed.
    playing(playing)
        Play / pause.
    loop(start, stop, enabled)
        The loop range or its switch changed.
    """

    def __init__(self, n_frames: int, rate_hz: float = 25.0, frame: int = 0):
        super().__init__()
        if int(n_frames) < 1:
            raise ValueError(f"a timeline needs at least one frame, not {n_frames}")
        self.n_frames = int(n_frames)
        self.rate_hz = float(rate_hz)
        self.frame = min(max(int(frame), 0), self.n_frames - 1)
        self.playing = False
        self.loop_start, self.loop_stop = 0, self.n_frames - 1
        self.loop_enabled = False

    # -- reading ------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Seconds from the first frame."""
        return self.frame / self.rate_hz

    @property
    def range(self) -> tuple[int, int]:
        """(first, last) frame that stepping and playback stay in: the loop when enabled."""
        if self.loop_enabled:
            return self.loop_start, self.loop_stop
        return 0, self.n_frames - 1

    def clamp(self, t: int) -> int:
        return min(max(int(t), 0), self.n_frames - 1)

    # -- editing ------------------------------------------------------------------------
    def set_frame(self, t: int) -> bool:
        """Go to frame ``t`` (clamped to the sequence); True if it changed."""
        t = self.clamp(t)
        if t == self.frame:
            return False
        prev, self.frame = self.frame, t
        self._emit("frame", frame=t, previous=prev)
        return True

    def step(self, k: int = 1) -> bool:
        """Move ``k`` frames; wraps inside the loop when it is on, else stops at the ends."""
        lo, hi = self.range
        t = self.frame + int(k)
        if self.loop_enabled and not lo <= self.frame <= hi:
            t = lo if k >= 0 else hi
        elif self.loop_enabled:
            span = hi - lo + 1
            t = lo + (t - lo) % span
        return self.set_frame(min(max(t, lo), hi))

    def tick(self, n: int = 1) -> bool:
        """One playback step: ``n`` frames on (more than one when the display fell behind the
        clock: the stale frames are dropped, not queued); at the end the loop wraps, else
        playback stops.

        Returns whether playback goes on.
        """
        lo, hi = self.range
        if self.frame >= hi and not self.loop_enabled:
            self.pause()
            return False
        self.step(max(1, int(n)))
        if self.frame >= hi and not self.loop_enabled:
            self.pause()
            return False
        return self.playing

    def play(self) -> None:
        if not self.playing:
            lo, hi = self.range
            if self.frame >= hi and not self.loop_enabled:
                self.set_frame(lo)          # play from the start again
            self.playing = True
            self._emit("playing", playing=True)

    def pause(self) -> None:
        if self.playing:
            self.playing = False
            self._emit("playing", playing=False)

    def toggle(self) -> None:
        """Play when paused, pause when playing (the space key)."""
        self.pause() if self.playing else self.play()

    def set_loop(self, start: int, stop: int, enabled: bool | None = None) -> None:
        """Set the loop range (inclusive; swapped if reversed); entering it moves the frame inside."""
        a, b = sorted((self.clamp(start), self.clamp(stop)))
        self.loop_start, self.loop_stop = a, b
        if enabled is not None:
            self.loop_enabled = bool(enabled)
        self._emit("loop", start=a, stop=b, enabled=self.loop_enabled)
        if self.loop_enabled and not a <= self.frame <= b:
            self.set_frame(a)
