"""Operator cameras: ECC registration of frames and the warped plate built from them.

Part of :mod:`workbench.capture.keying` (paper section 3.1); see its docstring for the method.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from workbench.capture.keying.checks import check_frame
from workbench.capture.keying.colour import GRASS, PAINT, PitchColourModel
from workbench.capture.keying.difference import difference_key
from workbench.capture.keying.geometry import marking_agreement
from workbench.capture.keying.params import KeyingParams
from workbench.capture.keying.plates import BackgroundPlate, local_range, repair_plate
from workbench.errors import DataError

__all__ = ["frame_sharpness", "sharp_plate_frames", "warped_background", "register_homography", "WarpedPlate",
           "warped_samples", "plate_bounds"]


def register_homography(template: np.ndarray, image: np.ndarray, init: np.ndarray | None = None,
                        scale: float = 0.25, iterations: int = 60, eps: float = 1e-6,
                        pre_scaled: bool = False) -> tuple[np.ndarray, float]:
    """The homography mapping pixels of ``template`` onto ``image`` (ECC, OpenCV).

    For a camera turning and zooming about a fixed centre (an operator camera) two frames
    are related by a homography (lens distortion aside, well under a pixel for broadcast
    tele lenses). It is estimated by :func:`cv2.findTransformECC` on grey images reduced to
    ``scale``; accuracy about 0.1-0.2 px at full size over up to 40 frames of panning.

    Parameters
    ----------
    template, image : ndarray
        RGB (H, W, 3) uint8 frames, or (``pre_scaled``) float32 grey images already
        reduced with :func:`_grey_small`.
    init : ndarray, shape (3, 3), optional
        Initial full-size homography (template -> image); default identity.
    scale : float
        Reduction of the images before ECC.
    iterations, eps : ECC termination.

    Returns
    -------
    H : ndarray, shape (3, 3)
        Full-size pixels of ``template`` -> pixels of ``image``: ``x_image ~ H x_template``.
    ecc : float
        The correlation coefficient reached (1 = identical); -1 if ECC failed.
    """
    import cv2

    a = template if pre_scaled else _grey_small(template, scale)
    b = image if pre_scaled else _grey_small(image, scale)
    S = _scale_matrix(scale)
    Si = np.linalg.inv(S)
    W0 = np.eye(3) if init is None else Si @ np.asarray(init, float) @ S
    W0 = (W0 / W0[2, 2]).astype(np.float32)
    try:
        cc, Wm = cv2.findTransformECC(a, b, W0, cv2.MOTION_HOMOGRAPHY,
                                      (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, iterations, eps), None, 3)
    except cv2.error:
        return (np.eye(3) if init is None else np.asarray(init, float)), -1.0
    Hf = S @ Wm.astype(np.float64) @ Si
    return Hf / Hf[2, 2], float(cc)


def _scale_matrix(scale: float) -> np.ndarray:
    """Reduced-image pixel -> full-image pixel (pixel centres; cv2.INTER_AREA)."""
    k = 1.0 / scale
    return np.array([[k, 0.0, 0.5 * (k - 1)], [0.0, k, 0.5 * (k - 1)], [0.0, 0.0, 1.0]])


def _grey_small(frame: np.ndarray, scale: float) -> np.ndarray:
    import cv2

    g = cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)
    return cv2.resize(g, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA).astype(np.float32)


def frame_sharpness(grey: np.ndarray) -> float:
    """How sharp a frame is: the variance of its Laplacian (Pech-Pacheco et al. 2000).

    Motion blur and defocus remove the high frequencies the Laplacian responds to: on the
    demo's operator cameras a frame smeared by 14-28 px along the pan scores 5 to 30 times
    less than the same camera's sharp frames, while zoom and content change it by less
    than 2 times within a plate window.

    Parameters
    ----------
    grey : ndarray of float32, shape (h, w)
        A grey frame, e.g. the reduced one ECC registers (``_grey_small``), grey levels.

    Returns
    -------
    float
        Grey levels squared per pixel^4 of ``grey`` (the Laplacian is grey levels per
        pixel^2); comparable between frames of one camera at one scale only.
    """
    import cv2

    return float(cv2.Laplacian(np.asarray(grey, np.float32), cv2.CV_32F).var())


def sharp_plate_frames(sharpness, min_fraction: float) -> list[int]:
    """Which plate frames are sharp enough to use.

    The indices of ``sharpness`` at least ``min_fraction`` of its finite maximum (all of
    them when ``min_fraction`` is 0; a score that is not finite is never sharp). Relative
    to the sharpest of the keyed frame's own plate frames, so a camera whose every
    frame is smeared (a long fast pan) keeps them all, and a camera that zooms (which
    changes the measure by less than 2 times within a plate window) keeps them too.

    Parameters
    ----------
    sharpness : sequence of float, length N
        :func:`frame_sharpness` of each plate frame.
    min_fraction : float
        ``KeyingParams.plate_min_sharpness``.

    Returns
    -------
    list of int
        Indices into ``sharpness``, in order.

    Raises
    ------
    ValueError
        ``min_fraction`` not a finite number in [0, 1].
    """
    if not (np.isfinite(min_fraction) and 0 <= min_fraction <= 1):
        raise ValueError(f"min_fraction must be a finite number in [0, 1], got {min_fraction!r}")
    s = [float(v) for v in sharpness]
    if not s or min_fraction <= 0:
        return list(range(len(s)))
    finite = [v for v in s if np.isfinite(v)]
    if not finite:
        return []
    floor = min_fraction * max(finite)
    return [i for i, v in enumerate(s) if np.isfinite(v) and v >= floor]


@dataclass
class WarpedPlate:
    """An operator camera's plate for one frame: other frames and where they map.

    Attributes
    ----------
    frames : list of ndarray of uint8, shape (H, W, 3)
        Frames of the same camera (RGB).
    homographies : list of ndarray, shape (3, 3)
        For each, pixels of the keyed frame -> pixels of that frame.
    frame_ids : list of int
    bounds : list of (ndarray, ndarray), optional
        For each frame :func:`plate_bounds`: its 3 x 3 local minimum (minus the
        tolerance) packed with its colour codes, (H, W, 4) uint8, and its local maximum
        (plus the tolerance), (H, W, 3) uint8. A pixel within a sample's bounds matches
        it, whatever a sub-pixel registration error does at an edge. Computed on first
        use if absent; :func:`key_session` computes them once per plate frame.
    """

    frames: list
    homographies: list
    frame_ids: list = field(default_factory=list)
    bounds: list | None = None

    def __len__(self) -> int:
        return len(self.frames)

    def ensure(self, model: PitchColourModel, tolerance: float) -> None:
        """Compute ``bounds`` if they are missing."""
        if self.bounds is None:
            self.bounds = [plate_bounds(f, model, tolerance) for f in self.frames]


def plate_bounds(frame: np.ndarray, model: PitchColourModel, tolerance: float = 8.0
                 ) -> tuple[np.ndarray, np.ndarray]:
    """A plate frame's matching bounds: (local minimum - tolerance | codes, local maximum + tolerance).

    Parameters
    ----------
    frame : ndarray of uint8, shape (H, W, 3)
    model : PitchColourModel
    tolerance : float
        Grey levels.

    Returns
    -------
    low : ndarray of uint8, shape (H, W, 4)
        The 3 x 3 minimum minus ``tolerance`` (RGB, saturated at 0); fourth channel 1
        where the frame is paint-coloured, else 0.
    high : ndarray of uint8, shape (H, W, 4)
        The 3 x 3 maximum plus ``tolerance`` (saturated at 255); fourth channel 254 where
        the frame is grass, else 255. With the keyed frame as RGBA (alpha 255),
        ``cv2.inRange(rgba, low, high)`` is "within the bounds, over a plate that is not
        grass" in one call, and one warp moves each image's four channels.
    """
    import cv2

    t = float(round(tolerance))
    lo, hi = local_range(frame)
    code = model.classify(frame)
    # RGB -> RGBA by OpenCV, then the fourth channel: a tenth of the time of np.dstack
    low = cv2.cvtColor(cv2.subtract(lo, (t, t, t, 0)), cv2.COLOR_RGB2RGBA)
    low[..., 3] = code == PAINT
    high = cv2.cvtColor(cv2.add(hi, (t, t, t, 0)), cv2.COLOR_RGB2RGBA)
    high[..., 3] = np.where(code == GRASS, np.uint8(254), np.uint8(255))
    return low, high


def warped_samples(points: np.ndarray, frames: Sequence[np.ndarray], homographies: Sequence[np.ndarray],
                   bounds: Sequence[tuple] | None = None):
    """Colours of other frames at the places that pixels of this frame map to.

    Parameters
    ----------
    points : ndarray, shape (N, 2)
        Pixels (x, y) of the keyed frame.
    frames : sequence of S ndarrays of uint8, shape (H, W, 3)
    homographies : sequence of S ndarrays, shape (3, 3)
        Keyed-frame pixels -> pixels of each frame.
    bounds : sequence of S (low_code, high) pairs, optional
        :func:`plate_bounds` of each frame, sampled at the same places (nearest pixel).

    Returns
    -------
    samples : ndarray of uint8, shape (S, N, 3)
        Bilinear samples.
    valid : ndarray of bool, shape (S, N)
        Whether the point maps inside that frame.
    lo, hi : ndarray of uint8, shape (S, N, 3), only with ``bounds``
        The bounds there.
    """
    import cv2

    pts = np.asarray(points, np.float32).reshape(-1, 1, 2)
    S, N = len(frames), len(pts)
    samples = np.zeros((S, N, 3), np.uint8)
    valid = np.zeros((S, N), bool)
    lo = np.zeros((S, N, 3), np.uint8) if bounds is not None else None
    hi = np.zeros((S, N, 3), np.uint8) if bounds is not None else None
    if N:
        # remap wants maps under 32767 rows and columns: lay the points out 4096 a row
        cols = 4096
        rows = -(-N // cols)
        mx = np.zeros(rows * cols, np.float32)
        my = np.zeros(rows * cols, np.float32)
        for k, (f, Hm) in enumerate(zip(frames, homographies)):
            q = cv2.perspectiveTransform(pts, np.asarray(Hm, np.float64)).reshape(-1, 2)
            h, w = f.shape[:2]
            valid[k] = (q[:, 0] >= 0) & (q[:, 0] <= w - 1) & (q[:, 1] >= 0) & (q[:, 1] <= h - 1)
            mx[:N], my[:N] = q[:, 0], q[:, 1]
            X, Y = mx.reshape(rows, cols), my.reshape(rows, cols)
            samples[k] = cv2.remap(f, X, Y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(-1, 3)[:N]
            if bounds is not None:
                a, b = bounds[k]
                lo[k] = cv2.remap(a, X, Y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE).reshape(-1, 4)[:N, :3]
                hi[k] = cv2.remap(b, X, Y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE).reshape(-1, 4)[:N, :3]
    if bounds is not None:
        return samples, valid, lo, hi
    return samples, valid


def _sample_agreement(cur: np.ndarray, samples: np.ndarray, valid: np.ndarray, lo, hi,
                      params: KeyingParams) -> np.ndarray:
    """Which samples (S, N) a pixel's colour cur (N, 3) agrees with (see :class:`WarpedPlate`)."""
    import cv2

    agree = ~difference_key(cur, samples, params)
    if lo is not None and len(cur):  # bounds from plate_bounds: the tolerance is in them (cv2.inRange fails on none)
        c = np.ascontiguousarray(np.broadcast_to(cur, lo.shape)).reshape(-1, 1, 3)
        within = cv2.inRange(c, np.ascontiguousarray(lo).reshape(-1, 1, 3), np.ascontiguousarray(hi).reshape(-1, 1, 3))
        agree |= within.reshape(agree.shape) > 0
    return agree & valid


