"""Calibration files that hold a whole rig: the markerless-mocap TOML, EasyMocap's pair, Qualisys's ``.qca.txt``.

Three formats an analyst's multi-camera recording often comes with, besides one OpenCV
FileStorage file per camera (:mod:`~workbench.session.calibration_io`):

**The TOML of Pose2Sim, anipose, FreeMoCap and Caliscope** (aniposelib's
``CameraGroup.dump``): one table per camera, static cameras, OpenCV's pinhole model::

    [cam01]                       # the table's key (anipose writes cam_0, cam_1, ...)
    name = "cam01"                # the camera's name (optional; default the key)
    size = [ 1088.0, 1920.0]      # image width, height, pixels (optional: else the footage's)
    matrix = [ [ 1680.9, 0.0, 532.9], [ 0.0, 1681.0, 948.1], [ 0.0, 0.0, 1.0]]
    distortions = [ -0.0007, 0.0022, 0.0, 0.0]   # k1, k2, p1, p2[, k3[, ...]]: 4, 5, 8, 12 or 14
    rotation = [ 1.71, 0.39, -0.28]   # world-to-camera, Rodrigues (a 3 x 3 matrix is read too)
    translation = [ -0.72, 1.03, 2.97]  # world-to-camera: x_cam = R X + t
    fisheye = false

    [metadata]                    # any table without a 'matrix' is not a camera
    adjusted = false

The translation is in the calibration's units: metres for Pose2Sim, the board's unit
(often millimetres) for anipose; ``import`` infers them when they are not given. A camera
with ``fisheye = true`` (OpenCV's ``cv2.fisheye`` model, four coefficients) is read as the
pinhole camera its images are undistorted to (:mod:`~workbench.session.fisheye`). Tables may
be nested (Caliscope's ``[cameras.0]``): every table with a ``matrix`` is a camera, its key
the last part of its name.

**EasyMocap's ``intri.yml`` and ``extri.yml``** (ZJU-MoCap, EasyMocap, EasyVolcap; OpenCV
FileStorage, side by side in one folder; either names the pair): ``names``, a sequence of
camera names, in each; per camera ``K_<name>`` and ``dist_<name>`` (optional, 1 x 5) and
optionally ``H_<name>`` / ``W_<name>`` (image height and width) in ``intri.yml``, and
``Rot_<name>`` (3 x 3) or ``R_<name>`` (Rodrigues) and ``T_<name>`` (world-to-camera) in
``extri.yml``. The cameras are those ``extri.yml`` names (the posed ones).

**Qualisys Track Manager's ``.qca.txt``** (XML), as Pose2Sim reads it: per
``cameras/camera`` (named by its ``serial``), ``fov_video`` (the video's window on the
sensor: left, top, right, bottom, pixels), ``intrinsic`` (``focalLengthU/V``,
``centerPointU/V``, ``radialDistortion1/2`` and ``tangentalDistortion1/2``, all in
1/64-pixel units; the principal point on the sensor, so ``fov_video``'s corner is taken
off) and ``transform`` (the camera's position ``x, y, z`` in millimetres and its
orientation ``r11`` ... ``r33``, whose camera axes are OpenCV's turned half a turn about
x): world-to-camera ``R = diag(1, -1, -1) M``, ``t = -R C``.

Either way the result is a static :class:`~workbench.capture.camera.CameraSequence` in the
calibration's frame, like :func:`~workbench.session.calibration_io.read_opencv_calibration`'s,
and :func:`write_rig_toml` writes the TOML (what Pose2Sim and anipose read).

Which of a rig file's cameras is a given camera: the one whose table key or ``name`` is
the camera's name, else the one equal to it up to case, separators and leading zeros
(``cam01`` is ``cam_01`` and ``Cam1``); anything else is an error that lists the file's
cameras (a manifest's ``calibration_name`` then names it).

Errors are :class:`~workbench.errors.DataError` naming the file, the camera and the field
(``Calib.toml: table [cam02]: field 'translation' is missing``).

Examples
--------
>>> import tempfile, os
>>> from workbench.capture.camera import Camera, CameraSequence
>>> cam = CameraSequence.from_cameras([Camera.look_at([0, -30, 10], [0, 0, 0], 500, (64, 48), name="cam01")])
>>> p = write_rig_toml(os.path.join(tempfile.mkdtemp(), "Calib.toml"), [cam])
>>> back = read_rig_calibration(p, "cam_1", n_frames=3)
>>> back.name, len(back), bool(abs(back.K - cam.K).max() < 1e-12)
('cam_1', 3, True)
"""

