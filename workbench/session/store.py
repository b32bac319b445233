"""The on-disk format of a session: ``session.json`` plus a Zarr v3 store, atomic commits.

A session is a folder (DESIGN.md section 6)::

    <session>/
      session.json                  schema version, cameras, manifest, stage records, meta
      arrays.zarr/                  Zarr v3 store (a group)
        zarr.json
        mattes.v3/                  one Zarr array per committed version of a named array
          zarr.json
          c/<t>/<c>/0/0             one chunk file per frame and camera, zstd + crc32c
        histograms.v1/ ...
      products/
        tracks.v2.json              small structured products (JSON), one file per version
        mesh_0007.v1.ply            opaque files (meshes), one file per version
      .session.lock                 flock taken while committing (several processes)

``session.json`` is the only source of truth. Every array or product write goes to a
new versioned path (``mattes.v4``) that nothing references yet; only when it is complete
(and fsynced) is ``session.json`` replaced atomically (temporary file in the same folder,
fsync, ``os.replace``, fsync of the folder) to point at it. The superseded version is
deleted after that, and whatever a killed writer left behind (unreferenced ``<name>.v<k>``
entries, ``.*.tmp`` files) is deleted by the next successful save. A session killed
mid-write therefore opens at its last good state; a folder without ``session.json`` is
not a session.

Several processes may hold one session open (a dashboard and a pipeline): commits take an
exclusive lock, and a process whose view of ``session.json`` is stale (another process
committed since it opened or saved) gets :class:`SessionConflict` and writes nothing,
instead of overwriting the other's commit. A version folder being written carries a
``.writer.pid`` mark until it is committed, so no other process's clean-up takes it.

Opening validates everything that can be checked without reading chunk data: the JSON
itself (line and column of a syntax error), the schema version, every field's type,
every camera (shapes, finiteness per frame, rotations, focal lengths, frame counts,
unique names), every array's ``zarr.json`` against the manifest (shape, dtype, chunks),
the frame-first and image layouts against the cameras, and the presence (and non-zero
size) of every chunk file of every array, found by listing the folders. Chunk contents
are checked when read: each chunk carries a CRC32C checksum, and a damaged chunk raises
a :class:`~workbench.errors.DataError` naming the array, the chunk and its file. Opening
never writes.

Array layouts
-------------
``"image"``
    ``(T, C, H, W)`` or ``(T, C, H, W, K)``: one image per frame and camera, C equal to the
    number of cameras and (W, H) equal to every camera's ``size``. A session's cameras
    therefore share one image size when it holds image arrays (broadcast rigs do; a mixed
    rig is brought to one size on import, :mod:`workbench.session.conform`). Chunks
    ``(1, 1, H, W[, K])``. ``mattes``, ``mattes_true`` and ``frames`` always have this layout.
``"frame"``
    Frame index first: ``shape[0] == n_frames`` (histograms, volumes, key-pose scores).
    Chunked along axis 0 only, about 1 MiB per chunk.
``"free"``
    No constraint (library distance matrices, anything not indexed by scene frame).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import secrets
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from itertools import product as _cartesian
from pathlib import Path
from typing import Any

import numpy as np

from workbench.capture.camera import CameraSequence
from workbench.errors import DataError

__all__ = [
    "SCHEMA", "SESSION_FILE", "ARRAYS_DIR", "PRODUCTS_DIR", "IMAGE_ARRAYS", "LAYOUTS",
    "StoredArray", "ArrayWriter", "SessionConflict", "check_new_session", "read_json_file",
    "atomic_write_bytes", "camera_to_json", "camera_from_json", "validate_document",
]

SCHEMA = 1
"""Version of the ``session.json`` layout this code reads and writes."""
SESSION_FILE = "session.json"
ARRAYS_DIR = "arrays.zarr"
PRODUCTS_DIR = "products"
IMAGE_ARRAYS = ("mattes", "mattes_true", "frames")
"""Arrays that always have the ``"image"`` layout (T, C, H, W[, K])."""
LAYOUTS = ("image", "frame", "free")
DTYPES = ("bool", "int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64",
          "float16", "float32", "float64")
CHUNK_TARGET_BYTES = 1 << 20

NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_-]*$")
VERSIONED_RE = re.compile(r"^(?P<name>[A-Za-z0-9_][A-Za-z0-9_-]*)\.v(?P<v>[0-9]+)(?P<ext>\.[A-Za-z0-9]+)?$")
TMP_RE = re.compile(r"^\..*\.tmp$")

DURABLE = True
"""fsync chunk files and folders before a commit (power-loss safety; SIGKILL needs none)."""


# --------------------------------------------------------------------------- small helpers

def now_iso() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return datetime.now(UTC).isoformat(timespec="seconds")


def check_name(name: str, what: str = "array") -> str:
    """Raise ``ValueError`` unless ``name`` is a valid product name (letters, digits, _ and -)."""
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise ValueError(f"{what} name {name!r} must be letters, digits, '_' or '-' (no dots or slashes)")
    return name


def jsonable(obj: Any) -> Any:
    """``json.dumps`` default: numpy scalars and arrays, paths, tuples become JSON values."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def dumps(obj: Any, indent: int | None = 1) -> bytes:
    """Serialise to UTF-8 JSON (numpy-aware)."""
    return json.dumps(obj, indent=indent, default=jsonable, ensure_ascii=False).encode("utf-8")


