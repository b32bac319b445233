"""Camera calibration from the pitch markings (paper section 3.1).

The cameras are calibrated against a pitch model: the centre lines of the painted
markings on ``z = 0`` (:class:`~workbench.capture.pitch.Pitch`, metres, origin at the
centre spot, x along the touchlines, y across, z up), shipped as polylines in
``assets/pitch_ifab.json``.

Three steps, each usable on its own:

1. **Initialisation** from at least four image-to-pitch correspondences (clicked, or
   from a file ``{"points": [{"image": [u, v], "pitch": [x, y]}, ...]}``,
   :func:`read_correspondences`): a homography (``cv2.findHomography``), the focal length
   from it with the principal point at the image centre, then the pose and focal length
   by ``cv2.calibrateCamera`` (:func:`initial_camera`).
2. **Line pixels**: a white top-hat on the luma, kept where the pixel's surround is grass
   and away from anything that is neither grass nor line (players, boards, stands), and
   outside an optional player mask (:func:`line_pixels`).
3. **Refinement** (:func:`refine_camera`): the model lines are sampled, projected, and the
   camera (focal length, rotation, position, radial distortion ``k1, k2``) is fitted by
   robust least squares (``scipy.optimize.least_squares``, soft-L1), first on the distance
   transform of the line pixels (a wide basin), then on sub-pixel line centres found along
   each projected line's normal (the precise fit).

Tracking over a sequence is :mod:`workbench.capture.calibrate_track`.

Examples
--------
>>> model = pitch_model()
>>> sorted(model.lines)[:3]
['centre_circle', 'corner_arc_ne', 'corner_arc_nw']
>>> pts, tangents = model.samples(1.0)
>>> pts.shape[1], bool(np.allclose(pts[:, 2], 0))
(3, True)
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from workbench.capture.camera import Camera
from workbench.errors import DataError

__all__ = ["PitchModel", "pitch_model", "pitch_model_json", "PITCH_ASSET", "read_correspondences",
           "initial_camera", "homography_of", "line_pixels", "LineImage", "refine_camera", "Refinement",
           "line_residual", "draw_overlay", "parse_pitch_size", "CalibrationError"]

PITCH_ASSET = Path(__file__).resolve().parents[2] / "assets" / "pitch_ifab.json"
"""The default pitch model (IFAB 105 x 68 m) as polylines, written from :class:`Pitch`."""

ASSET_ARC_STEP = 0.25
"""Arc length between samples on the circles and arcs of the asset, metres."""


class CalibrationError(DataError):
    """A calibration that cannot be made: too few or degenerate points, no markings."""


# ---------------------------------------------------------------------------------------
# The pitch model


@dataclass(frozen=True)
class PitchModel:
    """The pitch markings as named polylines on ``z = 0``.

    Attributes
    ----------
    length, width : float
        Touchline and goal line lengths, metres.
    lines : dict of str -> ndarray, shape (N, 2)
        Centre lines of the painted markings (x, y), metres; the spots are left out
        (a 22 cm disc is no line to fit).
    """

    length: float
    width: float
    lines: dict

    def samples(self, spacing: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
        """Points along every line, at most ``spacing`` metres apart, and their unit tangents.

        Returns
        -------
        points : ndarray, shape (M, 3)
            Metres, ``z = 0``.
        tangents : ndarray, shape (M, 3)
            Unit directions of the line at each point.
        """
        key = float(spacing)
        cache = self.__dict__.setdefault("_sample_cache", {})
        if key not in cache:
            cache[key] = self._samples(key)
        P, D = cache[key]
        return P.copy(), D.copy()

    def _samples(self, spacing: float) -> tuple[np.ndarray, np.ndarray]:
        P, D = [], []
        for pl in self.lines.values():
            pl = np.asarray(pl, float)
            for a, b in zip(pl[:-1], pl[1:]):
                seg = b - a
                n = max(int(np.ceil(np.linalg.norm(seg) / spacing)), 1)
                s = (np.arange(n) + 0.5) / n
                P.append(a + s[:, None] * seg)
                D.append(np.repeat((seg / max(np.linalg.norm(seg), 1e-12))[None], n, 0))
        P, D = np.concatenate(P), np.concatenate(D)
        z = np.zeros((len(P), 1))
        return np.hstack([P, z]), np.hstack([D, z])


def pitch_model_json(length: float = 105.0, width: float = 68.0, arc_step: float = ASSET_ARC_STEP) -> dict:
    """The pitch model document (what ``assets/pitch_ifab.json`` holds) made from :class:`Pitch`."""
    from workbench.capture.pitch import Pitch

    lines = Pitch(length=float(length), width=float(width)).named_markings(arc_step=arc_step)
    return {"model": "IFAB Law 1 pitch markings (centre lines of the painted lines)",
            "units": "m", "frame": "origin at the centre spot, x along the touchlines, y across, z up; z = 0",
            "length": float(length), "width": float(width), "arc_step": float(arc_step),
            "lines": {k: [[round(float(x), 6), round(float(y), 6), 0.0] for x, y in v] for k, v in lines.items()}}


def parse_pitch_size(text: str) -> tuple[float, float]:
    """``"105x68"`` -> (105.0, 68.0); a clear ValueError otherwise (lengths 90-120, widths 45-90 m)."""
    try:
        a, b = (float(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise ValueError(f"--pitch {text!r}: expected LENGTHxWIDTH in metres, e.g. 105x68") from None
    if not (90 <= a <= 120 and 45 <= b <= 90):
        raise ValueError(f"--pitch {text!r}: Law 1 allows lengths 90-120 m and widths 45-90 m")
    return a, b


def pitch_model(length: float = 105.0, width: float = 68.0, asset: str | Path | None = None) -> PitchModel:
    """The pitch model: from ``assets/pitch_ifab.json`` at its size, else made from :class:`Pitch`.

    Parameters
    ----------
    length, width : float
        Metres.
    asset : path, optional
        A model file to read instead (same layout as the asset).

    Raises
    ------
    DataError
        A model file that is not the layout (naming the file and field).
    """
    path = Path(asset) if asset is not None else PITCH_ASSET
    doc = None
    if asset is not None or (path.is_file() and (length, width) == (105.0, 68.0)):
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            raise DataError(path, f"cannot be read as JSON: {e}") from None
        for key in ("length", "width", "lines"):
            if key not in doc:
                raise DataError(path, f"field '{key}' is missing")
        if asset is None and (doc["length"], doc["width"]) != (length, width):
            doc = None
    if doc is None:
        doc = pitch_model_json(length, width)
    lines = {}
    for k, v in doc["lines"].items():
        a = np.asarray(v, float)
        if a.ndim != 2 or a.shape[1] not in (2, 3) or len(a) < 2 or not np.isfinite(a).all():
            raise DataError(path, f"field 'lines.{k}' must be a list of at least two [x, y, z] points")
        if "spot" not in k:
            lines[k] = a[:, :2]
    return PitchModel(float(doc["length"]), float(doc["width"]), lines)


# ---------------------------------------------------------------------------------------
# Initialisation from correspondences


def read_correspondences(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Image-to-pitch correspondences from ``{"points": [{"image": [u, v], "pitch": [x, y]}]}``.

    Returns
    -------
    image : ndarray, shape (N, 2)
        Pixels.
    pitch : ndarray, shape (N, 2)
        Metres.

    Raises
    ------
    DataError
        Naming the file and the field: unreadable JSON, no ``points`` list, an entry
        without two finite numbers in ``image`` or ``pitch``.
    """
    path = Path(path)
    return correspondences_from(read_json(path), path)


