"""`workbench.session.conform`: one image size for a rig whose cameras differ, exact in the geometry."""

import cv2
import numpy as np
import pytest

from workbench.capture.camera import Camera, CameraSequence
from workbench.session.conform import Conform, common_size


def _rig_camera(size):
    cam = Camera.look_at([4.0, -9.0, 3.0], [0, 0, 1], 0.8 * size[0], size, dist=[-0.12, 0.02, 0.001, -0.002, 0.003])
    return CameraSequence.from_cameras([cam] * 2, name="c")


@pytest.mark.parametrize("source, size", [((3840, 2160), (1920, 1080)), ((1088, 1920), (1080, 1920)),
                                          ((1920, 1080), (1440, 1080)), ((640, 360), (1280, 720))])
def test_a_conformed_camera_projects_where_the_conformed_image_shows(source, size):
    """The conformed camera's projection of a point is the original pixel moved by the
    conform's map (lens distortion included), and the conformed image holds at that pixel
    what the original held at its own: a small disc drawn at the projected point lands,
    after the resize and crop, at the conformed camera's projection (within 0.1 px)."""
    seq = _rig_camera(source)
    cf = Conform.to(source, size)
    assert tuple(cf.size) == size and cf.scaled[0] >= size[0] and cf.scaled[1] >= size[1]
    new = cf.camera(seq)
    assert tuple(new.size) == size and np.allclose(new.dist, seq.dist) and np.allclose(new.R, seq.R)
    rng = np.random.default_rng(0)
    X = rng.uniform([-3, -3, 0], [3, 3, 2], (200, 3))
    uv, z = seq.at(0).project(X)
    uv2, z2 = new.at(1).project(X)
    A = cf.matrix()
    assert np.allclose(uv2, uv @ A[:2, :2].T + A[:2, 2], atol=1e-7) and np.allclose(z, z2)
    # the images agree: the centroid of a drawn disc, moved through the resize and crop
    W, H = source
    img = np.zeros((H, W), np.float32)
    i = int(np.flatnonzero(seq.at(0).in_image(uv, z) & new.at(0).in_image(uv2, z2))[0])
    r = 0.02 * W
    x0, y0 = int(uv[i, 0] - r - 2), int(uv[i, 1] - r - 2)
    yy, xx = np.mgrid[y0:y0 + int(2 * r + 5), x0:x0 + int(2 * r + 5)]
    img[yy, xx] = (xx - uv[i, 0]) ** 2 + (yy - uv[i, 1]) ** 2 <= r * r
    out = cf.image(img)
    assert out.shape == (size[1], size[0])
    ys, xs = np.nonzero(out > 0)
    w = out[ys, xs]
    centre = np.array([(xs * w).sum() / w.sum(), (ys * w).sum() / w.sum()])
    assert np.abs(centre - uv2[i]).max() < 0.1, (centre, uv2[i])


def test_common_size_and_the_identity():
    assert common_size([(1088, 1920), (1080, 1920), (1088, 1920)]) == (1080, 1920)
    assert common_size([(3840, 2160), (1920, 1080)]) == (1920, 1080)
    cf = Conform.to((1920, 1080), (1920, 1080))
    img = np.arange(1080 * 1920, dtype=np.uint32).reshape(1080, 1920)
    assert cf.identity and cf.kept == 1.0 and cf.image(img) is img
    assert np.array_equal(cf.matrix(), np.eye(3))
    # a crop keeps the pixels it keeps, and says how much of the view that is
    cf = Conform.to((1088, 1920), (1080, 1920))
    assert cf.scale == (1.0, 1.0) and cf.offset == (4, 0) and abs(cf.kept - 1080 / 1088) < 1e-12
    img = np.arange(1920 * 1088, dtype=np.uint32).reshape(1920, 1088)
    assert np.array_equal(cf.image(img), img[:, 4:1084])
    with pytest.raises(ValueError, match="1920x1088, the conform is for 1088x1920"):
        cf.image(img.T)


def test_a_matte_conformed_is_a_matte():
    """Binary in, binary out (0 / 255); a matte enlarged 2x by repeating pixels comes back exact."""
    rng = np.random.default_rng(1)
    m = (rng.random((45, 80)) > 0.7).astype(np.uint8) * 255
    big = cv2.resize(m, (160, 90), interpolation=cv2.INTER_NEAREST)
    back = Conform.to((160, 90), (80, 45)).matte(big)
    assert back.dtype == np.uint8 and set(np.unique(back)) <= {0, 255}
    assert np.array_equal(back, m)
