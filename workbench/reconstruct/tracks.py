"""The tracks document: its type, its JSON, its voxels, and the analyst's corrections.

This module owns the ``tracks`` product of a session; everything that reads or writes it
goes through here (the linker, :mod:`workbench.reconstruct.tracking`, only makes a
:class:`Tracks`).

The document (``session.json("tracks")``, schema ``workbench.tracks/1``)
    ``rate_hz``, ``n_frames`` (T), ``ids`` (P stable identities), ``kinds`` (``"player"``
    or ``"ball"``), and per frame and track (T lists of P): ``label`` (the component's
    label in the frame, -1 when none), ``centroid`` (m), ``volume`` (m^3), ``flags`` (bits
    :data:`OBSERVED`, :data:`BRIDGED`, :data:`MERGED`, :data:`HELD`, :data:`CROWDED`),
    ``component_centroid`` / ``component_volume`` (null when none); ``params`` (the
    tracker's), ``flag_bits``. Optional: ``voxels`` (``array``, ``voxel`` edge in metres,
    ``index`` rows ``[frame, label, start, stop]`` into the int32 (N, 3) lattice-index
    array ``<name>_voxels``), written by :func:`save_tracks`; ``corrections``, the log of
    :func:`correct_tracks`.

Reading
    :func:`load_tracks` gives a :class:`Tracks`; :func:`track_voxels` gives a
    :class:`TrackVoxels`, the parsed tracks with the voxel index built once per stored
    version (kept beside the session object, weakly: no state inside the session), from
    which a component's voxels are one slice of the array.

Corrections
    :func:`correct_tracks` applies ``merge``, ``split``, ``swap`` or ``delete`` (the pure
    :class:`Tracks` methods), saves the tracks at once (a new version of the product, so
    the matches made from the old one are stale, :mod:`workbench.session.staleness`) and
    appends an entry to the document's ``corrections`` log holding what undoes it;
    :func:`undo_correction` restores the document exactly as it was before the last one.
    The log lives in the document: tracks made again by ``reconstruct`` start a new log.

Classes (player, ball, clutter; :mod:`workbench.reconstruct.track_class`)
    The document's optional ``classes`` field: ``params`` (the
    :class:`~workbench.reconstruct.track_class.ClassParams`), per track id (string keys)
    ``auto`` (the classifier's class), ``reason``, ``features``, and ``overrides`` (the
    analyst's classes, only for the ids set). ``reconstruct`` writes it;
    :func:`load_track_classes` reads it (classifying on the fly, unsaved, tracks stored
    without it); :func:`classify_session` classifies again, keeping the overrides;
    :func:`set_track_class` sets or clears an override as a correction (kind ``class``,
    logged and undone by :func:`undo_correction` like the others). A correction that
    changes the tracks classifies the changed tracks again, keeping the overrides of the
    identities that remain. The class in force is the override, else ``auto``; matching
    takes only ``player`` tracks, so clutter gets no proxy.
"""

from __future__ import annotations

import copy
import threading
import time
import weakref
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Tracks", "save_tracks", "load_tracks", "TrackVoxels", "track_voxels", "load_component_voxels",
           "Correction", "correct_tracks", "undo_correction", "corrections", "changed_track_ids", "CORRECTIONS",
           "load_track_classes", "classify_session", "set_track_class", "player_columns",
           "OBSERVED", "BRIDGED", "MERGED", "HELD", "CROWDED", "SCHEMA"]

OBSERVED = 1
"""Flag: the track has a component at this frame (alone or shared)."""
BRIDGED = 2
"""Flag: no component; position interpolated between the neighbouring observations."""
MERGED = 4
"""Flag: the track's component is shared with another track (a merge of players)."""
HELD = 8
"""Flag: no component, before the first or after the last observation; position held."""
CROWDED = 16
"""Flag: the component's volume is ``crowd_ratio`` times the median player volume or more
(it may hold more people than the tracks sharing it, e.g. two players merged from the start)."""

SCHEMA = "workbench.tracks/1"


# ---------------------------------------------------------------------------------------
# The type and its JSON


