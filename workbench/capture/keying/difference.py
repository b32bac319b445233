"""Difference keying against a plate: the shadow-tolerant colour difference, the unmixing key.

Part of :mod:`workbench.capture.keying` (paper section 3.1); see its docstring for the method.
"""

from __future__ import annotations

import numpy as np

from workbench.capture.keying.checks import _check_mask, check_frame
from workbench.capture.keying.chroma import restore_chroma
from workbench.capture.keying.cleaning import _reach_mask
from workbench.capture.keying.params import KeyingParams
from workbench.capture.keying.plates import BackgroundPlate
from workbench.errors import DataError

__all__ = ["unmix_alpha", "mixing_alpha", "unmix_key", "plate_difference_key", "difference_key", "unsure_band"]


def unmix_alpha(fv: np.ndarray, gv: np.ndarray, pv: np.ndarray) -> np.ndarray:
    """How much of the foreground colour each pixel holds: ``f ~ alpha g + beta p``, least squares.

    A boundary pixel's colour is a mix of the player's and the background's in proportion to
    how much of the pixel the player covers (the renderer's soft edges, a lens); ``alpha`` is
    that proportion, and ``beta`` the background's share, free so that a shadow on the plate
    (``beta`` < 1) is not read as foreground.

    Parameters
    ----------
    fv, gv, pv : ndarray of float32, shape (N, 3)
        The pixel's colour ``f``, the nearest sure-foreground colour ``g`` and the background
        (plate) colour ``p``, each in YCrCb about grey (128 subtracted from the chroma) with
        the chroma scaled by ``KeyingParams.unmix_chroma``: grey levels, weighted.

    Returns
    -------
    ndarray of float32, shape (N,)
        ``alpha``, dimensionless: the foreground fraction of each pixel (0 the plate's colour,
        1 the foreground's), from the 2 x 2 normal equations of ``(alpha, beta)``; not
        clipped, so it may fall outside [0, 1] where ``f`` is not between ``g`` and ``p``.
        A small ridge (1e-3) on ``p``'s term and a floor (1e-6) under the determinant keep a
        near-singular system (``g`` close to ``p``) finite, with a small ``alpha``.
        ``unmix_key`` thresholds it at ``KeyingParams.alpha_threshold``.
    """
    a11 = np.einsum("nk,nk->n", gv, gv)
    a12 = np.einsum("nk,nk->n", gv, pv)
    a22 = np.einsum("nk,nk->n", pv, pv) + np.float32(1e-3)
    b1 = np.einsum("nk,nk->n", gv, fv)
    b2 = np.einsum("nk,nk->n", pv, fv)
    det = a11 * a22 - a12 * a12
    return (b1 * a22 - a12 * b2) / np.maximum(det, np.float32(1e-6))


def mixing_alpha(fv: np.ndarray, gv: np.ndarray, pv: np.ndarray) -> np.ndarray:
    """The foreground fraction of each pixel as a pure mix: ``f ~ alpha g + (1 - alpha) p``.

    :func:`unmix_alpha` with the background's share tied to ``1 - alpha`` (no shadow): the
    projection of ``f - p`` on ``g - p``. Where the foreground is dark (hair, boots), ``g``
    is short and nearly parallel to ``p`` in the weighted space, and the free ``beta`` of
    :func:`unmix_alpha` reads the mixed pixel as darkened background (a small ``alpha``);
    here it stays a mix.

    Parameters
    ----------
    fv, gv, pv : ndarray of float32, shape (N, 3)
        As for :func:`unmix_alpha`.

    Returns
    -------
    ndarray of float32, shape (N,)
        ``alpha``, not clipped; 0 where ``g`` equals ``p`` (a floor of 1e-6 under ``|g - p|^2``).
    """
    d = gv - pv
    return np.einsum("nk,nk->n", fv - pv, d) / np.maximum(np.einsum("nk,nk->n", d, d), np.float32(1e-6))


