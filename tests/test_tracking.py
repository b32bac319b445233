"""Greedy tracking of hull components: identities, merges, bridging, corrections, JSON, scoring."""

import json

import numpy as np
import pytest

from workbench.reconstruct.hull import Hull
from workbench.reconstruct.mesh import BALL_RADIUS, Component, connected_components, hull_from_scene
from workbench.reconstruct.track_truth import evaluate_tracks, true_volume_centroids
from workbench.reconstruct.tracking import track_components
from workbench.reconstruct.tracks import (
    BRIDGED,
    CROWDED,
    HELD,
    MERGED,
    OBSERVED,
    Tracks,
    load_component_voxels,
    load_tracks,
    save_tracks,
)

V = 0.04
RATE = 25.0


def cylinder(x, y, r=0.25, h=1.8, voxel=V):
    """Voxels of a standing cylinder (a stand-in for a player's hull) centred at (x, y)."""
    n = int(np.ceil(r / voxel)) + 1
    i0, j0 = int(np.floor(x / voxel)), int(np.floor(y / voxel))
    ii, jj = np.meshgrid(np.arange(i0 - n, i0 + n + 1), np.arange(j0 - n, j0 + n + 1), indexing="ij")
    inside = ((ii + 0.5) * voxel - x) ** 2 + ((jj + 0.5) * voxel - y) ** 2 <= r * r
    cols = np.stack([ii[inside], jj[inside]], 1)
    k = np.arange(int(round(h / voxel)))
    return np.concatenate([np.column_stack([cols, np.full(len(cols), kk)]) for kk in k])


def sphere(c, r, voxel=V):
    c = np.asarray(c, float)
    lo, hi = np.floor((c - r) / voxel).astype(int), np.ceil((c + r) / voxel).astype(int)
    g = np.stack(np.meshgrid(*[np.arange(a, b) for a, b in zip(lo, hi)], indexing="ij"), -1).reshape(-1, 3)
    return g[(((g + 0.5) * voxel - c) ** 2).sum(1) <= r * r]


