"""Background plates of a static camera: temporal median, repair of players who stood, local range.

Part of :mod:`workbench.capture.keying` (paper section 3.1); see its docstring for the method.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from workbench.capture.keying.checks import _check_mask, check_frame
from workbench.capture.keying.cleaning import grass_area
from workbench.capture.keying.colour import GRASS, PAINT, PitchColourModel
from workbench.errors import DataError

__all__ = ["BackgroundPlate", "background_plate", "temporal_median", "repair_plate", "local_range"]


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

    def paint_mask(self, model: PitchColourModel, fraction: float) -> np.ndarray:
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
                     source: str = "plate", repair_area_px: float | None = None,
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


def local_range(frame: np.ndarray, radius: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel minimum and maximum over a (2 radius + 1)^2 square; two (H, W, 3) uint8."""
    import cv2

    k = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
    return cv2.erode(frame, k), cv2.dilate(frame, k)
