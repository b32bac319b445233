"""Greedy tracking of hull components through a sequence (paper section 3.3), and its scoring.

The paper concatenates each frame's sub-meshes into per-player sequences with "a greedy
algorithm ... minimising a cost function which penalises the distance between mesh
centroids and changes in volume", and makes every track span the sequence. This module is
our reading of it:

Linking (:func:`track_components`)
    Frame by frame, each track predicts its position (last position plus a smoothed
    velocity) and is paired with the components of the new frame by the cost

        ``cost = |horizontal centroid - prediction| (m) + w_volume * |V - V_ref| / V_ref``

    where ``V_ref`` is the track's running single-player volume, gated by a maximum speed
    (``slack + max_speed * dt * frames since last seen``, capped at ``max_gate``). Pairs are
    taken cheapest first (``method="greedy"``, the paper's algorithm: transparent, and on
    players metres apart it agrees with the optimal one-to-one assignment);
    ``method="hungarian"`` uses :func:`scipy.optimize.linear_sum_assignment` on the same gated
    costs instead. Horizontal distance, because a hull's centroid rises and falls with the
    pose (a crouch moves it 0.3 m) and says nothing about identity.

Merges
    A track left without a component whose prediction falls on (within ``merge_margin`` of
    the footprint of) a component already taken by another track shares it when that
    component is big enough for all of them (``V >= merge_fraction * sum of their V_ref``):
    the component is assigned to each of them, with the ``MERGED`` flag for those frames,
    never silently to one. The merged tracks' positions are then measured, not guessed: the
    component's vertical voxel runs are split among them by a volume-weighted k-means
    (horizontal distance) started from their predictions, and each track takes its part's
    volume centroid and volume (``merge_split="kmeans"``; ``"predict"`` uses the component
    centroid plus each prediction's offset from the group's instead). Velocities follow
    the parts slowly (``merge_velocity_alpha``, decaying by ``merge_decay`` a frame);
    ``V_ref`` is frozen. Before the split the predictions are kept ``min_separation``
    apart, removing the approaching part of the relative velocity (bodies do not pass
    through each other: players running past shoulder to shoulder keep going, players who
    run into each other and walk on together stop closing instead of swapping sides).
    When the component splits, each track takes the piece its prediction and pre-merge
    volume favour, which restores the identities of players who cross. The component's own
    centroid and volume are kept too (``component_centroid``, ``component_volume``).

Births and deaths
    A track is born when unexplained components link into a chain of ``birth_frames``
    consecutive frames (components present at the start become tracks this way too); its
    chain's frames are its first observations. An unexplained component within
    ``fragment_radius`` of a component at least twice its size (``fragment_fraction``) is a
    fragment of that player (a detached arm) and starts no chain. Tracks never die: a
    track without a component keeps predicting (velocity extrapolated for at most
    ``coast_frames``) and can be picked up again within its growing gate. At the end, tracks observed in fewer than
    ``min_observed`` frames are dropped; the others span the sequence: gaps between
    observations are linearly interpolated (``BRIDGED``), frames before the first or after
    the last observation hold that position (``HELD``).

Ball
    Ball-like components (:attr:`Component.ball`) are linked separately, with a ball's speed
    (``ball_max_speed``, 40 m/s) and no merges; the ``max_ball_tracks`` (1) best-observed
    ball tracks are kept, with kind ``"ball"``.

The result is a :class:`Tracks`: per frame and track the component label (-1 when none),
centroid, volume and flags, with pure correction functions (merge, split, swap, delete)
for the analyst, JSON for the session, and :func:`evaluate_tracks` against the truth.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from workbench.reconstruct.mesh import Component

__all__ = ["Tracks", "TrackerParams", "track_components", "evaluate_tracks", "true_volume_centroids", "save_tracks",
           "load_tracks", "load_component_voxels", "OBSERVED", "BRIDGED", "MERGED", "HELD", "CROWDED", "SCHEMA"]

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
# The result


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

    def copy(self) -> "Tracks":
        return Tracks(self.rate_hz, self.ids.copy(), list(self.kinds), self.label.copy(), self.centroid.copy(),
                      self.volume.copy(), self.flags.copy(), self.component_centroid.copy(),
                      self.component_volume.copy(), copy.deepcopy(self.params))

    # -- corrections (pure: each returns new Tracks) ------------------------------------
    _COLUMNS = ("label", "centroid", "volume", "flags", "component_centroid", "component_volume")

    def _take(self, cols) -> "Tracks":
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

    def delete(self, p: int) -> "Tracks":
        """The tracks without track ``p`` (a phantom, a steward, a duplicate); a component it
        shared is no longer a merge for the others (their centroid becomes the component's)."""
        self._check(p)
        return self._take([q for q in range(self.n_tracks) if q != p])._refresh()

    def merge(self, a: int, b: int) -> "Tracks":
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

    def split(self, p: int, t: int) -> "Tracks":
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

    def swap(self, a: int, b: int, t: int) -> "Tracks":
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

    def _refresh(self) -> "Tracks":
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
    def from_json(cls, doc: dict) -> "Tracks":
        if doc.get("schema") != SCHEMA:
            raise ValueError(f"not a tracks document (schema {doc.get('schema')!r}, expected {SCHEMA!r})")
        T, P = int(doc["n_frames"]), len(doc["ids"])

        def arr(x, shape):
            return np.array(x if np.size(x) else np.zeros(shape), dtype=float).reshape(shape)

        def nan(x, shape):
            a = np.array(x, dtype=object).reshape(shape) if np.size(x) else np.zeros(shape, object)
            return np.where(a == None, np.nan, a).astype(float)  # noqa: E711

        return cls(rate_hz=float(doc["rate_hz"]), ids=doc["ids"], kinds=doc["kinds"],
                   label=np.array(doc["label"], np.int32).reshape(T, P),
                   centroid=arr(doc["centroid"], (T, P, 3)), volume=arr(doc["volume"], (T, P)),
                   flags=np.array(doc["flags"], np.uint8).reshape(T, P),
                   component_centroid=nan(doc["component_centroid"], (T, P, 3)),
                   component_volume=nan(doc["component_volume"], (T, P)), params=dict(doc.get("params", {})))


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
# The tracker


@dataclass
class TrackerParams:
    """Every number of :func:`track_components` (see the module docstring)."""

    max_speed: float = 10.0           # m/s, players
    slack: float = 0.3                # m, gate for centroid jitter of the hull
    max_gate: float = 5.0             # m
    w_volume: float = 1.0             # metres of cost per unit of relative volume change
    method: str = "greedy"            # or "hungarian"
    birth_frames: int = 3
    min_observed: int = 5
    coast_frames: int = 10            # velocity extrapolation of a lost track, frames
    velocity_alpha: float = 0.5       # EMA weight of the newest velocity measurement
    volume_alpha: float = 0.2         # EMA weight of the newest single-player volume
    merges: bool = True
    merge_margin: float = 0.3         # m, prediction to component footprint
    merge_fraction: float = 0.7       # component volume / sum of the sharers' volumes, at least
    merge_max_gap: int = 5            # frames since last seen for a track to join a merge
    merge_decay: float = 0.95         # velocity factor per merged frame
    min_separation: float = 0.35      # m, closest two merged players' predictions are kept (0: off)
    merge_split: str = "kmeans"       # merged positions: "kmeans" of the component, or "predict"
    merge_velocity_alpha: float = 0.3 # EMA weight of a k-means position's velocity
    fragment_radius: float = 0.5      # m
    fragment_fraction: float = 0.5
    crowd_ratio: float = 1.7


@dataclass
class _Track:
    obs: dict                          # t -> (label, centroid, volume, comp centroid, comp volume, merged)
    last_t: int
    pos: np.ndarray
    vel: np.ndarray
    vref: float
    n: int = 1

    def predict(self, t: int, dt: float, coast: int) -> np.ndarray:
        gap = min(t - self.last_t, coast)
        return self.pos + self.vel * gap * dt


def _pairs(cost: np.ndarray, method: str) -> list[tuple[int, int]]:
    """One-to-one pairs (row, column) of finite cost, cheapest first or optimal."""
    if cost.size == 0:
        return []
    if method == "hungarian":
        big = 1e6
        c = np.where(np.isfinite(cost), cost, big)
        r, k = linear_sum_assignment(c)
        return [(int(a), int(b)) for a, b in zip(r, k) if c[a, b] < big]
    if method != "greedy":
        raise ValueError(f"method must be 'greedy' or 'hungarian', not {method!r}")
    rows, cols = np.nonzero(np.isfinite(cost))
    order = np.argsort(cost[rows, cols], kind="stable")
    used_r, used_c, out = set(), set(), []
    for o in order:
        a, b = int(rows[o]), int(cols[o])
        if a in used_r or b in used_c:
            continue
        used_r.add(a)
        used_c.add(b)
        out.append((a, b))
    return out


def _cost(pred: np.ndarray, vref: np.ndarray, gate: np.ndarray, cen: np.ndarray, vol: np.ndarray,
          w_volume: float) -> np.ndarray:
    d = np.sqrt(((pred[:, None, :2] - cen[None, :, :2]) ** 2).sum(-1))
    rv = np.minimum(np.abs(vol[None] - vref[:, None]) / np.maximum(vref[:, None], 1e-9), 2.0)
    c = d + w_volume * rv
    c[d > gate[:, None]] = np.inf
    return c


def _keep_apart(trs: list, pred: np.ndarray, t: int, dt: float, p: TrackerParams) -> np.ndarray:
    """Predictions of merged tracks adjusted so that bodies do not pass through each other.

    For each pair whose predictions come closer than ``min_separation`` (horizontally), the
    approaching part of their relative velocity along the line between their last
    positions is removed (an inelastic contact: both velocities change, half each), and
    what remains of the overlap is pushed apart along that line. Players running past each
    other shoulder to shoulder keep their tangential motion and pass; players who run into
    each other and then walk together stop approaching instead of swapping sides.
    """
    pred = np.array(pred, float)
    k = len(trs)
    for _ in range(2):
        for i in range(k):
            for j in range(i + 1, k):
                r = pred[i, :2] - pred[j, :2]
                if np.hypot(*r) >= p.min_separation:
                    continue
                r0 = trs[i].pos[:2] - trs[j].pos[:2]
                n0 = np.hypot(*r0)
                nr = np.hypot(*r)
                rhat = r0 / n0 if n0 > 1e-6 else (r / nr if nr > 1e-6 else np.array([1.0, 0.0]))
                ur = float((trs[i].vel[:2] - trs[j].vel[:2]) @ rhat)
                if ur < 0:
                    trs[i].vel[:2] -= 0.5 * ur * rhat
                    trs[j].vel[:2] += 0.5 * ur * rhat
                    pred[i] = trs[i].predict(t, dt, p.coast_frames)
                    pred[j] = trs[j].predict(t, dt, p.coast_frames)
                    r = pred[i, :2] - pred[j, :2]
                along = float(r @ rhat)
                tang = r - along * rhat
                need = np.sqrt(max(p.min_separation ** 2 - tang @ tang, 0.0))
                if along < need:
                    shift = 0.5 * (need - along) * rhat
                    pred[i, :2] += shift
                    pred[j, :2] -= shift
    return pred


def _split_component(c: Component, init: np.ndarray, iterations: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Split a merged component among k tracks: weighted k-means of its vertical voxel runs
    (horizontal distance), started from the tracks' predictions.

    Returns the volume centroid of each part (k, 3), world metres, and its share of the
    component's volume (k,). A part left empty keeps its prediction (and a zero share).
    """
    r = c.runs.astype(float)
    v = c.voxel
    xy = (r[:, :2] + 0.5) * v
    z = (r[:, 2] + 0.5 * (r[:, 3] - 1) + 0.5) * v
    wt = r[:, 3]
    cen = np.array(init, float)[:, :2].copy()
    k = len(cen)
    lab = None
    for _ in range(iterations):
        d = ((xy[:, None, :] - cen[None]) ** 2).sum(-1)
        new = d.argmin(1)
        if lab is not None and np.array_equal(new, lab):
            break
        lab = new
        for q in range(k):
            m = lab == q
            if m.any():
                cen[q] = (wt[m, None] * xy[m]).sum(0) / wt[m].sum()
    out = np.array(init, float).copy()
    share = np.zeros(k)
    for q in range(k):
        m = lab == q
        if m.any():
            out[q, :2] = cen[q]
            out[q, 2] = (wt[m] * z[m]).sum() / wt[m].sum()
            share[q] = wt[m].sum() / wt.sum()
    return out, share


def _link(frames: list, dt: float, p: TrackerParams) -> list[_Track]:
    """Link one class of components (players, or balls) through the frames."""
    tracks: list[_Track] = []
    chains: list[_Track] = []
    for t, comps in enumerate(frames):
        m = len(comps)
        cen = np.array([c.centroid for c in comps], float).reshape(m, 3)
        vol = np.array([c.volume for c in comps], float)
        claim: dict[int, list[int]] = {}
        free = np.ones(m, bool)
        n = len(tracks)
        if n and m:
            pred = np.array([tr.predict(t, dt, p.coast_frames) for tr in tracks])
            gap = np.array([t - tr.last_t for tr in tracks])
            gate = np.minimum(p.slack + p.max_speed * dt * gap, p.max_gate)
            vref = np.array([tr.vref for tr in tracks])
            for a, b in _pairs(_cost(pred, vref, gate, cen, vol, p.w_volume), p.method):
                claim[b] = [a]
                free[b] = False
            if p.merges and claim:
                assigned = {a for v in claim.values() for a in v}
                lost = [a for a in range(n) if a not in assigned and gap[a] <= p.merge_max_gap]
                cand = []
                for a in lost:
                    for b in claim:
                        bb = comps[b].bbox
                        if np.all(pred[a, :2] >= bb[0, :2] - p.merge_margin) and \
                                np.all(pred[a, :2] <= bb[1, :2] + p.merge_margin):
                            d = comps[b].horizontal_distance(pred[a])
                            if d <= p.merge_margin:
                                cand.append((d, a, b))
                taken = set()
                for d, a, b in sorted(cand):
                    if a in taken:
                        continue
                    need = p.merge_fraction * (sum(tracks[x].vref for x in claim[b]) + tracks[a].vref)
                    if vol[b] >= need:
                        claim[b].append(a)
                        taken.add(a)
            for b, group in claim.items():
                c = comps[b]
                if len(group) == 1:
                    tr = tracks[group[0]]
                    step = (t - tr.last_t) * dt
                    v = np.zeros(3)
                    v[:2] = (c.centroid[:2] - tr.pos[:2]) / step
                    tr.vel = v if tr.n == 1 else p.velocity_alpha * v + (1 - p.velocity_alpha) * tr.vel
                    s = np.linalg.norm(tr.vel)
                    if s > p.max_speed:
                        tr.vel *= p.max_speed / s
                    tr.vref = (1 - p.volume_alpha) * tr.vref + p.volume_alpha * c.volume
                    tr.pos, tr.last_t, tr.n = c.centroid.copy(), t, tr.n + 1
                    tr.obs[t] = (c.label, c.centroid.copy(), c.volume, c.centroid.copy(), c.volume, False)
                else:
                    trs = [tracks[a] for a in group]
                    w = np.array([tr.vref for tr in trs])
                    gp = _keep_apart(trs, pred[group], t, dt, p) if p.min_separation > 0 else pred[group]
                    if p.merge_split == "kmeans":
                        est_all, share = _split_component(c, gp)
                    else:
                        pg = (w[:, None] * gp).sum(0) / w.sum()
                        est_all = c.centroid + (gp - pg)
                        est_all[:, :2] = np.clip(est_all[:, :2], c.bbox[0, :2], c.bbox[1, :2])
                        est_all[:, 2] = c.centroid[2]
                        share = w / w.sum()
                    for tr, est, sh in zip(trs, est_all, share):
                        if p.merge_split == "kmeans":
                            step = (t - tr.last_t) * dt
                            v = np.zeros(3)
                            v[:2] = (est[:2] - tr.pos[:2]) / step
                            a_ = p.merge_velocity_alpha
                            tr.vel = (a_ * v + (1 - a_) * tr.vel) * p.merge_decay
                        else:
                            tr.vel = tr.vel * p.merge_decay
                        sp = np.linalg.norm(tr.vel)
                        if sp > p.max_speed:
                            tr.vel *= p.max_speed / sp
                        tr.pos, tr.last_t, tr.n = est.copy(), t, tr.n + 1
                        tr.obs[t] = (c.label, est.copy(), c.volume * sh, c.centroid.copy(), c.volume, True)
        # unexplained components: fragments of a taken one, or chains toward new tracks
        rest = []
        for b in np.flatnonzero(free):
            frag = False
            for k in range(m):
                if k != b and vol[b] < p.fragment_fraction * vol[k] and \
                        np.abs(cen[b, :2] - cen[k, :2]).max() < p.fragment_radius + 0.5 * comps[k].extent[:2].max() \
                        and comps[k].horizontal_distance(cen[b]) <= p.fragment_radius:
                    frag = True
                    break
            if not frag:
                rest.append(int(b))
        nxt = []
        if chains and rest:
            pred = np.array([ch.predict(t, dt, p.coast_frames) for ch in chains])
            vref = np.array([ch.vref for ch in chains])
            gate = np.full(len(chains), p.slack + p.max_speed * dt)
            sub = np.array(rest)
            for a, j in _pairs(_cost(pred, vref, gate, cen[sub], vol[sub], p.w_volume), p.method):
                b = int(sub[j])
                ch, c = chains[a], comps[b]
                v = np.zeros(3)
                v[:2] = (c.centroid[:2] - ch.pos[:2]) / dt
                ch.vel = v if ch.n == 1 else p.velocity_alpha * v + (1 - p.velocity_alpha) * ch.vel
                ch.vref = (1 - p.volume_alpha) * ch.vref + p.volume_alpha * c.volume
                ch.pos, ch.last_t, ch.n = c.centroid.copy(), t, ch.n + 1
                ch.obs[t] = (c.label, c.centroid.copy(), c.volume, c.centroid.copy(), c.volume, False)
                nxt.append(ch)
                rest.remove(b)
        for b in rest:
            c = comps[b]
            nxt.append(_Track({t: (c.label, c.centroid.copy(), c.volume, c.centroid.copy(), c.volume, False)},
                              t, c.centroid.copy(), np.zeros(3), c.volume))
        chains = []
        for ch in nxt:
            if len(ch.obs) >= p.birth_frames:
                tracks.append(ch)
            else:
                chains.append(ch)
    # a sequence shorter than the birth delay: its full-length chains are tracks
    T = len(frames)
    tracks += [ch for ch in chains if len(ch.obs) >= min(p.birth_frames, T) and len(ch.obs) == T]
    return [tr for tr in tracks if len(tr.obs) >= min(p.min_observed, T)]


def track_components(frames: list, rate_hz: float, *, track_ball: bool = True, ball_max_speed: float = 40.0,
                     ball_max_gate: float = 30.0, max_ball_tracks: int = 1, **params) -> Tracks:
    """Link each frame's components into tracks that span the sequence (paper 3.3).

    Parameters
    ----------
    frames : list of list of Component
        ``frames[t]``: the components of frame t (:func:`~workbench.reconstruct.mesh.connected_components`).
    rate_hz : float
    track_ball : bool
        Link the ball-like components into ball tracks (else they are ignored).
    ball_max_speed, ball_max_gate : float
        Gate of the ball tracks (m/s, m).
    max_ball_tracks : int
        Ball tracks kept (the best observed).
    **params
        Fields of :class:`TrackerParams` (``max_speed``, ``w_volume``, ``method``,
        ``birth_frames``, ``min_observed``, ``merge_margin``, ...).

    Returns
    -------
    Tracks
        Player tracks ordered by first observation (then x), ball tracks last.
    """
    p = TrackerParams(**params)
    dt = 1.0 / float(rate_hz)
    T = len(frames)
    players = [[c for c in f if not c.ball] for f in frames]
    tracks = _link(players, dt, p)
    tracks.sort(key=lambda tr: (min(tr.obs), float(tr.obs[min(tr.obs)][1][0])))
    kinds = ["player"] * len(tracks)
    if track_ball:
        bp = dataclasses.replace(p, max_speed=ball_max_speed, max_gate=ball_max_gate, slack=0.5, merges=False,
                                 w_volume=0.5, min_observed=min(p.min_observed, 3), fragment_fraction=0.0)
        balls = _link([[c for c in f if c.ball] for f in frames], dt, bp)
        balls.sort(key=lambda tr: -len(tr.obs))
        balls = balls[:max_ball_tracks]
        tracks += balls
        kinds += ["ball"] * len(balls)
    P = len(tracks)
    label = np.full((T, P), -1, np.int32)
    cen = np.zeros((T, P, 3))
    vol = np.zeros((T, P))
    ccen = np.full((T, P, 3), np.nan)
    cvol = np.full((T, P), np.nan)
    flags = np.zeros((T, P), np.uint8)
    for k, tr in enumerate(tracks):
        for t, (lab, c, v, cc, cv, merged) in tr.obs.items():
            label[t, k], cen[t, k], vol[t, k], ccen[t, k], cvol[t, k] = lab, c, v, cc, cv
            flags[t, k] = MERGED if merged else 0
    player_cols = [k for k in range(P) if kinds[k] == "player"]
    if player_cols:
        single = [cvol[:, k][(label[:, k] >= 0) & (flags[:, k] == 0)] for k in player_cols]
        med = np.median(np.concatenate(single)) if sum(len(s) for s in single) else np.nan
        if np.isfinite(med):
            for k in player_cols:
                flags[:, k] |= np.where(cvol[:, k] >= p.crowd_ratio * med, CROWDED, 0).astype(np.uint8)
    out = Tracks(rate_hz=float(rate_hz), ids=np.arange(P), kinds=kinds, label=label, centroid=cen, volume=vol,
                 flags=flags, component_centroid=ccen, component_volume=cvol,
                 params={**dataclasses.asdict(p), "track_ball": track_ball, "ball_max_speed": ball_max_speed,
                         "ball_max_gate": ball_max_gate, "max_ball_tracks": max_ball_tracks})
    return out._refresh()


# ---------------------------------------------------------------------------------------
# Session


def save_tracks(session, tracks: Tracks, frames: list | None = None, name: str = "tracks") -> None:
    """Store tracks as the JSON product ``name``; with ``frames`` (the components the
    tracks were made from) also the voxels of every component a track uses, as the array
    ``<name>_voxels`` (int32 (N, 3) lattice indices, layout "free"), indexed in the JSON
    by ``voxels.index``: rows ``[frame, label, start, stop]``. A merged component is
    stored once. Meshes follow from the voxels (:func:`~workbench.reconstruct.mesh.component_mesh`)."""
    doc = tracks.to_json()
    if frames is not None:
        tt, pp = np.nonzero(tracks.label >= 0)
        used = sorted({(int(t), int(tracks.label[t, p])) for t, p in zip(tt, pp)})
        by_label = [{c.label: c for c in f} for f in frames]
        parts, index, start, voxel = [], [], 0, None
        for t, lab in used:
            c = by_label[t].get(lab)
            if c is None:
                raise ValueError(f"frame {t}: no component labelled {lab}")
            voxel = c.voxel
            parts.append(np.asarray(c.indices, np.int32))
            index.append([t, lab, start, start + len(c.indices)])
            start += len(c.indices)
        data = np.concatenate(parts) if parts else np.zeros((0, 3), np.int32)
        array = f"{name}_voxels"
        session.put_array(array, data, layout="free", attrs={"voxel": voxel, "units": "lattice index"})
        doc["voxels"] = {"array": array, "voxel": voxel, "index": index}
    session.put_json(name, doc)


def load_tracks(session, name: str = "tracks") -> Tracks:
    """Tracks stored by :func:`save_tracks`."""
    return Tracks.from_json(session.json(name))


def load_component_voxels(session, t: int, p: int, name: str = "tracks") -> np.ndarray:
    """Voxel indices (n, 3) of track ``p``'s component at frame ``t`` (empty when bridged).

    Its mesh: ``Component.from_indices(voxels, doc["voxels"]["voxel"]).mesh()``."""
    doc = session.json(name)
    lab = doc["label"][t][p]
    vox = doc.get("voxels")
    if lab < 0 or vox is None:
        return np.zeros((0, 3), np.int32)
    for ft, fl, s, e in vox["index"]:
        if ft == t and fl == lab:
            return np.asarray(session.array(vox["array"])[s:e], np.int32)
    raise KeyError(f"frame {t} component {lab} not stored")


# ---------------------------------------------------------------------------------------
# Evaluation against the truth


def true_volume_centroids(scene, frames=None, voxel: float = 0.03) -> np.ndarray:
    """Volume centroids of the true bodies, (T, A, 3) world metres (NaN for frames not asked).

    The reference for the centroid error: a track's centroid is a volume centroid, which
    sits 5-15 cm from the root link horizontally depending on the pose. At 3 cm voxels the
    centroid is good to a few millimetres; about 3 ms per body.
    """
    from workbench.library.body import voxelize_body

    T, A = scene.truth.root.shape[:2]
    frames = range(T) if frames is None else frames
    out = np.full((T, A, 3), np.nan)
    for t in frames:
        for a in range(A):
            g = voxelize_body(scene.actors[a].skeleton, scene.link_frames(t, a), voxel)
            out[t, a] = g.points().mean(0)
    return out


def _stats_cm(err: np.ndarray) -> dict:
    err = np.asarray(err, float)
    if len(err) == 0:
        return {"n": 0, "mean": None, "median": None, "p95": None, "max": None}
    e = 100 * err
    return {"n": int(len(e)), "mean": float(e.mean()), "median": float(np.median(e)),
            "p95": float(np.percentile(e, 95)), "max": float(e.max())}


def _truth_merges(frames: list, X: np.ndarray, radius: float) -> np.ndarray:
    """(T, A) int: the component holding each true actor (its footprint within ``radius``
    of the actor's centroid), -1 for none; actors sharing one are merged."""
    from scipy.spatial import cKDTree

    T, A = X.shape[:2]
    out = np.full((T, A), -1, int)
    for t in range(min(T, len(frames))):
        comps = [c for c in frames[t] if not c.ball]
        if not comps:
            continue
        fps = [c.footprint() for c in comps]
        owner = np.concatenate([np.full(len(f), c.label) for f, c in zip(fps, comps)])
        tree = cKDTree(np.concatenate(fps))
        ok = np.isfinite(X[t, :, 0])
        d, i = tree.query(X[t, ok, :2])
        out[t, np.flatnonzero(ok)] = np.where(d <= radius, owner[i], -1)
    return out


def evaluate_tracks(tracks: Tracks, truth_root: np.ndarray, truth_roles=None, *, truth_centroid=None,
                    centroid_offset=(0.0, 0.0, 0.0), truth_ball=None, frames: list | None = None,
                    match_radius: float = 1.0, merge_radius: float = 0.1) -> dict:
    """Score player (and ball) tracks against the truth of a synthetic scene.

    Parameters
    ----------
    tracks : Tracks
    truth_root : ndarray, shape (T, A, 3)
        True root positions of the A actors (players and referee).
    truth_roles : sequence of str, optional
        Role per actor (reported per role).
    truth_centroid : ndarray (T, A, 3), optional
        True volume centroids (:func:`true_volume_centroids`): the reference for the
        centroid error. Without it the reference is ``truth_root + centroid_offset``
        (the report says which), good to 5-15 cm horizontally. Frames left NaN (centroids
        computed on a subset of frames) are scored for identity and merges on the root
        plus the actor's mean offset, and left out of the centroid error.
    truth_ball : ndarray (T, 3), optional
        True ball centre; scores the ball track if there is one.
    frames : list of list of Component, optional
        The components tracked; needed for the truth of merges (actors whose component
        holds another actor too).
    match_radius : float
        Horizontal distance (m) within which a track may match an actor in a frame.
    merge_radius : float
        An actor is in a component when the component's footprint comes within this
        distance (m) of the actor's centroid.

    Returns
    -------
    dict
        ``identity`` (track id -> actor, by the Hungarian algorithm on the mean horizontal
        distance over the sequence), ``id_switches`` (MOT: frames where an actor's matched
        track differs from its previous one, per-frame Hungarian within ``match_radius``),
        ``track_switches`` (frames where a track's matched actor changes),
        ``fragmented_actors`` (actors matched by more than one track over the sequence),
        ``misses`` / ``false_positives`` (actor-frames / track-frames without a match),
        ``mota``, ``identity_precision`` (matched actor-frames whose track is the actor's
        identity track), ``merges`` (truth and marks), ``centroid_error_cm`` (against each
        actor's identity track: all frames, and split by observed alone / merged /
        bridged or held; 3D and horizontal), ``per_role`` and ``ball``.
    """
    root = np.asarray(truth_root, float)
    T, A = root.shape[:2]
    if tracks.n_frames != T:
        raise ValueError(f"tracks have {tracks.n_frames} frames, truth {T}")
    if truth_centroid is not None:
        Xe = np.asarray(truth_centroid, float).copy()
        known = np.isfinite(Xe).all(-1)
        # frames without a true centroid: identity and merges use the root plus the actor's
        # mean centroid offset; the centroid error uses the true centroids only
        off = np.where(known[..., None], Xe - root, np.nan)
        with np.errstate(invalid="ignore"):
            mean_off = np.nanmean(off, axis=0) if known.any() else np.zeros((A, 3))
        mean_off = np.where(np.isfinite(mean_off), mean_off, np.asarray(centroid_offset, float))
        X = np.where(known[..., None], Xe, root + mean_off[None])
        n_known = int(known.all(1).sum())
        reference = "true volume centroid" if n_known == T else \
            f"true volume centroid ({n_known} of {T} frames; root + mean offset elsewhere, for identity only)"
    else:
        X = root + np.asarray(centroid_offset, float)
        Xe = X
        reference = f"root + {list(map(float, centroid_offset))}"
    roles = list(truth_roles) if truth_roles is not None else ["player"] * A
    cols = tracks.players()
    P = len(cols)
    C = tracks.centroid[:, cols]
    flags = tracks.flags[:, cols]
    ids = tracks.ids[cols]
    dh = np.sqrt(((C[:, :, None, :2] - X[:, None, :, :2]) ** 2).sum(-1))        # (T, P, A)
    valid = np.isfinite(dh)
    # global identity
    ident = {}
    track_of = np.full(A, -1)
    if P and A:
        mean = np.where(valid, dh, 0).sum(0) / np.maximum(valid.sum(0), 1)
        mean[valid.sum(0) == 0] = np.inf
        r, c = linear_sum_assignment(np.where(np.isfinite(mean), mean, 1e9))
        for a, b in zip(r, c):
            if mean[a, b] <= match_radius:
                ident[int(ids[a])] = int(b)
                track_of[b] = a
    # per-frame matches
    match = np.full((T, A), -1)
    for t in range(T):
        if not P:
            break
        d = np.where(valid[t], dh[t], np.inf)
        cc = np.where(d <= match_radius, d, 1e9)
        r, c = linear_sum_assignment(cc)
        for a, b in zip(r, c):
            if cc[a, b] < 1e9:
                match[t, b] = a
    idsw = np.zeros(A, int)
    for a in range(A):
        last = -1
        for t in range(T):
            m = match[t, a]
            if m >= 0:
                if last >= 0 and m != last:
                    idsw[a] += 1
                last = m
    tsw = 0
    for p_ in range(P):
        last = -1
        for t in range(T):
            hit = np.flatnonzero(match[t] == p_)
            if len(hit):
                if last >= 0 and hit[0] != last:
                    tsw += 1
                last = hit[0]
    covered = [sorted({int(ids[m]) for m in match[:, a] if m >= 0}) for a in range(A)]
    fragmented = [a for a in range(A) if len(covered[a]) > 1]
    misses = int((match < 0).sum())
    matched_tracks = np.zeros((T, P), bool)
    for t in range(T):
        matched_tracks[t, match[t][match[t] >= 0]] = True
    fp = int((~matched_tracks).sum())
    n_gt = T * A
    correct = sum(int(match[t, a] == track_of[a]) for t in range(T) for a in range(A)
                  if match[t, a] >= 0 and track_of[a] >= 0)
    # centroid error against the identity track
    groups = {"all": [], "observed": [], "merged": [], "bridged": []}
    groups_h = {k: [] for k in groups}
    per_role: dict = {}
    for a in range(A):
        p_ = track_of[a]
        if p_ < 0:
            continue
        ok = np.isfinite(Xe[:, a]).all(1)
        e3 = np.linalg.norm(C[ok, p_] - Xe[ok, a], axis=1)
        eh = np.sqrt(((C[ok, p_, :2] - Xe[ok, a, :2]) ** 2).sum(1))
        f = flags[ok, p_]
        masks = {"all": np.ones(len(f), bool), "observed": (f & OBSERVED > 0) & (f & MERGED == 0),
                 "merged": f & MERGED > 0, "bridged": f & (BRIDGED | HELD) > 0}
        for k, msk in masks.items():
            groups[k].append(e3[msk])
            groups_h[k].append(eh[msk])
        per_role.setdefault(roles[a], []).append(e3)
    cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0)  # noqa: E731
    err = {k: {"3d": _stats_cm(cat(groups[k])), "horizontal": _stats_cm(cat(groups_h[k]))} for k in groups}
    # merges
    merges = {"track_merged_frames": int((flags & MERGED > 0).sum()),
              "track_crowded_frames": int((flags & CROWDED > 0).sum())}
    if frames is not None:
        holder = _truth_merges(frames, X, merge_radius)
        truth_merged = np.zeros((T, A), bool)
        for t in range(T):
            h = holder[t]
            for a in range(A):
                truth_merged[t, a] = h[a] >= 0 and (h == h[a]).sum() > 1
        marked = np.zeros((T, A), bool)
        for a in range(A):
            if track_of[a] >= 0:
                marked[:, a] = (flags[:, track_of[a]] & (MERGED | CROWDED)) > 0
        tm = int(truth_merged.sum())
        flagged_tracks = flags & MERGED > 0
        false_marks = 0
        for t in range(T):
            for p_ in np.flatnonzero(flagged_tracks[t]):
                a = np.flatnonzero(track_of == p_)
                if len(a) == 0 or not truth_merged[t, a[0]]:
                    false_marks += 1
        merges.update({"truth_frames": int(truth_merged.any(1).sum()), "truth_actor_frames": tm,
                       "marked_actor_frames": int((truth_merged & marked).sum()),
                       "recall": float((truth_merged & marked).sum() / tm) if tm else None,
                       "false_marks": int(false_marks),
                       "frames": np.flatnonzero(truth_merged.any(1)).tolist()})
    out = {"reference": reference, "n_frames": T, "n_actors": A, "n_tracks": P,
           "identity": ident, "unmatched_tracks": [int(i) for i in ids if int(i) not in ident],
           "unmatched_actors": [a for a in range(A) if track_of[a] < 0],
           "id_switches": int(idsw.sum()), "id_switches_per_actor": idsw.tolist(), "track_switches": int(tsw),
           "fragmented_actors": fragmented, "n_fragmented": len(fragmented), "tracks_per_actor": covered,
           "misses": misses, "false_positives": fp,
           "mota": float(1 - (misses + fp + idsw.sum()) / n_gt) if n_gt else None,
           "identity_precision": float(correct / max(int((match >= 0).sum()), 1)),
           "merges": merges, "centroid_error_cm": err,
           "per_role": {r: _stats_cm(cat(v)) for r, v in per_role.items()}}
    if truth_ball is not None:
        B = np.asarray(truth_ball, float)
        bcols = tracks.balls()
        if len(bcols):
            b = bcols[0]
            e = np.linalg.norm(tracks.centroid[:, b] - B, axis=1)
            o = tracks.observed[:, b]
            out["ball"] = {"observed_fraction": float(o.mean()), "error_observed_cm": _stats_cm(e[o]),
                           "error_all_cm": _stats_cm(e), "within_50cm": float((e < 0.5).mean())}
        else:
            out["ball"] = {"observed_fraction": 0.0, "error_observed_cm": _stats_cm([]),
                           "error_all_cm": _stats_cm([]), "within_50cm": 0.0}
    return out
