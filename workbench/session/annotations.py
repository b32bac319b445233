"""The analyst's hit / miss labels: SQLite in WAL mode, one file per session.

An analyst judges, every tenth frame as the paper did (Kilner et al. 2009, Table 1), how
well the matched proxy of a method follows the player: ``exact`` (right action, right
part of the cycle), ``near`` (right action, a slightly different pose), ``mirror`` (right
action with left and right swapped) or ``miss``. Each label is one committed SQLite
transaction, so:

- several writers (two browser tabs served by one process, or two processes) lose nothing:
  a write takes SQLite's write lock (``BEGIN IMMEDIATE``, waiting up to ``timeout``
  seconds), and labels of different (method, track, frame) keys never overwrite each other;
  two labels of the same key keep the later one, and both stay in the ``log`` table;
- a writer killed at any moment loses no label it had committed (``synchronous=FULL``: a
  commit returns only once the WAL is on disk), and a half-done transaction is rolled back
  when the file is next opened.

The file is ``<session>/annotations.sqlite`` (with its ``-wal`` and ``-shm`` companions),
beside ``session.json`` and outside the versioned products, which the session's garbage
collection never touches.

Examples
--------
>>> import tempfile
>>> store = AnnotationStore(tempfile.mkdtemp() + "/annotations.sqlite")
>>> store.set("action+pose", track_id=3, t=20, label="exact")
>>> store.set("action+pose", track_id=3, t=30, label="mirror")
>>> store.get("action+pose", 3, 20)
'exact'
>>> table_one(store.rows())["action+pose"]["hit"]
2
"""

from __future__ import annotations

import os
import sqlite3
import threading
import time
from collections.abc import Iterable
from pathlib import Path

import numpy as np

__all__ = ["AnnotationStore", "LABELS", "KEYS", "HIT_LABELS", "FILE_NAME", "annotations_path", "table_one",
           "agreement", "due_frames", "next_unannotated"]

LABELS = ("exact", "near", "mirror", "miss")
"""The four labels of the paper's Table 1, in its column order."""

KEYS = {"1": "exact", "2": "near", "3": "mirror", "0": "miss"}
"""Keyboard shortcut of each label in the dashboard."""

HIT_LABELS = ("exact", "near", "mirror")
"""Labels counted as a hit: the right action was matched (a mirror match has the action right
and the side wrong). ``hit + miss`` is the number of labels."""

FILE_NAME = "annotations.sqlite"

_SCHEMA = f"""
CREATE TABLE IF NOT EXISTS labels (
    method   TEXT    NOT NULL,
    track_id INTEGER NOT NULL,
    t        INTEGER NOT NULL,
    label    TEXT    NOT NULL CHECK (label IN ({", ".join(repr(x) for x in LABELS)})),
    author   TEXT    NOT NULL DEFAULT '',
    time     REAL    NOT NULL,
    PRIMARY KEY (method, track_id, t)
);
CREATE TABLE IF NOT EXISTS log (
    id       INTEGER PRIMARY KEY AUTOINCREMENT,
    method   TEXT    NOT NULL,
    track_id INTEGER NOT NULL,
    t        INTEGER NOT NULL,
    label    TEXT,                       -- NULL: the label was cleared
    author   TEXT    NOT NULL DEFAULT '',
    time     REAL    NOT NULL
);
"""


def annotations_path(session) -> Path:
    """Where a session's labels live: ``<session folder>/annotations.sqlite``."""
    return Path(session.path) / FILE_NAME