from __future__ import annotations

import hashlib
import re
import tomllib
from dataclasses import dataclass
from dataclasses import field as _field
from functools import lru_cache
from pathlib import Path

import numpy as np

from workbench.capture.camera import Camera, CameraSequence
from workbench.errors import DataError, finite_number
from workbench.session.calibration_io import (
    _calibrated_size,
    _matrix,
    _open_read,
    _snap_rotation,
    natural_key,
    reduce_distortion,
)

__all__ = ["RigEntry", "is_rig_file", "read_rig_file", "rig_entry", "read_rig_calibration", "write_rig_toml",
           "RIG_SUFFIXES"]

RIG_SUFFIXES = (".toml", ".qca.txt")
"""File name endings of rig calibrations (compared in lower case)."""

EASYMOCAP_FILES = ("intri", "extri")
"""EasyMocap's pair: ``intri.yml`` and ``extri.yml`` (or ``.yaml``), either names it."""

QCA_UNIT = 64.0
"""Qualisys writes focal length, principal point and distortion in 1/64 pixel."""

_HALF_TURN_X = np.diag([1.0, -1.0, -1.0])

_TOML_FIELDS = {"K": "field 'matrix'", "dist": "field 'distortions'", "R": "field 'rotation'",
                "t": "field 'translation'"}
_QCA_FIELDS = {"K": "element <intrinsic> (focal length, centre point)",
               "dist": "element <intrinsic> (distortion)", "R": "element <transform> (r11 ... r33)",
               "t": "element <transform> (x, y, z)"}


@dataclass
class RigEntry:
    """One camera of a rig file, in the file's own terms.

    Attributes
    ----------
    key : str
        The table key (TOML) or the serial (Qualisys).
    name : str
        The camera's name in the file.
    K : ndarray, shape (3, 3)
        Pixels.
    dist : ndarray, shape (N,)
        OpenCV distortion, N in 4, 5, 8, 12, 14.
    R : ndarray, shape (3, 3)
        World-to-camera rotation.
    t : ndarray, shape (3,)
        World-to-camera translation, in ``units`` (or the file's unknown unit).
    size : (int, int) or None
        Image width and height, pixels, when the file gives them.
    units : str or None
        ``"mm"`` when the format fixes them (Qualisys), else None.
    where : str
        How messages name it (``table [cam01]``, ``camera 'cam01'``).
    size_field : str
        How messages name the field that gives the size.
    fields : dict
        How messages name the fields of ``K``, ``dist``, ``R`` and ``t``.
    fisheye : bool
        ``dist`` is OpenCV's ``cv2.fisheye`` k1 .. k4 (the camera is read as the pinhole camera
        its images are undistorted to, :mod:`~workbench.session.fisheye`).
    error : DataError or None
        Why the camera cannot be read (then ``K`` ... ``t`` are None): raised when it is the
        camera asked for, so a file whose other cameras are incomplete (Caliscope and anipose
        keep uncalibrated cameras' tables) still serves the ones that are calibrated.
    """

    key: str
    name: str
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    size: tuple | None
    units: str | None
    where: str
    size_field: str = "field 'size'"
    fields: dict = _field(default_factory=lambda: dict(_TOML_FIELDS))
    error: DataError | None = None
    fisheye: bool = False


def _easymocap_pair(path: str | Path) -> tuple[Path, Path] | None:
    """(intri, extri) when ``path`` names one of EasyMocap's pair, else None."""
    p = Path(path)
    if p.stem.lower() not in EASYMOCAP_FILES or p.suffix.lower() not in (".yml", ".yaml"):
        return None
    other = "extri" if p.stem.lower() == "intri" else "intri"
    q = p.with_name(other + p.suffix)
    return (p, q) if other == "extri" else (q, p)


