"""The motion library: loading, resampling, looping, mirroring, derived clips, scissors."""

import json
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from workbench.errors import DataError
from workbench.library.body import forward_kinematics
from workbench.library.bundle import data_path
from workbench.library.clips import catalog, load_clip
from workbench.library.mocap import (
    DEEPMIMIC_CLIPS,
    is_gait,
    library_scissors,
    load_deepmimic,
    mirror,
    resample,
    sample,
    scissor_poses,
)


@pytest.mark.parametrize("name", DEEPMIMIC_CLIPS)
def test_every_clip_loads_z_up_with_unit_quaternions(name):
    c = load_clip(name)
    assert c.n_frames > 20 and not c.derived
    assert np.allclose(np.linalg.norm(c.rotations, axis=-1), 1.0)
    raw = json.loads((data_path() / "data" / "motions" / f"humanoid3d_{name}.txt").read_text())
    frames = raw["Frames"]
    assert c.n_frames == len(frames) - (1 if raw["Loop"] == "wrap" else 0)
    # per-frame durations honoured
    assert np.allclose(np.diff(c.times), [f[0] for f in frames[:c.n_frames - 1]])
    # Z up: the file's root height (its y) is our z
    assert c.root_position[0, 2] == pytest.approx(frames[0][2])


def test_walk_is_upright_and_travels_along_x():
    c = load_clip("walk")
    p = c.joint_positions()
    neck, ankle = c.skeleton.index("neck"), c.skeleton.index("right_ankle")
    assert (p[:, neck, 2] > p[:, 0, 2] + 0.3).all() and (p[:, ankle, 2] < p[:, 0, 2] - 0.5).all()
    assert c.cycle_displacement == pytest.approx([1.23859, 0, 0], abs=1e-6)
    assert c.period == pytest.approx(38 / 30, abs=1e-3)


def test_roll_honours_its_odd_duration():
    c = load_clip("roll")
    d = np.diff(c.times)
    assert d.max() - d.min() > 0.01


@pytest.mark.parametrize("rate", [25.0, 30.0, 50.0])
def test_resample_rates_and_one_cycle(rate):
    walk = load_clip("walk")
    one = resample(walk, rate)
    assert one.loop == "wrap" and one.n_frames == round(walk.period * rate)
    assert one.rate_hz == pytest.approx(rate)
    assert np.allclose(np.linalg.norm(one.rotations, axis=-1), 1.0)


def test_loop_is_seamless_for_any_duration():
    walk = load_clip("walk")
    seq = resample(walk, 25.0, duration=10.0)
    assert seq.n_frames == 251 and seq.loop == "none"
    step = np.diff(seq.root_position[:, 0])
    # root carried on across cycles: steady forward progress, no stall or jump back
    assert step.min() > 0.3 * step.mean() and step.max() < 2.0 * step.mean()
    assert seq.root_position[-1, 0] - seq.root_position[0, 0] == pytest.approx(10.0 * 1.23859 / walk.period, rel=0.02)
    # joint motion across the wrap is no larger than within the cycle
    q = seq.rotations
    ang = np.array([(Rotation.from_quat(q[i]).inv() * Rotation.from_quat(q[i + 1])).magnitude().max()
                    for i in range(len(q) - 1)])
    i_wrap = int(round(walk.period * 25))
    assert ang[i_wrap - 1:i_wrap + 1].max() <= ang.max() + 1e-9
    # the pose repeats each cycle, one cycle further on
    pos, rot = sample(walk, np.array([0.3, 0.3 + 2 * walk.period]))
    fr = forward_kinematics(walk.skeleton, pos, rot).positions
    assert np.allclose(fr[1] - 2 * walk.cycle_displacement, fr[0], atol=1e-9)


def test_time_warp():
    run = load_clip("run")
    fast = resample(run, 25.0, duration=2.0, speed=1.15)
    slow = resample(run, 25.0, duration=2.0, speed=0.85)
    df = fast.root_position[-1, 0] - fast.root_position[0, 0]
    ds = slow.root_position[-1, 0] - slow.root_position[0, 0]
    assert df / ds == pytest.approx(1.15 / 0.85, rel=0.02)