def unique_rows(idx):
    key = np.unique((idx[:, 0] + 5000) * 10 ** 8 + (idx[:, 1] + 5000) * 10 ** 4 + idx[:, 2])
    return np.stack([key // 10 ** 8 - 5000, key // 10 ** 4 % 10 ** 4 - 5000, key % 10 ** 4], 1)


def frames_of(positions, extra=None, voxel=V, **cc):
    """Components per frame of cylinders at positions (T, N, 2) (NaN: absent) plus extra voxels."""
    out = []
    for t, pos in enumerate(positions):
        parts = [cylinder(x, y, voxel=voxel) for x, y in pos if np.isfinite(x)]
        if extra is not None and extra(t) is not None:
            parts.append(extra(t))
        idx = unique_rows(np.concatenate(parts)) if parts else np.zeros((0, 3), int)
        out.append(connected_components(Hull(voxel, idx), frame=t, **cc))
    return out


def truth3(T=30):
    """Three players: two running in opposite directions 3 m apart, one walking diagonally."""
    t = np.arange(T) / RATE
    a = np.stack([-3 + 5 * t, np.zeros(T)], 1)
    b = np.stack([3 - 5 * t, np.full(T, 3.0)], 1)
    c = np.stack([6 + 1.2 * t, -4 + 1.2 * t], 1)
    return np.stack([a, b, c], 1)


def as_root(pos2, z=0.9):
    return np.concatenate([pos2, np.full(pos2.shape[:2] + (1,), z)], axis=2)


def nearest_actor(tracks, truth, p, t):
    return int(np.argmin(np.linalg.norm(truth[t] - tracks.centroid[t, p, :2], axis=1)))


def test_three_objects_keep_identities_and_clutter_makes_no_track():
    T = 30
    truth = truth3(T)
    rng = np.random.default_rng(0)

    def clutter(t):  # a few specks and a thin sliver each frame, at random places
        specks = [np.argwhere(np.ones((2, 2, 2), bool)) + rng.integers(-100, 100, 3) * [1, 1, 0]
                  for _ in range(4)]
        return np.concatenate(specks)

    frames = frames_of(truth, clutter)
    assert all(len(f) == 3 for f in frames)
    for method in ("greedy", "hungarian"):
        tr = track_components(frames, RATE, method=method)
        assert tr.n_tracks == 3 and tr.kinds == ["player"] * 3
        assert np.all(tr.flags == OBSERVED)
        for p in range(3):
            actors = {nearest_actor(tr, truth, p, t) for t in range(T)}
            assert len(actors) == 1
        err = np.linalg.norm(tr.centroid[:, :, :2][:, None] - truth[:, :, None], axis=-1).min(1)
        assert err.max() < 0.03
        ev = evaluate_tracks(tr, as_root(truth), centroid_offset=(0, 0, 0))
        assert ev["id_switches"] == 0 and ev["n_fragmented"] == 0 and ev["misses"] == 0
        assert ev["false_positives"] == 0 and ev["mota"] == 1.0
        assert ev["centroid_error_cm"]["observed"]["horizontal"]["max"] < 3.0
        assert ev["reference"].startswith("root")
        # true centroids on every other frame only: identity on all frames, error on those
        cen = as_root(truth, 0.95)
        cen[1::2] = np.nan
        ev2 = evaluate_tracks(tr, as_root(truth), truth_centroid=cen)
        assert ev2["misses"] == 0 and ev2["false_positives"] == 0 and ev2["id_switches"] == 0
        assert ev2["centroid_error_cm"]["all"]["3d"]["n"] == 3 * (T // 2)
        assert "15 of 30 frames" in ev2["reference"]


def crossing(T=30, gap=0.3, speed=2.5):
    """Two players running at each other along x, passing `gap` apart (centres)."""
    t = np.arange(T) / RATE
    a = np.stack([-1.2 + speed * t, np.full(T, -gap / 2)], 1)
    b = np.stack([1.2 - speed * t, np.full(T, gap / 2)], 1)
    return np.stack([a, b], 1)


def test_crossing_blobs_are_marked_merged_and_identities_restored():
    T = 30
    truth = crossing(T)
    frames = frames_of(truth)
    n = np.array([len(f) for f in frames])
    assert (n == 1).sum() >= 4 and n[0] == 2 and n[-1] == 2          # merged for a few frames
    tr = track_components(frames, RATE)
    assert tr.n_tracks == 2
    merged_frames = np.flatnonzero(n == 1)
    # every frame with one component: both tracks hold it, both marked merged
    for t in merged_frames:
        assert tr.label[t, 0] == tr.label[t, 1] == 0
        assert np.all(tr.flags[t] & MERGED)
        assert tr.partners(t, 0) == [1]
    assert not np.any(tr.flags[n == 2] & MERGED)
    # identities before and after the merge are the same people
    for p in range(2):
        assert nearest_actor(tr, truth, p, 0) == nearest_actor(tr, truth, p, T - 1)
    # the merged estimates keep the players apart, on the right sides
    for t in merged_frames:
        a = nearest_actor(tr, truth, 0, 0)
        assert np.linalg.norm(tr.centroid[t, 0, :2] - truth[t, a]) < 0.35
    ev = evaluate_tracks(tr, as_root(truth), frames=frames, merge_radius=0.05)
    assert ev["id_switches"] == 0
    assert ev["merges"]["truth_actor_frames"] >= 2 * len(merged_frames) - 2
    assert ev["merges"]["recall"] == 1.0
    assert ev["merges"]["false_marks"] == 0


def test_close_pass_of_true_bodies_keeps_identities_or_marks_the_merge():
    from workbench.synth.scene import SceneParams, synthesize_scene

    scene = synthesize_scene(SceneParams(n_players=2, n_frames=80, seed=1, close_passes=1, referee=False))
    window = range(40, 62)          # players 0 and 1 pass shoulder to shoulder at frame ~51
    frames = [connected_components(hull_from_scene(scene, t, voxel=0.02, dilate=0.04, ball=False,
                                                   clutter=3, rng=t), frame=k)
              for k, t in enumerate(window)]
    tr = track_components(frames, RATE)
    assert len(tr.players()) == 2
    root = scene.truth.root[40:62]
    cen = true_volume_centroids(scene, window, voxel=0.04)[40:62]
    ev = evaluate_tracks(tr, root, ["player", "player"], truth_centroid=cen, frames=frames)
    assert ev["reference"] == "true volume centroid"
    assert ev["unmatched_actors"] == [] and ev["n_fragmented"] == 0
    assert ev["id_switches"] == 0 and ev["track_switches"] == 0
    m = ev["merges"]
    assert m["truth_actor_frames"] >= 6, m          # this pass does merge the two hulls (5 frames)
    assert m["recall"] == 1.0 and m["false_marks"] == 0, m
    assert ev["centroid_error_cm"]["merged"]["horizontal"]["max"] < 15.0
    # the same identity at both ends of the window
    for p in tr.players():
        first = np.argmin(np.linalg.norm(cen[0, :, :2] - tr.centroid[0, p, :2], axis=1))
        last = np.argmin(np.linalg.norm(cen[-1, :, :2] - tr.centroid[-1, p, :2], axis=1))
        assert first == last
    assert ev["centroid_error_cm"]["observed"]["horizontal"]["median"] < 5.0


def test_players_who_meet_and_walk_on_together_do_not_swap():
    # two players converge head-on across y, walk side by side for 16 frames, then part
    T = 40
    t = np.arange(T) / RATE
    y = np.where(t < 0.4, 1.0 - 2 * t, np.where(t < 1.0, 0.2, 0.2 + 2.0 * (t - 1.0)))
    truth = np.stack([np.stack([-2 + 2 * t, y], 1), np.stack([-2 + 2 * t, -y], 1)], 1)
    frames = frames_of(truth)
    n = np.array([len(f) for f in frames])
    assert (n == 1).sum() >= 12
    tr = track_components(frames, RATE)
    assert tr.n_tracks == 2
    assert np.all(tr.merged[n == 1])
    for p in range(2):
        assert nearest_actor(tr, truth, p, 0) == nearest_actor(tr, truth, p, T - 1)
        # while merged, each track's part of the blob is on its own side
        a = nearest_actor(tr, truth, p, 0)
        assert np.all(np.sign(tr.centroid[n == 1, p, 1]) == np.sign(truth[n == 1, a, 1]))


def test_players_merged_from_the_start_are_crowded_then_split():
    T = 30
    t = np.arange(T) / RATE
    off = 0.2 + np.where(t > 0.6, 2 * (t - 0.6), 0)
    truth = np.stack([np.stack([np.zeros(T), off], 1), np.stack([np.zeros(T), -off], 1)], 1)
    frames = frames_of(truth)
    n = np.array([len(f) for f in frames])
    tr = track_components(frames, RATE)
    assert tr.n_tracks == 2
    # one track holds the double blob (no second track to share it: marked crowded), the
    # second is born when the blob splits and held before
    first = np.flatnonzero(n == 2)[0]
    crowded = (tr.flags & CROWDED) > 0
    assert crowded[:first].any(1).all() and not crowded[first:].any()
    late = [p for p in range(2) if tr.flags[0, p] & HELD]
    assert len(late) == 1 and np.all(tr.flags[:first, late[0]] == HELD)


def test_missing_detections_are_bridged_and_late_starts_held():
    T = 30
    truth = truth3(T).copy()
    truth_full = truth.copy()
    truth[10:14, 1] = np.nan          # player 1 not carved for four frames
    truth[:6, 2] = np.nan             # player 2 only appears at frame 6
    tr = track_components(frames_of(truth), RATE)
    assert tr.n_tracks == 3
    p1 = [p for p in range(3) if nearest_actor(tr, truth_full, p, 20) == 1][0]
    p2 = [p for p in range(3) if nearest_actor(tr, truth_full, p, 20) == 2][0]
    assert np.all(tr.label[10:14, p1] == -1)
    assert np.all(tr.flags[10:14, p1] == BRIDGED)
    assert np.all(tr.flags[:10, p1] == OBSERVED) and np.all(tr.flags[14:, p1] == OBSERVED)
    # linear motion: the interpolated centroids are on the path
    np.testing.assert_allclose(tr.centroid[10:14, p1, :2], truth_full[10:14, 1], atol=0.03)
    assert np.all(tr.flags[:6, p2] == HELD)
    np.testing.assert_allclose(tr.centroid[:6, p2], np.repeat(tr.centroid[6:7, p2], 6, 0))
    assert tr.bridged[:, p1].sum() == 4 and tr.observed[:, p2].sum() == T - 6
    ev = evaluate_tracks(tr, as_root(truth_full))
    assert ev["id_switches"] == 0 and ev["n_fragmented"] == 0
    assert ev["centroid_error_cm"]["bridged"]["horizontal"]["n"] == 10


def test_transient_phantoms_and_fragments_make_no_tracks():
    T = 30
    truth = truth3(T)

    def extra(t):
        parts = []
        if 5 <= t < 7:                              # a phantom person for two frames
            parts.append(cylinder(20.0, 0.0))
        if 12 <= t < 16:                            # another for four frames (< min_observed)
            parts.append(cylinder(-20.0, 5.0))
        # a fragment of player 0's hull 0.3 m beside it (a detached arm, 0.015 m^3)
        x, y = truth[t, 0]
        i, j = int(np.floor(x / V)), int(np.floor((y + 0.5) / V))
        parts.append(np.argwhere(np.ones((4, 4, 15), bool)) + [i, j, 20])
        return np.concatenate(parts)

    frames = frames_of(truth, extra)
    assert max(len(f) for f in frames) == 5
    tr = track_components(frames, RATE)
    assert tr.n_tracks == 3
    ev = evaluate_tracks(tr, as_root(truth))
    assert ev["id_switches"] == 0 and ev["unmatched_tracks"] == []


def test_ball_track():
    T = 30
    truth = truth3(T)
    t = np.arange(T) / RATE
    ball = np.stack([-10 + 15 * t, np.full(T, -6.0), np.full(T, BALL_RADIUS)], 1)
    frames = frames_of(truth, lambda k: sphere(ball[k], BALL_RADIUS + 0.03))
    assert all(sum(c.ball for c in f) == 1 for f in frames)
    tr = track_components(frames, RATE)
    assert tr.kinds == ["player"] * 3 + ["ball"]
    b = tr.balls()[0]
    assert tr.observed[:, b].all()
    assert np.abs(tr.centroid[:, b] - ball).max() < 0.03
    ev = evaluate_tracks(tr, as_root(truth), truth_ball=ball)
    assert ev["n_tracks"] == 3 and ev["ball"]["observed_fraction"] == 1.0
    assert ev["ball"]["error_observed_cm"]["max"] < 3.0
    assert len(track_components(frames, RATE, track_ball=False).balls()) == 0


@pytest.fixture(scope="module")
def crossed():
    truth = crossing(30)
    frames = frames_of(truth)
    return track_components(frames, RATE), frames


def test_swap_and_delete(crossed):
    tr, _ = crossed
    s = tr.swap(0, 1, 20)
    np.testing.assert_array_equal(s.label[:20], tr.label[:20])
    np.testing.assert_array_equal(s.centroid[20:, 0], tr.centroid[20:, 1])
    np.testing.assert_array_equal(s.centroid[20:, 1], tr.centroid[20:, 0])
    np.testing.assert_array_equal(s.ids, tr.ids)
    back = s.swap(0, 1, 20)
    np.testing.assert_array_equal(back.centroid, tr.centroid)
    np.testing.assert_array_equal(back.flags, tr.flags)
    d = tr.delete(0)
    assert d.n_tracks == 1 and d.ids.tolist() == [1]
    was = (tr.flags[:, 1] & MERGED) > 0
    np.testing.assert_array_equal(d.centroid[~was, 0], tr.centroid[~was, 1])
    # a component no longer shared is no longer a merge: the centroid becomes the component's
    assert not np.any(d.flags & MERGED)
    np.testing.assert_array_equal(d.centroid[was, 0], tr.component_centroid[was, 1])
    assert tr.n_tracks == 2 and np.any(tr.flags & MERGED)          # the original is untouched
    with pytest.raises(IndexError):
        tr.delete(5)


def test_split_and_merge(crossed):
    tr, _ = crossed
    s = tr.split(0, 22)
    assert s.n_tracks == 3 and s.ids.tolist() == [0, 1, 2]
    assert np.all(s.label[22:, 0] == -1) and np.all(s.flags[22:, 0] == HELD)
    assert np.all(s.label[:22, 2] == -1) and np.all(s.flags[:22, 2] == HELD)
    np.testing.assert_array_equal(s.label[22:, 2], tr.label[22:, 0])
    np.testing.assert_allclose(s.centroid[22:, 0], np.repeat(tr.centroid[21:22, 0], 8, 0))
    m = s.merge(0, 2)
    assert m.n_tracks == 2 and m.ids.tolist() == [0, 1]
    for name in ("label", "centroid", "volume", "flags"):
        np.testing.assert_array_equal(getattr(m, name), getattr(tr, name))
    # merging the two players into one: shared frames stop being merges, the centroid
    # becomes the component's
    one = tr.merge(0, 1)
    assert one.n_tracks == 1 and not np.any(one.flags & MERGED)
    obs = one.label[:, 0] >= 0
    np.testing.assert_allclose(one.centroid[obs, 0], one.component_centroid[obs, 0])
    with pytest.raises(ValueError):
        tr.split(0, 0)
    with pytest.raises(ValueError):
        tr.merge(1, 1)
    assert tr.index(1) == 1


def test_json_round_trip_and_session(crossed, tmp_path):
    from workbench.capture.camera import Camera, CameraSequence
    from workbench.session import create_session, open_session

    tr, frames = crossed
    doc = json.loads(json.dumps(tr.to_json()))
    back = Tracks.from_json(doc)
    for name in ("label", "flags", "ids"):
        np.testing.assert_array_equal(getattr(back, name), getattr(tr, name))
    for name in ("centroid", "volume", "component_centroid", "component_volume"):
        np.testing.assert_allclose(getattr(back, name), getattr(tr, name), atol=1e-5)
    assert back.kinds == tr.kinds and back.params == json.loads(json.dumps(tr.params))
    assert np.isnan(back.component_volume[tr.label < 0]).all()
    with pytest.raises(ValueError):
        Tracks.from_json({"schema": "other"})

    cams = [CameraSequence.from_cameras([Camera.look_at([0, -30, 10], [0, 0, 0], 500, (64, 48), name="c0")]
                                        * tr.n_frames)]
    s = create_session(tmp_path / "s", cams, rate_hz=RATE)
    save_tracks(s, tr, frames)
    s2 = open_session(s.path)
    got = load_tracks(s2)
    np.testing.assert_array_equal(got.label, tr.label)
    t = 15
    vox = load_component_voxels(s2, t, 1)
    lab = tr.label[t, 1]
    np.testing.assert_array_equal(vox, frames[t][lab].indices)
    c = Component.from_indices(vox, s2.json("tracks")["voxels"]["voxel"], frame=t, label=lab)
    assert c.n_voxels == frames[t][lab].n_voxels
    np.testing.assert_allclose(c.centroid, frames[t][lab].centroid)
    np.testing.assert_allclose(c.bbox, frames[t][lab].bbox)
    np.testing.assert_array_equal(c.runs, frames[t][lab].runs)
    assert c.mesh().is_watertight
    # a merged component is stored once
    index = s2.json("tracks")["voxels"]["index"]
    assert len(index) == len({(a, b) for a, b, _, _ in index})


def test_ghost_volume_beside_a_player_in_a_crowd_starts_no_track():
    """A faulty camera's ghost volume (a blob 0.1 m^3 about a metre from a player, the kind
    the fault-heavy 29-player scene leaves beside a dozen players) that later touches the
    player starts no track, so it never shares the player's component and takes its
    identity; with the birth volume rule off it becomes a track of its own."""
    T, rng = 40, np.random.default_rng(3)
    # a crowd of eight players 1.2 m apart, walking slowly to +x
    base = np.array([[1.2 * i, 1.2 * (i % 2)] for i in range(8)], float)
    truth = base[None] + np.arange(T)[:, None, None] / RATE * np.array([1.0, 0.0])
    truth = truth + rng.normal(0, 0.01, truth.shape)

    def extra(t):
        if t < 4:
            return None
        x, y = truth[t, 3]
        off = 0.95 if t < 24 else 0.5              # beside player 3, then touching it
        return sphere((x + 0.1, y - off, 1.0), 0.3)

    frames = frames_of(truth, extra)
    assert sum(len(f) == 9 for f in frames) >= 15       # the ghost stands alone for a while
    tr = track_components(frames, RATE)
    ev = evaluate_tracks(tr, as_root(truth))
    assert tr.n_tracks == 8 and ev["id_switches"] == 0 and ev["unmatched_tracks"] == []
    off = track_components(frames, RATE, birth_volume_fraction=0.0)
    assert off.n_tracks == 9                              # the ghost's own track



def _clinging_ghost_scene(n: int, follow: int):
    """``n`` players walking +x (0.35 m^3 each) and ghost volume (0.18 m^3) born at frame 4
    1.4 m beside player ``follow``, drifting onto it; (frames, truth)."""
    T, rng = 36, np.random.default_rng(3)
    base = np.array([[1.2 * i, 1.2 * (i % 2)] for i in range(n)], float)
    truth = base[None] + np.arange(T)[:, None, None] / RATE * np.array([1.0, 0.0])
    truth = truth + rng.normal(0, 0.01, truth.shape)

    def ghost(t):
        if t < 4:
            return None
        x, y = truth[t, follow]
        return sphere((x, y - max(1.4 - 0.1 * (t - 4), 0.35), 1.0), 0.35)   # drifting onto the player

    return frames_of(truth, ghost), truth


def test_ghost_volume_that_drifts_onto_a_player_and_clings_leaves_no_track():
    """Ghost volume big enough to start a track (0.18 m^3 beside 0.35 m^3 players, as a
    blurred camera left out leaves on the fault-heavy scene) born 1.4 m from a player
    drifts onto it and then shares its component: with the cling rule the ghost's track
    is dropped and the player has its component alone; without it the ghost keeps a
    track that shares the player's component in most frames (on the fault-heavy scene,
    18 identity switches). The rule holds with one player only, and with the size rule
    off (``birth_volume_fraction`` 0), which once turned it off as well."""
    frames, truth = _clinging_ghost_scene(6, 2)
    T = len(frames)
    vols = [c.volume for c in frames[6]]
    assert len(vols) == 7 and 0.45 < min(vols) / np.median(vols) < 0.75   # about half a player
    for n, follow, kw in [(6, 2, {}), (1, 0, {}), (6, 2, {"birth_volume_fraction": 0.0})]:
        fr, tru = (frames, truth) if n == 6 else _clinging_ghost_scene(n, follow)
        tr = track_components(fr, RATE, **kw)
        ev = evaluate_tracks(tr, as_root(tru))
        assert tr.n_tracks == n and ev["id_switches"] == 0 and ev["unmatched_tracks"] == [], (n, kw)
        assert not (tr.flags & MERGED).any(), (n, kw)
    off = track_components(frames, RATE, cling_fraction=0.0)
    ghost_track = [p for p in range(off.n_tracks) if p not in evaluate_tracks(off, as_root(truth))["identity"]]
    assert off.n_tracks == 7 and len(ghost_track) == 1                     # the birth rule let it through
    assert (off.flags[:, ghost_track[0]] & MERGED > 0).sum() >= 0.5 * T


def test_a_track_takes_no_piece_under_a_quarter_of_its_volume():
    """min_match_fraction: a piece split off beside a player (0.04 m^3 against a 0.35 m^3
    player) while the player's body touches another's is not the player alone. With the
    rule, the player's track shares the merged component and both identities hold; with it
    off, the track takes the piece, the body it left starts a third track and the identities
    switch (measured: 3 tracks, 1 switch)."""
    T = 40
    A = np.column_stack([-2.0 + 4.0 * np.arange(T) / T, np.zeros(T)])     # walking +x
    B = np.column_stack([2.0 - 4.0 * np.arange(T) / T, np.full(T, 0.45)])  # walking -x, brushing past A
    truth = np.stack([A, B], 1)

    def piece(t):
        return sphere((truth[t, 0, 0], -0.5, 1.0), 0.22) if 12 <= t < 28 else None

    frames = frames_of(truth, piece)
    assert sum(len(f) == 3 for f in frames) >= 10 and min(len(f) for f in frames) == 2  # a piece; a merge
    small = max(c.volume for f in frames for c in f if c.volume < 0.1)
    typical = np.median([c.volume for f in frames[:10] for c in f])
    assert small < 0.25 * typical

    tr = track_components(frames, RATE)
    ev = evaluate_tracks(tr, as_root(truth))
    assert tr.n_tracks == 2 and ev["id_switches"] == 0
    observed = (tr.flags & OBSERVED).astype(bool) & ~(tr.flags & MERGED).astype(bool)
    assert (tr.volume[observed] >= 0.25 * typical).all()       # never paired with the piece

    off = track_components(frames, RATE, min_match_fraction=0.0)
    ev_off = evaluate_tracks(off, as_root(truth))
    took = (off.flags & OBSERVED).astype(bool) & (off.volume < 0.25 * typical)
    assert took.any()                                          # a track took the piece
    assert off.n_tracks == 3 and ev_off["id_switches"] >= 1
