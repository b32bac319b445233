"""Clean-up of mattes: the area the grass encloses, reach masks, openings, small components, holes and support.

Part of :mod:`workbench.capture.keying` (paper section 3.1); see its docstring for the method.
"""

from __future__ import annotations

import numpy as np

from workbench.capture.keying.checks import _check_mask
from workbench.errors import DataError

__all__ = ["grass_area", "clean_matte", "keep_supported"]


def grass_area(grass: np.ndarray, close_px: float = 12.0, scale: int = 4) -> np.ndarray:
    """The area the grass encloses: the grass with its holes filled.

    The grass mask is reduced to 1/``scale`` size, opened (grass-coloured specks in the
    crowd go), closed by a disk of ``close_px`` (the lines no longer cut it), and every
    non-grass component that does not touch the image border is filled: players, lines
    and shadows on the pitch are inside; the boards, the stands and anything touching the
    border are not. The result is shrunk by one reduced pixel, so mixed pixels along the
    edge of the boards stay outside.

    Parameters
    ----------
    grass : ndarray of bool, shape (H, W)
    close_px : float
        Diameter of the closing disk, full-size pixels (wider than a line).
    scale : int
        Reduction factor.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    import cv2

    H, W = grass.shape
    small = cv2.resize(grass.view(np.uint8) * np.uint8(255), (-(-W // scale), -(-H // scale)),
                       interpolation=cv2.INTER_AREA) >= 128
    small = cv2.morphologyEx(small.view(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    d = max(3, int(round(close_px / scale)) | 1)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (d, d))
    closed = cv2.morphologyEx(small, cv2.MORPH_CLOSE, k, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    _, lab, st, _ = cv2.connectedComponentsWithStats((closed == 0).view(np.uint8), connectivity=4)
    x, y, w, h = (st[:, cv2.CC_STAT_LEFT], st[:, cv2.CC_STAT_TOP], st[:, cv2.CC_STAT_WIDTH],
                  st[:, cv2.CC_STAT_HEIGHT])
    hh, ww = closed.shape
    hole = ~((x == 0) | (y == 0) | (x + w == ww) | (y + h == hh))
    hole[0] = False
    area = (closed > 0) | hole[lab]
    area = cv2.erode(area.view(np.uint8), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return cv2.resize(area, (W, H), interpolation=cv2.INTER_NEAREST).view(bool)


def _reach_mask(seed: np.ndarray, mask: np.ndarray, steps: int) -> np.ndarray:
    """Pixels of ``mask`` within ``steps`` 8-connected steps of ``seed`` through ``seed | mask``; bool (H, W)."""
    import cv2

    S = seed.astype(np.uint8)
    x, y, w, h = cv2.boundingRect(S)
    pad = steps + 1
    sl = (slice(max(y - pad, 0), y + h + pad), slice(max(x - pad, 0), x + w + pad))
    s = S[sl]
    m = (seed[sl] | mask[sl]).view(np.uint8)
    k = np.ones((3, 3), np.uint8)
    for _ in range(steps):
        s = cv2.dilate(s, k) & m
    out = np.zeros(seed.shape, bool)
    out[sl] = s.view(bool)
    return out & mask


def clean_matte(mask: np.ndarray, open_px: int = 0, close_px: int = 0, min_area_px: int = 10,
                max_hole_px: int = 10, keep_near_px: int = 0) -> np.ndarray:
    """Morphological clean-up of a matte.

    Opening (radius ``open_px``) removes specks and one-pixel slivers, closing (radius
    ``close_px``) bridges small gaps; then connected components (8-connected) smaller than
    ``min_area_px`` are removed and holes (background components not touching the image
    border) up to ``max_hole_px`` are filled. With ``keep_near_px`` > 0, a component smaller
    than ``min_area_px`` stays when it lies within ``keep_near_px`` (chessboard distance) of
    one that is not: a limb or a boot the key cut off its player by a pixel is his, a speck
    away from everyone is not.

    Parameters
    ----------
    mask : ndarray of bool, shape (H, W)
    open_px, close_px : int
        Radii of elliptical structuring elements, pixels (0: skip).
    min_area_px, max_hole_px : int
        Areas, pixels.
    keep_near_px : int
        Reach within which a small component stays, pixels (0: none).

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    import cv2

    m = np.ascontiguousarray(mask, dtype=np.uint8)
    if open_px > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * open_px + 1, 2 * open_px + 1))
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, k)
    if close_px > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * close_px + 1, 2 * close_px + 1))
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, k)
    if not m.any():
        return m.astype(bool)
    # connected components only where there is foreground: blobs of 8 x 8 blocks (grown by
    # one block, so each crop has a background margin and holes cannot touch its edge)
    H, W = m.shape
    b = 8
    occ = cv2.resize(m * np.uint8(255), (-(-W // b), -(-H // b)), interpolation=cv2.INTER_AREA) > 0
    if occ.mean() > 0.25:
        _clean_crop(m, min_area_px, max_hole_px, keep_near_px)
        return m.astype(bool)
    occ = cv2.dilate(occ.view(np.uint8), np.ones((3, 3), np.uint8))
    n, lab, st, _ = cv2.connectedComponentsWithStats(occ, connectivity=8)
    for i in range(1, n):
        bx, by, bw, bh = st[i, :4]
        ys_, xs_ = slice(by * b, min((by + bh) * b, H)), slice(bx * b, min((bx + bw) * b, W))
        sub = m[ys_, xs_]
        # only this blob's pixels (another blob's box may overlap this one)
        sel = np.repeat(np.repeat(lab[by:by + bh, bx:bx + bw] == i, b, axis=0), b, axis=1)[:sub.shape[0], :sub.shape[1]]
        part = np.where(sel, sub, 0).astype(np.uint8)
        _clean_crop(part, min_area_px, max_hole_px, keep_near_px)
        sub[sel] = part[sel]
    return m.astype(bool)


def _clean_crop(sub: np.ndarray, min_area_px: int, max_hole_px: int, keep_near_px: int = 0) -> None:
    """Remove small components and fill small holes of a uint8 crop, in place.

    A small component within ``keep_near_px`` (chessboard) of a component that is not
    small stays. The crops of :func:`clean_matte` have a margin of 8 px, so every kept
    component within reach of a small one is in its crop.
    """
    import cv2

    if min_area_px > 1:
        n, lab, st, _ = cv2.connectedComponentsWithStats(sub, connectivity=8)
        small = st[:, cv2.CC_STAT_AREA] < min_area_px
        small[0] = False
        if small.any() and keep_near_px > 0 and n > 1 and not small[1:].all():
            big = ~small
            big[0] = False
            small &= ~_within_reach(lab, big, keep_near_px)
        if small.any():
            sub[small[lab]] = 0
    if max_hole_px > 0:
        inv = (sub == 0).view(np.uint8)
        n, lab, st, _ = cv2.connectedComponentsWithStats(inv, connectivity=4)
        sx, sy, sw, sh = (st[:, cv2.CC_STAT_LEFT], st[:, cv2.CC_STAT_TOP], st[:, cv2.CC_STAT_WIDTH],
                          st[:, cv2.CC_STAT_HEIGHT])
        # a background component touching the crop's edge is outside, not a hole
        border = (sx == 0) | (sy == 0) | (sx + sw == sub.shape[1]) | (sy + sh == sub.shape[0])
        hole = (st[:, cv2.CC_STAT_AREA] <= max_hole_px) & ~border
        hole[0] = False                     # label 0: the foreground
        if hole.any():
            sub[hole[lab]] = 1


def keep_supported(matte: np.ndarray, support: np.ndarray | None, reach_px: int = 0,
                   source: str = "matte") -> np.ndarray:
    """The components of a matte that stand on the ground, and those next to them.

    A person on the pitch has his feet on the grass (or, jumping, a little above it), so
    every player's component reaches the image of the grass below a small height
    (``support``: :func:`~workbench.capture.keying.geometry.ground_region` at
    ``KeyingParams.support_height_m``). A component that does not (8-connected) lies wholly
    above the far boards in the image: a patch of the crowd or a board's top edge that a
    registration error of a few pixels keyed. It goes, unless it lies within ``reach_px``
    (chessboard distance) of a component that stays: a raised arm or a head the key cut
    off its player belongs to him (the conservative hull is carved by every miss).

    Parameters
    ----------
    matte : ndarray, shape (H, W)
        Read as bool.
    support : ndarray, shape (H, W), or None
        The image of the grass up to the support height, read as bool; None keeps every
        component.
    reach_px : int
        Pixels.
    source : str
        Named in errors.

    Returns
    -------
    ndarray of bool, shape (H, W)
        The (bool) matte itself when every component stays, else a copy without the others.

    Raises
    ------
    DataError
        A matte that is not 2-D, or a support of another shape.
    """
    import cv2

    matte = np.asarray(matte).astype(bool, copy=False)
    if matte.ndim != 2:
        raise DataError(source, f"matte has shape {matte.shape}, expected (H, W)")
    if support is None or not matte.any():
        return matte
    support = _check_mask(support, matte.shape, source, "support")
    m8 = np.ascontiguousarray(matte).view(np.uint8)
    # labels without stats: the stats cost seven times the labelling on a full-HD matte
    n, lab = cv2.connectedComponents(m8, connectivity=8)
    # the matte's pixels only (a few percent of the image): their labels and support
    pts = cv2.findNonZero(m8).reshape(-1, 2)
    ys, xs = pts[:, 1], pts[:, 0]
    lp = lab[ys, xs]
    keep = np.bincount(lp[support[ys, xs]], minlength=n) > 0
    keep[0] = False
    drop = np.nonzero(~keep[1:])[0] + 1
    if not len(drop):
        return matte
    r = max(int(reach_px), 0)
    if len(drop) > 32:
        # many small pieces: the whole image at once beats a box per piece
        if r > 0 and keep.any():
            keep = _within_reach(lab, keep, r)
        return keep[lab]
    # each component's pixels from one sort of the labels
    order = np.argsort(lp, kind="stable")
    start = np.searchsorted(lp[order], np.arange(n + 1))
    H, W = matte.shape
    out = matte.copy()
    for k in drop:
        idx = order[start[k]:start[k + 1]]
        ky, kx = ys[idx], xs[idx]
        if r > 0 and keep.any():
            # a kept component within reach: look in the box grown by reach
            y0, y1 = max(int(ky.min()) - r, 0), min(int(ky.max()) + r + 1, H)
            x0, x1 = max(int(kx.min()) - r, 0), min(int(kx.max()) + r + 1, W)
            if _within_reach(lab[y0:y1, x0:x1], keep, r)[k]:
                continue
        out[ky, kx] = False
    return out


def _within_reach(lab: np.ndarray, keep: np.ndarray, reach_px: int) -> np.ndarray:
    """The labels (n,) bool of ``lab`` (a label image or a crop of one) that are kept or lie
    within ``reach_px`` (chessboard distance) of a kept component's pixel in it; label 0
    (background) never."""
    import cv2

    near = cv2.dilate(keep[lab].view(np.uint8), np.ones((2 * reach_px + 1,) * 2, np.uint8)) > 0
    out = keep.copy()
    out[np.unique(lab[near])] = True
    out[0] = False
    return out