@dataclass
class Tracks:
    """Tracks spanning a sequence: T frames, P tracks (frame index first).

    Attributes
    ----------
    rate_hz : float
    ids : ndarray of int, shape (P,)
        Stable track identities (kept by the corrections; a split adds a new one).
    kinds : list of str
        ``"player"`` (anyone: players, referee, stewards) or ``"ball"``, per track.
    label : ndarray of int32, shape (T, P)
        Component label in the frame's list, or -1 (bridged / held).
    centroid : ndarray, shape (T, P, 3)
        Track position, world metres: the component centroid when observed alone, the
        centroid of the track's part of a merged component (k-means split), interpolated
        or held otherwise.
    volume : ndarray, shape (T, P)
        Cubic metres: the component's, the track's part of a merged one, interpolated.
    flags : ndarray of uint8, shape (T, P)
        Bit set of :data:`OBSERVED`, :data:`BRIDGED`, :data:`MERGED`, :data:`HELD`,
        :data:`CROWDED`.
    component_centroid : ndarray, shape (T, P, 3)
        Centroid of the component itself (NaN when none).
    component_volume : ndarray, shape (T, P)
        Volume of the component itself (NaN when none).
    params : dict
        Parameters of the tracker that made them.
    """

    rate_hz: float
    ids: np.ndarray
    kinds: list
    label: np.ndarray
    centroid: np.ndarray
    volume: np.ndarray
    flags: np.ndarray
    component_centroid: np.ndarray
    component_volume: np.ndarray
    params: dict = field(default_factory=dict)

    def __post_init__(self):
        self.ids = np.asarray(self.ids, np.int64).reshape(-1)
        self.kinds = [str(k) for k in self.kinds]
        self.label = np.asarray(self.label, np.int32)
        if self.label.ndim != 2:
            raise ValueError(f"label must be (T, P), not {self.label.shape}")
        T, P = self.label.shape
        self.centroid = np.asarray(self.centroid, float).reshape(T, P, 3)
        self.volume = np.asarray(self.volume, float).reshape(T, P)
        self.flags = np.asarray(self.flags, np.uint8).reshape(T, P)
        self.component_centroid = np.asarray(self.component_centroid, float).reshape(T, P, 3)
        self.component_volume = np.asarray(self.component_volume, float).reshape(T, P)
        if len(self.ids) != P or len(self.kinds) != P:
            raise ValueError(f"{P} tracks but {len(self.ids)} ids and {len(self.kinds)} kinds")

    # -- reading ------------------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        return self.label.shape[0]

    @property
    def n_tracks(self) -> int:
        return self.label.shape[1]

    @property
    def observed(self) -> np.ndarray:
        """(T, P) bool: a component was assigned."""
        return self.label >= 0

    @property
    def merged(self) -> np.ndarray:
        """(T, P) bool: the component is shared with another track."""
        return (self.flags & MERGED) > 0

    @property
    def bridged(self) -> np.ndarray:
        """(T, P) bool: no component (interpolated or held)."""
        return (self.flags & (BRIDGED | HELD)) > 0

    def players(self) -> np.ndarray:
        """Indices of the tracks of kind ``"player"``."""
        return np.array([p for p, k in enumerate(self.kinds) if k == "player"], int)

    def balls(self) -> np.ndarray:
        """Indices of the tracks of kind ``"ball"``."""
        return np.array([p for p, k in enumerate(self.kinds) if k == "ball"], int)

    def index(self, track_id: int) -> int:
        """Column of the track with identity ``track_id``."""
        hit = np.flatnonzero(self.ids == int(track_id))
        if len(hit) == 0:
            raise KeyError(f"no track with id {track_id}")
        return int(hit[0])

    def partners(self, t: int, p: int) -> list[int]:
        """Tracks sharing track ``p``'s component at frame ``t`` (empty when alone or bridged)."""
        lab = self.label[t, p]
        if lab < 0:
            return []
        return [q for q in np.flatnonzero((self.label[t] == lab) & (np.asarray(self.kinds) == self.kinds[p]))
                if q != p]

    def summary(self) -> dict:
        """Counts per track: observed, bridged, held, merged frames."""
        out = []
        for p in range(self.n_tracks):
            f = self.flags[:, p]
            out.append({"id": int(self.ids[p]), "kind": self.kinds[p], "observed": int((f & OBSERVED > 0).sum()),
                        "bridged": int((f & BRIDGED > 0).sum()), "held": int((f & HELD > 0).sum()),
                        "merged": int((f & MERGED > 0).sum()), "crowded": int((f & CROWDED > 0).sum())})
        return {"n_frames": self.n_frames, "n_tracks": self.n_tracks, "tracks": out}

    def copy(self) -> Tracks:
        return Tracks(self.rate_hz, self.ids.copy(), list(self.kinds), self.label.copy(), self.centroid.copy(),
                      self.volume.copy(), self.flags.copy(), self.component_centroid.copy(),
                      self.component_volume.copy(), copy.deepcopy(self.params))

    # -- corrections (pure: each returns new Tracks) ------------------------------------
    _COLUMNS = ("label", "centroid", "volume", "flags", "component_centroid", "component_volume")

    def _take(self, cols) -> Tracks:
        cols = np.asarray(cols, int)
        out = self.copy()
        out.ids = out.ids[cols]
        out.kinds = [out.kinds[c] for c in cols]
        for name in self._COLUMNS:
            setattr(out, name, getattr(out, name)[:, cols].copy())
        return out

    def _clear(self, frames, p: int) -> None:
        self.label[frames, p] = -1
        self.component_centroid[frames, p] = np.nan
        self.component_volume[frames, p] = np.nan
        self.flags[frames, p] = 0

    def delete(self, p: int) -> Tracks:
        """The tracks without track ``p`` (a phantom, a steward, a duplicate); a component it
        shared is no longer a merge for the others (their centroid becomes the component's)."""
        self._check(p)
        return self._take([q for q in range(self.n_tracks) if q != p])._refresh()

    def merge(self, a: int, b: int) -> Tracks:
        """Tracks ``a`` and ``b`` are one person: ``a`` takes ``b``'s observations where it has
        none (where both have one, ``a``'s wins), ``b`` is removed; gaps are re-bridged and
        the merge marks recomputed (a component shared only by ``a`` and ``b`` is no longer a
        merge)."""
        self._check(a)
        self._check(b)
        if a == b:
            raise ValueError("cannot merge a track with itself")
        out = self.copy()
        take = (out.label[:, a] < 0) & (out.label[:, b] >= 0)
        for name in self._COLUMNS:
            arr = getattr(out, name)
            arr[take, a] = arr[take, b]
        out = out._take([q for q in range(out.n_tracks) if q != b])
        return out._refresh()

    def split(self, p: int, t: int) -> Tracks:
        """Track ``p`` is two people: frames before ``t`` stay ``p``, frames from ``t`` on become
        a new track (appended, with a new id); each part is bridged / held on its own."""
        self._check(p)
        t = int(t)
        if not 0 < t < self.n_frames:
            raise ValueError(f"split frame {t} outside 1..{self.n_frames - 1}")
        if not (self.label[:t, p] >= 0).any() or not (self.label[t:, p] >= 0).any():
            raise ValueError(f"track {p} has no observation on one side of frame {t}")
        out = self.copy()
        for name in self._COLUMNS:
            arr = getattr(out, name)
            setattr(out, name, np.concatenate([arr, arr[:, p:p + 1]], axis=1))
        out.ids = np.append(out.ids, out.ids.max() + 1)
        out.kinds = out.kinds + [out.kinds[p]]
        q = out.n_tracks - 1
        out._clear(slice(t, None), p)
        out._clear(slice(None, t), q)
        return out._refresh()

    def swap(self, a: int, b: int, t: int) -> Tracks:
        """Identities ``a`` and ``b`` were swapped by the tracker at frame ``t``: exchange
        everything the two tracks hold from frame ``t`` on."""
        self._check(a)
        self._check(b)
        out = self.copy()
        for name in self._COLUMNS:
            arr = getattr(out, name)
            tmp = arr[t:, a].copy()
            arr[t:, a] = arr[t:, b]
            arr[t:, b] = tmp
        return out._refresh()

    def _check(self, p: int) -> None:
        if not 0 <= int(p) < self.n_tracks:
            raise IndexError(f"track {p} out of range 0..{self.n_tracks - 1}")

    def _refresh(self) -> Tracks:
        """Recompute merge marks from shared labels and the bridged / held frames (in place)."""
        T, P = self.label.shape
        obs = self.label >= 0
        kinds = np.asarray(self.kinds)
        shared = np.zeros((T, P), bool)
        for kind in set(self.kinds):
            cols = np.flatnonzero(kinds == kind)
            lab = self.label[:, cols]
            for i in range(len(cols)):
                same = (lab == lab[:, i:i + 1]) & (lab >= 0)
                shared[:, cols[i]] = same.sum(1) > 1
        was = (self.flags & MERGED) > 0
        crowded = self.flags & CROWDED
        unmerged = obs & ~shared & was
        self.centroid[unmerged] = self.component_centroid[unmerged]
        self.volume[unmerged] = self.component_volume[unmerged]
        flags = np.where(obs, OBSERVED, 0) | np.where(shared, MERGED, 0) | np.where(obs, crowded, 0)
        for p in range(P):
            o = np.flatnonzero(obs[:, p])
            if len(o) == 0:
                continue
            gap = np.flatnonzero(~obs[:, p])
            if len(gap):
                for d in range(3):
                    self.centroid[gap, p, d] = np.interp(gap, o, self.centroid[o, p, d])
                self.volume[gap, p] = np.interp(gap, o, self.volume[o, p])
                inside = (gap > o[0]) & (gap < o[-1])
                flags[gap[inside], p] |= BRIDGED
                flags[gap[~inside], p] |= HELD
        self.flags = flags.astype(np.uint8)
        return self

    # -- JSON -----------------------------------------------------------------------------
    def to_json(self) -> dict:
        """A JSON-ready dict (for ``session.put_json("tracks", ...)``); NaN becomes null."""
        def nan_to_none(a, nd):
            a = np.round(np.asarray(a, float), nd)
            return np.where(np.isnan(a), None, a).tolist()

        return {"schema": SCHEMA, "rate_hz": float(self.rate_hz), "n_frames": self.n_frames,
                "ids": self.ids.tolist(), "kinds": list(self.kinds), "label": self.label.tolist(),
                "centroid": np.round(self.centroid, 5).tolist(), "volume": np.round(self.volume, 7).tolist(),
                "flags": self.flags.tolist(), "component_centroid": nan_to_none(self.component_centroid, 5),
                "component_volume": nan_to_none(self.component_volume, 7), "params": _jsonable(self.params),
                "flag_bits": {"observed": OBSERVED, "bridged": BRIDGED, "merged": MERGED, "held": HELD,
                              "crowded": CROWDED}}

    @classmethod
    def from_json(cls, doc: dict, source: str = "tracks") -> Tracks:
        """Tracks from their JSON (:meth:`to_json`).

        Parameters
        ----------
        doc : dict
            The parsed document.
        source : str or path-like
            Where it came from, for the errors (the product's file).

        Raises
        ------
        DataError
            Naming ``source`` and the field: another schema, a missing field, or a field
            whose size does not match ``n_frames`` and the number of ``ids`` (a document
            cut short or edited by hand).
        """
        from workbench.errors import DataError

        if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
            got = doc.get("schema") if isinstance(doc, dict) else type(doc).__name__
            raise DataError(source, f"not a tracks document (field 'schema' is {got!r}, expected {SCHEMA!r})")
        for key in ("n_frames", "rate_hz", "ids", "kinds", "label", "centroid", "volume", "flags",
                    "component_centroid", "component_volume"):
            if key not in doc:
                raise DataError(source, f"field '{key}' is missing")
        try:
            T, P = int(doc["n_frames"]), len(doc["ids"])
        except (TypeError, ValueError):
            raise DataError(source, f"field 'n_frames' must be an integer, got {doc['n_frames']!r}") from None

        def sized(key, shape, dtype=float, nullable=False):
            x = doc[key]
            try:
                if nullable:
                    a = np.array(x, dtype=object) if np.size(x) else np.zeros(shape, object)
                    a = np.where(a == None, np.nan, a).astype(float)  # noqa: E711
                else:
                    a = np.array(x if np.size(x) else np.zeros(shape), dtype=dtype)
                return a.reshape(shape)
            except (TypeError, ValueError):
                n = len(x) if isinstance(x, list) else "?"
                raise DataError(source, f"field '{key}' does not hold {' x '.join(map(str, shape))} values "
                                        f"(n_frames {T}, {P} ids; it has {n} rows): the document is cut short "
                                        f"or was edited") from None

        try:
            return cls(rate_hz=float(doc["rate_hz"]), ids=doc["ids"], kinds=doc["kinds"],
                       label=sized("label", (T, P), np.int32), centroid=sized("centroid", (T, P, 3)),
                       volume=sized("volume", (T, P)), flags=sized("flags", (T, P), np.uint8),
                       component_centroid=sized("component_centroid", (T, P, 3), nullable=True),
                       component_volume=sized("component_volume", (T, P), nullable=True),
                       params=dict(doc.get("params", {})))
        except DataError:
            raise
        except (TypeError, ValueError) as e:
            raise DataError(source, f"fields 'ids' / 'kinds' / 'rate_hz': {e}") from None