_INDEX_IMAGES: dict = {}


def _index_image(h: int, w: int) -> np.ndarray:
    """Every pixel's linear index ``y w + x`` as the bytes of a (h, w, 4) uint8 image (a
    uint32 a pixel); cached per size. A nearest-neighbour warp moves it exactly as it moves
    an RGBA image of that size (the same OpenCV kernel), so the warped indices say which
    pixel of the source the warp of any such image takes at each place."""
    key = (h, w)
    image = _INDEX_IMAGES.get(key)      # one lookup: another thread may clear the cache between two
    if image is None:
        image = np.arange(h * w, dtype=np.uint32).view(np.uint8).reshape(h, w, 4)
        if len(_INDEX_IMAGES) > 2:
            _INDEX_IMAGES.clear()
        _INDEX_IMAGES[key] = image
    return image


_NO_INDEX = np.uint32(0xFFFFFFFF)   # the index warp's border: outside the plate frame


def _warped_stage1(frame: np.ndarray, ys: np.ndarray, xs: np.ndarray, plate: WarpedPlate, n: int = 2):
    """Test of pixels (N,) against the ``n`` nearest plate frames.

    Their local ranges and colour codes (:func:`plate_bounds`) are taken at the pixel the
    nearest-neighbour warp of each plate frame onto this frame (``cv2.warpPerspective``,
    ``INTER_NEAREST``) puts there: one warp of :func:`_index_image` per frame, then only
    the N pixels are looked up (the pixels that are not grass, a few tenths of a frame),
    the same values as warping the bounds whole. A pixel within both ranges (plus
    ``range_tolerance``) over a plate that is not grass in both is *settled*: static
    background that is not grass (boards, stands, lines), or a player who stood still.

    Parameters
    ----------
    frame : ndarray of uint8, shape (H, W, 3)
    ys, xs : ndarray of int, shape (N,)
        The pixels tested.
    plate : WarpedPlate
        With ``bounds`` (:meth:`WarpedPlate.ensure`).
    n : int

    Returns
    -------
    settled : ndarray of bool, shape (N,)
    paint : ndarray of uint8, shape (N,)
        At the settled pixels, in how many of the n frames the plate is paint there (0 at
        the others).
    n : int
        Frames used.
    """
    import cv2

    if plate.bounds is None:
        raise ValueError("WarpedPlate.ensure(model, tolerance) first")
    Hh, Ww = frame.shape[:2]
    n = min(n, len(plate))
    pos = ys.astype(np.intp) * Ww + xs
    # the frame as RGBA (alpha 255) at the pixels, a uint32 each (as the bounds below)
    rgba = np.take(cv2.cvtColor(frame, cv2.COLOR_RGB2RGBA).view(np.uint32).reshape(-1), pos)
    live = np.arange(len(pos))                # the pixels settled so far
    count = np.zeros(len(pos), np.uint8)      # and their paint count
    flags = cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP
    for k in range(n):
        if not len(live):                     # none settled (cv2.inRange refuses empty input)
            break
        lo_k, hi_k = plate.bounds[k]
        src = cv2.warpPerspective(_index_image(*lo_k.shape[:2]), np.asarray(plate.homographies[k], np.float64),
                                  (Ww, Hh), flags=flags, borderMode=cv2.BORDER_CONSTANT,
                                  borderValue=(255, 255, 255, 255))
        src = np.take(src.view(np.uint32).reshape(-1), pos if k == 0 else pos[live])
        outside = src == _NO_INDEX            # outside the plate frame: never settled
        src[outside] = 0
        lo = np.take(np.ascontiguousarray(lo_k).view(np.uint32).reshape(-1), src)
        hi = np.take(np.ascontiguousarray(hi_k).view(np.uint32).reshape(-1), src)
        # within the colour range, over a plate that is not grass (high's alpha 255, not
        # 254; low's alpha, paint 0 or 1, is under the frame's 255)
        ok = cv2.inRange((rgba if k == 0 else rgba[live]).view(np.uint8).reshape(-1, 1, 4),
                         lo.view(np.uint8).reshape(-1, 1, 4), hi.view(np.uint8).reshape(-1, 1, 4)).reshape(-1) > 0
        ok &= ~outside
        count = (count + lo.view(np.uint8).reshape(-1, 4)[:, 3])[ok]
        live = live[ok]
    settled = np.zeros(len(pos), bool)
    settled[live] = True
    paint = np.zeros(len(pos), np.uint8)
    paint[live] = count
    return settled, paint, n


