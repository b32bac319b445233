"""Proxies: placement on tracks, silhouettes against the exact truth matte, GLB and PLY exports."""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from workbench.capture.camera import Camera
from workbench.library.body import forward_kinematics
from workbench.library.build import LibraryParams
from workbench.library.poses import library_poses
from workbench.render.proxies import (
    export_glb,
    export_ply,
    glb_animation_summary,
    place_proxy,
    proxies_from_arrays,
    read_glb,
    session_proxies,
    state_centroid_offsets,
)

DIST = [-0.12, 0.03, 0.0008, -0.0006, 0.0]


def iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


@pytest.fixture(scope="module")
def poses():
    return library_poses(LibraryParams(clips=("walk", "run")))


def truth_frames(poses, skeleton, state: int, position, yaw: float):
    """The truth pose, built independently of place_proxy: the clip's root quaternion
    premultiplied by a yaw quaternion, root moved, through forward kinematics."""
    q = poses.rotations[state].copy()
    turn = Rotation.from_euler("z", yaw - poses.facing[state])
    q[0] = (turn * Rotation.from_quat(q[0])).as_quat()
    root = np.array([position[0], position[1], poses.root[state, 2]])
    return forward_kinematics(skeleton, root[None], q[None])


def test_place_proxy_turns_and_moves(poses):
    T = 12
    states = poses.clip_start[0] + np.arange(T)
    pos = np.c_[np.linspace(-3, 3, T), np.full(T, 2.0), np.zeros(T)]
    yaw = np.linspace(0, np.pi, T)
    fr = place_proxy(poses, states, pos, yaw)
    assert fr.positions.shape == (T, poses.skeleton.n_links, 3)
    np.testing.assert_allclose(fr.positions[:, 0, :2], pos[:, :2], atol=1e-9)          # root on the track
    np.testing.assert_allclose(fr.positions[:, 0, 2], poses.root[states, 2], atol=1e-9)  # clip's root height
    facing = np.arctan2(fr.rotations[:, 0, 1, 0], fr.rotations[:, 0, 0, 0])             # root +X after turning
    np.testing.assert_allclose(np.angle(np.exp(1j * (facing - yaw))), 0, atol=1e-9)
    # rigid: link-to-link distances are the clip's
    ref = poses.joints[states]
    d = lambda j: np.linalg.norm(j[:, 1:] - j[:, :1], axis=-1)  # noqa: E731
    np.testing.assert_allclose(d(fr.positions), d(ref), atol=1e-9)
    # centroid anchor: the pose's volume centroid lands on the position
    fc = place_proxy(poses, states[:3], pos[:3], yaw[:3], anchor="centroid")
    from workbench.library.body import voxelize_body

    for t in range(3):
        g = voxelize_body(poses.skeleton, fc.frame(t), 0.01)
        np.testing.assert_allclose(g.points().mean(0)[:2], pos[t, :2], atol=0.02)
    assert np.linalg.norm(state_centroid_offsets(poses, states[:1])[0, :2]) > 0.01  # it matters


def test_place_proxy_rejects_bad_input(poses):
    with pytest.raises(ValueError, match="out of range"):
        place_proxy(poses, [poses.n_states], np.zeros((1, 3)), [0.0])
    with pytest.raises(ValueError, match="not finite at frame 1"):
        place_proxy(poses, [0, 1], np.array([[0, 0, 0], [np.nan, 0, 0]]), [0.0, 0.0])
    with pytest.raises(ValueError, match="yaw"):
        place_proxy(poses, [0, 1], np.zeros((2, 3)), [0.0])


@pytest.mark.parametrize("dist", [None, DIST])
def test_proxy_silhouette_matches_exact_truth_matte(poses, offscreen, dist):
    """A proxy posed as the truth (same body, same library state) covers the exact matte."""
    from workbench.render.camera_view import render_labels
    from workbench.synth.bodies import PosedBody
    from workbench.synth.render import render_matte

    state = int(poses.clip_start[poses.labels.index("run")] + 9)  # a frame of the run
    pos, yaw = np.array([4.0, -2.0, 0.0]), 0.7
    prox = proxies_from_arrays(poses, [7], [[state]], [pos], [[yaw]], rate_hz=25.0, anchor="root")
    truth = truth_frames(poses, prox.mesh_skeleton, state, pos, yaw)
    # the body ~400 px tall, off-centre where the lens distorts
    cam = Camera.look_at(pos + [1.5, -8.5, 2.0], pos + [1.2, 0, 0.9], focal_px=2000, size=(640, 480), dist=dist)
    matte = render_matte(cam, [PosedBody.from_frames(prox.mesh_skeleton, truth, 0)])
    assert 250 < np.ptp(np.nonzero(matte)[0]) < 480
    sil = render_labels([prox.mesh(0, 0, segments=24)], cam) == 0
    assert iou(sil, matte) >= 0.95
    # a proxy 5 cm off its track is visibly worse
    off = proxies_from_arrays(poses, [7], [[state]], [pos + [0.05, 0, 0]], [[yaw]], rate_hz=25.0, anchor="root")
    assert iou(render_labels([off.mesh(0, 0)], cam) == 0, matte) < iou(sil, matte) - 0.05