def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return obj



# ---------------------------------------------------------------------------------------
# In the session


def save_tracks(session, tracks: Tracks, frames: list | None = None, name: str = "tracks",
                classes: dict | None = None, shapes: list | None = None) -> None:
    """Store tracks as the JSON product ``name``; with ``frames`` (the components the
    tracks were made from) also the voxels of every component a track uses, as the array
    ``<name>_voxels`` (int32 (N, 3) lattice indices, layout "free"), indexed in the JSON
    by ``voxels.index``: rows ``[frame, label, start, stop]``. A merged component is
    stored once. Meshes follow from the voxels (:func:`~workbench.reconstruct.mesh.component_mesh`).
    With ``classes`` (:func:`~workbench.reconstruct.track_class.classes_to_json`) the
    tracks' classes are stored too (the document's ``classes`` field).

    With ``shapes`` (per frame, components with the same labels, each a part of its
    component in ``frames``: what the matching's shape histograms read,
    :meth:`TrackVoxels.frame`'s ``shape``) each component's stored voxels are its shape's
    first, then the rest, and ``voxels.shape_stop`` gives, row by row of the index, where
    its shape stops (absent: each shape is its whole component)."""
    doc = tracks.to_json()
    if classes is not None:
        doc["classes"] = classes
    if frames is not None:
        tt, pp = np.nonzero(tracks.label >= 0)
        used = sorted({(int(t), int(tracks.label[t, p])) for t, p in zip(tt, pp)})
        by_label = [{c.label: c for c in f} for f in frames]
        shape_of = None if shapes is None else [{c.label: c for c in f} for f in shapes]
        parts, index, stops, start = [], [], [], 0
        # the lattice's edge from any component (a scene whose tracks use none still has one;
        # None only when there is no component at all, and then the index is empty)
        voxel = next((float(c.voxel) for f in frames for c in f), None)
        for t, lab in used:
            c = by_label[t].get(lab)
            if c is None:
                raise ValueError(f"frame {t}: no component labelled {lab}")
            voxel = c.voxel
            ind = np.asarray(c.indices, np.int32)
            sh = None if shape_of is None else shape_of[t].get(lab, c)
            n_shape = len(ind)
            if sh is not None and sh is not c:
                ind, n_shape = _shape_first(ind, np.asarray(sh.indices, np.int32))
            parts.append(ind)
            index.append([t, lab, start, start + len(ind)])
            stops.append(start + n_shape)
            start += len(ind)
        data = np.concatenate(parts) if parts else np.zeros((0, 3), np.int32)
        array = f"{name}_voxels"
        session.put_array(array, data, layout="free", attrs={"voxel": voxel, "units": "lattice index"})
        doc["voxels"] = {"array": array, "voxel": voxel, "index": index}
        if any(e != row[3] for e, row in zip(stops, index)):
            doc["voxels"]["shape_stop"] = stops
    session.put_json(name, doc)


