"""Geometry: where the ground is, where the lines are, how tall a player is in the image.

Part of :mod:`workbench.capture.keying` (paper section 3.1); see its docstring for the method.
"""

from __future__ import annotations

import numpy as np

from workbench.capture.keying.checks import _check_mask, check_frame
from workbench.capture.keying.cleaning import grass_area
from workbench.capture.keying.colour import GRASS, PAINT, PitchColourModel
from workbench.capture.pitch import Pitch
from workbench.errors import DataError

__all__ = ["ground_region", "ground_regions", "marking_mask", "player_height_px", "marking_agreement",
           "enclosed_paint"]


def ground_region(camera, pitch=None, height_m: float = 2.5, margin_px: float = 40.0, step_px: int = 8,
                  rect=None) -> np.ndarray:
    """The image of the volume above the grass: where a person on the pitch or run-off can appear.

    A pixel is in the region when its viewing ray, between heights ``height_m`` and 0,
    passes over the grass rectangle (pitch + run-off, up to the foot of the boards; or
    ``rect``, an imported recording's capture volume). It is
    tested on a grid every ``step_px`` pixels (exact rays, so lens distortion and points
    behind the camera need no care), then grown by ``margin_px``. Heads of players on the
    far touchline stand above the boards in the image; they are inside.

    Parameters
    ----------
    camera : workbench.capture.camera.Camera
        The calibration (the given one: its error is what ``margin_px`` absorbs).
    pitch : workbench.capture.pitch.Pitch, optional
    height_m : float
        Height of the volume, metres.
    margin_px : float
        Growth of the region, pixels.
    step_px : int
        Grid step of the ray test, pixels.
    rect : ((float, float), (float, float)), optional
        The ground rectangle ``((x0, x1), (y0, y1))``, metres; default the pitch's boards
        (``pitch.boards``, centred on the origin).

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    return ground_regions(camera, [(height_m, margin_px)], pitch, step_px, rect)[0]


def ground_regions(camera, volumes, pitch=None, step_px: int = 8, rect=None) -> list:
    """:func:`ground_region` for several (height, margin) pairs, the rays cast once.

    Parameters
    ----------
    camera : workbench.capture.camera.Camera
    volumes : sequence of (float, float)
        ``(height_m, margin_px)`` pairs: metres, pixels.
    pitch : workbench.capture.pitch.Pitch, optional
    step_px : int
    rect : ((float, float), (float, float)), optional
        As for :func:`ground_region`.

    Returns
    -------
    list of ndarray of bool, shape (H, W)
        One per pair, in order.
    """
    import cv2

    pitch = pitch or Pitch()
    W, H = camera.size
    gx = np.arange(0, W + step_px, step_px, dtype=np.float64).clip(max=W - 1)
    gy = np.arange(0, H + step_px, step_px, dtype=np.float64).clip(max=H - 1)
    uu, vv = np.meshgrid(gx, gy)
    d = camera.rays(np.stack([uu.ravel(), vv.ravel()], axis=1))
    C = camera.centre
    if rect is None:
        bx, by = pitch.boards
        rect = ((-bx, bx), (-by, by))
    (x0, x1), (y0, y1) = rect
    if not (np.isfinite([x0, x1, y0, y1]).all() and x0 < x1 and y0 < y1):
        raise DataError("ground_region", f"the ground rectangle must be finite with x0 < x1 and y0 < y1, got {rect!r}")
    # sign * coordinate <= bound: x <= x1, -x <= -x0, y <= y1, -y <= -y0
    bounds = {(0, 1.0): x1, (0, -1.0): -x0, (1, 1.0): y1, (1, -1.0): -y0}
    down = d[:, 2] < -1e-9
    # nearest upsampling: grid node (i, j) covers pixels within step/2 of it; the columns
    # first (a gather over the coarse rows), then whole rows copied: a tenth of the time of
    # gathering every pixel
    rows = np.clip(np.round(np.arange(H) / step_px).astype(int), 0, len(gy) - 1)
    cols = np.clip(np.round(np.arange(W) / step_px).astype(int), 0, len(gx) - 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s_bot = C[2] / -d[:, 2]
    B = C[:2] + s_bot[:, None] * d[:, :2]
    out = []
    for height_m, margin_px in volumes:
        with np.errstate(divide="ignore", invalid="ignore"):
            s_top = np.where(C[2] > height_m, (C[2] - height_m) / -d[:, 2], 0.0)
        # Liang-Barsky clip of the segment A + s (B - A), s in [0, 1], against the rectangle
        A = C[:2] + s_top[:, None] * d[:, :2]
        D = B - A
        lo = np.zeros(len(d))
        hi = np.ones(len(d))
        inside = down.copy()
        for k in (0, 1):
            for sign in (-1.0, 1.0):
                # constraint: sign * (A + s D) <= bound
                p = sign * D[:, k]
                q = bounds[k, sign] - sign * A[:, k]
                with np.errstate(divide="ignore", invalid="ignore"):
                    r = q / p
                par = np.abs(p) < 1e-12
                inside &= ~(par & (q < 0))
                hi = np.where(~par & (p > 0), np.minimum(hi, r), hi)
                lo = np.where(~par & (p < 0), np.maximum(lo, r), lo)
        inside &= lo <= hi
        coarse = inside.reshape(len(gy), len(gx)).astype(np.uint8)
        r = int(np.ceil(margin_px / step_px))
        if r > 0:
            coarse = cv2.dilate(coarse, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
        out.append(coarse[:, cols][rows].view(bool))
    return out


def enclosed_paint(frame: np.ndarray, model: PitchColourModel, close_px: float | None = None) -> np.ndarray:
    """The paint-coloured pixels of a frame inside the area its grass encloses (:func:`grass_area`).

    Parameters
    ----------
    frame : ndarray of uint8, shape (H, W, 3)
        RGB.
    model : PitchColourModel
    close_px : float, optional
        As for :func:`grass_area`; default 12 px at 1920 wide.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    frame = check_frame(frame)
    code = model.classify(frame)
    if close_px is None:
        close_px = 12.0 * frame.shape[1] / 1920.0
    return (code == PAINT) & grass_area(code == GRASS, close_px)


