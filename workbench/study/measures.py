"""``study measures``: paper section 4.3 on real reconstruction noise, the paper's model swept,
and the histogram's own choices.

Three experiments, all scored as section 4.3 scores them (ROC of ``C(Psi_{X,N,L}, kappa)``
against a ground truth G, area by the trapezoid rule; :mod:`workbench.shape.evaluate`):

1. **CVH** (:func:`cvh_evaluation`). N is the conservative-visual-hull volume of every
   in-library player-frame of one or more synthetic sessions that a player track holds
   (the track's own component voxels and centroid-path heading, exactly what
   :mod:`workbench.matching.match` histograms), L the session's matching library. G comes
   from the truth, 0.2 sigma of ``Psi_{E,T,L}`` above each frame's nearest state
   (:func:`ground_truth`; the paper's G where T is in L), T the histogram of the true
   body (voxelised at the library's voxel, heading from its own centroid path with the
   true facing where it stands, as the library's clips are made), sigma the standard
   deviation of ``Psi_{E,T,L}``. Figure 3's counterpart is ``Psi_{X,T,N}`` for one player's
   frames beside ``Psi_{E,T,T}``.
2. **The paper's model, swept** (:func:`model_sweep`). S and L as
   :func:`workbench.shape.measures.measure_evaluation` makes them; N from the clean meshes
   of S with the vertices moved ``offset`` along their normals and shot noise of density
   ``d`` under each reading of "shot noise on 40 % of the voxels" (:data:`READINGS`). Every
   frame's heading is the clean sequence's, so the sweep measures the shape noise alone
   (the section 4.3 report proper takes the heading from the noisy path).
3. **The histogram's choices** (:func:`choices_evaluation`): the radial scale (farthest
   voxel, the 95th percentile, a fixed body scale), the KLD / chi-square-1 bin floor eps
   from 1e-8 to 1e-3, and the histogram of the largest connected part instead of the whole
   component, on the CVH frames and on the paper's model at 10 cm and 0.4. G stays the
   default histograms' (which library states a true pose matches does not depend on how
   the noisy side is histogrammed); L is rebuilt with the same radial scale.

Every result is a pure function of its parameters and the sessions' versions, cached under
``$WORKBENCH_CACHE/study`` by :func:`workbench.keys.params_key`; the heavy parts map over a
:class:`~workbench.executor.Executor`.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from workbench.shape.distances import EPS, MEASURES
from workbench.shape.evaluate import roc_auc, roc_curve, similarity_matrix

__all__ = ["READINGS", "StudyMeasuresParams", "apply_reading", "CvhSamples", "cvh_samples", "ground_truth",
           "auc_of", "diagonal_rank", "cvh_evaluation", "model_sweep", "choices_evaluation", "library_histograms",
           "cached", "run_study_measures"]

READINGS = ("impulse", "flip", "surface")
"""Readings of "shot noise on d of the voxels during voxelisation" (:func:`apply_reading`):

- ``impulse``: impulse noise of density d over the voxelisation block, each hit voxel forced
  occupied or empty with equal odds (d / 2 of the block forced empty, d / 2 forced occupied;
  the reading :func:`workbench.shape.measures.noisy_occupancy` takes);
- ``flip``: each voxel of the block flipped with probability d (the same noise as impulse at
  density 2 d);
