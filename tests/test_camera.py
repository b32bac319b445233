"""workbench/capture/camera.py: the OpenCV pinhole camera with distortion, and cameras that move
per frame. Known values worked by hand, and OpenCV as the reference for the distortion."""

import cv2
import numpy as np
import pytest

from workbench.capture.camera import Camera, CameraSequence, distort_normalised, look_at_rotation
from workbench.errors import DataError

F, W, H = 1000.0, 640, 480
CX, CY = (W - 1) / 2, (H - 1) / 2


def _front_camera(dist=None) -> Camera:
    """At (0, -10, 0) looking at the origin: image right is world +X, image down is world -Z."""
    return Camera.look_at([0.0, -10.0, 0.0], [0.0, 0.0, 0.0], focal_px=F, size=(W, H), dist=dist, name="front")


def test_look_at_axes_and_centre():
    cam = _front_camera()
    assert np.allclose(cam.R, [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-12)
    assert np.allclose(cam.t, [0, 0, 10], atol=1e-12)
    assert np.allclose(cam.centre, [0, -10, 0], atol=1e-12)
    assert np.allclose(cam.K, [[F, 0, CX], [0, F, CY], [0, 0, 1]])
    assert (cam.width, cam.height) == (W, H) and cam.name == "front"
    R = look_at_rotation([3.0, 4.0, 5.0], [-1.0, 2.0, 0.5])
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.linalg.det(R) == pytest.approx(1.0)
    view = np.array([-4.0, -2.0, -4.5]) / np.linalg.norm([-4.0, -2.0, -4.5])
    assert np.allclose(R[2], view) and R[0, 2] == pytest.approx(0.0, abs=1e-12)  # no roll: image x stays level


def test_look_at_refuses_a_view_along_up():
    with pytest.raises(ValueError, match="parallel to 'up'"):
        look_at_rotation([0, 0, 10], [0, 0, 0])


def test_roll_turns_the_image_about_its_centre():
    # a quarter turn of roll: what was 1 m right of the target is now 1 m up the image
    cam = Camera.look_at([0.0, -10.0, 0.0], [0.0, 0.0, 0.0], focal_px=F, size=(W, H), roll=np.pi / 2)
    uv, _ = cam.project(np.array([[1.0, 0.0, 0.0]]))
    assert np.allclose(uv, [[CX, CY - 100.0]], atol=1e-9)


def test_projection_of_known_points():
    cam = _front_camera()
    X = np.array([[0.0, 0.0, 0.0],      # the target: the principal point
                  [1.0, 0.0, 0.5],      # 1 m right, 0.5 m up, 10 m away
                  [-2.0, 10.0, -1.0],   # 20 m away
                  [0.0, -20.0, 0.0]])   # 10 m behind the camera
    uv, depth = cam.project(X)
    assert np.allclose(depth, [10, 10, 20, -10])
    assert np.allclose(uv[:3], [[CX, CY], [CX + 100, CY - 50], [CX - 100, CY + 50]], atol=1e-9)
    assert cam.in_image(uv, depth).tolist() == [True, True, True, False]
    # float32 in: float32 out, the same pixels to float32 precision
    uv32, depth32 = cam.project(X[:3].astype(np.float32))
    assert uv32.dtype == np.float32 and np.allclose(uv32, uv[:3], atol=1e-3) and np.allclose(depth32, depth[:3])


def test_in_image_edges_are_half_a_pixel_out():
    cam = _front_camera()
    uv = np.array([[-0.5, 0.0], [-0.51, 0.0], [W - 0.51, H - 0.51], [W - 0.5, 0.0], [0.0, H - 0.5]])
    assert cam.in_image(uv, np.ones(5)).tolist() == [True, False, True, False, False]
    assert cam.in_image(uv, np.ones(5), margin=1.0).tolist() == [True] * 5


def test_distortion_known_values():
    # k1 only: x_d = x (1 + k1 r^2)
    xy = np.array([[0.5, 0.0], [0.0, -0.2], [0.3, 0.4]])
    out = distort_normalised(xy, np.array([0.1, 0, 0, 0, 0]))
    assert np.allclose(out, [[0.5 * 1.025, 0.0], [0.0, -0.2 * 1.004], [0.3 * 1.025, 0.4 * 1.025]])
    # p1 only at (0.5, 0.2): r2 = 0.29; x_d = 0.5 + 2 p1 x y, y_d = 0.2 + p1 (r2 + 2 y^2)
    out = distort_normalised(np.array([[0.5, 0.2]]), np.array([0, 0, 0.01, 0, 0]))
    assert np.allclose(out, [[0.5 + 0.002, 0.2 + 0.01 * 0.37]])
    # a short coefficient list is padded with zeros
    assert np.allclose(distort_normalised(xy, np.array([0.1])), distort_normalised(xy, np.array([0.1, 0, 0, 0, 0])))


def test_projection_equals_opencv_with_distortion():
    dist = np.array([-0.21, 0.07, 0.0013, -0.0009, -0.012])
    cam = Camera.look_at([4.0, -25.0, 8.0], [1.0, 2.0, 0.5], focal_px=1500, size=(1280, 720), dist=dist)
    rng = np.random.default_rng(0)
    X = np.c_[rng.uniform(-8, 10, 200), rng.uniform(-6, 10, 200), rng.uniform(0, 2.5, 200)]
    uv, _ = cam.project(X)
    ref, _ = cv2.projectPoints(X, cv2.Rodrigues(cam.R)[0], cam.t, cam.K, cam.dist)
    assert np.abs(uv - ref.reshape(-1, 2)).max() < 1e-8


def test_distortion_round_trip():
    """Pixels back to rays: the rays through the projections of points pass through them."""
    dist = np.array([-0.18, 0.05, 0.001, 0.0005, 0.0])
    cam = Camera.look_at([5.0, -30.0, 10.0], [0.0, 0.0, 1.0], focal_px=1800, size=(1920, 1080), dist=dist)
    rng = np.random.default_rng(1)
    X = np.c_[rng.uniform(-9, 9, 300), rng.uniform(-6, 6, 300), rng.uniform(0, 2, 300)]
    uv, depth = cam.project(X)
    assert cam.in_image(uv, depth).all()
    # normalised undistorted coordinates are x_cam[:2] / z
    Xc = cam.to_camera(X)
    assert np.abs(cam.undistort_pixels(uv) - Xc[:, :2] / Xc[:, 2:]).max() < 1e-9
    d = cam.rays(uv)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    v = X - cam.centre
    along = np.einsum("ij,ij->i", v, d)
    assert (along > 0).all()
    assert np.linalg.norm(v - along[:, None] * d, axis=1).max() < 1e-6  # metres off the ray
    # points on the ground come back from their pixels
    G = np.c_[X[:, :2], np.zeros(len(X))]
    assert np.abs(cam.ground_points(cam.project(G)[0]) - G).max() < 1e-6
    # and on a raised plane
    G[:, 2] = 1.5
    assert np.abs(cam.ground_points(cam.project(G)[0], z=1.5) - G).max() < 1e-6


def test_undistort_without_distortion_inverts_K():
    cam = _front_camera()
    assert np.allclose(cam.undistort_pixels(np.array([[CX + 100, CY - 50], [CX, CY]])), [[0.1, -0.05], [0, 0]])


def test_ground_points_miss_above_the_horizon():
    cam = Camera.look_at([0.0, -10.0, 1.0], [0.0, 0.0, 0.0], focal_px=F, size=(W, H))
    pts = cam.ground_points(np.array([[CX, CY], [CX, 0.0]]))  # the image centre hits the target
    assert np.allclose(pts[0], [0, 0, 0], atol=1e-9)
    # the camera looks atan(1/10) = 5.7 degrees down and its top row atan(239.5/1000) = 13.5 degrees
    # above the centre: that ray climbs and never meets the ground
    assert np.isnan(pts[1]).all()
    # the bottom row's ray, 19.2 degrees down from 1 m up, meets it 1 / tan(19.2 deg) m ahead
    bottom = cam.ground_points(np.array([[CX, H - 1.0]]))[0]
    ahead = 1.0 / np.tan(np.arctan(0.1) + np.arctan(239.5 / F))
    assert np.allclose(bottom, [0.0, -10.0 + ahead, 0.0], atol=1e-9)


@pytest.mark.parametrize("change, message", [
    (lambda c: c.K.__setitem__((0, 0), 0.0), "field 'K' has a non-positive focal length"),
    (lambda c: c.K.__setitem__((1, 1), -5.0), "field 'K' has a non-positive focal length"),
    (lambda c: setattr(c, "K", np.eye(4)), r"field 'K' has shape \(4, 4\), expected \(3, 3\)"),
    (lambda c: c.K.__setitem__((0, 2), np.nan), "field 'K' holds a NaN or infinite value"),
    (lambda c: setattr(c, "dist", np.zeros(4)), r"field 'dist' has shape \(4,\), expected \(5,\)"),
    (lambda c: c.t.__setitem__(1, np.inf), "field 't' holds a NaN or infinite value"),
    (lambda c: setattr(c, "R", c.R * 1.01), "field 'R' is not a rotation matrix"),
    (lambda c: setattr(c, "R", -c.R), "field 'R' is not a rotation matrix"),  # det -1: a reflection
    (lambda c: setattr(c, "size", (W, 0)), r"field 'size' must be \(width, height\) > 0"),
])
def test_validate_names_the_field(change, message):
    cam = _front_camera()
    cam.validate()  # sane as built
    change(cam)
    with pytest.raises(DataError, match=message) as e:
        cam.validate(where="rig.json")
    assert e.value.source == "rig.json"


def _zooming_sequence(T=5) -> CameraSequence:
    """An operator camera at a fixed place, panning right and zooming in over T frames."""
    cams = []
    for t in range(T):
        cams.append(Camera.look_at([0.0, -10.0, 0.0], [0.5 * t, 0.0, 0.0], focal_px=F * (1 + 0.25 * t),
                                   size=(W, H), name="op"))
    return CameraSequence.from_cameras(cams, kind="operator")


def test_sequence_indexing_and_per_frame_calibration():
    seq = _zooming_sequence()
    assert len(seq) == 5 and seq.name == "op" and seq.kind == "operator" and seq.size == (W, H)
    assert seq.K.shape == (5, 3, 3) and seq.dist.shape == (5, 5) and seq.R.shape == (5, 3, 3) and seq.t.shape == (5, 3)
    assert np.allclose(seq.centres, [[0, -10, 0]] * 5)
    for t in range(5):
        cam = seq.at(t)
        assert isinstance(cam, Camera) and cam.name == "op" and cam.size == (W, H)
        assert cam.K[0, 0] == pytest.approx(F * (1 + 0.25 * t))
        # each frame's own aim point sits at the principal point of that frame's camera
        uv, _ = cam.project(np.array([[0.5 * t, 0.0, 0.0]]))
        assert np.allclose(uv, [[CX, CY]], atol=1e-9)
    # a point 0.5 m above the world origin, 10 m away: frame 0 sees it 50 px above the centre
    # (f = 1000); frame 2 at f = 1500, panned so the origin sits 1 m to the left of its aim point
    p = np.array([[0.0, 0.0, 0.5]])
    uv0, _ = seq.at(0).project(p)
    assert np.allclose(uv0, [[CX, CY - 50.0]], atol=1e-9)
    uv2, d2 = seq.at(2).project(p)
    # frame 2 looks at (1, 0, 0): its axes are z = (1, 10, 0) / r, x = (10, -1, 0) / r, y = (0, 0, -1),
    # so the point is at x_cam = -10 / r, y_cam = -0.5, depth 100 / r
    r = np.sqrt(101.0)
    assert d2[0] == pytest.approx(100.0 / r)
    assert np.allclose(uv2, [[CX - 1500 * 0.1, CY - 1500 * 0.5 * r / 100]], atol=1e-9)
    # negative indices count from the end, as for the arrays
    assert np.allclose(seq.at(-1).K, seq.K[4])
    with pytest.raises(IndexError):
        seq.at(5)


def test_a_static_sequence_is_one_camera_repeated():
    cam = _front_camera()
    seq = CameraSequence.from_cameras([cam] * 3)
    assert seq.kind == "static" and seq.name == "front" and len(seq) == 3
    for t in range(3):
        for k in ("K", "dist", "R", "t"):
            assert np.array_equal(getattr(seq.at(t), k), getattr(cam, k))
    seq.validate()


@pytest.mark.parametrize("change, message", [
    (lambda s: s.K.__setitem__((3, 1, 1), 0.0), "camera 'op': field 'K' has a non-positive focal length at frame 3"),
    (lambda s: s.t.__setitem__((2, 0), np.nan), "camera 'op': field 't' holds a NaN or infinite value at frame 2"),
    (lambda s: s.R.__setitem__(1, 2 * s.R[1]), "camera 'op': field 'R' is not a rotation matrix at frame 1"),
    (lambda s: setattr(s, "dist", np.zeros((4, 5))),
     r"camera 'op': field 'dist' has shape \(4, 5\), expected \(5, 5\)"),
    (lambda s: setattr(s, "size", (0, H)), r"camera 'op': field 'size' must be \(width, height\) > 0"),
])
def test_sequence_validate_names_camera_frame_and_field(change, message):
    seq = _zooming_sequence()
    seq.validate()
    change(seq)
    with pytest.raises(DataError, match=message) as e:
        seq.validate(where="cameras.json")
    assert e.value.source == "cameras.json"