def read_json(path: Path):
    """The JSON document in ``path``; DataError naming the file if it cannot be read or parsed."""
    try:
        return json.loads(Path(path).read_text())
    except OSError as e:
        raise DataError(path, f"cannot be read: {e.strerror or e}") from None
    except ValueError as e:
        raise DataError(path, f"is not JSON: {e}") from None


def correspondences_from(doc, where, field: str = "points") -> tuple[np.ndarray, np.ndarray]:
    """:func:`read_correspondences` of an already-parsed document (``where`` names it in errors)."""
    pts = doc.get("points") if isinstance(doc, dict) else None
    if not isinstance(pts, list):
        raise DataError(where, f"field '{field}' must be a list of {{\"image\": [u, v], \"pitch\": [x, y]}}")
    img, pit = [], []
    for i, p in enumerate(pts):
        for key, out in (("image", img), ("pitch", pit)):
            v = p.get(key) if isinstance(p, dict) else None
            ok = isinstance(v, (list, tuple)) and len(v) == 2 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x) for x in v)
            if not ok:
                raise DataError(where, f"field '{field}[{i}].{key}' must be two finite numbers, got {v!r}")
            out.append([float(x) for x in v])
    return np.array(img, float).reshape(-1, 2), np.array(pit, float).reshape(-1, 2)