class AnnotationStore:
    """Labels of one session, in an SQLite file in WAL mode.

    Safe to share between threads (each thread gets its own connection) and between
    processes (SQLite's locks).

    Parameters
    ----------
    path : path-like
        The database file; created with its tables if missing.
    timeout : float
        Seconds a writer waits for another's write lock before raising.
    """

    def __init__(self, path: str | Path, timeout: float = 15.0):
        self.path = Path(path)
        self.timeout = float(timeout)
        self._local = threading.local()
        self._conn().executescript(_SCHEMA)

    @classmethod
    def for_session(cls, session, timeout: float = 15.0) -> AnnotationStore:
        """The store of a :class:`~workbench.session.model.Session`."""
        return cls(annotations_path(session), timeout=timeout)

    # ------------------------------------------------------------------ connections

    def _conn(self) -> sqlite3.Connection:
        conn = getattr(self._local, "conn", None)
        if conn is None or getattr(self._local, "pid", None) != os.getpid():
            conn = sqlite3.connect(str(self.path), timeout=self.timeout, isolation_level=None)
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=FULL")
            conn.execute(f"PRAGMA busy_timeout={int(self.timeout * 1000)}")
            self._local.conn, self._local.pid = conn, os.getpid()
        return conn

    class _Tx:
        def __init__(self, conn):
            self.conn = conn

        def __enter__(self):
            self.conn.execute("BEGIN IMMEDIATE")
            return self.conn

        def __exit__(self, kind, value, tb):
            self.conn.execute("COMMIT" if kind is None else "ROLLBACK")
            return False

    def _write(self):
        return self._Tx(self._conn())

    def close(self) -> None:
        """Close this thread's connection (others close when their threads end)."""
        conn = getattr(self._local, "conn", None)
        if conn is not None:
            conn.close()
            self._local.conn = None

    # ------------------------------------------------------------------ writing

    def set(self, method: str, track_id: int, t: int, label: str, author: str = "") -> None:
        """Label the match of ``method`` for track ``track_id`` at frame ``t``; committed on return.

        Raises
        ------
        ValueError
            If ``label`` is not one of :data:`LABELS`.
        """
        if label not in LABELS:
            raise ValueError(f"label {label!r} is not one of {LABELS}")
        now = time.time()
        with self._write() as db:
            db.execute("INSERT INTO labels (method, track_id, t, label, author, time) VALUES (?, ?, ?, ?, ?, ?) "
                       "ON CONFLICT (method, track_id, t) DO UPDATE SET label = excluded.label, "
                       "author = excluded.author, time = excluded.time",
                       (str(method), int(track_id), int(t), label, str(author), now))
            db.execute("INSERT INTO log (method, track_id, t, label, author, time) VALUES (?, ?, ?, ?, ?, ?)",
                       (str(method), int(track_id), int(t), label, str(author), now))

    def clear(self, method: str, track_id: int, t: int, author: str = "") -> None:
        """Remove a label (the removal is logged)."""
        with self._write() as db:
            db.execute("DELETE FROM labels WHERE method = ? AND track_id = ? AND t = ?",
                       (str(method), int(track_id), int(t)))
            db.execute("INSERT INTO log (method, track_id, t, label, author, time) VALUES (?, ?, ?, NULL, ?, ?)",
                       (str(method), int(track_id), int(t), str(author), time.time()))

    # ------------------------------------------------------------------ reading

    def get(self, method: str, track_id: int, t: int) -> str | None:
        """The label of one (method, track, frame), or None."""
        row = self._conn().execute("SELECT label FROM labels WHERE method = ? AND track_id = ? AND t = ?",
                                   (str(method), int(track_id), int(t))).fetchone()
        return row[0] if row else None

    def rows(self, method: str | None = None) -> list[dict]:
        """Every current label as ``{"method", "track_id", "t", "label", "author", "time"}``,
        ordered by method, track and frame."""
        q = "SELECT method, track_id, t, label, author, time FROM labels"
        args: tuple = ()
        if method is not None:
            q, args = q + " WHERE method = ?", (str(method),)
        cur = self._conn().execute(q + " ORDER BY method, track_id, t", args)
        return [dict(zip(("method", "track_id", "t", "label", "author", "time"), r)) for r in cur]

    def labelled(self, method: str) -> set[tuple[int, int]]:
        """The (track_id, t) pairs that have a label for ``method``."""
        cur = self._conn().execute("SELECT track_id, t FROM labels WHERE method = ?", (str(method),))
        return {(int(a), int(b)) for a, b in cur}

    def revision(self) -> int:
        """A number that grows with every write (the last log id): cheap change detection."""
        row = self._conn().execute("SELECT COALESCE(MAX(id), 0) FROM log").fetchone()
        return int(row[0])

    def log(self) -> list[dict]:
        """Every write in order, clears included (label None)."""
        cur = self._conn().execute("SELECT id, method, track_id, t, label, author, time FROM log ORDER BY id")
        return [dict(zip(("id", "method", "track_id", "t", "label", "author", "time"), r)) for r in cur]


# ---------------------------------------------------------------------- summaries (pure)


def table_one(rows: Iterable[dict], methods: Iterable[str] = (), track_ids=None) -> dict:
    """Table 1 of the paper from labels: counts per method.

    Parameters
    ----------
    rows : iterable of dict
        Labels with ``method``, ``track_id``, ``label`` (as :meth:`AnnotationStore.rows`).
    methods : iterable of str
        Methods to list even when they have no label yet (in this order, first).
    track_ids : iterable of int, optional
        Count only these tracks (e.g. the tracks that still exist after corrections).

    Returns
    -------
    dict
        ``method -> {"exact", "near", "mirror", "hit", "miss", "n", "hit_rate"}``;
        ``hit`` is exact + near + mirror (:data:`HIT_LABELS`), ``hit_rate`` hit / n (NaN
        when n is 0).
    """
    keep = None if track_ids is None else {int(i) for i in track_ids}
    out: dict = {}
    for m in methods:
        out[str(m)] = dict.fromkeys(LABELS, 0)
    for r in rows:
        if keep is not None and int(r["track_id"]) not in keep:
            continue
        out.setdefault(r["method"], dict.fromkeys(LABELS, 0))[r["label"]] += 1
    for c in out.values():
        c["hit"] = sum(c[k] for k in HIT_LABELS)
        c["n"] = c["hit"] + c["miss"]
        c["hit_rate"] = c["hit"] / c["n"] if c["n"] else float("nan")
    return out