def _shape_first(ind: np.ndarray, shape: np.ndarray) -> tuple[np.ndarray, int]:
    """A component's voxels ``ind`` (n, 3) with those of its part ``shape`` first, and their count.

    Raises
    ------
    ValueError
        When ``shape`` holds a voxel that is not in ``ind``.
    """
    lo = ind.min(0).astype(np.int64)
    dims = ind.max(0).astype(np.int64) - lo + 1

    def key(a):
        a = a.astype(np.int64) - lo
        return (a[:, 0] * dims[1] + a[:, 1]) * dims[2] + a[:, 2]

    if len(shape) and ((shape < lo).any() or (shape - lo >= dims).any()):
        raise ValueError("a shape holds voxels outside its component")
    k, ks = key(ind), key(shape)
    if len(ks) > 1 and not (ks[1:] >= ks[:-1]).all():      # Component.indices come sorted already
        ks.sort()
    pos = np.minimum(np.searchsorted(ks, k), max(len(ks) - 1, 0))
    mine = ks[pos] == k if len(ks) else np.zeros(len(k), bool)
    if int(mine.sum()) != len(shape):
        raise ValueError("a shape holds voxels outside its component")
    return np.concatenate([ind[mine], ind[~mine]]), len(shape)


def load_tracks(session, name: str = "tracks") -> Tracks:
    """Tracks stored by :func:`save_tracks` (parsed once per stored version, :func:`track_voxels`).

    The result is the caller's own copy: editing it changes nothing stored.

    Raises
    ------
    KeyError
        The session has no product ``name``.
    DataError
        The document is damaged (checksum), cut short or of another schema; naming the file.
    """
    return track_voxels(session, name).tracks.copy()


# ---------------------------------------------------------------------------------------
# The voxel accessor