def _check_points(image: np.ndarray, pitch: np.ndarray, where) -> None:
    n = len(image)
    if n < 4:
        raise CalibrationError(where, f"field 'points' has {n} correspondence{'s' if n != 1 else ''}; "
                                      "a homography needs at least 4")
    for name, P, tol in (("pitch", pitch, 0.05), ("image", image, 1.0)):
        c = P - P.mean(axis=0)
        s = np.linalg.svd(c, compute_uv=False)
        if s[1] < tol * np.sqrt(n):
            raise CalibrationError(where, f"field 'points': the {name} points are collinear (or coincide); "
                                          "give at least 4 points, no 3 of them on one line")
        if n == 4:
            for drop in range(4):
                q = np.delete(P, drop, axis=0)
                u, v = q[1] - q[0], q[2] - q[0]
                area = abs(u[0] * v[1] - u[1] * v[0]) / 2
                if area < tol * np.ptp(P, axis=0).max():
                    raise CalibrationError(where, f"field 'points': three of the four {name} points are "
                                                  f"collinear (all but point {drop}); a homography needs 4 "
                                                  "points, no 3 of them on one line")


def homography_of(image: np.ndarray, pitch: np.ndarray, where="points") -> np.ndarray:
    """The homography (3, 3) mapping pitch ``(x, y, 1)`` in metres to pixels, normalised ``H[2, 2] = 1``.

    Raises
    ------
    CalibrationError
        Fewer than four points, collinear points, or no homography found.
    """
    import cv2

    image, pitch = np.asarray(image, float), np.asarray(pitch, float)
    _check_points(image, pitch, where)
    method = cv2.RANSAC if len(image) >= 6 else 0
    H, _ = cv2.findHomography(pitch.reshape(-1, 1, 2), image.reshape(-1, 1, 2), method, 5.0)
    if H is None or not np.isfinite(H).all() or abs(np.linalg.det(H)) < 1e-12:
        raise CalibrationError(where, "field 'points': no homography fits these correspondences")
    return H / H[2, 2]


def _focal_from_homography(H: np.ndarray, pp: np.ndarray) -> float | None:
    """Focal length (px) making the homography's first two columns orthonormal (square pixels)."""
    A = np.array([[1.0, 0, -pp[0]], [0, 1.0, -pp[1]], [0, 0, 1.0]]) @ H
    h1, h2 = A[:, 0], A[:, 1]
    est = []
    d = h1[2] * h2[2]
    if abs(d) > 1e-12:
        est.append(-(h1[0] * h2[0] + h1[1] * h2[1]) / d)
    d = h1[2] ** 2 - h2[2] ** 2
    if abs(d) > 1e-12:
        est.append(-(h1[0] ** 2 + h1[1] ** 2 - h2[0] ** 2 - h2[1] ** 2) / d)
    est = [e for e in est if e > 0]
    return float(np.sqrt(np.median(est))) if est else None


