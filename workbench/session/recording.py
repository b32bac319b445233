"""A user's own multi-camera recording in (:func:`import_recording`) and out (:func:`export_recording`).

A recording is a folder. Either it holds a manifest ``cameras.toml``::

    units = "mm"          # optional: m, cm or mm; else inferred from the rig's size, and said
    up = "-z"             # optional: the calibration axis that points up; else inferred
    ground = 0.0          # optional: the floor's coordinate on the up axis, calibration units
    rate_hz = 50          # optional; else read from the videos
    volume = [-5, 5, -4, 4, 2.5]   # optional: X0 X1 Y0 Y1 Z1, world metres; else inferred
    min_views = 3         # optional: cameras that must see the volume (default 3)
    image_size = [1920, 1080]      # optional: the session's image size (default the smallest)
    frames = 300                   # optional: the session's length (default: the cameras' common frames)
    calibration = "calibration/Calib.toml"   # optional: one rig file for the cameras that give none
    [[camera]]
    name = "cam1"
    footage = "cam1/video.avi"         # a video OpenCV reads, a glob of numbered images, or their folder
    plate = "cam1/background.avi"      # optional: the empty scene (video: median of its frames; or an image)
    calibration = "cam1/config.xml"    # OpenCV FileStorage (XML, YAML, JSON); a glob: one file per frame;
                                       # or a rig file (.toml, .qca.txt)
    calibration_name = "cam_0"         # optional: the camera's name in a rig file, when not "cam1"
    mattes = "cam1/mattes/*.png"       # optional: mattes instead of keying (every camera or none)
    kind = "operator"                  # optional: static or operator (default from the calibration)
    start = 12                         # optional: its footage frame that is the session's frame 0 (sync)

Cameras that did not start together are brought into step by ``start``: the session's frame
``t`` is footage frame ``start + t`` of each camera (and of its per-frame calibrations and
mattes, which go with its footage). The session then runs for ``frames`` frames, by default
as long as every camera has footage; without any ``start`` or ``frames`` every camera must
have the same number of frames.

A rig file is one calibration for several cameras: the TOML of Pose2Sim, anipose, FreeMoCap
and Caliscope, EasyMocap's ``intri.yml`` / ``extri.yml`` pair, or Qualisys's ``.qca.txt``
(:mod:`~workbench.session.rig_calibration`); each camera is found in it by name.

Without a manifest, either one subfolder per camera (the subfolder's name is the camera's)
holding one footage video (or numbered images, in the folder or in ``frames/``), an
optional plate (``background.*`` / ``plate.*``), one calibration file (or a
``calibration/`` folder of per-frame files) and optionally ``mattes/*.png``; or a
Pose2Sim-style project: the videos in ``videos/`` (or the folder itself), one per camera
and named by it (or EasyMocap's ``images/<camera>/`` folders of numbered images), one rig
file in ``calibration/`` (or the folder itself), optionally the plates in ``plates/`` (or
``background/``), named by camera too, and optionally mattes in ``mattes/<camera>/`` (or
``mask/``, ``masks/``: numbered PNGs, ZJU-MoCap's 0/1 masks too) for every camera. Anything ambiguous
(two candidate videos, two calibration files) is an error that says to write a manifest.
Relative paths in the manifest are relative to its folder.

Every file is checked before anything is written: every video frame decoded and counted,
every image header read, every calibration read and checked (focal > 0, a proper
rotation, the camera in front of the capture volume), all cameras the same number of
frames. The session is built in a temporary sibling folder and renamed into place: a
failure leaves nothing behind and names the file and field.

A session's cameras share one image size. Cameras whose footage differs from it (by
default the smallest width and height of the rig, :func:`~workbench.session.conform.common_size`;
``image_size`` or ``--image-size`` to choose) are scaled and centre-cropped to it, their
intrinsics with them (:class:`~workbench.session.conform.Conform`), and the import warns
with how much of each view is kept. Footage a few pixels smaller than its calibration's
``image_width`` / ``image_height`` (1080 against 1088) is read as that image cut at the
right and bottom (:data:`~workbench.session.calibration_io.CODED_MARGIN_PX`), also warned.

The session stores the footage as one Motion-JPEG video per camera
(:mod:`workbench.session.video`; a Motion-JPEG AVI is taken in as it is, anything else is
re-encoded), plates as ``plate_<camera>`` PNG products, the cameras in the world frame
(metres, z up, ground z = 0) and in ``meta``:

- ``world``: the similarity from the calibration frame (:class:`~workbench.session.world.WorldTransform`);
- ``capture_volume``: ``{"region": [[x0, x1], [y0, y1], [z0, z1]], "source": "given" | "inferred"}``,
  which ``reconstruct`` carves instead of the pitch;
- ``import``: the source, the files per camera, and what was inferred.

Examples
--------
>>> session, report = import_recording("recording/", "sessions/lab1")      # doctest: +SKIP
>>> report["units"], report["up"], report["volume"]                          # doctest: +SKIP
('mm', '-z', [[-3.1, 3.4], [-2.8, 2.9], [0.0, 2.5]])
"""

from __future__ import annotations

import glob as _glob
import re
import shutil
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from workbench.capture.camera import CameraSequence
from workbench.errors import DataError
from workbench.session.calibration_io import (
    CALIBRATION_EXTENSIONS,
    natural_key,
    read_calibration_frames,
    read_opencv_calibration,
    write_opencv_calibration,
)
from workbench.session.conform import Conform, common_size
from workbench.session.fisheye import Undistort
from workbench.session.matte_import import (
    _open_image,
    building_session,
    frame_numbered,
    read_frame,
    read_matte,
)
from workbench.session.rig_calibration import is_rig_file, read_rig_calibration
from workbench.session.store import check_new_session
from workbench.session.video import VideoWriters, video_product
from workbench.session.world import AXES, UNITS, capture_volume, infer_world

__all__ = ["import_recording", "export_recording", "read_manifest", "discover_cameras", "CameraSource",
           "MANIFEST", "VIDEO_EXTENSIONS", "IMAGE_EXTENSIONS", "plate_product", "session_plate"]

MANIFEST = "cameras.toml"
VIDEO_EXTENSIONS = (".avi", ".mp4", ".mov", ".mkv", ".m4v", ".mpg", ".mpeg", ".webm", ".wmv", ".mts", ".ts")
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
PLATE_STEMS = ("background", "plate")
PLATE_FRAMES = 25
"""Frames of a plate video whose per-pixel median is the plate."""

_TOP_KEYS = {"units", "up", "ground", "rate_hz", "volume", "min_views", "image_size", "frames", "calibration",
             "camera"}
_CAMERA_KEYS = {"name", "footage", "plate", "calibration", "calibration_name", "mattes", "kind", "start"}
PROJECT_FOLDERS = {"videos": ("videos", "."), "images": ("images",), "calibration": ("calibration", "."),
                   "plates": ("plates", "background"), "mattes": ("mattes", "mask", "masks")}
"""Where a Pose2Sim-style project (no camera subfolders) keeps its videos, rig file and plates."""


def plate_product(camera_name: str) -> str:
    """Name of the file product that holds a camera's background plate (PNG)."""
    return f"plate_{camera_name}"


