"""The class of a track: a player, the ball, or clutter (a phantom volume, a steward).

The tracker follows every component big enough to be a person (or ball-like), so phantom
volumes of the hull (a shadow or a reflection keyed in every camera) and people who are
not in the play (stewards, photographers on the run-off) become tracks too. Matching them
against the library gives proxies to nobody. :func:`classify_tracks` sorts the tracks
into :data:`CATEGORIES` from what any recording has (no truth at inference): the
tracker's kind, the track's lifetime, its volume and height, its motion and where it is
on the pitch (:class:`TrackFeatures`); :class:`ClassParams` holds the thresholds.

The rules, in order (the first that applies decides; :attr:`TrackClass.reason` says which):

1. the tracker made it a ball track (``Tracks.kinds``): ``ball``;
2. observed for less than ``min_lifetime_s`` (or half the session, if that is shorter):
   ``clutter`` (a fragment);
3. median top below ``min_height_m`` over the frames where it is alone: ``clutter`` (no
   standing or running person is that low; a crouch lowers a player's top for a few
   frames, not its median over the sequence);
4. median volume below ``min_volume_m3`` (alone): ``clutter``;
5. still (median speed below ``still_speed_m_s``) *and* off the pitch (median distance
   outside the touch and goal lines above ``off_pitch_m``): ``clutter``, a steward or a
   photographer. A player who stands still on the pitch stays a player, as does one
   who runs over the touchline;
6. still *and* a median top below ``still_height_m``: ``clutter`` (a phantom volume near
   the play; a player standing still stands upright);
7. otherwise ``player`` (players and referee: everyone matched against the library).

The thresholds were chosen on the synthetic truth (``workbench tracks SESSION classify``
scores them where there is one): the players' and referee's median tops were 1.40-1.78 m
(moving) and 1.74 m (the one standing still all along), their median speeds 0.9-3.5 m/s
moving and under 0.1 m/s standing; the phantom volumes near the play had tops of 0.94,
1.02 and 1.42 m at 0.12-0.41 m/s; the steward stood 1.5 m off the pitch at 0.09 m/s
(the demo scene at seed 0 on keyed mattes, and at seed 1 with four phantoms on the
degraded mattes; the README has the scores).

The analyst's word wins: an *override* (``workbench tracks SESSION classify --set
ID=clutter``) is kept through re-classification. Where the classes are stored and how an
override is saved and undone: :mod:`workbench.reconstruct.tracks` (the tracks document's
``classes`` field, :func:`~workbench.reconstruct.tracks.classify_session`,
:func:`~workbench.reconstruct.tracks.set_track_class`).

This module is pure: it reads a :class:`~workbench.reconstruct.tracks.Tracks` (duck-typed,
so that the tracks module can import it) and the components' tops, and writes nothing.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

__all__ = ["CATEGORIES", "ClassParams", "TrackFeatures", "TrackClass", "check_category", "component_tops",
           "track_features", "classify_tracks", "classes_to_json", "classes_from_json", "player_ids"]

CATEGORIES = ("player", "ball", "clutter")
"""The classes of a track: ``player`` (players and referee, matched and given a proxy),
``ball`` (the tracker's ball track), ``clutter`` (phantom volumes, stewards; no proxy)."""

_MERGED = 4   # workbench.reconstruct.tracks.MERGED (not imported: that module imports this one)


@dataclass(frozen=True)
class ClassParams:
    """Thresholds of :func:`classify_tracks` (rules in the module's docstring).

    Attributes
    ----------
    min_lifetime_s : float
        Seconds a track must be observed (have a component) to be anything but clutter
        (half the session's length when that is shorter).
    min_height_m : float
        Median top of the track's component above the pitch (metres, over the frames it is
        alone) below which it is clutter.
    min_volume_m3 : float
        Median volume of its component (cubic metres, alone) below which it is clutter:
        under half a body's own volume (the synthetic bodies' true volumes are 0.049-0.060
        m3, measured on the matching tests' session; their hulls are bigger still).
    still_speed_m_s : float
        Median horizontal speed (m/s, of the centroid smoothed over ``smooth_s``) below
        which a track is still.
    off_pitch_m : float
        Median distance outside the pitch's touch and goal lines (metres) beyond which a
        still track is a steward.
    still_height_m : float
        Median top (metres) below which a still track is a phantom volume.
    pitch_size_m : tuple of float
        (length, width) of the pitch, metres, centred on the world origin (DESIGN.md: X
        along the length); 105 x 68 as :class:`~workbench.capture.pitch.Pitch`.
    smooth_s : float
        Half-width of the moving average over the centroid before the speed, seconds
        (the centroid of a hull jitters by a few centimetres from frame to frame).
    """

    min_lifetime_s: float = 0.4
    min_height_m: float = 1.25
    min_volume_m3: float = 0.02
    still_speed_m_s: float = 0.2
    off_pitch_m: float = 0.3
    still_height_m: float = 1.55
    pitch_size_m: tuple = (105.0, 68.0)
    smooth_s: float = 0.2

    def __post_init__(self):
        from workbench.errors import ParameterError, check_range

        src = "ClassParams"
        for f in ("min_lifetime_s", "min_height_m", "min_volume_m3", "still_speed_m_s", "off_pitch_m", "still_height_m",
                  "smooth_s"):
            check_range(src, f, getattr(self, f), lo=0)
        size = self.pitch_size_m
        if not isinstance(size, (tuple, list)) or len(size) != 2:
            raise ParameterError(src, "pitch_size_m", f"must be (length, width) in metres, got {size!r}")
        for v in size:
            check_range(src, "pitch_size_m", v, lo=0, lo_open=True)

    def as_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> ClassParams:
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in names})


