"""The BVH loader: parsing, forward kinematics, Z up, End Sites, mirroring and errors.

Every BVH file here is written by the test itself (tmp_path): a two-leg skeleton with CMU
style names (``LHipJoint`` zero-length bones, ``LeftUpLeg``...), End Sites, ZXY rotation
order on most joints and XYZ on the knees.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from workbench.errors import DataError
from workbench.library.bvh import load_bvh, parse_bvh
from workbench.library.mocap import Y_UP_TO_Z_UP, mirror

# (name, parent, offset, channels) in file order; None channels = End Site
ROOT_6 = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
ROOT_6_MIXED = ("Zrotation", "Yrotation", "Xrotation", "Xposition", "Yposition", "Zposition")
ZXY = ("Zrotation", "Xrotation", "Yrotation")
XYZ = ("Xrotation", "Yrotation", "Zrotation")


def skeleton_nodes(root_channels=ROOT_6, lateral="x"):
    """The test skeleton: hips +-9 along the lateral axis ('x' or 'z'), legs down, a spine up."""
    def side(v):  # left/right offset of the hip, lateral along x or z
        return (v, -2.0, 1.0) if lateral == "x" else (1.0, -2.0, v)

    toe = (0.0, -40.0, 5.0) if lateral == "x" else (5.0, -40.0, 0.0)  # 5 units forward

    return [
        ("Hips", None, (0.0, 0.0, 0.0), root_channels),
        ("LHipJoint", "Hips", (0.0, 0.0, 0.0), ZXY),
        ("LeftUpLeg", "LHipJoint", side(9.0), ZXY),
        ("LeftLeg", "LeftUpLeg", (0.0, -40.0, 0.0), XYZ),
        ("LeftLeg_end", "LeftLeg", toe, None),
        ("RHipJoint", "Hips", (0.0, 0.0, 0.0), ZXY),
        ("RightUpLeg", "RHipJoint", side(-9.0), ZXY),
        ("RightLeg", "RightUpLeg", (0.0, -40.0, 0.0), XYZ),
        ("RightLeg_end", "RightLeg", toe, None),
        ("Spine", "Hips", (0.0, 20.0, 0.0), ZXY),
        ("Spine_end", "Spine", (0.0, 30.0, 0.0), None),
    ]


def motion_rows(nodes, n_frames, seed=0):
    """Random channel values (degrees within +-70, positions within +-50 file units)."""
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(n_frames):
        row = []
        for _, _, _, ch in nodes:
            for c in ch or ():
                row.append(float(rng.uniform(-50, 50)) if c.endswith("position") else float(rng.uniform(-70, 70)))
        rows.append(row)
    return rows


def bvh_text(nodes, rows, frame_time=0.04):
    """The BVH text of a node list (children follow their parent, as in the list)."""
    kids = {}
    for n in nodes:
        kids.setdefault(n[1], []).append(n)
    out = ["HIERARCHY"]

    def write(node, depth):
        name, parent, off, ch = node
        ind = "  " * depth
        if ch is None:
            out.append(f"{ind}End Site")
        else:
            out.append(f"{ind}{'ROOT' if parent is None else 'JOINT'} {name}")
        out.append(f"{ind}{{")
        out.append(f"{ind}  OFFSET {off[0]!r} {off[1]!r} {off[2]!r}")
        if ch is not None:
            out.append(f"{ind}  CHANNELS {len(ch)} {' '.join(ch)}")
        for k in kids.get(name, []):
            write(k, depth + 1)
        out.append(f"{ind}}}")

    write(kids[None][0], 0)
    out += ["MOTION", f"Frames: {len(rows)}", f"Frame Time: {frame_time!r}"]
    out += [" ".join(repr(v) for v in r) for r in rows]
    return "\n".join(out) + "\n"


@pytest.fixture
def walk_file(tmp_path):
    nodes = skeleton_nodes()
    rows = motion_rows(nodes, 5)
    p = tmp_path / "walk.bvh"
    p.write_text(bvh_text(nodes, rows))
    return p, nodes, rows


# ---------------------------------------------------------------------------------------
# Forward kinematics written out by hand


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


AXIS = {"X": rx, "Y": ry, "Z": rz}


def hand_fk(nodes, row, scale, up_matrix):
    """World positions (metres) of every node for one row, by explicit matrix products."""
    world_R, world_p = {}, {}
    col = 0
    for name, parent, off, ch in nodes:
        R = np.eye(3)
        pos = np.array(off, dtype=float)
        for c in ch or ():
            v = row[col]
            col += 1
            if c.endswith("rotation"):
                R = R @ AXIS[c[0]](math.radians(v))  # listed order, intrinsic
            else:
                pos["XYZ".index(c[0])] = v
        if parent is None:
            world_R[name] = up_matrix @ R
            world_p[name] = up_matrix @ (pos * scale)
        else:
            world_R[name] = world_R[parent] @ R
            world_p[name] = world_p[parent] + world_R[parent] @ (pos * scale)
    return world_p


RENAMED = {"LHipJoint": "LeftHipJoint", "RHipJoint": "RightHipJoint"}


@pytest.mark.parametrize("root_channels", [ROOT_6, ROOT_6_MIXED])
@pytest.mark.parametrize("up", ["y", "z"])
def test_fk_matches_hand_written_products(tmp_path, root_channels, up):
    nodes = skeleton_nodes(root_channels)
    rows = motion_rows(nodes, 4, seed=3)
    p = tmp_path / "fk.bvh"
    p.write_text(bvh_text(nodes, rows))
    clip = load_bvh(p, scale=0.01, up=up)
    pos = clip.link_frames().positions
    assert pos.shape == (4, len(nodes), 3)
    C = Y_UP_TO_Z_UP if up == "y" else np.eye(3)
    for t in (0, 2, 3):
        want = hand_fk(nodes, rows[t], 0.01, C)
        for j, (name, *_rest) in enumerate(nodes):
            assert clip.skeleton.names[j] == RENAMED.get(name, name)
            np.testing.assert_allclose(pos[t, j], want[name], rtol=0, atol=1e-9, err_msg=f"{name} frame {t}")


def test_clip_fields(walk_file):
    p, nodes, rows = walk_file
    clip = load_bvh(p, scale=0.01, name="w")
    sk = clip.skeleton
    assert clip.name == "w" and sk.name == "w" and clip.source == str(p) and clip.loop == "none"
    np.testing.assert_allclose(clip.times, np.arange(5) * 0.04)
    assert clip.rotations.shape == (5, len(nodes), 4)
    np.testing.assert_allclose(np.linalg.norm(clip.rotations, axis=-1), 1.0, atol=1e-12)
    assert sk.joint_types[0] == "root"
    assert sk.parents[0] == -1 and np.all(sk.parents[1:] < np.arange(1, sk.n_links))
    np.testing.assert_allclose(sk.offsets[sk.index("LeftLeg")], [0.0, -0.40, 0.0])
    # the root's position in the world: file (x, y, z) -> (x, -z, y), metres
    x, y, z = rows[1][:3]
    np.testing.assert_allclose(clip.root_position[1], [x * 0.01, -z * 0.01, y * 0.01], atol=1e-12)
    # parse_bvh keeps the file's names, units and values
    data = parse_bvh(p)
    assert data.names[1] == "LHipJoint" and data.frame_time == 0.04
    assert data.motion.shape == (5, 27) and data.n_channels == 27
    assert data.motion[2, 5] == rows[2][5]
    assert data.channels[3] == XYZ and data.rotation_order(3) == "XYZ"


def test_end_sites_are_fixed_links(walk_file):
    p, *_ = walk_file
    clip = load_bvh(p, scale=0.01)
    sk = clip.skeleton
    for n in ("LeftLeg_end", "RightLeg_end", "Spine_end"):
        j = sk.index(n)
        assert sk.joint_types[j] == "fixed"
        np.testing.assert_allclose(clip.rotations[:, j], np.tile([0, 0, 0, 1.0], (5, 1)))
    assert sk.joint_types[sk.index("LeftLeg")] == "spherical"
    assert parse_bvh(p).is_end_site.sum() == 3


def test_end_site_names_are_unique(tmp_path):
    text = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Hips_end
  {
    OFFSET 0 1 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 1 0
    }
  }
  End Site
  {
    OFFSET 1 0 0
  }
  End Site
  {
    OFFSET -1 0 0
  }
  JOINT Hips_end_3
  {
    OFFSET 0 0 1
    CHANNELS 3 Zrotation Xrotation Yrotation
  }
}
MOTION
Frames: 1
Frame Time: 0.01
0 0 0 0 0 0 0 0 0 0 0 0
"""
    p = tmp_path / "ends.bvh"
    p.write_text(text)
    names = load_bvh(p).skeleton.names
    assert names == ("Hips", "Hips_end", "Hips_end_end", "Hips_end_2", "Hips_end_4", "Hips_end_3")