def read_json_file(path: str | Path, what: str = "file") -> Any:
    """Parse a JSON file; a missing, truncated or garbled file raises :class:`DataError`.

    The error names the file, and the line and column of a syntax error.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise DataError(path, f"{what} does not exist") from None
    except OSError as e:
        raise DataError(path, f"{what} cannot be read: {e.strerror or e}") from None
    return parse_json_bytes(data, path)


def parse_json_bytes(data: bytes, source: str | Path) -> Any:
    """Parse JSON bytes; raise :class:`DataError` naming ``source`` and the line and column."""
    if not data.strip():
        raise DataError(source, "file is empty (truncated write?)")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise DataError(source, f"not UTF-8 text at byte {e.start} (damaged file?)") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        hint = " (the file is truncated)" if e.pos >= len(text.rstrip()) else ""
        raise DataError(source, f"not valid JSON at line {e.lineno} column {e.colno}: {e.msg}{hint}") from None


def fsync_dir(path: str | Path) -> None:
    """fsync a folder so a rename or new entry in it is durable (no-op where unsupported)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _syncfs(path: str | Path) -> bool:
    """Linux ``syncfs(2)`` on the file system holding ``path``; False where unavailable."""
    global _LIBC
    if _LIBC is None:
        try:
            import ctypes

            _LIBC = ctypes.CDLL(None, use_errno=True)
            _LIBC.syncfs  # noqa: B018 - raises AttributeError where missing
        except (OSError, AttributeError):
            _LIBC = False
    if not _LIBC:
        return False
    fd = os.open(path, os.O_RDONLY)
    try:
        return _LIBC.syncfs(fd) == 0
    finally:
        os.close(fd)


_LIBC = None


def fsync_tree(path: str | Path) -> None:
    """Make every file and folder under ``path`` (a freshly written Zarr array) durable.

    One ``syncfs`` call on Linux (thousands of chunk files cost one flush); elsewhere an
    fsync of each file, in parallel so the file system can batch its journal commits.
    """
    if not DURABLE:
        return
    if _syncfs(path):
        return
    from concurrent.futures import ThreadPoolExecutor

    def sync_one(p: str) -> None:
        fd = os.open(p, os.O_RDONLY)
        try:
            os.fsync(fd)
        except OSError:
            pass
        finally:
            os.close(fd)

    paths = []
    for dirpath, _dirs, files in os.walk(path):
        paths.extend(os.path.join(dirpath, f) for f in files)
        paths.append(dirpath)
    with ThreadPoolExecutor(16) as pool:
        list(pool.map(sync_one, paths))


def temp_path(path: Path) -> Path:
    """A temporary sibling of ``path``: ``.<name>.<pid>.<random>.tmp`` in the same folder."""
    return path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Replace ``path`` with ``data`` atomically: temp file, fsync, ``os.replace``, fsync folder.

    A reader (or a crash) sees either the old file or the new one, never a mix.
    """
    path = Path(path)
    tmp = temp_path(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            if DURABLE:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise
    if DURABLE:
        fsync_dir(path.parent)


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


LOCK_FILE = ".session.lock"


class SessionConflict(RuntimeError):
    """``session.json`` changed on disk since this process opened or last saved it."""


@contextmanager
def session_lock(folder: str | Path):
    """Hold an exclusive ``flock`` on ``<folder>/.session.lock`` (commits of several processes
    then happen one at a time; a no-op where ``fcntl`` is missing). Released if the process dies."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    fd = os.open(Path(folder) / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def check_writable(folder: str | Path, what: str = "session folder") -> None:
    """Raise :class:`DataError` unless a command can commit into ``folder``.

    Called before a command's work starts, so a read-only session fails at once and not
    after minutes of carving. Checks the folder, ``session.json``, the arrays and products
    folders (the permission bits, and a real temporary file in the folder, which catches a
    read-only file system even for root).
    """
    folder = Path(folder)
    for p in (folder, folder / SESSION_FILE, folder / ARRAYS_DIR, folder / PRODUCTS_DIR):
        if p.exists() and not os.access(p, os.W_OK):
            raise DataError(p, f"cannot be written (permission denied): the {what} is read-only; "
                               "make it writable or work on a copy")
    if folder.is_dir():
        probe = temp_path(folder / ".write-probe")
        try:
            probe.write_bytes(b"")
        except OSError as e:
            raise DataError(folder, f"cannot be written ({e.strerror or e}): the {what} is read-only; "
                                    "make it writable or work on a copy") from None
        try:
            probe.unlink()
        except OSError:
            pass


# --------------------------------------------------------------------------- cameras

_CAM_FIELDS = (("K", (3, 3)), ("dist", (5,)), ("R", (3, 3)), ("t", (3,)))