def session_plate(session, camera) -> np.ndarray | None:
    """A camera's imported background plate, RGB (H, W, 3) uint8, or None when it has none.

    Parameters
    ----------
    session : Session
    camera : int or str
        Index or name.
    """
    import cv2

    name = session.camera_names[session.camera_index(camera)]
    if not session.has(plate_product(name)):
        return None
    path = session.file(plate_product(name))
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise DataError(path, f"plate of camera {name!r} is not a readable PNG")
    return np.ascontiguousarray(bgr[..., ::-1])


@dataclass
class CameraSource:
    """Where one camera's files are.

    Attributes
    ----------
    name : str
    footage : Path or list of Path
        A video file, or numbered images in frame order.
    calibration : Path or list of Path
        One file (static, or with a ``frames`` sequence; or a rig file), or one file per frame.
    plate : Path, optional
    mattes : list of Path, optional
    kind : str, optional
        'static' or 'operator'.
    where : str
        What to name in messages about the camera as a whole (its folder or manifest entry).
    calibration_name : str, optional
        The camera's name in a rig file, when it is not ``name``.
    start : int
        The footage frame that is the session's frame 0 (a sync offset).
    """

    name: str
    footage: Path | list
    calibration: Path | list
    plate: Path | None = None
    mattes: list | None = None
    kind: str | None = None
    where: str = ""
    calibration_name: str | None = None
    start: int = 0
    info: dict = field(default_factory=dict)


def _has_glob(text: str) -> bool:
    return any(ch in text for ch in "*?[")


def _numbered(paths: list[Path], what: str, where) -> list[Path]:
    """Numbered files in frame order; the numbers must be contiguous."""
    by = frame_numbered(paths, what)
    if not by:
        raise DataError(where, f"no {what} files")
    lo, hi = min(by), max(by)
    missing = [n for n in range(lo, hi + 1) if n not in by]
    if missing:
        raise DataError(where, f"{what} for frame {missing[0]} is missing (frames {lo}..{hi} are numbered; "
                               f"{len(missing)} missing in all)")
    return [by[n] for n in range(lo, hi + 1)]


def _images_in(folder: Path) -> list[Path]:
    return [p for p in folder.iterdir() if p.is_file() and not p.name.startswith(".")
            and p.suffix.lower() in IMAGE_EXTENSIONS and p.stem.lower() not in PLATE_STEMS]


def _resolve(root: Path, text: str, what: str, where: str, images: bool = False) -> Path | list:
    """A manifest path: a file, a glob (sorted by frame number), or (images) a folder."""
    if not isinstance(text, str) or not text:
        raise DataError(where, f"field '{what}' must be a path (a string)")
    if _has_glob(text):
        found = sorted((Path(p) for p in _glob.glob(str(root / text))), key=lambda p: natural_key(p.name))
        found = [p for p in found if p.is_file()]
        if not found:
            raise DataError(root / text, f"{what}: no file matches the pattern")
        return found
    p = root / text
    if not p.exists():
        raise DataError(p, f"{what} file does not exist ({where})")
    if p.is_dir():
        if not images:
            raise DataError(p, f"{what} is a folder; give a file or a glob such as '{text}/*'")
        return _images_in(p)
    return p


def read_manifest(source: str | Path) -> tuple[dict, list[CameraSource]]:
    """Read ``<source>/cameras.toml``: the top-level settings and one :class:`CameraSource` per camera.

    Raises
    ------
    DataError
        Naming the manifest and the field: a TOML syntax error, an unknown key (a typo),
        a missing ``footage`` or ``calibration``, a file that does not exist, two cameras
        of one name.
    """
    root = Path(source)
    path = root / MANIFEST
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise DataError(path, f"not valid TOML ({e})") from None
    unknown = set(doc) - _TOP_KEYS
    if unknown:
        raise DataError(path, f"unknown key(s) {', '.join(sorted(unknown))}; the keys are {', '.join(sorted(_TOP_KEYS))}")
    entries = doc.get("camera")
    if not isinstance(entries, list) or not entries:
        raise DataError(path, "no [[camera]] entries")
    rig = _resolve(root, doc["calibration"], "calibration", f"{path.name}: top level") if "calibration" in doc else None
    if isinstance(rig, list) or (rig is not None and not is_rig_file(rig)):
        raise DataError(path, "field 'calibration' (top level) must be one rig file (.toml or .qca.txt) holding "
                              "the cameras")
    cams, names = [], set()
    for i, e in enumerate(entries):
        where = f"{path.name}: [[camera]] {i + 1}"
        unknown = set(e) - _CAMERA_KEYS
        if unknown:
            raise DataError(path, f"[[camera]] {i + 1}: unknown key(s) {', '.join(sorted(unknown))}; the keys are "
                                  f"{', '.join(sorted(_CAMERA_KEYS))}")
        name = e.get("name")
        if not isinstance(name, str) or not name or "/" in name:
            raise DataError(path, f"[[camera]] {i + 1}: field 'name' must be a camera name (a string without '/')")
        if name in names:
            raise DataError(path, f"[[camera]] {i + 1}: field 'name': camera {name!r} appears twice")
        names.add(name)
        where = f"camera {name!r}, {path.name} [[camera]] {i + 1}"
        for key in ("footage", "calibration"):
            if key not in e and not (key == "calibration" and rig is not None):
                raise DataError(path, f"camera {name!r}: field '{key}' is missing")
        footage = _resolve(root, e["footage"], "footage", where, images=True)
        cal = _resolve(root, e["calibration"], "calibration", where) if "calibration" in e else rig
        cal_name = e.get("calibration_name")
        if cal_name is not None and (not isinstance(cal_name, str) or not cal_name):
            raise DataError(path, f"camera {name!r}: field 'calibration_name' must be a string")
        if cal_name is not None and (isinstance(cal, list) or not is_rig_file(cal)):
            raise DataError(path, f"camera {name!r}: field 'calibration_name' names a camera in a rig file "
                                  f"(.toml, .qca.txt), and its calibration is not one")
        plate = _resolve(root, e["plate"], "plate", where) if "plate" in e else None
        if isinstance(plate, list):
            raise DataError(path, f"camera {name!r}: field 'plate' must be one file (an image or a video)")
        mattes = _resolve(root, e["mattes"], "mattes", where, images=True) if "mattes" in e else None
        if mattes is not None and not isinstance(mattes, list):
            mattes = [mattes]
        kind = e.get("kind")
        if kind not in (None, "static", "operator"):
            raise DataError(path, f"camera {name!r}: field 'kind' must be 'static' or 'operator', got {kind!r}")
        start = e.get("start", 0)
        if not isinstance(start, int) or isinstance(start, bool) or start < 0:
            raise DataError(path, f"camera {name!r}: field 'start' must be a frame number >= 0, got {start!r}")
        cams.append(CameraSource(name, footage, cal, plate, mattes, kind, where=f"{path} (camera {name!r})",
                                 calibration_name=cal_name, start=start))
    settings = {k: v for k, v in doc.items() if k != "camera"}
    settings["_manifest"] = str(path)
    return settings, cams


