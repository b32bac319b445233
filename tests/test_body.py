"""The body model: FK against pybullet itself, occupancy, voxels, mesh, variation."""

import numpy as np
import pytest

from workbench.errors import DataError
from workbench.library.body import (
    BodyVariation,
    body_mesh,
    body_occupancy,
    body_volume,
    forward_kinematics,
    humanoid_skeleton,
    parse_urdf,
    rest_rotations,
    voxelize_body,
)
from workbench.library.bundle import data_path
from workbench.library.clips import load_clip


def test_urdf_parsed_with_scale_and_nul():
    sk = humanoid_skeleton()
    assert sk.n_links == 15 and sk.names[0] == "root"
    assert sk.offsets[sk.index("chest")] == pytest.approx([0, 0.944604 * 0.25, 0])
    kinds = sorted({s.kind for s in sk.shapes})
    assert kinds == ["box", "capsule", "sphere"]
    raw = (data_path() / "humanoid" / "humanoid.urdf").read_bytes()
    assert b"\x00" in raw  # the stray NUL the parser strips


def test_rest_pose_height():
    sk = humanoid_skeleton()
    fr = forward_kinematics(sk, np.zeros((1, 3)), rest_rotations(sk, 1))
    # rest pose in the URDF's own frame: Y up; the head sphere top is ~0.74 m above the root
    head = [s for s in sk.shapes if s.link == sk.index("neck")][0]
    top = fr.positions[0, sk.index("neck"), 1] + head.centre[1] + head.radius
    sole = fr.positions[0, sk.index("right_ankle"), 1] - 0.0225 - 0.0275
    assert top - sole == pytest.approx(1.62, abs=0.02)


@pytest.mark.parametrize("name", ["walk", "run", "kick"])
def test_fk_matches_pybullet(name):
    pb = pytest.importorskip("pybullet")
    clip = load_clip(name)
    sk = clip.skeleton
    ours = clip.link_frames().positions
    cid = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(str(data_path() / "humanoid" / "humanoid.urdf"), globalScaling=0.25,
                           physicsClientId=cid)
        joints = {}
        for j in range(pb.getNumJoints(body, physicsClientId=cid)):
            info = pb.getJointInfo(body, j, physicsClientId=cid)
            joints[info[12].decode()] = (j, info[2])
        worst = 0.0
        for t in range(clip.n_frames):
            pb.resetBasePositionAndOrientation(body, clip.root_position[t].tolist(),
                                               clip.rotations[t, 0].tolist(), physicsClientId=cid)
            for link, (j, jtype) in joints.items():
                if link == "root" or jtype == pb.JOINT_FIXED:
                    continue
                q = clip.rotations[t, sk.index(link)]
                if jtype == pb.JOINT_SPHERICAL:
                    pb.resetJointStateMultiDof(body, j, q.tolist(), physicsClientId=cid)
                else:  # revolute about +Z: the angle of the z-rotation quaternion
                    angle = 2 * np.arctan2(q[2], q[3])
                    pb.resetJointState(body, j, float(angle), physicsClientId=cid)
            for link, (j, _) in joints.items():
                st = pb.getLinkState(body, j, computeForwardKinematics=True, physicsClientId=cid)
                worst = max(worst, np.abs(np.array(st[4]) - ours[t, sk.index(link)]).max())
    finally:
        pb.disconnect(cid)
    assert worst < 1e-5


def test_occupancy_and_voxels_agree_on_volume():
    clip = load_clip("walk")
    sk, fr = clip.skeleton, clip.link_frames()
    v = body_volume(sk, fr, 0, voxel=0.005)
    assert v == pytest.approx(0.0334, rel=0.02)  # about 33 L (MOCAP.md)
    vg = voxelize_body(sk, fr, 0.02, 0)
    assert vg.volume() == pytest.approx(v, rel=0.05)
    pts = vg.points()
    assert body_occupancy(sk, fr, pts, 0).all()
    # the root is inside, a point 1 m in front of it is not
    root = fr.positions[0, 0]
    assert body_occupancy(sk, fr, np.array([root + [0, 0, 0.05], root + [1.0, 0, 0]]), 0).tolist() == [True, False]


def test_mesh_is_watertight_and_encloses_the_volume():
    clip = load_clip("run")
    sk, fr = clip.skeleton, clip.link_frames()
    m = body_mesh(sk, fr, 3, resolution=0.01)
    assert m.is_watertight
    assert m.volume == pytest.approx(body_volume(sk, fr, 3, voxel=0.005), rel=0.03)


def test_body_variation_changes_size():
    base = humanoid_skeleton()
    big = base.varied(BodyVariation(legs=1.1, arms=1.1, torso=1.1, girth=1.3))
    clip = load_clip("stand")
    v0 = body_volume(base, clip.link_frames(), 0, voxel=0.01)
    v1 = body_volume(big, clip.with_skeleton(big).link_frames(), 0, voxel=0.01)
    assert v1 > 1.4 * v0
    h0 = np.ptp(clip.joint_positions()[0, :, 2])
    h1 = np.ptp(clip.with_skeleton(big).joint_positions()[0, :, 2])
    assert h1 == pytest.approx(1.1 * h0, rel=0.02)
    rv = BodyVariation.random(np.random.default_rng(1))
    assert 0.9 <= rv.legs <= 1.1 and 1.0 <= rv.girth <= 1.3


def test_bad_urdf_names_file(tmp_path):
    p = tmp_path / "bad.urdf"
    p.write_text("<robot><link name='a'><collision><geometry><sphere/></geometry></collision></link></robot>")
    with pytest.raises(DataError, match="bad.urdf.*sphere is missing"):
        parse_urdf(p)
    p.write_text("<robot><link name='a'>")
    with pytest.raises(DataError, match="bad.urdf: not valid URDF XML"):
        parse_urdf(p)
