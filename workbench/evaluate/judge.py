"""The automatic judge: matched poses against the synthetic truth (goes beyond the paper).

The paper judged every tenth frame of each player by eye as exact, near, mirror or miss
(section 6, Table 1). With ground truth the same judgement can be made by rule.

**Pose error.** ``e(s)`` = mean over the common joints (hips, knees, ankles, shoulders,
elbows, wrists, head: :data:`~workbench.library.rigs.COMMON_JOINTS`) of the distance between
the truth's and library state ``s``'s, both taken relative to their mid-hips and turned so
their facing (from hips and shoulders) points along +X
(:func:`~workbench.library.joints.aligned_common`): what is left is the pose, not the
placement, whichever rig the library clip or the player's motion came from. ``e_m(s)`` is the same against the truth mirrored
left/right (reflected in its sagittal plane, left and right links swapped). The scene's
bodies differ from the library body (limb lengths 0.9-1.1), so even the best library state
has an error ``e*``; it is the floor the judge measures against.

**Rules** (for each judged player-frame, the track associated with the player):

- no track within ``gate_m`` (0.75 m) of the player's root, in the ground plane: **miss**;
- *in-library* truth (stand, walk, jog, run), ``e*_a`` = the least error over the states
  of the truth's action (mirrored clips included):

  - **exact**: the matched clip has the truth's action and ``e(s) <= e*_a + m_a``, the
    margin ``m_a = max(exact_floor_cm, exact_frames * step_a)`` with ``step_a`` the median
    pose change from one library frame to the next in that action (at 25 Hz: walk 1.8 cm,
    jog 3.0 cm, run 5.3 cm, stand 0.02 cm), so with the defaults 1.5 frames and 2 cm the
    margin is 2.7 cm walking, 4.5 cm jogging, 8.0 cm running, 2 cm standing: a match is
    exact when it is as close as a state within about a frame and a half of the best one;
  - **mirror**: the action is right, not exact, and ``e_m(s) <= e*_a + m_a``: the pose of
    the other side;
  - **near**: the action is right, neither of the above;
  - **miss**: the action is wrong;

- *out-of-library* truth (kick, walk backwards, walk sideways): at best **near**, when the
  matched action is a close one (:data:`CLOSE_ACTIONS`: walking backwards or sideways
  moves the limbs through walking poses) and ``min(e(s), e_m(s)) <= e*_c +
  near_margin_cm`` (10 cm) with ``e*_c`` the least error over the close action's states;
  otherwise **miss** (a kick has no close action in the library).

Hits are exact + near + mirror, as in the paper's Table 1.

**Synchronisation.** At every scissor pose of the truth (a gait's left or right foot
furthest forward: where the truth's clip phase crosses a library scissor frame of that
clip), the distance in frames to the nearest frame where the matched path crosses a
library scissor state of the same side, capped at ``sync_cap`` frames (12, about half a
walking cycle at 25 Hz).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from workbench.library.joints import COMMON_MIRROR, aligned_common, common_joints
from workbench.library.poses import library_poses

__all__ = ["JudgeParams", "CLOSE_ACTIONS", "LABELS", "associate", "pose_errors", "action_steps", "exact_margin",
           "judge_method",
           "scissor_events", "truth_scissor_events", "sync_errors", "judge_session"]

LABELS = ("exact", "near", "mirror", "miss")
CLOSE_ACTIONS = {"walk_backward": ("walk",), "walk_sideways": ("walk",), "kick": ()}
"""Library actions that come close to each out-of-library action of the synthetic scenes."""


@dataclass(frozen=True)
class JudgeParams:
    """Thresholds of the automatic judge (module notes).

    Attributes
    ----------
    every : int
        Judge every ``every``-th frame (10: the paper's).
    gate_m : float
        Largest ground-plane distance from the player's root to its track, metres.
    exact_frames, exact_floor_cm : float
        The exact margin: this many library frames of the action's pose change, at least
        ``exact_floor_cm`` centimetres.
    near_margin_cm : float
        Margin above the close action's best pose error for out-of-library truth, cm.
    sync_cap : int
        Cap of the synchronisation error, frames.
    """

    every: int = 10
    gate_m: float = 0.75
    exact_frames: float = 1.5
    exact_floor_cm: float = 2.0
    near_margin_cm: float = 10.0
    sync_cap: int = 12

    def __post_init__(self):
        from workbench.errors import check_range

        check_range("JudgeParams", "every", self.every, lo=1, integer=True)
        check_range("JudgeParams", "gate_m", self.gate_m, lo=0, lo_open=True)
        for f in ("exact_frames", "exact_floor_cm", "near_margin_cm"):
            check_range("JudgeParams", f, getattr(self, f), lo=0)
        check_range("JudgeParams", "sync_cap", self.sync_cap, lo=0, integer=True)


def associate(track_xy: np.ndarray, truth_xy: np.ndarray, gate_m: float) -> np.ndarray:
    """Track of each true player at one frame (optimal assignment within a gate).

    Parameters
    ----------
    track_xy : ndarray, shape (P, 2)
        Track positions, metres (NaN: none).
    truth_xy : ndarray, shape (A, 2)
        True positions, metres.
    gate_m : float

    Returns
    -------
    ndarray of int, shape (A,)
        Track row per player, -1 when none is within the gate.
    """
    out = np.full(len(truth_xy), -1, int)
    if not len(track_xy) or not len(truth_xy):
        return out
    d = np.linalg.norm(truth_xy[:, None] - track_xy[None], axis=-1)
    d = np.where(np.isfinite(d), d, 1e9)
    r, c = linear_sum_assignment(np.where(d <= gate_m, d, 1e6))
    ok = d[r, c] <= gate_m
    out[r[ok]] = c[ok]
    return out


def _library_aligned(poses) -> np.ndarray:
    """The library's common joints, root- and heading-aligned, shape (S, 13, 3)."""
    return aligned_common(poses.common)


def truth_common(truth, t: int, a: int) -> np.ndarray:
    """Actor a's common joints at frame t, shape (13, 3): the stored ones (a BVH-acted
    player keeps its BVH joints) or those of its body."""
    tr = truth.truth
    if getattr(tr, "common", None) is not None:
        return np.asarray(tr.common[t, a], float)
    return common_joints(truth.actors[a].skeleton, truth.link_frames(t, a))[0]


def pose_errors(truth_common_joints, poses, aligned_library=None) -> tuple[np.ndarray, np.ndarray]:
    """Pose error of every library state against one true pose and its mirror.

    Both sides are compared on the common joints (hips, knees, ankles, shoulders, elbows,
    wrists, head: :data:`~workbench.library.rigs.COMMON_JOINTS`), each relative to its
    mid-hips and turned so its facing (from hips and shoulders) is +X, so a BVH clip and a
    DeepMimic clip, or a BVH-acted player, compare alike.

    Parameters
    ----------
    truth_common_joints : ndarray, shape (13, 3)
        World metres.
    poses : LibraryPoses
    aligned_library : ndarray, shape (S, 13, 3), optional
        The library's aligned common joints, if already computed.

    Returns
    -------
    e, e_mirror : ndarray, shape (S,)
        Mean joint distance, centimetres, to the truth and to the mirrored truth.
    """
    L = _library_aligned(poses) if aligned_library is None else aligned_library
    A = aligned_common(np.asarray(truth_common_joints, float)[None])[0]
    Am = A[COMMON_MIRROR] * np.array([1.0, -1.0, 1.0])
    e = np.linalg.norm(L - A[None], axis=-1).mean(axis=1) * 100.0
    em = np.linalg.norm(L - Am[None], axis=-1).mean(axis=1) * 100.0
    return e, em


def action_steps(poses, state_action: np.ndarray, aligned_library=None) -> dict:
    """Median pose change between consecutive library frames, per action, centimetres."""
    L = _library_aligned(poses) if aligned_library is None else aligned_library
    out = {}
    for c, lab in enumerate(poses.labels):
        if lab.endswith("~m"):
            continue
        X = L[poses.clip_start[c]:poses.clip_start[c + 1]]
        if len(X) > 1:
            out[lab] = float(np.median(np.linalg.norm(X[1:] - X[:-1], axis=-1).mean(axis=1)) * 100.0)
    return out


def exact_margin(action: str, steps: dict, p: JudgeParams) -> float:
    """The exact margin of an action, centimetres (module notes)."""
    return max(p.exact_floor_cm, p.exact_frames * steps.get(action, 0.0))


def _label(state: int, e: np.ndarray, em: np.ndarray, truth_action: str, in_library: bool,
           state_action: np.ndarray, p: JudgeParams, steps: dict | None = None) -> tuple[str, float]:
    act = state_action[state]
    if in_library:
        best = float(np.min(e[state_action == truth_action])) if (state_action == truth_action).any() else np.inf
        if act != truth_action:
            return "miss", best
        margin = exact_margin(truth_action, steps or {}, p)
        if e[state] <= best + margin:
            return "exact", best
        if em[state] <= best + margin:
            return "mirror", best
        return "near", best
    close = CLOSE_ACTIONS.get(truth_action, ())
    sel = np.isin(state_action, close)
    best = float(np.min(np.minimum(e, em)[sel])) if sel.any() else np.inf
    if act in close and min(e[state], em[state]) <= best + p.near_margin_cm:
        return "near", best
    return "miss", best


def scissor_events(clip: np.ndarray, frame: np.ndarray, scissors: dict, clip_len: dict, step_max: float = 3.0):
    """Frames where a path through clips crosses a scissor frame.

    Parameters
    ----------
    clip : ndarray, shape (T,)
        Clip key per frame (int or str).
    frame : ndarray, shape (T,)
        Clip frame per frame (fractional allowed).
    scissors : dict
        clip key -> list of (frame, side) with side 1 (left) or 2 (right).
    clip_len : dict
        clip key -> frames per cycle (for the wrap of cyclic clips).
    step_max : float
        Largest clip-frame step between two frames counted as moving along the clip.

    Returns
    -------
    list of (int, int)
        (frame, side) in time order; the frame is the one nearer to the crossing.
    """
    out = []
    for t in range(1, len(clip)):
        c = clip[t]
        if clip[t - 1] != c or c not in scissors:
            continue
        n = clip_len[c]
        a, b = float(frame[t - 1]), float(frame[t])
        d = (b - a + n / 2) % n - n / 2  # signed step with wrap
        if abs(d) > step_max or d == 0:
            continue
        for f, side in scissors[c]:
            # does the segment a -> a + d pass over f (mod n)?
            x = (f - a) % n if d > 0 else (a - f) % n
            if 0 < x <= abs(d) or (x == 0 and t == 1):
                out.append((t if x > abs(d) / 2 else t - 1, side))
    return out


def truth_scissor_events(truth, a: int, library) -> list:
    """Scissor events of actor ``a``'s true motion, for in-library gait segments."""
    from workbench.library.build import SIDE_LEFT, SIDE_RIGHT

    tr = truth.truth
    names = list(truth.clip_names)
    action_names = list(truth.actions)
    T = tr.phase.shape[0]
    lab_clip = {lab: i for i, lab in enumerate(library.clip_labels)}
    scissors, clip_len = {}, {}
    keys = np.empty(T, object)
    for t in range(T):
        act = action_names[int(tr.action[t, a])]
        name = names[int(tr.clip[t, a])]
        if not tr.in_library[t, a] or act not in ("walk", "jog", "run"):
            keys[t] = None
            continue
        lab = name + ("~m" if tr.mirrored[t, a] else "")
        keys[t] = lab
        if lab not in scissors and lab in lab_clip:
            c = lab_clip[lab]
            s0, s1 = library.clip_start[c], library.clip_start[c + 1]
            side = library.state_side[s0:s1]
            scissors[lab] = [(int(f), int(side[f])) for f in np.flatnonzero(side) if side[f] in (SIDE_LEFT, SIDE_RIGHT)]
            clip_len[lab] = int(s1 - s0)
    return scissor_events(keys, tr.phase[:, a], scissors, clip_len)


def _path_events(states: np.ndarray, frames: np.ndarray, library) -> list:
    clip = library.state_clip[np.asarray(states, int)]
    scissors, clip_len = {}, {}
    for c in np.unique(clip):
        s0, s1 = library.clip_start[c], library.clip_start[c + 1]
        side = library.state_side[s0:s1]
        scissors[int(c)] = [(int(f), int(side[f])) for f in np.flatnonzero(side)]
        clip_len[int(c)] = int(s1 - s0)
    return scissor_events(clip.astype(int), np.asarray(frames, float), scissors, clip_len)


def sync_errors(truth_events: list, path_events: list, cap: int) -> list:
    """For each true scissor event, frames to the nearest path event of the same side (capped)."""
    out = []
    for t, side in truth_events:
        d = [abs(t - u) for u, s in path_events if s == side]
        out.append(min(min(d) if d else cap, cap))
    return out


def judge_method(session, matches, method: str, truth=None, params: JudgeParams = JudgeParams()) -> dict:
    """Judge one method's matches on a synthetic session.

    Returns
    -------
    dict
        ``rows``: one dict per judged player-frame (``t``, ``actor``, ``track_id``,
        ``label``, ``pose_error_cm``, ``best_cm``, ``in_library``, ``action``,
        ``matched``); ``sync``: per true scissor event the error in frames.
    """
    from workbench.session.truth import SessionTruth

    truth = SessionTruth(session) if truth is None else truth
    tr = truth.truth
    lib = matches.library()
    poses = library_poses(matches.library_params)
    L = _library_aligned(poses)
    state_action = np.array(poses.clip_actions)[lib.state_clip]
    steps = action_steps(poses, state_action, L)
    tracks = matches.tracks
    cols = np.array([tracks.index(i) for i in matches.track_ids], int)
    players = [a.index for a in truth.actors if a.role == "player"]
    T = matches.n_frames
    states = {int(i): matches.state(method, i) for i in matches.track_ids}
    frames = {int(i): matches.frame(method, i) for i in matches.track_ids}
    # association on every frame (the synchronisation needs the whole path)
    assoc = np.full((T, len(players)), -1, int)
    for t in range(T):
        assoc[t] = associate(tracks.centroid[t, cols, :2], tr.root[t, players, :2], params.gate_m)
    rows = []
    for t in range(0, T, params.every):
        for k, a in enumerate(players):
            act = truth.actions[int(tr.action[t, a])]
            inl = bool(tr.in_library[t, a])
            row = {"t": t, "actor": int(a), "action": act, "in_library": inl}
            r = assoc[t, k]
            if r < 0:
                rows.append({**row, "track_id": None, "label": "miss", "reason": "no track",
                             "pose_error_cm": None, "best_cm": None, "matched": None})
                continue
            tid = int(matches.track_ids[r])
            s = int(states[tid][t])
            e, em = pose_errors(truth_common(truth, t, a), poses, L)
            label, best = _label(s, e, em, act, inl, state_action, params, steps)
            rows.append({**row, "track_id": tid, "label": label, "pose_error_cm": round(float(e[s]), 2),
                         "best_cm": round(best, 2) if np.isfinite(best) else None,
                         "matched": lib.state_label(s)})
    sync = []
    for k, a in enumerate(players):
        ev = truth_scissor_events(truth, a, lib)
        if not ev:
            continue
        # the path of whichever track held the player at each event
        for t, side in ev:
            r = assoc[t, k]
            if r < 0:
                sync.append(params.sync_cap)
                continue
            tid = int(matches.track_ids[r])
            pe = _path_events(states[tid], frames[tid], lib)
            sync.extend(sync_errors([(t, side)], pe, params.sync_cap))
    return {"rows": rows, "sync": sync}


def _track_counts(session, matches) -> dict:
    """Tracks by class (:func:`~workbench.reconstruct.tracks.load_track_classes`) and how many were matched."""
    from workbench.reconstruct.tracks import load_track_classes

    classes = load_track_classes(session)
    counts = {c: sum(k.category == c for k in classes.values()) for c in ("player", "ball", "clutter")}
    return {"n": len(classes), **counts, "matched": len(matches.track_ids),
            "clutter_ids": [i for i, k in classes.items() if k.is_clutter]}


def judge_session(session, matches=None, methods=None, params: JudgeParams = JudgeParams(), save: bool = True) -> dict:
    """Judge every matched method of a synthetic session; store the rows as ``judge``.

    Only the matched tracks are judged: the tracks classed ``player``
    (:mod:`workbench.reconstruct.track_class`; clutter and the ball are not matched).

    Returns
    -------
    dict
        ``{"every", "params", "methods": {method: rows}, "sync": {method: [frames]},
        "tracks": {"n", "player", "ball", "clutter", "matched", "clutter_ids"}}``.
    """
    import dataclasses

    from workbench.matching.match import load_matches
    from workbench.session.truth import SessionTruth

    matches = load_matches(session) if matches is None else matches
    truth = SessionTruth(session)
    methods = [m for m in (methods or matches.methods) if m in matches.methods]
    out = {"every": params.every, "params": dataclasses.asdict(params), "methods": {}, "sync": {},
           "tracks": _track_counts(session, matches)}
    for m in methods:
        r = judge_method(session, matches, m, truth, params)
        out["methods"][m] = r["rows"]
        out["sync"][m] = r["sync"]
    if save:
        session.put_json("judge", out)
    return out
