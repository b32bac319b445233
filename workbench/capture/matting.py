"""Mattes from RGB frames: chroma key + difference keying (paper section 3.1, Grau et al.).

The paper segments each broadcast frame "using a hybrid chroma-key and difference keying
technique". This module is that stage, on plain arrays, with OpenCV throughout:

1. **Pitch colour** (:class:`PitchColourModel`, :func:`fit_pitch_colour_model`). Grass is a
   Gaussian in *log-chromaticity* ``(log(R/G), log(B/G))``. Mowing stripes, sun shadows and
   contact shadows scale all three channels together, so they move a grass pixel in
   brightness only and leave its log-chromaticity where it was: stripes and shadows stay
   grass. The Gaussian is fitted to the dominant green mode of a frame (greenish pixels,
   then a few rounds of 3.5-sigma trimming, so white lines, players and boards drop out);
   each colour is tested with the model's covariance plus the noise covariance at its own
   brightness (dark chroma is noisy), inside a brightness window (shadows down to
   ``min_brightness``). Colours between grass and white are *paint* (line paint and its
   antialiased edges). Classifying is one lookup in a table of all 2^24 RGB colours.
2. **Chroma key** (:func:`chroma_key`): foreground = not grass, inside the ground region
   (:func:`ground_region`: the image of the grass rectangle and 2.5 m above it, from the
   given calibration, with a margin).
3. **Background plate**. A static camera: a given plate (``plate_<camera>``, e.g. from
   ``workbench import``) or the per-channel median of frames spread over the sequence
   (:func:`temporal_median`), the players who stood still while it was taken painted over
   from the floor around (:func:`repair_plate`; :func:`background_plate`). An operator (pan / tilt / zoom) camera turns about a
   fixed centre, so its other frames map onto the current one by homographies; these are
   measured from the images (:func:`register_homography`, ECC on quarter-size grey frames:
   the given calibration, with its errors and wrong-framing windows, does not enter), and
   the plate is the frames a second either side, warped (:class:`WarpedPlate`).
4. **Difference key** (:func:`difference_key`): a shadow-tolerant colour difference against
   the plate (brightness ratio and chromatic residual, after Horprasert et al.), plus a
   match test against the plate's 3 x 3 local range, so neither a shadow over a line nor a
   sub-pixel registration error at an edge keys.
5. **Combination** (:func:`key_frame`). A static camera's plate is exact but for the
   footage's compression, so the difference decides alone (:func:`plate_difference_key`):
   only blocks that changed are looked at, a pixel far from the plate colour that is not
   its shadow is foreground, and a boundary pixel is unmixed between its nearest
   foreground colour and the plate (:func:`unmix_key`), which puts the boundary where half
   the pixel is covered. The colour model then serves the plate repair, and any floor
   colour works (``KeyingParams.floor``). Operator cameras, per pixel of the ground region that is not grass
   (grass, lit, striped or shadowed, is background)::

       foreground = (plate is grass and [static: differs from the plate])
                    or (plate is not grass and differs from the plate)

   then: paint over a plate showing paint is line (background); a plate that is neither
   grass nor paint, inside the area the grass encloses (:func:`grass_area`), is a player
   who stood still while the plate was taken, and the colour decides there (his white
   parts are taken back within a short reach); pixels keyed by the difference alone must
   survive a small opening of the whole foreground (the slivers a plate leaves along line
   and board edges do not). The projected pitch markings (:func:`marking_mask`) help
   where they fit the frame (:func:`marking_agreement`). Without a plate (``plate="none"``)
   foreground is the non-grass the grass encloses, minus paint on fitting markings.
6. **Clean-up** (:func:`clean_matte`): an opening scaled to the players' size in the image
   (none for wide shots), removal of components below an area, filling of small holes.

:func:`key_frame` keys one frame; :func:`key_session` keys a session (plates per static
camera, registration per operator camera) and can store the result as a session array;
:func:`evaluate_keying` measures any matte stack against the synthetic truth: IoU,
boundary error (pixels), precision and recall per camera, with and without the pitch-side
stewards (real people in the footage, absent from the truth).

Images are RGB uint8, shape (H, W, 3); mattes are bool (H, W), True = foreground.

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> frame = np.empty((120, 160, 3), np.uint8)
>>> frame[:] = (70, 130, 55)
>>> frame[:, ::20] = (60, 110, 45)                      # darker mowing stripes
>>> frame[40:80, 70:80] = (200, 30, 40)                 # a red player
>>> frame[85:95, 60:90] = (42, 78, 33)                  # its shadow
>>> model = fit_pitch_colour_model(frame)
>>> fg = chroma_key(frame, model)
>>> int(fg.sum()), bool(fg[90, 75])
(400, False)
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Iterable, Iterator, Sequence

import numpy as np

from workbench.errors import DataError

__all__ = [
    "KeyingParams",
    "PitchColourModel",
    "fit_pitch_colour_model",
    "check_frame",
    "chroma_key",
    "ground_region",
    "marking_mask",
    "player_height_px",
    "marking_agreement",
    "BackgroundPlate",
    "background_plate",
    "temporal_median",
    "repair_plate",
    "unmix_key",
    "plate_difference_key",
    "warped_background",
    "FLOORS",
    "difference_key",
    "register_homography",
    "WarpedPlate",
    "warped_samples",
    "local_range",
    "plate_bounds",
    "grass_area",
    "clean_matte",
    "key_frame",
    "iter_keyed",
    "key_session",
    "matte_iou",
    "boundary_error_px",
    "steward_mask",
    "evaluate_keying",
    "unusable_frames",
]

# ---------------------------------------------------------------------------------------
# Parameters

#: Sources of the floor colour model (``KeyingParams.floor``).
FLOORS = ("auto", "grass", "dominant")


@dataclass(frozen=True)
class KeyingParams:
    """Every number of the keying stage.

    Attributes
    ----------
    chroma_sigma : float
        Mahalanobis radius of the grass colour model in log-chromaticity (sigmas): a colour
        further from the grass mean is not grass.
    chroma_noise : float
        Noise per channel (grey levels) added to the model's covariance at each colour's
        own brightness (JPEG and sensor noise make dark chroma uncertain).
    min_brightness, max_brightness : float
        Brightness window of grass, as fractions of the median green level of the grass
        the model was fitted on: darker (black kit) or brighter is not grass. Shadows
        reach about 0.38 (sun 0.42 and contact 0.35 darkening together) on the dark stripe.
    diff_chroma : float
        Chromatic residual ``|c - a p|`` (grey levels, RGB norm) above which a pixel
        differs from its plate colour ``p`` (``a`` the brightness ratio).
    diff_shadow_ratio : float
        Brightness ratio ``a`` below which a pixel is darker than any shadow (foreground).
    diff_bright_ratio : float
        Brightness ratio above which a pixel is brighter than its plate (foreground).
    diff_luma : float
        Minimum brightness change (grey levels, RGB norm) for the two ratio tests, so
        noise on dark plate pixels (crowd, black boards) does not key.
    plate_grass_fraction : float
        A plate pixel is grass when at least this fraction of its samples were grass
        (a low value keeps a player standing still out of the plate's decision).
    plate_paint_fraction : float
        A pixel whose colour is paint (between grass and white) is background when at
        least this fraction of its plate samples were paint too: thin far lines alias and
        flicker between paint and grass from frame to frame.
    plate_matches : int
        Operator cameras: a pixel is background when it matches at least this many of
        its warped samples (or all, if fewer are valid): agrees with the sample by
        :func:`difference_key`, or lies within its 3 x 3 range plus ``range_tolerance``.
    range_tolerance : float
        Grey levels added to the 3 x 3 range of a sample.
    diff_open_px : int
        Radius of the opening that pixels keyed by the difference alone must survive
        (together with the chroma-keyed pixels around them): it removes the one-pixel
        slivers a plate leaves along line and board edges, and keeps a player's pixels
        over a line, which touch his pixels over grass.
    grass_area_px : float
        Diameter (pixels at 1920 wide, scaled with the image) of the closing that bridges
        the lines before the holes of the frame's grass are filled (:func:`grass_area`,
        the area the grass encloses). Inside it a plate pixel that is neither grass nor
        paint is a player who stood still while the plate was taken, and the chroma key
        decides there. 0: off.
    stood_reach : float
        A player standing still is in the plate; his white parts then look like line
        paint. Paint-coloured pixels within this geodesic distance (fraction of the image
        width; 8 px at 1920) of his other parts are taken back.
    marking_trust : float
        The projected markings (given calibration) are used only when at least this
        fraction of the paint-coloured pixels that the grass encloses lie on them
        (:func:`marking_agreement`: 0.85-0.95 with a good calibration, 0.05-0.45 with a
        wrong framing, which puts them tens of pixels off).
    off_marks : float
        With trusted markings, paint farther than this from them (fraction of the image
        width; 8 px at 1920) is not line paint: a white kit standing still while the plate
        was taken.
    chroma_area_px : float
        Without a plate, foreground is limited to the area the frame's grass encloses,
        closed by a disk of this diameter (pixels at 1920 wide): boards and stands are
        not grass and would key. The bodies of players standing in front of the far
        boards are inside; their heads above the boards are lost.
    plate_frames : int
        Frames sampled (evenly over the sequence) for a static camera's plate (9 or 27:
        a median of medians of 3 by OpenCV min / max, interleaved in time; otherwise the
        exact median).
    plate_window_s : float
        Operator cameras: the plate is made of the frames up to this long either side of
        the keyed frame, seconds.
    plate_stride_s : float
        Operator cameras: the plate frames ("hubs") are this far apart, seconds (at least
        one frame).
    plate_min_gap_s : float
        Operator cameras: plate frames closer than this to the keyed frame are not used
        (a player has not moved off his own pixels yet), seconds (at least one frame).
    register_scale : float
        Image scale for the ECC registration of operator frames.
    register_eps : float
        ECC stops when its correlation changes by less than this (1e-4: the homography
        then moves the image corners by at most ~0.03 px more than at 1e-6, with a third
        to a half fewer iterations).
    min_ecc : float
        Registrations whose ECC correlation is below this are discarded.
    region_height_m : float
        Height of the volume above the grass (pitch + run-off) whose image is the ground
        region: a person standing on the grass projects inside it.
    region_margin : float
        Extra margin of the ground region, as a fraction of the image width (calibration
        error, wrong framing).
    line_tolerance_px : float
        Half-width added to the projected markings (:func:`marking_mask`), pixels.
    line_chroma : float
        Distance in log-chromaticity from the grass-white mixing segment below which a
        colour is paint (:class:`PitchColourModel`).
    open_px : int or None
        Radius of the morphological opening (0: none). None: from the size of a player
        in the image (:func:`player_height_px`): 1 when a player is at least 60 px tall
        (an operator close-up: it removes the one-pixel streaks that aliasing of the far
        lines and board edges leaves), 0 for wide shots, whose players' limbs are one or
        two pixels wide.
    close_px : int
        Radius of the morphological closing (0: none).
    min_area_px : int or None
        Components smaller than this are removed; None: ``max(3, 5e-6 H W)`` (10 px at
        1920 x 1080).
    max_hole_px : int or None
        Holes up to this area are filled; None: the same as ``min_area_px``.
    floor : {"auto", "grass", "dominant"}
        Where the colour model comes from (:func:`fit_pitch_colour_model`): ``"grass"``
        the dominant green mode, ``"dominant"`` the dominant colour of the floor (an indoor
        floor of any colour), ``"auto"`` grass if there is enough of it, else the dominant
        colour.
    unmix_chroma : float
        Weight of the chroma channels (Cr, Cb) against luma in the unmixing of a static
        plate's difference key (:func:`plate_difference_key`): compressed footage keeps
        chroma at half resolution, so boundary pixels are decided mostly by luma.
    core_diff : float
        Weighted YCrCb distance from the plate (grey levels) above which a pixel that is
        not a shadow of the plate is foreground outright (the *core*).
    alpha_threshold : float
        A pixel next to the core is foreground when its unmixed foreground fraction
        (``F = alpha Fg + beta P``, Fg the colour of the nearest core pixel) exceeds this.
    min_diff : float
        ... and when it differs from the plate by at least this (grey levels).
    shadow_residual, shadow_chroma : float
        A pixel whose colour ``c`` is the plate's ``p`` scaled by ``a`` in 0.3..1.05 within
        a chromatic residual of ``sqrt(shadow_residual^2 + shadow_chroma^2 |p|^2 (1 - a)^2)``
        (grey levels, RGB) is a shadow, never core (compressed footage averages chroma
        over 2 x 2 pixels, so at a shadow's edge the error grows with the light lost).
    roi_diff : float
        Static plates: a block of the frame reduced by ``roi_scale`` whose colour differs
        from the reduced plate by more than this (grey levels, any channel) holds
        foreground candidates; only those blocks are keyed at full size.
    roi_scale : int
        Reduction of the candidate search, >= 1.
    operator_key : {"rules", "unmix"}
        Operator cameras: ``"rules"`` the per-pixel rules against every warped sample
        (:func:`key_frame`); ``"unmix"`` keys against the median of three other frames
        warped onto the frame and repaired (:func:`warped_background`), as a static camera.
        Measured on the demo scene (40 frames, operator cameras, stewards left out):
        ``"unmix"`` IoU 0.865 / 0.732 / 0.854 / 0.846 on cam06 / 08 / 09 / 10 against 0.831 /
        0.797 / 0.784 / 0.833, boundary median 0.12 px against 1.12, pooled 0.800 against
        0.813 (a lone frame next to a motion-blurred window keys badly: its warped frames are
        blurred), and about twice the time per frame; so ``"rules"`` stays the default.
    stood_area : float
        A static plate that shows a player who stood still (neither floor nor paint, inside
        the area the floor encloses) is repaired by inpainting from the floor around, for
        components up to this many squared player heights (bigger ones are painted
        markings or logos and stay).
    """

    chroma_sigma: float = 5.0
    chroma_noise: float = 3.0
    min_brightness: float = 0.25
    max_brightness: float = 1.6
    diff_chroma: float = 22.0
    diff_shadow_ratio: float = 0.33
    diff_bright_ratio: float = 1.15
    diff_luma: float = 25.0
    plate_grass_fraction: float = 0.3
    plate_paint_fraction: float = 0.4
    plate_matches: int = 2
    range_tolerance: float = 8.0
    diff_open_px: int = 1
    grass_area_px: float = 12.0
    stood_reach: float = 0.004
    marking_trust: float = 0.75
    off_marks: float = 0.004
    chroma_area_px: float = 60.0
    plate_frames: int = 9
    plate_window_s: float = 1.0
    plate_stride_s: float = 0.2
    plate_min_gap_s: float = 0.12
    register_scale: float = 0.25
    register_eps: float = 1e-4
    min_ecc: float = 0.8
    region_height_m: float = 2.5
    region_margin: float = 0.02
    line_tolerance_px: float = 3.0
    line_chroma: float = 0.15
    open_px: int | None = None
    close_px: int = 0
    min_area_px: int | None = None
    max_hole_px: int | None = None
    floor: str = "auto"
    unmix_chroma: float = 0.3
    core_diff: float = 30.0
    alpha_threshold: float = 0.45
    min_diff: float = 10.0
    shadow_residual: float = 6.0
    shadow_chroma: float = 0.15
    roi_diff: float = 4.0
    roi_scale: int = 4
    stood_area: float = 0.5
    operator_key: str = "rules"

    def __post_init__(self):
        if self.floor not in FLOORS:
            raise DataError("KeyingParams", f"floor must be one of {', '.join(FLOORS)}, got {self.floor!r}")
        for name in ("chroma_sigma", "core_diff", "min_diff", "shadow_residual", "shadow_chroma", "roi_diff"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise DataError("KeyingParams", f"{name} must be a finite number >= 0, got {v!r}")
        if not (isinstance(self.unmix_chroma, (int, float)) and 0 <= self.unmix_chroma <= 4):
            raise DataError("KeyingParams", f"unmix_chroma must be in [0, 4], got {self.unmix_chroma!r}")
        if not (isinstance(self.alpha_threshold, (int, float)) and 0 < self.alpha_threshold < 1):
            raise DataError("KeyingParams", f"alpha_threshold must be in (0, 1), got {self.alpha_threshold!r}")
        if not (isinstance(self.roi_scale, (int, np.integer)) and 1 <= self.roi_scale <= 16):
            raise DataError("KeyingParams", f"roi_scale must be an integer in 1..16, got {self.roi_scale!r}")
        if not (isinstance(self.plate_frames, (int, np.integer)) and self.plate_frames >= 1):
            raise DataError("KeyingParams", f"plate_frames must be an integer >= 1, got {self.plate_frames!r}")
        if self.operator_key not in ("unmix", "rules"):
            raise DataError("KeyingParams", f"operator_key must be 'unmix' or 'rules', got {self.operator_key!r}")
        if not (isinstance(self.stood_area, (int, float)) and self.stood_area >= 0):
            raise DataError("KeyingParams", f"stood_area must be >= 0, got {self.stood_area!r}")

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)

    def opening_for(self, player_px: float | None) -> int:
        """``open_px``, or the automatic radius for players ``player_px`` tall."""
        if self.open_px is not None:
            return int(self.open_px)
        if player_px is None or not np.isfinite(player_px):
            return 0
        return int(min(2, player_px // 60))

    def area_floor(self, shape) -> int:
        """``min_area_px`` for an image of shape (H, W, ...)."""
        if self.min_area_px is not None:
            return int(self.min_area_px)
        return max(3, int(round(5e-6 * shape[0] * shape[1])))

    def hole_ceiling(self, shape) -> int:
        """``max_hole_px`` for an image of shape (H, W, ...)."""
        return int(self.max_hole_px) if self.max_hole_px is not None else self.area_floor(shape)


# ---------------------------------------------------------------------------------------
# Input checks


def check_frame(frame, source: str = "frame", size: tuple | None = None) -> np.ndarray:
    """Check that ``frame`` is a usable RGB image and return it as a contiguous array.

    Parameters
    ----------
    frame : array-like, shape (H, W, 3), uint8
    source : str
        Named in the error (e.g. ``"cam02 frame 17"``).
    size : tuple of int, optional
        Expected (width, height), pixels.

    Returns
    -------
    ndarray of uint8, shape (H, W, 3), C-contiguous

    Raises
    ------
    DataError
        Wrong type, dtype or shape, wrong size, or an all-black frame (no signal).
    """
    if not isinstance(frame, np.ndarray):
        raise DataError(source, f"expected an RGB image as a numpy array, got {type(frame).__name__}")
    if frame.dtype != np.uint8:
        raise DataError(source, f"expected dtype uint8 (0..255 RGB), got {frame.dtype}")
    if frame.ndim != 3 or frame.shape[2] != 3:
        raise DataError(source, f"expected shape (H, W, 3) RGB, got {frame.shape}")
    if size is not None and (frame.shape[1], frame.shape[0]) != tuple(int(s) for s in size):
        raise DataError(source, f"frame is {frame.shape[1]}x{frame.shape[0]}, expected {size[0]}x{size[1]}")
    if frame.shape[0] < 8 or frame.shape[1] < 8:
        raise DataError(source, f"frame {frame.shape[1]}x{frame.shape[0]} is too small to key")
    if not frame.any():
        raise DataError(source, "frame is all black (no signal)")
    return np.ascontiguousarray(frame)


def _check_mask(mask, shape, source: str, what: str) -> np.ndarray:
    mask = np.asarray(mask)
    if mask.shape != tuple(shape):
        raise DataError(source, f"{what} has shape {mask.shape}, expected {tuple(shape)}")
    return mask.astype(bool, copy=False)


# ---------------------------------------------------------------------------------------
# The pitch colour model

_LOG1P = np.log1p(np.arange(256, dtype=np.float32))
_UNCODED = np.uint8(255)    # a colour the lazily filled table has not coded yet
_MARKED = np.uint8(254)     # (while it is being coded)

#: Codes of the colour lookup table.
GRASS, PAINT = 1, 2



def _rgb_index(rgb: np.ndarray) -> np.ndarray:
    """Index ``R | G << 8 | B << 16`` of RGB colours (..., 3) uint8, int64 or uint32."""
    import cv2

    if rgb.dtype == np.uint8 and rgb.ndim >= 2 and rgb.shape[-1] == 3 and rgb.size > 12288:
        img = np.ascontiguousarray(rgb).reshape(-1, 1, 3) if rgb.ndim != 3 else np.ascontiguousarray(rgb)
        rgba = cv2.cvtColor(img, cv2.COLOR_RGB2RGBA)
        return (rgba.view(np.uint32)[..., 0] & np.uint32(0xFFFFFF)).reshape(rgb.shape[:-1])
    r = rgb.astype(np.int64)
    return r[..., 0] | (r[..., 1] << 8) | (r[..., 2] << 16)


@dataclass
class PitchColourModel:
    """Grass colour: a Gaussian in log-chromaticity and a brightness window.

    Attributes
    ----------
    mean : ndarray, shape (2,)
        Mean of ``(log(1+R) - log(1+G), log(1+B) - log(1+G))`` over grass.
    cov : ndarray, shape (2, 2)
        Its covariance.
    green : float
        Median green level of the grass, grey levels (0..255).
    sigma : float
        Mahalanobis radius: colours further from ``mean`` are not grass.
    min_brightness, max_brightness : float
        Grass has ``green * min_brightness <= G <= green * max_brightness``.
    noise : float
        Sensor / compression noise per channel, grey levels. The chroma of a dark pixel is
        noisier (``d log X = dX / X``), so each colour's test uses ``cov`` plus the noise
        covariance at its own brightness: shadowed grass stays grass.
    line_chroma : float
        Half-width (log-chromaticity) of the band around the segment from the grass mean
        to neutral (white) that holds grass-paint mixtures (code ``PAINT``).
    paint_min_brightness : float
        Paint has ``G >= green * paint_min_brightness`` (white paint in shadow stays paint,
        black kit is not paint).
    n_pixels : int
        Pixels the model was fitted on.

    Notes
    -----
    :meth:`classify` looks every pixel up in a table of all 2^24 RGB colours (16 MB,
    built on first use, about 0.5 s): 0 = other, ``GRASS`` = 1, ``PAINT`` = 2 (a colour
    between grass and white: line paint and its antialiased edges).
    """

    mean: np.ndarray
    cov: np.ndarray
    green: float
    sigma: float = 5.0
    min_brightness: float = 0.25
    max_brightness: float = 1.6
    noise: float = 3.0
    line_chroma: float = 0.15
    paint_min_brightness: float = 0.35
    n_pixels: int = 0
    _table: np.ndarray | None = field(default=None, repr=False, compare=False)
    _complete: bool = field(default=False, repr=False, compare=False)

    def with_params(self, params: KeyingParams) -> "PitchColourModel":
        """The same fit with the thresholds of ``params``."""
        new = dataclasses.replace(self, sigma=params.chroma_sigma, min_brightness=params.min_brightness,
                                  max_brightness=params.max_brightness, line_chroma=params.line_chroma,
                                  noise=params.chroma_noise, _table=None)
        same = (new.sigma, new.min_brightness, new.max_brightness, new.line_chroma, new.noise) == (
            self.sigma, self.min_brightness, self.max_brightness, self.line_chroma, self.noise)
        if same:
            new._table, new._complete = self._table, self._complete
        return new

    def as_dict(self) -> dict:
        return {"mean": self.mean.tolist(), "cov": self.cov.tolist(), "green": self.green, "sigma": self.sigma,
                "min_brightness": self.min_brightness, "max_brightness": self.max_brightness,
                "noise": self.noise, "line_chroma": self.line_chroma,
                "paint_min_brightness": self.paint_min_brightness, "n_pixels": self.n_pixels}

    def mahalanobis(self, rgb: np.ndarray) -> np.ndarray:
        """Mahalanobis distance (sigmas) of colours (..., 3) uint8 from the grass mean; float32.

        The covariance is ``cov`` plus the noise covariance at each colour's brightness.
        """
        c = np.asarray(rgb, np.uint8)
        lg = _LOG1P[c]
        x = c.astype(np.float32) + 1.0
        return np.sqrt(self._d2(lg[..., 0] - lg[..., 1], lg[..., 2] - lg[..., 1], x[..., 0], x[..., 1], x[..., 2]))

    def _d2(self, u, v, r1, g1, b1):
        """Squared Mahalanobis distance of log-chromaticities (u, v) at brightness (r+1, g+1, b+1)."""
        n2 = np.float32(self.noise ** 2)
        ig2 = n2 / (g1 * g1)
        a = np.float32(self.cov[0, 0]) + n2 / (r1 * r1) + ig2
        c = np.float32(self.cov[1, 1]) + n2 / (b1 * b1) + ig2
        b = np.float32(self.cov[0, 1]) + ig2
        det = a * c - b * b
        du = u - np.float32(self.mean[0])
        dv = v - np.float32(self.mean[1])
        return (c * du * du - 2 * b * du * dv + a * dv * dv) / det

    @property
    def table(self) -> np.ndarray:
        """The lookup table, uint8 (2^24,), indexed by ``R | G << 8 | B << 16``."""
        if not self._complete:
            self._table = self._build_table()
            self._complete = True
        return self._table

    def _codes_of(self, index: np.ndarray) -> np.ndarray:
        """Codes of the colours ``R | G << 8 | B << 16`` (N,): the table's formulas, colour by colour.

        The same float32 operations as :meth:`_build_table` on the same operands, so the
        codes are the table's, bit for bit.
        """
        mu = self.mean.astype(np.float32)
        lg = _LOG1P
        r = (index & 255).astype(np.intp)
        g = ((index >> 8) & 255).astype(np.intp)
        b = ((index >> 16) & 255).astype(np.intp)
        ar = np.arange(256)
        g_ok = (ar >= self.green * self.min_brightness) & (ar <= self.green * self.max_brightness)
        p_ok = ar >= self.green * self.paint_min_brightness
        seg = -mu
        seg_len2 = float(seg @ seg)
        s2 = self.sigma * self.sigma
        x1 = np.arange(256, dtype=np.float32) + 1.0
        u = lg[r] - lg[g]
        v = lg[b] - lg[g]
        du = u - mu[0]
        dv = v - mu[1]
        grass = (self._d2(u, v, x1[r], x1[g], x1[b]) <= s2) & g_ok[g]
        c2 = np.float32(self.line_chroma ** 2)
        inv_len = np.float32(1.0 / max(seg_len2, 1e-12))
        sp = np.clip((du * seg[0] + dv * seg[1]) * inv_len, 0.0, 1.0)
        e2 = (du - sp * seg[0]) ** 2 + (dv - sp * seg[1]) ** 2
        paint = (e2 <= c2) & p_ok[g]
        return np.where(grass, np.uint8(GRASS), np.where(paint, np.uint8(PAINT), np.uint8(0)))

    def _build_table(self) -> np.ndarray:
        mu = self.mean.astype(np.float32)
        lg = _LOG1P
        u_rg = lg[None, :] - lg[:, None]                  # [g, r] -> log(1+r) - log(1+g)
        out = np.empty((256, 256, 256), np.uint8)           # [b, g, r]
        g_lo = self.green * self.min_brightness
        g_hi = self.green * self.max_brightness
        g_ok = (np.arange(256) >= g_lo) & (np.arange(256) <= g_hi)
        p_ok = np.arange(256) >= self.green * self.paint_min_brightness     # paint is not black
        # paint: distance of (u, v) from the segment mean -> (0, 0)
        seg = -mu
        seg_len2 = float(seg @ seg)
        s2 = self.sigma * self.sigma
        x1 = np.arange(256, dtype=np.float32) + 1.0
        r1 = x1[None, None, :]
        g1 = x1[None, :, None]
        u = u_rg[None]                                        # (1, g, r)
        du = u - mu[0]
        ok_g = g_ok[None, :, None]
        ok_p = p_ok[None, :, None]
        c2 = np.float32(self.line_chroma ** 2)
        inv_len = np.float32(1.0 / max(seg_len2, 1e-12))
        step = 32
        for b0 in range(0, 256, step):                        # blocks of blue values
            bb = np.arange(b0, b0 + step)
            v = (lg[bb][:, None] - lg[None, :])[:, :, None]   # (b, g, 1)
            dv = v - mu[1]
            grass = (self._d2(u, v, r1, g1, x1[bb][:, None, None]) <= s2) & ok_g
            # projection on the grass->white segment
            sp = np.clip((du * seg[0] + dv * seg[1]) * inv_len, 0.0, 1.0)
            e2 = (du - sp * seg[0]) ** 2 + (dv - sp * seg[1]) ** 2
            paint = (e2 <= c2) & ok_p
            o = out[b0:b0 + step]
            o[:] = np.where(grass, np.uint8(GRASS), np.where(paint, np.uint8(PAINT), np.uint8(0)))
        return out.reshape(-1)

    def classify(self, rgb: np.ndarray) -> np.ndarray:
        """Codes of colours (..., 3) uint8: 0 other, ``GRASS``, ``PAINT``; uint8 (...).

        Until :attr:`table` is built whole, the table is filled lazily: the colours met for
        the first time (a frame holds a few hundred thousand distinct colours of the 2^24,
        the next frames few new ones) are coded by :meth:`_codes_of` and kept.
        """
        idx = _rgb_index(np.asarray(rgb, np.uint8))
        if self._complete:
            return self.table[idx]
        if self._table is None:
            self._table = np.full(1 << 24, _UNCODED, np.uint8)
        codes = self._table[idx]
        new = codes == _UNCODED
        if new.any():
            fresh = idx[new]
            if len(fresh) > 1 << 16:
                # many: each distinct colour once (marked in the table, then found)
                self._table[fresh] = _MARKED
                u = np.flatnonzero(self._table == _MARKED)
                self._table[u] = self._codes_of(u)
                codes[new] = self._table[fresh]
            else:
                codes[new] = self._table[fresh] = self._codes_of(fresh)
        return codes

    def is_grass(self, rgb: np.ndarray) -> np.ndarray:
        """Whether colours (..., 3) uint8 are grass (any stripe, in or out of shadow); bool (...)."""
        return self.classify(rgb) == GRASS


def fit_pitch_colour_model(frames, region=None, params: KeyingParams = KeyingParams(), max_pixels: int = 400_000,
                           source: str = "frame", floor: str | None = None) -> PitchColourModel:
    """Learn the floor colour (grass, or an indoor floor of any colour) from one frame or a few.

    Grass (``floor="grass"``): greenish pixels (G above R and B, saturated, not dark) are
    the candidates; the model starts at their median log-chromaticity with a robust (MAD)
    spread. Any floor (``"dominant"``): every pixel that is not dark is a candidate and
    the model starts at the peak of their log-chromaticity histogram (bins of 0.02), the
    floor being the colour most of the region shows (a plate is the best input: no
    players). Either way it is refitted four times on the pixels within 3.5 sigma, which
    converges on the dominant mode (both mowing stripes, lit and shadowed) and leaves out
    lines, players and boards. ``"auto"`` is grass when at least 10 % of the sampled
    pixels are grass-coloured, else the dominant colour.

    Parameters
    ----------
    frames : ndarray, shape (H, W, 3) or (N, H, W, 3), uint8, or a list of such frames
        RGB.
    region : ndarray of bool, shape (H, W) or (N, H, W), optional
        Where the floor is expected (e.g. :func:`ground_region`); default everywhere.
    params : KeyingParams
        Thresholds stored in the model (``chroma_sigma``, brightness window) and
        ``floor``.
    max_pixels : int
        Candidates are subsampled to at most this many.
    source : str
        Named in errors.
    floor : {"auto", "grass", "dominant"}, optional
        Overrides ``params.floor``.

    Returns
    -------
    PitchColourModel
        ``green`` is the median green level of the floor (the brightness reference).

    Raises
    ------
    DataError
        If a frame is not RGB uint8, ``floor`` is unknown, or (grass) fewer than 500
        pixels (or 1 %) look like grass, or (dominant) fewer than 500 pixels are not dark.
    """
    floor = params.floor if floor is None else floor
    if floor not in FLOORS:
        raise DataError(source, f"floor must be one of {', '.join(FLOORS)}, got {floor!r}")
    if isinstance(frames, np.ndarray) and frames.ndim == 3:
        frames = [frames]
    frames = [check_frame(f, f"{source} {i}" if len(frames) > 1 else source) for i, f in enumerate(frames)]
    if region is not None:
        region = np.asarray(region, bool)
        regions = [region] * len(frames) if region.ndim == 2 else list(region)
    else:
        regions = [None] * len(frames)
    rng = np.random.default_rng(0)
    per = max_pixels // len(frames)
    cand, allc, total = [], [], 0
    for f, r in zip(frames, regions):
        step = max(1, int(np.sqrt(f.shape[0] * f.shape[1] / max(per, 1))))
        sub = f[::step, ::step].reshape(-1, 3).astype(np.int16)
        if r is not None:
            sub = sub[_check_mask(r, f.shape[:2], source, "region")[::step, ::step].reshape(-1)]
        total += len(sub)
        R, G, B = sub[:, 0], sub[:, 1], sub[:, 2]
        ok = (G > R) & (G > B) & (G >= 30) & ((G - np.minimum(R, B)) >= 0.15 * G)
        c = sub[ok]
        if len(c) > per:
            c = c[rng.choice(len(c), per, replace=False)]
        cand.append(c)
        a = sub[sub.max(axis=1) >= 30]
        if len(a) > per:
            a = a[rng.choice(len(a), per, replace=False)]
        allc.append(a)
    cand = np.concatenate(cand) if cand else np.zeros((0, 3), np.int16)
    allc = np.concatenate(allc) if allc else np.zeros((0, 3), np.int16)
    if floor == "auto":
        floor = "grass" if len(cand) >= max(500, 0.1 * total) else "dominant"
    if floor == "grass":
        if len(cand) < max(500, 0.01 * total):
            raise DataError(source, f"no pitch: only {len(cand)} of {total} sampled pixels are grass-coloured "
                                    f"(is this a frame of a grass pitch? KeyingParams(floor='dominant') keys "
                                    f"any floor colour)")
    else:
        if len(allc) < 500:
            raise DataError(source, f"no floor: only {len(allc)} of {total} sampled pixels are bright enough "
                                    f"to fit a floor colour")
        cand = allc
    lg = _LOG1P[cand.astype(np.uint8)]
    uv = np.stack([lg[:, 0] - lg[:, 1], lg[:, 2] - lg[:, 1]], axis=1).astype(np.float64)
    if floor == "grass":
        mean = np.median(uv, axis=0)
        mad = np.median(np.abs(uv - mean), axis=0) * 1.4826
        cov = np.diag(np.maximum(mad, 0.01) ** 2)
    else:
        # the peak of the log-chromaticity histogram, smoothed over 3 x 3 bins
        b = 0.02
        lo = uv.min(axis=0)
        idx = np.floor((uv - lo) / b).astype(np.int64)
        shape = tuple(idx.max(axis=0) + 1)
        hist = np.zeros(shape, np.float32)
        np.add.at(hist, (idx[:, 0], idx[:, 1]), 1.0)
        import cv2

        hist = cv2.blur(hist, (3, 3)) if min(shape) >= 3 else hist
        pk = np.array(np.unravel_index(int(np.argmax(hist)), shape))
        mean = lo + (pk + 0.5) * b
        cov = np.diag([0.03 ** 2, 0.03 ** 2])
    keep = np.ones(len(uv), bool)
    for _ in range(4):
        d = uv - mean
        d2 = np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov), d)
        keep = d2 <= 3.5 ** 2
        if keep.sum() < 100:
            break
        mean = uv[keep].mean(axis=0)
        # a trimmed Gaussian's covariance is smaller than the full one's: 3.5-sigma
        # trimming in 2-D keeps 99.8 %, the correction is about 1 %
        cov = np.cov(uv[keep].T) * 1.01 + np.eye(2) * 1e-5
    green = float(np.median(cand[keep, 1])) if keep.any() else float(np.median(cand[:, 1]))
    return PitchColourModel(mean=mean, cov=cov, green=max(green, 1.0), sigma=params.chroma_sigma,
                            min_brightness=params.min_brightness, max_brightness=params.max_brightness,
                            noise=params.chroma_noise,
                            line_chroma=params.line_chroma, n_pixels=int(keep.sum()))


def chroma_key(frame: np.ndarray, model: PitchColourModel, region=None, source: str = "frame") -> np.ndarray:
    """Foreground by colour alone: every pixel that is not grass (inside ``region``).

    Parameters
    ----------
    frame : ndarray of uint8, shape (H, W, 3)
        RGB.
    model : PitchColourModel
    region : ndarray of bool, shape (H, W), optional
        The ground region (:func:`ground_region`); outside it nothing is foreground.

    Returns
    -------
    ndarray of bool, shape (H, W)
        True where the pixel is not grass. White lines and boards are not grass either:
        :func:`key_frame` removes them with the plate or the markings.
    """
    frame = check_frame(frame, source)
    fg = model.classify(frame) != GRASS
    if region is not None:
        fg &= _check_mask(region, frame.shape[:2], source, "region")
    return fg


# ---------------------------------------------------------------------------------------
# Geometry: where the ground is, where the lines are


def _pitch():
    from workbench.capture.pitch import Pitch

    return Pitch()


def ground_region(camera, pitch=None, height_m: float = 2.5, margin_px: float = 40.0, step_px: int = 8) -> np.ndarray:
    """The image of the volume above the grass: where a person on the pitch or run-off can appear.

    A pixel is in the region when its viewing ray, between heights ``height_m`` and 0,
    passes over the grass rectangle (pitch + run-off, up to the foot of the boards). It is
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

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    import cv2

    pitch = pitch or _pitch()
    W, H = camera.size
    gx = np.arange(0, W + step_px, step_px, dtype=np.float64).clip(max=W - 1)
    gy = np.arange(0, H + step_px, step_px, dtype=np.float64).clip(max=H - 1)
    uu, vv = np.meshgrid(gx, gy)
    d = camera.rays(np.stack([uu.ravel(), vv.ravel()], axis=1))
    C = camera.centre
    bx, by = pitch.boards
    down = d[:, 2] < -1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        s_top = np.where(C[2] > height_m, (C[2] - height_m) / -d[:, 2], 0.0)
        s_bot = C[2] / -d[:, 2]
    # Liang-Barsky clip of the segment A + s (B - A), s in [0, 1], against the rectangle
    A = C[:2] + s_top[:, None] * d[:, :2]
    B = C[:2] + s_bot[:, None] * d[:, :2]
    D = B - A
    lo = np.zeros(len(d))
    hi = np.ones(len(d))
    inside = down.copy()
    for k, half in ((0, bx), (1, by)):
        for sign in (-1.0, 1.0):
            # constraint: sign * (A + s D) <= half
            p = sign * D[:, k]
            q = half - sign * A[:, k]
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
    # nearest upsampling: grid node (i, j) covers pixels within step/2 of it
    rows = np.clip(np.round(np.arange(H) / step_px).astype(int), 0, len(gy) - 1)
    cols = np.clip(np.round(np.arange(W) / step_px).astype(int), 0, len(gx) - 1)
    return coarse[rows][:, cols].astype(bool)


def marking_agreement(frame: np.ndarray, model: "PitchColourModel", markings: np.ndarray,
                      close_px: float | None = None) -> float:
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

    Returns
    -------
    float
        Fraction (0..1) of the paint-coloured pixels inside the area the grass encloses
        that lie on the markings; NaN when there is no paint.
    """
    frame = check_frame(frame)
    code = model.classify(frame)
    if close_px is None:
        close_px = 12.0 * frame.shape[1] / 1920.0
    paint = (code == PAINT) & grass_area(code == GRASS, close_px)
    n = int(paint.sum())
    if n == 0:
        return float("nan")
    return float((paint & _check_mask(markings, frame.shape[:2], "markings", "markings")).sum()) / n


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

    pitch = pitch or _pitch()
    W, H = camera.size
    out = np.zeros((H, W), np.uint8)
    fx = float(camera.K[0, 0])
    corners = camera.undistort_pixels(np.array([[0, 0], [W - 1, 0], [0, H - 1], [W - 1, H - 1]], float))
    box_lo, box_hi = corners.min(axis=0), corners.max(axis=0)
    pad = 0.15 * (box_hi - box_lo)
    box_lo, box_hi = box_lo - pad, box_hi + pad
    for pl in pitch.markings(arc_step=step_m):
        seg = np.diff(pl, axis=0)
        n = np.maximum(np.ceil(np.linalg.norm(seg, axis=1) / step_m), 1).astype(int)
        pts = [pl[:1]] + [pl[i] + seg[i] * (np.arange(1, n[i] + 1) / n[i])[:, None] for i in range(len(seg))]
        P = np.concatenate(pts)
        X = np.concatenate([P, np.zeros((len(P), 1))], axis=1)
        Xc = camera.to_camera(X)
        z = Xc[:, 2]
        ok = z > 0.5
        xy = Xc[:, :2] / np.where(ok, z, 1.0)[:, None]
        ok &= np.all((xy >= box_lo) & (xy <= box_hi), axis=1)
        if not ok.any():
            continue
        uv = distort_normalised(xy, camera.dist) @ camera.K[:2, :2].T + camera.K[:2, 2]
        width = pitch.line_width * fx / np.maximum(z, 0.5)
        q = np.round(uv * 16).astype(np.int32)
        # runs of visible points, drawn in pieces of 8 segments, each with its own width
        i, n = 0, len(uv)
        while i < n - 1:
            if not (ok[i] and ok[i + 1]):
                i += 1
                continue
            j = i + 1
            while j < n - 1 and j - i < 8 and ok[j + 1]:
                j += 1
            th = int(np.ceil(width[i:j + 1].max() + 2 * tolerance_px))
            cv2.polylines(out, [q[i:j + 1].reshape(-1, 1, 2)], False, 1, max(th, 1), lineType=cv2.LINE_8, shift=4)
            i = j
    return out.astype(bool)


# ---------------------------------------------------------------------------------------
# Plates and difference keying


@dataclass
class BackgroundPlate:
    """A static camera's background: the median frame and how often each pixel was grass.

    Attributes
    ----------
    image : ndarray of uint8, shape (H, W, 3)
        The background, RGB: the temporal median of the sampled frames (or a given plate),
        with the players who stood still while it was taken painted over (``stood``).
    grass_fraction : ndarray of float32, shape (H, W)
        Fraction of the sampled frames in which the pixel was grass (0..1).
    paint_fraction : ndarray of float32, shape (H, W)
        Fraction in which it was paint-coloured (line paint, ``PAINT``).
    low, high : ndarray of uint8, shape (H, W, 3)
        :func:`local_range` of ``image``: a pixel within it (plus ``range_tolerance``)
        matches the plate, which keeps compression noise in textured areas (the crowd,
        board edges) from keying.
    frames : list of int
        The frames sampled (indices into the sequence, when known).
    stood : ndarray of bool, shape (H, W), optional
        Pixels where the median showed a player who stood still (neither floor nor paint,
        inside the area the floor encloses), repaired by inpainting from the floor around.
    """

    image: np.ndarray
    grass_fraction: np.ndarray
    paint_fraction: np.ndarray
    low: np.ndarray | None = None
    high: np.ndarray | None = None
    frames: list = field(default_factory=list)
    stood: np.ndarray | None = None

    @property
    def shape(self) -> tuple:
        return self.image.shape

    def small(self, scale: int) -> np.ndarray:
        """The image reduced by ``scale`` (``cv2.INTER_AREA``), int16 (h, w, 3); cached."""
        import cv2

        cache = self.__dict__.setdefault("_small_cache", {})
        if scale not in cache:
            H, W = self.image.shape[:2]
            cache.clear()
            cache[scale] = cv2.resize(self.image, (-(-W // scale), -(-H // scale)), interpolation=cv2.INTER_AREA)
        return cache[scale]

    def paint_mask(self, model: "PitchColourModel", fraction: float) -> np.ndarray:
        """Where the plate shows paint: its median is paint-coloured, or at least ``fraction``
        of its frames were; bool (H, W), cached per (model, fraction)."""
        key = (id(model), float(fraction))
        cache = self.__dict__.setdefault("_paint_cache", {})
        if key not in cache:
            cache.clear()
            cache[key] = (self.paint_fraction >= fraction) | (model.classify(self.image) == PAINT)
        return cache[key]


def temporal_median(frames: Sequence[np.ndarray]) -> np.ndarray:
    """Per-pixel, per-channel median of frames (H, W, 3) uint8; uint8 (H, W, 3).

    9 or 27 frames: a median of medians of three (``cv2.min`` / ``cv2.max``, multi-threaded),
    each triple taken a third of the sequence apart, so a player who stays on the same
    pixels for less than a third of it is in at most one frame of each triple and drops
    out; any other count: the exact median (``np.partition``, band by band).
    """
    import cv2

    n = len(frames)
    if n in (9, 27):
        level = list(frames)
        while len(level) > 1:
            k = len(level) // 3
            level = [cv2.max(cv2.min(level[i], level[i + k]),
                             cv2.min(cv2.max(level[i], level[i + k]), level[i + 2 * k])) for i in range(k)]
        return level[0]
    shape = frames[0].shape
    out = np.empty(shape, np.uint8)
    rows = 64
    for r0 in range(0, shape[0], rows):
        band = np.stack([f[r0:r0 + rows] for f in frames])
        if n % 2:
            out[r0:r0 + rows] = np.partition(band, n // 2, axis=0)[n // 2]
        else:
            part = np.partition(band, (n // 2 - 1, n // 2), axis=0)
            out[r0:r0 + rows] = ((part[n // 2 - 1].astype(np.uint16) + part[n // 2] + 1) // 2).astype(np.uint8)
    return out


def repair_plate(image: np.ndarray, model: PitchColourModel, max_area_px: float, close_px: float = 12.0,
                 pad_px: int = 2, markings: np.ndarray | None = None, off_px: float = 4.0
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Paint over the players a plate shows (they stood still while it was taken).

    A plate pixel that is neither floor nor paint (or, with ``markings``, paint farther
    than ``off_px`` from them: a white kit), inside the area the floor encloses
    (:func:`grass_area`), is a player; each such component up to ``max_area_px`` pixels
    (bigger ones are painted logos and stay), grown by ``pad_px`` (his soft edge), is
    inpainted from the floor around it (``cv2.inpaint``, Telea), all at once.

    Parameters
    ----------
    image : ndarray of uint8, shape (H, W, 3)
    model : PitchColourModel
    max_area_px : float
    close_px : float
        As for :func:`grass_area`, pixels at 1920 wide (scaled with the image).
    pad_px : int
    markings : ndarray of bool, shape (H, W), optional
        :func:`marking_mask` of a calibration that fits the plate.
    off_px : float
        Pixels.

    Returns
    -------
    image : ndarray of uint8, shape (H, W, 3)
        A repaired copy (the input itself when there was nothing to repair).
    stood : ndarray of bool, shape (H, W)
        The pixels painted over.
    """
    import cv2

    code = model.classify(image)
    W = image.shape[1]
    inside = grass_area(code == GRASS, close_px * W / 1920.0)
    other = code == 0
    if markings is not None:
        r = max(1, int(round(off_px)))
        off = cv2.dilate(_check_mask(markings, code.shape, "repair_plate", "markings").view(np.uint8),
                         np.ones((2 * r + 1, 2 * r + 1), np.uint8)) == 0
        other |= (code == PAINT) & off
    cand = (other & inside).view(np.uint8)
    stood = np.zeros(image.shape[:2], bool)
    n, lab, st, _ = cv2.connectedComponentsWithStats(cand, connectivity=8)
    if n <= 1:
        return image, stood
    small = st[:, cv2.CC_STAT_AREA] <= max_area_px
    small[0] = False
    if not small.any():
        return image, stood
    # every eligible component at once (grown by his soft edge), then one inpainting per
    # group, so no group is filled from a neighbour that is still unrepaired
    k = np.ones((2 * pad_px + 1, 2 * pad_px + 1), np.uint8)
    mask = cv2.dilate(small[lab].view(np.uint8), k)
    out = image.copy()
    n, lab, st, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    H = image.shape[0]
    r = 4
    for i in range(1, n):
        x, y, w, h = st[i, :4]
        x0, y0, x1, y1 = max(x - r, 0), max(y - r, 0), min(x + w + r, W), min(y + h + r, H)
        m = (lab[y0:y1, x0:x1] == i).view(np.uint8)
        out[y0:y1, x0:x1] = cv2.inpaint(np.ascontiguousarray(out[y0:y1, x0:x1]), m, 3, cv2.INPAINT_TELEA)
        stood[y0:y1, x0:x1] |= m.view(bool)
    return out, stood


def background_plate(frames, model: PitchColourModel, frame_ids: Sequence[int] | None = None,
                     source: str = "plate", band_rows: int = 64, repair_area_px: float | None = None,
                     image: np.ndarray | None = None, markings: np.ndarray | None = None,
                     off_px: float = 4.0) -> BackgroundPlate:
    """The background plate of a static camera: the temporal median, players who stood painted over.

    Players move, so each pixel shows the background in most frames and the median is the
    background (:func:`temporal_median`). A player who stands on the same pixels for more
    than half the frames stays in it; with ``repair_area_px`` those players are painted
    over from the floor around (:func:`repair_plate`) and marked in ``stood``.

    Parameters
    ----------
    frames : sequence of ndarray of uint8, shape (H, W, 3), or ndarray (N, H, W, 3)
        RGB frames spread over the sequence (e.g. 9 evenly spaced).
    model : PitchColourModel
    frame_ids : sequence of int, optional
        Their frame indices (kept in the result).
    source : str
        Named in errors.
    band_rows : int
        Rows processed at once (memory; the exact median).
    repair_area_px : float, optional
        Largest component repaired (pixels); None: no repair.
    image : ndarray of uint8, shape (H, W, 3), optional
        A given plate (a picture of the empty scene): used instead of the median (and
        still repaired).
    markings, off_px : optional
        For the repair (:func:`repair_plate`): white kits off the markings are players.

    Returns
    -------
    BackgroundPlate

    Raises
    ------
    DataError
        No frames, frames of different sizes, or a frame that is not RGB uint8.
    """
    frames = [check_frame(f, f"{source} frame {i}") for i, f in enumerate(frames)]
    if not frames and image is None:
        raise DataError(source, "no frames to build a plate from")
    shape = frames[0].shape if frames else image.shape
    for i, f in enumerate(frames):
        if f.shape != shape:
            raise DataError(source, f"frame {i} is {f.shape[1]}x{f.shape[0]}, frame 0 is {shape[1]}x{shape[0]}")
    count = np.zeros(shape[:2], np.uint16)
    paint = np.zeros(shape[:2], np.uint16)
    for f in frames:
        code = model.classify(f)
        count += code == GRASS
        paint += code == PAINT
    n = max(len(frames), 1)
    if image is not None:
        image = check_frame(image, f"{source} image", size=(shape[1], shape[0]))
    else:
        image = temporal_median(frames)
    stood = None
    if repair_area_px is not None and repair_area_px > 0:
        image, stood = repair_plate(image, model, repair_area_px, markings=markings, off_px=off_px)
    if not frames:
        code = model.classify(image)
        count, paint = (code == GRASS).astype(np.uint16), (code == PAINT).astype(np.uint16)
    low, high = local_range(image)
    return BackgroundPlate(image, (count / np.float32(n)).astype(np.float32), (paint / np.float32(n)).astype(np.float32),
                           low, high, list(frame_ids) if frame_ids is not None else [], stood)


def unmix_key(frame: np.ndarray, plate: np.ndarray, params: KeyingParams = KeyingParams()) -> np.ndarray:
    """Difference key of an image (or crop) against its plate, boundary pixels by unmixing.

    In YCrCb with the chroma weighted by ``unmix_chroma`` (compressed footage keeps chroma
    at half resolution), a pixel farther than ``core_diff`` from the plate colour ``P``
    that is not a shadow (the plate's RGB scaled by 0.3..1.05 within
    ``shadow_residual``) is *core* foreground. A pixel within 2.5 px of the core is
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
    shadow = (a > 0.3) & (a < 1.05) & (res2 < allow)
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
        a11 = np.einsum("nk,nk->n", g, g)
        a12 = np.einsum("nk,nk->n", g, pv)
        a22 = np.einsum("nk,nk->n", pv, pv) + np.float32(1e-3)
        b1 = np.einsum("nk,nk->n", g, fv)
        b2 = np.einsum("nk,nk->n", pv, fv)
        det = a11 * a22 - a12 * a12
        alpha = (b1 * a22 - a12 * b2) / np.maximum(det, np.float32(1e-6))
        ok = alpha > params.alpha_threshold
        out[ny[ok], nx[ok]] = True
    return out


def _pack(boxes, gap: int = 4, width: int = 2048):
    """Shelf packing of boxes (x0, y0, x1, y1) into a mosaic: (offsets (N, 2) x, y; mosaic (h, w))."""
    order = sorted(range(len(boxes)), key=lambda i: -(boxes[i][3] - boxes[i][1]))
    offs = np.zeros((len(boxes), 2), int)
    x = y = shelf = 0
    wmax = 0
    for i in order:
        bw, bh = boxes[i][2] - boxes[i][0], boxes[i][3] - boxes[i][1]
        if x > 0 and x + bw > width:
            y += shelf + gap
            x = shelf = 0
        offs[i] = (x, y)
        x += bw + gap
        wmax = max(wmax, x)
        shelf = max(shelf, bh)
    return offs, (y + shelf, max(wmax - gap, 1))


def plate_difference_key(frame: np.ndarray, plate: BackgroundPlate, params: KeyingParams = KeyingParams(),
                         region: np.ndarray | None = None, source: str = "frame") -> np.ndarray:
    """Foreground of a static camera's frame against its plate (:func:`unmix_key` where it changed).

    The frame and the plate are reduced by ``roi_scale``; blocks that differ by more than
    ``roi_diff`` in any channel (inside ``region``), grown by one block, are the
    candidates, and :func:`unmix_key` runs at full size on the bounding box of each group
    of them. Players cover a few per cent of a broadcast frame, so most of it is never
    looked at twice.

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
    boxes = [(x * s, y * s, min((x + w) * s, W), min((y + h) * s, H)) for x, y, w, h in st[1:, :4]]
    # one call of unmix_key on a mosaic of the candidate boxes (gaps of plate = frame)
    offs, (mh, mw) = _pack(boxes)
    fm = np.zeros((mh, mw, 3), np.uint8)
    pm = np.zeros((mh, mw, 3), np.uint8)
    for (x0, y0, x1, y1), (ox, oy) in zip(boxes, offs):
        fm[oy:oy + y1 - y0, ox:ox + x1 - x0] = frame[y0:y1, x0:x1]
        pm[oy:oy + y1 - y0, ox:ox + x1 - x0] = plate.image[y0:y1, x0:x1]
    mm = unmix_key(fm, pm, params)
    for (x0, y0, x1, y1), (ox, oy) in zip(boxes, offs):
        out[y0:y1, x0:x1] |= mm[oy:oy + y1 - y0, ox:ox + x1 - x0]
    if region is not None:
        out &= reg
    return out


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
        Colours to compare, e.g. two (H, W, 3) images or (N, 3) samples.
    params : KeyingParams

    Returns
    -------
    ndarray of bool, shape (...)
    """
    c = np.asarray(frame, np.float32)
    p = np.asarray(plate, np.float32)
    if c.shape != p.shape or c.shape[-1:] != (3,):
        raise DataError("difference_key", f"frame {c.shape} and plate {p.shape} must be the same shape (..., 3)")
    c0, c1, c2 = c[..., 0], c[..., 1], c[..., 2]
    p0, p1, p2 = p[..., 0], p[..., 1], p[..., 2]
    pp = p0 * p0 + p1 * p1 + p2 * p2 + np.float32(1.0)
    cc = c0 * c0 + c1 * c1 + c2 * c2
    cp = c0 * p0 + c1 * p1 + c2 * p2
    a = cp / pp
    res2 = np.maximum(cc - cp * a, 0.0)                   # |c - a p|^2 = c.c - (c.p)^2 / p.p
    nc, npl = np.sqrt(cc), np.sqrt(pp)
    return ((res2 > params.diff_chroma ** 2)
            | ((a < params.diff_shadow_ratio) & (npl - nc > params.diff_luma))
            | ((a > params.diff_bright_ratio) & (nc - npl > params.diff_luma)))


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

    def ensure(self, model: "PitchColourModel", tolerance: float) -> None:
        """Compute ``bounds`` if they are missing."""
        if self.bounds is None:
            self.bounds = [plate_bounds(f, model, tolerance) for f in self.frames]


def plate_bounds(frame: np.ndarray, model: "PitchColourModel", tolerance: float = 8.0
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


def local_range(frame: np.ndarray, radius: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel minimum and maximum over a (2 radius + 1)^2 square; two (H, W, 3) uint8."""
    import cv2

    k = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
    return cv2.erode(frame, k), cv2.dilate(frame, k)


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
    agree = ~difference_key(np.broadcast_to(cur, samples.shape), samples, params)
    if lo is not None:              # bounds from plate_bounds: the tolerance is in them
        agree |= ((cur >= lo) & (cur <= hi)).all(axis=-1)
    return agree & valid


def _warped_stage1(frame: np.ndarray, plate: "WarpedPlate", params: KeyingParams, n: int = 2, rgba=None):
    """Whole-image test against the ``n`` nearest plate frames (OpenCV).

    Their local ranges and colour codes are warped onto this frame. A pixel within both
    ranges (plus ``range_tolerance``) over a plate that is not grass in both is *settled*:
    static background that is not grass (boards, stands, lines), or a player who stood
    still. Returns (settled bool (H, W), paint count uint8 (H, W): in how many of the n
    frames the plate is paint there, n).
    """
    import cv2

    if plate.bounds is None:
        raise ValueError("WarpedPlate.ensure(model, tolerance) first")
    Hh, Ww = frame.shape[:2]
    n = min(n, len(plate))
    rgba = cv2.cvtColor(frame, cv2.COLOR_RGB2RGBA) if rgba is None else rgba
    ok = np.full((Hh, Ww), 255, np.uint8)
    paint = np.zeros((Hh, Ww), np.uint8)
    flags = cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP
    for k in range(n):
        Hm = np.asarray(plate.homographies[k], np.float64)
        lo_k, hi_k = plate.bounds[k]
        # outside the plate frame an empty range: never settled
        lo_w = cv2.warpPerspective(lo_k, Hm, (Ww, Hh), flags=flags, borderMode=cv2.BORDER_CONSTANT,
                                   borderValue=(255, 255, 255, 0))
        hi_w = cv2.warpPerspective(hi_k, Hm, (Ww, Hh), flags=flags, borderMode=cv2.BORDER_CONSTANT,
                                   borderValue=(0, 0, 0, 0))
        cv2.bitwise_and(ok, cv2.inRange(rgba, lo_w, hi_w), dst=ok)
        cv2.add(paint, cv2.extractChannel(lo_w, 3), dst=paint)
    return ok > 0, paint, n


def _warped_stage2(frame, xs, ys, plate: "WarpedPlate", model: "PitchColourModel", params: KeyingParams):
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
                max_hole_px: int = 10) -> np.ndarray:
    """Morphological clean-up of a matte.

    Opening (radius ``open_px``) removes specks and one-pixel slivers, closing (radius
    ``close_px``) bridges small gaps; then connected components (8-connected) smaller than
    ``min_area_px`` are removed and holes (background components not touching the image
    border) up to ``max_hole_px`` are filled.

    Parameters
    ----------
    mask : ndarray of bool, shape (H, W)
    open_px, close_px : int
        Radii of elliptical structuring elements, pixels (0: skip).
    min_area_px, max_hole_px : int
        Areas, pixels.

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
        _clean_crop(m, min_area_px, max_hole_px)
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
        _clean_crop(part, min_area_px, max_hole_px)
        sub[sel] = part[sel]
    return m.astype(bool)


def _clean_crop(sub: np.ndarray, min_area_px: int, max_hole_px: int) -> None:
    """Remove small components and fill small holes of a uint8 crop, in place."""
    import cv2

    if min_area_px > 1:
        n, lab, st, _ = cv2.connectedComponentsWithStats(sub, connectivity=8)
        small = st[:, cv2.CC_STAT_AREA] < min_area_px
        small[0] = False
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


# ---------------------------------------------------------------------------------------
# One frame


def key_frame(frame: np.ndarray, model: PitchColourModel, region: np.ndarray | None = None,
              plate: BackgroundPlate | WarpedPlate | None = None, markings: np.ndarray | None = None,
              params: KeyingParams = KeyingParams(), source: str = "frame", details: bool = False):
    """Key one frame: chroma key, difference key against the plate, combination, clean-up.

    A static camera's plate (:class:`BackgroundPlate`): :func:`plate_difference_key`
    (every pixel that differs from the plate beyond a shadow's change, its boundary by
    unmixing), then :func:`clean_matte`. Otherwise the rules (see the module docstring),
    per pixel of the ground region that is not grass:

    - over a plate that is grass: foreground if it differs from the plate (a static
      plate, which is exact) or always (a warped plate, whose samples may hold a slow
      player);
    - over a plate that is not grass: foreground if it differs from the plate;
    - paint-coloured over a plate that shows paint is line (background), except, when the
      projected ``markings`` agree with the frame (:func:`marking_agreement` at least
      ``marking_trust``), off the markings inside the area the grass encloses;
    - a plate that is neither grass nor paint (or paint off trusted markings) inside the
      area the grass encloses is a player who stood still while the plate was taken: the
      colour decides, and his white parts within ``stood_reach`` are taken back;
    - without a plate (or where the warped plate has no sample): foreground inside the
      area the grass encloses (``chroma_area_px``), minus paint on trusted markings.

    Pixels keyed by the difference alone, and paint-coloured pixels where the warped
    plate showed paint, must survive an opening of radius ``diff_open_px`` of the whole
    foreground; then :func:`clean_matte`.

    Parameters
    ----------
    frame : ndarray of uint8, shape (H, W, 3)
        RGB.
    model : PitchColourModel
    region : ndarray of bool, shape (H, W), optional
        Ground region (:func:`ground_region`); default the whole image.
    plate : BackgroundPlate or WarpedPlate, optional
        A static camera's plate, or an operator camera's warped frames (nearest first).
    markings : ndarray of bool, shape (H, W), optional
        :func:`marking_mask` of the given calibration.
    params : KeyingParams
        ``open_px=None`` (automatic) means no opening here: :func:`key_session` resolves
        it per camera.
    source : str
        Named in errors.
    details : bool
        Also return the intermediate masks.

    Returns
    -------
    matte : ndarray of bool, shape (H, W)
    parts : dict, only with ``details``
        ``not_grass``, ``settled`` (agreeing with the plate at first sight),
        ``candidates`` (tested pixel by pixel), ``raw`` (before clean-up), all (H, W)
        bool; ``trusted`` (bool): whether the markings were used.

    Raises
    ------
    DataError
        A frame that is not (H, W, 3) uint8 or is all black, or a plate / region /
        markings of another size.

    Examples
    --------
    >>> import numpy as np
    >>> frame = np.empty((100, 120, 3), np.uint8); frame[:] = (70, 130, 55)
    >>> frame[30:70, 50:60] = (200, 30, 40)
    >>> model = fit_pitch_colour_model(frame)
    >>> int(key_frame(frame, model).sum())
    400
    """
    import cv2

    frame = check_frame(frame, source)
    shape = frame.shape[:2]
    Ww = shape[1]
    if isinstance(plate, BackgroundPlate):
        reg = _check_mask(region, shape, source, "region") if region is not None else None
        raw = plate_difference_key(frame, plate, params, reg, source)
        matte = clean_matte(raw, params.opening_for(None), params.close_px, params.area_floor(shape),
                            params.hole_ceiling(shape))
        if details:
            return matte, {"raw": raw, "trusted": False}
        return matte
    code = model.classify(frame)
    not_grass = code != GRASS
    if region is not None:
        not_grass &= _check_mask(region, shape, source, "region")
    cur_paint = code == PAINT
    # the area the grass encloses (lines bridged): players, lines, shadows; no boards
    inside = grass_area(code == GRASS, params.grass_area_px * Ww / 1920.0)
    mk = _check_mask(markings, shape, source, "markings") if markings is not None else None
    trusted = False
    if mk is not None:
        on_pitch = cur_paint & inside & not_grass
        n_paint = int(np.count_nonzero(on_pitch))
        trusted = n_paint > 0 and np.count_nonzero(on_pitch & mk) / n_paint >= params.marking_trust
    off_marks = np.zeros(shape, bool)
    if trusted:
        # clearly off the markings: the calibration is worse towards the image edges
        r = max(1, int(round(params.off_marks * Ww)))
        off_marks = cv2.dilate(mk.view(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8)) == 0

    solid = np.zeros(shape, bool)         # foreground as it is
    fragile = np.zeros(shape, bool)       # foreground if it survives the opening
    stood_seed = np.zeros(shape, bool)
    white = np.zeros(shape, bool)
    settled = np.zeros(shape, bool)
    cand_mask = np.zeros(shape, bool)
    no_plate_px = None

    warped = isinstance(plate, WarpedPlate) and len(plate) > 0
    if isinstance(plate, BackgroundPlate) or warped:
        if isinstance(plate, BackgroundPlate):
            if plate.image.shape != frame.shape:
                raise DataError(source, f"plate is {plate.image.shape[1]}x{plate.image.shape[0]}, frame "
                                        f"{frame.shape[1]}x{frame.shape[0]}")
            tol = int(round(params.range_tolerance))
            settled = cv2.inRange(frame, cv2.subtract(plate.low, (tol, tol, tol, 0)),
                                  cv2.add(plate.high, (tol, tol, tol, 0))) > 0
            z_nb = plate.grass_fraction < params.plate_grass_fraction
            z_pp = plate.paint_mask(model, params.plate_paint_fraction)
        else:
            plate.ensure(model, params.range_tolerance)
            settled, paint_count, n1 = _warped_stage1(frame, plate, params)
            z_nb = True
            z_pp = paint_count >= params.plate_paint_fraction * n1
        # settled pixels agree with the plate: background, unless (inside the grass) the
        # plate holds a player who stood still
        zone = not_grass & settled & inside
        z_line = zone & cur_paint & z_pp & ~off_marks
        z_stood = zone & z_nb & (~z_pp | off_marks)
        stood_seed |= z_stood
        white |= z_line & z_nb
        solid |= z_stood
        # the rest is tested pixel by pixel
        cand_mask = not_grass & ~settled
        ys, xs = np.nonzero(cand_mask)
        cp = cur_paint[ys, xs]
        ins = inside[ys, xs]
        off = off_marks[ys, xs]
        if isinstance(plate, BackgroundPlate):
            pg = plate.grass_fraction[ys, xs] >= params.plate_grass_fraction
            pp = z_pp[ys, xs]
            differs = difference_key(frame[ys, xs], plate.image[ys, xs], params)
            no_plate = np.zeros(len(ys), bool)
            fr_paint = np.zeros(len(ys), bool)
        else:
            pg, pp, matched, no_plate, pfrac, n_match = _warped_stage2(frame, xs, ys, plate, model, params)
            differs = ~matched
            # thin far lines and board edges alias and flicker: paint here in some plate
            # frames, or matching some of them, and grass in the others
            fr_paint = (cp & (pfrac > 0)) | (n_match > 0)
        nb = ~pg & ~no_plate
        # over grass: a static plate is exact, so the pixel must also differ from it; the
        # samples of a warped plate may hold a slow player, so colour alone decides
        by_chroma = pg & differs if isinstance(plate, BackgroundPlate) else pg.copy()
        by_diff = nb & differs
        line = cp & pp & ~(ins & off)
        stood = nb & ins & (~pp | off)
        by_chroma |= stood
        by_diff &= ~stood
        by_chroma &= ~line
        by_diff &= ~line
        wh = line & nb & ins
        stood_seed[ys[stood], xs[stood]] = True
        white[ys[wh], xs[wh]] = True
        f = by_diff | (by_chroma & fr_paint)
        sc = by_chroma & ~f
        solid[ys[sc], xs[sc]] = True
        fragile[ys[f], xs[f]] = True
        if no_plate.any():
            no_plate_px = (ys[no_plate], xs[no_plate])
    else:
        no_plate_px = np.nonzero(not_grass)
    if no_plate_px is not None and len(no_plate_px[0]):
        # no plate: what the grass encloses (boards and stands are not grass either),
        # minus paint on trusted markings
        enclosed = grass_area(code == GRASS, params.chroma_area_px * Ww / 1920.0)
        py, px = no_plate_px
        keep = enclosed[py, px]
        if trusted:
            keep &= ~(mk[py, px] & cur_paint[py, px])
        solid[py[keep], px[keep]] = True
    # a standing player's white parts look like line paint to the plate
    reach = int(round(params.stood_reach * Ww))
    if reach > 0 and stood_seed.any() and white.any():
        back = _reach_mask(stood_seed, white, reach)
        solid |= back
    if fragile.any() and params.diff_open_px > 0:
        both = (solid | fragile).view(np.uint8)
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * params.diff_open_px + 1,) * 2)
        fragile &= cv2.morphologyEx(both, cv2.MORPH_OPEN, k).view(bool)
    raw = solid | fragile
    matte = clean_matte(raw, params.opening_for(None), params.close_px, params.area_floor(shape),
                        params.hole_ceiling(shape))
    if details:
        return matte, {"not_grass": not_grass, "settled": settled & not_grass, "candidates": cand_mask,
                       "raw": raw, "trusted": bool(trusted)}
    return matte


# ---------------------------------------------------------------------------------------
# A session


def _static_camera(seq):
    """One camera for a static camera's whole sequence: the per-frame median of its parameters.

    The given calibration of a static camera may be wrong in a window of frames (wrong
    framing); the median over frames is the calibration of the majority.
    """
    from scipy.spatial.transform import Rotation

    from workbench.capture.camera import Camera

    K = np.median(seq.K, axis=0)
    dist = np.median(seq.dist, axis=0)
    C = np.median(seq.centres, axis=0)
    R = Rotation.from_matrix(seq.R).mean().as_matrix() if len(seq.R) > 1 else seq.R[0]
    # a robust mean: drop frames far from the mean rotation, average again
    if len(seq.R) > 2:
        ang = np.linalg.norm((Rotation.from_matrix(seq.R) * Rotation.from_matrix(R).inv()).as_rotvec(), axis=1)
        good = ang <= np.median(ang) * 3 + 1e-6
        R = Rotation.from_matrix(seq.R[good]).mean().as_matrix()
    return Camera(K, dist, R, -R @ C, tuple(seq.size), seq.name)


def _calibration_candidates(seq, max_candidates: int = 4, tol_deg: float = 0.05):
    """Distinct calibrations of a static camera's sequence: its median camera, then one per cluster of rotations."""
    from scipy.spatial.transform import Rotation

    out = [_static_camera(seq)]
    rots = Rotation.from_matrix(seq.R)
    reps: list[int] = []
    for t in range(len(seq.R)):
        if all(np.degrees((rots[t] * rots[r].inv()).magnitude()) > tol_deg for r in reps):
            reps.append(t)
        if len(reps) >= max_candidates:
            break
    out += [seq.at(t) for t in reps]
    return out