def is_rig_file(path: str | Path) -> bool:
    """Whether a path names a rig calibration: its ending (:data:`RIG_SUFFIXES`), or one of
    EasyMocap's ``intri.yml`` / ``extri.yml``."""
    return str(path).lower().endswith(RIG_SUFFIXES) or _easymocap_pair(path) is not None


# ------------------------------------------------------------------ TOML


def _all_numbers(v) -> bool:
    if isinstance(v, list):
        return all(_all_numbers(x) for x in v)
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _numbers(v, shape: tuple, path: Path, where: str, field: str) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float) if _all_numbers(v) else None
    except (TypeError, ValueError):
        a = None
    if a is None or (shape and a.shape != shape):
        want = " x ".join(str(s) for s in shape)
        raise DataError(path, f"{where}: field '{field}' must be {want} numbers, got {v!r}")
    if not np.all(np.isfinite(a)):
        raise DataError(path, f"{where}: field '{field}' holds a NaN or infinite value")
    return a


def _camera_tables(doc: dict, prefix: str = ""):
    """(dotted table name, key, table) of every table with a ``matrix``, nested ones too."""
    for k, v in doc.items():
        if isinstance(v, dict):
            if "matrix" in v:
                yield prefix + k, k, v
            else:
                yield from _camera_tables(v, prefix + k + ".")


def _toml_entry(key: str, tab: dict, path: Path, table: str | None = None) -> RigEntry:
    import cv2

    where = f"table [{table or key}]"
    if tab.get("ignore", False) is True:
        raise DataError(path, f"{where}: field 'ignore' is true (the calibration left this camera out)")
    for key_ in ("matrix", "distortions", "rotation", "translation"):
        if key_ not in tab:
            raise DataError(path, f"{where}: field '{key_}' is missing")
    fisheye = tab.get("fisheye", False)
    if not isinstance(fisheye, bool):
        raise DataError(path, f"{where}: field 'fisheye' must be true or false, got {fisheye!r}")
    name = tab.get("name", key)
    if not isinstance(name, str) or not name:
        raise DataError(path, f"{where}: field 'name' must be a string")
    K = _numbers(tab["matrix"], (3, 3), path, where, "matrix")
    if not np.allclose(K[2], (0.0, 0.0, 1.0)):
        raise DataError(path, f"{where}: field 'matrix': bottom row is {K[2].tolist()}, a camera matrix has [0, 0, 1]")
    d = _numbers(tab["distortions"], (), path, where, "distortions").ravel()
    if fisheye and d.size != 4:
        raise DataError(path, f"{where}: field 'distortions' has {d.size} numbers; a fisheye camera (OpenCV's "
                              f"cv2.fisheye model) has 4")
    if d.size not in (4, 5, 8, 12, 14):
        raise DataError(path, f"{where}: field 'distortions' has {d.size} numbers; expected 4, 5, 8, 12 or 14")
    rot = _numbers(tab["rotation"], (), path, where, "rotation")
    if rot.size == 3:
        R = cv2.Rodrigues(rot.reshape(3, 1))[0]
    elif rot.shape == (3, 3):
        R = _snap_rotation(rot)
    else:
        raise DataError(path, f"{where}: field 'rotation' must be 3 numbers (Rodrigues) or 3 x 3, got {rot.shape}")
    t = _numbers(tab["translation"], (), path, where, "translation").ravel()
    if t.size != 3:
        raise DataError(path, f"{where}: field 'translation' must be 3 numbers, got {t.size}")
    size = None
    if "size" in tab:
        s = _numbers(tab["size"], (2,), path, where, "size")
        if np.any(s <= 0) or np.any(s != np.round(s)):
            raise DataError(path, f"{where}: field 'size' must be two positive whole numbers (width, height), "
                                  f"got {tab['size']!r}")
        size = (int(s[0]), int(s[1]))
    return RigEntry(key, name, K, d, R, t, size, None, where, fisheye=fisheye)