def initial_camera(image: np.ndarray, pitch: np.ndarray, size: tuple, where="points",
                   distortion: bool = False) -> tuple[Camera, np.ndarray]:
    """A full camera from image-to-pitch correspondences.

    Parameters
    ----------
    image : ndarray, shape (N, 2)
        Pixels; ``N >= 4``, no three of four collinear.
    pitch : ndarray, shape (N, 2)
        Metres on ``z = 0``.
    size : (width, height)
        Pixels; the principal point is held at the image centre ``((w - 1) / 2, (h - 1) / 2)``.
    where : str or path
        Names the source in errors.
    distortion : bool
        Also fit ``k1`` (only with at least 8 points).

    Returns
    -------
    camera : Camera
        Square pixels, centred principal point.
    H : ndarray, shape (3, 3)
        Pitch (x, y, 1) metres -> pixels.

    Raises
    ------
    CalibrationError
        Too few or collinear points, no homography, no focal length, or a camera below
        the pitch (the points mirrored).
    """
    import cv2

    image, pitch = np.asarray(image, float), np.asarray(pitch, float)
    H = homography_of(image, pitch, where)
    w, h = size
    pp = np.array([(w - 1) / 2, (h - 1) / 2])
    f = _focal_from_homography(H, pp)
    if f is None or not (0.1 * w < f < 50 * w):
        f = float(w)    # a fronto-parallel view gives no focal length; the fit below finds one
    K = np.array([[f, 0, pp[0]], [0, f, pp[1]], [0, 0, 1.0]])
    obj = np.hstack([pitch, np.zeros((len(pitch), 1))]).astype(np.float32)
    flags = (cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_PRINCIPAL_POINT | cv2.CALIB_FIX_ASPECT_RATIO
             | cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3)
    if not (distortion and len(image) >= 8):
        flags |= cv2.CALIB_FIX_K1
    try:
        _, K, dist, rvecs, tvecs = cv2.calibrateCamera([obj], [image.astype(np.float32)], (int(w), int(h)), K,
                                                       np.zeros(5), flags=flags)
        rvec, tvec = rvecs[0].ravel(), tvecs[0].ravel()
    except cv2.error:
        ok, rvec, tvec = cv2.solvePnP(obj, image, K, np.zeros(5), flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            raise CalibrationError(where, "field 'points': no camera pose fits these correspondences") from None
        rvec, tvec, dist = rvec.ravel(), tvec.ravel(), np.zeros(5)
    R = cv2.Rodrigues(rvec)[0]
    cam = Camera(np.asarray(K, float), np.asarray(dist, float).ravel()[:5], R, np.asarray(tvec, float), (int(w), int(h)))
    if cam.centre[2] <= 0:
        raise CalibrationError(where, "field 'points': the camera lands below the pitch; are the pitch points "
                                      "mirrored (x along the touchlines, y across, z up)?")
    return cam, H


def camera_homography(camera: Camera) -> np.ndarray:
    """The homography (3, 3) of a distortion-free camera mapping pitch (x, y, 1) metres to pixels."""
    H = camera.K @ np.column_stack([camera.R[:, 0], camera.R[:, 1], camera.t])
    return H / H[2, 2]


# ---------------------------------------------------------------------------------------
# Line pixels


@dataclass
class LineImage:
    """What refinement reads of one image.

    Attributes
    ----------
    mask : ndarray of bool, shape (H, W)
        Line pixels.
    response : ndarray of float32, shape (H, W)
        White top-hat of the luma (grey levels) where ``mask``, 0 elsewhere.
    distance : ndarray of float32, shape (H, W)
        Distance to the nearest line pixel, pixels (``cv2.distanceTransform``).
    """

    mask: np.ndarray
    response: np.ndarray

    @property
    def count(self) -> int:
        return int(self.mask.sum())

    @property
    def distance(self) -> np.ndarray:
        """Distance to the nearest line pixel (H, W) float32, pixels; computed on first use."""
        d = self.__dict__.get("_distance")
        if d is None:
            import cv2

            d = cv2.distanceTransform((~self.mask).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            self.__dict__["_distance"] = d
        return d


def line_pixels(rgb: np.ndarray, exclude: np.ndarray | None = None, kernel_px: int | None = None,
                threshold: float = 18.0) -> LineImage:
    """Detect the white line pixels on the grass.

    Parameters
    ----------
    rgb : ndarray of uint8, shape (H, W, 3)
    exclude : ndarray of bool, shape (H, W), optional
        Pixels to leave out (players' mattes, dilated here by a few pixels).
    kernel_px : int, optional
        Top-hat structuring element, pixels (default ``W / 80``, at least 7): wider than
        any painted line, narrower than the mowing stripes.
    threshold : float
        Top-hat response (grey levels) a line pixel must exceed.

    Returns
    -------
    LineImage
    """
    import cv2

    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"line_pixels: expected an (H, W, 3) RGB image, got shape {rgb.shape}")
    H, W = rgb.shape[:2]
    k = int(kernel_px or max(7, round(W / 80)))
    k += 1 - k % 2
    se = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))      # separable: fast; any line narrower than k goes
    luma = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    tophat = cv2.morphologyEx(luma, cv2.MORPH_TOPHAT, se).astype(np.float32)
    r, g, b = (rgb[..., i].astype(np.int16) for i in range(3))
    grass = (g > r + 8) & (g > b + 8)
    whiteish = (np.minimum(np.minimum(r, g), b) > 100) & ((np.maximum(np.maximum(r, g), b)
                                                           - np.minimum(np.minimum(r, g), b)) < 70)
    # the surround of a line is grass: the background the opening leaves is green
    small = cv2.resize(rgb, (max(W // 2, 1), max(H // 2, 1)), interpolation=cv2.INTER_AREA)
    kh = max(3, k // 2 + 1 - (k // 2) % 2)
    bg = cv2.morphologyEx(small, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_RECT, (kh, kh)))
    bg = cv2.resize(bg, (W, H), interpolation=cv2.INTER_NEAREST).astype(np.int16)
    bg_grass = (bg[..., 1] > bg[..., 0] + 6) & (bg[..., 1] > bg[..., 2] + 6)
    # anything neither grass nor line (players, boards, stands), grown by a little
    other = (~grass & ~whiteish).astype(np.uint8)
    other = cv2.dilate(other, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))) > 0
    field = cv2.morphologyEx(grass.astype(np.uint8), cv2.MORPH_CLOSE, se) > 0
    mask = (tophat > threshold) & bg_grass & field & ~other
    if exclude is not None:
        ex = cv2.dilate(np.asarray(exclude, np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))) > 0
        mask &= ~ex
    response = np.where(mask, tophat, 0).astype(np.float32)
    return LineImage(mask, response)