def _rig_candidate(path: Path) -> bool:
    """Whether a file is a rig calibration to use: a ``.qca.txt``, or a ``.toml`` with a camera
    matrix (a project's other TOML files, such as Pose2Sim's ``Config.toml``, are not)."""
    if not path.is_file() or not is_rig_file(path) or path.name == MANIFEST:
        return False
    if path.stem.lower() == "intri":
        return False                         # EasyMocap's pair counts once, as its extri.yml
    if not path.name.lower().endswith(".toml"):
        return True
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return False
    return re.search(r"^\s*matrix\s*=", text, re.M) is not None


def _project_cameras(root: Path, hint: str) -> list[CameraSource] | None:
    """The cameras of a Pose2Sim-style project (:data:`PROJECT_FOLDERS`), or None when there is
    no rig file in ``calibration/`` or the folder."""
    rigs = []
    for d in PROJECT_FOLDERS["calibration"]:
        if (root / d).is_dir():
            rigs += sorted((p for p in (root / d).iterdir() if _rig_candidate(p)), key=lambda p: natural_key(p.name))
    if not rigs:
        return None
    if len(rigs) > 1:
        raise DataError(root, f"{len(rigs)} rig calibration files ({', '.join(str(p.relative_to(root)) for p in rigs)}); "
                              f"{hint}, or move all but one away")
    videos: list[Path] = []
    for d in PROJECT_FOLDERS["videos"]:
        if (root / d).is_dir():
            videos = sorted((p for p in (root / d).iterdir() if p.is_file() and not p.name.startswith(".")
                             and p.suffix.lower() in VIDEO_EXTENSIONS and p.stem.lower() not in PLATE_STEMS),
                            key=lambda p: natural_key(p.name))
            if videos:
                break
    footage: list = [(v.stem, v) for v in videos]
    if not videos:
        # EasyMocap's images/<camera>/000000.jpg ...
        for d in PROJECT_FOLDERS["images"]:
            if (root / d).is_dir():
                footage = [(sub.name, _images_in(sub)) for sub in sorted((root / d).iterdir(), key=lambda p:
                                                                         natural_key(p.name))
                           if sub.is_dir() and not sub.name.startswith(".") and _images_in(sub)]
    if not footage:
        raise DataError(root, f"a rig calibration ({rigs[0].relative_to(root)}) but no videos in "
                              f"{' or '.join(d + '/' for d in PROJECT_FOLDERS['videos'] if d != '.')} or the folder, "
                              f"and no {PROJECT_FOLDERS['images'][0]}/<camera>/ folders of numbered images")
    stems = [name for name, _ in footage]
    twice = sorted({s for s in stems if stems.count(s) > 1})
    if twice:
        raise DataError(root, f"camera {twice[0]!r}: two candidate videos "
                              f"({', '.join(v.name for v in videos if v.stem == twice[0])}); {hint}")
    plates: dict[str, Path] = {}
    for d in PROJECT_FOLDERS["plates"]:
        if (root / d).is_dir():
            for p in sorted((root / d).iterdir(), key=lambda p: natural_key(p.name)):
                if p.is_file() and p.stem in stems and p.suffix.lower() in VIDEO_EXTENSIONS + IMAGE_EXTENSIONS:
                    if p.stem in plates:
                        raise DataError(root, f"camera {p.stem!r}: two candidate plates ({plates[p.stem].name}, "
                                              f"{p.name}); {hint}")
                    plates[p.stem] = p
    mattes: dict[str, list] = {}
    for d in PROJECT_FOLDERS["mattes"]:
        if (root / d).is_dir():
            for name in stems:
                pngs = [p for p in (root / d / name).glob("*.png")] if (root / d / name).is_dir() else []
                if pngs:
                    mattes[name] = pngs
            if mattes:
                missing = [n for n in stems if n not in mattes]
                if missing:
                    raise DataError(root / d, f"mattes (PNG) for camera {next(iter(mattes))!r} but not for camera "
                                              f"{missing[0]!r} ({d}/{missing[0]}/); give mattes for every camera or "
                                              f"for none (then the footage is keyed)")
                break
    return [CameraSource(name, f, rigs[0], plates.get(name), mattes.get(name),
                         where=str(f if isinstance(f, Path) else f[0].parent)) for name, f in footage]