class TrackVoxels:
    """A stored tracks document, parsed, with its voxel index built once.

    Made by :func:`track_voxels` (use that: it keeps one per session object and stored
    version). Holds no session, only the stored voxel array (read lazily, a slice per
    request).

    Attributes
    ----------
    tracks : Tracks
        The parsed tracks (shared: copy before editing; :func:`load_tracks` does).
    voxel : float or None
        Voxel edge, metres (None when the document stores no voxels).
    array : str or None
        Name of the voxel array.
    index : dict of (int, int) -> (int, int)
        ``(frame, label) -> (start, stop)`` rows of the array.
    version : int
        The tracks product's version it was read from.
    """

    def __init__(self, tracks: Tracks, voxels: dict | None, stored=None, version: int = 0, array_version=None):
        self.tracks = tracks
        self.version = int(version)
        self.array_version = array_version
        self._stored = stored
        self.voxel = float(voxels["voxel"]) if voxels and voxels.get("voxel") is not None else None
        if voxels and self.voxel is None and voxels.get("index"):
            raise ValueError("'voxel' is null but the index has rows")
        self.array = str(voxels["array"]) if voxels else None
        self.index: dict = {}
        self._by_frame: dict = {}
        self._classes = None    # load_track_classes' parse of the classes, once per stored version
        rows = (voxels or {}).get("index", [])
        stops = (voxels or {}).get("shape_stop")
        if stops is not None and len(stops) != len(rows):
            raise ValueError(f"'shape_stop' has {len(stops)} entries for {len(rows)} index rows")
        self.shape_stop: dict = {}
        for n, (t, lab, s, e) in enumerate(rows):
            self.index[(int(t), int(lab))] = (int(s), int(e))
            self._by_frame.setdefault(int(t), []).append((int(lab), int(s), int(e)))
            ss = int(e) if stops is None else int(stops[n])
            if not int(s) <= ss <= int(e):
                raise ValueError(f"'shape_stop' {ss} outside its row's {int(s)}..{int(e)}")
            self.shape_stop[(int(t), int(lab))] = ss
        for rows in self._by_frame.values():
            rows.sort(key=lambda r: r[1])

    @property
    def has_voxels(self) -> bool:
        """Whether the document stores the components' voxels."""
        return self.array is not None

    def labels(self, t: int) -> list[int]:
        """Labels of the stored components of frame ``t``, in storage order."""
        return [lab for lab, _, _ in self._by_frame.get(int(t), [])]

    def component(self, t: int, label: int) -> np.ndarray:
        """Lattice voxels (n, 3) int32 of component ``label`` of frame ``t``; empty when the
        label is negative, not stored, or the document stores no voxels."""
        se = self.index.get((int(t), int(label))) if self.has_voxels and label >= 0 else None
        if se is None:
            return np.zeros((0, 3), np.int32)
        return np.asarray(self._stored[se[0]:se[1]], np.int32)

    def frame(self, t: int, labels=None, shape: bool = False) -> dict[int, np.ndarray]:
        """Stored components of frame ``t``: ``label -> voxels (n, 3) int32``.

        The components asked for are read in one slice of the array from the first one's
        start to the last one's stop (:func:`save_tracks` stores a frame's components one
        after the other), unless that slice would be over twice what they hold.

        Parameters
        ----------
        t : int
        labels : iterable of int, optional
            Only these (the others are not returned; labels not stored are left out).
        shape : bool
            Each component's shape only (:func:`save_tracks`' ``shapes``: what the
            matching reads; the whole component when none was stored).
        """
        rows = self._by_frame.get(int(t), []) if self.has_voxels else []
        if labels is not None:
            want = {int(lab) for lab in labels}
            rows = [r for r in rows if r[0] in want]
        if shape:
            rows = [(lab, s, self.shape_stop[(int(t), lab)]) for lab, s, _ in rows]
        if not rows:
            return {}
        lo, hi = min(r[1] for r in rows), max(r[2] for r in rows)
        if hi - lo <= 2 * sum(e - s for _, s, e in rows):
            block = np.asarray(self._stored[lo:hi], np.int32)
            return {lab: block[s - lo:e - lo] for lab, s, e in rows}
        return {lab: np.asarray(self._stored[s:e], np.int32) for lab, s, e in rows}

    def track(self, t: int, p: int) -> np.ndarray:
        """Voxels (n, 3) of track column ``p``'s component at frame ``t`` (empty when bridged
        or held, or without stored voxels).

        Raises
        ------
        KeyError
            The track has a component there but its voxels are not stored.
        """
        lab = int(self.tracks.label[int(t), int(p)])
        if lab < 0 or not self.has_voxels:
            return np.zeros((0, 3), np.int32)
        if (int(t), lab) not in self.index:
            raise KeyError(f"frame {t} component {lab} not stored")
        return self.component(t, lab)


_ACCESSORS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_ACCESSORS_LOCK = threading.Lock()


def _source(session, name: str):
    """The product's file, for error messages."""
    try:
        return session.file(name, verify=False)
    except Exception:  # noqa: BLE001 - only for a message
        return f"{getattr(session, 'path', session)}: product '{name}'"


def track_voxels(session, name: str = "tracks") -> TrackVoxels:
    """The :class:`TrackVoxels` of a session's tracks, read and indexed once per stored version.

    Kept per session object (weakly: it goes with the session) until the product or its
    voxel array gets a new version; thread-safe.

    Raises
    ------
    KeyError
        The session has no product ``name``.
    DataError
        The document is damaged, cut short or of another schema (naming its file).
    """
    version = session.version(name)
    with _ACCESSORS_LOCK:
        try:
            hit = _ACCESSORS.get(session, {}).get(name)
        except TypeError:                   # not weak-referenceable: no cache
            hit = None
    if hit is not None and hit.version == version and (
            hit.array is None or (session.has(hit.array) and session.version(hit.array) == hit.array_version)):
        return hit
    doc = session.json(name)
    src = _source(session, name)
    tracks = Tracks.from_json(doc, src)
    vox = doc.get("voxels")
    stored, aver = None, None
    if vox is not None:
        try:
            stored = session.array(vox["array"])
            aver = session.version(vox["array"])
        except (KeyError, TypeError) as e:
            from workbench.errors import DataError

            raise DataError(src, f"field 'voxels.array': {e}") from None
    try:
        acc = TrackVoxels(tracks, vox, stored, version, aver)
    except (KeyError, TypeError, ValueError) as e:
        from workbench.errors import DataError

        raise DataError(src, f"field 'voxels' (voxel, array, index rows [frame, label, start, stop], shape_stop): "
                             f"{type(e).__name__}: {e}") from None
    with _ACCESSORS_LOCK:
        try:
            _ACCESSORS.setdefault(session, {})[name] = acc
        except TypeError:
            pass
    return acc


def load_component_voxels(session, t: int, p: int, name: str = "tracks") -> np.ndarray:
    """Voxel indices (n, 3) of track column ``p``'s component at frame ``t`` (empty when bridged).

    Its mesh: ``Component.from_indices(voxels, track_voxels(session).voxel).mesh()``.
    """
    return track_voxels(session, name).track(t, p)


# ---------------------------------------------------------------------------------------
# Corrections


CORRECTIONS = ("merge", "split", "swap", "delete")
"""The kinds of :func:`correct_tracks`."""

_TRACK_FIELDS = ("label", "centroid", "volume", "flags", "component_centroid", "component_volume")
_UNDO_KEPT = 50
"""Corrections whose undo data the log keeps (older entries stay in the log, without it)."""