def camera_to_json(cam: CameraSequence) -> dict:
    """A camera sequence as a JSON object: name, kind, size and per-frame K, dist, R, t lists.

    Floats are written with ``repr`` precision, so the round trip is exact.
    """
    return {
        "name": str(cam.name), "kind": str(cam.kind), "size": [int(cam.size[0]), int(cam.size[1])],
        "K": np.asarray(cam.K, dtype=float).tolist(), "dist": np.asarray(cam.dist, dtype=float).tolist(),
        "R": np.asarray(cam.R, dtype=float).tolist(), "t": np.asarray(cam.t, dtype=float).tolist(),
        "meta": dict(cam.meta or {}),
    }


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def camera_from_json(d: Any, source: str | Path, where: str, n_frames: int) -> CameraSequence:
    """Parse and validate one camera object of ``session.json``.

    Parameters
    ----------
    d : object
        The parsed JSON value.
    source : str or path
        The file, for error messages.
    where : str
        The field path, e.g. ``"cameras[2]"``.
    n_frames : int
        Frames every camera must have.

    Raises
    ------
    DataError
        Naming ``source``, the field (``cameras[2].t``), the camera and the frame at fault.
    """
    if not isinstance(d, dict):
        raise DataError(source, f"field '{where}' must be an object, got {type(d).__name__}")
    for key in ("name", "kind", "size", "K", "dist", "R", "t"):
        if key not in d:
            raise DataError(source, f"field '{where}.{key}' is missing")
    name = d["name"]
    if not isinstance(name, str) or not name:
        raise DataError(source, f"field '{where}.name' must be a non-empty string")
    label = f"field '{where}.%s' (camera {name!r})"
    if not isinstance(d["kind"], str):
        raise DataError(source, (label % "kind") + " must be a string")
    size = d["size"]
    if not (isinstance(size, list) and len(size) == 2 and all(_is_int(s) and s > 0 for s in size)):
        raise DataError(source, (label % "size") + f" must be [width, height] in pixels > 0, got {size!r}")
    meta = d.get("meta", {})
    if not isinstance(meta, dict):
        raise DataError(source, (label % "meta") + " must be an object")
    arrays = {}
    for key, shape in _CAM_FIELDS:
        try:
            a = np.asarray(d[key], dtype=float)
        except (TypeError, ValueError):
            raise DataError(source, (label % key) + " is not a (nested) list of numbers of one shape") from None
        if a.ndim >= 1 and a.ndim == 1 + len(shape) and a.shape[0] != n_frames:
            raise DataError(source, (label % key) + f" has {a.shape[0]} frames but the session has "
                                                    f"n_frames = {n_frames}")
        if a.shape != (n_frames, *shape):
            raise DataError(source, (label % key) + f" has shape {a.shape}, expected {(n_frames, *shape)}")
        bad = ~np.isfinite(a.reshape(n_frames, -1)).all(axis=1)
        if bad.any():
            raise DataError(source, (label % key) + f" holds a NaN, infinite or null value at frame "
                                                    f"{int(np.argmax(bad))}")
        arrays[key] = a
    # the checks of CameraSequence.validate, vectorised over frames (it loops in Python:
    # 0.1 s for a 300-frame, 24-camera session, paid at every open and every save)
    R, K = arrays["R"], arrays["K"]
    eye = np.eye(3)
    off = np.abs(np.einsum("tij,tkj->tik", R, R) - eye) > 1e-6 + 1e-5 * eye      # as np.allclose(atol=1e-6)
    bad = off.reshape(n_frames, -1).any(axis=1) | (np.linalg.det(R) < 0)
    if bad.any():
        f = int(np.argmax(bad))
        raise DataError(source, f"{where}: camera {name!r} frame {f}: field 'R' is not a rotation matrix")
    bad = (K[:, 0, 0] <= 0) | (K[:, 1, 1] <= 0)
    if bad.any():
        f = int(np.argmax(bad))
        raise DataError(source, f"{where}: camera {name!r} frame {f}: field 'K' has a non-positive focal length")
    return CameraSequence(name, d["kind"], arrays["K"], arrays["dist"], arrays["R"], arrays["t"],
                          (int(size[0]), int(size[1])), meta=meta)


def _check_camera_list(cams: Any, source, where: str, n_frames: int) -> list[CameraSequence]:
    if not isinstance(cams, list):
        raise DataError(source, f"field '{where}' must be a list of cameras, got {type(cams).__name__}")
    if not cams:
        raise DataError(source, f"field '{where}' is empty: a session needs at least one camera")
    out = [camera_from_json(c, source, f"{where}[{i}]", n_frames) for i, c in enumerate(cams)]
    seen = {}
    for i, c in enumerate(out):
        if c.name in seen:
            raise DataError(source, f"field '{where}[{i}].name': camera name {c.name!r} repeats "
                                    f"{where}[{seen[c.name]}]; camera names must be unique")
        seen[c.name] = i
    return out


# --------------------------------------------------------------------------- the document

@dataclass
class Document:
    """The validated content of ``session.json``."""

    name: str
    rate_hz: float
    n_frames: int
    cameras: list
    cameras_true: list | None
    arrays: dict
    products: dict
    stages: dict
    meta: dict
    versions: dict = field(default_factory=dict)
    created: str = ""


def _require(doc: dict, key: str, source, check, expected: str):
    if key not in doc:
        raise DataError(source, f"field '{key}' is missing")
    v = doc[key]
    if not check(v):
        raise DataError(source, f"field '{key}' must be {expected}, got {v!r:.80}")
    return v


def array_path(name: str, version: int) -> str:
    """Manifest path of an array version, relative to the session folder."""
    return f"{ARRAYS_DIR}/{name}.v{version}"


def product_path(name: str, version: int, suffix: str) -> str:
    """Manifest path of a product version, relative to the session folder."""
    return f"{PRODUCTS_DIR}/{name}.v{version}{suffix}"


