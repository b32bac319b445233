"""A user's own footage as a session: a folder of PNG mattes per camera plus OpenCV calibrations.

Folder layout::

    <folder>/
      calibration/              one OpenCV FileStorage file per camera (see
        cam1.yml                :mod:`workbench.session.calibration_io`), named for the camera
        cam2.yml
      cam1/                     one PNG matte per frame; the frame number is the last run
        0000.png                of digits of the file name (``0001.png``, ``frame_12.png``),
        0001.png                sorted numerically
        ...
      cam2/
        ...

Cameras are those with a calibration file, in natural name order (``cam2`` before
``cam10``); each needs a matte folder, every matte folder needs a calibration, every camera
must have every frame from the lowest to the highest number found, and every matte must be
the size its calibration gives (``image_width`` x ``image_height``).

A matte is a single-channel PNG (8 or 16 bit; 16-bit values are scaled to 8), a 1-bit PNG,
or a colour PNG: its alpha channel when that is not uniformly opaque, else its luminance.
Mattes are stored as uint8 (255 = foreground), or as bool with ``threshold``.

Every file is listed and every PNG header checked before anything is written; the
session is built in a temporary sibling folder and renamed into place when complete, so
a failed import leaves nothing behind.

Examples
--------
>>> s = import_mattes("footage/", "sessions/match1", rate_hz=25.0)   # doctest: +SKIP
>>> s.mattes.shape                                                     # doctest: +SKIP
(150, 12, 1080, 1920)
"""

from __future__ import annotations

import re
import secrets
import shutil
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from workbench.capture.camera import CameraSequence
from workbench.errors import DataError
from workbench.session.calibration_io import calibration_files, natural_key, read_opencv_calibration
from workbench.session.store import check_new_session

__all__ = ["import_mattes", "read_matte", "read_frame", "scan_image_folders", "building_session",
           "ColourMatteWarning"]


class ColourMatteWarning(UserWarning):
    """A matte stored as a colour image with unequal channels (read as its luminance)."""


_WARNED_FOLDERS: set = set()


def _warn_colour(path: Path, rgb: np.ndarray) -> None:
    """Warn, once per folder, that colour mattes are read as luminance."""
    import warnings

    folder = str(path.parent)
    if folder in _WARNED_FOLDERS:
        return
    _WARNED_FOLDERS.add(folder)
    fg = rgb.reshape(-1, 3).max(axis=0)
    warnings.warn(f"{path}: matte is a colour image (channel maxima R {fg[0]}, G {fg[1]}, B {fg[2]}); it is read "
                  f"as luminance, so pure red foreground becomes {int(round(0.299 * 255))} and may fall below "
                  f"the foreground threshold; save mattes as greyscale or with an alpha channel "
                  f"(further colour mattes in {folder} are not reported)", ColourMatteWarning, stacklevel=3)

MATTE_EXTENSIONS = (".png",)
FRAME_EXTENSIONS = (".png", ".jpg", ".jpeg")
_NUMBER = re.compile(r"(\d+)$")


def _open_image(path: Path, png_only: bool):
    from PIL import Image

    try:
        im = Image.open(path)
    except FileNotFoundError:
        raise DataError(path, "file does not exist") from None
    except Exception as e:  # noqa: BLE001 - PIL raises several kinds for a damaged header
        raise DataError(path, f"not a readable {'PNG ' if png_only else ''}image ({e})") from None
    if png_only and im.format != "PNG":
        im.close()
        raise DataError(path, f"not a PNG image (its content is {im.format})")
    return im