def _warped_stage2(frame, xs, ys, plate: WarpedPlate, model: PitchColourModel, params: KeyingParams):
    """Per-pixel test of candidates (N,) against every plate frame.

    Returns (plate grass, plate paint, matched, no plate, paint fraction, matches), each (N,):
    grass / paint when at least ``plate_grass_fraction`` / ``plate_paint_fraction`` of
    the valid samples are; matched when the pixel agrees with at least
    ``plate_matches`` of them (or all, if fewer are valid).
    """
    plate.ensure(model, params.range_tolerance)
    pts = np.stack([xs, ys], axis=1).astype(np.float32)
    cur = frame[ys, xs]
    smp, val, lo, hi = warped_samples(pts, plate.frames, plate.homographies, plate.bounds)
    agree = _sample_agreement(cur, smp, val, lo, hi, params)
    code = model.classify(smp)
    nv = val.sum(axis=0)
    d = np.maximum(nv, 1).astype(np.float32)
    frac = ((code == GRASS) & val).sum(axis=0) / d
    pfrac = ((code == PAINT) & val).sum(axis=0) / d
    no_plate = nv == 0
    pg = (frac >= params.plate_grass_fraction) & ~no_plate
    pp = (pfrac >= params.plate_paint_fraction) & ~no_plate
    n_match = agree.sum(axis=0)
    matched = (n_match >= np.minimum(params.plate_matches, nv)) & ~no_plate
    return pg, pp, matched, no_plate, pfrac, n_match