def _read_toml(path: Path) -> list[RigEntry]:
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise DataError(path, f"not valid TOML ({e})") from None
    except UnicodeDecodeError:
        raise DataError(path, "not a text file (TOML is UTF-8)") from None
    out = []
    for table, k, v in _camera_tables(doc):
        try:
            out.append(_toml_entry(k, v, path, table))
        except DataError as err:
            name = v.get("name")
            name = name if isinstance(name, str) and name else k
            out.append(RigEntry(k, name, None, None, None, None, None, None, f"table [{table}]", error=err))
    return out


# ------------------------------------------------------------------ Qualisys


def _attr(el, name: str, path: Path, where: str) -> float:
    v = el.get(name)
    if v is None:
        raise DataError(path, f"{where}: attribute '{name}' of <{el.tag}> is missing")
    return finite_number(v, path, f"{where}: attribute '{name}' of <{el.tag}>")


def _child(el, tag: str, path: Path, where: str):
    c = el.find(tag)
    if c is None:
        raise DataError(path, f"{where}: element <{tag}> is missing")
    return c


def _read_qca(path: Path) -> list[RigEntry]:
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise DataError(path, f"not a readable Qualisys calibration (XML: {e})") from None
    cams = root.findall("cameras/camera")
    if not cams:
        raise DataError(path, "no <cameras>/<camera> elements (not a Qualisys .qca.txt calibration?)")
    out = []
    for i, el in enumerate(cams):
        serial = el.get("serial") or f"camera{i + 1}"
        where = f"camera {serial!r}"
        fov, it, tr = (_child(el, tag, path, where) for tag in ("fov_video", "intrinsic", "transform"))
        left, top = _attr(fov, "left", path, where), _attr(fov, "top", path, where)
        w = _attr(fov, "right", path, where) - left + 1
        h = _attr(fov, "bottom", path, where) - top + 1
        q = [_attr(it, k, path, where) / QCA_UNIT for k in ("focalLengthU", "focalLengthV", "centerPointU",
                                                             "centerPointV")]
        K = np.array([[q[0], 0.0, q[2] - left], [0.0, q[1], q[3] - top], [0.0, 0.0, 1.0]])
        d = np.array([_attr(it, k, path, where) / QCA_UNIT for k in ("radialDistortion1", "radialDistortion2",
                                                                      "tangentalDistortion1", "tangentalDistortion2")])
        M = np.array([[_attr(tr, f"r{a}{b}", path, where) for b in (1, 2, 3)] for a in (1, 2, 3)])
        C = np.array([_attr(tr, k, path, where) for k in "xyz"])
        R = _HALF_TURN_X @ _snap_rotation(M)
        out.append(RigEntry(serial, serial, K, d, R, -R @ C, (int(round(w)), int(round(h))), "mm", where,
                            "element <fov_video>", dict(_QCA_FIELDS)))
    return out


# ------------------------------------------------------------------ EasyMocap


def _easymocap_names(fs, path: Path) -> list[str]:
    node = fs.getNode("names")
    if node.empty() or node.isNone():
        raise DataError(path, "node 'names' is missing (EasyMocap lists its cameras there)")
    if not node.isSeq():
        raise DataError(path, "node 'names' must be a sequence of camera names")
    out = []
    for i in range(node.size()):
        n = node.at(i)
        name = n.string() if n.isString() else (str(int(n.real())) if n.isInt() else None)
        if not name:
            raise DataError(path, f"node 'names[{i}]' must be a camera name")
        out.append(name)
    return out


def _easymocap_matrix(fs, key: str, path: Path, where: str, shapes: tuple, required: bool = True):
    node = fs.getNode(key)
    if node.empty() or node.isNone():
        if required:
            raise DataError(path, f"{where}: node '{key}' is missing")
        return None
    m = np.array([node.real()]) if node.isInt() or node.isReal() else _matrix(node, path, key)
    for shape in shapes:
        if m.size == int(np.prod(shape)):
            m = m.reshape(shape)
            break
    else:
        raise DataError(path, f"{where}: node '{key}' has shape {m.shape}, expected "
                              f"{' or '.join(' x '.join(str(d) for d in sh) for sh in shapes)}")
    if not np.all(np.isfinite(m)):
        raise DataError(path, f"{where}: node '{key}' holds a NaN or infinite value")
    return m