def discover_cameras(source: str | Path) -> list[CameraSource]:
    """Find the cameras of a recording without a manifest.

    A Pose2Sim-style project when there is a rig file in ``calibration/`` or the folder
    (:data:`PROJECT_FOLDERS`: one camera per video, named by it), else one subfolder per camera.

    Raises
    ------
    DataError
        Naming the folder: two candidate videos (or a video and numbered images), two
        calibration files, two plates, footage without a calibration or the reverse, no
        camera folder at all. Each says to write a ``cameras.toml`` manifest where that helps.
    """
    root = Path(source)
    hint = f"write a {MANIFEST} manifest in {root} that names each camera's files (see `workbench import --help`)"
    project = _project_cameras(root, hint)
    if project is not None:
        return project
    cams = []
    for sub in sorted((p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")),
                      key=lambda p: natural_key(p.name)):
        files = [p for p in sub.iterdir() if p.is_file() and not p.name.startswith(".")]
        plates = [p for p in files if p.stem.lower() in PLATE_STEMS
                  and p.suffix.lower() in VIDEO_EXTENSIONS + IMAGE_EXTENSIONS]
        videos = [p for p in files if p.suffix.lower() in VIDEO_EXTENSIONS and p not in plates]
        images = _images_in(sub)
        for d in ("frames", "images"):
            if (sub / d).is_dir() and _images_in(sub / d):
                if images:
                    raise DataError(sub, f"numbered images both in the folder and in {d}/: {hint}")
                images = _images_in(sub / d)
        cals = [p for p in files if p.suffix.lower() in CALIBRATION_EXTENSIONS or _rig_candidate(p)]
        per_frame = sub / "calibration"
        if per_frame.is_dir():
            cal_frames = sorted((p for p in per_frame.iterdir() if p.suffix.lower() in CALIBRATION_EXTENSIONS),
                                key=lambda p: natural_key(p.name))
            if cal_frames:
                if cals:
                    raise DataError(sub, f"both a calibration file ({cals[0].name}) and a calibration/ folder: {hint}")
                cals = [cal_frames]
        candidates = [p.name for p in videos] + ([f"{len(images)} numbered images"] if images else [])
        if not candidates and not cals:
            continue                                       # not a camera folder
        if len(candidates) > 1:
            raise DataError(sub, f"camera {sub.name!r}: {len(candidates)} candidate videos ({', '.join(candidates)}); "
                                 f"{hint}")
        if not candidates:
            raise DataError(sub, f"camera {sub.name!r}: no footage (a video {', '.join(VIDEO_EXTENSIONS[:4])} ... or "
                                 f"numbered images) next to its calibration")
        if not cals:
            raise DataError(sub, f"camera {sub.name!r}: calibration is missing (one OpenCV FileStorage file "
                                 f"{', '.join(CALIBRATION_EXTENSIONS)} in the folder, or a calibration/ folder of "
                                 f"per-frame files)")
        if len(cals) > 1:
            raise DataError(sub, f"camera {sub.name!r}: {len(cals)} candidate calibration files "
                                 f"({', '.join(p.name for p in cals)}); {hint}")
        if len(plates) > 1:
            raise DataError(sub, f"camera {sub.name!r}: {len(plates)} candidate plates "
                                 f"({', '.join(p.name for p in plates)}); {hint}")
        mattes = None
        if (sub / "mattes").is_dir():
            mattes = [p for p in (sub / "mattes").iterdir() if p.suffix.lower() == ".png"] or None
        cams.append(CameraSource(sub.name, videos[0] if videos else images, cals[0],
                                 plates[0] if plates else None, mattes, where=str(sub)))
    if not cams:
        raise DataError(root, f"no camera folders (one subfolder per camera with its footage and calibration) "
                              f"and no {MANIFEST}")
    return cams


# ------------------------------------------------------------------ checking the files


def _probe_video(path: Path, decode: bool = True) -> dict:
    """Open a video and decode every frame: ``{"frames", "size", "fps", "fourcc", "header_frames"}``."""
    import cv2

    if not path.is_file():
        raise DataError(path, "video file does not exist")
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    try:
        if not cap.isOpened():
            raise DataError(path, "not a video OpenCV can read (cannot open it: damaged, or an unknown format)")
        size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        fourcc = int(cap.get(cv2.CAP_PROP_FOURCC))
        header = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        n = 0
        if decode:
            ok, img = cap.read()
            if not ok:
                raise DataError(path, "no frame of the video can be decoded (damaged or truncated)")
            if (img.shape[1], img.shape[0]) != size:
                size = (img.shape[1], img.shape[0])
            n = 1
            while cap.grab():
                n += 1
            if header > 0 and n < header:
                raise DataError(path, f"frame {n} of the {header} the video's header announces cannot be decoded "
                                      f"(damaged or truncated)")
    finally:
        cap.release()
    if min(size) <= 0:
        raise DataError(path, "the video reports no image size")
    fourcc_text = "".join(chr((fourcc >> (8 * i)) & 0xFF) for i in range(4))
    return {"frames": n, "size": size, "fps": fps, "fourcc": fourcc_text, "header_frames": header}


def _probe_images(paths: list[Path], what: str, where) -> dict:
    """Check every image header (one size): ``{"frames", "size", "files"}``."""
    files = _numbered(paths, what, where)
    size = None
    for p in files:
        with _open_image(p, png_only=False) as im:
            if size is None:
                size = tuple(im.size)
            elif tuple(im.size) != size:
                raise DataError(p, f"{what} is {im.size[0]}x{im.size[1]} pixels, {files[0].name} is {size[0]}x{size[1]}")
    return {"frames": len(files), "size": size, "fps": 0.0, "files": files}


def _probe_plate(path: Path) -> dict:
    if path.suffix.lower() in VIDEO_EXTENSIONS:
        return dict(_probe_video(path), kind="video")
    with _open_image(path, png_only=False) as im:
        size = tuple(im.size)
        try:
            im.load()
        except Exception as e:  # noqa: BLE001
            raise DataError(path, f"damaged or truncated image ({e})") from None
    return {"frames": 1, "size": size, "kind": "image"}


def _probe_footage(src: CameraSource) -> dict:
    """Decode (video) or read the headers of (images) one camera's footage."""
    if isinstance(src.footage, list):
        info = _probe_images(src.footage, "footage image", src.where)
        src.footage = info["files"]
        return info
    return _probe_video(src.footage)


def _check_camera(src: CameraSource, footage: dict) -> tuple[CameraSequence, dict]:
    """Check one camera's calibration, plate and mattes; its calibration in the calibration frame."""
    info: dict = {"footage": footage}
    n, size = info["footage"]["frames"], info["footage"]["size"]
    if isinstance(src.calibration, list) and len(src.calibration) == 1 and n > 1:
        src.calibration = src.calibration[0]          # a glob that names one file: a static camera
    if isinstance(src.calibration, list):
        cam = read_calibration_frames(src.calibration, n_frames=n, name=src.name, size=size,
                                      where=src.calibration[0].parent)
        cam.meta["calibration_file"] = str(src.calibration[0].parent)
    elif is_rig_file(src.calibration):
        cam = read_rig_calibration(src.calibration, src.name, n_frames=n, kind=src.kind, size=size,
                                   entry=src.calibration_name)
        cam.meta["calibration_file"] = str(src.calibration)
    else:
        cam = read_opencv_calibration(src.calibration, n_frames=n, name=src.name, kind=src.kind, size=size)
        cam.meta["calibration_file"] = str(src.calibration)
    if src.kind is not None:
        cam.kind = src.kind
    if src.plate is not None:
        info["plate"] = _probe_plate(src.plate)
        if tuple(info["plate"]["size"]) != tuple(size):
            w, h = info["plate"]["size"]
            raise DataError(src.plate, f"plate is {w}x{h} pixels but camera {src.name!r}'s footage is {size[0]}x{size[1]}")
    if src.mattes is not None:
        info["mattes"] = _probe_images(src.mattes, "matte", src.where)
        src.mattes = info["mattes"]["files"]
        if info["mattes"]["frames"] != n:
            raise DataError(src.mattes[0].parent, f"camera {src.name!r}: {info['mattes']['frames']} mattes but "
                                                  f"{n} footage frames")
        if tuple(info["mattes"]["size"]) != tuple(size):
            w, h = info["mattes"]["size"]
            raise DataError(src.mattes[0], f"matte is {w}x{h} pixels but the footage is {size[0]}x{size[1]}")
    return cam, info


def _footage_name(src: CameraSource) -> str:
    return str(src.footage[0].parent) + f"/ ({len(src.footage)} images)" if isinstance(src.footage, list) else str(src.footage)


def _in_front(cam: CameraSequence, region, source) -> None:
    """The camera must see part of the volume (in front of it, in the image) in every frame."""
    (x0, x1), (y0, y1), (z0, z1) = region
    g = np.stack(np.meshgrid(np.linspace(x0, x1, 21), np.linspace(y0, y1, 21), np.linspace(z0, z1, 3),
                             indexing="ij"), -1).reshape(-1, 3)
    frames = range(len(cam)) if cam.kind != "static" else [0]
    for f in frames:
        c = cam.at(f)
        uv, depth = c.project(g)
        if not np.any(depth > 0):
            raise DataError(source, f"camera {cam.name!r} (frame {f}): the capture volume is behind the camera "
                                    f"(nodes 'R' and 'T' must be the world-to-camera pose, x_cam = R X + T, "
                                    f"not the camera's position and orientation)")
        if not np.any(c.in_image(uv, depth)):
            raise DataError(source, f"camera {cam.name!r} (frame {f}): sees none of the capture volume "
                                    f"x {x0:.2f}..{x1:.2f}, y {y0:.2f}..{y1:.2f}, z {z0:.2f}..{z1:.2f} m "
                                    f"(check nodes 'R' and 'T', the up axis and the units)")


def _parse_volume(v, where) -> tuple:
    try:
        x0, x1, y0, y1, z1 = (float(a) for a in v)
    except (TypeError, ValueError):
        raise DataError(where, f"volume must be 5 numbers X0 X1 Y0 Y1 Z1 (metres), got {v!r}") from None
    if not (x1 > x0 and y1 > y0 and z1 > 0):
        raise DataError(where, f"volume {v!r}: needs X1 > X0, Y1 > Y0 and Z1 > 0 (metres)")
    return ((x0, x1), (y0, y1), (0.0, z1))


def _session_frames(sources: list[CameraSource], infos: list[dict], frames, where, notes: list[dict]) -> int:
    """The session's length: ``frames`` when given, else the frames every camera has from its
    ``start`` on; with neither ``frames`` nor a ``start`` every camera must have as many."""
    have = [i["footage"]["frames"] - s.start for s, i in zip(sources, infos)]
    for src, info, n in zip(sources, infos, have):
        if n <= 0:
            raise DataError(_footage_name(src), f"camera {src.name!r}: field 'start' is {src.start} but its footage has "
                                                f"{info['footage']['frames']} frames")
    if frames is None and not any(s.start for s in sources):
        for src, info in zip(sources, infos):
            if info["footage"]["frames"] != infos[0]["footage"]["frames"]:
                raise DataError(_footage_name(src), f"camera {src.name!r} has {info['footage']['frames']} frames but "
                                                    f"camera {sources[0].name!r} has {infos[0]['footage']['frames']} "
                                                    f"({_footage_name(sources[0])}); the cameras must cover the same "
                                                    f"frames: trim them to one range, or give each camera's 'start' "
                                                    f"(its frame that is the session's first) and the session's "
                                                    f"'frames' in {MANIFEST}")
        return have[0]
    if frames is not None and (not isinstance(frames, int) or isinstance(frames, bool) or frames <= 0):
        raise DataError(where, f"field 'frames' must be a positive whole number, got {frames!r}")
    T = int(frames) if frames is not None else min(have)
    for src, n in zip(sources, have):
        if n < T:
            raise DataError(_footage_name(src), f"camera {src.name!r} has {n} frames from its start ({src.start}) on, "
                                                f"fewer than the session's {T} ('frames')")
    if frames is None:
        short = [s.name for s, n in zip(sources, have) if n == T]
        notes.append({"what": "frames", "value": T, "warning": False,
                      "why": f"the frames every camera has from its start on (camera {short[0]!r} ends first)"})
    return T


def _in_step(cam: CameraSequence, src: CameraSource, T: int) -> CameraSequence:
    """A camera's calibration over the session's frames: its frames ``start`` .. ``start + T - 1``;
    its mattes likewise."""
    if src.mattes is not None:
        src.mattes = src.mattes[src.start:src.start + T]
    if src.start == 0 and len(cam) == T:
        return cam
    sl = slice(src.start, src.start + T)
    return CameraSequence(cam.name, cam.kind, cam.K[sl], cam.dist[sl], cam.R[sl], cam.t[sl], cam.size, meta=cam.meta)


def _format_units(cams: list[CameraSequence], units: str | None, notes: list[dict]) -> str | None:
    """The calibration units: those given, else those the calibration format fixes (a
    Qualisys file's millimetres) when every camera's file fixes the same, else None (inferred).
    A given unit that a format contradicts is warned, and the given one is used."""
    fixed = {c.meta.pop("units", None) for c in cams}
    if len(fixed) != 1 or None in fixed:
        return units
    (u,) = fixed
    if units is None:
        notes.append({"what": "units", "value": u, "warning": False,
                      "why": f"fixed by the calibration format ({cams[0].meta.get('calibration_file')})"})
        return u
    if units != u:
        notes.append({"what": "units", "value": units, "warning": True,
                      "why": f"given, but the calibration format's are {u} ({cams[0].meta.get('calibration_file')})"})
    return units


def _note_line(n: dict) -> str:
    """One line of the import's log for a note: what was inferred (and why), or a warning's sentence."""
    text = n["why"] if n["what"] in ("pose", "image size", "plate") else f"{n['what']} inferred: {n['value']} ({n['why']})"
    return ("warning: " if n["warning"] else "") + text


def _conform_record(cf: Conform) -> dict:
    """``{"conformed": {"from", "scale", "crop", "kept"}}`` for a camera brought to the session's
    image size (the session's ``meta["import"]`` and the report), ``{}`` for one kept as it is."""
    if cf.identity:
        return {}
    return {"conformed": {"from": list(cf.source), "scale": list(cf.scale), "crop": list(cf.offset), "kept": cf.kept}}


def _parse_image_size(v, where) -> tuple[int, int]:
    """``image_size``: [width, height] (a manifest's list or ``--image-size WxH``'s pair), pixels."""
    try:
        w, h = (int(a) for a in v)
        ok = all(float(a) == int(a) for a in v) and w > 0 and h > 0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise DataError(where, f"field 'image_size' must be two positive whole numbers [width, height], got {v!r}")
    return w, h


# ------------------------------------------------------------------ writing


def _median_plate(path: Path, n_frames: int) -> np.ndarray:
    """RGB (H, W, 3) uint8: the per-pixel median of up to PLATE_FRAMES frames spread over a video."""
    import cv2

    keep = set(np.linspace(0, n_frames - 1, min(PLATE_FRAMES, n_frames)).round().astype(int).tolist())
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    frames = []
    try:
        for t in range(n_frames):
            ok = cap.grab()
            if not ok:
                break
            if t in keep:
                ok, bgr = cap.retrieve()
                if ok:
                    frames.append(bgr)
    finally:
        cap.release()
    if not frames:
        raise DataError(path, "no frame of the plate video can be decoded")
    return cv2.cvtColor(np.median(np.stack(frames), axis=0).astype(np.uint8), cv2.COLOR_BGR2RGB)


def png_bytes(rgb: np.ndarray) -> bytes:
    """An RGB (H, W, 3) uint8 image as PNG bytes."""
    import cv2

    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


@dataclass(frozen=True)
class _ImageMap:
    """A camera's images on their way into the session: undistorted (a fisheye camera,
    :class:`~workbench.session.fisheye.Undistort`), then conformed to the session's size."""

    conform: Conform
    undistort: Undistort | None = None

    @property
    def identity(self) -> bool:
        return self.undistort is None and self.conform.identity

    @property
    def source(self) -> tuple:
        return self.conform.source

    @property
    def size(self) -> tuple:
        return self.conform.size

    def image(self, img: np.ndarray) -> np.ndarray:
        return self.conform.image(img if self.undistort is None else self.undistort.image(img))

    def matte(self, m: np.ndarray) -> np.ndarray:
        return self.conform.matte(m if self.undistort is None else self.undistort.matte(m))


def _store_footage(session, src: CameraSource, info: dict, rate_hz: float, workdir: Path,
                   conform: _ImageMap | Conform | None = None, frames: int | None = None) -> str:
    """Put ``frames`` frames of one camera's footage from its ``start`` on (default all of them)
    into the session as its video product (through ``conform`` when it changes the images);
    return how."""
    import cv2

    fi = info["footage"]
    conform = conform or Conform.to(fi["size"], fi["size"])
    T = fi["frames"] - src.start if frames is None else int(frames)
    copy, how = _footage_how(src, fi, conform, T)
    if copy:
        session.put_file(video_product(src.name), src.footage, suffix=".avi")
        return how
    w = VideoWriters(workdir, [src.name], conform.size, rate_hz)
    try:
        if isinstance(src.footage, list):
            for p in src.footage[src.start:src.start + T]:
                w.write(conform.image(read_frame(p, fi["size"]))[None])
        else:
            cap = cv2.VideoCapture(str(src.footage), cv2.CAP_FFMPEG)
            try:
                for t in range(src.start + T):
                    ok, bgr = cap.read() if t >= src.start else (cap.grab(), None)
                    if not ok:
                        raise DataError(src.footage, f"frame {t} cannot be decoded (it could when checked)")
                    if bgr is not None:
                        w.write(conform.image(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))[None])
            finally:
                cap.release()
    finally:
        paths = w.close()
    session.put_file(video_product(src.name), paths[0], suffix=".avi")
    paths[0].unlink(missing_ok=True)
    return how


