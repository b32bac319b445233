"""Track corrections from the dashboard: merge, split, swap, delete, each saved at once, with undo.

A :class:`Corrections` belongs to one :class:`~workbench.dashboard.shared.SharedSession`.
The corrections themselves are :func:`workbench.reconstruct.tracks.correct_tracks` and
:func:`~workbench.reconstruct.tracks.undo_correction`, the code path of ``workbench tracks
SESSION merge|split|swap|delete|undo``: the tracks document is saved at once with the
correction in its log, and undo restores it exactly as it was. Here they run as the
shared session's writes (:meth:`SharedSession.edit`: retried after a conflict with another
writer, then picked up by every tab), and the tracks they changed are re-matched by the
session's :class:`~workbench.dashboard.rematch.RematchJob`.

The undo stack is the document's corrections log, so the dashboard can undo a correction
made from the command line too, and one made before the server was restarted.
"""

from __future__ import annotations

from workbench.dashboard.lru import LRU
from workbench.reconstruct.tracks import CORRECTIONS, changed_track_ids, correct_tracks, undo_correction

__all__ = ["Corrections", "changed_track_ids", "CORRECTIONS"]


class Corrections:
    """Corrections and undo of one shared session's tracks.

    Parameters
    ----------
    shared : SharedSession
        Whose tracks are corrected (through :meth:`SharedSession.edit`) and whose re-match
        job is started.
    """

    def __init__(self, shared):
        self.shared = shared
        self.last = ""
        self._undo = LRU(1)        # {tracks version: descriptions of the undoable corrections, newest first}

    def apply(self, kind: str, a: int, b: int | None = None, t: int | None = None) -> str:
        """Apply a track correction, save it at once, and re-match in the background.

        Parameters
        ----------
        kind : {'merge', 'split', 'swap', 'delete'}
            ``merge``: track ``b`` is the same person as ``a`` (``a`` takes ``b``'s frames,
            ``b`` goes); ``split``: ``a`` becomes two tracks at frame ``t``; ``swap``: ``a``
            and ``b`` exchange identities from frame ``t`` on; ``delete``: ``a`` is spurious.
        a, b : int
            Track identities.
        t : int
            Frame (split, swap).

        Returns
        -------
        str
            What was done, for the status line.

        Raises
        ------
        ValueError, KeyError, IndexError
            If the correction does not apply (nothing is saved).
        """
        c = self.shared.edit(lambda s: correct_tracks(s, kind, a, b, t))
        self.last = c.description
        self.shared.job.start(c.rematch)
        return c.description

    def undo(self) -> str:
        """Restore the tracks before the last logged correction (saved at once) and re-match what changed.

        Raises
        ------
        ValueError
            ``nothing to undo``.
        """
        c = self.shared.edit(undo_correction)
        self.last = c.description
        self.shared.job.start(c.rematch)
        return c.description

    def history(self) -> list[str]:
        """What successive :meth:`undo` calls would undo, newest first: the logged corrections
        back to the first one without its undo data (the log keeps it for the last 50).
        Read once per tracks version."""
        s = self.shared.session
        if not s.has("tracks"):
            return []

        def undoable():
            out = []
            for e in reversed(s.json("tracks").get("corrections", [])):
                if "undo" not in e:
                    break
                out.append(str(e.get("description", e["kind"])))
            return out

        return self._undo.get_or_compute(s.version("tracks"), undoable)

    def can_undo(self) -> str | None:
        """What the next :meth:`undo` undoes, or None."""
        h = self.history()
        return h[0] if h else None
