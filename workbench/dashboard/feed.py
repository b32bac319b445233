"""Which frames of a view's content the browser already has: the client-side frame buffer.

A view whose content is a picture or a set of 3-D actors per frame (the camera view, the
3-D view, the pose view) pre-sends the frames around the current one to the browser
(:meth:`~workbench.dashboard.widgets.FrameImage.send_frames`,
:meth:`~workbench.dashboard.webgl.GLView.send_frames`). A key press then shows the next
frame from the browser's buffer at once (the page's frame hub, ``HUB_JS``), and the
server's step only *cues* a frame the browser has (a few bytes) instead of sending its
content again. A :class:`Feed` is the server's record of what was sent: the frames, under
a generation that counts the changes of what the content shows besides the frame (a new
selection, camera, method or data: the browser drops an older generation's frames).

Examples
--------
>>> f = Feed()
>>> f.order(5, 10, playing=False)[:6]
[5, 6, 7, 4, 8, 9]
>>> f.order(5, 10, playing=True)
[5, 6, 7, 8, 9]
>>> f.sent.update({5, 6}); f.next(5, 10, playing=False)
7
>>> f.reset(); (f.gen, f.next(5, 10, playing=False))
(1, 5)
"""

from __future__ import annotations

__all__ = ["Feed", "PreSent"]


class Feed:
    """The frames of one view's content sent to the browser, under a generation.

    Attributes
    ----------
    gen : int
        Counts the changes of what the view shows besides the frame; frames sent under an
        older generation are stale (the browser drops them).
    sent : set of int
        Frames whose content went to the browser under ``gen``.
    info : dict
        Frame -> what the view keeps of a frame it made (its caption's figures...).
    """

    AHEAD = 40
    """Frames made ahead of the current one while playing (the browser's lead)."""

    def __init__(self):
        self.gen = 0
        self.sent: set[int] = set()
        self.info: dict = {}

    def reset(self) -> None:
        """What the view shows changed (selection, camera, method, data): a new generation."""
        self.gen += 1
        self.sent.clear()
        self.info.clear()

    def order(self, t: int, n_frames: int, playing: bool) -> list[int]:
        """Frames in the order they are wanted from frame ``t``: while playing, the next
        :attr:`AHEAD`; else the whole sequence outward, two frames ahead for one behind."""
        T = int(n_frames)
        t = min(max(int(t), 0), T - 1)
        if playing:
            return list(range(t, min(T, t + self.AHEAD + 1)))
        out, a, b = [t], t + 1, t - 1
        while a < T or b >= 0:
            for _ in range(2):
                if a < T:
                    out.append(a)
                    a += 1
            if b >= 0:
                out.append(b)
                b -= 1
        return out

    def next(self, t: int, n_frames: int, playing: bool) -> int | None:
        """The first wanted frame not yet sent, or None."""
        return next((f for f in self.order(t, n_frames, playing) if f not in self.sent), None)


class PreSent:
    """What a view that pre-sends its frames (through ``self.feed``, a :class:`Feed`) does
    when the browser reports one missing: the camera, 3-D and pose views. The view has
    ``model`` (its ``frame``), ``changed()`` (a new generation, everything sent again) and
    ``update()`` (show the current frame); it registers ``self._missing`` with its
    widget's ``on_missing``."""

    def _missing(self, t: int | None) -> None:
        """The browser was cued a frame it does not have (None: its buffer is new): send it."""
        if t is None:
            self.changed()
            return
        self.feed.sent.discard(t)
        if t == self.model.frame:
            self.update()
