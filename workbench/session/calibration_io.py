"""OpenCV-compatible calibration files: read and write them with ``cv2.FileStorage``.

One file per camera, YAML (``.yml``, ``.yaml``), JSON (``.json``) or XML (``.xml``);
``cv2.FileStorage`` picks the format from the extension. The nodes are those OpenCV's own
calibration sample (``samples/cpp/calibration.cpp``) writes, plus the extrinsics::

    %YAML:1.0
    ---
    image_width: 1920
    image_height: 1080
    camera_matrix: !!opencv-matrix            # K, 3x3, pixels
       rows: 3
       cols: 3
       dt: d
       data: [ 2000., 0., 959.5, 0., 2000., 539.5, 0., 0., 1. ]
    distortion_coefficients: !!opencv-matrix  # (k1, k2, p1, p2[, k3[, ...]]), 1xN or Nx1
       rows: 5
       cols: 1
       dt: d
       data: [ -0.1, 0.01, 0., 0., 0. ]
    R: !!opencv-matrix                        # world-to-camera rotation, 3x3 ...
       ...
    T: !!opencv-matrix                        # ... and translation, 3x1, metres
       ...                                    #     (x_cam = R X + T, DESIGN.md section 3)

Accepted alternatives, as people write them (:data:`ALIASES`): ``CameraMatrix`` /
``cameraMatrix`` / ``K`` / ``M`` for ``camera_matrix``; ``DistortionCoeffs`` /
``dist_coeffs`` / ``distCoeffs`` / ``D`` for ``distortion_coefficients``;
``RotationMatrix`` (3x3) or ``rvec`` / ``RotationVector`` (3x1 Rodrigues, as
``cv2.solvePnP`` returns) for ``R`` (a rotation node of 3 elements is read as Rodrigues
whatever its name); ``tvec`` / ``TranslationVector`` for ``T``. A rotation written to a
few decimals (orthonormal to 1e-3) is snapped to the nearest rotation.

Distortion vectors of 4, 5, 8, 12 or 14 coefficients are read. The workbench model is
(k1, k2, p1, p2, k3): non-zero rational / thin-prism / tilt terms are fitted by the
five-term model over the image (linear least squares on the distortion of a grid of
rays through the image), and refused when the fit is off by more than
:data:`DISTORTION_FIT_TOLERANCE_PX` anywhere in the image.

``image_width`` and ``image_height`` are optional when the caller knows the size (from
the footage, ``size=``); when both are there they must agree, with one allowance: footage
fewer than :data:`CODED_MARGIN_PX` pixels narrower or shorter than the calibration's
image (1080 against 1088: codecs code 1080 lines as 1088, in 16-pixel macroblocks, and
some tools report that size) is read as the calibrated image cut at the right and bottom,
so its pixel coordinates are the calibration's; the camera's ``meta["size_note"]`` says
so. Other optional nodes:
``camera_name`` (default: the file name without extension), ``camera_kind`` (``static``
or ``operator``), ``frame_count`` (a static camera repeated over that many frames).

A moving camera may also come as one file per frame (:func:`read_calibration_frames`).

A moving camera (pan, tilt, zoom) has a ``frames`` sequence with one map per frame, each
holding any of ``camera_matrix``, ``distortion_coefficients``, ``R``/``rvec`` and
``T``/``tvec``; a node missing from a frame falls back to the top-level node of that name.
In OpenCV (C++) this is written as::

    fs << "frames" << "[";
    for (...) fs << "{" << "camera_matrix" << K << "R" << R << "T" << T << "}";
    fs << "]";

and in Python with ``fs.startWriteStruct("frames", cv2.FileNode_SEQ)`` and one
``fs.startWriteStruct("", cv2.FileNode_MAP)`` per frame.

Errors are :class:`~workbench.errors.DataError` naming the file and the node
(``cam3.yml: node 'frames[12].R': not a rotation matrix``).

Examples
--------
>>> import tempfile, os
>>> from workbench.capture.camera import Camera, CameraSequence
>>> cam = CameraSequence.from_cameras([Camera.look_at([0, -30, 10], [0, 0, 0], 500, (64, 48), name="c0")] * 3)
>>> p = write_opencv_calibration(os.path.join(tempfile.mkdtemp(), "c0.yml"), cam)
>>> back = read_opencv_calibration(p)
>>> back.name, len(back), bool((back.K == cam.K).all())
('c0', 3, True)
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from workbench.capture.camera import Camera, CameraSequence
from workbench.errors import DataError

__all__ = ["read_opencv_calibration", "write_opencv_calibration", "read_opencv_calibrations",
           "write_opencv_calibrations", "export_session_calibrations", "read_calibration_frames",
           "reduce_distortion", "CALIBRATION_EXTENSIONS", "ALIASES", "DISTORTION_FIT_TOLERANCE_PX"]

CALIBRATION_EXTENSIONS = (".yml", ".yaml", ".json", ".xml")

ALIASES = {
    "camera_matrix": ("camera_matrix", "CameraMatrix", "cameraMatrix", "K", "M"),
    "distortion_coefficients": ("distortion_coefficients", "DistortionCoeffs", "dist_coeffs", "distCoeffs",
                                "D", "distortion"),
    "R": ("R", "RotationMatrix", "rotation_matrix", "rvec", "RotationVector", "rotation_vector"),
    "T": ("T", "tvec", "TranslationVector", "translation_vector"),
}
"""Node names read for each calibration parameter, first found wins."""
_ALIASES = ALIASES

DISTORTION_FIT_TOLERANCE_PX = 0.25
"""Largest error, pixels, of the five-term fit of an 8-, 12- or 14-term distortion."""


def natural_key(text: str):
    """Sort key that orders ``cam2`` before ``cam10``."""
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", text)]


def _open_read(path: Path):
    import cv2

    if not path.is_file():
        raise DataError(path, "calibration file does not exist")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except Exception as e:  # noqa: BLE001 - cv2.error, or SystemError wrapping it
        err = e.__cause__ or e.__context__ or e
        text = str(err).strip()
        found = re.search(r"error: \(-\d+:([^)]*)\)\s*(.*?)(?: in function '[^']*?\((\d+)\)|$)", text, re.S)
        if found:
            msg = f"{found.group(1).strip().lower()}" + (f" at line {found.group(3)}" if found.group(3) else "")
            msg += f": {found.group(2).strip()}" if found.group(2).strip() else ""
        else:
            msg = text.splitlines()[-1] if text else "parse error"
        raise DataError(path, f"not a readable OpenCV FileStorage file ({msg})") from None
    if not fs.isOpened():
        raise DataError(path, "not a readable OpenCV FileStorage file")
    return fs


def _find(node, key: str):
    """The first present alias of ``key`` under a map node: (name used, node) or (None, None)."""
    for alias in _ALIASES.get(key, (key,)):
        n = node.getNode(alias)
        if not n.empty() and not n.isNone():
            return alias, n
    return None, None


def _matrix(node, path: Path, where: str) -> np.ndarray:
    try:
        m = node.mat()
    except Exception:  # noqa: BLE001 - cv2.error: rows x cols disagree with the data's length
        rows, cols, data = node.getNode("rows"), node.getNode("cols"), node.getNode("data")
        shape = (f"rows {int(rows.real())} x cols {int(cols.real())}" if not (rows.empty() or cols.empty())
                 else "its rows and cols")
        n = data.size() if not data.empty() else 0
        raise DataError(path, f"node '{where}': {shape} do not match the {n} numbers of its 'data'") from None
    if m is None:
        if node.isSeq():                      # a plain list of numbers is accepted too
            try:
                m = np.array([node.at(i).real() for i in range(node.size())], dtype=float)
            except Exception:  # noqa: BLE001
                m = None
        if m is None:
            raise DataError(path, f"node '{where}' is not an OpenCV matrix (!!opencv-matrix)")
    return np.asarray(m, dtype=float)


def _number(fs, key: str, path: Path, integer: bool = False, required: bool = True):
    n = fs.getNode(key)
    if n.empty() or n.isNone():
        if required:
            raise DataError(path, f"node '{key}' is missing")
        return None
    if not n.isReal() and not n.isInt():
        raise DataError(path, f"node '{key}' must be a number")
    v = n.real()
    if integer:
        if v != int(v) or v <= 0:
            raise DataError(path, f"node '{key}' must be a positive integer, got {v}")
        return int(v)
    return v


def _string(fs, key: str, path: Path):
    n = fs.getNode(key)
    if n.empty() or n.isNone():
        return None
    if not n.isString():
        raise DataError(path, f"node '{key}' must be a string")
    return n.string()


def _snap_rotation(m: np.ndarray) -> np.ndarray:
    """The nearest rotation to a matrix written to a few decimals (else the matrix unchanged,
    for the camera's validation to refuse)."""
    if not np.all(np.isfinite(m)) or np.linalg.det(m) <= 0:
        return m
    off = np.abs(m @ m.T - np.eye(3)).max()
    if off > 1e-3 or off < 1e-9:
        return m
    u, _, vt = np.linalg.svd(m)
    return u @ vt


def reduce_distortion(dist: np.ndarray, K: np.ndarray, size, path: Path, where: str) -> np.ndarray:
    """OpenCV distortion of 5, 8, 12 or 14 terms as the workbench's five (k1, k2, p1, p2, k3).

    Terms beyond k3 that are all zero are dropped. Otherwise the five-term model is fitted
    to the full one by linear least squares: rays through a 47 x 29 grid over the image and 15 % beyond it
    (found with ``cv2.undistortPoints`` under the full model) are distorted by the full
    model (``cv2.projectPoints``), and the five-term distortion, linear in its
    coefficients, is fitted to the same normalised points.

    Parameters
    ----------
    dist : ndarray, shape (N,)
    K : ndarray, shape (3, 3)
    size : (width, height)
    path, where
        The file and node, for messages.

    Returns
    -------
    ndarray, shape (5,)

    Raises
    ------
    DataError
        When the fit is off by more than :data:`DISTORTION_FIT_TOLERANCE_PX` somewhere.
    """
    import cv2

    dist = np.asarray(dist, float)
    if dist.size <= 5 or not np.any(dist[5:]):
        return np.concatenate([dist, np.zeros(5)])[:5]
    w, h = size
    # the grid reaches 15 % beyond the image (the hull projects points just outside it too);
    # the tolerance is checked inside the image
    u, v = np.meshgrid(np.linspace(-0.15 * w, 1.15 * w, 47), np.linspace(-0.15 * h, 1.15 * h, 29))
    px = np.stack([u.ravel(), v.ravel()], 1).reshape(-1, 1, 2)
    xy = cv2.undistortPoints(px, K, dist).reshape(-1, 2)
    X = np.concatenate([xy, np.ones((len(xy), 1))], 1)
    full = cv2.projectPoints(X, np.zeros(3), np.zeros(3), K, dist)[0].reshape(-1, 2)
    target = (full - K[:2, 2]) / np.diag(K)[:2]          # distorted normalised (skew ignored)
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    A = np.zeros((2 * len(x), 5))
    A[0::2] = np.stack([x * r2, x * r2 ** 2, 2 * x * y, r2 + 2 * x * x, x * r2 ** 3], 1)
    A[1::2] = np.stack([y * r2, y * r2 ** 2, r2 + 2 * y * y, 2 * x * y, y * r2 ** 3], 1)
    b = np.stack([target[:, 0] - x, target[:, 1] - y], 1).ravel()
    coef = np.linalg.lstsq(A, b, rcond=None)[0]
    fit = (A @ coef).reshape(-1, 2) + xy
    inside = (full[:, 0] >= 0) & (full[:, 0] <= w - 1) & (full[:, 1] >= 0) & (full[:, 1] <= h - 1)
    err = np.abs((fit - target)[inside] * np.diag(K)[:2]).max() if inside.any() else np.inf
    if not np.isfinite(err) or err > DISTORTION_FIT_TOLERANCE_PX:
        raise DataError(path, f"node '{where}': its {dist.size}-term distortion (rational, thin prism or tilt "
                              f"terms) differs from the best five-term (k1, k2, p1, p2, k3) model by up to "
                              f"{err:.2f} px in the image (tolerance {DISTORTION_FIT_TOLERANCE_PX} px); the "
                              f"workbench camera model has five terms")
    return coef


def _read_node(node, key: str, path: Path, prefix: str):
    """One of camera_matrix, distortion_coefficients, R, T under a map node, converted to the
    workbench form (K 3x3, dist (5,), R 3x3, t (3,)); returns (value, node name) or (None, None)."""
    import cv2

    alias, n = _find(node, key)
    if n is None:
        return None, None
    where = prefix + alias
    m = _matrix(n, path, where)
    if key == "camera_matrix":
        if m.shape != (3, 3):
            raise DataError(path, f"node '{where}' has shape {m.shape}, expected 3x3")
        if not np.allclose(m[2], (0.0, 0.0, 1.0)):
            raise DataError(path, f"node '{where}': bottom row is {m[2].tolist()}, a camera matrix has [0, 0, 1]")
    elif key == "distortion_coefficients":
        if m.ndim > 2 or (m.ndim == 2 and 1 not in m.shape) or m.size not in (4, 5, 8, 12, 14):
            raise DataError(path, f"node '{where}' has shape {m.shape}; expected 1xN or Nx1 with N in "
                                  f"4, 5, 8, 12, 14")
        m = m.ravel()                   # reduced to five terms once K and the size are known
        m = np.concatenate([m, np.zeros(1)]) if m.size == 4 else m
    elif key == "R" and m.size == 3 and (m.ndim == 1 or 1 in m.shape):
        if not np.all(np.isfinite(m)):
            raise DataError(path, f"node '{where}' holds a NaN or infinite value")
        m = cv2.Rodrigues(m.reshape(3, 1))[0]
    elif key == "R":
        if m.shape != (3, 3):
            raise DataError(path, f"node '{where}' has shape {m.shape}, expected 3x3 (or a 3x1 Rodrigues vector)")
        m = _snap_rotation(m)
    elif key == "T":
        if m.size != 3 or (m.ndim == 2 and 1 not in m.shape):
            raise DataError(path, f"node '{where}' has shape {m.shape}, expected 3x1")
        m = m.ravel()
    return m, where


def _read_params(node, path: Path, prefix: str, fallback: dict | None = None,
                 required: bool = True) -> dict:
    """``{key: (value, node name)}`` for the four nodes under a map node, with fallbacks."""
    out = {}
    for key in _ALIASES:
        v, where = _read_node(node, key, path, prefix)
        if v is None and fallback and key in fallback:
            v, where = fallback[key]
        if v is None:
            if not required:
                continue
            short = {"R": ("R", "RotationMatrix", "rvec", "RotationVector")}.get(key, _ALIASES[key][:2])
            names = ", ".join(f"'{prefix}{a}'" for a in short[:-1]) + f" or '{prefix}{short[-1]}'"
            extra = " (the workbench needs each camera's pose: world-to-camera R and T)" if key in "RT" else ""
            raise DataError(path, f"node {names} is missing{extra}")
        out[key] = (v, where)
    return out


CODED_MARGIN_PX = 16
"""Footage narrower or shorter than its calibration's ``image_width`` / ``image_height`` by
fewer pixels than this (a video codec's macroblock) is taken as the calibrated image cut at
the right and bottom; more is an error."""


def _calibrated_size(path: Path, width, height, size) -> tuple[int, int, str | None]:
    """The image size of a calibration read for footage of ``size``: (width, height, note).

    ``note`` is None when the file agrees with the footage (or gives no size), else the
    sentence saying that the footage is taken as the calibrated image cut at the right and
    bottom (:data:`CODED_MARGIN_PX`)."""
    W, H = int(size[0]), int(size[1])
    cut = []
    for key, v, want in (("image_width", width, W), ("image_height", height, H)):
        if v is None or v == want:
            continue
        if not 0 < v - want < CODED_MARGIN_PX:
            raise DataError(path, f"node '{key}' is {v} but the footage is {W}x{H} pixels")
        cut.append(f"node '{key}' says {v}")
    if not cut:
        return W, H, None
    return W, H, (f"{path}: the footage is {W}x{H} pixels but {' and '.join(cut)}: taken as the calibrated "
                  f"image cut at the right and bottom (a codec's coded size, as 1080 lines are coded as 1088), "
                  f"so its pixel coordinates are the calibration's")


def read_opencv_calibration(path: str | Path, n_frames: int | None = None, name: str | None = None,
                            kind: str | None = None, size: tuple | None = None) -> CameraSequence:
    """Read one camera's calibration from an OpenCV FileStorage file (YAML, JSON or XML).

    Parameters
    ----------
    path : str or path
        The file; the layout is described in the module docstring.
    n_frames : int, optional
        Frames the camera must cover: a file without a ``frames`` sequence (a static
        camera) is repeated that many times; a file with one must have that many entries.
        Default: the ``frames`` length, else ``frame_count``, else 1.
    name : str, optional
        Camera name; default the ``camera_name`` node, else the file name without extension.
    kind : str, optional
        ``"static"`` or ``"operator"``; default the ``camera_kind`` node, else ``"operator"``
        for a per-frame file and ``"static"`` otherwise.
    size : (width, height), optional
        The image size in pixels known from elsewhere (the footage): used when the file has
        no ``image_width`` / ``image_height``, checked against them when it has.

    Returns
    -------
    CameraSequence
        K (T, 3, 3) pixels, dist (T, 5), R (T, 3, 3), t (T, 3) metres, size (width, height).

    Raises
    ------
    DataError
        Naming the file and the node: unreadable file, missing node, wrong matrix shape,
        NaN, a rotation that is not one, a frame count that disagrees with ``n_frames``.
    """
    path = Path(path)
    fs = _open_read(path)
    try:
        width = _number(fs, "image_width", path, integer=True, required=size is None)
        height = _number(fs, "image_height", path, integer=True, required=size is None)
        size_note = None
        if size is not None:
            width, height, size_note = _calibrated_size(path, width, height, size)
        name = name or _string(fs, "camera_name", path) or path.stem
        file_kind = _string(fs, "camera_kind", path)
        frame_count = _number(fs, "frame_count", path, integer=True, required=False)
        root = fs.root()
        frames_node = fs.getNode("frames")
        per_frame = not frames_node.empty() and not frames_node.isNone()
        if per_frame:
            if not frames_node.isSeq():
                raise DataError(path, "node 'frames' must be a sequence with one map per frame")
            T = frames_node.size()
            if T == 0:
                raise DataError(path, "node 'frames' is empty")
            if n_frames is not None and T != n_frames:
                raise DataError(path, f"node 'frames' has {T} entries but {n_frames} frames are expected")
            if frame_count is not None and frame_count != T:
                raise DataError(path, f"node 'frame_count' is {frame_count} but node 'frames' has {T} entries")
            top = _read_params(root, path, "", required=False)
            params = []
            for f in range(T):
                node = frames_node.at(f)
                if not node.isMap():
                    raise DataError(path, f"node 'frames[{f}]' must be a map")
                params.append(_read_params(node, path, f"frames[{f}].", top))
        else:
            T = n_frames or frame_count or 1
            if n_frames is not None and frame_count is not None and frame_count != n_frames:
                raise DataError(path, f"node 'frame_count' is {frame_count} but {n_frames} frames are expected")
            params = [_read_params(root, path, "")] * T
    finally:
        fs.release()
    checked = set()
    for f, p in enumerate(params):
        if id(p) in checked:
            continue
        checked.add(id(p))
        d, where = p["distortion_coefficients"]
        if np.asarray(p["camera_matrix"][0])[0, 0] > 0 and np.asarray(p["camera_matrix"][0])[1, 1] > 0:
            d = reduce_distortion(d, p["camera_matrix"][0], (width, height), path, where)
        else:
            d = np.concatenate([d, np.zeros(5)])[:5]     # the camera check names the focal length
        p["distortion_coefficients"] = (d, where)
        cam = Camera(p["camera_matrix"][0], d, p["R"][0], p["T"][0], (width, height), name)
        try:
            cam.validate(str(path))
        except DataError as e:
            problem = e.problem
            for fld, key in (("K", "camera_matrix"), ("dist", "distortion_coefficients"), ("R", "R"), ("t", "T")):
                problem = problem.replace(f"field '{fld}'", f"node '{p[key][1]}'")
            if per_frame and f"frames[{f}]" not in problem:
                problem += f" (used by frame {f})"
            raise DataError(path, problem) from None
    K, dist, R, t = (np.stack([p[k][0] for p in params]) for k in _ALIASES)
    kind = kind or file_kind or ("operator" if per_frame else "static")
    meta = {"calibration_file": path.name}
    if size_note:
        meta["size_note"] = size_note
    return CameraSequence(name, kind, K, dist, R, t, (width, height), meta=meta)


def _write_matrix(fs, key: str, m) -> None:
    fs.write(key, np.ascontiguousarray(np.asarray(m, dtype=np.float64)))


def write_opencv_calibration(path: str | Path, camera: CameraSequence, per_frame: bool | None = None) -> Path:
    """Write one camera's calibration as an OpenCV FileStorage file (format by extension).

    Parameters
    ----------
    path : str or path
        ``.yml``, ``.yaml``, ``.json`` or ``.xml``. Written to a temporary file and renamed.
    camera : CameraSequence
    per_frame : bool, optional
        Write a ``frames`` sequence. Default: only when the parameters change over the
        sequence; a static camera is written as the top-level nodes plus ``frame_count``.

    Returns
    -------
    Path
    """
    import cv2

    path = Path(path)
    if path.suffix.lower() not in CALIBRATION_EXTENSIONS:
        raise ValueError(f"{path}: extension must be one of {CALIBRATION_EXTENSIONS}")
    camera.validate(str(path))
    T = len(camera)
    if per_frame is None:
        per_frame = bool(camera.moving_fields())
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
    if not fs.isOpened():
        raise OSError(f"{path}: cannot be written")
    try:
        fs.write("camera_name", str(camera.name))
        fs.write("camera_kind", str(camera.kind))
        fs.write("image_width", int(camera.size[0]))
        fs.write("image_height", int(camera.size[1]))
        fs.write("frame_count", int(T))
        if per_frame:
            fs.startWriteStruct("frames", cv2.FileNode_SEQ)
            for f in range(T):
                fs.startWriteStruct("", cv2.FileNode_MAP)
                _write_matrix(fs, "camera_matrix", camera.K[f])
                _write_matrix(fs, "distortion_coefficients", np.asarray(camera.dist[f]).reshape(-1, 1))
                _write_matrix(fs, "R", camera.R[f])
                _write_matrix(fs, "T", np.asarray(camera.t[f]).reshape(3, 1))
                fs.endWriteStruct()
            fs.endWriteStruct()
        else:
            _write_matrix(fs, "camera_matrix", camera.K[0])
            _write_matrix(fs, "distortion_coefficients", np.asarray(camera.dist[0]).reshape(-1, 1))
            _write_matrix(fs, "R", camera.R[0])
            _write_matrix(fs, "T", np.asarray(camera.t[0]).reshape(3, 1))
    finally:
        fs.release()
    tmp.replace(path)
    return path


def calibration_files(folder: str | Path) -> dict[str, Path]:
    """Calibration files of a folder, ``{camera name (file stem): path}``, naturally sorted."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(folder, "calibration folder does not exist")
    found: dict[str, Path] = {}
    for p in sorted(folder.iterdir(), key=lambda p: natural_key(p.name)):
        if p.is_file() and p.suffix.lower() in CALIBRATION_EXTENSIONS and not p.name.startswith("."):
            if p.stem in found:
                raise DataError(p, f"camera {p.stem!r} has two calibration files ({found[p.stem].name} and {p.name})")
            found[p.stem] = p
    if not found:
        raise DataError(folder, f"no calibration files ({', '.join(CALIBRATION_EXTENSIONS)}) in the folder")
    return found


def read_opencv_calibrations(folder: str | Path, n_frames: int | None = None) -> list[CameraSequence]:
    """Read every calibration file of a folder, one camera per file, in natural name order.

    Camera names are the file names without extension (a ``camera_name`` node that
    disagrees is an error, so that matte folders can be matched by name).
    """
    cams = []
    for stem, p in calibration_files(folder).items():
        cam = read_opencv_calibration(p, n_frames=n_frames)
        if cam.name != stem:
            raise DataError(p, f"node 'camera_name' is {cam.name!r} but the file is named for camera {stem!r}")
        cams.append(cam)
    return cams


def write_opencv_calibrations(folder: str | Path, cameras: list[CameraSequence], ext: str = ".yml") -> list[Path]:
    """Write one calibration file per camera, ``<folder>/<camera name><ext>``."""
    folder = Path(folder)
    for c in cameras:
        if not c.name or c.name != Path(c.name).name or c.name.startswith("."):
            raise ValueError(f"camera name {c.name!r} cannot be a file name")
    folder.mkdir(parents=True, exist_ok=True)
    return [write_opencv_calibration(folder / f"{c.name}{ext}", c) for c in cameras]


def export_session_calibrations(session, folder: str | Path, ext: str = ".yml", true: bool = False) -> list[Path]:
    """Write a session's calibration (or its true calibration) as OpenCV files."""
    cams = session.cameras_true if true else session.cameras
    if cams is None:
        raise KeyError(f"session {session.name!r} has no true calibration")
    return write_opencv_calibrations(folder, cams, ext)


def read_calibration_frames(paths: list[str | Path], n_frames: int | None = None, name: str | None = None,
                            size: tuple | None = None, where: str | Path | None = None) -> CameraSequence:
    """A moving camera given as one calibration file per frame (a glob such as ``calib/*.yml``).

    Parameters
    ----------
    paths : list of path
        One OpenCV FileStorage file per frame, each a static calibration (no ``frames``
        node), in frame order (sort them with :func:`natural_key`).
    n_frames : int, optional
        Frames the footage has; the number of files must match.
    name : str, optional
        Camera name (default: the ``camera_name`` node of the first file, else its folder).
    size : (width, height), optional
        As for :func:`read_opencv_calibration`.
    where : path, optional
        The glob or folder, for messages.

    Returns
    -------
    CameraSequence
        ``kind`` 'operator', one frame per file.

    Raises
    ------
    DataError
        Naming the file and node at fault, or ``where`` when the count of files is wrong.
    """
    paths = [Path(p) for p in paths]
    where = where or (paths[0].parent if paths else "calibration")
    if not paths:
        raise DataError(where, "no calibration files match")
    if n_frames is not None and len(paths) != n_frames:
        raise DataError(where, f"{len(paths)} per-frame calibration files but the footage has {n_frames} frames "
                               f"(one file per frame, first {paths[0].name}, last {paths[-1].name})")
    cams = []
    for p in paths:
        c = read_opencv_calibration(p, n_frames=1, size=size)
        if cams and tuple(c.size) != tuple(cams[0].size):
            raise DataError(p, f"image size {c.size[0]}x{c.size[1]} differs from {paths[0].name}'s "
                               f"{cams[0].size[0]}x{cams[0].size[1]}")
        cams.append(c)
    if name is None:
        name = cams[0].name if cams[0].name != paths[0].stem else paths[0].parent.name
    seq = CameraSequence(name, "operator", np.concatenate([c.K for c in cams]),
                         np.concatenate([c.dist for c in cams]), np.concatenate([c.R for c in cams]),
                         np.concatenate([c.t for c in cams]), tuple(cams[0].size),
                         meta={"calibration_file": f"{paths[0].parent.name}/ ({len(paths)} files)"})
    notes = [c.meta["size_note"] for c in cams if "size_note" in c.meta]
    if notes:
        seq.meta["size_note"] = notes[0] + (f" (and in {len(notes) - 1} more of the files)" if len(notes) > 1 else "")
    return seq