def unmix_key(frame: np.ndarray, plate: np.ndarray, params: KeyingParams = KeyingParams()) -> np.ndarray:
    """Difference key of an image (or crop) against its plate, boundary pixels by unmixing.

    In YCrCb with the chroma weighted by ``unmix_chroma`` (compressed footage keeps chroma
    at half resolution), a pixel farther than ``core_diff`` from the plate colour ``P``
    that is not a shadow (the plate's RGB scaled by ``shadow_min_ratio``..1.05
    within ``shadow_residual``) is *core* foreground. A pixel within 2.5 px of the core is
    unmixed as ``F = alpha Fg + beta P`` (least squares; ``Fg`` the colour of its nearest
    core pixel, ``beta`` absorbing a shadow of the plate) and is foreground when
    ``alpha > alpha_threshold`` and it differs from the plate by ``min_diff``. The
    renderer (and a lens) mixes a boundary pixel's colour in proportion to how much of
    it the player covers, so this puts the boundary where half the pixel is covered.

    Parameters
    ----------
    frame, plate : ndarray of uint8, shape (h, w, 3)
        RGB.
    params : KeyingParams

    Returns
    -------
    ndarray of bool, shape (h, w)
    """
    import cv2

    frame = np.ascontiguousarray(frame)
    plate = np.ascontiguousarray(plate)
    h, w = frame.shape[:2]
    out = np.zeros((h, w), bool)
    fy = cv2.cvtColor(frame, cv2.COLOR_RGB2YCrCb)
    py = cv2.cvtColor(plate, cv2.COLOR_RGB2YCrCb)
    # weighted YCrCb distance; the chroma offsets cancel in differences
    wt = np.array([1.0, params.unmix_chroma ** 2, params.unmix_chroma ** 2], np.float32)
    d = cv2.absdiff(fy, py)
    dn2 = (d.astype(np.float32) ** 2) @ wt
    # candidates for the core: differing at all
    ys, xs = np.nonzero(dn2 > np.float32(params.core_diff ** 2))
    if len(ys) == 0:
        return out
    fr = frame[ys, xs].astype(np.float32)
    pr = plate[ys, xs].astype(np.float32)
    pp = np.einsum("nk,nk->n", pr, pr) + np.float32(1.0)
    a = np.einsum("nk,nk->n", fr, pr) / pp
    res2 = np.einsum("nk,nk->n", fr, fr) - a * a * pp
    # compression averages chroma over 2 x 2 pixels: at a shadow's edge a shadowed pixel
    # takes chroma from its lit neighbours, in proportion to the brightness lost
    allow = np.float32(params.shadow_residual ** 2) + np.float32(params.shadow_chroma ** 2) * pp * (1 - a) ** 2
    shadow = (a > params.shadow_min_ratio) & (a < 1.05) & (res2 < allow)
    ys, xs = ys[~shadow], xs[~shadow]
    if len(ys) == 0:
        return out
    out[ys, xs] = True
    dist, lab = cv2.distanceTransformWithLabels((~out).view(np.uint8), cv2.DIST_L2, 3,
                                                labelType=cv2.DIST_LABEL_PIXEL)
    # labels number the zero pixels (the core) in scan order, which np.nonzero follows
    ys, xs = np.nonzero(out)
    near = (dist <= 2.5) & ~out & (dn2 > np.float32(params.min_diff ** 2))
    ny, nx = np.nonzero(near)
    if len(ny):
        sw = np.sqrt(wt)
        centre = np.array([0.0, 128.0, 128.0], np.float32)
        g = (fy[ys, xs].astype(np.float32) - centre) * sw
        g = np.concatenate([np.zeros((1, 3), np.float32), g])[lab[ny, nx]]
        pv = (py[ny, nx].astype(np.float32) - centre) * sw
        fv = (fy[ny, nx].astype(np.float32) - centre) * sw
        ok = unmix_alpha(fv, g, pv) > params.alpha_threshold
        out[ny[ok], nx[ok]] = True
    return out


WHOLE_FRAME_SHARE = 1.0
""":func:`plate_difference_key` keys the whole frame instead of a mosaic of its candidate boxes
when the mosaic would be at least this share of the frame (the same work per pixel, and no
copies). On the demo's static cameras the mosaic is 1-3 % of a frame (up to 0.87 at frame 0,
which the encoder codes differently); on Pose2Sim's demo recording (no empty plate, the
boxes many and overlapping) 1.2-2 frames."""