def _footage_how(src: CameraSource, fi: dict, conform, T: int) -> tuple[bool, str]:
    """Whether a camera's footage goes into the session as it is (a Motion-JPEG AVI of the
    session's frames that no map changes), and the sentence that says how it goes in."""
    whole = src.start == 0 and T == fi["frames"]
    if (not isinstance(src.footage, list) and src.footage.suffix.lower() == ".avi" and fi["fourcc"] == "MJPG"
            and fi["header_frames"] == fi["frames"] and conform.identity and whole):
        return True, "copied (Motion-JPEG)"
    return False, ("re-encoded as Motion-JPEG" + ("" if whole else f", frames {src.start}..{src.start + T - 1}")
                   + (", undistorted (fisheye)" if getattr(conform, "undistort", None) is not None else "")
                   + ("" if tuple(conform.size) == tuple(fi["size"]) else
                      f" at {conform.size[0]}x{conform.size[1]} (from {fi['size'][0]}x{fi['size'][1]})"))


def import_recording(source: str | Path, session_path: str | Path, *, units: str | None = None,
                     up: str | None = None, ground: float | None = None, volume=None,
                     rate_hz: float | None = None, min_views: int | None = None, height: float = 2.5,
                     image_size=None, frames: int | None = None, name: str | None = None, overwrite: bool = False,
                     log=None, dry_run: bool = False):
    """Make a session from a recording folder: footage, plates, calibrations (layout above).

    Parameters
    ----------
    source : str or path
        The recording folder (with or without ``cameras.toml``).
    session_path : str or path
        The new session; must not exist or be empty (or be a session, with ``overwrite``).
    units : {'m', 'cm', 'mm'}, optional
        Calibration units; overrides the manifest; else inferred (and warned).
    up : str, optional
        Calibration axis that points up (``z``, ``-z``, ``x``, ...); else inferred.
    ground : float, optional
        The floor's coordinate on the up axis (calibration units); default the
        calibration plane.
    volume : sequence of 5 floats, optional
        ``X0 X1 Y0 Y1 Z1`` in world metres; else inferred (:func:`~workbench.session.world.capture_volume`).
    rate_hz : float, optional
        Else the manifest's, else the videos', else 25.
    min_views : int, optional
        Cameras that must see the inferred volume (default the manifest's, else 3).
    height : float
        Height of the inferred volume, metres.
    image_size : (width, height), optional
        The session's image size; overrides the manifest's; default the smallest width and
        height of the cameras'. Cameras of another size are scaled and centre-cropped to it.
    frames : int, optional
        The session's length; overrides the manifest's; default the frames every camera has
        from its ``start`` on.
    name : str, optional
        Session name (default the folder's).
    overwrite : bool
    log : callable, optional
        Called with one line per note (what was inferred, warnings).
    dry_run : bool
        Check every file and infer everything, then stop before writing: the session is
        None, the report says what the import would do (``dry_run`` True); ``session_path``
        is not looked at.

    Returns
    -------
    session : Session
    report : dict
        ``cameras``, ``frames``, ``image_size``, ``units``, ``up``, ``volume`` (metres),
        ``rate_hz``, ``inferred`` (list of notes), ``warnings``, ``footage`` per camera,
        ``conformed`` (per camera brought to ``image_size``: its own size, scale, crop, the
        fraction of its view kept).

    Raises
    ------
    DataError
        Naming the file and field at fault; nothing is written then.
    """
    from workbench.session.model import create_session, open_session

    source = Path(source)
    session_path = Path(session_path)
    log = log or (lambda line: None)
    if not source.is_dir():
        raise DataError(source, "recording folder does not exist")
    if not dry_run:
        check_new_session(session_path, overwrite)
    if (source / MANIFEST).is_file():
        settings, sources = read_manifest(source)
    else:
        settings, sources = {}, discover_cameras(source)
    where = settings.get("_manifest", str(source))
    units = units or settings.get("units")
    if units is not None and units not in UNITS:
        raise DataError(where, f"field 'units' must be one of {', '.join(UNITS)}, got {units!r}")
    up = up or settings.get("up")
    if up is not None and up not in AXES:
        raise DataError(where, f"field 'up' must be one of {', '.join(AXES)}, got {up!r}")
    ground = ground if ground is not None else settings.get("ground")
    if ground is not None and not isinstance(ground, (int, float)):
        raise DataError(where, f"field 'ground' must be a number, got {ground!r}")
    volume = volume if volume is not None else settings.get("volume")
    min_views = int(min_views or settings.get("min_views", 3))
    # 1. every file: the footage first (frame counts, sizes), then calibrations, plates, mattes
    infos = [{"footage": _probe_footage(src)} for src in sources]
    notes: list[dict] = []
    T = _session_frames(sources, infos, frames if frames is not None else settings.get("frames"), where, notes)
    cams, undistorts = [], []
    for i, src in enumerate(sources):
        cam, infos[i] = _check_camera(src, infos[i]["footage"])
        cam = _in_step(cam, src, T)
        note = cam.meta.pop("size_note", None)
        if note:
            notes.append({"what": "image size", "value": cam.name, "warning": True, "why": note})
        ud = cam.meta.pop("fisheye", None)
        if ud is not None:
            notes.append({"what": "lens", "value": cam.name, "warning": False,
                          "why": f"camera {cam.name!r} has a fisheye lens ({cam.meta.get('calibration_file')}): its "
                                 f"footage, plate and mattes are undistorted to a pinhole camera of focal "
                                 f"{ud.K[0, 0]:.1f} px (from {ud.K_fisheye[0, 0]:.1f}), the corners of its view cut"})
        undistorts.append(ud)
        cams.append(cam)
    units = _format_units(cams, units, notes)
    # one image size: the cameras of another size scaled and centre-cropped to it
    if image_size is not None:
        size = _parse_image_size(image_size, "--image-size (image_size=)")
    elif settings.get("image_size") is not None:
        size = _parse_image_size(settings["image_size"], where)
    else:
        size = common_size([i["footage"]["size"] for i in infos])
    conforms = [Conform.to(i["footage"]["size"], size) for i in infos]
    for i, (cf, src) in enumerate(zip(conforms, sources)):
        if not cf.identity:
            cams[i] = cf.camera(cams[i])
            (sx, sy), (ox, oy) = cf.scale, cf.offset
            notes.append({"what": "image size", "value": src.name, "warning": True,
                          "why": f"camera {src.name!r}: its footage is {cf.source[0]}x{cf.source[1]} pixels and the "
                                 f"session's {size[0]}x{size[1]}: scaled by {sx:.4g} x {sy:.4g} and cropped at "
                                 f"({ox}, {oy}), {cf.kept:.1%} of its view kept, its intrinsics with it"})
    have_mattes = [s.mattes is not None for s in sources]
    if any(have_mattes) and not all(have_mattes):
        miss = sources[have_mattes.index(False)]
        raise DataError(miss.where, f"camera {miss.name!r} has no mattes but camera "
                                    f"{sources[have_mattes.index(True)].name!r} has; give mattes for every camera "
                                    f"or for none (then the footage is keyed)")
    if rate_hz is None:
        rate_hz = settings.get("rate_hz")
    if rate_hz is None:
        rates = [i["footage"]["fps"] for i in infos if i["footage"].get("fps", 0) > 0]
        if rates:
            rate_hz = float(np.median(rates))
            notes.append({"what": "rate_hz", "value": rate_hz, "why": "the videos' frame rate", "warning": False})
            if max(rates) - min(rates) > 0.01 * rate_hz:
                notes.append({"what": "rate_hz", "value": rate_hz, "warning": True,
                              "why": f"the videos disagree on the frame rate ({min(rates):g}..{max(rates):g} Hz)"})
        else:
            rate_hz = 25.0
            notes.append({"what": "rate_hz", "value": 25.0, "warning": True,
                          "why": "image sequences carry no frame rate; pass --rate"})
    rate_hz = float(rate_hz)
    if not rate_hz > 0:
        raise DataError(where, f"field 'rate_hz' must be positive, got {rate_hz}")
    # 2. the world frame, the volume, calibration sanity
    world, inferred = infer_world(cams, units=units, up=up, ground=ground)
    notes = inferred + notes
    world_cams = [world.apply_camera(c) for c in cams]
    if volume is not None:
        region = _parse_volume(volume, where)
        vol_info = {"source": "given"}
    else:
        try:
            region, vol_info = capture_volume(world_cams, min_views=min_views, height=height)
        except DataError as e:
            for n in notes:
                log(_note_line(n))
            raise DataError(where, e.problem) from None
        vol_info["source"] = "inferred"
        (x0, x1), (y0, y1), (_, z1) = region
        notes.append({"what": "volume", "value": [x0, x1, y0, y1, z1], "warning": False,
                      "why": f"the ground seen by at least {min_views} cameras ({vol_info['area_m2']:.4g} m^2), "
                             f"up to {z1:g} m"})
    for cam, src in zip(world_cams, sources):
        _in_front(cam, region, cam.meta.get("calibration_file", src.where))
        image_up = float(-cam.R[:, 1, 2].mean())        # world z of the image's up direction
        if image_up < 0:
            notes.append({"what": "pose", "value": cam.name, "warning": True,
                          "why": f"camera {cam.name!r} is upside down in the world frame (its image up points "
                                 f"{-image_up:.2f} down): {cam.meta.get('calibration_file')} may hold the "
                                 f"camera-to-world pose; the workbench reads world-to-camera, x_cam = R X + T"})
    bare = [src.name for src, cam in zip(sources, world_cams) if cam.kind == "static" and src.plate is None]
    if bare:
        notes.append({"what": "plate", "value": bare, "warning": False,
                      "why": f"static camera{'s' if len(bare) > 1 else ''} {', '.join(bare)} without a plate: the "
                             f"keying takes the temporal median of frames spread over the footage, and whoever "
                             f"stays in place for most of it goes into the plate and is keyed in part; give a "
                             f"picture or clip of the empty scene as the camera's plate"})
    for n in notes:
        log(_note_line(n))
    maps = [_ImageMap(cf, ud) for cf, ud in zip(conforms, undistorts)]
    if dry_run:
        plan = {src.name: _footage_how(src, info["footage"], m, T)[1] for src, info, m in zip(sources, infos, maps)}
        return None, _import_report(None, world_cams, T, size, world, region, vol_info, rate_hz, have_mattes,
                                    sources, plan, notes, conforms)
    # 3. write
    meta = {"import": {"source": str(source.resolve()), "manifest": "_manifest" in settings,
                       "cameras": {s.name: {"footage": _footage_name(s), "calibration": cam.meta.get("calibration_file"),
                                            "plate": str(s.plate) if s.plate else None, "start": s.start,
                                            "mattes": bool(s.mattes), **_conform_record(cf),
                                            **({"fisheye": ud.as_dict()} if ud is not None else {})}
                                   for s, cam, cf, ud in zip(sources, cams, conforms, undistorts)},
                       "inferred": notes},
            "world": world.as_dict(),
            "capture_volume": {"region": [list(r) for r in region], "min_views": min_views, **vol_info}}
    footage_how = {}
    with building_session(session_path) as tmp:
        s = create_session(tmp, world_cams, name=name or session_path.name, rate_hz=rate_hz, n_frames=T, meta=meta)
        work = tmp / ".import-work"
        work.mkdir()
        for src, info, cf in zip(sources, infos, maps):
            footage_how[src.name] = _store_footage(s, src, info, rate_hz, work, cf, T)
            if src.plate is not None:
                if info["plate"]["kind"] == "video":
                    rgb = _median_plate(src.plate, info["plate"]["frames"])
                else:
                    rgb = read_frame(src.plate, cf.source)
                s.put_file(plate_product(src.name), png_bytes(cf.image(rgb)), suffix=".png")
        shutil.rmtree(work, ignore_errors=True)
        if all(have_mattes):
            W, H = size
            with s.writer("mattes", (T, len(sources), H, W), np.uint8) as w:
                for t in range(T):
                    w[t] = np.stack([cf.matte(read_matte(src.mattes[src.start + t], cf.source))
                                     for src, cf in zip(sources, maps)])
    session = open_session(session_path)
    return session, _import_report(session_path, world_cams, T, size, world, region, vol_info, rate_hz, have_mattes,
                                   sources, footage_how, notes, conforms)