def _frames_in_order(session, c: int, wanted: Iterable[int]) -> Iterator[tuple[int, np.ndarray]]:
    """Read the wanted frames of one camera in increasing order, decoding forward (no seeks)."""
    wanted = sorted(set(int(t) for t in wanted))
    if not wanted:
        return
    last = wanted[-1]
    want = set(wanted)
    # MJPEG: decoding a frame costs ~13 ms at 1080p, a seek ~85 ms; read through gaps under 6
    t = wanted[0]
    while t <= last:
        if t in want:
            yield t, session.frame(t, c)
            t += 1
            continue
        nxt = min(x for x in wanted if x > t)
        if nxt - t < 6:
            session.frame(t, c)
            t += 1
        else:
            t = nxt


def iter_keyed(session, cameras=None, frames=None, params: KeyingParams = KeyingParams(), plate: str = "auto",
               progress: bool = False, timings: dict | None = None) -> Iterator[tuple[int, int, np.ndarray]]:
    """Key a session's footage, one camera after another; yields ``(t, c, matte)``.

    Static cameras: a colour model and a plate from ``plate_frames`` frames spread over
    the sequence; of the distinct calibrations the session gives the camera (a
    wrong-framing window makes two), the one whose projected markings fit the plate
    (:func:`marking_agreement`) gives the ground region and the markings; then every
    frame is keyed against the plate. Operator cameras: per frame, the region and
    markings from that frame's given calibration, a colour model from the first frame,
    and a warped plate from the "hub" frames (every ``plate_stride_s``) within
    ``plate_window_s``, registered to the keyed frame by ECC (frame -> nearest hub ->
    hub; hub links initialised by chains of shorter ones). Frames are decoded forward
    only (a seek in Motion-JPEG costs about six decodes), so an operator camera holds the
    frames of one ``plate_window_s`` plus ``2 plate_window_s / plate_stride_s`` hub frames
    in memory (about 36 frames, 220 MB, at 25 Hz and 1920 x 1080).

    Parameters
    ----------
    session : workbench.session.model.Session
        With RGB footage (``Session.frame``).
    cameras : sequence of int or str, optional
        Default all.
    frames : sequence of int, optional
        Default all.
    params : KeyingParams
    plate : {"auto", "median", "none"}
        ``"auto"``: plates for every camera (a static camera's given plate,
        ``plate_<camera>``, when the session has one, else the temporal median; operator
        warped); ``"median"``: the same, but a static camera's given plate is ignored (the
        temporal median always); ``"none"``: chroma key and projected markings only.
    progress : bool
        A progress bar over frames.
    timings : dict, optional
        Filled with seconds spent: ``read_s`` (decoding), ``model_s`` (colour models and
        their tables), ``plate_s`` (static plates; operator plate bounds), ``register_s``
        (ECC), ``geometry_s`` (regions, markings, calibration choice), ``key_s``
        (:func:`key_frame`), with ``key_frame_s`` the list of per-frame times,
        ``frames`` keyed and ``calibration_agreement`` per static camera.

    Yields
    ------
    t : int
    c : int
        Camera index.
    matte : ndarray of bool, shape (H, W)
    """
    from tqdm import tqdm

    if plate not in ("auto", "median", "none"):
        raise ValueError(f"plate must be 'auto', 'median' or 'none', got {plate!r}")
    T = session.n_frames
    cams = [session.camera_index(c) for c in (cameras if cameras is not None else range(session.n_cameras))]
    sel = sorted(set(int(t) for t in (frames if frames is not None else range(T))))
    for t in sel:
        if not 0 <= t < T:
            raise IndexError(f"frame {t} outside 0..{T - 1}")
    tm = timings if timings is not None else {}
    for k in ("model_s", "plate_s", "register_s", "geometry_s", "key_s", "read_s"):
        tm.setdefault(k, 0.0)
    tm.setdefault("frames", 0)
    bar = tqdm(total=len(sel) * len(cams), desc="key", unit="frame", disable=not progress)
    try:
        for c in cams:
            seq = session.cameras[c]
            if seq.kind == "static":
                gen = _key_static(session, c, sel, params, plate, tm)
            else:
                gen = _key_operator(session, c, sel, params, plate, tm)
            for t, m in gen:
                bar.update(1)
                tm["frames"] += 1
                yield t, c, m
    finally:
        bar.close()


