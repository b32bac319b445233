"""Tests for the synthetic broadcast renderer (workbench.synth.render, .raster, .background, .bodies, .kits) and the
pitch model."""

import numpy as np
import pytest

from workbench.capture.camera import Camera
from workbench.capture.pitch import Pitch, texel_of
from workbench.library.body_mesh import body_primitives
from workbench.library.clips import load_clip
from workbench.synth.background import exact_ray_map, ray_map, render_background
from workbench.synth.bodies import PosedBody
from workbench.synth.kits import AWAY_KIT, ball_skeleton, kit_colours
from workbench.synth.raster import rasterize_polygons
from workbench.synth.render import point_sampled_matte, render_matte, render_rgb

DIST = [-0.12, 0.03, 0.0008, -0.0006, 0.0]


def iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


@pytest.fixture(scope="module")
def walker():
    clip = load_clip("walk")
    return clip.skeleton, clip.link_frames(), 12


@pytest.fixture(scope="module")
def close_camera(walker):
    """The walker ~400 px tall, off-centre (where the lens distorts), looking slightly down."""
    sk, frames, t = walker
    root = frames.positions[t, 0]
    target = root + np.array([1.2, 0.0, 0.0])  # the body sits left of the image centre
    return Camera.look_at(root + np.array([1.5, -8.5, 2.0]), target, focal_px=2000, size=(1280, 720), dist=DIST)


@pytest.fixture(scope="module")
def texture():
    return Pitch().texture(resolution_m=0.03)


def test_matte_matches_point_sampled_reference(walker, close_camera):
    sk, frames, t = walker
    body = PosedBody.from_frames(sk, frames, t)
    matte = render_matte(close_camera, [body])
    ys, xs = np.nonzero(matte)
    assert 300 <= ys.max() - ys.min() <= 500
    ref = point_sampled_matte(close_camera, sk, frames, t)
    assert iou(matte, ref) >= 0.99
    # the silhouette reprojects the body: every shape centre lands inside it ...
    centres, _ = body.shape_poses()
    uv, _ = close_camera.project(centres)
    px = np.round(uv).astype(int)
    assert matte[px[:, 1], px[:, 0]].all()
    # ... and a camera 3 px off does not fit the reference as well
    moved = Camera(close_camera.K + np.array([[0, 0, 3.0], [0, 0, 0], [0, 0, 0]]), close_camera.dist,
                   close_camera.R, close_camera.t, close_camera.size)
    assert iou(render_matte(moved, [body]), ref) < 0.97