def test_render_labels_exact_without_distortion(offscreen):
    """The explicit projection matches Camera.project to the pixel (pixel-centre rule)."""
    import trimesh

    from workbench.render.camera_view import render_labels
    from workbench.synth.raster import rasterize_polygons

    cam = Camera.look_at([3, -20, 6], [0, 0, 1], focal_px=900, size=(320, 180))
    cam.K[0, 2] += 17.3
    cam.K[1, 2] -= 9.1
    cam.K[0, 0] *= 1.05
    box = trimesh.creation.box(extents=[0.5, 0.5, 2.0])
    box.apply_translation([0.3, 0.2, 1.0])
    lab = render_labels([box], cam)
    uv, _ = cam.project(box.vertices)
    import cv2

    hull = cv2.convexHull(uv.astype(np.float32))[:, 0].astype(float)
    ref = rasterize_polygons(hull, np.array([0, len(hull)]), cam.size)
    assert iou(lab == 0, ref) > 0.995


def _fake_matches(poses, T=6):
    ids = np.array([3, 5])
    run = poses.clip_start[poses.labels.index("run")]
    st = {3: poses.clip_start[0] + np.arange(T), 5: run + np.arange(T)}
    pos = {3: np.c_[np.linspace(0, 1, T), np.zeros(T), np.full(T, 0.9)],
           5: np.c_[np.full(T, 5.0), np.linspace(0, 2, T), np.full(T, 0.9)]}
    return SimpleNamespace(methods=("shape", "action", "action+pose"), library_params=LibraryParams(clips=("walk", "run")),
                           track_ids=ids, n_frames=T, state=lambda m, i: st[i], position=lambda i: pos[i],
                           yaw=lambda i: np.full(T, 0.3 * i), observed=lambda i: np.ones(T, bool))


def test_session_proxies_from_matches(poses):
    m = _fake_matches(poses)
    session = SimpleNamespace(name="fake", rate_hz=25.0)
    prox = session_proxies(session, "action+pose", matches=m, frames=[2, 4])
    assert prox.n_frames == 2 and prox.n_players == 2 and list(prox.frames) == [2, 4]
    assert prox.row(4) == 1 and prox.column(5) == 1
    assert list(prox.actions[:, 0]) == ["walk", "walk"] and list(prox.actions[:, 1]) == ["run", "run"]
    with pytest.raises(KeyError, match="smoothed"):
        session_proxies(session, "smoothed", matches=m)


def test_glb_export_reloads_with_animation(poses, tmp_path):
    import trimesh

    T = 8
    m = _fake_matches(poses, T)
    prox = session_proxies(SimpleNamespace(name="fake", rate_hz=25.0), matches=m)
    path = export_glb(prox, tmp_path / "p.glb")
    doc, blob = read_glb(path)
    J = poses.skeleton.n_links
    summ = glb_animation_summary(path)
    assert summ["channels"] == 2 * 2 * J and summ["paths"] == {"translation": 2 * J, "rotation": 2 * J}
    assert summ["keys"] == [T]
    assert summ["duration_s"] == pytest.approx((T - 1) / 25.0, abs=1e-6)
    assert doc["asset"]["extras"]["track_ids"] == [3, 5]
    # the first key of a link node is its world pose at frame 0
    acc, views = doc["accessors"], doc["bufferViews"]
    node = next(i for i, n in enumerate(doc["nodes"]) if n["name"] == f"track 5 {poses.skeleton.names[0]}")
    ch = next(c for c in doc["animations"][0]["channels"] if c["target"] == {"node": node, "path": "translation"})
    out = acc[doc["animations"][0]["samplers"][ch["sampler"]]["output"]]
    vals = np.frombuffer(blob, np.float32, out["count"] * 3, views[out["bufferView"]]["byteOffset"]).reshape(-1, 3)
    np.testing.assert_allclose(vals, prox.positions[:, 1, 0], atol=1e-5)
    # trimesh reads it as a scene holding the bodies and the pitch
    scene = trimesh.load(path)
    names = " ".join(scene.graph.nodes_geometry)
    assert "track 3" in names and "track 5" in names and "pitch" in names
    bounds = scene.bounds  # Y up in glTF: the bodies stand along +Y
    assert bounds[1, 1] > 1.0


def test_ply_export(poses, tmp_path):
    import json

    import trimesh

    m = _fake_matches(poses, 4)
    prox = session_proxies(SimpleNamespace(name="fake", rate_hz=25.0), matches=m)
    paths = export_ply(prox, tmp_path)
    assert [p.name for p in paths[:-1]] == [f"proxies_{t:04d}.ply" for t in range(4)]
    index = json.loads(paths[-1].read_text())
    a = trimesh.load(paths[0], process=False)
    b = trimesh.load(paths[3], process=False)
    assert len(a.vertices) == len(b.vertices) == index["tracks"][1]["vertices"][1]
    v0, v1 = index["tracks"][1]["vertices"]
    np.testing.assert_array_equal(a.visual.vertex_colors[v0, :3], index["tracks"][1]["colour"])
    assert not np.allclose(a.vertices, b.vertices)  # the bodies moved