@dataclass(frozen=True)
class TrackFeatures:
    """What :func:`classify_tracks` looks at, per track (None where there is nothing to measure).

    Attributes
    ----------
    kind : str
        The tracker's kind (``"player"`` or ``"ball"``).
    lifetime_s : float
        Seconds with a component (observed frames over the rate).
    observed_fraction : float
        Share of the session's frames with a component.
    volume_m3 : float or None
        Median component volume over the frames where the track is alone (not merged),
        cubic metres.
    height_m : float or None
        Median top of the component above the pitch over the same frames, metres (None
        without the components' tops).
    speed_m_s : float or None
        Median horizontal speed of the smoothed centroid over consecutive observed
        frames, m/s.
    path_m : float
        Horizontal distance between the first and the last observed centroid, metres.
    off_pitch_m : float or None
        Median distance of the centroid outside the pitch's lines (0 inside), metres.
    """

    kind: str
    lifetime_s: float
    observed_fraction: float
    volume_m3: float | None
    height_m: float | None
    speed_m_s: float | None
    path_m: float
    off_pitch_m: float | None

    def as_dict(self) -> dict:
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in dataclasses.asdict(self).items()}


@dataclass(frozen=True)
class TrackClass:
    """The class of one track.

    Attributes
    ----------
    track_id : int
        ``Tracks.ids`` entry.
    category : str
        The class in force, one of :data:`CATEGORIES`: the analyst's override if there
        is one, else the classifier's.
    auto : str
        The classifier's class.
    override : str or None
        The analyst's class, when set.
    reason : str
        Why the classifier chose ``auto`` (the rule and the figures).
    features : TrackFeatures or None
    """

    track_id: int
    category: str
    auto: str
    override: str | None
    reason: str
    features: TrackFeatures | None = None

    @property
    def is_player(self) -> bool:
        """Whether the track is matched and given a proxy."""
        return self.category == "player"

    @property
    def is_clutter(self) -> bool:
        return self.category == "clutter"

    def as_dict(self) -> dict:
        return {"id": self.track_id, "class": self.category, "auto": self.auto, "override": self.override,
                "reason": self.reason, "features": None if self.features is None else self.features.as_dict()}


def check_category(category: str, source: str = "track class") -> str:
    """``category`` if it is one of :data:`CATEGORIES`, else a ValueError naming them."""
    if category not in CATEGORIES:
        raise ValueError(f"{source}: unknown class {category!r}; one of {', '.join(CATEGORIES)}")
    return category


# ---------------------------------------------------------------------------------------
# Features