def _read_easymocap(intri: Path, extri: Path) -> list[RigEntry]:
    import cv2

    for p in (intri, extri):
        if not p.is_file():
            raise DataError(p, f"calibration file does not exist (EasyMocap's {intri.name} and {extri.name} go "
                               f"together)")
    fi, fe = _open_read(intri), _open_read(extri)
    try:
        _easymocap_names(fi, intri)
        out = []
        for name in _easymocap_names(fe, extri):
            where = f"camera {name!r}"
            K = _easymocap_matrix(fi, f"K_{name}", intri, where, ((3, 3),))
            if not np.allclose(K[2], (0.0, 0.0, 1.0)):
                raise DataError(intri, f"{where}: node 'K_{name}': bottom row is {K[2].tolist()}, a camera matrix "
                                       f"has [0, 0, 1]")
            d = _easymocap_matrix(fi, f"dist_{name}", intri, where, ((4,), (5,), (8,), (12,), (14,)), required=False)
            Rm = _easymocap_matrix(fe, f"Rot_{name}", extri, where, ((3, 3),), required=False)
            if Rm is None:
                rv = _easymocap_matrix(fe, f"R_{name}", extri, where, ((3,), (3, 3)))
                Rm, rkey = (cv2.Rodrigues(rv.reshape(3, 1))[0] if rv.size == 3 else _snap_rotation(rv)), f"R_{name}"
            else:
                Rm, rkey = _snap_rotation(Rm), f"Rot_{name}"
            t = _easymocap_matrix(fe, f"T_{name}", extri, where, ((3,),))
            hw = [_easymocap_matrix(fi, f"{k}_{name}", intri, where, ((1,),), required=False) for k in "WH"]
            size = None
            if all(v is not None for v in hw):
                w, h = (float(v[0]) for v in hw)
                if min(w, h) <= 0 or w != int(w) or h != int(h):
                    raise DataError(intri, f"{where}: nodes 'W_{name}' / 'H_{name}' must be positive whole numbers")
                size = (int(w), int(h))
            fields = {"K": f"{intri.name} node 'K_{name}'", "dist": f"{intri.name} node 'dist_{name}'",
                      "R": f"{extri.name} node '{rkey}'", "t": f"{extri.name} node 'T_{name}'"}
            out.append(RigEntry(name, name, K, np.zeros(5) if d is None else d.ravel(), Rm, t.ravel(), size, None,
                                where, f"{intri.name} nodes 'W_{name}' / 'H_{name}'", fields))
        return out
    finally:
        fi.release()
        fe.release()


# ------------------------------------------------------------------ reading


def read_rig_file(path: str | Path, strict: bool = True) -> list[RigEntry]:
    """Every camera of a rig calibration file, in the file's order.

    Parameters
    ----------
    path : str or path
        A ``.toml`` (Pose2Sim, anipose, FreeMoCap, Caliscope), EasyMocap ``intri.yml`` /
        ``extri.yml`` or ``.qca.txt`` (Qualisys) file.
    strict : bool
        Raise the first camera's error (else it is kept in its entry's ``error``).

    Returns
    -------
    list of RigEntry

    Raises
    ------
    DataError
        Naming the file, the camera and the field: unreadable file, missing field, a
        matrix of the wrong shape, NaN, a fisheye camera without four coefficients, no camera
        at all, two cameras of one name.
    """
    path = Path(path)
    pair = _easymocap_pair(path)
    if pair is None and not path.is_file():
        raise DataError(path, "calibration file does not exist")
    stamp = tuple(hashlib.sha1(p.read_bytes()).hexdigest() for p in (pair or (path,)) if p.is_file())
    entries = list(_parsed(str(path), stamp))
    if not entries:
        what = ("" if pair or path.name.lower().endswith(".qca.txt")
                else " (a table with 'matrix', 'distortions', 'rotation', 'translation')")
        raise DataError(path, f"holds no camera{what}")
    seen: dict[str, str] = {}
    for e in entries:
        if e.name in seen:
            raise DataError(path, f"{e.where}: camera name {e.name!r} is also {seen[e.name]}'s")
        seen[e.name] = e.where
    if strict:
        for e in entries:
            if e.error is not None:
                raise DataError(e.error.source, e.error.problem)     # a new one: the entry is cached
    return entries