def _calib_homography(seq, t_from: int, t_to: int) -> np.ndarray:
    """Pixels of frame t_from -> frame t_to of a camera turning about its centre (given calibration)."""
    Hm = seq.K[t_to] @ seq.R[t_to] @ seq.R[t_from].T @ np.linalg.inv(seq.K[t_from])
    return Hm / Hm[2, 2]


def _register_pair(a: np.ndarray, b: np.ndarray, init: np.ndarray, scale: float,
                   eps: float = 1e-6) -> tuple[np.ndarray, float]:
    """ECC registration of two reduced grey frames: from the calibration's guess, else from identity."""
    Hm, cc = register_homography(a, b, init=init, scale=scale, pre_scaled=True, eps=eps)
    if cc < 0.95:                 # a wrong framing makes the guess poor: try from identity too
        H2, cc2 = register_homography(a, b, init=None, scale=scale, pre_scaled=True, eps=eps)
        if cc2 > cc:
            Hm, cc = H2, cc2
    return Hm, cc


def warped_background(frame: np.ndarray, plate: WarpedPlate, model: PitchColourModel, region=None,
                      markings=None, params: KeyingParams = KeyingParams(), player_px: float = float("nan"),
                      n: int = 3, source: str = "frame") -> BackgroundPlate:
    """An operator camera's plate for one frame: other frames warped onto it, their median, repaired.

    ``n`` of the plate's frames (spread from the nearest to the farthest) are warped onto
    this frame by their homographies (``cv2.warpPerspective``, bilinear), and their
    per-pixel median (two: their mean) is the background; where only some reach, the
    nearest of them, where none does (the view a pan brings in), the frame itself (nothing
    keys there). A player who stood (or moved less than
    his width between those frames) is in it: :func:`repair_plate` paints him over
    (components up to ``stood_area`` squared player heights; white kits off the given
    ``markings`` when they fit the frame, :func:`marking_agreement`).

    Parameters
    ----------
    frame : ndarray of uint8, shape (H, W, 3)
        The keyed frame (RGB).
    plate : WarpedPlate
        Frames nearest first, homographies keyed frame -> each.
    model : PitchColourModel
    region, markings : ndarray of bool, shape (H, W), optional
    params : KeyingParams
    player_px : float
        Height of a player in the image (:func:`player_height_px`), pixels.
    n : int
        Frames used.
    source : str

    Returns
    -------
    BackgroundPlate
        ``image`` the repaired median, ``stood`` what was painted over.
    """
    import cv2

    frame = check_frame(frame, source)
    H, W = frame.shape[:2]
    k = len(plate)
    if k == 0:
        raise DataError(source, "an empty warped plate")
    idx = sorted(set(np.round(np.linspace(0, k - 1, min(n, k))).astype(int).tolist()))
    if len(idx) == 2 and k >= 3:
        idx = [0, k // 2, k - 1]
    warped, valid = [], []
    for i in idx:
        f4 = cv2.cvtColor(plate.frames[i], cv2.COLOR_RGB2RGBA)
        w4 = cv2.warpPerspective(f4, np.asarray(plate.homographies[i], np.float64), (W, H),
                                 flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT,
                                 borderValue=(0, 0, 0, 0))
        warped.append(cv2.cvtColor(w4, cv2.COLOR_RGBA2RGB))
        valid.append(cv2.compare(cv2.extractChannel(w4, 3), 255, cv2.CMP_EQ))
    # where no warped frame reaches (new view entering the frame): the frame itself, so
    # nothing keys there; where some do: the nearest; where all three do: their median
    image = frame.copy()
    for w, v in reversed(list(zip(warped, valid))):
        cv2.copyTo(w, v, image)
    if len(warped) == 3:
        a, b, c = warped
        med = cv2.max(cv2.min(a, b), cv2.min(cv2.max(a, b), c))
        cv2.copyTo(med, cv2.bitwise_and(cv2.bitwise_and(valid[0], valid[1]), valid[2]), image)
    elif len(warped) == 2:
        cv2.copyTo(cv2.addWeighted(warped[0], 0.5, warped[1], 0.5, 0.0), cv2.bitwise_and(valid[0], valid[1]), image)
    area = params.stood_area * player_px * player_px if np.isfinite(player_px) else 0.0
    mk = None
    if markings is not None:
        a = marking_agreement(image, model, markings)
        mk = markings if np.isfinite(a) and a >= params.marking_trust else None
    stood = None
    if area > 0:
        image, stood = repair_plate(image, model, area, markings=mk, off_px=params.off_marks * W)
    z = np.zeros((H, W), np.float32)
    return BackgroundPlate(image, z, z, None, None, list(plate.frame_ids), stood)