def test_y_up_becomes_z_up(tmp_path):
    nodes = skeleton_nodes()
    rows = [[0.0] * 27 for _ in range(2)]  # the rest pose at the file's origin
    rows[1][:3] = [3.0, 90.0, -7.0]
    p = tmp_path / "rest.bvh"
    p.write_text(bvh_text(nodes, rows))
    clip = load_bvh(p, scale=0.01)
    sk = clip.skeleton
    pos = clip.link_frames().positions
    for t in range(2):
        root = pos[t, 0]
        # the spine's end is 0.5 m above the root in the file (+Y): above it in world z
        np.testing.assert_allclose(pos[t, sk.index("Spine_end")] - root, [0.0, 0.0, 0.5], atol=1e-12)
        assert pos[t, sk.index("LeftLeg_end")][2] < root[2] - 0.7
    np.testing.assert_allclose(clip.root_position[1], [0.03, 0.07, 0.90], atol=1e-12)  # height 0.9 m
    # up='z' leaves the file's frame alone: the spine's end lies along +Y
    zclip = load_bvh(p, scale=0.01, up="z")
    d = zclip.link_frames().positions[0, sk.index("Spine_end")] - zclip.root_position[0]
    np.testing.assert_allclose(d, [0.0, 0.5, 0.0], atol=1e-12)


