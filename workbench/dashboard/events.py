"""A minimal observable: named events with connected callbacks (napari's EventedModel, small)."""

from __future__ import annotations

from typing import Callable

__all__ = ["Observable"]


class Observable:
    """Mixin: ``connect(name, callback)`` and ``_emit(name, **info)``.

    Callbacks run synchronously, in connection order, with the info as keyword arguments.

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
    >>> c.connect("n", lambda value: seen.append(value))
    >>> c.bump(); c.bump(); seen
    [1, 2]
    """

    def __init__(self):
        self._callbacks: dict[str, list[Callable]] = {}

    def connect(self, name: str, callback: Callable) -> None:
        """Call ``callback(**info)`` on every ``name`` event."""
        self._callbacks.setdefault(name, []).append(callback)

    def disconnect(self, name: str, callback: Callable) -> None:
        cbs = self._callbacks.get(name, [])
        if callback in cbs:
            cbs.remove(callback)

    def _emit(self, event: str, /, **info) -> None:
        for cb in list(self._callbacks.get(event, ())):
            cb(**info)
