"""Greedy tracking of hull components through a sequence (paper section 3.3).

The paper concatenates each frame's sub-meshes into per-player sequences with "a greedy
algorithm ... minimising a cost function which penalises the distance between mesh
centroids and changes in volume", and makes every track span the sequence. This module is
our reading of it:

Linking (:func:`track_components`)
    Frame by frame, each track predicts its position (last position plus a smoothed
    velocity) and is paired with the components of the new frame by the cost

        ``cost = |horizontal centroid - prediction| (m) + w_volume * |V - V_ref| / V_ref``

    where ``V_ref`` is the track's running single-player volume, gated by a maximum speed
    (``slack + max_speed * dt * frames since last seen``, capped at ``max_gate``), and never
    to a component under ``min_match_fraction`` (0.25) of ``V_ref``: a piece that small is
    not the player alone (a hand, or ghost volume split off by a faulty camera's cut), and a
    track that took it would leave its player's merged component to the other track, then
    take the wrong part when the two separate (it is left without a component instead, and
    shares the merged one: see Merges). Pairs are taken cheapest first (``method="greedy"``,
    the paper's algorithm: transparent, and on players metres apart it agrees with the optimal one-to-one assignment);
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
    fragment of that player (a detached arm) and starts no chain. A chain becomes a track
    only when its components' median volume is at least ``birth_volume_fraction`` (0.5) of
    the typical component of its frames (the median component volume of each frame, a
    player's hull in a scene of many players): a faulty camera's ghost volume or a piece
    carved off a body next to a player (0.01-0.2 m^3 against 0.3 m^3, about 1 m from the
    player) keeps a chain going but starts no track, where it would otherwise share the
    player's component whenever the two touch and take the player's identity now and then
    (16 of the 23 identity switches of a 29-player scene with four wrongly framed cameras).
    A chain still too small goes on and may become a track later; and at the end, a track
    whose components, where it has one alone, are under ``birth_volume_fraction`` of the
    tracks' typical one (the median of that figure over the tracks) is dropped as ghost
    volume too (:func:`_drop_satellites`), and so is one born after a player's track that
    shares that track's component in at least ``cling_fraction`` of its frames while
    under ``cling_volume_fraction`` of its size alone (:func:`_clinging`: ghost volume
    that drifted onto the player and stayed). Tracks never die: a
    track without a component keeps predicting (velocity extrapolated for at most
    ``coast_frames``) and can be picked up again within its growing gate. At the end, tracks observed in fewer than
    ``min_observed`` frames are dropped; the others span the sequence: gaps between
    observations are linearly interpolated (``BRIDGED``), frames before the first or after
    the last observation hold that position (``HELD``).

Ball
    Ball-like components (:attr:`Component.ball`) are linked separately, with a ball's speed
    (``ball_max_speed``, 40 m/s) and no merges; the ``max_ball_tracks`` (1) best-observed
    ball tracks are kept, with kind ``"ball"``.

The result is a :class:`~workbench.reconstruct.tracks.Tracks`: per frame and track the
component label (-1 when none), centroid, volume and flags. The type, its JSON, its
storage and the analyst's corrections are :mod:`workbench.reconstruct.tracks`; the scoring
against the truth of a synthetic scene is :mod:`workbench.reconstruct.track_truth`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from workbench.reconstruct.mesh import Component
from workbench.reconstruct.track_truth import evaluate_tracks, true_volume_centroids  # noqa: F401 - former home
from workbench.reconstruct.tracks import (  # noqa: F401
    BRIDGED,
    CROWDED,
    HELD,
    MERGED,
    OBSERVED,
    SCHEMA,
    Tracks,
    load_component_voxels,
    load_tracks,
    save_tracks,
)

__all__ = ["TrackerParams", "track_components"]
# The type, its I/O (workbench.reconstruct.tracks) and the truth scoring
# (workbench.reconstruct.track_truth) lived here until issue 19; their names stay importable
# from here for scripts. New code imports them from their homes.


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
    min_match_fraction: float = 0.25    # a component under this share of a track's V_ref is not its player alone
    birth_volume_fraction: float = 0.5  # chain's median volume / its frames' median component volume, at least
    cling_fraction: float = 0.5         # a later track merged with one other in this share of its frames ...
    cling_volume_fraction: float = 0.75 # ... and smaller than this share of it alone is its ghost volume (0: off)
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
          w_volume: float, min_fraction: float = 0.0) -> np.ndarray:
    d = np.sqrt(((pred[:, None, :2] - cen[None, :, :2]) ** 2).sum(-1))
    rv = np.minimum(np.abs(vol[None] - vref[:, None]) / np.maximum(vref[:, None], 1e-9), 2.0)
    c = d + w_volume * rv
    c[d > gate[:, None]] = np.inf
    if min_fraction > 0:
        c[vol[None] < min_fraction * vref[:, None]] = np.inf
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


def _big_enough(ch: _Track, typical: np.ndarray, fraction: float) -> bool:
    """Whether a chain's components are big enough to be a player: their median volume is
    at least ``fraction`` of the median, over the chain's frames, of the frame's median
    component volume (``typical``, (T,) m^3)."""
    if fraction <= 0:
        return True
    ts = sorted(ch.obs)
    own = np.median([ch.obs[t][2] for t in ts])
    ref = np.nanmedian(typical[ts])
    return not np.isfinite(ref) or own >= fraction * ref


def _link(frames: list, dt: float, p: TrackerParams) -> list[_Track]:
    """Link one class of components (players, or balls) through the frames."""
    tracks: list[_Track] = []
    chains: list[_Track] = []
    typical = np.array([np.median([c.volume for c in f]) if len(f) else np.nan for f in frames])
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
            for a, b in _pairs(_cost(pred, vref, gate, cen, vol, p.w_volume, p.min_match_fraction), p.method):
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
                for _d, a, b in sorted(cand):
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
                if _big_enough(ch, typical, p.birth_volume_fraction):
                    tracks.append(ch)
                else:   # too small for a player so far: the chain goes on, a later frame may do
                    chains.append(ch)
            else:
                chains.append(ch)
    # a sequence shorter than the birth delay: its full-length chains are tracks
    T = len(frames)
    tracks += [ch for ch in chains if len(ch.obs) >= min(p.birth_frames, T) and len(ch.obs) == T]
    tracks = [tr for tr in tracks if len(tr.obs) >= min(p.min_observed, T)]
    return _drop_satellites(tracks, p.birth_volume_fraction, p.cling_fraction, p.cling_volume_fraction)


def _alone_volume(tr: _Track) -> float:
    """Median volume (m^3) of a track's components over the frames it has one alone; NaN if none."""
    v = [o[2] for o in tr.obs.values() if not o[5]]
    return float(np.median(v)) if v else float("nan")


