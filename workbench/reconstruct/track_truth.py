"""Scoring tracks against the truth of a synthetic scene (identities, merges, centroid error).

:func:`evaluate_tracks` scores a :class:`~workbench.reconstruct.tracks.Tracks` against the
true root positions (and, better, the true volume centroids of :func:`true_volume_centroids`)
of the scene's actors: MOT identity switches, fragmentation, misses and false positives,
the recall of the merge marks, and the centroid error split by observed / merged / bridged
frames. Used by the reconstruction's report when the session has a truth.

:func:`true_track_roles` says what each track truly follows (a player, the referee, a
steward, a phantom volume, the ball, or nothing), and :func:`evaluate_track_classes`
scores the track classes (:mod:`workbench.reconstruct.track_class`) against it.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from workbench.reconstruct.tracks import BRIDGED, CROWDED, HELD, MERGED, OBSERVED, Tracks

__all__ = ["evaluate_tracks", "true_volume_centroids", "true_track_roles", "evaluate_track_classes", "EXPECTED_CLASS"]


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


EXPECTED_CLASS = {"player": "player", "referee": "player", "steward": "clutter", "ghost": "clutter", "ball": "ball",
                  "none": "clutter"}
"""The class a track should have, by what it truly follows (``none``: no actor, phantom or
ball within the gate: a fragment or a duplicate, which should get no proxy of its own)."""


def true_track_roles(tracks: Tracks, truth_root: np.ndarray, truth_roles=None, phantoms=(), truth_ball=None,
                     gate_m: float = 1.0) -> dict:
    """What each track truly follows: the most frequent role of its nearest actor or phantom.

    In each observed frame the track's nearest actor or phantom within ``gate_m``
    (horizontally) votes with its role; the track takes the role with most votes over its
    observed frames (``none`` when no frame has one within the gate, or when frames
    without one outnumber every role). Roles, not identities: a track whose identity
    switches between two players is still a player's track. The ball track is the ball's
    when its median distance to the true ball is within ``gate_m``.

    Parameters
    ----------
    tracks : Tracks
    truth_root : ndarray, shape (T, A, 3)
        True root positions of the actors, metres.
    truth_roles : sequence of str, optional
        Role per actor (``"player"``, ``"referee"``); default all players.
    phantoms : list of dict
        The session's ``meta["phantoms"]``: ``kind`` (``"steward"`` or ``"ghost"``),
        ``start`` and ``end`` positions (metres; a ghost drifts linearly between them).
    truth_ball : ndarray, shape (T, 3), optional
    gate_m : float
        Metres.

    Returns
    -------
    dict
        track id -> ``"player"``, ``"referee"``, ``"steward"``, ``"ghost"``, ``"ball"`` or ``"none"``.
    """
    root = np.asarray(truth_root, float)
    T, A = root.shape[:2]
    roles = list(truth_roles) if truth_roles is not None else ["player"] * A
    paths = [root[:, a, :2] for a in range(A)]
    names = list(roles)
    s = np.linspace(0.0, 1.0, T)[:, None] if T > 1 else np.zeros((T, 1))
    for ph in phantoms:
        a, b = np.asarray(ph["start"], float)[:2], np.asarray(ph["end"], float)[:2]
        paths.append(a + s * (b - a))
        names.append(str(ph["kind"]))
    out = {int(i): "none" for i in tracks.ids}
    balls = set(tracks.balls().tolist())
    if paths:
        X = np.stack(paths, 1)                                                   # (T, N, 2)
        for p in range(tracks.n_tracks):
            if p in balls:
                continue
            o = np.flatnonzero(tracks.observed[:, p])
            if not len(o):
                continue
            d = np.linalg.norm(X[o] - tracks.centroid[o, p, None, :2], axis=-1)   # (n, N)
            near = np.argmin(d, axis=1)
            votes: dict = {}
            for k, j in enumerate(near):
                r = names[j] if d[k, j] <= gate_m else "none"
                votes[r] = votes.get(r, 0) + 1
            best = max(votes, key=lambda r: (votes[r], r != "none"))
            out[int(tracks.ids[p])] = best
    if truth_ball is not None:
        B = np.asarray(truth_ball, float)
        for p in balls:
            o = tracks.observed[:, p]
            if o.any() and np.median(np.linalg.norm(tracks.centroid[o, p] - B[o], axis=1)) <= gate_m:
                out[int(tracks.ids[p])] = "ball"
    return out


def evaluate_track_classes(classes: dict, roles: dict) -> dict:
    """Score track classes against what the tracks truly follow.

    Parameters
    ----------
    classes : dict
        track id -> :class:`~workbench.reconstruct.track_class.TrackClass` (its ``auto``,
        the classifier's, is scored, not an override).
    roles : dict
        track id -> true role (:func:`true_track_roles`).

    Returns
    -------
    dict
        ``accuracy`` (share of tracks whose class is :data:`EXPECTED_CLASS` of their
        role), ``correct``, ``n``, ``per_role`` (role -> ``{"n", "correct", "classes":
        {class: count}}``) and ``wrong`` (``{"id", "role", "class", "expected",
        "reason"}`` per misclassified track).
    """
    per_role: dict = {}
    wrong = []
    correct = 0
    for tid, c in classes.items():
        role = roles.get(int(tid), "none")
        want = EXPECTED_CLASS[role]
        r = per_role.setdefault(role, {"n": 0, "correct": 0, "classes": {}})
        r["n"] += 1
        r["classes"][c.auto] = r["classes"].get(c.auto, 0) + 1
        if c.auto == want:
            r["correct"] += 1
            correct += 1
        else:
            wrong.append({"id": int(tid), "role": role, "class": c.auto, "expected": want, "reason": c.reason})
    n = len(classes)
    return {"accuracy": round(correct / n, 4) if n else None, "correct": correct, "n": n, "per_role": per_role,
            "wrong": wrong}