def component_tops(tracks, frames) -> np.ndarray:
    """Top above the pitch of each track's component, (T, P) metres (NaN where none).

    Parameters
    ----------
    tracks : Tracks
    frames : list of T lists
        Each frame's components, indexed by ``tracks.label``: :class:`~workbench.reconstruct.mesh.Component`
        objects (their ``height``) or their dicts as the ``cvh_frames`` product stores them
        (``"height"``).
    """
    T, P = tracks.label.shape
    out = np.full((T, P), np.nan)
    for t in range(min(T, len(frames))):
        comps = frames[t]
        for p in range(P):
            lab = int(tracks.label[t, p])
            if 0 <= lab < len(comps):
                c = comps[lab]
                out[t, p] = float(c["height"] if isinstance(c, dict) else c.height)
    return out


def _off_pitch(xy: np.ndarray, size) -> np.ndarray:
    """Distance (m) outside the rectangle of ``size`` centred on the origin, 0 inside."""
    half = np.asarray(size, float) / 2
    d = np.maximum(np.abs(xy) - half, 0.0)
    return np.sqrt((d ** 2).sum(-1))


def _speed(c: np.ndarray, obs: np.ndarray, rate_hz: float, smooth_s: float) -> float | None:
    """Median horizontal speed (m/s) of the centroid smoothed over ``smooth_s``, over pairs
    of consecutive observed frames."""
    idx = np.flatnonzero(obs)
    if len(idx) < 2:
        return None
    xy = c[idx, :2]
    w = max(int(round(smooth_s * rate_hz)), 0)
    if w and len(idx) > 2 * w:
        k = np.ones(2 * w + 1) / (2 * w + 1)
        xy = np.stack([np.convolve(np.pad(xy[:, d], w, mode="edge"), k, mode="valid") for d in range(2)], 1)
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    dt = np.diff(idx) / rate_hz
    return float(np.median(step / dt))


def track_features(tracks, tops: np.ndarray | None = None, params: ClassParams = ClassParams()) -> dict:
    """The :class:`TrackFeatures` of every track.

    Parameters
    ----------
    tracks : Tracks
    tops : ndarray, shape (T, P), optional
        Components' tops above the pitch, metres (:func:`component_tops`); without them
        ``height_m`` is None and the height rule does not apply.
    params : ClassParams
        ``pitch_size_m`` and ``smooth_s``.

    Returns
    -------
    dict
        track id -> :class:`TrackFeatures`.
    """
    T, P = tracks.label.shape
    rate = float(tracks.rate_hz)
    out = {}
    for p in range(P):
        obs = tracks.label[:, p] >= 0
        alone = obs & ((tracks.flags[:, p] & _MERGED) == 0)
        vol = tracks.component_volume[alone, p]
        vol = vol[np.isfinite(vol)]
        top = None
        if tops is not None:
            h = np.asarray(tops, float)[alone, p]
            h = h[np.isfinite(h)]
            top = float(np.median(h)) if len(h) else None
        c = tracks.centroid[:, p]
        io = np.flatnonzero(obs)
        out[int(tracks.ids[p])] = TrackFeatures(
            kind=str(tracks.kinds[p]), lifetime_s=float(obs.sum() / rate), observed_fraction=float(obs.mean()) if T else 0.0,
            volume_m3=float(np.median(vol)) if len(vol) else None, height_m=top,
            speed_m_s=_speed(c, obs, rate, params.smooth_s),
            path_m=float(np.linalg.norm(c[io[-1], :2] - c[io[0], :2])) if len(io) else 0.0,
            off_pitch_m=float(np.median(_off_pitch(c[io, :2], params.pitch_size_m))) if len(io) else None)
    return out


# ---------------------------------------------------------------------------------------
# The rules


