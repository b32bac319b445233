"""Full-resolution chroma for 4:2:0 footage: the chroma planes re-estimated from the luma.

Part of :mod:`workbench.capture.keying` (paper section 3.1); see its docstring for the method.

Broadcast and Motion-JPEG footage keeps one chroma sample per 2 x 2 pixels (4:2:0) and the
decoder repeats it over the block. A player 13-25 px tall with legs one or two pixels wide
is then mostly blocks whose chroma mixes his kit with the grass, and a key that tests
colour cannot say which pixel of the block is which. The luma is at full resolution, and
locally (a 3 x 3 window) the scene is two colours, kit and grass, so chroma is an affine
function of luma there (the colour-line model). The decoder's degradation of the chroma,
``D`` (the 2 x 2 mean, repeated over the block), is linear, so the same affine function
maps the luma degraded by ``D`` onto the decoded chroma; it is fitted per window by least
squares and applied to the full-resolution luma: the guided filter of He, Sun and Tang
(2010, 2013) with ``D(Y)`` as the regressor and ``Y`` as the guide. Where the luma does
not vary (a kit of the grass's luma, flat grass) the ridge ``eps`` takes the slope to zero
and the chroma is the decoded chroma's local mean: no edge is invented. (The decoder's
``D`` matters: OpenCV's FFmpeg repeats the block's chroma, which is what the demo's footage
and an analyst's video read through :class:`~workbench.session.video.VideoFrames` hold;
libjpeg interpolates it, and footage with full chroma, 4:4:4 or lossless, is only blurred
by this, so ``KeyingParams.restore_chroma`` ``"auto"`` leaves lossless footage alone.)
"""

from __future__ import annotations

import numpy as np

__all__ = ["restore_chroma", "restore_chroma_at"]


def _block_mean(y: np.ndarray) -> np.ndarray:
    """``D(y)``: the mean of each 2 x 2 block (from (0, 0)) repeated over the block; an odd
    last row or column is its own block's value. float32, the shape of ``y``."""
    import cv2

    h, w = y.shape
    h2, w2 = h - h % 2, w - w % 2
    out = y.copy()
    if h2 and w2:
        small = cv2.resize(y[:h2, :w2], (w2 // 2, h2 // 2), interpolation=cv2.INTER_AREA)
        out[:h2, :w2] = cv2.resize(small, (w2, h2), interpolation=cv2.INTER_NEAREST)
    return out


def restore_chroma(rgb: np.ndarray, radius: int = 1, eps: float = 16.0) -> np.ndarray:
    """An image's chroma at full resolution, fitted on its luma (the module docstring's rule).

    In YCrCb (``cv2.COLOR_RGB2YCrCb``), for each chroma plane ``C`` and each window of
    ``(2 radius + 1)^2`` pixels: ``C ~ a D(Y) + b`` by least squares with a ridge ``eps``
    on ``a`` (``a = cov(D(Y), C) / (var(D(Y)) + eps)``); each pixel's chroma is then
    ``mean(a) Y + mean(b)`` over the windows that hold it (where ``D(Y)`` is flat, ``a`` is
    0 and this is the mean of the decoded chroma over 5 x 5 pixels). The luma is kept.

    Parameters
    ----------
    rgb : ndarray of uint8, shape (h, w, 3)
        Decoded 4:2:0 footage (or a crop of it whose origin is at even image coordinates,
        so that its 2 x 2 blocks are the codec's).
    radius : int
        Window radius, pixels (1: 3 x 3, about one player's limb and the grass beside it).
    eps : float
        Ridge on the slope, squared grey levels: in a window whose degraded luma varies by
        less than about ``sqrt(eps)`` the slope shrinks towards 0.

    Returns
    -------
    ndarray of uint8, shape (h, w, 3)
        RGB.
    """
    import cv2

    rgb = np.ascontiguousarray(rgb, np.uint8)
    ycc = cv2.cvtColor(rgb, cv2.COLOR_RGB2YCrCb)
    y = ycc[..., 0].astype(np.float32)
    yl = _block_mean(y)
    k = (2 * radius + 1, 2 * radius + 1)

    def box(a):
        return cv2.boxFilter(a, -1, k, borderType=cv2.BORDER_REFLECT)

    m_i = box(yl)
    v_i = box(yl * yl) - m_i * m_i + np.float32(eps)
    for ch in (1, 2):
        p = ycc[..., ch].astype(np.float32)
        m_p = box(p)
        a = (box(yl * p) - m_i * m_p) / v_i
        b = m_p - a * m_i
        ycc[..., ch] = np.clip(box(a) * y + box(b) + np.float32(0.5), 0, 255).astype(np.uint8)
    return cv2.cvtColor(ycc, cv2.COLOR_YCrCb2RGB)


def restore_chroma_at(frame: np.ndarray, ys: np.ndarray, xs: np.ndarray, tile: int = 32, radius: int = 1,
                      eps: float = 16.0) -> np.ndarray:
    """The colours of :func:`restore_chroma` of a whole frame at some of its pixels.

    Only the ``tile`` x ``tile`` tiles (from the image origin) that hold the pixels are
    restored, each from a crop with a margin of ``2 radius + 2`` pixels (rounded up to
    even), what the rule reads beyond it (the image's edge reflected, as the whole frame's
    is), so the colours are those of restoring the whole frame. The crops are stacked into
    one image and restored in one call; the frame is not copied.

    Parameters
    ----------
    frame : ndarray of uint8, shape (H, W, 3)
        RGB, decoded 4:2:0 footage.
    ys, xs : ndarray of int, shape (N,)
        The pixels.
    tile : int
        Tile size, pixels (even).
    radius, eps
        As :func:`restore_chroma`.

    Returns
    -------
    ndarray of uint8, shape (N, 3)
        RGB.
    """
    import cv2

    H, W = frame.shape[:2]
    ys, xs = np.asarray(ys, np.int64), np.asarray(xs, np.int64)
    if not len(ys):
        return np.zeros((0, 3), np.uint8)
    tw = -(-W // tile)
    tid = ys // tile * tw + xs // tile
    idx = np.unique(tid)
    m = 2 * radius + 2
    m += m % 2
    s = tile + 2 * m
    stack = np.empty((len(idx) * s, s, 3), np.uint8)
    for i, (y0, x0) in enumerate(zip(idx // tw * tile - m, idx % tw * tile - m)):
        ya, yb, xa, xb = max(y0, 0), min(y0 + s, H), max(x0, 0), min(x0 + s, W)
        crop = frame[ya:yb, xa:xb]
        if (ya, yb, xa, xb) != (y0, y0 + s, x0, x0 + s):
            crop = cv2.copyMakeBorder(crop, ya - y0, y0 + s - yb, xa - x0, x0 + s - xb, cv2.BORDER_REFLECT)
        stack[i * s:(i + 1) * s] = crop
    rest = restore_chroma(stack, radius, eps)
    i = np.searchsorted(idx, tid)
    return rest[i * s + m + ys % tile, m + xs % tile]
