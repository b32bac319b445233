"""Reconstruction over a session: (keying), conservative visual hull, components, tracks.

:func:`reconstruct_session` is what ``workbench reconstruct`` runs: frames are carved in a
process pool; each frame's hull is split into components (clutter dropped); the components
are linked into tracks and saved in the session (``tracks`` JSON and ``tracks_voxels``
array, :func:`~workbench.reconstruct.tracks.save_tracks`), with a per-frame record of the
hull (``cvh_frames`` JSON: components, excluded cameras, the per-region consensus's
overrules, voxels tested).

On a synthetic session it also measures against the truth, on every ``eval_every``-th
frame: the fraction of each true body's voxels inside the hull and the hull's excess
volume, for the conservative and the classic hull (paper Figure 2), and the tracks'
identity switches, fragmentation, merged frames and centroid error.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from workbench.reconstruct.cvh import (
    CVHParams,
    classic_visual_hull,
    conservative_visual_hull,
    distance_to_foreground,
    fault_windows,
    parse_exclusion,
)
from workbench.reconstruct.exclusions import session_exclusions
from workbench.reconstruct.hull import Hull
from workbench.reconstruct.mesh import connected_components
from workbench.reconstruct.sources import (
    KEYED_OVERRULE,
    MATTE_SOURCES,
    carved_array,
    keyed_cvh,
    lean_on_band,
    leaning,
    matte_source,
    overrule_vetoes,
    reads_strict,
    strict_parts,
    strict_vetoes,
)
from workbench.reconstruct.sources import lattice_keys as _keys

__all__ = ["ReconstructParams", "reconstruct_session", "reconstruct_frame", "truth_volume_kept", "track_measures"]

@dataclass(frozen=True)
class ReconstructParams:
    """Parameters of the reconstruction stage.

    Attributes
    ----------
    cvh : CVHParams
    mattes : {'auto', 'keyed', 'given', 'degraded', 'true'}
        Which mattes to carve (:func:`matte_source`): ``auto`` (the default) keys the
        footage when there is some, else carves the mattes the session was given;
        ``keyed`` the mattes keyed from the footage; ``degraded`` the synthetic truth's
        mattes through the noise model and ``true`` the exact ones (experiments only).
    unsure_band : bool
        Keyed mattes: carve the keyed matte plus its unsure band (``mattes_keyed_wide``,
        :func:`~workbench.reconstruct.sources.carved_array`), the conservative matte, so
        that limbs the key was unsure of are kept (with ``KeyingParams.unsure_px`` > 0);
        False (the default) carves the keyed matte itself: on the demo the band keeps
        0.970 of the true body against 0.877, but Table 1's action+pose in-library hit
        rate falls from 87.1 % to 74.3 % and the ball's track is lost (with
        ``strict_shapes`` action+pose stays at 87.1 %, but the ball's track is still lost:
        README, Keying).
    unsure_views : int, optional
        With ``unsure_band``: the most cameras whose band alone may keep a voxel; the
        strict keyed mattes of the others must keep it
        (:func:`~workbench.reconstruct.sources.lean_on_band`). None (the default): no
        limit, the wide mattes are carved as they are.
    strict_shapes : bool
        With ``unsure_band``: the tracks' voxels (``tracks_voxels``, what the matching's
        shape histograms read) are each component's voxels that the strict keyed mattes
        keep (:func:`~workbench.reconstruct.sources.strict_parts`); the components
        themselves (tracking, volumes, the truth's kept figures) stay those of the hull
        carved with the band.
    min_volume : float
        Volume floor of a component, cubic metres.
    keep_ball : bool
    eval_every : int
        Frames between truth evaluations (the classic hull is carved on those only).
    tracker : dict
        Keyword arguments of :func:`~workbench.reconstruct.tracking.track_components`.
    keyed_consensus : bool
        Keyed mattes: carve with the per-region camera consensus on
        (:func:`~workbench.reconstruct.sources.keyed_cvh`), so a key that lost most of a far
        player in one camera (kit close to the grass) does not carve him away. This sets
        ``cvh.consensus`` on and its share to at least 0.25 whatever ``cvh`` says (an
        explicit ``consensus = false`` there included; the stage records the parameters as
        given, ``reconstruct --json``'s ``params`` those carved with). False: the ``cvh``
        parameters as given.
    keyed_overrule : bool
        Keyed mattes (with ``cvh.max_rejections`` 0): give back the voxels that one or two
        cameras veto while every other camera that sees them holds them on its matte (the
        limbs a key missed in a camera or two), each attached to the component of the hull
        as carved that reaches it within 0.4 m
        (:func:`~workbench.reconstruct.sources.overrule_vetoes`,
        :data:`~workbench.reconstruct.sources.KEYED_OVERRULE`). The components, their
        labels, the tracks and the ball are those of the hull as carved (the tracker links
        those, ``tracked``); the components' volumes and stored voxels (``cvh_frames``,
        ``tracks_voxels``, the meshes) and the frame's hull the truth's kept figures are
        measured on hold what was given back; the matching's shapes are the components as
        carved (``tracks_voxels``' shapes, :func:`~workbench.reconstruct.tracks.save_tracks`).
        On by default: on the demo's keyed mattes it takes the true body kept from 0.933 to
        0.974 (worst body 0.722 -> 0.849) for excess 4.57 -> 5.81 true volumes, with the
        same tracks (0 identity switches, the ball's track) and Table 1 (action+pose 66 /
        3 / 0 / 69, 98.6 % in-library), for 1.26 times the CPU of carving a frame (1.4
        times the whole ``reconstruct`` command's; README, Keying). False: the hull as
        carved.
    exclude : tuple of str
        The analyst's camera exclusions, ``CAMERA[:START[:STOP]]`` each
        (:func:`~workbench.reconstruct.cvh.parse_exclusion`: ``cam03:10:40`` leaves cam03
        out of frames 10 to 39); ``reconstruct --exclude``, or ``exclude = [...]`` under
        ``[reconstruct]`` in a parameter file.
    """

    cvh: CVHParams = CVHParams()
    mattes: str = "auto"
    unsure_band: bool = False
    unsure_views: int | None = None
    strict_shapes: bool = False
    min_volume: float = 0.01
    keep_ball: bool = True
    eval_every: int = 10
    tracker: dict = field(default_factory=dict)
    keyed_consensus: bool = True
    keyed_overrule: bool = True
    exclude: tuple = ()

    def __post_init__(self):
        if isinstance(self.exclude, str):
            object.__setattr__(self, "exclude", (self.exclude,))
        object.__setattr__(self, "exclude", tuple(self.exclude))
        for spec in self.exclude:
            parse_exclusion(spec)
        from workbench.errors import check_range

        check_range("ReconstructParams", "mattes", self.mattes, choices=("auto", *MATTE_SOURCES))
        check_range("ReconstructParams", "min_volume", self.min_volume, lo=0)
        if self.unsure_views is not None:
            check_range("ReconstructParams", "unsure_views", self.unsure_views, lo=0, integer=True)
        check_range("ReconstructParams", "eval_every", self.eval_every, lo=1, integer=True)

    #: field -> the value records made before it imply: :func:`~workbench.records.record_doc` leaves it out then
    RECORDED_WHEN_SET: ClassVar[dict] = {"keyed_overrule": False}

    def as_dict(self) -> dict:
        """The stage record's document (:func:`~workbench.records.record_doc`)."""
        from workbench.records import record_doc

        d = record_doc(self)
        d["cvh"] = self.cvh.as_dict()
        d["exclude"] = list(self.exclude)
        return d


def analyst_exclusions(params: ReconstructParams, camera_names: list[str], n_frames: int) -> np.ndarray:
    """The analyst's exclusions as a (T, C) bool mask (True: camera left out of the frame).

    Raises
    ------
    DataError
        Naming ``reconstruct.exclude`` when a spec names no camera of the session or a
        frame past its end.
    """
    out = np.zeros((n_frames, len(camera_names)), bool)
    for spec in params.exclude:
        name, start, stop = parse_exclusion(spec, list(camera_names), n_frames)
        out[start:stop, list(camera_names).index(name)] = True
    return out


def truth_volume_kept(hull: Hull, bodies: list[np.ndarray]) -> dict:
    """How much of the true bodies a hull holds, and how much more it holds.

    Parameters
    ----------
    hull : Hull
    bodies : list of ndarray, each (n_a, 3)
        Lattice indices (the hull's voxel) of each true body.

    Returns
    -------
    dict
        ``kept`` (fraction of all true voxels inside the hull), ``kept_per_body`` (list),
        ``kept_min``, ``excess`` (hull voxels outside every body, as a multiple of the
        true volume), ``hull_m3``, ``truth_m3``.
    """
    hk = np.unique(_keys(hull.indices))     # sorted once; each body is looked up in it

    def member(k):
        pos = np.minimum(np.searchsorted(hk, k), max(len(hk) - 1, 0))
        return hk[pos] == k if len(hk) else np.zeros(len(k), bool)

    per = []
    tk = []
    for b in bodies:
        k = _keys(b)
        tk.append(k)
        per.append(float(member(k).mean()) if len(k) else 1.0)
    allt = np.unique(np.concatenate(tk)) if tk else np.zeros(0, np.int64)
    inside = member(allt).sum()
    n_true = len(allt)
    v3 = hull.voxel ** 3
    return {"kept": float(inside / n_true) if n_true else 1.0, "kept_per_body": per,
            "kept_min": float(min(per)) if per else 1.0,
            "excess": float((len(hk) - inside) / n_true) if n_true else float("nan"),
            "hull_m3": len(hk) * v3, "truth_m3": n_true * v3}


# ---------------------------------------------------------------------------------------
# One frame (runs in worker processes)

_W: dict = {}


def _worker_init(path: str, params: ReconstructParams):
    from workbench.session import open_session

    _W.clear()
    _W["session"] = open_session(path)
    _W["params"] = params
    _W["truth"] = None


def _truth():
    if _W.get("truth") is None:
        from workbench.session.truth import SessionTruth

        try:
            _W["truth"] = SessionTruth(_W["session"])
        except KeyError:
            _W["truth"] = False
    return _W["truth"] or None


def reconstruct_frame(t: int, session=None, params: ReconstructParams | None = None,
                      exclude: list[int] | None = None) -> dict:
    """Carve, split and (on evaluation frames) score frame t.

    Parameters
    ----------
    t : int
    session, params
        Default: the worker's (:func:`_worker_init`).
    exclude : list of int, optional
        The cameras to leave out, decided already (the temporal filter's second pass):
        no detection then. Default: the analyst's exclusions of the frame, and
        detection (:func:`~workbench.reconstruct.cvh.camera_agreement`) among the rest.

    Returns
    -------
    dict
        ``components`` (list of Component: with ``keyed_overrule``, with the voxels given
        back), ``tracked`` (the components of the hull as carved, what the tracker links:
        the same labels), ``shapes`` (what the matching reads: with ``strict_shapes`` the
        components cut down to the strict hull, with voxels given back the components as
        carved, else None: the components), ``hull_voxels`` (the frame's hull: as carved,
        and what was given back), ``excluded`` (names of the cameras left
        out), ``excluded_idx``, ``analyst`` and ``detected`` (indices left out by the
        analyst, and found by the frame's check), ``scores`` (each camera's
        disagreement share, None where not measured), ``overruled`` (the per-region
        consensus's overrules, camera by name), ``blurred`` (camera index -> the
        widening of each motion-blurred camera kept, :func:`~workbench.reconstruct.blur.blurred_cameras`),
        ``tested`` (voxels tested per level),
        ``seconds``, and on evaluation frames ``eval`` with the
        :func:`truth_volume_kept` figures of both hulls.
    """
    if isinstance(t, tuple):  # (t, exclude) from the second pass
        t, exclude = t
    s = session if session is not None else _W["session"]
    p = params if params is not None else _W["params"]
    t0 = time.perf_counter()
    cams = [s.camera(c, t) for c in range(s.n_cameras)]
    src = carved_array(s, p.mattes, p.unsure_band)
    arr = s.array(src)
    mattes = [np.asarray(arr[t, c]) != 0 for c in range(s.n_cameras)]
    dists = [distance_to_foreground(m) for m in mattes]
    stats: dict = {}
    analyst = [int(i) for i in np.flatnonzero(analyst_exclusions(p, s.camera_names, s.n_frames)[t])]
    if exclude is None:
        hull = conservative_visual_hull(cams, mattes, p.cvh, distances=dists, stats=stats, exclude=analyst)
    else:
        hull = conservative_visual_hull(cams, mattes, p.cvh, distances=dists, stats=stats, exclude=list(exclude),
                                        detect=False)
    vetoes = None
    if reads_strict(s, p):
        strict = s.array(MATTE_SOURCES["keyed"])
        vetoes = strict_vetoes(hull, cams, [np.asarray(strict[t, c]) != 0 for c in range(s.n_cameras)], p.cvh,
                               stats.get("excluded_cameras", ()), stats.get("blurred_cameras"))
        if p.unsure_views is not None:
            keep = leaning(vetoes, p.cvh, p.unsure_views)
            hull, vetoes = lean_on_band(hull, vetoes, p.cvh, p.unsure_views), vetoes[keep]
    comps = connected_components(hull, min_volume=p.min_volume, keep_ball=p.keep_ball, frame=t)
    shapes = strict_parts(comps, lean_on_band(hull, vetoes, p.cvh, 0)) if vetoes is not None and p.strict_shapes \
        else None
    tracked = comps
    if p.mattes == "keyed" and p.keyed_overrule and p.cvh.max_rejections == 0:
        grown, back = overrule_vetoes(hull, comps, cams, dists, p.cvh, stats.get("excluded_cameras", ()),
                                      stats.get("blurred_cameras"), **KEYED_OVERRULE)
        if len(back):      # the matching reads the components as carved (their shapes)
            shapes = comps if shapes is None else shapes
            comps, hull = grown, Hull(hull.voxel, np.concatenate([hull.indices, back]))
    cons = stats.get("consensus") or {}
    out = {"t": t, "components": comps, "tracked": tracked, "shapes": shapes,
           "excluded": [s.camera_names[i] for i in stats.get("excluded_cameras", [])],
           "excluded_idx": list(stats.get("excluded_cameras", [])), "analyst": analyst,
           "detected": list(stats.get("detected_cameras", [])), "scores": stats.get("camera_scores"),
           "overruled": [dict(o, camera=s.camera_names[o["camera"]]) for o in cons.get("overruled", [])],
           "tested": stats.get("tested_per_level", []), "hull_voxels": len(hull),
           "blurred": {int(c): b for c, b in (stats.get("blurred_cameras") or {}).items()}}
    out["seconds"] = time.perf_counter() - t0
    truth = _truth() if session is None else None
    if truth is not None and p.eval_every and t % p.eval_every == 0:
        bodies = [truth.body_voxels(t, a, p.cvh.voxel) for a in range(len(truth.actors))]
        classic = classic_visual_hull(cams, mattes, p.cvh, distances=dists)
        out["eval"] = {"conservative": truth_volume_kept(hull, bodies), "classic": truth_volume_kept(classic, bodies)}
    return out


# ---------------------------------------------------------------------------------------
# The session


def _summarise_eval(evals: dict[int, dict]) -> dict:
    """The evaluated frames' :func:`truth_volume_kept` figures pooled, per hull kind.

    Parameters
    ----------
    evals : dict
        Frame index -> the frame's ``eval`` (:func:`reconstruct_frame`).

    Returns
    -------
    dict
        Per kind (``conservative``, ``classic``): the mean share kept, the median, 10th
        percentile and least share kept of a body, the least of a frame
        (``truth_volume_kept_min_frame``, its frame ``..._min_frame_t``: the issue's "on
        every evaluated frame"), the mean excess and the number of frames.
    """
    out = {}
    for kind in ("conservative", "classic"):
        rows = [e[kind] for e in evals.values()]
        if not rows:
            continue
        per = np.concatenate([r["kept_per_body"] for r in rows])
        worst = min(evals, key=lambda t: evals[t][kind]["kept"])
        out[kind] = {"truth_volume_kept": round(float(np.mean([r["kept"] for r in rows])), 4),
                     "truth_volume_kept_min_frame": round(float(evals[worst][kind]["kept"]), 4),
                     "truth_volume_kept_min_frame_t": int(worst),
                     "truth_volume_kept_median_body": round(float(np.median(per)), 4),
                     "truth_volume_kept_p10_body": round(float(np.percentile(per, 10)), 4),
                     "truth_volume_kept_min_body": round(float(per.min()), 4),
                     "excess_volume_ratio": round(float(np.mean([r["excess"] for r in rows])), 3),
                     "frames": len(rows)}
    return out


def track_measures(tracks, frames: list) -> dict[int, dict]:
    """What an analyst checks of each track on a real recording: its size.

    Parameters
    ----------
    tracks : Tracks
    frames : list of list of Component
        The components of each frame (``tracks.label`` indexes them).

    Returns
    -------
    dict
        track id -> ``{"volume_m3_median", "height_m_median", "frames"}``: the median
        volume (cubic metres) and height of the top above the pitch (metres) of the
        track's component over the frames where it is observed alone (merged frames are
        left out: their component holds two people); None when there is no such frame.
    """
    from workbench.reconstruct.tracks import MERGED, OBSERVED

    out = {}
    for p in range(tracks.n_tracks):
        vol, hgt = [], []
        for t in range(tracks.n_frames):
            f, lab = int(tracks.flags[t, p]), int(tracks.label[t, p])
            if lab < 0 or not f & OBSERVED or f & MERGED or lab >= len(frames[t]):
                continue
            vol.append(frames[t][lab].volume)
            hgt.append(frames[t][lab].height)
        out[int(tracks.ids[p])] = {"volume_m3_median": round(float(np.median(vol)), 4) if vol else None,
                                   "height_m_median": round(float(np.median(hgt)), 3) if hgt else None,
                                   "frames": len(vol)}
    return out


def reconstruct_session(session, params: ReconstructParams = ReconstructParams(), progress: bool = True,
                        workers: int | None = None, executor=None) -> dict:
    """Run the CVH, components and tracking over a session; save them.

    The pipeline's ``reconstruct`` stage: :func:`workbench.pipeline.run_stage` keys the
    footage first when the source is ``keyed`` and the keying is not current, and records
    the stage.

    Parameters
    ----------
    session : workbench.session.model.Session
    params : ReconstructParams
    progress : bool
        Progress bars over frames.
    workers : int, optional
        Processes carving frames (default: the cores), when no ``executor`` is given.
    executor : workbench.executor.Executor, optional
        Maps the frames (default: a local process pool).

    Returns
    -------
    dict
        The summary ``workbench reconstruct --json`` prints: ``mattes`` (the source
        carved), ``conservative`` and
        ``classic`` (``truth_volume_kept``, ``excess_volume_ratio``, ...) on synthetic
        sessions, ``excluded_camera_frames``, ``consensus_overrules`` and
        ``consensus_frames`` (cameras overruled region by region, and the frames where
        one was), ``tracks`` (counts, and ``id_switches``, ``merged_frames``,
        ``fragmented``, ``centroid_error_cm`` on synthetic sessions; per track in
        ``tracks["tracks"]`` also ``volume_m3_median`` and ``height_m_median``,
        :func:`track_measures`, and ``class``, :mod:`~workbench.reconstruct.track_class`;
        ``tracks["classes"]`` counts them), ``timings_s``.
    """
    from workbench.reconstruct.track_truth import evaluate_tracks
    from workbench.reconstruct.tracking import track_components
    from workbench.reconstruct.tracks import save_tracks

    t_start = time.perf_counter()
    timings = {}
    params = dataclasses.replace(params, mattes=matte_source(session, params.mattes))
    params = with_session_volume(session, params)
    params = dataclasses.replace(params, cvh=keyed_cvh(params.cvh, params.mattes, params.keyed_consensus))
    kept = [e for e in session_exclusions(session) if e not in params.exclude]   # the dashboard's
    if kept:
        params = dataclasses.replace(params, exclude=tuple(params.exclude) + tuple(kept))
    from workbench.reconstruct.budget import check_views

    check_views(session, params)                                    # before carving
    src = carved_array(session, params.mattes, params.unsure_band)
    if not session.has(src):
        raise KeyError(f"session {session.name!r} has no {src!r} array to carve (mattes={params.mattes!r})")
    T = session.n_frames
    analyst = analyst_exclusions(params, session.camera_names, T)  # bad specs fail before any carving
    if executor is None:
        from workbench.executor import get_executor

        executor = get_executor("local", workers)
    from workbench.reconstruct.budget import check_carve_memory

    check_carve_memory(session, params, workers=getattr(executor, "workers", 1))  # refuse before carving
    t0 = time.perf_counter()
    results = [None] * T
    for r in executor.map(reconstruct_frame, range(T), initializer=_worker_init,
                          initargs=(str(session.path), params), desc="cvh", unit="frame", progress=progress):
        results[r["t"]] = r
    timings["cvh_per_frame_s"] = float(np.median([r["seconds"] for r in results]))
    # faults last for windows: the per-frame shares filtered over time, and the frames
    # whose filtered decision differs from the frame's own carved again
    C = session.n_cameras
    detected = np.zeros((T, C), bool)
    shares = np.full((T, C), np.nan)
    for r in results:
        if r["scores"] is not None:
            shares[r["t"]] = [np.nan if x is None else x for x in r["scores"]]
    if params.cvh.exclude_cameras:
        detected = fault_windows(shares, params.cvh) & ~analyst
    # (blurred cameras left out, blurred[c]["left_out"], are left out again by the second carve itself)
    redo = [(t, [int(i) for i in np.flatnonzero(analyst[t] | detected[t])]) for t in range(T)
            if set(np.flatnonzero(analyst[t] | detected[t]))
            != set(results[t]["excluded_idx"]) - {c for c, b in results[t]["blurred"].items() if b.get("left_out")}]
    if redo:
        for r in executor.map(reconstruct_frame, redo, initializer=_worker_init,
                              initargs=(str(session.path), params), desc="cvh (temporal)", unit="frame",
                              progress=progress):
            r["scores"], r["detected_frame"] = results[r["t"]]["scores"], results[r["t"]]["detected"]
            results[r["t"]] = r
    timings["cvh_s"] = time.perf_counter() - t0
    blurred = np.zeros((T, C), bool)
    for r in results:
        t = r["t"]
        blurred[t, list(r["blurred"])] = True
        r["faults"] = _fault_records(session.camera_names, analyst[t], detected[t], shares[t], r["overruled"],
                                     params.cvh, r["blurred"])

    t0 = time.perf_counter()
    frames = [r["components"] for r in results]
    tracked = [r["tracked"] for r in results]      # the hull as carved: nothing given back joins or makes one
    tracks = track_components(tracked, session.rate_hz, **params.tracker)
    timings["tracking_s"] = time.perf_counter() - t0
    if not any(frames):   # never commit an empty reconstruction over the session's tracks
        from workbench.errors import DataError

        raise DataError(session.path / "arrays.zarr" / src,
                        f"the hull is empty in all {T} frames (tolerance {params.cvh.tolerance_px:g} px, min views "
                        f"{params.cvh.min_views}, voxel {params.cvh.voxel:g} m): nothing was committed; check the "
                        f"mattes and --tolerance / --min-views")
    from workbench.reconstruct.track_class import ClassParams, classes_to_json, classify_tracks, component_tops

    classes = classify_tracks(tracks, component_tops(tracks, frames))
    shapes = [r["components"] if r.get("shapes") is None else r["shapes"] for r in results]
    save_tracks(session, tracks, frames, classes=classes_to_json(classes, ClassParams()),
                shapes=shapes if any(r.get("shapes") is not None for r in results) else None)
    session.put_json("cvh_frames", [{"t": r["t"], "excluded": r["excluded"], "overruled": r["overruled"],
                                     "cameras": r["faults"], "tested": r["tested"],
                                     "hull_voxels": r["hull_voxels"],
                                     "components": [c.as_dict() for c in r["components"]]} for r in results])

    report: dict = {"session": session.name, "frames": T, "mattes": params.mattes,
                    "params": params.as_dict()}
    report.update(_summarise_eval({r["t"]: r["eval"] for r in results if "eval" in r}))
    excluded = [(r["t"], n) for r in results for n in r["excluded"]]
    report["excluded_camera_frames"] = len(excluded)
    report["camera_faults"] = camera_fault_report(session, detected, analyst, blurred)
    # per-region consensus: (camera, region) overrules, and the frames with any
    report["consensus_overrules"] = int(sum(len(r["overruled"]) for r in results))
    report["consensus_frames"] = int(sum(bool(r["overruled"]) for r in results))
    report["tracks"] = dict(tracks.summary())
    sizes = track_measures(tracks, frames)
    for row in report["tracks"]["tracks"]:
        row.update({k: v for k, v in sizes[row["id"]].items() if k != "frames"})
        row["class"] = classes[row["id"]].category
    report["tracks"]["classes"] = {c: sum(k.category == c for k in classes.values()) for c in ("player", "ball", "clutter")}
    try:
        from workbench.session.truth import SessionTruth

        truth = SessionTruth(session)
    except KeyError:
        truth = None
    if truth is not None:
        from workbench.reconstruct.track_truth import true_volume_centroids

        cent = true_volume_centroids(truth)  # every frame: ~3 ms a body
        roles = [a.role for a in truth.actors]
        ev = evaluate_tracks(tracks, truth.truth.root, roles, truth_centroid=cent,
                             truth_ball=getattr(truth.truth, "ball", None), frames=tracked)
        report["tracks"].update(ev)
        m = ev.get("merges", {})
        # frames in which at least two true players share one component, and how many
        # player-frames the tracker marked as merged
        report["tracks"]["merged_frames"] = int(m.get("truth_frames", m.get("track_merged_frames", 0)))
        report["tracks"]["merged_marked_actor_frames"] = m.get("marked_actor_frames")
        report["tracks"]["fragmented"] = ev.get("n_fragmented")
    else:
        report["tracks"]["merged_frames"] = int((tracks.merged).any(axis=1).sum())
    session.save()   # recorded by the pipeline's reconstruct stage (workbench.pipeline.run_stage)
    timings["total_s"] = time.perf_counter() - t_start
    report["timings_s"] = {k: round(v, 3) for k, v in timings.items()}
    return report


def _fault_records(names, analyst, detected, shares, overruled, cvh: CVHParams, blurred=None) -> list[dict]:
    """One frame's camera records for ``cvh_frames``: who was left out or down-weighted, and why."""
    out = []
    for c, b in sorted((blurred or {}).items()):
        if analyst[c] or detected[c]:
            continue
        why = (f"motion blur: its matte's chords along {b['direction_rad']:.2f} rad are at least "
               f"{b['floor_px']:g} px, {b['floor_m']:g} m (other cameras {b['others_floor_m']:g} m); ")
        if b.get("left_out"):
            out.append({"camera": names[c], "action": "excluded", "score": None,
                        "reason": why + f"at least {cvh.blur_drop_m:g} m, a smear about as long as a player is wide: "
                                        "left out"})
            continue
        out.append({"camera": names[c], "action": "down-weighted", "score": None,
                    "reason": why + f"tolerance widened {b['widen_px']:g} px"})
    if len(names) - int(np.count_nonzero(analyst)) <= cvh.consistency_cameras:
        why_fault = (f"its vetoes uncover more than {cvh.fault_harm:.0%} of another camera's silhouettes, which the "
                     f"hull without it covers")
    else:
        why_fault = f"it vetoes more than {cvh.exclude_veto_fraction:g} of the voxels the others agree on"
    for c, name in enumerate(names):
        share = None if not np.isfinite(shares[c]) else round(float(shares[c]), 4)
        if analyst[c]:
            out.append({"camera": name, "action": "excluded", "reason": "analyst", "score": share})
        elif detected[c]:
            out.append({"camera": name, "action": "excluded", "score": share,
                        "reason": f"disagrees with the others (score above 1 over {cvh.fault_median_frames} frames, "
                                  f"median: {why_fault}, or {cvh.fault_shift_gain:g} fewer vetoes once its image is "
                                  f"shifted)"})
    for o in overruled:
        out.append({"camera": o["camera"], "action": "down-weighted", "score": None,
                    "reason": f"region consensus: alone vetoes {o['share']:.0%} of a {o['region_m3']:g} m^3 region "
                              f"the others keep; tolerance widened {o['widen_px']:g} px there"})
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of the True runs of a 1-D bool array."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def camera_fault_report(session, detected: np.ndarray, analyst: np.ndarray, blurred: np.ndarray | None = None) -> dict:
    """``reconstruct --json``'s ``camera_faults``: windows found, and how right they are.

    Parameters
    ----------
    session : Session
    detected, analyst : ndarray of bool, shape (T, C)
        Cameras left out by the check (after the temporal filter) and by the analyst.
    blurred : ndarray of bool, shape (T, C), optional
        Cameras kept with a widened tolerance as motion blurred.

    Returns
    -------
    dict
        ``detected`` (``{"camera", "start", "stop"}`` windows, frames start..stop-1),
        ``analyst`` (the same for the analyst's exclusions), ``camera_frames`` (detected
        camera-frames); on a synthetic session ``precision`` and ``recall`` per
        camera-frame against the truth's ``wrong_framing`` windows (a wrongly framed
        camera must be left out), ``unusable_recall`` against every unusable window
        (motion blur too, which may rightly be kept) and ``truth_camera_frames``; these
        are None without truth; ``blurred`` (windows of the cameras kept as motion
        blurred, :func:`~workbench.reconstruct.blur.blurred_cameras`) and, on a synthetic
        session, ``blur_precision`` and ``blur_recall`` per camera-frame against the
        truth's ``motion_blur`` windows.
    """
    names = session.camera_names
    T, C = detected.shape
    rep = {"detected": [{"camera": names[c], "start": a, "stop": b} for c in range(C) for a, b in _runs(detected[:, c])],
           "analyst": [{"camera": names[c], "start": a, "stop": b} for c in range(C) for a, b in _runs(analyst[:, c])],
           "camera_frames": int(detected.sum()), "precision": None, "recall": None, "unusable_recall": None,
           "truth_camera_frames": None}
    blurred = np.zeros((T, C), bool) if blurred is None else np.asarray(blurred, bool)
    rep["blurred"] = [{"camera": names[c], "start": a, "stop": b} for c in range(C) for a, b in _runs(blurred[:, c])]
    rep["blurred_camera_frames"] = int(blurred.sum())
    rep["blur_precision"] = rep["blur_recall"] = None
    windows = (getattr(session, "meta", None) or {}).get("unusable")
    if windows is None:
        return rep
    wrong = np.zeros((T, C), bool)
    unusable = np.zeros((T, C), bool)
    blur = np.zeros((T, C), bool)
    for w in windows:
        c = int(w["camera"])
        unusable[w["start"]:w["stop"], c] = True
        if w.get("kind") == "wrong_framing":
            wrong[w["start"]:w["stop"], c] = True
        if w.get("kind") == "motion_blur":
            blur[w["start"]:w["stop"], c] = True
    rep["blur_precision"] = round(int((blurred & blur).sum()) / int(blurred.sum()), 4) if blurred.any() else None
    rep["blur_recall"] = round(int((blurred & blur).sum()) / int(blur.sum()), 4) if blur.any() else None
    tp = int((detected & wrong).sum())
    rep["precision"] = round(tp / int(detected.sum()), 4) if detected.any() else None
    rep["recall"] = round(tp / int(wrong.sum()), 4) if wrong.any() else None
    rep["unusable_recall"] = round(int((detected & unusable).sum()) / int(unusable.sum()), 4) if unusable.any() else None
    rep["truth_camera_frames"] = {"wrong_framing": int(wrong.sum()), "unusable": int(unusable.sum()),
                                  "motion_blur": int(blur.sum())}
    return rep


def with_session_volume(session, params: ReconstructParams) -> ReconstructParams:
    """The params with the session's capture volume (``meta["capture_volume"]["region"]``, set by
    ``workbench import``) as the carved region, unless a region other than the pitch default is given."""
    from workbench.reconstruct.cvh import DEFAULT_REGION

    vol = (session.meta.get("capture_volume") or {}).get("region")
    if vol is None or tuple(map(tuple, params.cvh.region)) != DEFAULT_REGION:
        return params
    region = tuple((float(a), float(b)) for a, b in vol)
    return dataclasses.replace(params, cvh=dataclasses.replace(params.cvh, region=region))