def _component_users(tracks) -> dict:
    """``(frame, component label) -> [indices into tracks]`` of the tracks whose observation
    at that frame is that component, for the components shared by more than one track (the
    observation's merged flag, ``obs[t][5]``)."""
    users: dict = {}
    for k, tr in enumerate(tracks):
        for t, o in tr.obs.items():
            if o[5]:
                users.setdefault((t, o[0]), []).append(k)
    return users


def _clinging(tracks: list[_Track], own: np.ndarray, share: float, volume_fraction: float) -> np.ndarray:
    """Which tracks cling to another: ghost volume that moved onto a player and stayed.

    A track born after another one, that shares that one track's component in at least
    ``share`` of the frames it is observed in, and whose components where it has one alone
    are under ``volume_fraction`` of that track's (``own``, :func:`_alone_volume`), is
    the other's excess: on the fault-heavy scene, with a blurred camera left out, ghost
    volume born 1.4 m from a player (0.17 m^3 alone, against 0.31-0.35 for the player)
    drifts onto it and shares its component in 22-23 of its 32 frames, and the k-means
    split of the merged component puts it on the player as often as the player's own
    track (18 identity switches). Two players of the same size who run together keep
    their tracks.

    Returns
    -------
    ndarray of bool, shape (len(tracks),)
    """
    out = np.zeros(len(tracks), bool)
    if share <= 0 or volume_fraction <= 0:
        return out
    holders = _component_users(tracks)
    for k, tr in enumerate(tracks):
        count: dict = {}
        for t, o in tr.obs.items():
            if o[5]:
                for j in holders.get((t, o[0]), ()):
                    if j != k:
                        count[j] = count.get(j, 0) + 1
        for j, n in count.items():
            if (n >= share * len(tr.obs) and min(tracks[j].obs) < min(tr.obs) and np.isfinite(own[k])
                    and np.isfinite(own[j]) and own[k] < volume_fraction * own[j]):
                out[k] = True
                break
    return out


def _drop_satellites(tracks: list[_Track], fraction: float, cling_share: float = 0.0,
                     cling_volume: float = 0.0) -> list[_Track]:
    """Tracks of ghost volume beside players, dropped at the end of the sequence.

    A track whose components, over the frames it has one alone, have a median volume
    under ``fraction`` of the median of that figure over all tracks (a player's hull) is
    not a player: ghost volume or a carved-off piece that stayed beside a player and
    shared its component now and then (``fraction`` 0: off; it needs 3 tracks or more, some
    seen alone). Nor is one that clings to a player (:func:`_clinging`, ``cling_share`` and
    ``cling_volume``; 0: off; it needs 2 tracks, whatever ``fraction``). It is dropped; in
    the frames where it shared a component, the tracks left sharing it with no one else
    have that component alone (their k-means part's position is kept, the merge flag
    cleared).
    """
    if len(tracks) < 2:
        return tracks
    own = np.array([_alone_volume(tr) for tr in tracks])
    kept = tracks
    # the size rule needs a typical player: 3 tracks or more, some seen alone
    if fraction > 0 and len(tracks) >= 3 and np.isfinite(own).any():
        ref = np.nanmedian(own)
        small = np.array([np.isfinite(v) and v < fraction * ref for v in own], bool)
        kept = [tr for tr, v in zip(tracks, small) if not v]
        own = own[~small]
    # the cling rule compares a track with the one it clings to: it holds for two tracks too
    kept = [tr for tr, c in zip(kept, _clinging(kept, own, cling_share, cling_volume)) if not c]
    if len(kept) == len(tracks):
        return kept
    users = _component_users(kept)
    for (t, _lab), ks in users.items():
        if len(ks) == 1:
            lab, c, _v, cc, cv, _m = kept[ks[0]].obs[t]
            kept[ks[0]].obs[t] = (lab, c, cv, cc, cv, False)
    return kept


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
                                 w_volume=0.5, min_observed=min(p.min_observed, 3), fragment_fraction=0.0,
                                 birth_volume_fraction=0.0)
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


