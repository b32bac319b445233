"""Action matching over a session: every player track against the library (paper section 5).

Per player track (a track classed ``player``, :mod:`workbench.reconstruct.track_class`):

1. its volume per frame, from the stored track components (a component shared by
   several tracks, a *merge*, is split between them by the nearest track centroid, in
   the ground plane: the tracker's positions of the merged players);
2. the shape histogram of every observed frame in the canonical frame
   (:func:`~workbench.shape.histogram.shape_histogram`), the forward direction taken
   from the track's centroid path (:func:`~workbench.shape.histogram.heading_from_path`);
3. Psi, the symmetric KLD of every frame to every library state (equation 9);
4. the key-pose detector (equation 10), and the matched library path by each method of
   :data:`~workbench.matching.viterbi.METHODS`.

A frame with no component (the track bridged a gap) carries no shape evidence: its Psi
row is set to a constant, so its emission is uniform and the Markov model carries the
path on through it; the 'shape' method holds the last observed state.

What is saved in the session (all frame-first, per matched track ``p`` of ``track_ids``):

- ``matches`` (JSON): library parameters, methods, tracks, per track and method the state
  path, and the hits, tau and log-probability;
- ``match_histograms`` (T, P, n_bins) float32, ``match_kld`` (T, P, S) float32 (Psi),
  ``match_log_emission`` (T, 2, P, S) float32 (methods 'action' and 'action+pose'),
  ``match_lambda`` (T, P) float32 (the smoothed detector score); frame first, as every
  session array, but chunked per track (a view reads one track's matrices in one chunk).

:func:`load_matches` reads them back as a :class:`Matches`.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from workbench.library.build import LibraryParams, ShapeLibrary, build_library
from workbench.matching.keypose import detect_keyposes
from workbench.matching.markov import auto_tau, build_markov_model, library_kld, log_emission
from workbench.matching.viterbi import METHODS, shape_only_path, smooth_path, viterbi
from workbench.reconstruct.tracks import load_track_classes, load_tracks, player_columns, track_voxels
from workbench.shape.histogram import heading_from_path, shape_histogram

__all__ = ["MatchParams", "track_point_sets", "track_histograms", "match_track", "match_session",
           "Matches", "load_matches", "EMISSION_METHODS"]

EMISSION_METHODS = ("action", "action+pose")
"""Methods whose emission matrices are stored (the boost is what tells them apart)."""


@dataclass(frozen=True)
class MatchParams:
    """Parameters of the matching stage (paper values as defaults where the paper has one).

    Attributes
    ----------
    library : LibraryParams
        The library the tracks are matched against (its ``rate_hz`` should be the scene's).
    methods : tuple of str
        Methods to run, from :data:`~workbench.matching.viterbi.METHODS`.
    window_s, min_speed : float
        Heading from the centroid path: half-window (s) and the speed (m/s) below which
        the last heading is held (DESIGN.md: ~0.3 m/s).
    tau : float or 'auto'
        Emission temperature, nats.
    alpha : float
        Cross-clip weight of equation 11 (0.1).
    boost : float
        b of equation 13 (1.2).
    top_k : int
        Cross-clip neighbours per state kept in the transition model.
    sigma, prominence : float
        Key-pose detector smoothing (frames) and peak prominence (nats).
    smooth_sigma : float
        Path smoothing of 'action+pose+smooth', frames.
    """

    library: LibraryParams = LibraryParams()
    methods: tuple = METHODS
    window_s: float = 0.3
    min_speed: float = 0.3
    tau: float | str = "auto"
    alpha: float = 0.1
    boost: float = 1.2
    top_k: int = 20
    sigma: float = 2.0
    prominence: float = 0.3
    smooth_sigma: float = 2.0

    def __post_init__(self):
        from workbench.errors import ParameterError, check_range

        src = "MatchParams"
        methods = self.methods if isinstance(self.methods, (tuple, list)) else None
        if not methods:
            raise ParameterError(src, "methods", f"must be a non-empty list of {', '.join(METHODS)}; got {self.methods!r}")
        for m in methods:
            check_range(src, "methods", m, choices=METHODS)
        check_range(src, "window_s", self.window_s, lo=0, lo_open=True)
        check_range(src, "min_speed", self.min_speed, lo=0)
        if self.tau != "auto":
            check_range(src, "tau", self.tau, lo=0, lo_open=True)
        check_range(src, "alpha", self.alpha, lo=0, hi=1)
        check_range(src, "boost", self.boost, lo=0, lo_open=True)
        check_range(src, "top_k", self.top_k, lo=1, integer=True)
        for f in ("sigma", "prominence", "smooth_sigma"):
            check_range(src, f, getattr(self, f), lo=0)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> MatchParams:
        d = dict(d)
        lib = d.pop("library", {})
        lib = {k: tuple(v) if isinstance(v, list) else v for k, v in lib.items()}
        d = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in {f.name for f in dataclasses.fields(cls)}}
        return cls(library=LibraryParams(**lib), **d)


# ---------------------------------------------------------------------------------------
# Volumes and histograms of a track


def track_point_sets(session, tracks, columns=None, name: str = "tracks", progress: bool = False) -> dict:
    """Occupied voxel centres of each track per frame, world metres: its components' shapes
    (:meth:`~workbench.reconstruct.tracks.TrackVoxels.frame` ``shape=True``; a keyed
    hull's components without the voxels the overrule gave back).

    A component shared by several tracks (a merge) is split between them: each voxel goes
    to the track whose centroid is nearest in the ground plane.

    Parameters
    ----------
    session : Session
    tracks : Tracks
    columns : sequence of int, optional
        Track columns to read (default: the player tracks).
    name : str
        The tracks product.

    Returns
    -------
    dict
        column -> list of T arrays, each (n_t, 3) float64 (empty where the track has no
        component).
    """
    from tqdm import tqdm

    acc = track_voxels(session, name)
    if not acc.has_voxels:
        raise KeyError(f"session {session.name!r}: the {name!r} product stores no voxels (rerun reconstruct)")
    cols = list(tracks.players() if columns is None else columns)
    voxel = acc.voxel
    T = tracks.n_frames
    out = {p: [np.zeros((0, 3))] * T for p in cols}
    kinds = np.asarray(tracks.kinds)
    for t in tqdm(range(T), desc="volumes", unit="frame", disable=not progress):
        want = {int(tracks.label[t, p]) for p in cols if tracks.label[t, p] >= 0}
        if not want:
            continue
        for lab, ind in acc.frame(t, want, shape=True).items():
            pts = (ind.astype(np.float64) + 0.5) * voxel
            sharers = np.flatnonzero((tracks.label[t] == lab) & (kinds == "player"))
            mine = [p for p in cols if tracks.label[t, p] == lab]
            if len(sharers) > 1:
                cen = tracks.centroid[t, sharers, :2]
                d = ((pts[:, None, :2] - cen[None]) ** 2).sum(-1)
                owner = sharers[np.argmin(d, axis=1)]
                for p in mine:
                    out[p][t] = pts[owner == p]
            else:
                for p in mine:
                    out[p][t] = pts
    return out


def track_histograms(point_sets: list, centroids: np.ndarray, rate_hz: float, window_s: float = 0.3,
                     min_speed: float = 0.3):
    """Shape histograms of one track in its canonical frames.

    Parameters
    ----------
    point_sets : list of T arrays (n_t, 3)
        Voxel centres per frame, world metres (empty where unobserved).
    centroids : ndarray, shape (T, 3)
        The track's centroid path, world metres (bridged over gaps).
    rate_hz : float

    Returns
    -------
    H : ndarray, shape (T, n_bins) float32
        Histograms; rows of unobserved frames are zero.
    forward : ndarray, shape (T, 3)
        Unit horizontal forward directions.
    observed : ndarray of bool, shape (T,)
    """
    c = np.asarray(centroids, float)
    fwd = heading_from_path(c, rate_hz, window_s, min_speed)
    H = np.stack([shape_histogram(p, f).ravel() for p, f in zip(point_sets, fwd)]).astype(np.float32)
    observed = np.array([len(p) > 0 for p in point_sets])
    return H, fwd, observed


# ---------------------------------------------------------------------------------------
# One track


def _fill_unobserved_states(path: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """Hold the last observed state across unobserved frames (the first observed before)."""
    path = path.copy()
    if not observed.any():
        return path
    idx = np.where(observed, np.arange(len(path)), -1)
    np.maximum.accumulate(idx, out=idx)
    first = int(np.argmax(observed))
    idx[idx < 0] = first
    return path[idx]


def match_track(H, observed, library: ShapeLibrary, model, params: MatchParams = MatchParams()) -> dict:
    """Match one track's histograms by every method of ``params.methods``.

    Parameters
    ----------
    H : ndarray, shape (T, n_bins)
    observed : ndarray of bool, shape (T,)
    library : ShapeLibrary
    model : MarkovModel
        Built once per library (:func:`~workbench.matching.markov.build_markov_model`).
    params : MatchParams

    Returns
    -------
    dict
        ``kld`` (T, S) float32 Psi (constant rows where unobserved), ``lambda`` (T,),
        ``hits`` (list of Hit), ``tau``, ``log_emission`` {method: (T, S)} for the
        methods of :data:`EMISSION_METHODS` that ran, ``paths`` {method: dict of
        ``state`` (T,) int, ``clip`` (T,) int, ``frame`` (T,) float, ``log_prob``}.
    """
    H = np.asarray(H, np.float32)
    observed = np.asarray(observed, bool)
    T, S = len(H), library.n_states
    K = np.zeros((T, S), np.float64)
    if observed.any():
        K[observed] = library_kld(H[observed], library)
        fill = float(np.median(K[observed]))
    else:
        fill = 1.0
    K[~observed] = fill
    tau = auto_tau(K[observed]) if params.tau == "auto" else float(params.tau)
    Hd = H.copy()
    Hd[~observed] = library.mean  # lambda of the mean pose is low: no hit in a gap
    hits, lam = detect_keyposes(Hd, library, sigma=params.sigma, prominence=params.prominence)
    hits = [h for h in hits if observed[h.frame]]
    out = {"kld": K.astype(np.float32), "lambda": lam.astype(np.float32), "hits": hits, "tau": tau,
           "log_emission": {}, "paths": {}}
    logE = {}
    for method in params.methods:
        if method == "shape":
            st = _fill_unobserved_states(shape_only_path(K), observed)
            clip = library.state_clip[st]
            out["paths"][method] = {"state": st, "clip": clip, "frame": library.state_frame[st].astype(float),
                                    "log_prob": float("nan")}
            continue
        key = "action+pose" if "+pose" in method else "action"
        if key not in logE:
            logE[key] = log_emission(K, tau=tau, hits=hits if key == "action+pose" else None, model=model,
                                     boost=params.boost)
            out["log_emission"][key] = logE[key].astype(np.float32)
        st, logp = viterbi(model, logE[key])
        if method.endswith("+smooth"):
            sm = smooth_path(st, model, params.smooth_sigma)
            out["paths"][method] = {"state": sm.state, "clip": sm.clip, "frame": sm.frame, "log_prob": float(logp)}
        else:
            clip = model.state_clip[st]
            out["paths"][method] = {"state": st, "clip": clip, "frame": (st - model.clip_start[clip]).astype(float),
                                    "log_prob": float(logp)}
    return out


# ---------------------------------------------------------------------------------------
# A session


def match_session(session, params: MatchParams = MatchParams(), track_ids=None, progress: bool = True,
                  name: str = "tracks", executor=None) -> dict:
    """Match every player track of a session (or only ``track_ids``) and save the matches.

    The player tracks are the ones classed ``player``
    (:func:`~workbench.reconstruct.tracks.load_track_classes`): clutter (phantom volumes,
    stewards) and the ball are not matched, so they get no proxy.

    Re-matching some tracks (after a track correction) keeps the stored matches of the
    others when the tracks and parameters they were made with are unchanged.

    Parameters
    ----------
    session : Session
    params : MatchParams
    track_ids : iterable of int, optional
        Track identities to (re)match; default all player tracks.
    progress : bool
    name : str
        The tracks product.
    executor : workbench.executor.Executor, optional
        Maps the tracks (default: a local process pool).

    Returns
    -------
    dict
        Summary: tracks matched, hits per track, seconds.
    """

    t0 = time.perf_counter()
    tracks = load_tracks(session, name)
    players = player_columns(tracks, load_track_classes(session, name))   # clutter and the ball: no match
    if params.library.rate_hz != session.rate_hz:
        params = dataclasses.replace(params, library=dataclasses.replace(params.library, rate_hz=float(session.rate_hz)))
    library = build_library(params.library)
    ids = [int(tracks.ids[p]) for p in players]
    old = _previous(session, params, ids)
    want = set(ids) if track_ids is None or old is None else {int(i) for i in track_ids}
    if old is not None:   # players without a stored match (e.g. a track the analyst classed player)
        want |= {i for i in ids if str(i) not in old["doc"]["per_track"]}
    cols = [p for p in players if int(tracks.ids[p]) in want]
    T, S, nb = tracks.n_frames, library.n_states, library.histograms.shape[1]
    P = len(ids)
    Hs = np.zeros((P, T, nb), np.float32)
    Ks = np.zeros((P, T, S), np.float32)
    Es = np.zeros((len(EMISSION_METHODS), P, T, S), np.float32)
    lam = np.zeros((P, T), np.float32)
    per_track = {}
    if old is not None:
        for i, tid in enumerate(ids):
            if tid not in want and str(tid) in old["doc"]["per_track"]:
                j = old["doc"]["tracks"].index(tid)
                Hs[i], Ks[i], lam[i] = old["H"][j], old["K"][j], old["lam"][j]
                Es[:, i] = old["E"][:, j]
                per_track[str(tid)] = old["doc"]["per_track"][str(tid)]
    if executor is None:
        from workbench.executor import get_executor

        executor = get_executor("local")
    for r in executor.map(_match_one, cols, initializer=_match_init, initargs=(str(session.path), params, name),
                          desc="match", unit="track", progress=progress):
        i = ids.index(r["id"])
        Hs[i], Ks[i], lam[i] = r["H"], r["K"], r["lambda"]
        for k, m in enumerate(EMISSION_METHODS):
            if m in r["E"]:
                Es[k, i] = r["E"][m]
        per_track[str(r["id"])] = r["doc"]
    session.put_array("match_histograms", Hs.transpose(1, 0, 2), chunks=(T, 1, nb),
                      attrs={"axes": "frame, track, bin"})
    session.put_array("match_kld", Ks.transpose(1, 0, 2), chunks=(T, 1, S),
                      attrs={"axes": "frame, track, state", "units": "nats"})
    session.put_array("match_log_emission", Es.transpose(2, 0, 1, 3), chunks=(T, 1, 1, S),
                      attrs={"axes": "frame, method, track, state", "methods": list(EMISSION_METHODS)})
    session.put_array("match_lambda", lam.T, chunks=(T, 1), attrs={"axes": "frame, track", "units": "nats"})
    session.put_json("matches", {
        "params": params.as_dict(), "library_key": params.library.key(),
        "clip_labels": library.clip_labels, "clip_start": library.clip_start.tolist(),
        "methods": list(params.methods), "tracks": ids, "tracks_version": session.version(name),
        "per_track": per_track})
    session.save()   # recorded by the pipeline's match stage (workbench.pipeline.run_stage)
    return {"tracks": len(ids), "rematched": len(cols), "states": S,
            "hits": {str(tid): len(per_track[str(tid)]["hits"]) for tid in ids if str(tid) in per_track},
            "seconds": round(time.perf_counter() - t0, 3)}


_W: dict = {}


def _match_init(path: str, params: MatchParams, name: str) -> None:
    """Worker set-up: the session, its tracks, the library and its Markov model."""
    from workbench.session import open_session

    _W.clear()
    _W["session"] = s = open_session(path)
    _W["tracks"] = load_tracks(s, name)
    _W["params"] = params
    _W["name"] = name
    _W["library"] = lib = build_library(params.library)
    _W["model"] = build_markov_model(lib, alpha=params.alpha, top_k=params.top_k)


def _match_one(col: int) -> dict:
    """Histograms and matches of the track in column ``col`` (runs in a worker)."""
    tracks, params = _W["tracks"], _W["params"]
    pts = track_point_sets(_W["session"], tracks, [col], name=_W["name"])[col]
    H, fwd, observed = track_histograms(pts, tracks.centroid[:, col], tracks.rate_hz, params.window_s,
                                        params.min_speed)
    r = match_track(H, observed, _W["library"], _W["model"], params)
    doc = {"observed": observed.tolist(), "forward": np.round(fwd, 5).tolist(),
           "hits": [h.as_dict() for h in r["hits"]], "tau": r["tau"],
           "methods": {m: {"state": np.asarray(d["state"]).astype(int).tolist(),
                           "frame": np.round(np.asarray(d["frame"], float), 4).tolist(),
                           "log_prob": None if not np.isfinite(d["log_prob"]) else d["log_prob"]}
                       for m, d in r["paths"].items()}}
    return {"id": int(tracks.ids[col]), "H": H, "K": r["kld"], "lambda": r["lambda"], "E": r["log_emission"],
            "doc": doc}


def _previous(session, params: MatchParams, ids: list) -> dict | None:
    """Stored matches that can be kept for unchanged tracks, else None."""
    if not session.has("matches"):
        return None
    doc = session.json("matches")
    if doc.get("library_key") != params.library.key() or doc.get("params") != _jsonish(params.as_dict()):
        return None
    return {"doc": doc, "H": session.array("match_histograms")[:].transpose(1, 0, 2),
            "K": session.array("match_kld")[:].transpose(1, 0, 2),
            "E": session.array("match_log_emission")[:].transpose(1, 2, 0, 3),
            "lam": session.array("match_lambda")[:].T}


def _jsonish(d):
    import json

    return json.loads(json.dumps(d))


# ---------------------------------------------------------------------------------------
# Reading matches back


class Matches:
    """The matches stored in a session (read lazily; what views and the judge use).

    Attributes
    ----------
    track_ids : ndarray of int, shape (P,)
        Identities (``Tracks.ids``) of the matched tracks.
    methods : tuple of str
    params : MatchParams
    library_params : LibraryParams
    n_frames : int
    clip_labels : list of str
    clip_start : ndarray of int, shape (C + 1,)
    """

    def __init__(self, session, tracks=None):

        if not session.has("matches"):
            raise KeyError(f"session {session.name!r} has no matches (run `workbench match`)")
        self.session = session
        self.doc = session.json("matches")
        self.params = MatchParams.from_dict(self.doc["params"])
        self.library_params = self.params.library
        self.methods = tuple(self.doc["methods"])
        self.track_ids = np.asarray(self.doc["tracks"], int)
        self.clip_labels = list(self.doc["clip_labels"])
        self.clip_start = np.asarray(self.doc["clip_start"], int)
        self.tracks = tracks if tracks is not None else load_tracks(session)
        self.n_frames = self.tracks.n_frames

    def _row(self, track_id: int) -> int:
        hit = np.flatnonzero(self.track_ids == int(track_id))
        if not len(hit):
            raise KeyError(f"track {track_id} has no match (matched: {self.track_ids.tolist()})")
        return int(hit[0])

    def _track(self, track_id: int) -> dict:
        self._row(track_id)
        return self.doc["per_track"][str(int(track_id))]

    def _method(self, method: str, track_id: int) -> dict:
        m = self._track(track_id)["methods"]
        if method not in m:
            raise KeyError(f"method {method!r} not matched (have {sorted(m)})")
        return m[method]

    def state(self, method: str, track_id: int) -> np.ndarray:
        """Library state per frame, shape (T,) int."""
        return np.asarray(self._method(method, track_id)["state"], int)

    def frame(self, method: str, track_id: int) -> np.ndarray:
        """Clip frame per track frame (fractional after smoothing), shape (T,)."""
        return np.asarray(self._method(method, track_id)["frame"], float)

    def clip(self, method: str, track_id: int) -> np.ndarray:
        """Library clip index per frame, shape (T,) int (into :attr:`clip_labels`)."""
        return np.searchsorted(self.clip_start, self.state(method, track_id), side="right") - 1

    def mirrored(self, method: str, track_id: int) -> np.ndarray:
        """Whether the matched clip is a mirror, shape (T,) bool."""
        m = np.array([lab.endswith("~m") for lab in self.clip_labels])
        return m[self.clip(method, track_id)]

    def log_prob(self, method: str, track_id: int) -> float:
        v = self._method(method, track_id)["log_prob"]
        return float("nan") if v is None else float(v)

    def observed(self, track_id: int) -> np.ndarray:
        """Frames with a reconstructed volume, shape (T,) bool."""
        return np.asarray(self._track(track_id)["observed"], bool)

    def forward(self, track_id: int) -> np.ndarray:
        """Canonical forward direction per frame, shape (T, 3) unit horizontal."""
        return np.asarray(self._track(track_id)["forward"], float)

    def yaw(self, track_id: int) -> np.ndarray:
        """Heading per frame, radians about +Z from +X, shape (T,)."""
        f = self.forward(track_id)
        return np.arctan2(f[:, 1], f[:, 0])

    def position(self, track_id: int) -> np.ndarray:
        """Track centroid per frame (bridged over gaps), world metres, shape (T, 3)."""
        return np.asarray(self.tracks.centroid[:, self.tracks.index(track_id)], float)

    def hits(self, track_id: int) -> list:
        """Detector hits: list of dicts with ``frame``, ``side`` ('left'/'right'), ``score``."""
        return list(self._track(track_id)["hits"])

    def tau(self, track_id: int) -> float:
        return float(self._track(track_id)["tau"])

    def kld(self, track_id: int) -> np.ndarray:
        """Psi: symmetric KLD of every frame to every library state, (T, S) float32, nats."""
        return np.asarray(self.session.array("match_kld")[:, self._row(track_id)])

    def histograms(self, track_id: int) -> np.ndarray:
        """The track's histograms, (T, n_bins) float32."""
        return np.asarray(self.session.array("match_histograms")[:, self._row(track_id)])

    def log_emission(self, method: str, track_id: int) -> np.ndarray:
        """Row-normalised log emission of 'action' or 'action+pose' (and its smoothed
        variant), (T, S) float32."""
        key = "action+pose" if "+pose" in method else "action"
        if method == "shape":
            raise KeyError("the 'shape' method has no emission matrix (it is per-frame nearest)")
        return np.asarray(self.session.array("match_log_emission")[:, EMISSION_METHODS.index(key), self._row(track_id)])

    def keypose_score(self, track_id: int) -> np.ndarray:
        """Smoothed lambda(t) of equation 10, (T,) float32, nats."""
        return np.asarray(self.session.array("match_lambda")[:, self._row(track_id)])

    def library(self) -> ShapeLibrary:
        """The library the matches were made against (from the cache)."""
        return build_library(self.library_params)


def load_matches(session, tracks=None) -> Matches:
    """The matches stored in ``session`` (:func:`match_session`); KeyError if none."""
    return Matches(session, tracks)