- ``surface``: d of the occupied voxels each turn on one random 26-neighbour (a rough
  surface, no stray volume)."""


@dataclass(frozen=True)
class StudyMeasuresParams:
    """What ``study measures`` sweeps.

    Attributes
    ----------
    offsets_m : tuple of float
        Vertex offsets along the normals of the paper's model, metres.
    densities : tuple of float
        Shot-noise densities.
    readings : tuple of str
        :data:`READINGS` to sweep.
    radials : tuple
        Radial scales compared (:data:`workbench.shape.histogram.RADIAL_SCALES`).
    eps : tuple of float
        Bin floors of KLD and chi-square 1 compared.
    gt_factor : float
        The ground-truth threshold, standard deviations of ``Psi_E`` (0.2, the paper's).
    seed : int
        Seeds the model's noise (frame k of S: child k of ``SeedSequence(seed)``).
    """

    offsets_m: tuple = (0.0, 0.05, 0.10, 0.15)
    densities: tuple = (0.0, 0.05, 0.1, 0.2, 0.4)
    readings: tuple = READINGS
    radials: tuple = ("max", "p95", "body")
    eps: tuple = (1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3)
    gt_factor: float = 0.2
    seed: int = 0


# ---------------------------------------------------------------------------------------
# Noise readings


def apply_reading(occupied: np.ndarray, reading: str, density: float, rng: np.random.Generator) -> np.ndarray:
    """One reading of shot noise of ``density`` on a voxelisation block (:data:`READINGS`).

    Parameters
    ----------
    occupied : ndarray of bool, shape (nx, ny, nz)
    reading : str
    density : float
        In [0, 1].
    rng : numpy.random.Generator

    Returns
    -------
    ndarray of bool, same shape (a new array)
    """
    from workbench.shape.measures import shot_noise

    if not 0.0 <= density <= 1.0:
        raise ValueError(f"shot-noise density must be in [0, 1], got {density}")
    if reading == "impulse":
        return shot_noise(occupied, density, rng)
    if reading == "flip":
        return occupied ^ (rng.random(occupied.shape) < density)
    if reading == "surface":
        out = occupied.copy()
        idx = np.argwhere(occupied)
        pick = idx[rng.random(len(idx)) < density]
        step = rng.integers(-1, 2, size=pick.shape)
        q = np.clip(pick + step, 0, np.array(occupied.shape) - 1)
        out[tuple(q.T)] = True
        return out
    raise ValueError(f"unknown shot-noise reading {reading!r}; one of {', '.join(READINGS)}")


# ---------------------------------------------------------------------------------------
# Scoring


def ground_truth(T_hist: np.ndarray, L: np.ndarray, gt_factor: float = 0.2):
    """G: which library states each true pose matches, ``0.2 sigma`` of ``Psi_{E,T,L}`` wide.

    ``G(i, j) = Psi_{E,T,L}(i, j) <= min_j Psi_{E,T,L}(i, j) + gt_factor sigma``, sigma the
    standard deviation of ``Psi_{E,T,L}``. Where T is a sub-sequence of L (section 4.3)
    every row's minimum is 0 and this is the paper's ``C(Psi_{E,S,L}, 0.2 sigma)`` exactly. A
    true body of a synthetic scene is never a library state (other limb lengths, a
    time-warped clip, cross-fades), and the paper's absolute threshold then matches nothing
    (on the base session of the study: no pair within 0.2 sigma), so the threshold is taken
    above each frame's nearest state.

    Returns
    -------
    G : ndarray of bool, shape (n, m)
    sigma, tau : float
    """
    from scipy.spatial.distance import cdist

    psi = cdist(np.asarray(T_hist, np.float64), np.asarray(L, np.float64))   # exact 0 on equal rows
    sigma = float(np.std(psi))
    tau = gt_factor * sigma
    return psi <= psi.min(axis=1, keepdims=True) + tau, sigma, tau


def auc_of(N: np.ndarray, L: np.ndarray, G: np.ndarray, measures=MEASURES, eps: float = EPS,
           library: np.ndarray | None = None) -> dict:
    """AUC of ``C(Psi_{X,N,L}, kappa)`` against G for each measure X, in the paper's order."""
    out = {}
    for X in measures:
        psi = similarity_matrix(X, N, L, library=L if library is None else library, eps=eps)
        fpr, tpr, _ = roc_curve(psi, G)
        out[X] = round(roc_auc(fpr, tpr), 4)
    return out


def diagonal_rank(psi: np.ndarray) -> float:
    """How well a square Psi keeps its diagonal: the mean share of each row's entries below
    the diagonal entry (0: the matching frame is always the nearest; 0.5: chance)."""
    P = np.asarray(psi, dtype=np.float64)
    d = np.diagonal(P)[:, None]
    return float(np.mean((P < d).sum(axis=1) / max(P.shape[1] - 1, 1)))


# ---------------------------------------------------------------------------------------
# The CVH samples


@dataclass
class CvhSamples:
    """In-library player-frames of sessions: the CVH volume and the true body of each.

    Attributes
    ----------
    points : list of ndarray, each (n_k, 3)
        The track's voxel centres, world metres.
    forward : ndarray, shape (K, 3)
        The track's heading at the frame (its centroid path, as the matcher takes it).
    truth_hist : ndarray, shape (K, 360) float32
        Histogram of the true body (the library's reading: farthest voxel at 1).
    voxel : float
        The sessions' lattice edge, metres.
    session, actor, frame : ndarray of int, shape (K,)
        Where each sample comes from (session index into the list given).
    """

    points: list
    forward: np.ndarray
    truth_hist: np.ndarray
    voxel: float
    session: np.ndarray
    actor: np.ndarray
    frame: np.ndarray

    def histograms(self, radial="max", largest: bool = False) -> np.ndarray:
        """The CVH histograms N, shape (K, 360) float32, under a radial scale, optionally of
        the largest connected part."""
        from workbench.shape.histogram import largest_part, shape_histogram

        out = []
        for p, f in zip(self.points, self.forward):
            q = largest_part(p, self.voxel) if largest else p
            out.append(shape_histogram(q, f, radial=radial).ravel())
        return np.stack(out).astype(np.float32)


def _truth_histograms(truth, a: int, frames, rate_hz: float, lp) -> np.ndarray:
    """Histograms of actor a's true body at ``frames`` (T,), the library's way."""
    from workbench.library.body import voxelize_body
    from workbench.shape.histogram import sequence_histograms

    tr = truth.truth
    pts = [voxelize_body(truth.actors[a].skeleton, truth.link_frames(t, a), lp.voxel).points() for t in frames]
    fac = np.asarray(tr.facing[frames, a], float)
    fb = np.stack([np.cos(fac), np.sin(fac), np.zeros_like(fac)], axis=1)
    H, _, _ = sequence_histograms(pts, rate_hz, lp.window_s, lp.min_speed, fallback=fb, bins=lp.bins)
    return H


def cvh_samples(sessions, library_params=None) -> CvhSamples:
    """The in-library player-frames of reconstructed synthetic sessions (module notes, 1).

    Each true player is associated with a track per frame as the judge does
    (:func:`~workbench.evaluate.judge.associate`, 0.75 m gate); a frame counts when the
    truth is in the library and the track has a component there.

    Parameters
    ----------
    sessions : sequence of Session
        Reconstructed (``tracks`` with voxels) and synthetic (a truth).
    library_params : LibraryParams, optional
        For the true bodies' voxel and heading (default: the library at each session's rate).

    Returns
    -------
    CvhSamples
    """
    from workbench.evaluate.judge import JudgeParams, associate
    from workbench.library.build import LibraryParams
    from workbench.matching.match import track_point_sets
    from workbench.reconstruct.tracks import load_tracks
    from workbench.session.truth import SessionTruth
    from workbench.shape.histogram import heading_from_path

    pts_all, fwd_all, th_all, si, ai, fi = [], [], [], [], [], []
    voxel = None
    gate = JudgeParams().gate_m
    for k, s in enumerate(sessions):
        lp = library_params or LibraryParams(rate_hz=float(s.rate_hz))
        truth = SessionTruth(s)
        tr = truth.truth
        tracks = load_tracks(s)
        cols = list(tracks.players())
        players = [a.index for a in truth.actors if a.role == "player"]
        T = tracks.n_frames
        psets = track_point_sets(s, tracks, cols)
        fwd = {c: heading_from_path(tracks.centroid[:, c], tracks.rate_hz) for c in cols}
        from workbench.reconstruct.tracks import track_voxels

        voxel = track_voxels(s).voxel
        for a in players:
            keep = []
            for t in range(T):
                if not tr.in_library[t, a]:
                    continue
                r = associate(tracks.centroid[t, cols, :2], tr.root[t, [a], :2], gate)[0]
                if r < 0 or len(psets[cols[r]][t]) == 0:
                    continue
                keep.append((t, cols[r]))
            if not keep:
                continue
            # the truth histograms over the actor's whole path (heading needs the neighbours)
            Hall = _truth_histograms(truth, a, np.arange(T), float(s.rate_hz), lp)
            for t, c in keep:
                pts_all.append(psets[c][t])
                fwd_all.append(fwd[c][t])
                th_all.append(Hall[t])
                si.append(k)
                ai.append(a)
                fi.append(t)
    if not pts_all:
        raise ValueError("no in-library player-frame held by a track in the sessions given")
    return CvhSamples(points=pts_all, forward=np.asarray(fwd_all), truth_hist=np.asarray(th_all, np.float32),
                      voxel=float(voxel), session=np.asarray(si), actor=np.asarray(ai), frame=np.asarray(fi))


def library_histograms(lp, radial="max") -> np.ndarray:
    """The library's histograms (m, 360) float32 with another radial scale (the clean bodies
    are one part, so the largest-part choice leaves them as they are)."""
    from workbench.library.build import build_library

    if radial == "max":
        return build_library(lp).histograms
    from workbench.library.body import voxelize_body
    from workbench.library.build import _facing
    from workbench.library.poses import library_clips
    from workbench.shape.histogram import sequence_histograms

    Hs = []
    for c in library_clips(lp):
        fr = c.link_frames()
        pts = [voxelize_body(c.skeleton, fr, lp.voxel, t).points() for t in range(c.n_frames)]
        disp = c.cycle_displacement if c.loop == "wrap" else None
        H, _, _ = sequence_histograms(pts, c.rate_hz if c.n_frames > 1 else 25.0, lp.window_s, lp.min_speed,
                                      fallback=_facing(c), cycle_displacement=disp, bins=lp.bins, radial=radial)
        Hs.append(H)
    return np.concatenate(Hs).astype(np.float32)


def cvh_evaluation(samples: CvhSamples, L: np.ndarray, gt_factor: float = 0.2) -> dict:
    """AUCs of the seven measures on the CVH samples against the library (module notes, 1).

    Returns
    -------
    dict
        ``auc`` (measure -> area), ``best``, ``n`` (frames), ``m`` (states), ``truth_matches``,
        ``sigma``, ``tau``; ``G`` and ``N`` (arrays, not JSON) for the figures.
    """
    G, sigma, tau = ground_truth(samples.truth_hist, L, gt_factor)
    N = samples.histograms()
    auc = auc_of(N, L, G)
    return {"auc": auc, "best": max(auc, key=auc.get), "n": int(len(N)), "m": int(len(L)),
            "truth_matches": int(G.sum()), "sigma": round(sigma, 6), "tau": round(tau, 6), "G": G, "N": N}


def player_sequence(samples: CvhSamples, min_len: int = 20) -> np.ndarray:
    """Sample indices of the longest run of one player's consecutive in-library frames."""
    best = np.zeros(0, int)
    keys = np.stack([samples.session, samples.actor], axis=1)
    for key in np.unique(keys, axis=0):
        idx = np.flatnonzero((keys == key).all(axis=1))
        fr = samples.frame[idx]
        cuts = np.flatnonzero(np.diff(fr) > 2) + 1
        for run in np.split(idx, cuts):
            if len(run) > len(best):
                best = run
    return best


# ---------------------------------------------------------------------------------------
# The paper's model, swept (runs over an executor)


def _sweep_task(task) -> dict:
    """One frame of S at one offset: histograms under every (reading, density), and at the
    paper's point the radial / largest-part variants (runs in a worker)."""
    from workbench.library.body import body_mesh
    from workbench.shape.histogram import largest_part, shape_histogram
    from workbench.shape.measures import _library_clip, offset_occupancy

    (label, rate, t, seed, voxel, offset, res, fwd, readings, densities, radials, paper) = task
    clip = _library_clip(label, rate)
    mesh = body_mesh(clip.skeleton, clip.link_frames(), t, res)
    grid = offset_occupancy(mesh, voxel, offset)
    out = {}
    for ri, reading in enumerate(readings):
        for di, d in enumerate(densities):
            if d == 0 and ri > 0:
                continue
            rng = np.random.default_rng([*seed.generate_state(2).tolist(), ri, di])
            occ = apply_reading(grid.occupied, reading, d, rng) if d > 0 else grid.occupied
            g = dataclasses.replace(grid, occupied=occ)
            p = g.points()
            out[(reading, float(d))] = shape_histogram(p, fwd).ravel()
            if paper is not None and (reading, float(d)) == paper:
                for rad in radials:
                    for lg in (False, True):
                        q = largest_part(p, voxel) if lg else p
                        out[("choice", rad, lg)] = shape_histogram(q, fwd, radial=rad).ravel()
    return out


def model_sweep(params: StudyMeasuresParams = StudyMeasuresParams(), executor=None, mp=None) -> dict:
    """The paper's synthetic model at every offset, density and reading (module notes, 2).

    Returns
    -------
    dict
        ``rows``: one per (reading, offset, density) with ``auc`` per measure; ``choices``:
        the radial / largest-part variants at the paper's point (10 cm, 0.4, impulse); ``n``,
        ``m``, ``truth_matches``.
    """
    from workbench.executor import SerialExecutor
    from workbench.library.body import voxelize_body
    from workbench.library.build import build_library
    from workbench.shape.histogram import sequence_histograms
    from workbench.shape.measures import MeasureParams, _library_clip

    mp = mp or MeasureParams()
    lp = mp.library
    lib = build_library(lp)
    L = lib.histograms
    states, tasks_meta = [], []
    for label in mp.sequence:
        sl = lib.clip_states(label)
        states.extend(range(sl.start, sl.stop))
        clip = _library_clip(label, lp.rate_hz)
        fr = clip.link_frames()
        pts = [voxelize_body(clip.skeleton, fr, lp.voxel, t).points() for t in range(clip.n_frames)]
        disp = clip.cycle_displacement if clip.loop == "wrap" else None
        _, fwd, _ = sequence_histograms(pts, lp.rate_hz, lp.window_s, lp.min_speed,
                                        fallback=fr.rotations[:, 0, :, 0], cycle_displacement=disp, bins=lp.bins)
        tasks_meta += [(label, t, fwd[t]) for t in range(clip.n_frames)]
    S = L[np.asarray(states)]
    G, sigma, tau = ground_truth(S, L, params.gt_factor)
    children = np.random.SeedSequence(params.seed).spawn(len(tasks_meta))
    paper = ("impulse", 0.4)
    tasks = []
    for off in params.offsets_m:
        for k, (label, t, f) in enumerate(tasks_meta):
            tasks.append((label, lp.rate_hz, t, children[k], lp.voxel, float(off), mp.mesh_resolution, f,
                          tuple(params.readings), tuple(params.densities), tuple(params.radials),
                          paper if abs(off - 0.10) < 1e-9 else None))
    ex = executor or SerialExecutor()
    res = list(ex.map(_sweep_task, tasks, desc="model sweep", unit="frame", progress=False))
    n = len(tasks_meta)
    rows = []
    for oi, off in enumerate(params.offsets_m):
        block = res[oi * n:(oi + 1) * n]
        for reading in params.readings:
            for d in params.densities:
                key = (params.readings[0] if d == 0 else reading, float(d))
                N = np.stack([b[key] for b in block]).astype(np.float32)
                rows.append({"reading": reading, "offset_m": float(off), "density": float(d), "auc": auc_of(N, L, G)})
        if abs(off - 0.10) < 1e-9:
            choices = []
            for rad in params.radials:
                Lr = library_histograms(lp, rad)
                for lg in (False, True):
                    N = np.stack([b[("choice", rad, lg)] for b in block]).astype(np.float32)
                    choices.append({"radial": rad, "largest_part": lg, "auc": auc_of(N, Lr, G)})
    return {"rows": rows, "choices": choices if 0.10 in params.offsets_m else [], "n": n, "m": int(len(L)),
            "truth_matches": int(G.sum()), "sigma": round(sigma, 6), "tau": round(tau, 6)}


def choices_evaluation(samples: CvhSamples, lp, params: StudyMeasuresParams = StudyMeasuresParams()) -> dict:
    """The histogram's choices on the CVH samples (module notes, 3).

    Returns
    -------
    dict
        ``radial``: rows of (radial, largest_part, auc per measure); ``eps``: rows of
        (eps, auc of kld and chi2_1).
    """
    from workbench.library.build import build_library

    L0 = build_library(lp).histograms
    G, _, _ = ground_truth(samples.truth_hist, L0, params.gt_factor)
    radial = []
    for rad in params.radials:
        Lr = library_histograms(lp, rad)
        for lg in (False, True):
            N = samples.histograms(rad, lg)
            radial.append({"radial": rad, "largest_part": lg, "auc": auc_of(N, Lr, G)})
    N0 = samples.histograms()
    eps = [{"eps": e, "auc": auc_of(N0, L0, G, measures=("chi2_1", "kld"), eps=e)} for e in params.eps]
    return {"radial": radial, "eps": eps}


def model_eps(params: StudyMeasuresParams = StudyMeasuresParams(), seed: int = 0, executor=None) -> list:
    """The eps choice on the paper's own section 4.3 N (noisy heading included)."""
    from workbench.shape.measures import MeasureParams, measure_evaluation

    rep = measure_evaluation(MeasureParams(), seed=seed, executor=executor)
    return [{"eps": e, "auc": auc_of(rep.noisy, rep.library, rep.truth, measures=("chi2_1", "kld"), eps=e)}
            for e in params.eps]


# ---------------------------------------------------------------------------------------
# Caching and the whole study


def cached(name: str, key_doc, compute):
    """``compute()`` (JSON-ready) cached as ``$WORKBENCH_CACHE/study/<name>-<key>.json``."""
    from workbench.keys import params_key
    from workbench.library.build import cache_dir

    d = cache_dir() / "study"
    d.mkdir(parents=True, exist_ok=True)
    f = d / f"{name}-{params_key(key_doc)}.json"
    if f.exists():
        try:
            return json.loads(f.read_text())
        except ValueError:
            f.unlink(missing_ok=True)
    out = compute()
    tmp = f.with_suffix(".tmp")
    tmp.write_text(json.dumps(out))
    tmp.replace(f)
    return out


def _session_key(s) -> dict:
    return {"path": str(Path(s.path).resolve()), "tracks": s.version("tracks"), "n_frames": s.n_frames}


def run_study_measures(sessions, out=None, params: StudyMeasuresParams = StudyMeasuresParams(), executor=None,
                       log=None) -> dict:
    """The whole ``study measures``: section 4.3 (the paper's model), CVH, the sweep, the choices.

    Parameters
    ----------
    sessions : sequence of Session
        Reconstructed synthetic sessions (the CVH noise).
    out : path-like, optional
        Folder for the figures and ``measures.md`` (:mod:`workbench.study.report`).
    params : StudyMeasuresParams
    executor : Executor, optional
    log : callable, optional

    Returns
    -------
    dict
        JSON-ready: ``auc`` {``section43``, ``cvh``}, ``best`` {``section43``, ``cvh``},
        ``sweep`` (rows), ``sweep_choices``, ``choices`` {``radial``, ``eps``},
        ``section43_eps``, ``cvh`` (sizes), ``figure3_cvh`` (diagonal ranks), ``files``.
    """
    from workbench.library.build import LibraryParams, build_library
    from workbench.report import measures_key
    from workbench.shape.measures import MeasureParams, run_measures

    log = log or (lambda *a: None)
    pdoc = dataclasses.asdict(params)
    log("[study] section 4.3 (the paper's model)")
    s43 = cached("section43", {"key": measures_key(), "seed": params.seed},
                 lambda: run_measures(None, MeasureParams(), seed=params.seed, executor=executor))
    log("[study] the paper's model swept")
    sweep = cached("sweep", {"params": pdoc, "measures": dataclasses.asdict(MeasureParams())},
                   lambda: model_sweep(params, executor))
    s43_eps = cached("section43-eps", {"key": measures_key(), "eps": list(params.eps), "seed": params.seed},
                     lambda: model_eps(params, params.seed, executor))
    rates = {float(s.rate_hz) for s in sessions}
    if len(rates) != 1:
        raise ValueError(f"the sessions have frame rates {sorted(rates)} Hz; give sessions of one rate")
    lp = LibraryParams(rate_hz=rates.pop())
    log("[study] CVH samples")
    samples = cvh_samples(sessions, lp)
    L = build_library(lp).histograms
    cvh = cvh_evaluation(samples, L, params.gt_factor)
    choices = cached("choices", {"params": pdoc, "sessions": [_session_key(s) for s in sessions], "lib": lp.key()},
                     lambda: choices_evaluation(samples, lp, params))
    seq = player_sequence(samples)
    S_t, N_t = samples.truth_hist[seq], cvh["N"][seq]
    psi = {X: similarity_matrix(X, S_t, N_t, library=L) for X in MEASURES}
    diag = {X: round(diagonal_rank(psi[X]), 4) for X in MEASURES}
    result = {
        "auc": {"section43": s43["auc"], "cvh": cvh["auc"]},
        "best": {"section43": s43["best"], "cvh": cvh["best"]},
        "sweep": sweep["rows"],
        "sweep_choices": sweep["choices"],
        "sweep_sizes": {k: sweep[k] for k in ("n", "m", "truth_matches")},
        "choices": choices,
        "section43_eps": s43_eps,
        "cvh": {k: cvh[k] for k in ("n", "m", "truth_matches", "sigma", "tau")},
        "figure3_cvh": {"session": int(samples.session[seq[0]]), "actor": int(samples.actor[seq[0]]),
                        "frames": [int(samples.frame[seq[0]]), int(samples.frame[seq[-1]])],
                        "diagonal_rank": diag},
        "sessions": [str(s.path) for s in sessions],
        "params": pdoc,
    }
    if out is not None:
        from workbench.study.report import write_measures_report

        result["files"] = write_measures_report(result, Path(out), psi_truth=similarity_matrix("euclidean", S_t, S_t),
                                                psi=psi, cvh_roc=(cvh["N"], L, cvh["G"]))
    return result