def read_matte(path: str | Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """Read one PNG matte as uint8 (H, W), 255 = foreground.

    A greyscale matte whose values are all 0 or 1 (the 0/1 masks of ZJU-MoCap and of
    segmentation networks' label maps) is read as 0 / 255.

    Parameters
    ----------
    path : str or path
    size : (width, height), optional
        Required size in pixels.

    Raises
    ------
    DataError
        Naming the file: missing, not a PNG, damaged or truncated, or of the wrong size.
    """
    path = Path(path)
    im = _load_checked(path, size, "matte", png_only=True)
    with im:
        mode = im.mode
        if mode == "1":
            return np.asarray(im, dtype=bool).astype(np.uint8) * 255
        if mode in ("RGBA", "LA", "PA") or (mode == "P" and "transparency" in im.info):
            rgba = np.asarray(im.convert("RGBA"))
            if np.any(rgba[..., 3] != 255):
                return np.ascontiguousarray(rgba[..., 3])
            return np.asarray(im.convert("RGB").convert("L"))
        if mode in ("RGB", "P", "CMYK", "YCbCr"):
            rgb = np.asarray(im.convert("RGB"))
            if np.any(rgb[..., 0] != rgb[..., 1]) or np.any(rgb[..., 1] != rgb[..., 2]):
                _warn_colour(path, rgb)
            return np.asarray(im.convert("RGB").convert("L"))
        a = np.asarray(im)
        if a.dtype == np.uint8:
            return a * np.uint8(255) if a.max(initial=0) == 1 else a
        if mode.startswith("I"):                    # 16-bit greyscale (I;16 or I)
            return (np.clip(a.astype(np.int64), 0, 65535) >> 8).astype(np.uint8)
        if mode == "F":
            return np.clip(np.rint(a * 255.0), 0, 255).astype(np.uint8)
        raise DataError(path, f"unsupported PNG mode {mode!r} for a matte")


def read_frame(path: str | Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """Read one RGB frame (PNG or JPEG) as uint8 (H, W, 3); errors name the file."""
    path = Path(path)
    with _load_checked(path, size, "frame", png_only=False) as im:
        return np.asarray(im.convert("RGB"))


def _load_checked(path: Path, size, what: str, png_only: bool):
    """Open and decode an image, checking its size; errors name the file."""
    im = _open_image(path, png_only=png_only)
    if size is not None and tuple(im.size) != tuple(size):
        im.close()
        raise DataError(path, f"{what} is {im.size[0]}x{im.size[1]} pixels, expected {size[0]}x{size[1]}")
    try:
        im.load()
    except Exception as e:  # noqa: BLE001
        im.close()
        raise DataError(path, f"damaged or truncated {'PNG' if png_only else 'image'} ({e})") from None
    return im


def frame_numbered(paths, what: str) -> dict[int, Path]:
    """Files by frame number: the last run of digits of each file's stem.

    Raises
    ------
    DataError
        Naming the file whose name has no number, or the second file of a frame.
    """
    files: dict[int, Path] = {}
    for p in paths:
        m = _NUMBER.search(p.stem)
        if not m:
            raise DataError(p, f"{what} file name has no frame number (expected e.g. 0001{p.suffix})")
        n = int(m.group(1))
        if n in files:
            raise DataError(p, f"frame {n} appears twice ({files[n].name} and {p.name})")
        files[n] = p
    return files


def scan_image_folders(folder: str | Path, cameras: list[str], exts=MATTE_EXTENSIONS, what: str = "matte",
                       ignore=("calibration",)) -> tuple[list[int], list[list[Path]]]:
    """List ``<folder>/<camera>/<frame>.<ext>`` for every camera; check every frame is there.

    Parameters
    ----------
    folder : str or path
    cameras : list of str
        Camera names, i.e. subfolder names.
    exts : tuple of str
        Accepted extensions (lower case, with the dot).
    what : str
        "matte" or "frame", for messages.
    ignore : tuple of str
        Subfolders that are not cameras.

    Returns
    -------
    frame_numbers : list of int
        The contiguous frame numbers, lowest first.
    files : list of list of Path
        ``files[c][i]`` is camera c's file for ``frame_numbers[i]``.

    Raises
    ------
    DataError
        A missing camera folder (naming it), a folder for a camera without calibration,
        an empty folder, a file name without a number, a frame missing from a camera.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(folder, f"{what} folder does not exist")
    for sub in sorted(folder.iterdir(), key=lambda p: natural_key(p.name)):
        if (sub.is_dir() and sub.name not in cameras and sub.name not in ignore and not sub.name.startswith(".")
                and any(p.suffix.lower() in exts for p in sub.iterdir())):
            raise DataError(sub, f"{what} folder for camera {sub.name!r}, which has no calibration "
                                 f"(cameras: {', '.join(cameras)})")
    per_cam = []
    for cam in cameras:
        d = folder / cam
        if not d.is_dir():
            raise DataError(d, f"{what} folder for camera {cam!r} is missing (expected "
                               f"{d}/<frame>{exts[0]}); every calibrated camera needs one")
        files = frame_numbered([p for p in d.iterdir() if not p.name.startswith(".") and p.is_file()
                                and p.suffix.lower() in exts], what)
        if not files:
            raise DataError(d, f"no {what} files ({', '.join(exts)}) for camera {cam!r}")
        per_cam.append(files)
    lo = min(min(f) for f in per_cam)
    hi = max(max(f) for f in per_cam)
    numbers = list(range(lo, hi + 1))
    out = []
    for cam, files in zip(cameras, per_cam):
        missing = [n for n in numbers if n not in files]
        if missing:
            sample = next(iter(files.values()))
            digits = _NUMBER.search(sample.stem).group(1)
            expect = sample.name.replace(digits + sample.suffix, f"{missing[0]:0{len(digits)}d}{sample.suffix}")
            more = f" ({len(missing)} frames missing in all)" if len(missing) > 1 else ""
            raise DataError(folder / cam, f"camera {cam!r}: {what} for frame {missing[0]} is missing (no file "
                                          f"{expect}; frames {lo}..{hi} are present elsewhere){more}")
        out.append([files[n] for n in numbers])
    return numbers, out


@contextmanager
def building_session(session_path: Path):
    """Build a new session (or folder) in a temporary sibling; rename it into place when the
    block ends without error, else remove it: a failed import leaves nothing behind.

    Yields
    ------
    Path
        The temporary folder (not yet created).
    """
    session_path = Path(session_path)
    session_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = session_path.with_name(f".{session_path.name}.importing-{secrets.token_hex(4)}")
    try:
        yield tmp
        old = None
        if session_path.exists():
            if any(session_path.iterdir()):
                old = session_path.with_name(f".{session_path.name}.replaced-{secrets.token_hex(4)}")
                session_path.rename(old)
            else:
                session_path.rmdir()
        tmp.rename(session_path)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def import_mattes(folder: str | Path, session_path: str | Path,
                  calibration: str | Path | list[CameraSequence] | None = None, *, name: str | None = None,
                  rate_hz: float = 25.0, threshold: int | None = None, frames_folder: str | Path | None = None,
                  meta: dict | None = None, overwrite: bool = False):
    """Make a new session from a folder of PNG mattes per camera and OpenCV calibrations.

    Parameters
    ----------
    folder : str or path
        ``<folder>/<camera>/<frame>.png`` (layout in the module docstring).
    session_path : str or path
        The new session folder; must not exist (or be empty) unless ``overwrite``.
    calibration : str, path or list of CameraSequence, optional
        A folder with one OpenCV file per camera (default ``<folder>/calibration``), or
        cameras already loaded (their names are the matte folder names).
    name : str, optional
        Session name (default: the session folder's name).
    rate_hz : float
        Frames per second of the footage.
    threshold : int, optional
        Store bool mattes ``value > threshold`` instead of uint8.
    frames_folder : str or path, optional
        RGB frames in the same layout (PNG or JPEG) and with the same frame numbers, stored
        as ``frames`` (T, C, H, W, 3) uint8.
    meta : dict, optional
        Free metadata; ``meta["import"]`` records the source folder and first frame number.
    overwrite : bool
        Replace an existing session at ``session_path``.

    Returns
    -------
    Session
        With ``mattes`` (T, C, H, W), cameras from the calibration, ``n_frames`` = T.

    Raises
    ------
    DataError
        Naming the file or folder: a missing camera folder, a matte folder without a
        calibration, a missing frame, a matte of the wrong size, an unreadable or corrupt
        PNG, a bad calibration file (and its node). Nothing is left on disk then.
    """
    from workbench.session.model import create_session, open_session

    folder = Path(folder)
    session_path = Path(session_path)
    if not folder.is_dir():
        raise DataError(folder, "matte folder does not exist")
    check_new_session(session_path, overwrite)
    # 1. cameras
    if calibration is None or isinstance(calibration, (str, Path)):
        cal_dir = folder / "calibration" if calibration is None else Path(calibration)
        if not cal_dir.is_dir():
            raise DataError(cal_dir, "calibration folder does not exist (one OpenCV FileStorage file per camera, "
                                     "named for the camera)")
        cal_files = calibration_files(cal_dir)
        cam_names = list(cal_files)
        cameras = None
    else:
        cameras = list(calibration)
        cam_names = [c.name for c in cameras]
        cal_files = None
        cal_dir = None
    # 2. files, frame numbering
    numbers, files = scan_image_folders(folder, cam_names, MATTE_EXTENSIONS, "matte",
                                        ignore=("calibration",) + ((cal_dir.name,) if cal_dir else ()))
    T = len(numbers)
    if cameras is None:
        cameras = []
        for cam in cam_names:
            c = read_opencv_calibration(cal_files[cam], n_frames=T)
            if c.name != cam:
                raise DataError(cal_files[cam], f"node 'camera_name' is {c.name!r} but the file is named for "
                                                f"camera {cam!r}")
            cameras.append(c)
    else:
        for c in cameras:
            if len(c) != T:
                raise DataError(folder, f"camera {c.name!r} has {len(c)} frames of calibration but the mattes "
                                        f"have {T} frames")
    sizes = {tuple(c.size) for c in cameras}
    if len(sizes) > 1:
        raise DataError(cal_dir or folder, f"cameras have different image sizes {sorted(sizes)}; a session's "
                                           f"cameras share one size")
    size = sizes.pop()
    frame_files = None
    if frames_folder is not None:
        f_numbers, frame_files = scan_image_folders(frames_folder, cam_names, FRAME_EXTENSIONS, "frame")
        if f_numbers != numbers:
            raise DataError(frames_folder, f"frames cover {f_numbers[0]}..{f_numbers[-1]} but mattes cover "
                                           f"{numbers[0]}..{numbers[-1]}")
    # 3. every header, before writing anything
    for group in [files] + ([frame_files] if frame_files else []):
        for c, paths in enumerate(group):
            for p in paths:
                with _open_image(p, png_only=group is files) as im:
                    if tuple(im.size) != size:
                        raise DataError(p, f"{'matte' if group is files else 'frame'} is {im.size[0]}x{im.size[1]} "
                                           f"pixels but camera {cam_names[c]!r} is {size[0]}x{size[1]} "
                                           f"(image_width x image_height in its calibration)")
    # 4. build in a temporary sibling, rename into place
    meta = dict(meta or {})
    meta.setdefault("import", {"source": str(folder.resolve()), "first_frame": numbers[0],
                               "frames_source": str(Path(frames_folder).resolve()) if frames_folder else None})
    with building_session(session_path) as tmp:
        s = create_session(tmp, cameras, name=name or session_path.name, rate_hz=rate_hz, n_frames=T, meta=meta)
        W, H = size
        C = len(cameras)
        dtype = bool if threshold is not None else np.uint8
        with s.writer("mattes", (T, C, H, W), dtype) as w:
            for t in range(T):
                stack = np.stack([read_matte(files[c][t], size) for c in range(C)])
                w[t] = stack > threshold if threshold is not None else stack
        if frame_files is not None:
            with s.writer("frames", (T, C, H, W, 3), np.uint8) as w:
                for t in range(T):
                    w[t] = np.stack([read_frame(frame_files[c][t], size) for c in range(C)])
    return open_session(session_path)