def check_layout(name: str, layout: str, shape: tuple, n_frames: int, cameras: list, source,
                 where: str | None = None) -> None:
    """Check an array shape against its layout, the frame count and the cameras.

    Raises
    ------
    DataError
        For a frame-first array whose axis 0 is not ``n_frames``; for an image array whose
        axis 1 is not the number of cameras (a missing camera) or whose (H, W) is not each
        camera's size (a matte of the wrong size).
    """
    where = where or f"arrays.{name}"
    if layout == "free":
        return
    if len(shape) < 1:
        raise DataError(source, f"field '{where}': array '{name}' ({layout} layout) must have a frame axis")
    if shape[0] != n_frames:
        raise DataError(source, f"field '{where}': array '{name}' has {shape[0]} frames along axis 0 "
                                f"but the session has n_frames = {n_frames}")
    if layout != "image":
        return
    if len(shape) not in (4, 5):
        raise DataError(source, f"field '{where}': image array '{name}' must be (T, C, H, W) or "
                                f"(T, C, H, W, K), got shape {tuple(shape)}")
    if shape[1] != len(cameras):
        raise DataError(source, f"field '{where}': image array '{name}' has {shape[1]} cameras along axis 1 "
                                f"(shape {tuple(shape)}) but field 'cameras' lists {len(cameras)}"
                                + (" (a camera is missing)" if shape[1] > len(cameras) else ""))
    h, w = shape[2], shape[3]
    for i, c in enumerate(cameras):
        if tuple(c.size) != (w, h):
            raise DataError(source, f"field '{where}': image array '{name}' holds {w}x{h} images but camera "
                                    f"{c.name!r} (field 'cameras[{i}].size') is {c.size[0]}x{c.size[1]}; "
                                    f"all cameras of a session with image arrays share one size")


def _check_array_record(name: str, rec: Any, source, n_frames: int, cameras: list) -> dict:
    where = f"arrays.{name}"
    if not NAME_RE.match(name):
        raise DataError(source, f"field 'arrays': invalid array name {name!r}")
    if not isinstance(rec, dict):
        raise DataError(source, f"field '{where}' must be an object")
    for key in ("path", "shape", "dtype", "chunks", "version", "layout"):
        if key not in rec:
            raise DataError(source, f"field '{where}.{key}' is missing")
    v = rec["version"]
    if not (_is_int(v) and v >= 1):
        raise DataError(source, f"field '{where}.version' must be an integer >= 1, got {v!r}")
    if rec["path"] != array_path(name, v):
        raise DataError(source, f"field '{where}.path' is {rec['path']!r}, expected {array_path(name, v)!r}")
    shape, chunks = rec["shape"], rec["chunks"]
    if not (isinstance(shape, list) and all(_is_int(s) and s >= 0 for s in shape)):
        raise DataError(source, f"field '{where}.shape' must be a list of integers >= 0, got {shape!r}")
    if not (isinstance(chunks, list) and len(chunks) == len(shape) and all(_is_int(s) and s >= 1 for s in chunks)):
        raise DataError(source, f"field '{where}.chunks' must be {len(shape)} integers >= 1, got {chunks!r}")
    if rec["dtype"] not in DTYPES:
        raise DataError(source, f"field '{where}.dtype' is {rec['dtype']!r}, expected one of {', '.join(DTYPES)}")
    if rec["layout"] not in LAYOUTS:
        raise DataError(source, f"field '{where}.layout' is {rec['layout']!r}, expected one of {LAYOUTS}")
    if name in IMAGE_ARRAYS and rec["layout"] != "image":
        raise DataError(source, f"field '{where}.layout' must be 'image' for {name!r}")
    if not isinstance(rec.get("attrs", {}), dict):
        raise DataError(source, f"field '{where}.attrs' must be an object")
    check_layout(name, rec["layout"], tuple(shape), n_frames, cameras, source, where)
    return rec


def _check_product_record(name: str, rec: Any, source) -> dict:
    where = f"products.{name}"
    if not NAME_RE.match(name):
        raise DataError(source, f"field 'products': invalid product name {name!r}")
    if not isinstance(rec, dict):
        raise DataError(source, f"field '{where}' must be an object")
    for key in ("path", "version", "kind", "sha256", "bytes"):
        if key not in rec:
            raise DataError(source, f"field '{where}.{key}' is missing")
    v = rec["version"]
    if not (_is_int(v) and v >= 1):
        raise DataError(source, f"field '{where}.version' must be an integer >= 1, got {v!r}")
    if rec["kind"] not in ("json", "file"):
        raise DataError(source, f"field '{where}.kind' must be 'json' or 'file', got {rec['kind']!r}")
    m = VERSIONED_RE.match(Path(str(rec["path"])).name)
    if (not str(rec["path"]).startswith(PRODUCTS_DIR + "/") or "/" in str(rec["path"])[len(PRODUCTS_DIR) + 1:]
            or not m or m["name"] != name or int(m["v"]) != v):
        raise DataError(source, f"field '{where}.path' is {rec['path']!r}, expected "
                                f"'{PRODUCTS_DIR}/{name}.v{v}<suffix>'")
    if not (_is_int(rec["bytes"]) and rec["bytes"] >= 0):
        raise DataError(source, f"field '{where}.bytes' must be an integer >= 0")
    if not (isinstance(rec["sha256"], str) and re.fullmatch(r"[0-9a-f]{64}", rec["sha256"])):
        raise DataError(source, f"field '{where}.sha256' must be 64 hex digits")
    return rec


