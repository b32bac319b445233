"""A minimal observable: named events with connected callbacks (napari's EventedModel, small).

Views connect themselves to the events they show (:meth:`Observable.connect`, or
:func:`subscribe` to report a failing view on the model's status line instead of
breaking the others); the page only sets :attr:`Observable.batch` so that all updates of
one event reach the browser as one message.
"""

from __future__ import annotations

import contextlib
import sys
import traceback
from collections.abc import Callable

__all__ = ["Observable", "subscribe"]


class Observable:
    """Mixin: ``connect(name, callback)`` and ``_emit(name, **info)``.

    Callbacks run synchronously, in connection order, with the info as keyword arguments,
    inside one :attr:`batch` context per event; those connected with ``last=True`` run
    after it (background work that should not delay the views' message to the browser).

    Attributes
    ----------
    batch : callable
        Returns the context manager every event's callbacks run in (default: none; the
        dashboard page sets Panel's ``hold``, so one event is one message to the browser).

    Examples
    --------
    >>> class Counter(Observable):
    ...     def __init__(self):
    ...         super().__init__()
    ...         self.n = 0
    ...     def bump(self):
    ...         self.n += 1
    ...         self._emit("n", value=self.n)
    >>> c = Counter(); seen = []
    >>> c.connect("n", lambda value: seen.append(("last", value)), last=True)
    >>> c.connect("n", lambda value: seen.append(value))
    >>> c.bump(); c.bump(); seen
    [1, ('last', 1), 2, ('last', 2)]
    """

    def __init__(self):
        self._callbacks: dict[str, list[Callable]] = {}
        self._last: dict[str, list[Callable]] = {}
        self.batch: Callable[[], contextlib.AbstractContextManager] = contextlib.nullcontext

    def connect(self, name: str, callback: Callable, last: bool = False) -> None:
        """Call ``callback(**info)`` on every ``name`` event (after all others, outside the
        :attr:`batch`, if ``last``)."""
        (self._last if last else self._callbacks).setdefault(name, []).append(callback)

    def disconnect(self, name: str, callback: Callable) -> None:
        for d in (self._callbacks, self._last):
            cbs = d.get(name, [])
            if callback in cbs:
                cbs.remove(callback)

    def _emit(self, event: str, /, **info) -> None:
        cbs, after = list(self._callbacks.get(event, ())), list(self._last.get(event, ()))
        if cbs:
            with self.batch():
                for cb in cbs:
                    cb(**info)
        for cb in after:                # outside the batch: after the views' updates have gone out
            cb(**info)


def subscribe(source: Observable, events, what: str, fn: Callable, report: Callable | None = None,
              with_info: bool = False, last: bool = False) -> None:
    """Connect ``fn()`` to each of ``events`` of ``source``, guarded.

    Parameters
    ----------
    source : Observable
        The model or timeline.
    events : str or iterable of str
        Event names; ``fn`` is called without the event's info.
    what : str
        The view's name, in the message of a failure.
    fn : callable
        What the view does on the event (redraws itself): ``fn()``, or ``fn(**info)``
        with ``with_info``.
    report : callable, optional
        ``report(text, level)`` for a failure (the model's status line); without it the
        failure propagates. The traceback goes to stderr (the server's log) when reported.
    with_info : bool
        Pass the event's info to ``fn``.
    last : bool
        Run after the callbacks connected without ``last`` (:meth:`Observable.connect`).
    """
    def on_event(**info):
        try:
            fn(**info) if with_info else fn()
        except Exception as e:          # a view that fails says so; the others go on
            if report is None:
                raise
            traceback.print_exc(file=sys.stderr)
            report(f"{what}: {type(e).__name__}: {e}", "danger")

    for name in ([events] if isinstance(events, str) else events):
        source.connect(name, on_event, last=last)


def while_playing(timeline, fn: Callable, every_s: float = float("inf")) -> Callable:
    """``fn`` for a timeline's ``frame`` event that, while it plays, runs at most every
    ``every_s`` seconds (by default not at all: a side panel's rewrite lays the whole page
    out again in the browser, up to half a second on a loaded box); connect ``fn`` to the
    ``playing`` event too, for the frame where playback stops.

    Examples
    --------
    >>> from workbench.dashboard.timeline import Timeline
    >>> tl, n = Timeline(10), []
    >>> f = while_playing(tl, lambda: n.append(tl.frame), every_s=60.0)
    >>> tl.connect("frame", lambda frame, previous: f())
    >>> tl.play(); _ = [tl.tick() for _ in range(4)]; tl.pause()
    >>> n                      # the first frame played only
    [1]
    """
    import time

    last = [-1e9]

    def run():
        if timeline.playing and time.perf_counter() - last[0] < every_s:
            return
        last[0] = time.perf_counter()
        fn()

    return run


class Gate:
    """While a timeline plays, true at most every ``every_s`` seconds, by default never (a
    caption's rewrite lays out every plot of the page again in the browser: 0.2 to 0.5 s
    of the page's main thread at load 8 in Chromium's performance trace, a freeze of the
    playback); always true when paused (and so where playback stops, on the timeline's
    ``playing`` event).

    Examples
    --------
    >>> from workbench.dashboard.timeline import Timeline
    >>> tl = Timeline(10)
    >>> g = Gate(tl, every_s=60.0)
    >>> g(), g()
    (True, True)
    >>> tl.play(); g()          # the last true was just now
    False
    """

    def __init__(self, timeline, every_s: float = float("inf")):
        self.timeline = timeline
        self.every_s = float(every_s)
        self._last = -1e9

    def __call__(self) -> bool:
        import time

        now = time.perf_counter()
        if self.timeline.playing and now - self._last < self.every_s:
            return False
        self._last = now
        return True