def test_mirror_reflects_and_swaps_sides():
    kick = load_clip("kick")
    m = mirror(kick)
    assert m.mirrored and m.label == "kick~m"
    sk = kick.skeleton
    p, pm = kick.joint_positions(), m.joint_positions()
    perm = sk.mirror_permutation()
    refl = p[:, perm] * [1, -1, 1]
    assert np.allclose(pm, refl, atol=1e-9)
    mm = mirror(m)
    assert np.allclose(mm.joint_positions(), p, atol=1e-9) and not mm.mirrored


def test_scissor_frames_of_walk_and_run():
    walk = [(s.frame, s.side) for s in library_scissors(load_clip("walk"))]
    run = [(s.frame, s.side) for s in library_scissors(load_clip("run"))]
    assert walk == [(18, "left"), (37, "right")]  # MOCAP.md
    assert run == [(9, "left"), (21, "right")]
    mw = [(s.frame, s.side) for s in library_scissors(mirror(load_clip("walk")))]
    assert mw == [(18, "right"), (37, "left")]


def test_only_gaits_have_scissors():
    gaits = [n for n in DEEPMIMIC_CLIPS + ("stand", "jog") if is_gait(load_clip(n))]
    assert gaits == ["walk", "run", "jog"]
    assert all(not r["scissors"] for r in catalog() if r["name"] not in gaits)


def test_derived_clips_are_labelled_and_between_walk_and_run():
    stand, jog = load_clip("stand"), load_clip("jog")
    assert stand.derived and jog.derived
    assert "derived" in stand.source and "derived" in jog.source
    assert stand.mean_speed() < 0.05
    assert load_clip("walk").mean_speed() < jog.mean_speed() < load_clip("run").mean_speed()
    sides = [s.side for s in scissor_poses(jog)]
    assert sorted(sides) == ["left", "right"]
    # feet on the ground (soles near z = 0) and sway small
    p = stand.joint_positions()
    assert np.ptp(p[:, 0, 1]) < 0.03
    assert 0.0 < p[:, stand.skeleton.index("left_ankle"), 2].min() < 0.12


def test_catalog_fields():
    rows = catalog()
    assert len(rows) == 17
    for r in rows:
        assert {"name", "frames", "rate_hz", "loop", "derived", "scissors"} <= r.keys()


# --- bad input -------------------------------------------------------------------------


def _motion(tmp_path, text, name="humanoid3d_bad.txt"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_truncated_motion_file(tmp_path):
    good = (data_path() / "data" / "motions" / "humanoid3d_walk.txt").read_text()
    p = _motion(tmp_path, good[: len(good) // 2])
    with pytest.raises(DataError, match=r"humanoid3d_bad.txt: not valid JSON \(truncated\?\).*line"):
        load_deepmimic(p)


def test_non_json_motion_file(tmp_path):
    with pytest.raises(DataError, match="humanoid3d_bad.txt: not valid JSON"):
        load_deepmimic(_motion(tmp_path, "HIERARCHY\nROOT Hips"))


def test_wrong_frame_width(tmp_path):
    doc = {"Loop": "wrap", "Frames": [[0.03] + [0.0] * 43, [0.0] * 12]}
    with pytest.raises(DataError, match=r"Frames\[1\]: expected 44 numbers, got 12"):
        load_deepmimic(_motion(tmp_path, json.dumps(doc)))


def test_missing_frames_and_bad_values(tmp_path):
    with pytest.raises(DataError, match="field 'Frames' is missing"):
        load_deepmimic(_motion(tmp_path, json.dumps({"Loop": "wrap"})))
    row = [0.03] + [0.0] * 43
    row[5] = "x"
    with pytest.raises(DataError, match=r"Frames\[0\]: holds a value that is not a number"):
        load_deepmimic(_motion(tmp_path, json.dumps({"Loop": "none", "Frames": [row, row]})))
    with pytest.raises(DataError, match="field 'Loop'"):
        load_deepmimic(_motion(tmp_path, json.dumps({"Loop": "forever", "Frames": [row, row]})))


def test_missing_pybullet_data(monkeypatch):
    monkeypatch.setitem(sys.modules, "pybullet_data", None)
    with pytest.raises(DataError, match="pybullet_data: the motion library is not installed"):
        data_path()


def test_unknown_clip():
    with pytest.raises(KeyError, match="no clip 'moonwalk'"):
        load_clip("moonwalk")