def _import_report(session_path, world_cams, T, size, world, region, vol_info, rate_hz, have_mattes, sources,
                   footage_how, notes, conforms) -> dict:
    """:func:`import_recording`'s report (``session`` None and ``dry_run`` True for a dry run)."""
    (x0, x1), (y0, y1), (_, z1) = region
    return {"session": None if session_path is None else str(session_path), "dry_run": session_path is None,
            "cameras": [c.name for c in world_cams], "frames": T,
            "image_size": list(size), "units": world.units, "up": world.up,
            "volume": [[x0, x1], [y0, y1], [0.0, z1]], "volume_source": vol_info["source"], "rate_hz": rate_hz,
            "mattes": "imported" if all(have_mattes) else None,
            "plates": [s.name for s in sources if s.plate is not None],
            "starts": {s.name: s.start for s in sources if s.start},
            "footage": footage_how, "inferred": notes, "warnings": [n for n in notes if n["warning"]],
            "conformed": {src.name: _conform_record(cf)["conformed"] for src, cf in zip(sources, conforms)
                          if not cf.identity}}


# ------------------------------------------------------------------ export


def _toml_str(text: str) -> str:
    return '"' + str(text).replace("\\", "\\\\").replace('"', '\\"') + '"'


EXPORT_LAYOUTS = ("workbench", "pose2sim")
"""Layouts :func:`export_recording` writes: a manifest and one folder per camera, or a
Pose2Sim-style project (static cameras only)."""