def test_body_capsules(walk_file):
    p, *_ = walk_file
    sk = load_bvh(p, scale=0.01, radius=0.04).skeleton
    # one capsule per bone of non-zero length: LHipJoint and RHipJoint bones are zero length
    assert len(sk.shapes) == sk.n_links - 1 - 2
    for s in sk.shapes:
        assert s.kind == "capsule" and s.radius == 0.04
        np.testing.assert_allclose(s.rotation.T @ s.rotation, np.eye(3), atol=1e-12)
        assert np.linalg.det(s.rotation) == pytest.approx(1.0)
    knee = sk.index("LeftLeg")
    (shin,) = [s for s in sk.shapes if s.link == knee]
    bone = sk.offsets[sk.index("LeftLeg_end")]
    assert shin.length == pytest.approx(np.linalg.norm(bone))
    np.testing.assert_allclose(shin.centre, bone / 2)
    # the capsule's axis (shape Z) runs along the bone: its caps sit on the two joints
    np.testing.assert_allclose(shin.centre + shin.rotation[:, 2] * shin.length / 2, bone, atol=1e-12)


@pytest.mark.parametrize("lateral, axis", [("x", 0), ("z", 2)])
def test_mirror(tmp_path, lateral, axis):
    nodes = skeleton_nodes(lateral=lateral)
    rows = motion_rows(nodes, 3, seed=7)
    p = tmp_path / "m.bvh"
    p.write_text(bvh_text(nodes, rows))
    clip = load_bvh(p, scale=0.01)
    sk = clip.skeleton
    assert sk.lateral_axis == axis
    perm = sk.mirror_permutation()
    assert perm[sk.index("LeftUpLeg")] == sk.index("RightUpLeg")
    assert perm[sk.index("LeftHipJoint")] == sk.index("RightHipJoint")
    assert perm[sk.index("LeftLeg_end")] == sk.index("RightLeg_end")
    m = mirror(clip)
    assert m.mirrored
    S = np.diag([1.0, -1.0, 1.0])  # mirror() reflects world Y by default
    got = m.link_frames().positions
    want = clip.link_frames().positions[:, perm] @ S.T
    np.testing.assert_allclose(got, want, atol=1e-9)
    # the left hip's lateral offset in its parent's frame is the right one's reflected
    lo, ro = sk.offsets[sk.index("LeftUpLeg")], sk.offsets[sk.index("RightUpLeg")]
    assert lo[axis] == -ro[axis] != 0


