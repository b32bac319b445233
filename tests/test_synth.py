"""The synthetic match: scene motion and truth, the camera rig, the degradation."""

import numpy as np
import pytest

from workbench.synth.noise import (
    NoiseParams,
    apply_framing_errors,
    degrade_calibration,
    degrade_matte,
    reprojection_rms,
    unusable_windows,
)
from workbench.synth.rig import RigParams, broadcast_rig, views_per_actor
from workbench.synth.scene import ACTIONS, IN_LIBRARY_ACTIONS, SceneParams, synthesize_scene


@pytest.fixture(scope="module")
def scene():
    return synthesize_scene(SceneParams(n_players=12, n_frames=150, seed=3))


@pytest.fixture(scope="module")
def rig(scene):
    return broadcast_rig(scene, RigParams(n_cameras=12, image_size=(960, 540)))


def test_same_seed_same_scene(scene):
    again = synthesize_scene(SceneParams(n_players=12, n_frames=150, seed=3))
    assert np.array_equal(again.truth.joints, scene.truth.joints)
    other = synthesize_scene(SceneParams(n_players=12, n_frames=150, seed=4))
    assert not np.allclose(other.truth.root, scene.truth.root)


def test_truth_shapes_and_actors(scene):
    tr = scene.truth
    T, A = 150, 13
    assert tr.joints.shape == (T, A, 15, 3) and tr.rotations.shape == (T, A, 15, 4)
    for name in ("action", "clip", "phase", "mirrored", "in_library", "facing", "heading", "speed", "blend"):
        assert getattr(tr, name).shape == (T, A), name
    assert tr.ball.shape == (T, 3)
    roles = [a.role for a in scene.actors]
    assert roles.count("player") == 12 and roles == ["player"] * 12 + ["referee"]
    assert {a.team for a in scene.actors} == {0, 1, -1}
    # bodies differ from the library body and from each other
    legs = [a.body.legs for a in scene.actors]
    assert np.std(legs) > 0.01 and all(1.0 <= a.body.girth <= 1.3 for a in scene.actors)


def test_motion_fits_the_action(scene):
    tr = scene.truth
    steady = tr.blend == 0
    for name, lo, hi in (("stand", 0.0, 0.05), ("walk", 0.7, 1.3), ("jog", 1.5, 2.5), ("run", 2.6, 4.3)):
        m = steady & (tr.action == ACTIONS.index(name))
        if m.any():
            assert lo <= tr.speed[m].mean() <= hi, name
    # root speed stays human (no teleports), feet near the ground, bodies upright
    v = np.linalg.norm(np.diff(tr.root[:, :, :2], axis=0), axis=-1) * 25.0
    assert v.max() < 6.0
    assert tr.joints[..., 2].min() > -0.02
    assert (tr.joints[:, :, 4, 2] > tr.root[:, :, 2]).all()  # neck above root


def test_facing_follows_the_motion(scene):
    tr = scene.truth
    walk = (tr.action == ACTIONS.index("run")) & (tr.blend == 0)
    d = np.angle(np.exp(1j * (tr.facing - tr.heading)))
    assert np.abs(d[walk]).max() < 1e-6
    back = tr.action == ACTIONS.index("walk_backward")
    if back.any():
        assert np.allclose(np.abs(d[back & (tr.blend == 0)]), np.pi, atol=1e-6)


def test_out_of_library_players_marked():
    sc = synthesize_scene(SceneParams(n_players=12, n_frames=150, seed=0, out_of_library=0.5))
    tr = sc.truth
    ool = ~tr.in_library
    assert ool.any()
    assert set(np.unique(tr.action[ool])) <= {ACTIONS.index(a) for a in ("kick", "walk_backward", "walk_sideways")}
    assert set(np.unique(tr.action[tr.in_library])) <= {ACTIONS.index(a) for a in IN_LIBRARY_ACTIONS}
    assert not ool[:, -1].any()  # the referee stays in the library
    none = synthesize_scene(SceneParams(n_players=6, n_frames=60, out_of_library=0.0))
    assert none.truth.in_library[:, :6].all()


def test_close_passes_bring_players_shoulder_to_shoulder(scene):
    r = scene.truth.root[:, :, :2]
    d01 = np.linalg.norm(r[:, 0] - r[:, 1], axis=1)
    assert d01.min() < 0.7
    # nobody walks through anybody
    A = r.shape[1]
    d = np.linalg.norm(r[:, :, None] - r[:, None], axis=-1) + np.eye(A) * 99
    assert d.min() > 0.3


def test_rig_layout(scene, rig):
    assert [c.kind for c in rig] == ["static"] * 6 + ["operator"] * 6
    for c in rig:
        pos = np.asarray(c.meta["position"])
        assert 10 <= pos[2] <= 25
        back = max(abs(pos[1]) - 34.0, abs(pos[0]) - 52.5)
        assert 30 <= back <= 60
        c.validate()
    static, op = rig[0], rig[6]
    assert np.allclose(static.R, static.R[0]) and np.allclose(static.K, static.K[0])
    assert not np.allclose(op.R, op.R[0]) and np.ptp(op.K[:, 0, 0]) > 10  # pans and zooms
    v = views_per_actor(rig, scene.truth.root)
    assert v.min() >= 3


@pytest.mark.slow
def test_degraded_calibration_rms_in_range(scene, rig):
    deg, rms = degrade_calibration(rig, scene.truth.joints, NoiseParams(calib_rms_px=(1.0, 2.0)))
    assert rms.shape == (12,) and np.all((rms > 0.9) & (rms < 2.1))
    # measured independently, on other points (the feet and heads)
    t = 40
    r = reprojection_rms(rig[3].at(t), deg[3].at(t), scene.truth.joints[t].reshape(-1, 3))
    assert 0.5 < r < 3.0
    _, rms3 = degrade_calibration(rig, scene.truth.joints, NoiseParams(calib_rms_px=(3.0, 3.0)))
    assert np.allclose(rms3, 3.0, atol=0.15)


def test_matte_degradation():
    m = np.zeros((200, 300), bool)
    m[50:150, 100:140] = True
    rng = np.random.default_rng(0)
    d = degrade_matte(m, rng, NoiseParams(clutter_per_image=0, shot_noise=0, holes_per_player=0))
    diff = m ^ d
    assert 0 < diff.sum() < 0.3 * m.sum()
    # the boundary moved by at most 2 px
    import cv2
    near = cv2.dilate(m.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool) & \
        ~cv2.erode(m.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    assert not (diff & ~near).any()
    noisy = degrade_matte(m, np.random.default_rng(1), NoiseParams(clutter_per_image=5, shot_noise=1e-3))
    assert (noisy & ~near & ~m).sum() > 0
    blurred = degrade_matte(m, np.random.default_rng(2), blur=(25.0, 0.0))
    assert blurred.sum() > 1.2 * m.sum()


def test_unusable_windows_and_framing(scene, rig):
    w = unusable_windows(np.random.default_rng(0), rig, 150, 25.0, NoiseParams(unusable_rate=1.0))
    assert len(w) == 12
    assert {x["kind"] for x in w} <= {"motion_blur", "wrong_framing"}
    bad = apply_framing_errors(rig, w)
    for x in w:
        if x["kind"] == "wrong_framing":
            t = x["start"]
            e = reprojection_rms(rig[x["camera"]].at(t), bad[x["camera"]].at(t), scene.truth.joints[t].reshape(-1, 3))
            assert e > 10.0
            break