def marking_agreement(frame: np.ndarray, model: PitchColourModel, markings: np.ndarray,
                      close_px: float | None = None, paint: np.ndarray | None = None) -> float:
    """How well projected markings fit a frame: the fraction of its paint on them.

    Parameters
    ----------
    frame : ndarray of uint8, shape (H, W, 3)
        RGB (a plate is best: no players).
    model : PitchColourModel
    markings : ndarray of bool, shape (H, W)
        :func:`marking_mask` of a calibration.
    close_px : float, optional
        As for :func:`grass_area`; default 12 px at 1920 wide.
    paint : ndarray of bool, shape (H, W), optional
        :func:`enclosed_paint` of the frame (with ``close_px``), when it is at hand: one
        frame tried against several calibrations is classified once.

    Returns
    -------
    float
        Fraction (0..1) of the paint-coloured pixels inside the area the grass encloses
        that lie on the markings; NaN when there is no paint.
    """
    if paint is None:
        paint = enclosed_paint(frame, model, close_px)
    n = int(np.count_nonzero(paint))
    if n == 0:
        return float("nan")
    return float(np.count_nonzero(paint & _check_mask(markings, paint.shape, "markings", "markings"))) / n


def player_height_px(camera, height_m: float = 1.8) -> float:
    """Height in pixels of a person standing where the camera's optical axis meets the ground.

    Parameters
    ----------
    camera : workbench.capture.camera.Camera
    height_m : float

    Returns
    -------
    float
        Pixels; NaN if the axis does not meet the ground in front of the camera.
    """
    W, H = camera.size
    g = camera.ground_points(np.array([[(W - 1) / 2, (H - 1) / 2]]))[0]
    if not np.all(np.isfinite(g)):
        return float("nan")
    uv, z = camera.project(np.array([g, g + [0.0, 0.0, height_m]]))
    if (z <= 0).any():
        return float("nan")
    return float(np.linalg.norm(uv[1] - uv[0]))


