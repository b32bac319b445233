"""The automatic judge and Table 1 (workbench/evaluate)."""

import numpy as np
import pytest

from workbench.evaluate.judge import (
    JudgeParams,
    _label,
    action_steps,
    associate,
    exact_margin,
    pose_errors,
    scissor_events,
    sync_errors,
)
from workbench.evaluate.table import format_table_one, table_one
from workbench.library.build import LibraryParams, build_library
from workbench.library.poses import library_poses

PARAMS = LibraryParams(clips=("stand", "walk", "run"))


@pytest.fixture(scope="module")
def lib():
    return build_library(PARAMS), library_poses(PARAMS)


def _placed(poses, s, yaw, shift):
    """Library state s's common joints turned by yaw about its root and moved: a 'truth' pose."""
    c, si = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -si, 0], [si, c, 0], [0, 0, 1]])
    root = poses.root[s]
    return (poses.common[s] - root) @ Rz.T + root + shift


def _state_action(library):
    return np.array([lab.removesuffix("~m") for lab in library.clip_labels])[library.state_clip]


def test_pose_error_is_zero_for_the_same_pose_anywhere_and_facing_anywhere(lib):
    library, poses = lib
    s = library.clip_start[library.clip_labels.index("walk")] + 7
    e, em = pose_errors(_placed(poses, s, 1.3, np.array([12.0, -4.0, 0.0])), poses)
    assert e[s] < 1e-6
    assert np.argmin(e) == s
    # the mirrored clip's same frame is the mirror pose
    sm = library.clip_start[library.clip_labels.index("walk~m")] + 7
    assert em[sm] < 1e-6
    assert e[sm] > 5.0  # a walk mirrored is a different pose (the other foot forward)


def test_labels_exact_mirror_near_miss(lib):
    library, poses = lib
    p = JudgeParams()
    act = _state_action(library)
    w0 = library.clip_start[library.clip_labels.index("walk")]
    wm = library.clip_start[library.clip_labels.index("walk~m")]
    n = library.clip_start[library.clip_labels.index("walk") + 1] - w0
    s = w0 + 5
    e, em = pose_errors(_placed(poses, s, -0.4, np.zeros(3)), poses)
    steps = action_steps(poses, act)
    assert 1.0 < steps["walk"] < steps["run"] and steps["stand"] < 0.5
    assert exact_margin("stand", steps, p) == p.exact_floor_cm
    assert _label(s, e, em, "walk", True, act, p, steps)[0] == "exact"
    assert _label(s + 1, e, em, "walk", True, act, p, steps)[0] == "exact"   # one frame off
    assert _label(wm + 5, e, em, "walk", True, act, p, steps)[0] == "mirror"
    quarter = w0 + (5 + n // 4) % n   # a quarter cycle off: right action, wrong pose
    lab, best = _label(quarter, e, em, "walk", True, act, p, steps)
    assert lab == "near" and e[quarter] > best + exact_margin("walk", steps, p)
    r0 = library.clip_start[library.clip_labels.index("run")]
    assert _label(r0 + 3, e, em, "walk", True, act, p)[0] == "miss"
    # out of library: walking sideways can be near (walking poses), a kick cannot
    assert _label(s, e, em, "walk_sideways", False, act, p)[0] == "near"
    assert _label(s, e, em, "kick", False, act, p)[0] == "miss"
    assert _label(r0 + 3, e, em, "walk_sideways", False, act, p)[0] == "miss"


def test_associate_gates_and_assigns_one_to_one():
    tracks = np.array([[0.0, 0.0], [5.0, 0.0], [np.nan, np.nan]])
    truth = np.array([[0.2, 0.1], [5.1, 0.3], [20.0, 0.0]])
    assert associate(tracks, truth, 0.75).tolist() == [0, 1, -1]
    # two players near one track: only the nearer gets it
    assert associate(tracks[:1], np.array([[0.3, 0], [0.1, 0]]), 0.75).tolist() == [-1, 0]


def test_scissor_events_find_crossings_with_wrap_and_reverse():
    n = 32
    scissors = {"walk": [(8, 1), (24, 2)]}
    frames = np.arange(40) % n      # one forward pass and a wrap
    ev = scissor_events(np.array(["walk"] * 40, object), frames.astype(float), scissors, {"walk": n})
    assert ev == [(8, 1), (24, 2)]
    frames = np.arange(44) % n      # the wrap: frame 8 again at t = 40
    ev = scissor_events(np.array(["walk"] * 44, object), frames.astype(float), scissors, {"walk": n})
    assert ev == [(8, 1), (24, 2), (40, 1)]
    # walking backwards crosses them the other way
    back = (20 - np.arange(20)) % n
    assert scissor_events(np.array(["walk"] * 20, object), back.astype(float), scissors, {"walk": n}) == [(12, 1)]
    # fractional frames: the event lands on the nearer frame
    fr = np.arange(20) * 0.9
    ev = scissor_events(np.array(["walk"] * 20, object), fr, scissors, {"walk": n})
    assert ev == [(9, 1)]  # 8.1 at t=9 is nearer 8 than 7.2 at t=8
    # no events across a change of clip
    clip = np.array(["walk"] * 10 + ["stand"] * 10, object)
    assert scissor_events(clip, np.arange(20.0), scissors, {"walk": n}) == [(8, 1)]


def test_sync_errors_same_side_and_cap():
    truth = [(10, 1), (26, 2), (60, 1)]
    path = [(11, 1), (30, 1), (25, 2)]
    assert sync_errors(truth, path, 12) == [1, 1, 12]


def test_table_one_counts_and_rates():
    rows = [{"label": "exact", "in_library": True, "pose_error_cm": 4.0},
            {"label": "near", "in_library": True, "pose_error_cm": 12.0},
            {"label": "mirror", "in_library": True, "pose_error_cm": 20.0},
            {"label": "miss", "in_library": True, "pose_error_cm": 30.0},
            {"label": "miss", "in_library": False, "pose_error_cm": None},
            {"label": "near", "in_library": False, "pose_error_cm": 9.0}]
    t = table_one({"every": 10, "methods": {"shape": rows}, "sync": {"shape": [0, 1, 5, 12]}})
    r = t["methods"]["shape"]
    assert (r["exact"], r["near"], r["mirror"], r["hits"], r["misses"]) == (1, 2, 1, 4, 2)
    assert r["hit_rate"] == pytest.approx(4 / 6, abs=1e-4)
    assert r["in_library_hit_rate"] == pytest.approx(3 / 4)
    assert r["pose_error_cm_median"] == pytest.approx(16.0)
    assert r["sync_error_frames_median"] == pytest.approx(3.0)
    assert r["sync_within_2"] == pytest.approx(0.5)
    text = format_table_one(t)
    assert "shape" in text and "exact" in text.splitlines()[0]