@lru_cache(maxsize=8)
def _parsed(path: str, stamp: tuple) -> tuple[RigEntry, ...]:
    """A rig file's entries, parsed once per content (``stamp``: its files' SHA-1): ``import``
    reads one camera of it at a time."""
    p = Path(path)
    pair = _easymocap_pair(p)
    if pair is not None:
        return tuple(_read_easymocap(*pair))
    return tuple(_read_qca(p) if path.lower().endswith(".qca.txt") else _read_toml(p))


def _normal(name: str) -> str:
    """A camera name up to case, separators and leading zeros: ``Cam_01`` -> ``cam1``."""
    s = re.sub(r"[^0-9a-z]", "", name.lower())
    return re.sub(r"\d+", lambda m: str(int(m.group())), s)


def rig_entry(entries: list[RigEntry], name: str, path: str | Path, explicit: str | None = None) -> RigEntry:
    """The entry of a rig file that is camera ``name`` (or the one named ``explicit``).

    Exact table key or ``name`` first, then equal up to case, separators and leading zeros.

    Raises
    ------
    DataError
        Naming the file: no entry, or two, fit; the message lists the file's cameras.
    """
    want = explicit or name
    listed = ", ".join(sorted({e.name for e in entries} | {e.key for e in entries}, key=natural_key))
    for test in (lambda e: want in (e.key, e.name), lambda e: _normal(want) in (_normal(e.key), _normal(e.name))):
        hits = [e for e in entries if test(e)]
        if len(hits) == 1:
            return hits[0]
        if len(hits) > 1:
            raise DataError(path, f"camera {want!r}: {len(hits)} of its cameras fit ({', '.join(e.where for e in hits)}); "
                                  f"name one with calibration_name in the manifest")
        if explicit:
            break
    if explicit:
        raise DataError(path, f"camera {name!r}: field 'calibration_name' {explicit!r} is not among its cameras "
                              f"({listed})")
    raise DataError(path, f"camera {name!r} is not among its cameras ({listed}); name its entry with "
                          f"calibration_name in the manifest")


def _renamed(text: str, names: dict) -> str:
    for a, b in names.items():
        text = text.replace(a, b)
    return text