def agreement(rows: Iterable[dict], judge: dict | None) -> dict:
    """Agreement of the manual labels with the automatic judge, per method.

    Parameters
    ----------
    rows : iterable of dict
        Manual labels (``method``, ``track_id``, ``t``, ``label``).
    judge : dict or None
        ``session.json("judge")``: ``{"every": 10, "methods": {method: [{"t", "track_id",
        "label", ...}]}}``.

    Returns
    -------
    dict
        ``method -> {"n": labels judged by both, "agree": same label, "rate": agree / n,
        "hit_agree": both hit or both miss, "kappa": Cohen's kappa over the four labels,
        "confusion": 4 x 4 list, rows manual and columns judge in LABELS order}``.
        Methods without a judge entry are left out.
    """
    if not judge:
        return {}
    auto: dict = {}
    for m, entries in (judge.get("methods") or {}).items():
        for e in entries:
            if e.get("track_id") is None or e.get("label") not in LABELS:
                continue
            auto[(m, int(e["track_id"]), int(e["t"]))] = e["label"]
    idx = {k: i for i, k in enumerate(LABELS)}
    out: dict = {}
    for m in (judge.get("methods") or {}):
        out[m] = np.zeros((4, 4), int)
    for r in rows:
        a = auto.get((r["method"], int(r["track_id"]), int(r["t"])))
        if a is None or r["method"] not in out:
            continue
        out[r["method"]][idx[r["label"]], idx[a]] += 1
    res = {}
    for m, C in out.items():
        n = int(C.sum())
        agree = int(np.trace(C))
        hit = [idx[k] for k in HIT_LABELS]
        hit_agree = int(C[np.ix_(hit, hit)].sum() + C[3, 3])
        if n:
            po = agree / n
            pe = float((C.sum(1) * C.sum(0)).sum()) / n ** 2
            kappa = (po - pe) / (1 - pe) if pe < 1 else float("nan")
        else:
            po = kappa = float("nan")
        res[m] = {"n": n, "agree": agree, "rate": po, "hit_agree": hit_agree,
                  "hit_rate": hit_agree / n if n else float("nan"), "kappa": kappa, "confusion": C.tolist()}
    return res


def due_frames(n_frames: int, every: int = 10) -> list[int]:
    """The frames to label: 0, every, 2 every, ... (the paper labelled every tenth frame)."""
    return list(range(0, int(n_frames), max(1, int(every))))


def next_unannotated(labelled: set, track_ids: list, n_frames: int, track_id: int | None = None, t: int = -1,
                     every: int = 10) -> tuple[int, int] | None:
    """The next (track_id, frame) without a label, in the order of a full pass.

    The pass finishes one player's due frames (:func:`due_frames`) before going to the next
    player, so the analyst keeps following one player: first the current player's due
    frames after ``t``, then its earlier ones, then the next players' in display order
    (wrapping around the list).

    Parameters
    ----------
    labelled : set of (int, int)
        (track_id, t) pairs already labelled (:meth:`AnnotationStore.labelled`).
    track_ids : list of int
        The tracks in display order.
    n_frames, every : int
    track_id : int, optional
        Where the analyst is now (default: before the first track).
    t : int
        The current frame.

    Returns
    -------
    (track_id, t) or None
        None when every due frame of every track has a label.
    """
    ids = [int(i) for i in track_ids]
    if not ids:
        return None
    frames = due_frames(n_frames, every)
    if track_id is not None and int(track_id) in ids:
        k = ids.index(int(track_id))
        cur = ids[k]
        order = [(cur, f) for f in frames if f > t] + [(cur, f) for f in frames if f <= t]
        rest = ids[k + 1:] + ids[:k]
    else:
        order, rest = [], ids
    order += [(i, f) for i in rest for f in frames]
    for cand in order:
        if cand not in labelled:
            return cand
    return None
    frames = due_frames(n_frames, every)
    order = [(i, f) for i in ids for f in frames]
    start = 0
    if track_id is not None and int(track_id) in ids:
        pos = ids.index(int(track_id)) * len(frames)
        start = pos + sum(1 for f in frames if f <= t)
    for k in range(len(order)):
        cand = order[(start + k) % len(order)]
        if cand not in labelled:
            return cand
    return None