def validate_document(doc: Any, source: str | Path) -> Document:
    """Check a parsed ``session.json`` in memory (no disk access) and build its content.

    Parameters
    ----------
    doc : object
        The parsed JSON.
    source : str or path
        The file, for error messages.

    Returns
    -------
    Document

    Raises
    ------
    DataError
        Naming ``source`` and the field at fault: schema version, a missing or mistyped
        field, a camera (NaN, shape, rotation, frame count, duplicate name), an array
        record inconsistent with the frame count or the cameras.
    """
    if not isinstance(doc, dict):
        raise DataError(source, f"top level must be a JSON object, got {type(doc).__name__}")
    if "schema" not in doc:
        raise DataError(source, "field 'schema' is missing: not a workbench session file")
    schema = doc["schema"]
    if not _is_int(schema) or schema < 1:
        raise DataError(source, f"field 'schema' must be a positive integer, got {schema!r}")
    if schema > SCHEMA:
        raise DataError(source, f"field 'schema' is {schema}: written by a newer workbench "
                                f"(this one reads schema {SCHEMA})")
    name = _require(doc, "name", source, lambda v: isinstance(v, str), "a string")
    rate = _require(doc, "rate_hz", source, lambda v: _is_number(v) and math.isfinite(v) and v > 0,
                    "a number > 0 (frames per second)")
    n_frames = _require(doc, "n_frames", source, lambda v: _is_int(v) and v >= 1, "an integer >= 1")
    cameras = _check_camera_list(_require(doc, "cameras", source, lambda v: True, ""), source, "cameras", n_frames)
    cameras_true = doc.get("cameras_true")
    if cameras_true is not None:
        cameras_true = _check_camera_list(cameras_true, source, "cameras_true", n_frames)
        if [c.name for c in cameras_true] != [c.name for c in cameras]:
            raise DataError(source, f"field 'cameras_true' names {[c.name for c in cameras_true]} but field "
                                    f"'cameras' names {[c.name for c in cameras]}; they must match in order")
        for i, (a, b) in enumerate(zip(cameras, cameras_true)):
            if tuple(a.size) != tuple(b.size):
                raise DataError(source, f"field 'cameras_true[{i}].size' is {b.size}, but 'cameras[{i}].size' "
                                        f"is {a.size}")
    for key in ("arrays", "products", "stages", "meta"):
        _require(doc, key, source, lambda v: isinstance(v, dict), "an object")
    arrays = {k: _check_array_record(k, v, source, n_frames, cameras) for k, v in doc["arrays"].items()}
    products = {k: _check_product_record(k, v, source) for k, v in doc["products"].items()}
    both = set(arrays) & set(products)
    if both:
        raise DataError(source, f"field 'products': {sorted(both)} also named in field 'arrays'")
    for k, v in doc["stages"].items():
        if not isinstance(v, dict):
            raise DataError(source, f"field 'stages.{k}' must be an object")
    versions = doc.get("versions", {})
    if not (isinstance(versions, dict) and all(_is_int(v) and v >= 0 for v in versions.values())):
        raise DataError(source, "field 'versions' must map names to integers >= 0")
    return Document(name, float(rate), n_frames, cameras, cameras_true, arrays, products, dict(doc["stages"]),
                    dict(doc["meta"]), dict(versions), str(doc.get("created", "")))


# --------------------------------------------------------------------------- chunks on disk