@dataclass
class Correction:
    """What :func:`correct_tracks` or :func:`undo_correction` did.

    Attributes
    ----------
    kind : str
        ``merge``, ``split``, ``swap``, ``delete``, ``class`` (:func:`set_track_class`) or ``undo``.
    description : str
        One line for a status bar, e.g. ``"merged track 7 into track 2"``.
    tracks : Tracks
        The tracks now stored.
    changed : list of int
        Identities whose observations differ from before (or that exist on one side only),
        :func:`changed_track_ids`.
    rematch : list of int
        The player tracks among ``changed`` that still exist: the ones to match again.
    """

    kind: str
    description: str
    tracks: Tracks
    changed: list = field(default_factory=list)
    rematch: list = field(default_factory=list)

    def as_dict(self) -> dict:
        """JSON-ready summary (no tracks)."""
        return {"kind": self.kind, "description": self.description, "changed": list(self.changed),
                "rematch": list(self.rematch), "n_tracks": self.tracks.n_tracks,
                "ids": [int(i) for i in self.tracks.ids]}


def changed_track_ids(old: Tracks, new: Tracks) -> list[int]:
    """Identities whose observations differ between two :class:`Tracks` (or that exist in one only)."""
    a = {int(i): k for k, i in enumerate(old.ids)}
    b = {int(i): k for k, i in enumerate(new.ids)}
    out = set(a) ^ set(b)
    for i in set(a) & set(b):
        if not np.array_equal(old.label[:, a[i]], new.label[:, b[i]]) or not np.allclose(
                old.centroid[:, a[i]], new.centroid[:, b[i]], equal_nan=True):
            out.add(i)
    return sorted(out)


def corrections(session, name: str = "tracks") -> list[dict]:
    """The corrections log of the stored tracks, oldest first: ``kind``, ``a``, ``b``,
    ``t``, ``time``, ``description`` (entries written by the dashboard before
    :func:`correct_tracks` may lack it), without the undo data. Empty without tracks."""
    if not session.has(name):
        return []
    return [{k: v for k, v in e.items() if k != "undo"} for e in session.json(name).get("corrections", [])]


_MISSING = object()


def _check_kind(kind: str) -> None:
    if kind not in CORRECTIONS:
        raise ValueError(f"unknown correction {kind!r}; one of {CORRECTIONS}")


def _apply(old: Tracks, kind: str, a: int, b, t) -> tuple[Tracks, str]:
    """The corrected tracks and the description; raises without changing anything."""
    _check_kind(kind)
    pa = old.index(a)
    if kind == "merge":
        if b is None:
            raise ValueError("merge needs two tracks")
        return old.merge(pa, old.index(b)), f"merged track {b} into track {a}"
    if kind == "split":
        if t is None:
            raise ValueError("split needs a frame")
        obs = old.label[:, pa] >= 0
        if not 0 < int(t) < old.n_frames or not obs[:int(t)].any() or not obs[int(t):].any():
            raise ValueError(f"track {a} has no hull before frame {t} or none from it on: nothing to split")
        new = old.split(pa, int(t))
        return new, f"split track {a} at frame {t} (frames {t}+ are now track {int(new.ids[-1])})"
    if kind == "swap":
        if b is None or t is None:
            raise ValueError("swap needs two tracks and a frame")
        if a == b:
            raise ValueError("cannot swap a track with itself")
        if not 0 <= int(t) < old.n_frames:
            raise ValueError(f"swap frame {t} outside 0..{old.n_frames - 1}")
        return old.swap(pa, old.index(b), int(t)), f"swapped tracks {a} and {b} from frame {t} on"
    return old.delete(pa), f"deleted track {a}"


def _column(doc: dict, key: str, p: int) -> list:
    return [row[p] for row in doc[key]]


def _undo_data(doc_old: dict, doc_new: dict) -> dict:
    """What turns ``doc_new`` back into ``doc_old`` exactly: the old ids and kinds, the old
    columns of every identity whose column changed (JSON values, as stored), and the other
    top-level fields that differ."""
    pos_new = {int(i): q for q, i in enumerate(doc_new["ids"])}
    columns = {}
    for p, i in enumerate(doc_old["ids"]):
        q = pos_new.get(int(i))
        cols = {k: _column(doc_old, k, p) for k in _TRACK_FIELDS}
        if q is None or any(cols[k] != _column(doc_new, k, q) for k in _TRACK_FIELDS):
            columns[str(int(i))] = cols
    skip = set(_TRACK_FIELDS) | {"ids", "kinds", "corrections"}
    fields = {k: v for k, v in doc_old.items() if k not in skip and doc_new.get(k, _MISSING) != v}
    drop = [k for k in doc_new if k not in skip and k not in doc_old]
    return {"ids": list(doc_old["ids"]), "kinds": list(doc_old["kinds"]), "ids_after": list(doc_new["ids"]),
            "columns": columns, "fields": fields, "drop": drop, "had_log": "corrections" in doc_old}


def correct_tracks(session, kind: str, a: int, b: int | None = None, t: int | None = None,
                   name: str = "tracks") -> Correction:
    """Correct the stored tracks, save them at once and log the correction (with its undo).

    The same corrections as the dashboard's: the pure :class:`Tracks` methods on the
    tracks' columns of identities ``a`` and ``b``; the voxels are kept. The new document is
    a new version of the product ``name``, so matches made from the old one are stale
    until re-matched (:func:`~workbench.matching.match.match_session` with
    ``track_ids=result.rematch``).

    Parameters
    ----------
    session : Session
    kind : {'merge', 'split', 'swap', 'delete'}
        ``merge``: track ``b`` is the same person as ``a`` (``a`` takes ``b``'s frames where
        it has none, ``b`` goes); ``split``: ``a`` becomes two tracks at frame ``t`` (frames
        ``t`` on get a new identity); ``swap``: ``a`` and ``b`` exchange everything from
        frame ``t`` on; ``delete``: ``a`` is spurious.
    a, b : int
        Track identities (:attr:`Tracks.ids`, not columns).
    t : int
        Frame (split, swap).
    name : str
        The tracks product.

    Returns
    -------
    Correction
        What was done and which identities changed.

    Raises
    ------
    ValueError, KeyError, IndexError
        The correction does not apply (no such track, a frame outside the sequence, a
        split without observations on one side, ...): nothing is saved.
    DataError
        The stored document is damaged or cut short (naming its file): nothing is saved.
    """
    _check_kind(kind)
    if not session.has(name):
        raise ValueError("this session has no tracks to correct")
    doc_old = session.json(name)
    old = Tracks.from_json(doc_old, _source(session, name))
    new, what = _apply(old, kind, int(a), None if b is None else int(b), None if t is None else int(t))
    doc = new.to_json()
    if doc_old.get("voxels") is not None:
        doc["voxels"] = doc_old["voxels"]
    if doc_old.get("classes") is not None:
        doc["classes"] = _reclassified(session, new, doc_old["classes"])
    entry = {"kind": kind, "a": int(a), "b": None if b is None else int(b), "t": None if t is None else int(t),
             "time": time.strftime("%Y-%m-%dT%H:%M:%S"), "description": what}
    _log_and_put(session, name, doc_old, doc, entry)
    changed = changed_track_ids(old, new)
    players = _player_id_set(new, doc.get("classes"))
    return Correction(kind, what, new, changed, [i for i in changed if i in players])