def _write_footage(session, c: int, dst: Path) -> None:
    """A camera's footage as a Motion-JPEG AVI at ``dst``: its video as it is, or its frames encoded."""
    n = session.camera_names[c]
    if session.has_video(n):
        shutil.copyfile(session.footage_file(n), dst)
        return
    w = VideoWriters(dst.parent, [dst.stem], session.cameras[c].size, session.rate_hz)
    try:
        for t in range(session.n_frames):
            w.write(session.frame(t, c)[None])
    finally:
        w.close()


def _write_mattes(session, c: int, folder: Path) -> None:
    import cv2

    folder.mkdir(parents=True)
    arr = session.mattes
    for t in range(session.n_frames):
        m = np.asarray(arr[t, c])
        m = (m != 0).astype(np.uint8) * 255 if m.dtype == bool else m.astype(np.uint8)
        cv2.imwrite(str(folder / f"{t:06d}.png"), m)


def export_recording(session, out: str | Path, mattes: bool = False, overwrite: bool = False,
                     layout: str = "workbench") -> dict:
    """Write a session as a recording folder: footage, plates, calibrations, no truth.

    ``layout="workbench"``: ``<out>/cameras.toml`` and per camera with footage
    ``<out>/<camera>/video.avi`` (the session's video as it is, or the ``frames`` array
    encoded), ``calibration.yml``
    (:func:`~workbench.session.calibration_io.write_opencv_calibration`: a static camera's
    top-level nodes, a moving camera's ``frames`` sequence), ``plate.png`` (when the session
    has one) and with ``mattes`` ``mattes/<frame>.png`` (the ``mattes`` array). The
    manifest says ``units = "m"``, ``up = "z"``.

    ``layout="pose2sim"``: a project as Pose2Sim, anipose and FreeMoCap lay it out:
    ``videos/<camera>.avi``, one rig TOML ``calibration/Calib.toml``
    (:func:`~workbench.session.rig_calibration.write_rig_toml`), ``plates/<camera>.png`` and
    with ``mattes`` ``mattes/<camera>/<frame>.png``; ``import`` reads it without a manifest.
    A rig TOML holds one pose per camera, so cameras that move are left out.

    Either way the calibration is the world frame's (metres, z up). Cameras without
    footage are left out (listed in the result).

    Parameters
    ----------
    session : Session
    out : str or path
        A new folder (or an empty one; with ``overwrite`` a previous export is replaced).
    mattes : bool
        Also write the session's ``mattes``.
    overwrite : bool
    layout : {'workbench', 'pose2sim'}

    Returns
    -------
    dict
        ``folder``, ``layout``, ``cameras`` written, ``skipped`` (left out), ``skipped_why``
        (camera -> why), ``frames``, ``bytes``, ``mattes``.
    """
    from workbench.session.rig_calibration import write_rig_toml

    out = Path(out)
    if layout not in EXPORT_LAYOUTS:
        raise ValueError(f"layout is one of {', '.join(EXPORT_LAYOUTS)}; got {layout!r}")
    marker = MANIFEST if layout == "workbench" else "calibration/Calib.toml"
    if out.exists() and out.is_dir() and any(out.iterdir()):
        if not overwrite or not (out / marker).exists():
            raise FileExistsError(f"{out}: exists and is not empty" + ("" if overwrite else
                                  "; pass --overwrite (overwrite=True) to replace a previous export"))
    why = {n: "no footage" for n in session.camera_names if not session.has_footage(n)}
    if layout == "pose2sim":
        for cam in session.cameras:
            if cam.name not in why and cam.moving_fields(atol=1e-12):
                why[cam.name] = "it moves (a rig TOML holds one pose per camera)"
    names = [n for n in session.camera_names if n not in why]
    if not names:
        raise DataError(session.path, "the session has no camera to export (" +
                        "; ".join(f"{n}: {w}" for n, w in why.items()) + ")")
    if mattes and session.mattes is None:
        raise KeyError(f"session {session.name!r} has no 'mattes' array to export")
    lines = ["# A recording exported by `workbench export-recording` (footage, plates, calibrations; no truth).",
             f"# Session {session.name}.", 'units = "m"', 'up = "z"', f"rate_hz = {float(session.rate_hz)!r}"]
    vol = session.meta.get("capture_volume")
    if vol and vol.get("source") == "given":
        (x0, x1), (y0, y1), (_, z1) = vol["region"]
        lines.append(f"volume = [{x0!r}, {x1!r}, {y0!r}, {y1!r}, {z1!r}]")
    with building_session(out) as tmp:
        tmp.mkdir()
        if layout == "pose2sim":
            for d in ("videos", "calibration"):
                (tmp / d).mkdir()
            write_rig_toml(tmp / "calibration" / "Calib.toml", [session.camera(n) for n in names])
        for n in names:
            c = session.camera_index(n)
            if layout == "pose2sim":
                _write_footage(session, c, tmp / "videos" / f"{n}.avi")
                if session.has(plate_product(n)):
                    (tmp / "plates").mkdir(exist_ok=True)
                    shutil.copyfile(session.file(plate_product(n)), tmp / "plates" / f"{n}.png")
                if mattes:
                    _write_mattes(session, c, tmp / "mattes" / n)
                continue
            d = tmp / n
            d.mkdir()
            _write_footage(session, c, d / "video.avi")
            write_opencv_calibration(d / "calibration.yml", session.cameras[c])
            entry = ["", "[[camera]]", f"name = {_toml_str(n)}", f'footage = {_toml_str(n + "/video.avi")}',
                     f'calibration = {_toml_str(n + "/calibration.yml")}', f"kind = {_toml_str(session.cameras[c].kind)}"]
            if session.has(plate_product(n)):
                shutil.copyfile(session.file(plate_product(n)), d / "plate.png")
                entry.append(f'plate = {_toml_str(n + "/plate.png")}')
            if mattes:
                _write_mattes(session, c, d / "mattes")
                entry.append(f'mattes = {_toml_str(n + "/mattes/*.png")}')
            lines += entry
        if layout == "workbench":
            (tmp / MANIFEST).write_text("\n".join(lines) + "\n", encoding="utf-8")
        total = sum(p.stat().st_size for p in tmp.rglob("*") if p.is_file())
    return {"folder": str(out), "layout": layout, "cameras": names, "skipped": list(why), "skipped_why": why,
            "frames": session.n_frames, "bytes": total, "mattes": bool(mattes)}