def test_matte_is_exact_against_ray_marching(walker, close_camera):
    """Pixel-centre rays marched through the signed distance field agree with the matte."""
    from workbench.library.body import body_signed_distance

    sk, frames, t = walker
    matte = render_matte(close_camera, [PosedBody.from_frames(sk, frames, t)])
    rng = np.random.default_rng(0)
    # pixels near the outline, where an error would show
    import cv2

    edge = cv2.morphologyEx(matte.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
    ys, xs = np.nonzero(edge)
    pick = rng.choice(len(ys), size=min(1500, len(ys)), replace=False)
    uv = np.stack([xs[pick], ys[pick]], 1).astype(float)
    d = close_camera.rays(uv)
    C = close_camera.centre
    root = frames.positions[t, 0]
    s = np.full(len(d), np.linalg.norm(root - C) - 1.5)
    hit = np.zeros(len(d), bool)
    act = np.arange(len(d))
    for _ in range(300):
        sd = body_signed_distance(sk, frames, C + s[act, None] * d[act], t)
        hit[act[sd < 1e-6]] = True
        s[act] += np.maximum(sd, 1e-6)
        act = act[(sd >= 1e-6) & (s[act] < np.linalg.norm(root - C) + 1.5)]
        if len(act) == 0:
            break
    agree = hit == matte[ys[pick], xs[pick]]
    assert agree.mean() >= 0.99


def test_camera_facing_away_renders_empty(walker):
    sk, frames, t = walker
    body = PosedBody.from_frames(sk, frames, t)
    root = frames.positions[t, 0]
    away = Camera.look_at(root + np.array([0.0, -8.0, 1.0]), root + np.array([0.0, -16.0, 1.0]), focal_px=1500,
                          size=(640, 360), dist=DIST)
    assert not render_matte(away, [body]).any()
    assert not render_matte(away, []).any()


def test_partly_off_image_bodies(walker, close_camera):
    """An image cut through the body is the same cut of a wider image (same lens)."""
    sk, frames, t = walker
    body = PosedBody.from_frames(sk, frames, t)
    full = render_matte(close_camera, [body])
    xs = np.nonzero(full.any(axis=0))[0]
    cut = int(0.5 * (xs.min() + xs.max()))  # a column through the body
    K = close_camera.K.copy()
    K[0, 2] -= cut
    right = Camera(K, close_camera.dist, close_camera.R, close_camera.t,
                   (close_camera.width - cut, close_camera.height))
    part = render_matte(right, [body])
    assert part[:, 0].any()
    np.testing.assert_array_equal(part, full[:, cut:])
    rgb = render_rgb(right, [body], np.zeros((right.height, right.width, 3), np.uint8), matte=part)
    assert rgb[part].any()


def test_rasterize_polygons_pixel_centres_and_union():
    sq = np.array([[2.6, 2.6], [7.4, 2.6], [7.4, 7.4], [2.6, 7.4]])
    m = rasterize_polygons(sq, [0, 4], (12, 12))
    assert m.sum() == 25 and m[3:8, 3:8].all()
    # overlapping polygons of opposite orientation: the union, not the XOR
    pts = np.concatenate([sq, (sq + 2.0)[::-1]])
    m2 = rasterize_polygons(pts, [0, 4, 8], (12, 12))
    assert m2[5, 5] and m2.sum() == 25 + 25 - 9
    # a disc: the pixel-centre rule, unlike cv2.fillPoly
    th = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    disc = np.stack([20.3 + 10.7 * np.cos(th), 20.6 + 10.7 * np.sin(th)], 1)
    yy, xx = np.mgrid[:40, :40]
    exact = (xx - 20.3) ** 2 + (yy - 20.6) ** 2 <= 10.7 ** 2
    assert (rasterize_polygons(disc, [0, 400], (40, 40)) != exact).sum() <= 2


def test_ball_matte_is_its_disc():
    ball = PosedBody.ball([0.0, 0.0, 0.11])
    assert ball_skeleton().shapes[0].radius == pytest.approx(0.11)
    cam = Camera.look_at([0.0, -3.0, 0.11], [0.0, 0.0, 0.11], focal_px=1000, size=(200, 200))
    m = render_matte(cam, [ball])
    r_px = 1000 * 0.11 / np.sqrt(3.0 ** 2 - 0.11 ** 2)  # tangent-cone radius
    assert m.sum() == pytest.approx(np.pi * r_px ** 2, rel=0.01)


def test_ray_map_upsampled_is_subpixel():
    cam = Camera.look_at([0.0, -74.0, 15.0], [0.0, 0.0, 0.0], focal_px=1500, size=(1920, 1080), dist=DIST)
    q = ray_map(cam, step=8)
    assert q.shape == (1080, 1920, 2) and q.dtype == np.float32
    rng = np.random.default_rng(1)
    uv = np.concatenate([np.stack([rng.integers(0, 1920, 4000), rng.integers(0, 1080, 4000)], 1),
                         [[0, 0], [1919, 0], [0, 1079], [1919, 1079]],
                         np.stack([np.arange(0, 1920, 7), np.zeros(275, int)], 1)])
    err_px = np.linalg.norm(q[uv[:, 1], uv[:, 0]] - exact_ray_map(cam, uv.astype(float)), axis=1) * cam.K[0, 0]
    assert err_px.max() < 0.05


def test_background_maps_pitch_points_to_their_pixels(texture):
    pitch = Pitch()
    cam = Camera.look_at([-30.0, -60.0, 14.0], [-20.0, -20.0, 0.0], focal_px=1400, size=(1280, 720), dist=DIST)
    bg = render_background(cam, texture)
    assert bg.shape == (720, 1280, 3) and bg.dtype == np.uint8

    def colour(p, cam=cam, bg=bg):
        uv, z = cam.project(np.array([[p[0], p[1], 0.0]]))
        assert z[0] > 0 and cam.in_image(uv, z)[0]
        u, v = np.round(uv[0]).astype(int)
        return bg[v, u].astype(int)

    def white(c):
        return c.min() > 190

    def grass(c):
        return c[1] > c[0] + 20 and c[1] > c[2] + 20

    assert white(colour((0.0, 0.0)))  # the centre spot
    assert white(colour((0.0, -20.0)))  # the halfway line
    assert white(colour((-9.15, 0.0)))  # the centre circle
    assert white(colour((-10.0, -34.0)))  # the touchline
    assert grass(colour((-4.0, -20.0))) and grass(colour((-10.0, -30.0)))
    # sub-pixel: across the touchline the white's centroid is where the line projects
    for x in (-25.0, -20.0, -15.0, -10.0):
        uv, _ = cam.project(np.array([[x, -34.0, 0.0]]))
        u, v = int(round(uv[0, 0])), uv[0, 1]
        rows = np.arange(int(v) - 8, int(v) + 9)
        w = bg[rows, u].astype(float).min(axis=1)
        w = np.clip(w - np.median(bg[rows, u].astype(float).min(axis=1)), 0, None)
        # the exact line centre at column u: walk along the line to that column
        xs = np.linspace(x - 0.5, x + 0.5, 2001)
        uvs, _ = cam.project(np.stack([xs, np.full_like(xs, -34.0), np.zeros_like(xs)], 1))
        v_line = np.interp(u, uvs[:, 0], uvs[:, 1])
        assert abs((w * rows).sum() / w.sum() - v_line) < 0.35
    # beyond the far boards: the stands, not grass
    uv, _ = cam.project(np.array([[0.0, pitch.boards[1] + 3.0, 2.0]]))
    c = bg[int(round(uv[0, 1])), int(round(uv[0, 0]))].astype(int)
    assert not grass(c)
    # the corner flag's foot, seen from behind the goal line: where goal line meets touchline
    a, b = pitch.length / 2, pitch.width / 2
    corner_cam = Camera.look_at([-a - 20.0, -b - 22.0, 12.0], [-a, -b, 0.0], focal_px=2000, size=(640, 480), dist=DIST)
    cbg = render_background(corner_cam, texture)
    assert white(colour((-a, -b), corner_cam, cbg))
    assert white(colour((-a + 3.0, -b), corner_cam, cbg)) and white(colour((-a, -b + 3.0), corner_cam, cbg))
    assert grass(colour((-a + 3.0, -b + 3.0), corner_cam, cbg)) and grass(colour((-a - 3.0, -b - 3.0), corner_cam, cbg))


def test_rgb_has_kit_colours_on_the_matte_and_grass_elsewhere(walker, texture):
    import cv2

    sk, frames, t = walker
    root = frames.positions[t, 0]
    cam = Camera.look_at(root + np.array([2.0, -12.0, 4.0]), root, focal_px=2400, size=(800, 600), dist=DIST)
    body = PosedBody.from_frames(sk, frames, t, kit=AWAY_KIT)
    bg = render_background(cam, texture)
    matte = render_matte(cam, [body])
    rgb = render_rgb(cam, [body], bg, matte=matte)
    inner = cv2.erode(matte.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    outer = cv2.dilate(matte.astype(np.uint8), np.ones((5, 5), np.uint8)) == 0
    # inside: every pixel is a shade of one of the kit's colours
    kit = np.array([AWAY_KIT.shirt, AWAY_KIT.shorts, AWAY_KIT.socks, AWAY_KIT.skin, AWAY_KIT.boots,
                    AWAY_KIT.hair], float)
    px = rgb[inner].astype(float) + 1.0
    kn = (kit + 1.0) / np.linalg.norm(kit + 1.0, axis=1, keepdims=True)
    cosang = (px / np.linalg.norm(px, axis=1, keepdims=True)) @ kn.T
    assert (cosang.max(axis=1) > 0.995).mean() > 0.97
    assert {tuple(c) for c in kit_colours(sk, AWAY_KIT).tolist()} <= {tuple(c) for c in kit.astype(int).tolist()}
    # outside: the background, or its shadow (darker, still grass)
    out_px = rgb[outer].astype(int)
    bg_px = bg[outer].astype(int)
    same = np.all(out_px == bg_px, axis=1)
    assert same.mean() > 0.8  # the rest is the shadow
    shadow = ~same
    assert np.all(out_px[shadow] <= bg_px[shadow] + 1)
    assert (out_px[shadow][:, 1] >= out_px[shadow][:, 0]).mean() > 0.95
    # with noise: deterministic per seed
    a = render_rgb(cam, [body], bg, matte=matte, noise_sigma=2.0, rng=3)
    b = render_rgb(cam, [body], bg, matte=matte, noise_sigma=2.0, rng=3)
    np.testing.assert_array_equal(a, b)
    assert 0.5 < np.abs(a.astype(int) - rgb.astype(int)).mean() < 3.0


def test_primitives_are_closed_outward_meshes(walker):
    sk, _, _ = walker
    prims = body_primitives(sk, 16)
    assert body_primitives(sk, 16) is prims  # cached
    assert len(prims.shape_link) == len(sk.shapes)
    for s in range(prims.n_shapes):
        f = prims.faces[prims.face_start[s]:prims.face_start[s + 1]]
        edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        assert np.all(counts == 2)  # closed, manifold
        v = prims.vertices[f]
        cen = v.mean(axis=1)
        shape_cen = prims.shape_centre[s]
        out = np.einsum("ij,ij->i", prims.face_normals[prims.face_start[s]:prims.face_start[s + 1]], cen - shape_cen)
        assert np.all(out > 0)


def test_pitch_markings_follow_the_laws():
    pitch = Pitch()
    m = pitch.named_markings()
    assert len(pitch.markings()) == len(m) == 19
    c = m["centre_circle"]
    np.testing.assert_allclose(np.linalg.norm(c, axis=1), 9.15)
    assert np.max(np.linalg.norm(np.diff(c, axis=0), axis=1)) <= 0.1 + 1e-9
    arc = m["penalty_arc_east"]
    np.testing.assert_allclose(np.linalg.norm(arc - [41.5, 0.0], axis=1), 9.15)
    np.testing.assert_allclose(arc[[0, -1], 0], 36.0, atol=1e-9)  # ends on the penalty area line
    assert np.all(arc[:, 0] <= 36.0 + 1e-9)
    pa = m["penalty_area_west"]
    assert np.ptp(pa[:, 1]) == pytest.approx(40.32) and np.ptp(pa[:, 0]) == pytest.approx(16.5)
    ga = m["goal_area_east"]
    assert np.ptp(ga[:, 1]) == pytest.approx(18.32) and np.ptp(ga[:, 0]) == pytest.approx(5.5)
    ca = m["corner_arc_ne"]
    np.testing.assert_allclose(np.linalg.norm(ca - [52.5, 34.0], axis=1), 1.0)
    assert np.all(ca[:, 0] <= 52.5 + 1e-9) and np.all(ca[:, 1] <= 34.0 + 1e-9)
    tex = pitch.texture(resolution_m=0.1)
    image, origin, res = tex
    assert image.dtype == np.uint8 and res == 0.1
    col, row = np.round(texel_of(tex, [[0.0, 34.0]])[0]).astype(int)
    assert image[row, col].min() > 190  # the touchline is white in the texture


def test_smeared_matte_equals_the_float_filter():
    """The integer count of the motion-blur line equals cv2.filter2D of the normalised
    kernel thresholded at 0.3 (the old path), on the direct and the DFT filter sizes."""
    import cv2

    from workbench.synth.noise import _blur_line, smear_matte

    rng = np.random.default_rng(3)
    for length, angle in ((3.5, 0.3), (9.2, 2.9), (13.6, 2.075), (28.05, 1.838), (33.0, 0.7)):
        H, W = int(rng.integers(60, 240)), int(rng.integers(60, 240))
        m = np.zeros((H, W), np.uint8)
        for _ in range(6):
            cv2.ellipse(m, (int(rng.uniform(0, W)), int(rng.uniform(0, H))), (int(rng.uniform(2, 30)),
                        int(rng.uniform(2, 30))), float(rng.uniform(0, 180)), 0, 360, 1, -1)
        m[rng.random((H, W)) < 0.02] ^= 1  # shot noise, also on the borders
        k = _blur_line(length, angle)
        ref = cv2.filter2D(m.astype(np.float32), -1, k / k.sum()) > 0.3
        out = smear_matte(m, length, angle)
        assert out.dtype == bool and np.array_equal(out, ref), (length, angle)


def test_posed_body_memo_follows_the_pose(walker):
    """Meshes are computed once per pose and shared; a body moved in place is recomputed."""
    sk, frames, t = walker
    pos, rot = frames.positions[t].copy(), frames.rotations[t].copy()  # (from_frames views the fixture's)
    body = PosedBody(sk, pos, rot)
    prims = body_primitives(sk, 16)
    v, n = body.mesh(prims)
    assert body.mesh(prims)[0] is v and not v.flags.writeable
    body.positions[:, 0] += 1.0  # moved in place
    v2, _ = body.mesh(prims)
    assert v2 is not v and np.allclose(v2[:, 0], v[:, 0] + 1.0)
    assert np.array_equal(PosedBody(sk, pos.copy(), rot).mesh(prims)[0], v2)


def test_the_proxy_gif_process_is_not_waited_on_for_ever(monkeypatch, tmp_path):
    import os
    import time

    import workbench.render.offscreen as offscreen
    from workbench import report

    parent = os.getpid()
    made_here = []

    def fake_follow(session, path, proxies, n_frames, progress=True, matches=None, on_frame=None):
        if os.getpid() != parent:
            time.sleep(120)          # a child that never answers
        made_here.append(n_frames)
        return path, 3, n_frames

    monkeypatch.setattr(report, "follow_animation", fake_follow)
    monkeypatch.setattr(offscreen, "gl_used", lambda: False)
    monkeypatch.setattr(report, "_may_fork", lambda: True)     # whatever other tests left running here
    monkeypatch.setattr(report._Animation, "timeout_s", 1.0)
    # a stuck child is stopped after timeout_s and the GIF is made here
    t0 = time.perf_counter()
    anim = report._Animation(None, tmp_path / "p.gif", None, 5, None)
    assert anim.proc is not None
    assert anim.result() == (tmp_path / "p.gif", 3, 5) and made_here == [5]
    assert time.perf_counter() - t0 < 30 and not anim.proc.is_alive()


def test_a_gif_process_that_stops_rendering_is_not_waited_on(monkeypatch, tmp_path):
    """The child says when it has rendered each frame; one that renders a frame and then
    hangs (as a forked child once did inside VTK's first Render()) is stopped after
    ``stall_s``, long before ``timeout_s``, and the GIF is made here."""
    import os
    import time

    import workbench.render.offscreen as offscreen
    from workbench import report

    parent = os.getpid()
    made_here = []

    def fake_follow(session, path, proxies, n_frames, progress=True, matches=None, on_frame=None):
        if os.getpid() != parent:
            on_frame(0, n_frames)
            time.sleep(120)          # rendered one frame, then hung
        made_here.append(n_frames)
        return path, 3, n_frames

    monkeypatch.setattr(report, "follow_animation", fake_follow)
    monkeypatch.setattr(offscreen, "gl_used", lambda: False)
    monkeypatch.setattr(report, "_may_fork", lambda: True)
    monkeypatch.setattr(report._Animation, "stall_s", 2.0)
    t0 = time.perf_counter()
    anim = report._Animation(None, tmp_path / "p.gif", None, 5, None)
    assert anim.proc is not None and anim.timeout_s == 900.0
    assert anim._answer() == ("error", "no frame rendered in 2 s (hung)")
    assert 1.5 < time.perf_counter() - t0 < 30
    assert anim.result() == (tmp_path / "p.gif", 3, 5) and made_here == [5] and not anim.proc.is_alive()


def test_the_gif_process_forks_beside_daemon_threads_only():
    """A demo run has zarr's I/O threads and tqdm's monitor (daemon threads) besides its own:
    the GIF's process is forked. A non-daemon thread (a Dask batch's session threads), or a
    call from a thread that is not the main one, forbids the fork. In a fresh interpreter:
    other tests' threads would decide it here."""
    import subprocess
    import sys

    code = """
import io, tempfile, threading
import zarr
from tqdm import tqdm
from workbench.report import _Animation
bar = tqdm(total=1, file=io.StringIO()); bar.update(1); bar.close()
zarr.open_array(tempfile.mkdtemp() + "/a.zarr", mode="w", shape=(2,), dtype="f4")[:] = 1
names = {t.name for t in threading.enumerate()}
assert "tqdm_monitor" in names and "zarr_io" in names, names
anim = _Animation(None, "/nonexistent/proxies.gif", None, 1, None)
print(anim.proc is not None)
anim.cancel()
stop = threading.Event()
worker = threading.Thread(target=stop.wait)
worker.start()
print(_Animation(None, "/nonexistent/proxies.gif", None, 1, None).proc is not None)
stop.set(); worker.join()
got = []
t = threading.Thread(target=lambda: got.append(_Animation(None, "/nonexistent/p.gif", None, 1, None).proc))
t.start(); t.join()
print(got[0] is not None)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split() == ["True", "False", "False"], r.stdout