def _log_and_put(session, name: str, doc_old: dict, doc: dict, entry: dict) -> None:
    """Append ``entry`` (with what undoes it) to the log of ``doc_old``, store ``doc`` with the log."""
    log = [dict(e) for e in doc_old.get("corrections", [])]
    for e in log[:max(0, len(log) - (_UNDO_KEPT - 1))]:
        e.pop("undo", None)
    entry["undo"] = _undo_data(doc_old, {**doc, "corrections": log})
    doc["corrections"] = log + [entry]
    session.put_json(name, doc, edit=f"correction: {entry.get('description', entry.get('kind', '?'))}")


def undo_correction(session, name: str = "tracks") -> Correction:
    """Undo the last correction: the document is stored again exactly as it was before it
    (its ``classes`` made with the current thresholds, if :func:`classify_session` changed
    them since).

    Raises
    ------
    ValueError
        ``nothing to undo``: no tracks, an empty log, or its last entry predates the undo
        data (a correction older than the last 50, or written by an older dashboard).
    DataError
        The log's last entry does not fit the tracks (the document was edited by hand).
    """
    from workbench.errors import DataError

    if not session.has(name):
        raise ValueError("nothing to undo: this session has no tracks")
    doc = session.json(name)
    log = list(doc.get("corrections", []))
    if not log or "undo" not in log[-1]:
        raise ValueError("nothing to undo" + ("" if not log else
                                              " (the last correction was logged without its undo data)"))
    entry = log[-1]
    u = entry["undo"]
    src = _source(session, name)
    cur = Tracks.from_json(doc, src)
    if [int(i) for i in doc["ids"]] != [int(i) for i in u["ids_after"]]:
        raise DataError(src, f"field 'corrections[{len(log) - 1}]' does not fit the tracks (their ids "
                             f"{doc['ids']} are not the ones it left, {u['ids_after']}): edited by hand?")
    pos = {int(i): q for q, i in enumerate(doc["ids"])}
    out = {}
    for k, v in doc.items():
        if k in u["drop"]:
            continue
        if k in _TRACK_FIELDS:
            T = len(v)
            cols = [u["columns"].get(str(int(i))) for i in u["ids"]]
            out[k] = [[c[k][tt] if c is not None else v[tt][pos[int(i)]] for c, i in zip(cols, u["ids"])]
                      for tt in range(T)]
        elif k == "ids":
            out[k] = list(u["ids"])
        elif k == "kinds":
            out[k] = list(u["kinds"])
        elif k == "corrections":
            if len(log) > 1 or u.get("had_log", True):
                out[k] = log[:-1]
        else:
            out[k] = u["fields"].get(k, v)
    for k, v in u["fields"].items():
        out.setdefault(k, v)
    back = Tracks.from_json(out, src)
    if doc.get("classes") is not None and out.get("classes") is not None:
        # the classes of the restored tracks, with the restored overrides and the current
        # thresholds (a re-classification since is not undone: it is not a correction)
        from workbench.reconstruct.track_class import ClassParams

        out["classes"] = _reclassified(session, back, out["classes"],
                                       ClassParams.from_dict(doc["classes"].get("params", {})))
    session.put_json(name, out, edit=f"undo: {entry.get('description', entry['kind'])}")
    changed = changed_track_ids(cur, back)
    was = _categories(cur, doc.get("classes"))
    now = _categories(back, out.get("classes"))
    changed = sorted(set(changed) | {i for i in set(was) & set(now) if was[i] != now[i]})
    players = _player_id_set(back, out.get("classes"))
    what = f"undid: {entry.get('description', entry['kind'])}"
    return Correction("undo", what, back, changed, [i for i in changed if i in players])


# ---------------------------------------------------------------------------------------
# Classes: player, ball, clutter (workbench.reconstruct.track_class)


def _tops(session, tracks: Tracks):
    """Components' tops (T, P) metres from the ``cvh_frames`` product, or None without it."""
    from workbench.reconstruct.track_class import component_tops

    if not session.has("cvh_frames"):
        return None
    frames = [[] for _ in range(tracks.n_frames)]
    for r in session.json("cvh_frames"):
        if 0 <= int(r.get("t", -1)) < tracks.n_frames:
            frames[int(r["t"])] = r.get("components", [])
    return component_tops(tracks, frames)


def _reclassified(session, tracks: Tracks, stored: dict | None, params=None, overrides: dict | None = None) -> dict:
    """The ``classes`` field for ``tracks``: classified again with the stored (or given)
    parameters, keeping the stored (or given) overrides of the identities that remain."""
    from workbench.reconstruct.track_class import ClassParams, classes_to_json, classify_tracks

    stored = stored or {}
    if params is None:
        params = ClassParams.from_dict(stored.get("params", {}))
    ids = {int(i) for i in tracks.ids}
    over = dict(stored.get("overrides", {})) if overrides is None else overrides
    over = {int(k): v for k, v in over.items() if int(k) in ids and v is not None}
    return classes_to_json(classify_tracks(tracks, _tops(session, tracks), params, over), params)