def _rule(f: TrackFeatures, p: ClassParams, min_life_s: float) -> tuple[str, str]:
    """(class, reason) of one track by the module's rules (``min_life_s``: the lifetime
    threshold for this session's length)."""
    if f.kind == "ball":
        return "ball", "the tracker's ball track"
    if f.lifetime_s < min_life_s:
        return "clutter", f"observed {f.lifetime_s:.2f} s (< {min_life_s:g} s): a fragment"
    if f.height_m is not None and f.height_m < p.min_height_m:
        return "clutter", f"top {f.height_m:.2f} m (< {p.min_height_m:g} m): too low for a person"
    if f.volume_m3 is not None and f.volume_m3 < p.min_volume_m3:
        return "clutter", f"volume {f.volume_m3:.3f} m3 (< {p.min_volume_m3:g} m3): too small for a person"
    still = f.speed_m_s is not None and f.speed_m_s < p.still_speed_m_s
    if still and f.off_pitch_m is not None and f.off_pitch_m > p.off_pitch_m:
        return "clutter", (f"still ({f.speed_m_s:.2f} m/s < {p.still_speed_m_s:g}) and {f.off_pitch_m:.1f} m off "
                           f"the pitch (> {p.off_pitch_m:g} m): a steward")
    if still and f.height_m is not None and f.height_m < p.still_height_m:
        return "clutter", (f"still ({f.speed_m_s:.2f} m/s < {p.still_speed_m_s:g}) and top {f.height_m:.2f} m "
                           f"(< {p.still_height_m:g} m): too low to be standing, a phantom volume")
    return "player", "a person in the play"


def classify_tracks(tracks, tops: np.ndarray | None = None, params: ClassParams = ClassParams(),
                    overrides: dict | None = None) -> dict:
    """Classify every track as ``player``, ``ball`` or ``clutter``.

    Parameters
    ----------
    tracks : Tracks
    tops : ndarray, shape (T, P), optional
        The components' tops above the pitch, metres (:func:`component_tops`).
    params : ClassParams
    overrides : dict, optional
        track id -> class: the analyst's, in force over the classifier's (ids that are
        not tracks are ignored).

    Returns
    -------
    dict
        track id (int) -> :class:`TrackClass`, in the tracks' order.

    Raises
    ------
    ValueError
        An override is not one of :data:`CATEGORIES`.
    """
    feats = track_features(tracks, tops, params)
    ov = {int(k): check_category(v, f"override of track {k}") for k, v in (overrides or {}).items()}
    min_life = min(params.min_lifetime_s, 0.5 * tracks.label.shape[0] / float(tracks.rate_hz))
    out = {}
    for tid, f in feats.items():
        auto, why = _rule(f, params, min_life)
        o = ov.get(tid)
        out[tid] = TrackClass(tid, o or auto, auto, o, why, f)
    return out


def player_ids(classes: dict) -> list[int]:
    """Identities of the tracks classed ``player`` (the ones matched), in order."""
    return [tid for tid, c in classes.items() if c.is_player]


# ---------------------------------------------------------------------------------------
# JSON (the ``classes`` field of the tracks document)


def classes_to_json(classes: dict, params: ClassParams) -> dict:
    """The ``classes`` field: ``params``, and per track id (string keys) ``auto``, ``reason``,
    ``features``; ``overrides`` (only the ids the analyst set)."""
    return {"params": params.as_dict(),
            "auto": {str(t): c.auto for t, c in classes.items()},
            "reason": {str(t): c.reason for t, c in classes.items()},
            "features": {str(t): None if c.features is None else c.features.as_dict() for t, c in classes.items()},
            "overrides": {str(t): c.override for t, c in classes.items() if c.override is not None}}


def classes_from_json(doc: dict, source: str = "tracks") -> dict:
    """:class:`TrackClass` per track id from the ``classes`` field (:func:`classes_to_json`).

    Raises
    ------
    DataError
        Naming ``source`` and the field: a class that is not one of :data:`CATEGORIES`, or
        a field of the wrong type.
    """
    from workbench.errors import DataError

    try:
        auto, over = dict(doc["auto"]), dict(doc.get("overrides", {}))
        reason, feats = dict(doc.get("reason", {})), dict(doc.get("features", {}))
    except (KeyError, TypeError, ValueError) as e:
        raise DataError(source, f"field 'classes' (auto, reason, features, overrides): {type(e).__name__}: {e}") from None
    out = {}
    for k, a in auto.items():
        o = over.get(k)
        for what, v in (("auto", a), ("overrides", o)):
            if v is not None and v not in CATEGORIES:
                raise DataError(source, f"field 'classes.{what}.{k}' is {v!r}, not one of {', '.join(CATEGORIES)}")
        f = feats.get(k)
        try:
            f = None if f is None else TrackFeatures(**f)
        except TypeError as e:
            raise DataError(source, f"field 'classes.features.{k}': {e}") from None
        out[int(k)] = TrackClass(int(k), o or a, a, o, str(reason.get(k, "")), f)
    return out
