"""Chroma at full resolution for 4:2:0 footage (``workbench.capture.keying.chroma``).

The rule of :func:`restore_chroma` on a two-colour edge, its tiles equal to the whole image's
(:func:`restore_chroma_at`), ``restore_chroma="auto"`` per footage, and a small static scene
of far players (13-25 px tall, legs one or two pixels wide) written as the sessions' footage
is (Motion-JPEG q92, 4:2:0, through :class:`VideoWriters`) and keyed against its plate: the
decoded chroma alone finds less of the bodies than the floor, with the restored chroma more.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from workbench.capture.keying import KeyingParams
from workbench.capture.keying.chroma import _block_mean, restore_chroma, restore_chroma_at
from workbench.capture.keying.colour import fit_pitch_colour_model
from workbench.capture.keying.frame import key_frame
from workbench.capture.keying.plates import BackgroundPlate
from workbench.capture.keying.session import _chroma_for

GRASS = (62, 128, 52)


def _subsample(rgb: np.ndarray) -> np.ndarray:
    """4:2:0 as FFmpeg's Motion-JPEG decodes it: each 2 x 2 block's mean chroma over the block."""
    ycc = cv2.cvtColor(rgb, cv2.COLOR_RGB2YCrCb).astype(np.float32)
    for ch in (1, 2):
        ycc[..., ch] = _block_mean(ycc[..., ch])
    return cv2.cvtColor(np.clip(np.round(ycc), 0, 255).astype(np.uint8), cv2.COLOR_YCrCb2RGB)


def _chroma(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2YCrCb)[..., 1:].astype(float)


def test_a_one_pixel_limb_gets_its_own_chroma_back():
    """A yellow line one pixel wide on grass: 4:2:0 gives it half the grass's chroma, the fit
    on the luma gives its own back (within a few levels); the grass beside it keeps its own."""
    img = np.empty((24, 24, 3), np.uint8)
    img[:] = GRASS
    img[:, 11] = (230, 220, 60)                 # odd column: its 2 x 2 blocks hold one grass column
    dec = _subsample(img)
    truth, before, after = _chroma(img), _chroma(dec), _chroma(restore_chroma(dec))
    inner = (slice(4, 20),)
    err_before = np.abs(before[inner][:, 11] - truth[inner][:, 11]).max()
    err_after = np.abs(after[inner][:, 11] - truth[inner][:, 11]).max()
    assert err_before > 20                      # the block's mean: half the kit, half the grass
    assert err_after < 4
    assert np.abs(after[inner][:, 10] - truth[inner][:, 10]).max() < 4   # the grass pixel of the block


def test_flat_luma_gives_the_decoded_chromas_mean():
    """Where the luma does not vary (a kit of the grass's luma) the slope is 0: the chroma is
    the decoded chroma's mean over 5 x 5 (two 3 x 3 means), no edge is invented."""
    g = cv2.cvtColor(np.array([[GRASS]], np.uint8), cv2.COLOR_RGB2YCrCb)[0, 0].astype(int)
    ycc = np.empty((16, 16, 3), np.uint8)
    ycc[:] = g
    ycc[:, 7, 1] = g[1] + 30                    # a chroma-only edge
    dec = cv2.cvtColor(_subsample(cv2.cvtColor(ycc, cv2.COLOR_YCrCb2RGB)), cv2.COLOR_RGB2YCrCb)
    assert np.ptp(dec[..., 0]) == 0             # the luma is flat
    out = cv2.cvtColor(restore_chroma(cv2.cvtColor(dec, cv2.COLOR_YCrCb2RGB)), cv2.COLOR_RGB2YCrCb).astype(float)
    box = lambda a: cv2.boxFilter(a, -1, (3, 3), borderType=cv2.BORDER_REFLECT)  # noqa: E731
    want = box(box(dec[..., 1].astype(np.float32)))
    assert np.abs(out[..., 1] - want).max() <= 1.5
    assert out[..., 1].max() <= dec[..., 1].max() + 1   # nothing sharper than the decoded edge


def test_tiles_are_the_whole_images_values():
    """:func:`restore_chroma_at` restores only the tiles that hold its pixels, with the whole
    image's values there, at the image's edges too."""
    rng = np.random.default_rng(3)
    img = np.empty((100, 130, 3), np.uint8)
    img[:] = GRASS
    for _ in range(8):
        y, x = rng.integers(0, 90), rng.integers(0, 120)
        img[y:y + 9, x:x + rng.integers(1, 4)] = rng.integers(0, 256, 3)
    dec = _subsample(np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8))
    whole = restore_chroma(dec)
    ys, xs = np.nonzero(np.ones(img.shape[:2], bool))
    assert np.array_equal(restore_chroma_at(dec, ys, xs), whole[ys, xs])
    pick = rng.choice(len(ys), 50, replace=False)
    pick = np.concatenate([pick, [0, len(ys) - 1]])          # the corners
    assert np.array_equal(restore_chroma_at(dec, ys[pick], xs[pick]), whole[ys[pick], xs[pick]])
    assert restore_chroma_at(dec, ys[:0], xs[:0]).shape == (0, 3)