def chunk_grid(shape, chunks) -> tuple[int, ...]:
    """Number of chunks along each axis."""
    return tuple(-(-int(s) // int(c)) for s, c in zip(shape, chunks))


def chunk_key(coords) -> str:
    """The Zarr v3 default chunk key ('/' separator), relative to the array folder."""
    return "/".join(("c", *map(str, coords)))


def list_chunk_files(array_dir: Path, ndim: int) -> dict[tuple, int]:
    """All chunk files of a Zarr v3 array folder, as ``{coords: size in bytes}`` (no reads)."""
    found: dict[tuple, int] = {}
    root = array_dir / "c"
    if ndim == 0:
        try:
            found[()] = root.stat().st_size
        except OSError:
            pass
        return found

    def walk(d: str, prefix: tuple, depth: int):
        try:
            it = os.scandir(d)
        except OSError:
            return
        with it:
            for e in it:
                if not e.name.isdigit():
                    continue
                coords = prefix + (int(e.name),)
                if depth == ndim - 1:
                    if e.is_file(follow_symlinks=False):
                        found[coords] = e.stat(follow_symlinks=False).st_size
                elif e.is_dir(follow_symlinks=False):
                    walk(e.path, coords, depth + 1)

    walk(str(root), (), 0)
    return found


def describe_chunk(name: str, layout: str, coords: tuple, chunks) -> str:
    """``"chunk (3, 1, 0, 0) (frame 3, camera 1)"``: a chunk in the user's terms."""
    text = f"chunk {tuple(coords)}"
    if layout == "image" and len(coords) >= 2:
        text += f" (frame {coords[0] * chunks[0]}, camera {coords[1] * chunks[1]})"
    elif layout == "frame" and coords:
        f0 = coords[0] * chunks[0]
        text += f" (frame {f0})" if chunks[0] == 1 else f" (frames {f0}-{f0 + chunks[0] - 1})"
    return text


def missing_chunks(array_dir: Path, shape, chunks) -> list[tuple]:
    """Chunk coordinates of the grid whose files are absent or empty, in grid order."""
    grid = chunk_grid(shape, chunks)
    present = list_chunk_files(array_dir, len(shape))
    expected = math.prod(grid)
    good = sum(1 for k, size in present.items() if size > 0 and all(0 <= i < g for i, g in zip(k, grid)))
    if good == expected:
        return []
    return [c for c in _cartesian(*(range(g) for g in grid)) if present.get(c, 0) <= 0]


def check_arrays_on_disk(root: Path, arrays: dict, source) -> None:
    """Check each manifest array's ``zarr.json`` and the presence of every chunk file.

    Reads only metadata (``zarr.json``) and folder listings, never chunk data.
    """
    for name, rec in arrays.items():
        adir = root / rec["path"]
        meta_file = adir / "zarr.json"
        if not adir.is_dir():
            raise DataError(adir, f"array '{name}' (session.json field 'arrays.{name}.path') does not exist")
        meta = read_json_file(meta_file, f"Zarr metadata of array '{name}'")
        if not isinstance(meta, dict) or meta.get("node_type") != "array" or meta.get("zarr_format") != 3:
            raise DataError(meta_file, f"array '{name}': not Zarr v3 array metadata")
        want = {"shape": list(rec["shape"]), "data_type": rec["dtype"]}
        got = {"shape": meta.get("shape"), "data_type": meta.get("data_type")}
        grid = meta.get("chunk_grid", {})
        got["chunks"] = (grid.get("configuration", {}) or {}).get("chunk_shape") if isinstance(grid, dict) else None
        want["chunks"] = list(rec["chunks"])
        for key, field_name in (("shape", "shape"), ("data_type", "dtype"), ("chunks", "chunks")):
            g = list(got[key]) if isinstance(got[key], (list, tuple)) else got[key]
            if g != want[key]:
                raise DataError(meta_file, f"array '{name}': {key} is {g!r} but session.json field "
                                           f"'arrays.{name}.{field_name}' says {want[key]!r}")
        enc = meta.get("chunk_key_encoding", {})
        if not (isinstance(enc, dict) and enc.get("name") == "default"
                and (enc.get("configuration") or {}).get("separator", "/") == "/"):
            raise DataError(meta_file, f"array '{name}': field 'chunk_key_encoding' must be the default "
                                       f"with '/' separator, got {enc!r}")
        missing = missing_chunks(adir, rec["shape"], rec["chunks"])
        if missing:
            c = missing[0]
            more = f" ({len(missing)} chunks missing in all)" if len(missing) > 1 else ""
            raise DataError(adir / chunk_key(c), f"array '{name}': "
                                                 f"{describe_chunk(name, rec['layout'], c, rec['chunks'])} "
                                                 f"is missing or empty{more}")


def check_products_on_disk(root: Path, products: dict) -> None:
    """Check that each product file exists with the recorded size (no reads)."""
    for name, rec in products.items():
        p = root / rec["path"]
        try:
            size = p.stat().st_size
        except OSError:
            raise DataError(p, f"product '{name}' (session.json field 'products.{name}.path') does not exist") from None
        if size != rec["bytes"]:
            raise DataError(p, f"product '{name}' is {size} bytes but session.json field "
                               f"'products.{name}.bytes' says {rec['bytes']} (truncated or replaced)")


# --------------------------------------------------------------------------- arrays

def default_chunks(shape, dtype, layout: str) -> tuple[int, ...]:
    """Chunks by frame: ``(1, 1, H, W[, K])`` for images, about 1 MiB along axis 0 otherwise."""
    shape = tuple(int(s) for s in shape)
    if not shape:
        return ()
    if layout == "image":
        return (1, 1, *[max(s, 1) for s in shape[2:]])
    per_row = max(1, math.prod(shape[1:]) * np.dtype(dtype).itemsize)
    rows = int(min(max(1, CHUNK_TARGET_BYTES // per_row), max(shape[0], 1)))
    return (rows, *[max(s, 1) for s in shape[1:]])


def create_zarr_array(array_dir: Path, shape, dtype, chunks):
    """A new, empty Zarr v3 array: zstd-compressed, CRC32C-checksummed, '/'-keyed chunks.

    Every assigned chunk is written, even when it equals the fill value, so that a chunk
    file exists for every chunk of a complete array (a missing file then means damage).
    """
    import zarr
    from zarr.codecs import BytesCodec, Crc32cCodec, ZstdCodec

    dt = np.dtype(dtype)
    return zarr.create_array(
        store=str(array_dir), shape=tuple(int(s) for s in shape), dtype=dt, chunks=tuple(int(c) for c in chunks),
        filters=None, serializer=BytesCodec(), compressors=[ZstdCodec(level=3), Crc32cCodec()],
        fill_value=False if dt.kind == "b" else 0, zarr_format=3,
        chunk_key_encoding={"name": "default", "separator": "/"},
        config={"write_empty_chunks": True}, overwrite=False)


def _axis_chunks(item, n: int, c: int) -> np.ndarray | None:
    """Chunk indices an index item touches along one axis (None: cannot tell)."""
    if isinstance(item, slice):
        idx = np.arange(*item.indices(n))
    elif isinstance(item, (int, np.integer)):
        i = int(item) + (n if int(item) < 0 else 0)
        idx = np.array([min(max(i, 0), max(n - 1, 0))])
    else:
        a = np.asarray(item)
        if a.dtype == bool and a.ndim == 1:
            idx = np.flatnonzero(a)
        elif np.issubdtype(a.dtype, np.integer):
            idx = np.where(a < 0, a + n, a).ravel()
        else:
            return None
    return np.unique(np.clip(idx, 0, max(n - 1, 0)) // c) if len(idx) else np.zeros(0, int)


def selection_chunks(sel, shape, chunks) -> list[tuple]:
    """Chunk coordinates a selection may touch (a superset for fancy indexing)."""
    if not isinstance(sel, tuple):
        sel = (sel,)
    items = [s for s in sel if s is not None]
    if any(s is Ellipsis for s in items):
        i = next(k for k, s in enumerate(items) if s is Ellipsis)
        items = items[:i] + [slice(None)] * (len(shape) - len(items) + 1) + items[i + 1:]
    items = items + [slice(None)] * (len(shape) - len(items))
    per_axis = []
    grid = chunk_grid(shape, chunks)
    for k, (n, c) in enumerate(zip(shape, chunks)):
        got = _axis_chunks(items[k], n, c) if k < len(items) else None
        per_axis.append(range(grid[k]) if got is None else got.tolist())
    return list(_cartesian(*per_axis))


class StoredArray:
    """A named array of a session, read lazily: a selection reads only its chunks.

    Indexing follows numpy (``a[t]``, ``a[t, c]``, ``a[2:5, :, 10:20]``; integer lists are
    orthogonal as in Zarr) and returns an ``ndarray``. A chunk file deleted or damaged
    after opening raises :class:`DataError` naming the array, the chunk (and its frame and
    camera) and the file; the underlying ``zarr.Array`` (:attr:`zarr`) reads without those
    checks.

    Attributes
    ----------
    name : str
    path : Path
        The array's folder (``<session>/arrays.zarr/<name>.v<version>``).
    shape, chunks : tuple of int
    dtype : numpy.dtype
    version : int
    layout : str
        ``"image"``, ``"frame"`` or ``"free"``.
    attrs : dict
        Free JSON metadata recorded with the array (units, grid origin, ...).
    """

    def __init__(self, name: str, path: Path, record: dict):
        self.name = name
        self.path = Path(path)
        self.shape = tuple(record["shape"])
        self.chunks = tuple(record["chunks"])
        self.dtype = np.dtype(record["dtype"])
        self.version = int(record["version"])
        self.layout = record["layout"]
        self.attrs = dict(record.get("attrs", {}))
        self._z = None

    @property
    def ndim(self) -> int:
        return len(self.shape)

    @property
    def size(self) -> int:
        return math.prod(self.shape)

    def __len__(self) -> int:
        return self.shape[0]

    def __repr__(self) -> str:
        return (f"StoredArray({self.name!r}, shape={self.shape}, dtype={self.dtype}, chunks={self.chunks}, "
                f"version={self.version})")

    @property
    def zarr(self):
        """The underlying read-only ``zarr.Array`` (opened on first use)."""
        if self._z is None:
            import zarr

            try:
                self._z = zarr.open_array(store=str(self.path), mode="r")
            except Exception as e:  # noqa: BLE001 - any failure here is a damaged store
                raise DataError(self.path / "zarr.json", f"array '{self.name}' cannot be opened: {e}") from None
        return self._z

    def _chunk_error(self, coords, why: str) -> DataError:
        return DataError(self.path / chunk_key(coords),
                         f"array '{self.name}': {describe_chunk(self.name, self.layout, coords, self.chunks)} {why}")

    def __getitem__(self, sel) -> np.ndarray:
        coords = selection_chunks(sel, self.shape, self.chunks)
        for c in coords:
            p = self.path / chunk_key(c)
            try:
                if p.stat().st_size == 0:
                    raise self._chunk_error(c, "is empty (truncated)")
            except FileNotFoundError:
                if not self.path.is_dir():
                    raise DataError(self.path, f"array '{self.name}' version {self.version} no longer exists "
                                               f"(superseded or deleted); get the current one with "
                                               f"Session.array({self.name!r})") from None
                raise self._chunk_error(c, "is missing") from None
        z = self.zarr
        try:
            return np.asarray(z[sel])
        except (IndexError, TypeError):
            raise
        except Exception as e:  # noqa: BLE001 - decoding failures of any codec
            for c in coords:
                try:
                    z.get_block_selection(c)
                except Exception as e2:  # noqa: BLE001
                    raise self._chunk_error(c, f"cannot be decoded ({e2}); the file is damaged") from None
            raise DataError(self.path, f"array '{self.name}': read failed: {e}") from None

    def __array__(self, dtype=None, copy=None):
        a = self[...]
        return a.astype(dtype) if dtype is not None else a


class ArrayWriter:
    """Write access to an array being written (see :meth:`Session.writer`).

    ``w[t] = frame_stack`` writes frame ``t``; any numpy-style basic selection works. The
    data lands in a new versioned folder that the session does not reference until the
    writer's ``with`` block ends without an exception.
    """

    def __init__(self, name: str, path: Path, zarr_array, layout: str):
        self.name = name
        self.path = path
        self.layout = layout
        self._z = zarr_array
        self.shape = tuple(zarr_array.shape)
        self.chunks = tuple(zarr_array.chunks)
        self.dtype = np.dtype(zarr_array.dtype)

    def __len__(self) -> int:
        return self.shape[0]

    def __setitem__(self, sel, value) -> None:
        self._z[sel] = np.asarray(value)

    def __getitem__(self, sel) -> np.ndarray:
        return np.asarray(self._z[sel])

    def __repr__(self) -> str:
        return f"ArrayWriter({self.name!r}, shape={self.shape}, dtype={self.dtype}, chunks={self.chunks})"

    def missing_chunks(self) -> list[tuple]:
        """Chunks not written yet (their files are absent)."""
        return missing_chunks(self.path, self.shape, self.chunks)

    def fill_missing(self) -> None:
        """Write the fill value (0 / False) into every chunk not written yet."""
        for c in self.missing_chunks():
            sel = tuple(slice(i * k, min((i + 1) * k, n)) for i, k, n in zip(c, self.chunks, self.shape))
            self._z[sel] = np.zeros([s.stop - s.start for s in sel], dtype=self.dtype)


# --------------------------------------------------------------------------- sessions

def check_new_session(path: str | Path, overwrite: bool = False) -> bool:
    """Whether a new session may be made at ``path``; True when an old one will be replaced.

    Call it before the work that makes the session's content, so a wrong path fails at once.

    Raises
    ------
    FileExistsError
        ``path`` is a file, a folder that is not empty and not a session, or a session
        (without ``overwrite``).
    """
    path = Path(path)
    if not path.exists():
        return False
    if not path.is_dir():
        raise FileExistsError(f"{path}: exists and is not a folder")
    if not any(path.iterdir()):
        return False
    is_session = (path / SESSION_FILE).exists()
    if not (overwrite and is_session):
        raise FileExistsError(f"{path}: folder is not empty" + ("" if is_session else " and is not a session") +
                              ("; pass overwrite=True to replace the session" if is_session else ""))
    return True


# ---------------------------------------------------------------------------------------
# Session paths as fsspec URLs (shared storage: ``file://``, ``memory://``, object stores)

LOCAL_PROTOCOLS = ("file", "local")


def url_protocol(path: str | Path) -> str | None:
    """The fsspec protocol of ``path`` (``'memory'`` for ``memory://s``), None for a plain path."""
    text = str(path)
    m = re.match(r"^([A-Za-z][A-Za-z0-9+.-]*)://", text)
    return m.group(1).lower() if m else None


def local_path(path: str | Path) -> Path:
    """A session path as a local folder: a plain path as is, a ``file://`` URL as its path.

    Raises
    ------
    DataError
        For a URL of another protocol (``memory://``, ``s3://``...): the session store
        renames and syncs files, which an object store does not do; such a session runs
        through a local copy (:func:`staged`, as ``workbench batch`` does).
    """
    proto = url_protocol(path)
    if proto is None:
        return Path(path)
    if proto in LOCAL_PROTOCOLS:
        text = str(path).split("://", 1)[1]
        return Path(text if text.startswith("/") else "/" + text)
    raise DataError(path, f"a session on the fsspec protocol {proto!r} is read and written through a local "
                          "copy: run it with `workbench batch` (workbench.session.store.staged)")


def _fs(url: str):
    try:
        import fsspec
    except ImportError:
        raise DataError(url, "a session URL needs fsspec: pip install fsspec") from None
    try:
        fs, root = fsspec.core.url_to_fs(url)
    except (ImportError, ValueError) as e:
        raise DataError(url, f"no fsspec filesystem for this URL: {e}") from None
    return fs, root.rstrip("/")


def _remote_files(fs, root: str) -> dict[str, int]:
    """Relative path -> size of every file under ``root``."""
    out = {}
    for p, info in fs.find(root, detail=True).items():
        if info.get("type", "file") == "file":
            rel = p[len(root):].lstrip("/") if p.startswith(root) else p.split(root.lstrip("/"), 1)[-1].lstrip("/")
            out[rel] = int(info.get("size") or 0)
    return out


@contextmanager
def staged(url: str, stage_dir: str | Path | None = None):
    """A session at an fsspec URL as a local folder for the time of a ``with`` block.

    The session's files are copied into a new folder under ``stage_dir`` (default the
    system's temporary folder; on a cluster, a folder every worker sees); the block
    works on that folder; on a clean exit, the files that are new or changed (size or
    sha256) are written back, the files gone are removed, and ``session.json`` is written
    last, so a reader of the URL sees the old session or the new one, never a manifest
    naming files not yet there. On an error nothing is written back. The local copy is
    removed in every case.

    Parameters
    ----------
    url : str
        ``memory://...``, ``s3://...``, ``file://...`` (anything fsspec opens).
    stage_dir : path-like, optional

    Yields
    ------
    Path
        The local session folder.

    Raises
    ------
    DataError
        If the URL holds no ``session.json``, naming it.
    """
    import shutil
    import tempfile

    fs, root = _fs(url)
    if not fs.exists(f"{root}/{SESSION_FILE}"):
        raise DataError(f"{url.rstrip('/')}/{SESSION_FILE}", "does not exist: not a session")
    tmp = Path(tempfile.mkdtemp(prefix="workbench-staged-", dir=stage_dir))
    local = tmp / (root.rsplit("/", 1)[-1] or "session")
    try:
        before = _remote_files(fs, root)
        for rel in before:
            dest = local / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            fs.get_file(f"{root}/{rel}", str(dest))
        yield local
        after = {str(p.relative_to(local)): p for p in sorted(local.rglob("*")) if p.is_file() and p.name != LOCK_FILE}
        for rel, p in after.items():
            if rel == SESSION_FILE:
                continue
            if rel in before and before[rel] == p.stat().st_size and \
                    sha256(fs.cat_file(f"{root}/{rel}")) == sha256(p.read_bytes()):
                continue
            fs.put_file(str(p), f"{root}/{rel}")
        fs.put_file(str(local / SESSION_FILE), f"{root}/{SESSION_FILE}")
        for rel in before:
            if rel not in after and rel != LOCK_FILE:
                fs.rm_file(f"{root}/{rel}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