def _pack(boxes, gap: int = 4, width: int = 2048):
    """Shelf packing of boxes (x0, y0, x1, y1) into a mosaic: (offsets (N, 2) x, y, even; mosaic (h, w))."""
    order = sorted(range(len(boxes)), key=lambda i: -(boxes[i][3] - boxes[i][1]))
    offs = np.zeros((len(boxes), 2), int)
    x = y = shelf = 0
    wmax = 0
    for i in order:
        bw, bh = boxes[i][2] - boxes[i][0], boxes[i][3] - boxes[i][1]
        if x > 0 and x + bw > width:
            y += shelf + gap
            y += y % 2
            x = shelf = 0
        offs[i] = (x, y)
        x += bw + gap
        x += x % 2
        wmax = max(wmax, x)
        shelf = max(shelf, bh)
    return offs, (y + shelf, max(wmax - gap, 1))


def plate_difference_key(frame: np.ndarray, plate: BackgroundPlate, params: KeyingParams = KeyingParams(),
                         region: np.ndarray | None = None, source: str = "frame") -> np.ndarray:
    """Foreground of a static camera's frame against its plate (:func:`unmix_key` where it changed).

    The frame and the plate are reduced by ``roi_scale``; blocks that differ by more than
    ``roi_diff`` in any channel (inside ``region``), grown by one block, are the
    candidates, and :func:`unmix_key` runs at full size on the bounding box of each group
    of them (on the whole frame, keeping what the boxes hold, when their mosaic would be
    :data:`WHOLE_FRAME_SHARE` of it or more). With ``restore_chroma`` ``"on"`` it runs a
    second time on the boxes' chroma re-estimated from their luma (:func:`~workbench.capture.keying.chroma.restore_chroma`),
    and a pixel is foreground when either key keeps it: the restored chroma finds limb
    pixels that the 2 x 2 block's chroma hid, and no pixel the decoded chroma keeps is lost
    (the conservative hull is carved by every miss). Players cover a few per cent of a
    broadcast frame, so most of it is never looked at twice.

    Parameters
    ----------
    frame : ndarray of uint8, shape (H, W, 3)
        RGB.
    plate : BackgroundPlate
    params : KeyingParams
    region : ndarray of bool, shape (H, W), optional
        Ground region: nothing outside it is foreground.
    source : str
        Named in errors.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    import cv2

    frame = check_frame(frame, source)
    if plate.image.shape != frame.shape:
        raise DataError(source, f"plate is {plate.image.shape[1]}x{plate.image.shape[0]}, frame "
                                f"{frame.shape[1]}x{frame.shape[0]}")
    H, W = frame.shape[:2]
    s = int(params.roi_scale)
    ps = plate.small(s)
    fs = cv2.resize(frame, (ps.shape[1], ps.shape[0]), interpolation=cv2.INTER_AREA)
    diff = cv2.absdiff(fs, ps)
    chg = (cv2.max(cv2.max(diff[..., 0], diff[..., 1]), diff[..., 2]) > params.roi_diff).view(np.uint8)
    if region is not None:
        reg = _check_mask(region, (H, W), source, "region")
        chg &= cv2.resize(reg.view(np.uint8), (ps.shape[1], ps.shape[0]), interpolation=cv2.INTER_NEAREST)
    out = np.zeros((H, W), bool)
    if not chg.any():
        return out
    chg = cv2.dilate(chg, np.ones((3, 3), np.uint8))
    n, lab, st, _ = cv2.connectedComponentsWithStats(chg, connectivity=8)
    # from even coordinates to even offsets: the mosaic keeps the codec's 2 x 2 chroma blocks
    boxes = [(x * s // 2 * 2, y * s // 2 * 2, min((x + w) * s, W), min((y + h) * s, H)) for x, y, w, h in st[1:, :4]]
    # one call of unmix_key on a mosaic of the candidate boxes (gaps of plate = frame), or on
    # the whole frame when the mosaic would be bigger (real footage without an empty plate:
    # hundreds of boxes, the mosaic 1.2-2 times the frame), keeping what the boxes hold
    offs, (mh, mw) = _pack(boxes)
    if mh * mw >= WHOLE_FRAME_SHARE * H * W:
        mm = _unmix_either(frame, plate.image, params)
        for x0, y0, x1, y1 in boxes:
            out[y0:y1, x0:x1] = mm[y0:y1, x0:x1]
    else:
        fm = np.zeros((mh, mw, 3), np.uint8)
        pm = np.zeros((mh, mw, 3), np.uint8)
        for (x0, y0, x1, y1), (ox, oy) in zip(boxes, offs):
            fm[oy:oy + y1 - y0, ox:ox + x1 - x0] = frame[y0:y1, x0:x1]
            pm[oy:oy + y1 - y0, ox:ox + x1 - x0] = plate.image[y0:y1, x0:x1]
        mm = _unmix_either(fm, pm, params)
        for (x0, y0, x1, y1), (ox, oy) in zip(boxes, offs):
            out[y0:y1, x0:x1] |= mm[oy:oy + y1 - y0, ox:ox + x1 - x0]
    if region is not None:
        out &= reg
    return out


def _unmix_either(frame: np.ndarray, plate: np.ndarray, params: KeyingParams) -> np.ndarray:
    """:func:`unmix_key`, and with ``restore_chroma`` ``"on"`` foreground by either chroma
    (the decoded, or restored from the luma); bool (h, w)."""
    m = unmix_key(frame, plate, params)
    if params.restore_chroma == "on":
        m |= unmix_key(restore_chroma(frame, eps=params.restore_chroma_eps), plate, params)
    return m


def difference_key(frame: np.ndarray, plate: np.ndarray, params: KeyingParams = KeyingParams()) -> np.ndarray:
    """Whether colours differ from their plate colours beyond a shadow's change.

    With ``c`` the colour and ``p`` the plate colour (RGB vectors), ``a = c.p / p.p`` is
    the brightness ratio and ``|c - a p|`` the chromatic residual (grey levels). A pixel
    differs when the residual exceeds ``diff_chroma``, or when it is darker than any
    shadow (``a < diff_shadow_ratio``) or brighter than the plate
    (``a > diff_bright_ratio``) by at least ``diff_luma`` grey levels. A shadow (same
    chromaticity, ``a`` in about [0.38, 1]) does not differ.

    Parameters
    ----------
    frame, plate : ndarray of uint8, shape (..., 3)
        Colours to compare, e.g. two (H, W, 3) images or (N, 3) samples; the shapes
        broadcast, e.g. (N, 3) pixels against (S, N, 3) samples of their plates (the
        pixels' own terms are then computed once, not S times: the same values).
    params : KeyingParams

    Returns
    -------
    ndarray of bool, shape (...)
        The broadcast shape without the colour axis.
    """
    c = np.asarray(frame)
    p = np.asarray(plate)
    try:
        np.broadcast_shapes(c.shape, p.shape)
    except ValueError:
        ok = False
    else:
        ok = c.shape[-1:] == (3,) and p.shape[-1:] == (3,)
    if not ok:
        raise DataError("difference_key", f"frame {c.shape} and plate {p.shape} must be colours (..., 3) of "
                                          f"broadcastable shapes")
    # channel by channel into contiguous float32 (the same values as converting whole)
    c0, c1, c2 = (c[..., k].astype(np.float32) for k in range(3))
    p0, p1, p2 = (p[..., k].astype(np.float32) for k in range(3))
    pp = p0 * p0 + p1 * p1 + p2 * p2 + np.float32(1.0)
    cc = c0 * c0 + c1 * c1 + c2 * c2
    cp = c0 * p0 + c1 * p1 + c2 * p2
    a = cp / pp
    res2 = np.maximum(cc - cp * a, 0.0)                   # |c - a p|^2 = c.c - (c.p)^2 / p.p
    nc, npl = np.sqrt(cc), np.sqrt(pp)
    return ((res2 > params.diff_chroma ** 2)
            | ((a < params.diff_shadow_ratio) & (npl - nc > params.diff_luma))
            | ((a > params.diff_bright_ratio) & (nc - npl > params.diff_luma)))


def unsure_band(frame: np.ndarray, matte: np.ndarray, background_at, params: KeyingParams = KeyingParams(),
                region: np.ndarray | None = None) -> np.ndarray:
    """The pixels next to a matte that the key is unsure of: they differ from the background.

    The key decides a pixel that differs from its background by whether it is a
    shadow, or by unmixing; a thin dark limb over grass mixes with the grass into a
    shadow's colour, and a kit close to the grass colour differs from it by little, so
    both fall to the background. A conservative visual hull must not lose body, so it
    carves with the matte plus this band: the pixels within ``unsure_px`` (8-connected
    steps through the band) of the matte whose weighted YCrCb colour (chroma weighted by
    ``unmix_chroma``) differs from the background's by more than ``unsure_diff`` grey
    levels, or which have no background colour. With ``unsure_shadow_ratio`` > 0 a plain
    shadow of the background (its colour scaled by ``unsure_shadow_ratio``..1.05 within
    the shadow residual of :func:`unmix_key`) is left out; by default (0) shadows next to
    the matte are unsure too: dark kit mixed with grass looks like one, and the other
    cameras carve a shadow down to its footprint on the floor.

    Parameters
    ----------
    frame : ndarray of uint8, shape (H, W, 3)
        RGB.
    matte : ndarray of bool, shape (H, W)
        The key's matte (the sure foreground).
    background_at : callable
        ``background_at(ys, xs)`` -> ndarray of float, shape (n, 3): the background's RGB
        at those pixels (NaN where there is none), e.g. a static camera's plate.
    params : KeyingParams
    region : ndarray of bool, shape (H, W), optional
        Nothing outside it is in the band.

    Returns
    -------
    ndarray of bool, shape (H, W)
        The band, disjoint from ``matte``.
    """
    import cv2

    r = int(params.unsure_px)
    out = np.zeros(matte.shape, bool)
    if r <= 0 or not matte.any():
        return out
    m8 = np.ascontiguousarray(matte, np.uint8)
    near = (cv2.dilate(m8, np.ones((2 * r + 1, 2 * r + 1), np.uint8)) > m8)
    if region is not None:
        near &= region
    ys, xs = np.nonzero(near)
    if not len(ys):
        return out
    p = np.asarray(background_at(ys, xs), np.float32).reshape(-1, 3)
    known = np.isfinite(p).all(axis=1)
    p8 = np.clip(np.round(np.nan_to_num(p)), 0, 255).astype(np.uint8)
    yc = lambda rgb: cv2.cvtColor(np.ascontiguousarray(rgb).reshape(-1, 1, 3), cv2.COLOR_RGB2YCrCb).reshape(-1, 3)  # noqa: E731
    d = yc(frame[ys, xs]).astype(np.float32) - yc(p8).astype(np.float32)
    wt = np.array([1.0, params.unmix_chroma ** 2, params.unmix_chroma ** 2], np.float32)
    differs = (d * d) @ wt > np.float32(params.unsure_diff ** 2)
    if params.unsure_shadow_ratio > 0:
        # a plain shadow of the background (no darker than unsure_shadow_ratio) is sure background
        fr = frame[ys, xs].astype(np.float32)
        pp = np.einsum("nk,nk->n", p8.astype(np.float32), p8.astype(np.float32)) + np.float32(1.0)
        a = np.einsum("nk,nk->n", fr, p8.astype(np.float32)) / pp
        res2 = np.einsum("nk,nk->n", fr, fr) - a * a * pp
        allow = np.float32(params.shadow_residual ** 2) + np.float32(params.shadow_chroma ** 2) * pp * (1 - a) ** 2
        differs &= ~((a > params.unsure_shadow_ratio) & (a < 1.05) & (res2 < allow))
    differs |= ~known
    cand = np.zeros(matte.shape, bool)
    cand[ys[differs], xs[differs]] = True
    if not cand.any():
        return out
    return _reach_mask(matte, cand, r)