class _FakeSession:
    def __init__(self, fourcc):
        self.fourcc = fourcc

    def footage_fourcc(self, c):
        return self.fourcc


@pytest.mark.parametrize("fourcc, want", [("MJPG", "on"), ("avc1", "on"), ("FFV1", "off"), (None, "off")])
def test_auto_is_on_for_lossy_video_only(fourcc, want):
    assert _chroma_for(_FakeSession(fourcc), 0, KeyingParams()).restore_chroma == want
    assert _chroma_for(_FakeSession(fourcc), 0, KeyingParams(restore_chroma="off")).restore_chroma == "off"


def _far_players(seed: int, h: int = 240, w: int = 320, n: int = 12):
    """Plate (lossless), frame with n far players (soft edges as the renderer's), their truth matte."""
    rng = np.random.default_rng(seed)
    plate = np.empty((h, w, 3), np.float32)
    plate[:] = GRASS
    for x0 in range(0, w, 48):
        plate[:, x0:x0 + 24] = (70, 140, 58)
    plate = np.clip(plate + rng.normal(0, 1.5, plate.shape), 0, 255)
    alpha = np.zeros((h, w), np.float32)
    colour = np.zeros((h, w, 3), np.float32)
    kits = [(200, 40, 45), (40, 60, 170), (230, 220, 60), (20, 20, 25), (240, 240, 240), (160, 60, 160)]
    skin = (190, 140, 110)

    def put(y0, y1, x0, x1, c):
        alpha[y0:y1, x0:x1] = 1
        colour[y0:y1, x0:x1] = c

    for i in range(n):
        y, x, ht = int(rng.integers(20, h - 40)), int(rng.integers(10, w - 20)), int(rng.integers(13, 26))
        hd, bw, lw = max(2, ht // 7), max(3, ht // 4), int(rng.integers(1, 3))
        put(y, y + hd, x + 1, x + 1 + max(2, hd - 1), skin)
        put(y + hd, y + ht // 2, x, x + bw, kits[i % len(kits)])
        put(y + ht // 2, y + ht * 2 // 3, x, x + bw, kits[(i + 3) % len(kits)])
        put(y + ht * 2 // 3, y + ht, x, x + lw, skin)                 # legs one or two pixels wide
        put(y + ht * 2 // 3, y + ht, x + bw - lw, x + bw, skin)
    soft = cv2.GaussianBlur(alpha, (0, 0), 0.6)                        # render._composite's edge
    col = cv2.GaussianBlur(colour * alpha[..., None], (0, 0), 0.6) / np.maximum(soft, 1e-3)[..., None]
    img = np.clip(np.round(soft[..., None] * col + (1 - soft[..., None]) * plate), 0, 255).astype(np.uint8)
    return plate.astype(np.uint8), img, alpha > 0.5


def _footage(img: np.ndarray, folder) -> np.ndarray:
    """The frame as a session's footage holds it: Motion-JPEG q92 (4:2:0), decoded by OpenCV's FFmpeg."""
    from workbench.session.video import VideoFrames, VideoWriters

    vw = VideoWriters(folder, ["cam"], (img.shape[1], img.shape[0]), 25.0)
    vw.write(img[None])
    reader = VideoFrames(vw.close()[0])
    try:
        assert reader.fourcc == "MJPG"
        return reader.read(0)
    finally:
        reader.close()


def test_far_players_on_4_2_0_footage_are_found(tmp_path):
    """Static key of four scenes of far players. With the restored chroma the key keeps every
    pixel the decoded chroma keeps and finds more of the bodies: pooled recall 0.982 with the
    decoded chroma alone (the keyer before ``restore_chroma``), 0.995 with it. (IoU falls
    here, 0.803 -> 0.789 on average: the extra pixels at the soft edges are mostly outside
    the truth's 0.5 level; on the demo scene IoU and the hull rise, README, Keying.) Floor
    0.99, between the two."""
    found = found_off = n = 0
    for seed in range(4):
        plate, img, truth = _far_players(seed)
        frame = _footage(img, tmp_path / str(seed))
        model = fit_pitch_colour_model(plate)
        bp = BackgroundPlate(image=plate, grass_fraction=np.ones(truth.shape, np.float32),
                             paint_fraction=np.zeros(truth.shape, np.float32))
        on = key_frame(frame, model, plate=bp, params=KeyingParams(restore_chroma="on"))
        off = key_frame(frame, model, plate=bp, params=KeyingParams(restore_chroma="off"))
        assert not (off & ~on).any()
        found, found_off, n = found + np.count_nonzero(on & truth), found_off + np.count_nonzero(off & truth), n + truth.sum()
    assert found / n >= 0.99
    assert found_off / n < 0.99                 # the decoded chroma alone