# ---------------------------------------------------------------------------------------
# Refinement


_DIST_CLIP_PX = 25.0


def _sample(img: np.ndarray, uv: np.ndarray, fill: float) -> np.ndarray:
    """Bilinear samples of a float32 image at pixels (..., 2); ``fill`` outside."""
    import cv2

    shp = uv.shape[:-1]
    m = uv.reshape(-1, 2).astype(np.float32)
    n = len(m)
    if n == 0:
        return np.zeros(shp, np.float32)
    cols = 1024                                   # remap wants maps under 32767 rows
    pad = np.full(((n + cols - 1) // cols * cols, 2), -1e6, np.float32)
    pad[:n] = np.nan_to_num(m, nan=-1e6, posinf=-1e6, neginf=-1e6)
    pad = pad.reshape(-1, cols, 2)
    out = cv2.remap(img, pad[..., 0], pad[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                    borderValue=float(fill))
    return out.reshape(-1)[:n].reshape(shp)


def _pack(cam: Camera, free: tuple) -> np.ndarray:
    import cv2

    vals = {"f": [np.log(cam.K[0, 0])], "rot": list(cv2.Rodrigues(cam.R)[0].ravel()), "pos": list(cam.centre),
            "k1": [cam.dist[0]], "k2": [cam.dist[1]]}
    return np.array([v for name in free for v in vals[name]], float)


def _unpack(x: np.ndarray, base: Camera, free: tuple) -> Camera:
    import cv2

    i = 0
    K, dist, R, C = base.K.copy(), np.array(base.dist, float).copy(), base.R, base.centre
    for name in free:
        if name == "f":
            K[0, 0] = K[1, 1] = np.exp(x[i])
            i += 1
        elif name == "rot":
            R = cv2.Rodrigues(np.asarray(x[i:i + 3], float).reshape(3, 1))[0]
            i += 3
        elif name == "pos":
            C = np.asarray(x[i:i + 3], float)
            i += 3
        elif name == "k1":
            dist[0] = x[i]
            i += 1
        elif name == "k2":
            dist[1] = x[i]
            i += 1
    return Camera(K, dist, R, -R @ C, tuple(base.size), base.name)


def _visible(cam: Camera, P: np.ndarray, margin: float = -2.0) -> np.ndarray:
    uv, z = cam.project(P)
    # points far off the image's side distort wildly under a strong k1: keep the view's cone
    xy = cam.to_camera(P)
    with np.errstate(divide="ignore", invalid="ignore"):
        nx = np.abs(xy[:, 0] / xy[:, 2]) * cam.K[0, 0]
        ny = np.abs(xy[:, 1] / xy[:, 2]) * cam.K[1, 1]
    cone = (nx < 0.75 * cam.width) & (ny < 0.75 * cam.height)
    return cam.in_image(uv, z, margin=margin) & cone


def _normals(cam: Camera, P: np.ndarray, D: np.ndarray, step: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Projections (M, 2) of points and the unit image normals (M, 2) of their lines."""
    uv, _ = cam.project(P)
    uv2, _ = cam.project(P + step * D)
    d = uv2 - uv
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    return uv, np.stack([-d[:, 1], d[:, 0]], axis=1)


def _line_centres(lines: LineImage, uv: np.ndarray, nrm: np.ndarray, search_px: float,
                  step: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel line centres along each normal within ``search_px``: offsets (M,) px and found (M,) bool."""
    s = np.arange(-search_px, search_px + 1e-9, step)
    q = uv[:, None, :] + s[None, :, None] * nrm[:, None, :]
    v = _sample(lines.response, q, 0.0)                       # (M, S)
    j = np.argmax(v, axis=1)
    peak = v[np.arange(len(v)), j]
    found = peak > 0
    # centroid of the response above half its peak, within 4 px of the peak
    near = np.abs(s[None, :] - s[j][:, None]) <= 4.0
    w = np.where(near, np.maximum(v - 0.5 * peak[:, None], 0.0), 0.0)
    sw = w.sum(axis=1)
    off = np.where(sw > 0, (w * s[None, :]).sum(axis=1) / np.maximum(sw, 1e-9), 0.0)
    # a peak at the end of the window is a line beyond it, not this one
    found &= (np.abs(s[j]) < search_px - step) & (sw > 0)
    return off, found


def line_residual(cam: Camera, lines: LineImage, model: PitchModel, spacing: float = 0.25,
                  search_px: float = 6.0) -> dict:
    """How far the projected model lines lie from the detected line centres.

    Returns
    -------
    dict
        ``median_px`` (median distance along the normals of the visible model points
        whose line was found within ``search_px``; None when none was), ``found``
        (fraction of visible model points with a line found), ``visible`` (count).
    """
    P, D = model.samples(spacing)
    vis = _visible(cam, P)
    P, D = P[vis], D[vis]
    if len(P) == 0:
        return {"median_px": None, "found": 0.0, "visible": 0}
    uv, nrm = _normals(cam, P, D)
    off, found = _line_centres(lines, uv, nrm, search_px)
    med = float(np.median(np.abs(off[found]))) if found.any() else None
    return {"median_px": med, "found": float(found.mean()), "visible": int(len(P))}


@dataclass
class Refinement:
    """The result of :func:`refine_camera`.

    Attributes
    ----------
    camera : Camera
    initial_residual_px, residual_px : float or None
        Median line residual (:func:`line_residual`) before and after, pixels.
    found : float
        Fraction of the visible model points whose line was found, after.
    visible : int
        Model points in view, after.
    ok : bool
        Enough markings were seen to fit the camera; when False ``camera`` is the
        initial one, unchanged, and ``reason`` says why.
    reason : str
    """

    camera: Camera
    initial_residual_px: float | None
    residual_px: float | None
    found: float
    visible: int
    ok: bool = True
    reason: str = ""


FREE_FULL = ("f", "rot", "pos", "k1", "k2")
"""Parameters refined for a camera seen once: focal length, rotation, position, radial distortion."""
FREE_PTZ = ("f", "rot")
"""Parameters tracked for an operator camera: zoom (focal length), pan, tilt, roll."""


def refine_camera(cam: Camera, lines: LineImage, model: PitchModel, free: tuple = FREE_FULL,
                  spacing: float = 0.25, search_px: tuple = (12.0, 6.0, 4.0, 3.0), coarse: bool = True,
                  min_points: int = 30, min_found: float = 0.15, max_points: int = 800) -> Refinement:
    """Fit a camera so that the projected model lines lie on the detected line pixels.

    Parameters
    ----------
    cam : Camera
        The initial camera (from correspondences or the previous frame).
    lines : LineImage
        :func:`line_pixels` of the image.
    model : PitchModel
    free : tuple of str
        Parameters to fit, of ``"f", "rot", "pos", "k1", "k2"``; the principal point
        stays put.
    spacing : float
        Model sample spacing, metres.
    search_px : tuple of float
        Normal search half-widths of the successive precise fits, pixels.
    coarse : bool
        First fit the distance transform (a wider basin, pixel precision).
    min_points, min_found : int, float
        Fewer visible model points, or a smaller fraction of them with a line found near,
        and the image is taken to show no markings: ``ok`` False and the camera kept.
    max_points : int
        Model points used per fit, at most (evenly thinned).

    Returns
    -------
    Refinement
    """
    with _one_thread():
        return _refine(cam, lines, model, free, spacing, search_px, coarse, min_points, min_found, max_points)


def _one_thread():
    """BLAS on one thread: the Jacobians are small, and on a shared box threads only contend."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:                                   # pragma: no cover
        import contextlib

        return contextlib.nullcontext()
    return threadpool_limits(1)


def _thin(idx_mask: np.ndarray, n: int) -> np.ndarray:
    """``idx_mask`` with at most ``n`` True entries, evenly spread."""
    idx = np.flatnonzero(idx_mask)
    if len(idx) > n:
        keep = idx[np.round(np.linspace(0, len(idx) - 1, n)).astype(int)]
        idx_mask = np.zeros_like(idx_mask)
        idx_mask[keep] = True
    return idx_mask


def _refine(cam, lines, model, free, spacing, search_px, coarse, min_points, min_found, max_points):
    from scipy.optimize import least_squares

    P_all, D_all = model.samples(spacing)
    before = line_residual(cam, lines, model, spacing, search_px[-1])
    vis = _visible(cam, P_all, margin=20.0)
    if vis.sum() < min_points or lines.count < min_points:
        why = (f"{int(vis.sum())} model points in view" if vis.sum() < min_points
               else f"{lines.count} line pixels detected")
        return Refinement(cam, before["median_px"], before["median_px"], before["found"], before["visible"],
                          ok=False, reason=f"no markings to fit ({why}); the camera is kept")
    wide = line_residual(cam, lines, model, spacing, search_px[0])
    if wide["found"] < min_found:
        return Refinement(cam, before["median_px"], before["median_px"], before["found"], before["visible"],
                          ok=False, reason=f"no markings near the model lines ({wide['found']:.0%} of "
                                           f"{wide['visible']} model points); the camera is kept")
    x0 = _pack(cam, free)
    scale = {"f": 0.01, "rot": 0.002, "pos": 0.5, "k1": 0.01, "k2": 0.01}
    xs = np.array([scale[n] for n in _param_names(free)])
    # regularise the distortion lightly (it is poorly seen in a narrow view)
    kreg = [i for i, n in enumerate(_param_names(free)) if n in ("k1", "k2")]

    def prior(x):
        return np.array([20.0 * (x[i] - x0[i]) for i in kreg])

    vis = _thin(vis, max_points)
    P = P_all[vis]
    if coarse:
        def res_dt(x):
            c = _unpack(x, cam, free)
            uv, z = c.project(P)
            d = _sample(lines.distance, uv, _DIST_CLIP_PX)
            d = np.where(z > 0, np.minimum(d, _DIST_CLIP_PX), _DIST_CLIP_PX)
            return np.concatenate([d, prior(x)])

        sol = least_squares(res_dt, x0, loss="soft_l1", f_scale=3.0, x_scale=xs, max_nfev=200)
        x0c = sol.x
    else:
        x0c = x0
    x = x0c
    for r in search_px:
        c = _unpack(x, cam, free)
        v = _thin(_visible(c, P_all), max_points)
        Pv, Dv = P_all[v], D_all[v]
        if len(Pv) < min_points:
            break
        uv, nrm = _normals(c, Pv, Dv)
        off, found = _line_centres(lines, uv, nrm, r)
        if found.sum() < min_points // 2:
            break
        target = uv[found] + off[found, None] * nrm[found]
        Pf, nf = Pv[found], nrm[found]

        def res_pt(x, Pf=Pf, nf=nf, target=target):
            uv = _unpack(x, cam, free).project(Pf)[0]
            return np.concatenate([((uv - target) * nf).sum(axis=1), prior(x)])

        sol = least_squares(res_pt, x, loss="soft_l1", f_scale=1.0, x_scale=xs, max_nfev=100)
        x = sol.x
    out = _unpack(x, cam, free)
    after = line_residual(out, lines, model, spacing, search_px[-1])
    return Refinement(out, before["median_px"], after["median_px"], after["found"], after["visible"])


def _param_names(free: tuple) -> list:
    n = {"f": 1, "rot": 3, "pos": 3, "k1": 1, "k2": 1}
    return [name for name in free for _ in range(n[name])]


# ---------------------------------------------------------------------------------------
# Overlay


def draw_overlay(rgb: np.ndarray, cam: Camera, model: PitchModel, lines: LineImage | None = None,
                 initial: Camera | None = None) -> np.ndarray:
    """The image with the detected line pixels (blue), the initial model (yellow) and the fitted one (red).

    Returns
    -------
    ndarray of uint8, shape (H, W, 3)
        RGB.
    """
    import cv2

    out = np.array(rgb, np.uint8, copy=True)
    if lines is not None:
        out[lines.mask] = (0.5 * out[lines.mask] + [0, 60, 127]).astype(np.uint8)
    for c, colour, thick in ((initial, (255, 220, 0), 1), (cam, (255, 0, 0), 1)):
        if c is None:
            continue
        for pl in model.lines.values():
            pts = np.asarray(pl, float)
            # resample densely so distortion bends the lines
            seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
            n = np.maximum(np.ceil(seg / 0.5).astype(int), 1)
            dense = np.concatenate([a + np.linspace(0, 1, k, endpoint=False)[:, None] * (b - a)
                                    for a, b, k in zip(pts[:-1], pts[1:], n)] + [pts[-1:]])
            P = np.hstack([dense, np.zeros((len(dense), 1))])
            uv, _ = c.project(P)
            vis = _visible(c, P, margin=50.0)
            run = []
            for ok, p in zip(vis, uv):
                if ok:
                    run.append(p)
                elif run:
                    cv2.polylines(out, [np.round(np.array(run) * 16).astype(np.int32)], False, colour, thick,
                                  cv2.LINE_AA, shift=4)
                    run = []
            if len(run) > 1:
                cv2.polylines(out, [np.round(np.array(run) * 16).astype(np.int32)], False, colour, thick,
                              cv2.LINE_AA, shift=4)
    return out