def _region_for(cam, params: KeyingParams):
    return ground_region(cam, height_m=params.region_height_m, margin_px=params.region_margin * cam.size[0])


def _given_plate(session, c: int) -> np.ndarray | None:
    """The session's given plate of camera c (``plate_<camera>``, from ``workbench import``),
    RGB (H, W, 3) uint8, or None (:func:`workbench.session.recording.session_plate`)."""
    from workbench.session.recording import session_plate

    return session_plate(session, c)


def _key_static(session, c, sel, params, plate_mode, tm):
    T = session.n_frames
    name = session.camera_names[c]
    cam = _static_camera(session.cameras[c])
    ph = player_height_px(cam)
    params = dataclasses.replace(params, open_px=params.opening_for(ph))
    t0 = time.perf_counter()
    region = _region_for(cam, params)
    tm["geometry_s"] += time.perf_counter() - t0
    t0 = time.perf_counter()
    given = _given_plate(session, c) if plate_mode == "auto" else None
    if given is not None:
        check_frame(given, f"{session.name} plate_{name}", size=cam.size)
        imgs, ids = [], []
    else:
        n = min(params.plate_frames, T)
        ids = sorted(set(np.linspace(0, T - 1, n).round().astype(int).tolist()))
        imgs = [f for _, f in _frames_in_order(session, c, ids)]
    tm["read_s"] += time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = given if given is not None else (temporal_median(imgs) if plate_mode != "none" else imgs[len(imgs) // 2])
    tm["plate_s"] += time.perf_counter() - t0
    t0 = time.perf_counter()
    # the colour model from the plate (no players in it), in the ground region
    model = fit_pitch_colour_model(ref, region=region, params=params, source=f"{session.name} {name}")
    tm["model_s"] += time.perf_counter() - t0
    t0 = time.perf_counter()
    # the given calibration of a static camera may hold two (a wrong-framing window):
    # take the one whose markings fit the footage
    best = None
    for cand in _calibration_candidates(session.cameras[c]):
        mk = marking_mask(cand, tolerance_px=params.line_tolerance_px)
        a = marking_agreement(ref, model, mk)
        a = -1.0 if not np.isfinite(a) else a
        if best is None or a > best[0]:
            best = (a, cand, mk)
    if best is not None and best[1] is not cam:
        cam = best[1]
        region = _region_for(cam, params)
    markings = best[2] if best is not None else marking_mask(cam, tolerance_px=params.line_tolerance_px)
    agree = best[0] if best is not None else float("nan")
    tm.setdefault("calibration_agreement", {})[name] = round(agree, 3) if best is not None else None
    tm["geometry_s"] += time.perf_counter() - t0
    bp = None
    t0 = time.perf_counter()
    if plate_mode != "none":
        # a given plate is the empty scene: nothing to paint over (a small object on the
        # pitch would otherwise be painted over and key in every frame)
        area = params.stood_area * ph * ph if np.isfinite(ph) and given is None else 0.0
        # white kits standing still look like paint: off markings that fit, they are players
        trusted = agree >= params.marking_trust
        bp = background_plate([], model, ids, source=f"{session.name} {name} plate", repair_area_px=area,
                              image=ref, markings=markings if trusted else None,
                              off_px=params.off_marks * cam.size[0])
        tm.setdefault("stood_px", {})[name] = int(bp.stood.sum()) if bp.stood is not None else 0
    tm["plate_s"] += time.perf_counter() - t0
    del imgs
    for t, f in _frames_in_order(session, c, sel):
        t0 = time.perf_counter()
        m = key_frame(f, model, region, plate=bp, markings=markings, params=params, source=f"{name} frame {t}")
        tm["key_s"] += time.perf_counter() - t0
        tm.setdefault("key_frame_s", []).append(time.perf_counter() - t0)
        yield t, m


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


def _key_operator(session, c, sel, params, plate_mode, tm):
    T = session.n_frames
    name = session.camera_names[c]
    seq = session.cameras[c]
    rate = float(session.rate_hz)
    stride = max(1, int(round(params.plate_stride_s * rate)))
    W_ = max(stride, int(round(params.plate_window_s * rate)))
    gap = max(1, int(round(params.plate_min_gap_s * rate)))
    use_plate = plate_mode != "none"
    hubs_all = list(range(0, T, stride))

    def hubs_for(t):
        """Plate frames of frame t, nearest first."""
        return sorted((h for h in hubs_all if gap <= abs(h - t) <= W_), key=lambda h: (abs(h - t), h))

    def nearest_hub(t):
        return min(hubs_all, key=lambda h: (abs(h - t), h))

    need_hubs = sorted({h for t in sel for h in hubs_for(t)}) if use_plate else []
    # the nearest hub of a keyed frame is its registration anchor, even when too close to sample
    anchors = sorted({nearest_hub(t) for t in sel}) if use_plate else []
    wanted = sorted(set(sel) | set(need_hubs) | set(anchors))
    sel_set = set(sel)
    hub_full: dict[int, np.ndarray] = {}
    hub_range: dict[int, tuple] = {}
    small: dict[int, np.ndarray] = {}
    pending: dict[int, np.ndarray] = {}
    links: dict[tuple, tuple] = {}      # (a, b) -> (H a->b, ecc)
    model = None
    scale = params.register_scale

    def hub_link(a, b):
        """H hub a -> hub b (direct ECC, initialised by the chain of neighbouring links)."""
        if (a, b) in links:
            return links[(a, b)]
        if a == b:
            return np.eye(3), 1.0
        step = stride if b > a else -stride
        if abs(b - a) <= stride:
            Hm, cc = _register_pair(small[a], small[b], _calib_homography(seq, a, b), scale, params.register_eps)
        else:
            Hp, ccp = hub_link(a, b - step)
            Hs, ccs = hub_link(b - step, b)
            init = Hs @ Hp
            Hm, cc = register_homography(small[a], small[b], init=init, scale=scale, pre_scaled=True,
                                         eps=params.register_eps)
            if cc < min(ccp, ccs) - 0.05:
                Hm, cc = init / init[2, 2], min(ccp, ccs)
        links[(a, b)] = (Hm, cc)
        return Hm, cc

    def key_one(t):
        nonlocal model
        f = pending.pop(t)
        cam = seq.at(t)
        t0 = time.perf_counter()
        region = _region_for(cam, params)
        markings = marking_mask(cam, tolerance_px=params.line_tolerance_px)
        tm["geometry_s"] += time.perf_counter() - t0
        if model is None:
            t0 = time.perf_counter()
            model = fit_pitch_colour_model(f, region=region, params=params, source=f"{session.name} {name}")
            tm["model_s"] += time.perf_counter() - t0
        wp = None
        hs = hubs_for(t) if use_plate else []
        if hs:
            t0 = time.perf_counter()
            h0 = nearest_hub(t)
            H_t, cc_t = (np.eye(3), 1.0) if h0 == t else _register_pair(small[t], small[h0],
                                                                         _calib_homography(seq, t, h0), scale,
                                                                         params.register_eps)
            frames_, homs = [], []
            if cc_t >= params.min_ecc:
                for h in hs:
                    Hh, cch = hub_link(h0, h)
                    if cch >= params.min_ecc:
                        frames_.append(h)
                        homs.append(Hh @ H_t)
            tm["register_s"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            if params.operator_key == "rules":
                for h in frames_:
                    if h not in hub_range:
                        hub_range[h] = plate_bounds(hub_full[h], model, params.range_tolerance)
                wp = WarpedPlate([hub_full[h] for h in frames_], homs, list(frames_),
                                 [hub_range[h] for h in frames_])
            else:
                wp = WarpedPlate([hub_full[h] for h in frames_], homs, list(frames_))
            tm["plate_s"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        ph = player_height_px(cam)
        p_t = dataclasses.replace(params, open_px=params.opening_for(ph))
        if params.operator_key == "unmix" and wp is not None and len(wp):
            bp = warped_background(f, wp, model, region, markings, p_t, ph, source=f"{name} frame {t}")
            tm["plate_s"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            m = key_frame(f, model, region, plate=bp, params=p_t, source=f"{name} frame {t}")
        else:
            m = key_frame(f, model, region, plate=wp, markings=markings, params=p_t, source=f"{name} frame {t}")
        tm["key_s"] += time.perf_counter() - t0
        tm.setdefault("key_frame_s", []).append(time.perf_counter() - t0)
        return m

    t_read = time.perf_counter()
    for k, f in _frames_in_order(session, c, wanted):
        small[k] = _grey_small(f, scale)
        if k in sel_set:
            pending[k] = f
        if use_plate and k in need_hubs:
            hub_full[k] = f
        tm["read_s"] += time.perf_counter() - t_read
        # key every pending frame whose plate frames have all been read
        for t in sorted(pending):
            if not use_plate or max(hubs_for(t), default=-1) <= k:
                yield t, key_one(t)
            else:
                break
        # forget what no pending or future frame needs
        lo = min(list(pending) + [x for x in sel if x > k], default=T) - W_ - stride
        for d in (hub_full, small, hub_range):
            for key in [x for x in d if x < lo]:
                del d[key]
        for key in [x for x in links if x[0] < lo or x[1] < lo]:
            del links[key]
        t_read = time.perf_counter()
    for t in sorted(pending):
        yield t, key_one(t)


def key_session(session, cameras=None, frames=None, params: KeyingParams = KeyingParams(), plate: str = "auto",
                progress: bool = False, store: str | None = None, timings: dict | None = None):
    """Key a session: mattes from its RGB footage (:func:`iter_keyed`).

    Parameters
    ----------
    session : workbench.session.model.Session
    cameras : sequence of int or str, optional
        Default all.
    frames : sequence of int, optional
        Default all (in increasing order in the result).
    params : KeyingParams
    plate : {"auto", "median", "none"}
    progress : bool
    store : str, optional
        Write the mattes (all frames and cameras required) as a session array of this
        name, e.g. ``"mattes_keyed"``, record the ``keying`` stage, and return the stored
        array instead of holding the stack in memory. The pipeline can then run on it, or on
        ``"mattes"`` (the degraded truth).
    timings : dict, optional
        See :func:`iter_keyed`.

    Returns
    -------
    ndarray of bool, shape (T', C', H, W)
        Frames and cameras in the order asked (frames sorted), or the stored array.
    """
    T = session.n_frames
    cams = [session.camera_index(c) for c in (cameras if cameras is not None else range(session.n_cameras))]
    sel = sorted(set(int(t) for t in (frames if frames is not None else range(T))))
    size = session.image_size
    if size is None:
        raise DataError(session.path, "cameras have different image sizes; key them one at a time")
    W, H = size
    ti = {t: i for i, t in enumerate(sel)}
    ci = {c: j for j, c in enumerate(cams)}
    gen = iter_keyed(session, cams, sel, params=params, plate=plate, progress=progress, timings=timings)
    if store is None:
        out = np.zeros((len(sel), len(cams), H, W), bool)
        for t, c, m in gen:
            out[ti[t], ci[c]] = m
        return out
    if len(sel) != T or len(cams) != session.n_cameras or cams != list(range(session.n_cameras)):
        raise ValueError("store= needs every frame and every camera, in order")
    with session.writer(store, (T, session.n_cameras, H, W), bool, layout="image",
                        attrs={"stage": "keying", "plate": plate}) as w:
        for t, c, m in gen:
            w[t, c] = m
    inputs = [n for n in session.product_names if n.startswith("video_")]
    # the pipeline's keying stage (workbench.capture.keying_stage) records the same name and parameters
    session.record_stage("keying", {"params": params.as_dict(), "plate": plate}, inputs=inputs, outputs=[store])
    return session.array(store)


# ---------------------------------------------------------------------------------------
# Evaluation


def matte_iou(pred: np.ndarray, truth: np.ndarray, ignore: np.ndarray | None = None) -> float:
    """Intersection over union of two mattes (any matching shapes); 1.0 when both are empty.

    Parameters
    ----------
    pred, truth : ndarray of bool, shape (..., H, W)
    ignore : ndarray of bool, optional
        Pixels left out of both.

    Returns
    -------
    float
    """
    p, g = np.asarray(pred, bool), np.asarray(truth, bool)
    if p.shape != g.shape:
        raise DataError("matte_iou", f"prediction {p.shape} and truth {g.shape} differ in shape")
    if ignore is not None:
        keep = ~np.broadcast_to(np.asarray(ignore, bool), p.shape)
        p, g = p & keep, g & keep
    union = np.count_nonzero(p | g)
    return 1.0 if union == 0 else np.count_nonzero(p & g) / union


def _boundary(m: np.ndarray) -> np.ndarray:
    """Inner boundary: foreground pixels with a 4-neighbour in the background (or the image edge)."""
    import cv2

    m8 = m.astype(np.uint8)
    er = cv2.erode(m8, cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3)), borderType=cv2.BORDER_CONSTANT,
                   borderValue=0)
    return (m8 > 0) & (er == 0)


def _boundary_distances(pred: np.ndarray, truth: np.ndarray, ignore=None):
    """Distances (px) from each boundary pixel of one matte to the other's boundary, both ways."""
    import cv2

    bp, bt = _boundary(pred), _boundary(truth)
    if ignore is not None:
        bp &= ~ignore
        bt &= ~ignore
    if not bp.any() or not bt.any():
        return None, None, int(bp.sum()), int(bt.sum())
    dt_t = cv2.distanceTransform((~bt).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    dt_p = cv2.distanceTransform((~bp).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return dt_t[bp], dt_p[bt], int(bp.sum()), int(bt.sum())


def boundary_error_px(pred: np.ndarray, truth: np.ndarray, ignore: np.ndarray | None = None) -> float:
    """Mean symmetric distance between the boundaries of two mattes, pixels.

    The boundary of a matte is its foreground pixels with a background 4-neighbour; each
    boundary pixel of either matte contributes its distance to the nearest boundary pixel
    of the other (``cv2.distanceTransform``, exact Euclidean), and the result is the mean
    over both sets. A clutter blob far from any player adds its distance, so this also
    measures clutter; :func:`evaluate_keying` reports the median as well.

    Parameters
    ----------
    pred, truth : ndarray of bool, shape (H, W)
    ignore : ndarray of bool, shape (H, W), optional
        Boundary pixels here are left out.

    Returns
    -------
    float
        Pixels; 0.0 when both mattes are empty, ``inf`` when only one is.
    """
    p, g = np.asarray(pred, bool), np.asarray(truth, bool)
    if p.shape != g.shape or p.ndim != 2:
        raise DataError("boundary_error_px", f"prediction {p.shape} and truth {g.shape} must be the same (H, W)")
    a, b, na, nb = _boundary_distances(p, g, ignore)
    if a is None:
        return 0.0 if na == 0 and nb == 0 else float("inf")
    return float((a.sum() + b.sum()) / (len(a) + len(b)))


def steward_mask(session, t: int, c: int, radius_m: float = 0.7, height_m: float = 2.2, pad_px: int = 3
                 ) -> np.ndarray | None:
    """Pixels that may show a pitch-side steward (synthetic sessions), or None if there are none.

    Stewards (``meta["phantoms"]`` of kind ``steward``) are real people in the footage,
    so they key as foreground, but they are not in the truth mattes. The mask is the
    bounding box of a cylinder of ``radius_m`` x ``height_m`` at each steward's position
    (interpolated between its start and end), seen by the true camera, padded.
    """
    phs = [p for p in session.meta.get("phantoms", []) if p.get("kind") == "steward"]
    if not phs:
        return None
    cams = session.cameras_true or session.cameras
    cam = cams[c].at(t)
    W, H = cam.size
    out = np.zeros((H, W), bool)
    T = max(session.n_frames - 1, 1)
    th = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    ring = np.stack([np.cos(th), np.sin(th)], axis=1) * radius_m
    for p in phs:
        a, b = np.asarray(p["start"], float), np.asarray(p["end"], float)
        pos = a + (b - a) * (t / T)
        X = np.concatenate([np.c_[pos[:2] + ring, np.zeros(len(ring))], np.c_[pos[:2] + ring, np.full(len(ring), height_m)]])
        uv, z = cam.project(X)
        if (z <= 0).any():
            continue
        x0, y0 = np.floor(uv.min(axis=0)).astype(int) - pad_px
        x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + pad_px
        if x1 < 0 or y1 < 0 or x0 >= W or y0 >= H:
            continue
        out[max(y0, 0):min(y1 + 1, H), max(x0, 0):min(x1 + 1, W)] = True
    return out


class _Acc:
    """Pooled counts of one camera (or a group) over frames."""

    BINS = np.arange(0, 2001) * 0.25  # distance histogram, 0.25 px bins up to 500 px

    def __init__(self):
        self.tp = self.fp = self.fn = 0
        self.dsum = 0.0
        self.dn = 0
        self.hist = np.zeros(len(self.BINS), np.int64)
        self.frames = 0
        self.empty_side = 0

    def add(self, p, g, ignore=None):
        if ignore is not None:
            p, g = p & ~ignore, g & ~ignore
        self.tp += int(np.count_nonzero(p & g))
        self.fp += int(np.count_nonzero(p & ~g))
        self.fn += int(np.count_nonzero(~p & g))
        a, b, na, nb = _boundary_distances(p, g, ignore)
        self.frames += 1
        if a is None:
            self.empty_side += int((na == 0) != (nb == 0))
            return
        d = np.concatenate([a, b])
        self.dsum += float(d.sum())
        self.dn += len(d)
        self.hist += np.bincount(np.minimum((d / 0.25).astype(np.int64), len(self.BINS) - 1),
                                 minlength=len(self.BINS))

    def merge(self, o: "_Acc"):
        for k in ("tp", "fp", "fn", "dsum", "dn", "frames", "empty_side"):
            setattr(self, k, getattr(self, k) + getattr(o, k))
        self.hist += o.hist

    def result(self) -> dict:
        if self.frames == 0:
            nan = float("nan")
            return {"iou": nan, "precision": nan, "recall": nan, "boundary_px": nan, "boundary_median_px": nan,
                    "frames": 0, "frames_one_side_empty": 0}
        union = self.tp + self.fp + self.fn
        med = float("nan")
        if self.dn:
            k = int(np.searchsorted(np.cumsum(self.hist), 0.5 * self.dn))
            med = float(self.BINS[min(k, len(self.BINS) - 1)] + 0.125)
        return {"iou": self.tp / union if union else 1.0,
                "precision": self.tp / (self.tp + self.fp) if self.tp + self.fp else 1.0,
                "recall": self.tp / (self.tp + self.fn) if self.tp + self.fn else 1.0,
                "boundary_px": self.dsum / self.dn if self.dn else float("nan"),
                "boundary_median_px": med,
                "frames": self.frames, "frames_one_side_empty": self.empty_side}


def unusable_frames(session, c: int, kinds=("motion_blur",)) -> set:
    """Frames of camera ``c`` inside the session's unusable windows of the given kinds (synthetic sessions).

    ``meta["unusable"]`` lists windows ``{"camera", "start", "stop", "kind"}``; a
    motion-blurred camera smears its footage (its exact matte is sharp), a wrong framing
    is a calibration error only.
    """
    out = set()
    for w in session.meta.get("unusable", []) or []:
        if int(w.get("camera", -1)) == c and w.get("kind") in kinds:
            out.update(range(int(w["start"]), int(w["stop"])))
    return out


def evaluate_keying(session, keyed, frames=None, cameras=None, stewards: bool = True,
                    skip_unusable: bool = True) -> dict:
    """Mattes against the exact truth: IoU, boundary error, precision, recall per camera.

    Parameters
    ----------
    session : workbench.session.model.Session
        A synthetic session (``mattes_true``).
    keyed : ndarray of bool, shape (T', C', H, W), or str
        Mattes aligned with ``frames`` x ``cameras`` (e.g. from :func:`key_session` with
        the same arguments), or the name of a session array (``"mattes"``: the degraded
        truth), read at those frames and cameras.
    frames : sequence of int, optional
        Default all.
    cameras : sequence of int or str, optional
        Default all.
    stewards : bool
        Also report every figure with the stewards' pixels left out (``no_stewards``):
        stewards are foreground in the footage and in the degraded mattes, not in the truth.
    skip_unusable : bool
        Leave out the frames of a camera's motion-blur windows (:func:`unusable_frames`:
        flagged unusable in the session; their footage is smeared, their truth sharp).
        The number left out is reported as ``frames_skipped``.

    Returns
    -------
    dict
        ``{"cameras": {name: {"kind", "iou", "precision", "recall", "boundary_px",
        "boundary_median_px", "frames", ..., "no_stewards": {...}}}, "summary": {"static":
        {...}, "operator": {...}, "all": {...}}}``; IoU, precision and recall pool the
        pixels over frames; ``boundary_px`` is the mean symmetric boundary distance over
        all boundary pixels of all frames (pixels), ``boundary_median_px`` its median.
    """
    T = session.n_frames
    cams = [session.camera_index(c) for c in (cameras if cameras is not None else range(session.n_cameras))]
    sel = sorted(set(int(t) for t in (frames if frames is not None else range(T))))
    if session.mattes_true is None:
        raise DataError(session.path, "no 'mattes_true' array: evaluation needs a synthetic session")
    if isinstance(keyed, str):
        arr = session.array(keyed)
        get = lambda i, t, j, c: np.asarray(arr[t, c]).astype(bool)  # noqa: E731
    else:
        keyed = np.asarray(keyed)
        if keyed.shape[:2] != (len(sel), len(cams)):
            raise DataError("evaluate_keying", f"keyed mattes have shape {keyed.shape}, expected "
                                               f"({len(sel)}, {len(cams)}, H, W) for the frames and cameras asked")
        get = lambda i, t, j, c: keyed[i, j].astype(bool, copy=False)  # noqa: E731
    per, per_ns, skipped = {}, {}, {}
    for j, c in enumerate(cams):
        acc, acc_ns = _Acc(), _Acc()
        bad = unusable_frames(session, c) if skip_unusable else set()
        skipped[c] = 0
        for i, t in enumerate(sel):
            if t in bad:
                skipped[c] += 1
                continue
            p = get(i, t, j, c)
            g = np.asarray(session.matte(t, c, true=True)).astype(bool)
            if p.shape != g.shape:
                raise DataError("evaluate_keying", f"camera {c} frame {t}: matte {p.shape}, truth {g.shape}")
            acc.add(p, g)
            if stewards:
                acc_ns.add(p, g, steward_mask(session, t, c))
        per[c], per_ns[c] = acc, acc_ns
    out = {"cameras": {}, "summary": {}}
    for c in cams:
        name = session.camera_names[c]
        r = {"kind": session.cameras[c].kind, **per[c].result(), "frames_skipped": skipped[c]}
        if stewards:
            r["no_stewards"] = per_ns[c].result()
        out["cameras"][name] = r
    groups = {"static": [c for c in cams if session.cameras[c].kind == "static"],
              "operator": [c for c in cams if session.cameras[c].kind != "static"], "all": cams}
    for g, members in groups.items():
        if not members:
            continue
        a, b = _Acc(), _Acc()
        for c in members:
            a.merge(per[c])
            b.merge(per_ns[c])
        r = {"cameras": len(members), **a.result()}
        if stewards:
            r["no_stewards"] = b.result()
        # the mean of the per-camera IoUs as well as the pooled one
        ious = [per[c].result()["iou"] for c in members if per[c].frames]
        r["iou_mean_of_cameras"] = float(np.mean(ious)) if ious else float("nan")
        out["summary"][g] = r
    return out