def test_non_root_position_channels(tmp_path):
    nodes = skeleton_nodes()
    nodes[9] = ("Spine", "Hips", (0.0, 20.0, 0.0), ("Xposition", "Yposition", "Zposition") + ZXY)
    rows = motion_rows(nodes, 3, seed=1)
    spine_col = 6 + 6 * 3
    for r in rows:  # constant positions are accepted as the joint's offset
        r[spine_col:spine_col + 3] = [1.0, 22.0, -3.0]
    p = tmp_path / "pos.bvh"
    p.write_text(bvh_text(nodes, rows))
    clip = load_bvh(p, scale=0.01)
    np.testing.assert_allclose(clip.skeleton.offsets[9], [0.01, 0.22, -0.03])
    want = hand_fk(nodes, rows[2], 0.01, Y_UP_TO_Z_UP)
    np.testing.assert_allclose(clip.link_frames().positions[2, 10], want["Spine_end"], atol=1e-9)
    rows[1][spine_col + 1] = 25.0  # a translating joint is refused
    text = bvh_text(nodes, rows)
    p.write_text(text)
    n = line_of(text, "CHANNELS 6 Xposition", 1)
    with pytest.raises(DataError, match=rf"line {n}: joint 'Spine' translates \(Yposition varies by 3"):
        load_bvh(p)


# ---------------------------------------------------------------------------------------
# Malformed files


def line_of(text, needle, nth=0):
    """1-based number of the nth line containing needle."""
    hits = [k + 1 for k, ln in enumerate(text.splitlines()) if needle in ln]
    return hits[nth]


def replace_line(text, lineno, new):
    lines = text.splitlines()
    lines[lineno - 1] = new
    return "\n".join(lines) + "\n"


def delete_line(text, lineno):
    lines = text.splitlines()
    del lines[lineno - 1]
    return "\n".join(lines) + "\n"


def good_text():
    nodes = skeleton_nodes()
    return bvh_text(nodes, motion_rows(nodes, 5))


def raises(tmp_path, text, pattern):
    p = tmp_path / "bad.bvh"
    p.write_text(text)
    with pytest.raises(DataError) as ei:
        load_bvh(p)
    msg = str(ei.value)
    assert msg.startswith(str(p) + ": "), msg
    assert re.search(pattern, msg), msg
    return msg


def test_row_with_wrong_value_count(tmp_path):
    t = good_text()
    n = line_of(t, "Frame Time:") + 4  # frame 3
    row = t.splitlines()[n - 1].split()
    raises(tmp_path, replace_line(t, n, " ".join(row[:-1])),
           rf"line {n}: frame 3 has 26 values, expected 27 \(sum of CHANNELS\)$")


def test_channels_count_mismatch(tmp_path):
    t = good_text()
    n = line_of(t, "CHANNELS", 3)
    raises(tmp_path, replace_line(t, n, "CHANNELS 3 Xrotation Yrotation"),
           rf"line {n}: CHANNELS says 3 but lists 2 channel names")


def test_truncated_motion(tmp_path):
    t = good_text()
    lines = t.splitlines()[:-2]  # Frames: 5 but 3 rows
    raises(tmp_path, "\n".join(lines) + "\n",
           rf"line {len(lines)}: the file ends after 3 of the 5 frames that 'Frames:' "
           rf"\(line {line_of(t, 'Frames:')}\) announces \(truncated\?\)")