_MARKING_POINTS: dict = {}


def _marking_points(pitch, step_m: float) -> list:
    """The pitch markings sampled every ``step_m`` along their length, as ground points:
    a list of (N_i, 3) arrays, one per polyline; cached per (pitch, step)."""
    key = (pitch, step_m)
    if key not in _MARKING_POINTS:
        out = []
        for pl in pitch.markings(arc_step=step_m):
            seg = np.diff(pl, axis=0)
            n = np.maximum(np.ceil(np.linalg.norm(seg, axis=1) / step_m), 1).astype(int)
            pts = [pl[:1]] + [pl[i] + seg[i] * (np.arange(1, n[i] + 1) / n[i])[:, None] for i in range(len(seg))]
            P = np.concatenate(pts)
            out.append(np.concatenate([P, np.zeros((len(P), 1))], axis=1))
        if len(_MARKING_POINTS) > 8:
            _MARKING_POINTS.clear()
        _MARKING_POINTS[key] = out
    return _MARKING_POINTS[key]


def marking_mask(camera, pitch=None, tolerance_px: float = 3.0, step_m: float = 0.25) -> np.ndarray:
    """The image of the painted pitch markings, widened by ``tolerance_px``.

    Parameters
    ----------
    camera : workbench.capture.camera.Camera
    pitch : workbench.capture.pitch.Pitch, optional
    tolerance_px : float
        Added on each side of the projected paint (calibration error), pixels.
    step_m : float
        Sampling of the markings along their length, metres.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    import cv2

    from workbench.capture.camera import distort_normalised

    pitch = pitch or Pitch()
    W, H = camera.size
    out = np.zeros((H, W), np.uint8)
    fx = float(camera.K[0, 0])
    corners = camera.undistort_pixels(np.array([[0, 0], [W - 1, 0], [0, H - 1], [W - 1, H - 1]], float))
    box_lo, box_hi = corners.min(axis=0), corners.max(axis=0)
    pad = 0.15 * (box_hi - box_lo)
    box_lo, box_hi = box_lo - pad, box_hi + pad
    for X in _marking_points(pitch, float(step_m)):
        Xc = camera.to_camera(X)
        z = Xc[:, 2]
        ok = z > 0.5
        xy = Xc[:, :2] / np.where(ok, z, 1.0)[:, None]
        ok &= np.all((xy >= box_lo) & (xy <= box_hi), axis=1)
        # runs of visible points (pairs of neighbours both visible), drawn in pieces of 8
        # segments, each with its own width
        pair = ok[:-1] & ok[1:]
        if not pair.any():
            continue
        edges = np.diff(np.concatenate([[0], pair.view(np.int8), [0]]))
        starts, stops = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
        sel = np.zeros(len(ok), bool)
        for a, b in zip(starts, stops):
            sel[a:b + 1] = True
        uv = np.zeros((len(ok), 2))
        uv[sel] = distort_normalised(xy[sel], camera.dist) @ camera.K[:2, :2].T + camera.K[:2, 2]
        width = pitch.line_width * fx / np.maximum(z, 0.5)
        q = np.round(uv * 16).astype(np.int32)
        for a, b in zip(starts, stops):           # points a..b
            for i in range(a, b, 8):
                j = min(i + 8, b)
                th = int(np.ceil(width[i:j + 1].max() + 2 * tolerance_px))
                cv2.polylines(out, [q[i:j + 1].reshape(-1, 1, 2)], False, 1, max(th, 1), lineType=cv2.LINE_8, shift=4)
    return out.view(bool)           # 0 / 1 bytes: a view, not a copy
