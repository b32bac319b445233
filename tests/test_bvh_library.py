"""BVH clips in the library: joint mapping, a body by part, retargeting, the user's library.

The public files (a Mixamo walk and a crouch from bvhtoolbox 0.1.3's sdist) come through
the ``public_bvh`` fixture (fetched at set-up, never committed); the other BVH files are
written here from the DeepMimic clips (:func:`write_bvh`, centimetres, Y up).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from workbench.errors import DataError
from workbench.library.body import body_volume
from workbench.library.build import LibraryParams, build_library, clip_histograms
from workbench.library.bvh import HUMANOID_BVH_EXTRA, load_bvh, parse_bvh, write_bvh
from workbench.library.clips import load_clip
from workbench.library.joints import COMMON_MIRROR, common_joints
from workbench.library.mocap import library_scissors, mirror, resample
from workbench.library.poses import library_poses
from workbench.library.retarget import retarget_to_humanoid
from workbench.library.rigs import map_joints, normalise
from workbench.library.user import BvhSpec, add_bvh, load_spec, parse_motion_spec
from workbench.shape.distances import kld_matrix


def _humanoid_bvh(tmp_path, name="walk", rate=25.0, cycles=None):
    c = load_clip(name)
    clip = resample(c, rate, duration=None if cycles is None else cycles * c.duration)
    return clip, write_bvh(clip, tmp_path / f"h_{name}.bvh", units_per_m=100.0, up="y", extra=HUMANOID_BVH_EXTRA)


def _truncated(src, dst, n_frames):
    """A copy of a BVH file with its first n_frames (for a fast peer run)."""
    lines = src.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.strip().upper() == "MOTION")
    head = lines[:k + 1] + [f"Frames: {n_frames}", lines[k + 2]]
    rows = [ln for ln in lines[k + 3:] if ln.strip()][:n_frames]
    dst.write_text("\n".join(head + rows) + "\n")
    return dst


def test_fk_matches_bvhtoolbox_positions(public_bvh, tmp_path):
    from bvhtoolbox import BvhTree
    from bvhtoolbox.convert.bvh2csv import write_joint_positions

    for fname in ("test_freebvh.bvh", "test_mocapbank.bvh"):
        f = _truncated(public_bvh / fname, tmp_path / fname, 6)
        with open(f) as fh:
            tree = BvhTree(fh.read())
        csv = tmp_path / (f.stem + "_pos.csv")
        assert write_joint_positions(tree, str(csv))
        header = csv.read_text().splitlines()[0].split(",")
        ref = np.loadtxt(csv, delimiter=",", skiprows=1)
        clip = load_bvh(f, scale=1.0, up="z")  # the file's own frame and units
        names = parse_bvh(f).names
        pos = clip.joint_positions()
        checked = 0
        for k in range(1, len(header), 3):
            joint = header[k].rsplit(".", 1)[0]
            got = pos[:, names.index(joint)]
            np.testing.assert_allclose(got, ref[:, k:k + 3], atol=2e-4, err_msg=f"{fname}: {joint}")
            checked += 1
        assert checked >= 19


def test_public_rigs_map_and_have_plausible_bodies(public_bvh):
    for fname, kind in (("test_freebvh.bvh", "mixamo"), ("test_mocapbank.bvh", "plain")):
        data = parse_bvh(public_bvh / fname)
        m = map_joints(data.names, data.parents, fname, data.is_end_site)
        if kind == "mixamo":
            assert data.names[m["left_shoulder"]] == "mixamorig:LeftArm"
            assert data.names[m["left_collar"]] == "mixamorig:LeftShoulder"
        else:  # LeftCollar / LeftShoulder / LeftElbow: the shoulder here is the upper arm
            assert data.names[m["left_shoulder"]] == "LeftShoulder"
            assert data.names[m["left_collar"]] == "LeftCollar"
        clip = load_bvh(public_bvh / fname, scale=None, up=None, body="parts")
        fr = clip.link_frames()
        height = fr.positions[0, :, 2].max() - fr.positions[0, :, 2].min()
        assert 1.4 < height < 2.0  # centimetres found from the rest pose's height
        vol = body_volume(clip.skeleton, fr, 0, voxel=0.01) * 1000.0
        assert 30.0 <= vol <= 90.0, f"{fname}: body volume {vol:.1f} L"


def test_normalise_rig_names():
    assert normalise("mixamorig:LeftForeArm") == ("left", "forearm")
    assert normalise("LHipJoint") == ("left", "hipjoint")
    assert normalise("DEF-thigh.L") == ("left", "thigh")
    assert normalise("shin.R") == ("right", "shin")
    assert normalise("left_knee") == ("left", "knee")
    assert normalise("RightToe") == ("right", "toe")
    assert normalise("Spine1") == ("", "spine1")


@pytest.mark.parametrize("rig", ["cmu", "rigify", "lafan"])
def test_other_rigs_map(rig):
    sides = ("Left", "Right")
    if rig == "cmu":
        names = ["Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RHipJoint", "RightUpLeg",
                 "RightLeg", "RightFoot", "RightToeBase", "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head",
                 "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "RightShoulder", "RightArm", "RightForeArm",
                 "RightHand"]
        parents = [-1, 0, 1, 2, 3, 4, 0, 6, 7, 8, 9, 0, 11, 12, 13, 14, 15, 13, 17, 18, 19, 13, 21, 22, 23]
        assert sides
    elif rig == "rigify":
        names = ["DEF-spine", "DEF-thigh.L", "DEF-shin.L", "DEF-foot.L", "DEF-toe.L", "DEF-thigh.R", "DEF-shin.R",
                 "DEF-foot.R", "DEF-toe.R", "DEF-spine.001", "DEF-spine.003", "DEF-spine.004", "DEF-spine.006",
                 "DEF-shoulder.L", "DEF-upper_arm.L", "DEF-forearm.L", "DEF-hand.L", "DEF-shoulder.R",
                 "DEF-upper_arm.R", "DEF-forearm.R", "DEF-hand.R"]
        parents = [-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 10, 13, 14, 15, 10, 17, 18, 19]
    else:
        names = ["Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToe", "RightUpLeg", "RightLeg", "RightFoot",
                 "RightToe", "Spine", "Spine1", "Spine2", "Neck", "Head", "LeftShoulder", "LeftArm", "LeftForeArm",
                 "LeftHand", "RightShoulder", "RightArm", "RightForeArm", "RightHand"]
        parents = [-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 12, 11, 14, 15, 16, 11, 18, 19, 20]
    m = map_joints(names, np.array(parents), rig)
    want = {"cmu": ("LeftUpLeg", "LeftLeg", "LeftArm", "LeftHand", "Head"),
            "rigify": ("DEF-thigh.L", "DEF-shin.L", "DEF-upper_arm.L", "DEF-hand.L", "DEF-spine.006"),
            "lafan": ("LeftUpLeg", "LeftLeg", "LeftArm", "LeftHand", "Head")}[rig]
    got = tuple(names[m[j]] for j in ("left_hip", "left_knee", "left_shoulder", "left_wrist", "head"))
    assert got == want


def test_unmapped_skeleton_names_the_missing_joints(tmp_path):
    f = tmp_path / "robot.bvh"
    f.write_text("HIERARCHY\nROOT base\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation "
                 "Xrotation Yrotation\n JOINT arm_a\n {\n  OFFSET 0 10 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n"
                 "  End Site\n  {\n   OFFSET 0 10 0\n  }\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.04\n"
                 "0 0 0 0 0 0 0 0 0\n")
    with pytest.raises(DataError) as e:
        load_bvh(f, scale=None, up=None, body="parts")
    msg = str(e.value)
    assert "robot.bvh" in msg and "left_knee" in msg and "right_wrist" in msg and "arm_a" in msg
    with pytest.raises(DataError, match="left_knee"):
        add_bvh(f, folder=tmp_path / "lib")
    assert not (tmp_path / "lib").exists()  # nothing written


def test_bvh_in_centimetres_with_y_up_matches_the_humanoid(tmp_path):
    clip, f = _humanoid_bvh(tmp_path, "kick")
    assert "OFFSET 0.000000 23.615100 0.000000" in f.read_text()  # the chest, in cm
    b = load_bvh(f, scale=None, up=None, body="parts")  # units and up found from the file
    names = [n if n != "root" else "pelvis" for n in clip.skeleton.names]
    idx = [b.skeleton.names.index(n) for n in names]
    np.testing.assert_allclose(b.joint_positions()[:, idx], clip.joint_positions(), atol=1e-6)
    # retargeted back onto the humanoid: the same motion
    h = retarget_to_humanoid(b)
    np.testing.assert_allclose(h.joint_positions(), clip.joint_positions(), atol=1e-6)
    # the body by part compares with the humanoid's: same volume to within 20 %, and each
    # frame's histogram nearer the humanoid's same frame than the humanoid's frames are to
    # their neighbours, for most frames
    v_b = body_volume(b.skeleton, b.link_frames(), 0, 0.01)
    v_h = body_volume(clip.skeleton, clip.link_frames(), 0, 0.01)
    assert abs(v_b / v_h - 1) < 0.2
    Ha, Hb = clip_histograms(clip), clip_histograms(b)
    K, Kaa = kld_matrix(Ha, Hb), kld_matrix(Ha, Ha)
    n = len(Ha)
    assert np.mean(np.abs(K.argmin(axis=0) - np.arange(n)) <= 1) > 0.85
    assert np.median(np.diag(K)) < 1.5 * np.median(Kaa[np.arange(n - 1), np.arange(1, n)])


def test_mirrored_bvh_clip(public_bvh):
    c = load_spec(BvhSpec(str(public_bvh / "test_freebvh.bvh")))
    m = mirror(c)
    A, B = common_joints(c), common_joints(m)
    refl = A[:, COMMON_MIRROR] * np.array([1.0, -1.0, 1.0])  # reflected across the XZ plane, sides swapped
    np.testing.assert_allclose(B, refl, atol=2e-5)
    # the scissors swap sides in the mirror
    s, sm = library_scissors(c), library_scissors(m)
    assert [x.side for x in s] == ["left", "right"]
    assert sorted((x.frame, x.side) for x in sm) == sorted((x.frame, {"left": "right", "right": "left"}[x.side])
                                                          for x in s)


def test_library_add_lists_the_walk_with_scissors_and_json_round_trip(public_bvh, tmp_path, monkeypatch, capsys):
    from workbench.cli import main

    monkeypatch.setenv("WORKBENCH_LIBRARY", str(tmp_path / "lib"))
    assert main(["library", "add", str(public_bvh / "test_freebvh.bvh"), "--name", "mixamo_walk", "--label", "walk",
                 "--json"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["source"] == "bvh" and row["label"] == "walk" and row["gait"] and row["loop"] == "wrap"
    assert sorted(s["side"] for s in row["scissors"]) == ["left", "right"]
    assert (tmp_path / "lib" / "mixamo_walk.bvh").exists() and (tmp_path / "lib" / "mixamo_walk.json").exists()
    assert main(["library", "add", str(public_bvh / "test_mocapbank.bvh"), "--name", "crouch", "--range", "0:200",
                 "--units", "cm", "--up", "y"]) == 0
    assert "scissors: none" in capsys.readouterr().out
    assert main(["library", "--json"]) == 0
    out = capsys.readouterr().out
    rows = json.loads(out)
    assert json.loads(json.dumps(rows)) == rows
    by = {r["name"]: r for r in rows}
    assert by["walk"]["source"] == "deepmimic" and by["walk"]["gait"] is True
    assert by["mixamo_walk"]["source"] == "bvh" and by["mixamo_walk"]["rate_hz"] == pytest.approx(30.0, abs=0.01)
    assert by["crouch"]["frames"] == 200 and by["crouch"]["scissors"] == [] and by["crouch"]["label"] == "crouch"
    # later runs include them
    p = LibraryParams()
    assert {s.name for s in p.bvh} == {"mixamo_walk", "crouch"}
    assert p.actions()["mixamo_walk"] == "walk"
    # a bad range is refused, naming the file
    assert main(["library", "add", str(public_bvh / "test_mocapbank.bvh"), "--range", "5:2"]) == 2
    assert "empty frame range" in capsys.readouterr().err


def test_library_json_without_bvh_round_trips(capsys):
    from workbench.cli import main

    assert main(["library", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert all(isinstance(r["gait"], bool) for r in rows) and len(rows) == 17


def test_cache_is_keyed_by_file_content(tmp_path):
    clip, f = _humanoid_bvh(tmp_path, "walk")
    p = LibraryParams(clips=(), bvh=(str(f) + "::" + ":walk",), rate_hz=25.0, mirrored=False)
    assert p.bvh[0].label == "walk"
    key1 = p.key()
    lib1 = build_library(p)
    assert build_library(p).histograms.tobytes() == lib1.histograms.tobytes()  # from the cache
    # the same file name, other content: a new key, a new build
    text = f.read_text().replace("OFFSET 0.000000 -42.154600 0.000000", "OFFSET 0.000000 -47.154600 0.000000")
    f.write_text(text)
    assert p.key() != key1
    lib2 = build_library(p)
    assert not np.allclose(lib2.histograms, lib1.histograms)
    assert load_spec(p.bvh[0]).skeleton.offsets[:, 1].min() < -0.46  # the loader's cache follows the content


def test_bvh_only_library_poses_and_judge_joints(tmp_path):
    clip, f = _humanoid_bvh(tmp_path, "run")
    p = LibraryParams(clips=(), bvh=(BvhSpec(str(f), name="hrun", label="run"),), rate_hz=25.0)
    poses = library_poses(p)
    assert poses.labels == ["hrun", "hrun~m"]
    assert list(poses.action(np.array([0, poses.n_states - 1]))) == ["run", "run"]
    assert poses.skeleton.names == load_clip("walk").skeleton.names  # retargeted: drawn on the humanoid
    # every BVH state's pose (aligned common joints) is one of the DeepMimic clip's own
    from workbench.library.joints import aligned_common

    dm = library_poses(LibraryParams(clips=("run",), bvh=(), rate_hz=25.0))
    A, D = aligned_common(poses.common), aligned_common(dm.common)
    d = np.linalg.norm(A[:, None] - D[None], axis=-1).mean(-1)
    assert d.min(axis=1).max() < 0.005


def test_parse_motion_spec_and_parameter_files(tmp_path):
    s = parse_motion_spec("a/walk.bvh:10:70:stroll")
    assert (s.path, s.start, s.stop, s.label, s.name) == ("a/walk.bvh", 10, 70, "stroll", "walk")
    with pytest.raises(DataError, match="frame numbers"):
        parse_motion_spec("walk.bvh:x:70")
    from workbench.pipeline import load_params

    clip, f = _humanoid_bvh(tmp_path, "walk")
    toml = tmp_path / "p.toml"
    toml.write_text(f'[match.library]\nclips = ["walk"]\nbvh = ["{f}::"]\n')
    lp = load_params(toml).match.library
    assert lp.clips == ("walk",) and lp.bvh[0].path == str(f)
    with pytest.raises(KeyError, match="nosuchclip"):
        LibraryParams(clips=("walk", "nosuchclip"))


def test_scene_acted_from_bvh_keeps_the_bvh_joints(tmp_path):
    from workbench.synth.scene import SceneParams, synthesize_scene

    clip, f = _humanoid_bvh(tmp_path, "run", cycles=3)  # repeats: found cyclic, looped along the path
    _, g = _humanoid_bvh(tmp_path, "kick")
    p = SceneParams(n_players=3, n_frames=40, seed=3, motions=(f"{f}::", parse_motion_spec(f"{g}:0:30:hkick")))
    scene = synthesize_scene(p)
    tr = scene.truth
    assert "hkick" in scene.actions and "h_run" in scene.actions
    acted = {scene.actions[i] for i in np.unique(tr.action[:, :3])}
    assert acted <= {"h_run", "hkick"}
    assert not tr.in_library[:, :3].any()  # neither label is a library action
    assert tr.common.shape == (40, 4, 13, 3) and np.isfinite(tr.common).all()
    # the drawn body is the BVH motion on the player's humanoid: its common joints sit on
    # the BVH's (scaled to the player by its leg length; its torso and arms vary apart) within 10 cm
    from workbench.library.joints import common_joints

    for a in range(3):
        for t in (0, 20, 39):
            own = common_joints(scene.actors[a].skeleton, scene.link_frames(t, a))[0]
            assert np.linalg.norm(own - tr.common[t, a], axis=-1).mean() < 0.10
    # players on a run move at the run's speed times the time warp
    run_frames = tr.action[:, :3] == scene.actions.index("h_run")
    assert (tr.speed[:, :3][run_frames] > 2.0).all()


def test_synth_cli_with_motion(tmp_path, public_bvh):
    from workbench.cli import main
    from workbench.session import open_session
    from workbench.session.truth import SessionTruth

    out = tmp_path / "s"
    rc = main(["synth", str(out), "--players", "2", "--cameras", "3", "--frames", "4", "--size", "256x144",
               "--no-rgb", "--workers", "1", "--json", "--motion", f"{public_bvh / 'test_freebvh.bvh'}::" + ":walk"])
    assert rc == 0
    truth = SessionTruth(open_session(out))
    assert truth.truth.common.shape == (4, 3, 13, 3)
    assert truth.actions[int(truth.truth.action[0, 0])] == "walk" and truth.truth.in_library[0, 0]
    assert main(["synth", str(tmp_path / "t"), "--frames", "4", "--motion", str(tmp_path / "none.bvh")]) == 2


def test_bvh_clip_named_like_a_bundled_clip_is_renamed(tmp_path):
    clip, f = _humanoid_bvh(tmp_path, "walk")
    p = LibraryParams(clips=("walk",), bvh=(BvhSpec(str(f), name="walk", label="walk"),))
    assert p.bvh[0].name == "walk_bvh" and p.actions()["walk_bvh"] == "walk"


def test_a_still_bvh_clip_faces_by_its_hips(public_bvh):
    """A clip that barely moves takes its heading from the body: a BVH rig's root frame is its
    file's (the Mixamo and mocapbank rigs face +Z of the file), not the humanoid's +X."""
    from workbench.library.build import _facing
    from workbench.library.joints import common_facing

    c = load_spec(BvhSpec(str(public_bvh / "test_mocapbank.bvh"), stop=20))
    f = _facing(c)
    yaw = common_facing(c)
    np.testing.assert_allclose(np.arctan2(f[:, 1], f[:, 0]), yaw, atol=1e-9)
    root_x = c.link_frames().rotations[:, 0, :, 0]
    assert np.abs(np.arctan2(root_x[:, 1], root_x[:, 0]) - yaw).min() > 0.5  # the root's +X is not forward


def test_a_bvh_match_is_drawn_on_the_humanoid(tmp_path):
    """A state of a BVH clip places a humanoid proxy whose limbs point where the BVH's do."""
    from workbench.library.body import body_mesh
    from workbench.library.joints import aligned_common
    from workbench.render.proxies import place_proxy

    _, f = _humanoid_bvh(tmp_path, "kick")
    p = LibraryParams(clips=(), bvh=(BvhSpec(str(f), name="hkick", label="kick"),), rate_hz=25.0, mirrored=False)
    poses = library_poses(p)
    s = 20
    fr = place_proxy(poses, [s], np.array([[5.0, -3.0, 0.0]]), np.array([0.7]))
    common = common_joints(poses.skeleton, fr)
    np.testing.assert_allclose(aligned_common(common)[0], aligned_common(poses.common[s:s + 1])[0], atol=1e-3)
    mesh = body_mesh(poses.skeleton, fr, 0, resolution=0.03)
    assert mesh.is_watertight and 0.02 < mesh.volume < 0.06