def test_truncated_mid_row(tmp_path):
    t = good_text()
    lines = t.splitlines()[:-2]
    lines[-1] = lines[-1][: len(lines[-1]) // 2].rstrip()
    k = len(lines[-1].split())
    raises(tmp_path, "\n".join(lines),
           rf"line {len(lines)}: frame 2 has {k} values, expected 27 .*truncated: 'Frames:' says 5")


def test_non_numeric_value(tmp_path):
    t = good_text()
    n = line_of(t, "Frame Time:") + 2  # frame 1
    row = t.splitlines()[n - 1].split()
    row[6] = "12.5x"
    raises(tmp_path, replace_line(t, n, " ".join(row)), rf"line {n}: frame 1, value 7 \('12.5x'\) is not a number")


def test_nan_value(tmp_path):
    t = good_text()
    n = line_of(t, "Frame Time:") + 5
    row = t.splitlines()[n - 1].split()
    row[0] = "nan"
    raises(tmp_path, replace_line(t, n, " ".join(row)), rf"line {n}: frame 4, value 1 is 'nan', not a finite number")


def test_unknown_keyword(tmp_path):
    t = good_text()
    n = line_of(t, "OFFSET", 2)
    raises(tmp_path, replace_line(t, n, "OFSET 9 -2 1"), rf"line {n}: unknown keyword 'OFSET' in joint 'LeftUpLeg'")


def test_missing_open_brace(tmp_path):
    t = good_text()
    n = line_of(t, "JOINT LeftLeg")
    raises(tmp_path, delete_line(t, n + 1),
           rf"line {n + 1}: expected '{{' after JOINT 'LeftLeg' \(line {n}\), found 'OFFSET'")


def test_missing_close_brace(tmp_path):
    t = good_text()
    n = line_of(t, "MOTION")
    raises(tmp_path, delete_line(t, n - 1),
           rf"line {n - 1}: joint 'Hips' \(line 2\) is missing its closing '}}' \(MOTION \(line {n - 1}\)\)")


def test_extra_close_brace(tmp_path):
    t = good_text()
    n = line_of(t, "MOTION")
    raises(tmp_path, t.replace("MOTION", "}\nMOTION"), rf"line {n}: unmatched '}}' after the ROOT block closed")


def test_missing_motion(tmp_path):
    t = good_text()
    head = t[: t.index("MOTION")]
    raises(tmp_path, head, rf"line {len(head.splitlines())}: no MOTION section after the HIERARCHY")


def test_other_header_errors(tmp_path):
    t = good_text()
    raises(tmp_path, t.replace("Frames: 5", "Frames: five"), r"line \d+: Frames: count 'five' is not an integer")
    raises(tmp_path, t.replace("Frame Time: 0.04", "Frame Time: 0"), r"Frame Time must be positive")
    raises(tmp_path, t.replace("HIERARCHY", "HIERARCHX"), r"line 1: expected HIERARCHY, found 'HIERARCHX'")
    raises(tmp_path, t.replace("Xrotation Yrotation Zrotation", "Xrotation Yrotation Wrotation", 1),
           r"line \d+: unknown channel 'Wrotation'")
    raises(tmp_path, t.replace("OFFSET 0.0 -40.0 0.0", "OFFSET 0.0 -40.0", 1),
           r"line \d+: OFFSET needs 3 numbers, got 2")
    raises(tmp_path, t.replace("JOINT RightLeg", "JOINT LeftLeg"),
           r"joint name 'LeftLeg' is used twice \(first at line")
    raises(tmp_path, t.replace("Frames: 5", "Frames: 4"), r"a row beyond the 4 frames")
    with pytest.raises(DataError, match="cannot read BVH file"):
        load_bvh(tmp_path / "missing.bvh")


# ---------------------------------------------------------------------------------------
# Cross-check against bvhio (test-only dependency)


@pytest.mark.parametrize("root_channels", [ROOT_6, ROOT_6_MIXED])
def test_agrees_with_bvhio(tmp_path, root_channels):
    bvhio = pytest.importorskip("bvhio")
    nodes = skeleton_nodes(root_channels)
    rows = motion_rows(nodes, 4, seed=11)
    p = tmp_path / "x.bvh"
    p.write_text(bvh_text(nodes, rows))
    # bvhio reports file axes and units (in float32): compare in metres, file units cm
    clip = load_bvh(p, scale=0.01, up="z")
    ours = clip.link_frames().positions
    data = parse_bvh(p)
    root = bvhio.readAsHierarchy(str(p))
    joints = {j.Name: j for j, _, _ in root.layout()}
    assert set(joints) == {n for n, e in zip(data.names, data.is_end_site) if not e}
    for t in range(len(rows)):
        root.loadPose(t)
        for name, j in joints.items():
            got = np.array(list(j.PositionWorld), dtype=float) * 0.01
            np.testing.assert_allclose(ours[t, data.names.index(name)], got, atol=1e-5, rtol=0,
                                       err_msg=f"{name} frame {t}")