def read_rig_calibration(path: str | Path, name: str, n_frames: int | None = None, kind: str | None = None,
                         size: tuple | None = None, entry: str | None = None) -> CameraSequence:
    """One camera of a rig calibration file as a static camera sequence.

    Parameters
    ----------
    path : str or path
        A ``.toml`` or ``.qca.txt`` rig file (module docstring).
    name : str
        The camera's name (the result's), matched to the file's cameras (:func:`rig_entry`).
    n_frames : int, optional
        Frames to cover (the static camera repeated); default 1.
    kind : str, optional
        ``"static"`` (default) or ``"operator"``.
    size : (width, height), optional
        The footage's size: used when the file gives none, checked against it when it
        does (the allowance of :data:`~workbench.session.calibration_io.CODED_MARGIN_PX`).
    entry : str, optional
        The camera's name in the file, when it is not ``name``.

    Returns
    -------
    CameraSequence
        K (T, 3, 3) pixels, dist (T, 5), R (T, 3, 3), t (T, 3) in the file's units; ``meta``
        holds ``calibration_file``, ``calibration_name`` (the file's camera), ``units`` when
        the format fixes them, ``size_note`` when the footage is a macroblock short and
        ``fisheye`` (an :class:`~workbench.session.fisheye.Undistort`) for a fisheye camera:
        then the camera is the pinhole camera its images must be undistorted to.

    Raises
    ------
    DataError
        Naming the file, the camera and the field.
    """
    path = Path(path)
    e = rig_entry(read_rig_file(path, strict=False), name, path, entry)
    if e.error is not None:
        raise DataError(e.error.source, e.error.problem)
    if e.size is None and size is None:
        raise DataError(path, f"{e.where}: no image size ({e.size_field}) and the footage's is not known")
    note = None
    if size is not None:
        w, h = (None, None) if e.size is None else e.size
        rename = {"node 'image_width'": f"{e.where}: {e.size_field} (width)",
                  "node 'image_height'": f"{e.where}: {e.size_field} (height)"}
        try:
            W, H, note = _calibrated_size(path, w, h, size)
        except DataError as err:
            raise DataError(path, _renamed(err.problem, rename)) from None
        note = _renamed(note, rename) if note else None
    else:
        W, H = e.size
    ud = None
    if e.fisheye and e.K[0, 0] > 0 and e.K[1, 1] > 0:
        from workbench.session.fisheye import Undistort

        ud = Undistort.of(e.K, e.dist, (W, H))
        K, d = ud.K, np.zeros(5)
    else:
        K = e.K
        d = reduce_distortion(e.dist, e.K, (W, H), path, f"{e.where}: distortions") if e.K[0, 0] > 0 and \
            e.K[1, 1] > 0 else np.concatenate([e.dist, np.zeros(5)])[:5]
    cam = Camera(K, d, e.R, e.t, (W, H), name)
    try:
        cam.validate(str(path))
    except DataError as err:
        problem = err.problem
        for fld, key in e.fields.items():
            problem = problem.replace(f"field '{fld}'", f"{e.where}: {key}")
        raise DataError(path, problem) from None
    T = int(n_frames or 1)
    meta = {"calibration_file": path.name, "calibration_name": e.name}
    if e.units:
        meta["units"] = e.units
    if note:
        meta["size_note"] = note
    if ud is not None:
        meta["fisheye"] = ud
    return CameraSequence(name, kind or "static", np.repeat(K[None], T, 0), np.repeat(d[None], T, 0),
                          np.repeat(e.R[None], T, 0), np.repeat(e.t[None], T, 0), (W, H), meta=meta)


# ------------------------------------------------------------------ writing


def _toml_list(v) -> str:
    v = np.asarray(v, float)
    if v.ndim == 1:
        return "[ " + ", ".join(repr(float(x)) for x in v) + "]"
    return "[ " + ", ".join(_toml_list(r) for r in v) + "]"


def write_rig_toml(path: str | Path, cameras: list[CameraSequence]) -> Path:
    """Write static cameras as one rig TOML (Pose2Sim's and anipose's layout).

    Parameters
    ----------
    path : str or path
    cameras : list of CameraSequence
        Static: every frame the same (the first is written). Each camera's table key and
        ``name`` are its name; the distortion is the workbench's five terms; the
        translation is in the cameras' units.

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        A camera that moves (a rig file holds one pose per camera).
    """
    import cv2

    path = Path(path)
    out = []
    for cam in cameras:
        moving = cam.moving_fields(atol=1e-12)
        if moving:
            raise ValueError(f"camera {cam.name!r} moves (its {moving[0]} changes over the frames); a rig TOML holds "
                             f"static cameras (write it with write_opencv_calibration)")
        rvec = cv2.Rodrigues(np.asarray(cam.R[0], float))[0].ravel()
        key = '"' + cam.name.replace("\\", "\\\\").replace('"', '\\"') + '"'
        out += [f"[{key}]", f"name = {key}", f"size = [ {int(cam.size[0])}, {int(cam.size[1])}]",
                f"matrix = {_toml_list(cam.K[0])}", f"distortions = {_toml_list(cam.dist[0])}",
                f"rotation = {_toml_list(rvec)}", f"translation = {_toml_list(cam.t[0])}", "fisheye = false", ""]
    out += ["[metadata]", "adjusted = false", "error = 0.0", ""]
    path.write_text("\n".join(out), encoding="utf-8")
    return path