def _categories(tracks: Tracks, stored: dict | None) -> dict:
    """track id -> class in force from a stored ``classes`` field; without one every
    track is its kind (the tracks' meaning before classes)."""
    if stored is None:
        return {int(i): k for i, k in zip(tracks.ids, tracks.kinds)}
    auto, over = stored.get("auto", {}), stored.get("overrides", {})
    return {int(i): over.get(str(int(i))) or auto.get(str(int(i)), k) for i, k in zip(tracks.ids, tracks.kinds)}


def _player_id_set(tracks: Tracks, stored: dict | None) -> set:
    return {i for i, c in _categories(tracks, stored).items() if c == "player"}


def load_track_classes(session, name: str = "tracks") -> dict:
    """The class of every stored track: track id -> :class:`~workbench.reconstruct.track_class.TrackClass`.

    Read from the document's ``classes`` field; tracks stored without it (or whose
    field does not cover every identity) are classified on the fly, with the stored
    overrides, and nothing is saved (:func:`classify_session` saves).

    Raises
    ------
    KeyError
        The session has no product ``name``.
    DataError
        The document or its ``classes`` field is damaged (naming the file and field).
    """
    from workbench.reconstruct.track_class import ClassParams, classes_from_json, classify_tracks

    acc = track_voxels(session, name)
    hit = getattr(acc, "_classes", None)         # parsed once per stored version
    if hit is not None:
        return dict(hit)
    tracks = acc.tracks
    stored = session.json(name).get("classes")
    ids = [int(i) for i in tracks.ids]
    got = None
    if stored is not None:
        got = classes_from_json(stored, _source(session, name))
        got = {i: got[i] for i in ids} if set(got) == set(ids) else None
    if got is None:
        stored = stored or {}
        params = ClassParams.from_dict(stored.get("params", {}))
        over = {int(k): v for k, v in stored.get("overrides", {}).items() if int(k) in set(ids) and v is not None}
        got = classify_tracks(tracks, _tops(session, tracks), params, over)
    acc._classes = got
    return dict(got)


def player_columns(tracks: Tracks, classes: dict) -> np.ndarray:
    """Columns of ``tracks`` whose class (``classes``: :func:`load_track_classes`) is
    ``player``: the tracks matched and given a proxy."""
    return np.array([p for p, i in enumerate(tracks.ids) if int(i) in classes and classes[int(i)].is_player], int)


def classify_session(session, params=None, name: str = "tracks") -> dict:
    """Classify the stored tracks again and store the classes, keeping the analyst's overrides.

    Not a correction (nothing to undo: the overrides are kept and the classifier is a
    function of the tracks and ``params``); saved only when the classes change, as a new
    version of the tracks (matches made before are then stale).

    Parameters
    ----------
    session : Session
    params : ClassParams, optional
        The thresholds (default: the stored ones, else the defaults).
    name : str
        The tracks product.

    Returns
    -------
    dict
        track id -> :class:`~workbench.reconstruct.track_class.TrackClass`.

    Raises
    ------
    ValueError
        The session has no tracks.
    DataError
        The document is damaged (naming its file).
    """
    from workbench.reconstruct.track_class import classes_from_json

    if not session.has(name):
        raise ValueError("this session has no tracks to classify")
    doc = session.json(name)
    tracks = Tracks.from_json(doc, _source(session, name))
    field_ = _reclassified(session, tracks, doc.get("classes"), params)
    if doc.get("classes") != field_:
        session.put_json(name, {**doc, "classes": field_}, edit="classes")
    got = classes_from_json(field_, _source(session, name))
    return {int(i): got[int(i)] for i in tracks.ids}


def set_track_class(session, track_id: int, category: str | None, name: str = "tracks") -> Correction:
    """Set (or, with None, clear) the analyst's class of one track: a correction of kind ``class``.

    Saved at once with its undo in the corrections log (:func:`undo_correction` takes it
    back); the other tracks are classified again with the stored parameters and keep
    their overrides. The override survives :func:`classify_session` and corrections
    that keep the identity.

    Parameters
    ----------
    session : Session
    track_id : int
        A track identity (:attr:`Tracks.ids`).
    category : {'player', 'ball', 'clutter'} or None
        The class; None clears the override (the classifier's class is in force again).
    name : str
        The tracks product.

    Returns
    -------
    Correction
        ``changed``: ``[track_id]`` when its class in force changed; ``rematch``: the
        same when it is now a player (it needs a match). A track that stopped being a
        player has its match dropped by the next ``workbench match``.

    Raises
    ------
    ValueError
        No tracks, or ``category`` is not a class: nothing is saved.
    KeyError
        No track ``track_id``: nothing is saved.
    """
    from workbench.reconstruct.track_class import check_category

    if not session.has(name):
        raise ValueError("this session has no tracks to classify")
    if category is not None:
        check_category(category, f"class of track {track_id}")
    tid = int(track_id)
    doc_old = session.json(name)
    old = Tracks.from_json(doc_old, _source(session, name))
    old.index(tid)
    before = load_track_classes(session, name)[tid]
    stored = doc_old.get("classes") or {}
    over = {int(k): v for k, v in stored.get("overrides", {}).items()}
    over.pop(tid, None)
    if category is not None:
        over[tid] = category
    doc = {k: v for k, v in doc_old.items() if k != "corrections"}
    doc["classes"] = _reclassified(session, old, stored, overrides=over)
    auto = doc["classes"]["auto"][str(tid)]
    what = (f"track {tid} set to {category} (classifier: {auto})" if category is not None
            else f"track {tid}: class override cleared (now {auto}, the classifier's)")
    entry = {"kind": "class", "a": tid, "b": None, "t": None, "class": category,
             "time": time.strftime("%Y-%m-%dT%H:%M:%S"), "description": what}
    _log_and_put(session, name, doc_old, doc, entry)
    now = category or auto
    changed = [tid] if now != before.category else []
    return Correction("class", what, old, changed, [tid] if changed and now == "player" else [])
