"""Track corrections from the dashboard: merge, split, swap, delete, each saved at once, with undo.

A :class:`Corrections` belongs to one :class:`~workbench.dashboard.shared.SharedSession`:
it applies a correction to the stored tracks, saves it to the session at once, keeps an
undo stack (the tracks document before each correction, the last 50) and asks the
session's :class:`~workbench.dashboard.rematch.RematchJob` to re-match the tracks whose
observations changed (:func:`changed_track_ids`).
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ["Corrections", "changed_track_ids", "CORRECTIONS", "UNDO_DEPTH"]

CORRECTIONS = ("merge", "split", "swap", "delete")
UNDO_DEPTH = 50


def changed_track_ids(old, new) -> list[int]:
    """Identities whose observations differ between two :class:`Tracks` (or that exist in one only)."""
    a = {int(i): k for k, i in enumerate(old.ids)}
    b = {int(i): k for k, i in enumerate(new.ids)}
    out = set(a) ^ set(b)
    for i in set(a) & set(b):
        if not np.array_equal(old.label[:, a[i]], new.label[:, b[i]]) or not np.allclose(
                old.centroid[:, a[i]], new.centroid[:, b[i]], equal_nan=True):
            out.add(i)
    return sorted(out)


class Corrections:
    """The corrections and the undo stack of one shared session.

    Parameters
    ----------
    shared : SharedSession
        Whose tracks are corrected (read through :meth:`SharedSession.tracks_entry`, saved
        through its conflict-retrying writer) and whose re-match job is started.
    """

    def __init__(self, shared):
        self.shared = shared
        self.stack: list[dict] = []
        self.last = ""

    def apply(self, kind: str, a: int, b: int | None = None, t: int | None = None) -> str:
        """Apply a track correction, save it at once, push undo, and re-match in the background.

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
        sh = self.shared
        if kind not in CORRECTIONS:
            raise ValueError(f"unknown correction {kind!r}; one of {CORRECTIONS}")
        with sh.lock:
            e = sh.tracks_entry()
            if e is None:
                raise ValueError("this session has no tracks to correct")
            old = e[1]
            doc_old = sh.session.json("tracks")
            pa = old.index(a)
            if kind == "merge":
                if b is None:
                    raise ValueError("merge needs two tracks")
                new = old.merge(pa, old.index(b))
                what = f"merged track {b} into track {a}"
            elif kind == "split":
                if t is None:
                    raise ValueError("split needs a frame")
                obs = old.label[:, pa] >= 0
                if not 0 < int(t) < old.n_frames or not obs[:int(t)].any() or not obs[int(t):].any():
                    raise ValueError(f"track {a} has no hull before frame {t} or none from it on: nothing to split")
                new = old.split(pa, int(t))
                what = f"split track {a} at frame {t} (frames {t}+ are now track {int(new.ids[-1])})"
            elif kind == "swap":
                if b is None or t is None:
                    raise ValueError("swap needs two tracks and a frame")
                if a == b:
                    raise ValueError("cannot swap a track with itself")
                new = old.swap(pa, old.index(b), int(t))
                what = f"swapped tracks {a} and {b} from frame {t} on"
            else:
                new = old.delete(pa)
                what = f"deleted track {a}"
            doc = new.to_json()
            if doc_old.get("voxels") is not None:
                doc["voxels"] = doc_old["voxels"]
            doc["corrections"] = list(doc_old.get("corrections", [])) + [
                {"kind": kind, "a": int(a), "b": None if b is None else int(b), "t": None if t is None else int(t),
                 "time": time.strftime("%Y-%m-%dT%H:%M:%S")}]
            sh.put_json("tracks", doc)
            changed = changed_track_ids(old, new)
            self.stack.append({"description": what, "doc": doc_old})
            del self.stack[:-UNDO_DEPTH]
            self.last = what
        self._rematch(new, changed)
        return what

    def undo(self) -> str:
        """Restore the tracks before the last correction (saved at once) and re-match what changed."""
        from workbench.reconstruct.tracking import Tracks

        sh = self.shared
        with sh.lock:
            if not self.stack:
                raise ValueError("nothing to undo")
            rec = self.stack.pop()
            cur = sh.tracks()
            sh.put_json("tracks", rec["doc"])
            new = Tracks.from_json(rec["doc"])
            changed = changed_track_ids(cur, new) if cur is not None else [int(i) for i in new.ids]
            what = f"undid: {rec['description']}"
            self.last = what
        self._rematch(new, changed)
        return what

    def can_undo(self) -> str | None:
        """What the next :meth:`undo` undoes, or None."""
        return self.stack[-1]["description"] if self.stack else None

    def _rematch(self, new, changed) -> None:
        players = {int(new.ids[p]) for p in new.players()}
        self.shared.job.start([i for i in changed if i in players])
