"""The keying's faster computations give the values of the plain ones they replace, bit for bit.

Each test compares a shortcut of ``workbench.capture.keying`` with the computation it stands
for (written out here as the keying did it before): the operator cameras' first plate test
(:func:`~workbench.capture.keying.registration._warped_stage1`, pixels looked up through one
warp of an index image instead of warping the bounds whole), the pixel lists of
:func:`~workbench.capture.keying.frame._nonzero`, the colour model's quadratic form, the
marking agreement with the plate's paint computed once, and a static key on the whole
frame where the mosaic of its candidate boxes would be bigger.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from workbench.capture.keying.colour import _quadratic_form, fit_pitch_colour_model
from workbench.capture.keying.frame import _nonzero
from workbench.capture.keying.geometry import enclosed_paint, marking_agreement
from workbench.capture.keying.registration import WarpedPlate, _warped_stage1, plate_bounds


def _pitch(h: int, w: int, seed: int) -> np.ndarray:
    """A mown pitch with lines, boards and a few players, RGB uint8."""
    rng = np.random.default_rng(seed)
    img = np.empty((h, w, 3), np.uint8)
    img[:] = (60, 125, 50)
    for x0 in range(0, w, 40):
        img[:, x0:x0 + 20] = (70, 140, 58)
    img[:h // 8] = (30, 30, 120)                      # boards
    img[:, w // 2 - 1:w // 2 + 2] = (235, 235, 230)   # halfway line
    img[h // 3:h // 3 + 3] = (235, 235, 230)
    for _ in range(6):
        y, x = rng.integers(h // 4, h - 30), rng.integers(10, w - 20)
        img[y:y + 24, x:x + 8] = rng.integers(0, 256, 3)
    noise = rng.normal(0, 3, img.shape)
    return np.clip(img + noise, 0, 255).astype(np.uint8)


def _dense_stage1(frame, plate, n=2):
    """The first plate test as the keying did it before: each plate frame's bounds warped
    whole (nearest neighbour), then ``cv2.inRange`` of the frame as RGBA."""
    Hh, Ww = frame.shape[:2]
    rgba = cv2.cvtColor(frame, cv2.COLOR_RGB2RGBA)
    ok = np.full((Hh, Ww), 255, np.uint8)
    paint = np.zeros((Hh, Ww), np.uint8)
    flags = cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP
    for k in range(min(n, len(plate))):
        Hm = np.asarray(plate.homographies[k], np.float64)
        lo_k, hi_k = plate.bounds[k]
        lo_w = cv2.warpPerspective(lo_k, Hm, (Ww, Hh), flags=flags, borderMode=cv2.BORDER_CONSTANT,
                                   borderValue=(255, 255, 255, 0))
        hi_w = cv2.warpPerspective(hi_k, Hm, (Ww, Hh), flags=flags, borderMode=cv2.BORDER_CONSTANT,
                                   borderValue=(0, 0, 0, 0))
        cv2.bitwise_and(ok, cv2.inRange(rgba, lo_w, hi_w), dst=ok)
        cv2.add(paint, cv2.extractChannel(lo_w, 3), dst=paint)
    return ok > 0, paint


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_stage1_at_pixels_equals_the_whole_warp(seed):
    h, w = 270, 480
    rng = np.random.default_rng(seed)
    frames = [_pitch(h, w, seed + 10 * k) for k in range(3)]
    model = fit_pitch_colour_model(frames[0])
    # pans and a zoom with some perspective: parts of the frame map outside the plate frames
    homs = []
    for k in (1, 2):
        Hm = np.array([[1.0 + 0.01 * k, 0.003, rng.uniform(-40, 40)], [-0.002, 1.0, rng.uniform(-20, 20)],
                       [rng.uniform(-2e-5, 2e-5), rng.uniform(-2e-5, 2e-5), 1.0]])
        homs.append(Hm)
    plate = WarpedPlate(frames[1:], homs, [1, 2])
    plate.ensure(model, 8.0)
    frame = frames[0]
    settled, paint = _dense_stage1(frame, plate)
    # every pixel, and a sparse subset (as key_frame passes the pixels that are not grass)
    for ys, xs in (np.nonzero(np.ones((h, w), bool)), np.nonzero(rng.random((h, w)) < 0.2)):
        s, p, n = _warped_stage1(frame, ys, xs, plate)
        assert n == 2
        assert np.array_equal(s, settled[ys, xs])
        assert np.array_equal(p, np.where(settled[ys, xs], paint[ys, xs], 0))
    # some pixels settle (lines, boards), some fall outside a plate frame, some differ
    assert 0 < settled.sum() < settled.size


def test_stage1_bounds_of_a_plate_frame_of_another_size():
    frame = _pitch(120, 160, 3)
    other = cv2.resize(_pitch(90, 200, 4), (200, 90))
    model = fit_pitch_colour_model(frame)
    Hm = np.array([[1.2, 0.0, -5.0], [0.0, 0.8, 3.0], [0.0, 0.0, 1.0]])
    plate = WarpedPlate([other], [Hm], [1], [plate_bounds(other, model)])
    settled, paint = _dense_stage1(frame, plate)
    ys, xs = np.nonzero(np.ones(frame.shape[:2], bool))
    s, p, n = _warped_stage1(frame, ys, xs, plate)
    assert n == 1 and np.array_equal(s, settled.reshape(-1)) and np.array_equal(p, np.where(s, paint.reshape(-1), 0))


def test_nonzero_is_numpys():
    rng = np.random.default_rng(0)
    for m in (rng.random((37, 53)) < 0.3, np.zeros((10, 12), bool), np.ones((4, 5), bool)):
        ys, xs = _nonzero(m)
        ry, rx = np.nonzero(m)
        assert np.array_equal(ys, ry) and np.array_equal(xs, rx)


def test_quadratic_form_is_einsums_to_the_bit():
    rng = np.random.default_rng(0)
    for n in (1, 7, 1000, 300_001):
        d = rng.normal(0, rng.uniform(0.01, 1.0), (n, 2))
        A = np.linalg.inv(np.cov(rng.normal(0, 1, (2, 40))))
        assert np.array_equal(_quadratic_form(d, A), np.einsum("ni,ij,nj->n", d, A, d))


def test_marking_agreement_with_the_paint_given_is_the_same():
    frame = _pitch(200, 320, 5)
    model = fit_pitch_colour_model(frame)
    on = np.zeros(frame.shape[:2], bool)
    on[:, 158:163] = True
    off = np.roll(on, 40, axis=1)
    paint = enclosed_paint(frame, model)
    for mk in (on, off):
        assert marking_agreement(frame, model, mk, paint=paint) == marking_agreement(frame, model, mk)
    assert marking_agreement(frame, model, on) > marking_agreement(frame, model, off)


def test_difference_key_broadcast_is_the_broadcast_copy():
    from workbench.capture.keying.difference import difference_key

    rng = np.random.default_rng(0)
    cur = rng.integers(0, 256, (500, 3), np.uint8)
    samples = np.clip(cur[None].astype(int) + rng.integers(-40, 40, (6, 500, 3)), 0, 255).astype(np.uint8)
    d = difference_key(cur, samples)
    assert d.shape == (6, 500)
    assert np.array_equal(d, difference_key(np.broadcast_to(cur, samples.shape).copy(), samples))
    assert 0 < d.sum() < d.size
    with pytest.raises(Exception, match="broadcastable"):
        difference_key(cur, samples[:, :400])


def test_a_static_key_over_most_of_the_frame_is_the_mosaics(monkeypatch):
    """Footage that differs from its plate over much of the frame (a real recording without
    an empty plate: Pose2Sim's demo, hundreds of candidate boxes whose mosaic is 1.2-2
    frames) is keyed on the whole frame, once, keeping what the boxes hold: the matte of the
    mosaic but for pixels next to the boxes' edges, where the whole frame gives the
    unmixing more context (none here; 105 of 5.1 million foreground pixels on 80 of
    Pose2Sim's camera-frames)."""
    from workbench.capture.keying import difference as D
    from workbench.capture.keying.params import KeyingParams
    from workbench.capture.keying.plates import BackgroundPlate

    rng = np.random.default_rng(5)
    h, w = 360, 640
    plate = _pitch(h, w, 1)
    frame = plate.copy()
    # many scattered changes (a crowd, flicker), each its own candidate box, and players
    for _ in range(400):
        y, x = rng.integers(0, h - 6), rng.integers(0, w - 6)
        frame[y:y + rng.integers(2, 6), x:x + rng.integers(2, 6)] = rng.integers(0, 256, 3)
    for _ in range(8):
        y, x = rng.integers(40, h - 40), rng.integers(10, w - 20)
        frame[y:y + 30, x:x + 9] = rng.integers(0, 256, 3)
    bp = BackgroundPlate(image=plate, grass_fraction=np.ones((h, w), np.float32),
                         paint_fraction=np.zeros((h, w), np.float32))
    params = KeyingParams(restore_chroma="on")
    shapes = []
    real = D.unmix_key

    def spy(f, p, prm):
        shapes.append(f.shape[:2])
        return real(f, p, prm)

    monkeypatch.setattr(D, "unmix_key", spy)
    whole = D.plate_difference_key(frame, bp, params)
    assert shapes == [(h, w), (h, w)], shapes                     # both chromas, on the frame itself
    monkeypatch.setattr(D, "WHOLE_FRAME_SHARE", float("inf"))
    shapes.clear()
    mosaic = D.plate_difference_key(frame, bp, params)
    assert shapes[0][0] * shapes[0][1] > h * w                    # the mosaic would have been bigger
    assert mosaic.sum() > 2000 and np.array_equal(whole, mosaic)
