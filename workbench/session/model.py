"""The session: the single model of the workbench (DESIGN.md section 2).

A :class:`Session` is a folder plus its metadata in memory: the cameras (per frame K,
distortion, R, t and the image size; the calibration the pipeline is given and,
separately for synthetic scenes, the true one), free metadata, the stage records, and a
manifest of named products stored on disk and read lazily:

- arrays (Zarr, chunked by frame, frame index first): ``mattes`` (T, C, H, W) uint8
  (0..255, 255 = foreground) or bool, ``mattes_true`` (T, C, H, W), ``frames``
  (T, C, H, W, 3) uint8 RGB, and any product (volumes, histograms (T, P, 360) float32,
  key-pose scores, distance matrices);
- small structured products as JSON (tracks, matches, hits, ground truth per player);
- opaque files (meshes as PLY).

Writes are atomic: every write goes to a new version, and the session points at it only
once it is complete (see :mod:`workbench.session.store`). The session is pure Python +
numpy and knows no screen; views read it and send edits back through its methods.

Conventional names (so stages and views agree): ``mattes``, ``mattes_true``, ``frames``
(image arrays); products are free-form, e.g. ``occupancy`` (frame layout), ``histograms``
(T, P, 360), ``tracks`` / ``matches`` / ``keypose_hits`` (JSON), ``truth`` (JSON).

Examples
--------
>>> import tempfile, numpy as np
>>> from workbench.capture.camera import Camera, CameraSequence
>>> from workbench.session import create_session, open_session
>>> cams = [CameraSequence.from_cameras([Camera.look_at([x, -30, 10], [0, 0, 0], 500, (64, 48), name=f"c{x}")] * 4)
...         for x in (0, 5)]
>>> s = create_session(tempfile.mkdtemp() + "/demo", cams, rate_hz=25.0)
>>> with s.writer("mattes", (4, 2, 48, 64), np.uint8) as w:
...     for t in range(4):
...         w[t] = np.zeros((2, 48, 64), np.uint8)
>>> s.put_json("tracks", {"players": []})
>>> s2 = open_session(s.path)
>>> s2.matte(3, "c5").shape, s2.json("tracks")
((48, 64), {'players': []})
"""

from __future__ import annotations

import json
import os
import shutil
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from workbench.capture.camera import Camera, CameraSequence
from workbench.errors import DataError
from workbench.session import store as _store
from workbench.session.store import (
    ARRAYS_DIR,
    DTYPES,
    IMAGE_ARRAYS,
    LAYOUTS,
    PRODUCTS_DIR,
    SCHEMA,
    SESSION_FILE,
    TMP_RE,
    VERSIONED_RE,
    ArrayWriter,
    StoredArray,
)

__all__ = ["Session", "create_session", "open_session"]

_WRITER_MARK = ".writer.pid"


def _format_json(obj: Any, depth: int = 0, expand: int = 3) -> str:
    """JSON with the outer ``expand`` levels indented and deeper values on one line.

    Lists of lists at level ``expand`` (a camera's per-frame K, dist, R, t) get one line per
    element, so a syntax error's line number points at a frame.
    """
    if depth < expand and isinstance(obj, dict) and obj:
        pad = " " * (depth + 1)
        inner = ",\n".join(f"{pad}{json.dumps(str(k), ensure_ascii=False)}: {_format_json(v, depth + 1, expand)}"
                           for k, v in obj.items())
        return "{\n" + inner + "\n" + " " * depth + "}"
    if isinstance(obj, list) and obj and depth == expand and all(isinstance(v, list) for v in obj):
        text = json.dumps(obj, default=_store.jsonable)
        if '"' not in text:             # numbers only: split at the top-level boundaries in one pass
            k = len(text) - len(text.lstrip("[")) - 1
            sep = "]" * k + ", " + "[" * k
            pad = " " * (depth + 1)
            body = text[1:-1].replace(sep, "]" * k + ",\n" + pad + "[" * k)
            return "[\n" + pad + body + "\n" + " " * depth + "]"
    if isinstance(obj, list) and obj and 0 < depth < expand:
        pad = " " * (depth + 1)
        inner = ",\n".join(pad + _format_json(v, depth + 1, expand) for v in obj)
        return "[\n" + inner + "\n" + " " * depth + "]"
    return json.dumps(obj, default=_store.jsonable, ensure_ascii=False)


def _normalise(obj: Any) -> Any:
    """A JSON round trip: tuples become lists, numpy values Python numbers."""
    return json.loads(json.dumps(obj, default=_store.jsonable))


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _live_writer(folder: Path) -> bool:
    """Whether a folder is being written by a process that is still running."""
    try:
        pid = int((folder / _WRITER_MARK).read_text().strip())
    except (OSError, ValueError):
        return False
    return pid != os.getpid() and _pid_alive(pid)


#: Analysts' edits kept in a stage record's ``edits`` (:meth:`Session.put_json`).
EDITS_KEPT = 50


class Session:
    """A session folder and its metadata; arrays and products are read lazily from disk.

    Create one with :meth:`Session.create` (or :func:`create_session`) or open one with
    :meth:`Session.open` (or :func:`open_session`); the constructor does not touch the disk.

    Attributes
    ----------
    path : Path
        The session folder.
    name : str
    rate_hz : float
        Frames per second.
    n_frames : int
        T, the number of frames; every camera and every frame-first array has T frames.
    cameras : list of CameraSequence
        The calibration the pipeline uses (degraded, for a synthetic scene), one per camera,
        in the order of the camera axis of the image arrays.
    cameras_true : list of CameraSequence or None
        The true calibration (synthetic scenes), same names and order.
    meta : dict
        Free JSON: scene parameters, noise parameters, truth metadata (actor list, ...).
        Edit it, then :meth:`save`.
    stages : dict
        Stage records, ``name -> {params, inputs, outputs, version, time}``
        (:meth:`record_stage`).
    """

    def __init__(self, path: str | Path, *, name: str, rate_hz: float, n_frames: int,
                 cameras: list[CameraSequence], cameras_true: list[CameraSequence] | None = None,
                 meta: dict | None = None, stages: dict | None = None, arrays: dict | None = None,
                 products: dict | None = None, versions: dict | None = None, created: str = "",
                 disk_sha: str | None = None):
        self.path = Path(path)
        self.name = name
        self.rate_hz = float(rate_hz)
        self.n_frames = int(n_frames)
        self.cameras = list(cameras)
        self.cameras_true = list(cameras_true) if cameras_true is not None else None
        self.meta = dict(meta or {})
        self.stages = dict(stages or {})
        self.created = created
        self._arrays: dict[str, dict] = dict(arrays or {})
        self._products: dict[str, dict] = dict(products or {})
        self._versions: dict[str, int] = dict(versions or {})
        self._writing: dict[str, str] = {}          # name -> folder name of an open writer
        self._cache: dict[str, StoredArray] = {}
        self._lock = threading.RLock()
        self._disk_sha = disk_sha                   # sha256 of session.json as last read or written

    # ------------------------------------------------------------------ making and opening

    @classmethod
    def create(cls, path: str | Path, cameras: list[CameraSequence], *, name: str | None = None,
               rate_hz: float = 25.0, n_frames: int | None = None,
               cameras_true: list[CameraSequence] | None = None, meta: dict | None = None,
               overwrite: bool = False) -> Session:
        """Create a new session folder and return its :class:`Session`.

        Parameters
        ----------
        path : str or path
            The session folder; must not exist or be empty (or be a session, with ``overwrite``).
        cameras : list of CameraSequence
            The calibration the pipeline uses (degraded, for a synthetic scene); each of
            ``n_frames`` frames.
        name : str, optional
            Defaults to the folder name.
        rate_hz : float
            Frames per second.
        n_frames : int, optional
            Defaults to the cameras' length.
        cameras_true : list of CameraSequence, optional
            The true calibration (synthetic scenes), same names and order as ``cameras``.
        meta : dict, optional
            Free JSON: scene and noise parameters, truth metadata.
        overwrite : bool
            Replace an existing session at ``path``.

        Returns
        -------
        Session

        Examples
        --------
        >>> from workbench.capture.camera import Camera, CameraSequence
        >>> import tempfile
        >>> cam = CameraSequence.from_cameras([Camera.look_at([0, -30, 10], [0, 0, 0], 500, (64, 48), name="c0")] * 4)
        >>> s = Session.create(tempfile.mkdtemp() + "/demo", [cam], rate_hz=25.0)
        >>> s.n_frames, s.camera_names
        (4, ['c0'])
        """
        path = _store.local_path(path)               # a file:// URL as its folder
        if _store.check_new_session(path, overwrite):
            shutil.rmtree(path)
        cameras = list(cameras)
        if not cameras:
            raise ValueError("a session needs at least one camera")
        if n_frames is None:
            n_frames = len(cameras[0])
        session = cls(path, name=name if name is not None else path.name, rate_hz=float(rate_hz),
                      n_frames=int(n_frames), cameras=cameras,
                      cameras_true=list(cameras_true) if cameras_true is not None else None,
                      meta=dict(meta or {}), created=_store.now_iso())
        session.validate()                       # before anything touches the disk
        (path / ARRAYS_DIR).mkdir(parents=True, exist_ok=True)
        (path / PRODUCTS_DIR).mkdir(exist_ok=True)
        _store.atomic_write_bytes(path / ARRAYS_DIR / "zarr.json",
                                  _store.dumps({"zarr_format": 3, "node_type": "group", "attributes": {}}))
        session.save()
        return session

    @classmethod
    def open(cls, path: str | Path) -> Session:
        """Open a session folder, validating it, without reading any array data.

        Parameters
        ----------
        path : str or path
            The session folder (or its ``session.json``), or a ``file://`` URL of it; another
            fsspec URL (``memory://``, ``s3://``) is a DataError saying to stage it
            (:func:`workbench.session.store.staged`).

        Returns
        -------
        Session
            Arrays are read lazily through :meth:`Session.array`.

        Raises
        ------
        DataError
            Naming the file and field at fault: ``session.json`` missing, truncated or garbled
            (line and column), a schema it does not know, a missing or mistyped field, a
            camera with a NaN (camera, field and frame), frame counts that disagree, an image
            array whose camera count or image size disagrees with the cameras, an array whose
            ``zarr.json`` disagrees with the manifest, a missing chunk file (array, chunk,
            frame and camera), a missing or resized product file. Nothing is written.
        """
        path = _store.local_path(path)               # a file:// URL as its folder
        if path.name == SESSION_FILE and path.is_file():
            path = path.parent
        source = path / SESSION_FILE
        if not path.is_dir():
            raise DataError(path, "session folder does not exist")
        if not source.exists():
            raise DataError(source, "does not exist: not a session folder (or its creation never completed)")
        try:
            raw = source.read_bytes()
        except OSError as e:
            raise DataError(source, f"cannot be read: {e.strerror or e}") from None
        doc = _store.validate_document(_store.parse_json_bytes(raw, source), source)
        _store.check_arrays_on_disk(path, doc.arrays, source)
        _store.check_products_on_disk(path, doc.products)
        return cls(path, name=doc.name, rate_hz=doc.rate_hz, n_frames=doc.n_frames, cameras=doc.cameras,
                   cameras_true=doc.cameras_true, meta=doc.meta, stages=doc.stages, arrays=doc.arrays,
                   products=doc.products, versions=doc.versions, created=doc.created,
                   disk_sha=_store.sha256(raw))

    # ------------------------------------------------------------------ description

    def __repr__(self) -> str:
        return (f"Session({self.name!r}, path={str(self.path)!r}, n_frames={self.n_frames}, "
                f"cameras={self.camera_names}, arrays={self.array_names}, products={self.product_names})")

    @property
    def session_file(self) -> Path:
        """``<path>/session.json``."""
        return self.path / SESSION_FILE

    @property
    def n_cameras(self) -> int:
        return len(self.cameras)

    @property
    def camera_names(self) -> list[str]:
        return [c.name for c in self.cameras]

    @property
    def image_size(self) -> tuple[int, int] | None:
        """(width, height) in pixels shared by all cameras, or None if they differ."""
        sizes = {tuple(c.size) for c in self.cameras}
        return sizes.pop() if len(sizes) == 1 else None

    @property
    def duration_s(self) -> float:
        """Length of the sequence, seconds."""
        return self.n_frames / self.rate_hz

    @property
    def array_names(self) -> list[str]:
        return sorted(self._arrays)

    @property
    def product_names(self) -> list[str]:
        return sorted(self._products)

    def camera_index(self, camera: int | str) -> int:
        """Index of a camera given by index or name."""
        if isinstance(camera, str):
            try:
                return self.camera_names.index(camera)
            except ValueError:
                raise KeyError(f"session {self.name!r} has no camera {camera!r}; it has {self.camera_names}") from None
        i = int(camera)
        if not -self.n_cameras <= i < self.n_cameras:
            raise IndexError(f"camera index {i} out of range for {self.n_cameras} cameras")
        return i % self.n_cameras

    def camera(self, camera: int | str, t: int | None = None, true: bool = False) -> CameraSequence | Camera:
        """A camera by index or name: its sequence, or its :class:`Camera` at frame ``t``.

        ``true=True`` gives the true calibration (synthetic sessions).
        """
        cams = self.cameras_true if true else self.cameras
        if cams is None:
            raise KeyError(f"session {self.name!r} has no true calibration")
        seq = cams[self.camera_index(camera)]
        return seq if t is None else seq.at(t)

    # ------------------------------------------------------------------ reading

    def has(self, name: str) -> bool:
        """Whether an array or product of that name exists."""
        return name in self._arrays or name in self._products

    def version(self, name: str) -> int:
        """The committed version of an array or product (1, 2, ...)."""
        rec = self._arrays.get(name) or self._products.get(name)
        if rec is None:
            raise KeyError(self._missing(name))
        return int(rec["version"])

    def _missing(self, name: str) -> str:
        return (f"session {self.name!r} has no array or product {name!r}; arrays: {self.array_names}, "
                f"products: {self.product_names}")

    def array(self, name: str) -> StoredArray:
        """A stored array, lazily: indexing it reads only the chunks it needs.

        Parameters
        ----------
        name : str

        Returns
        -------
        StoredArray
            Shape, dtype and chunks as written; ``a[t]`` is an ndarray.
        """
        rec = self._arrays.get(name)
        if rec is None:
            raise KeyError(self._missing(name))
        cached = self._cache.get(name)
        if cached is None or cached.version != rec["version"]:
            cached = self._cache[name] = StoredArray(name, self.path / rec["path"], rec)
        return cached

    def _maybe(self, name: str) -> StoredArray | None:
        return self.array(name) if name in self._arrays else None

    @property
    def mattes(self) -> StoredArray | None:
        """Mattes the pipeline uses, (T, C, H, W) uint8 (255 = foreground) or bool; None if absent."""
        return self._maybe("mattes")

    @property
    def mattes_true(self) -> StoredArray | None:
        """Clean rendered mattes (synthetic sessions), (T, C, H, W); None if absent."""
        return self._maybe("mattes_true")

    @property
    def frames(self) -> StoredArray | None:
        """RGB frames (T, C, H, W, 3) uint8; None if absent."""
        return self._maybe("frames")

    def matte(self, t: int, camera: int | str, true: bool = False) -> np.ndarray:
        """One matte, shape (H, W): frame ``t``, camera by index or name (reads one chunk)."""
        return self.array("mattes_true" if true else "mattes")[int(t), self.camera_index(camera)]

    def has_video(self, camera: int | str | None = None) -> bool:
        """Whether footage is stored as videos (``video_<camera>`` products): for every
        camera, or with ``camera`` for that one."""
        from workbench.session.video import video_product

        if camera is not None:
            return video_product(self.camera_names[self.camera_index(camera)]) in self._products
        return bool(self.cameras) and all(video_product(n) in self._products for n in self.camera_names)

    def has_footage(self, camera: int | str) -> bool:
        """Whether RGB frames of that camera exist (a ``frames`` array or its video)."""
        return "frames" in self._arrays or self.has_video(camera)

    def frame(self, t: int, camera: int | str) -> np.ndarray:
        """One RGB frame, shape (H, W, 3) uint8.

        From the ``frames`` array when there is one (reads one chunk), else from the camera's
        video (:mod:`workbench.session.video`; readers stay open, so reading in order does not seek).
        """
        c = self.camera_index(camera)
        if "frames" in self._arrays:
            return self.array("frames")[int(t), c]
        if not self.has_video(c):
            raise KeyError(f"session {self.name!r}: camera {self.camera_names[c]!r} has no footage (no 'frames' "
                           f"array, no {self.camera_names[c]!r} video)")
        return self._video_reader(c).read(int(t))

    def _video_reader(self, c: int):
        """The open :class:`~workbench.session.video.VideoFrames` of camera ``c``'s video
        (opened and its file verified once per product version)."""
        from workbench.session.video import VideoFrames, video_product

        readers = self.__dict__.setdefault("_videos", {})
        name = self.camera_names[c]
        key = (name, self._products[video_product(name)]["version"])
        if key not in readers:
            readers[key] = VideoFrames(self.footage_file(c), self.n_frames, self.cameras[c].size)  # verified once
        return readers[key]

    def footage_fourcc(self, camera: int | str) -> str | None:
        """The FourCC of a camera's video ("MJPG", "FFV1", ...); None when its frames come
        from the ``frames`` array (what :meth:`frame` reads) or it has no video."""
        c = self.camera_index(camera)
        if "frames" in self._arrays or not self.has_video(c):
            return None
        return self._video_reader(c).fourcc

    def footage_file(self, camera: int | str) -> Path:
        """Path of a camera's video (the ``video_<camera>`` product), its size and checksum
        verified against session.json reading it in blocks (a video can be gigabytes:
        :meth:`file` reads a product whole).

        Raises
        ------
        KeyError
            The camera has no video.
        DataError
            Naming the file and field when it is missing, truncated or changed.
        """
        from workbench.session.video import verify_footage, video_product

        prod = video_product(self.camera_names[self.camera_index(camera)])
        rec = self._products.get(prod)
        if rec is None:
            raise KeyError(self._missing(prod))
        path = self.path / rec["path"]
        verify_footage(path, rec["bytes"], rec["sha256"], f"products.{prod}")
        return path

    def json(self, name: str) -> Any:
        """A JSON product, parsed; its checksum is verified against the manifest.

        Raises
        ------
        DataError
            Naming the file if it is missing, truncated, changed or not valid JSON.
        """
        rec = self._products.get(name)
        if rec is None:
            raise KeyError(self._missing(name))
        if rec["kind"] != "json":
            raise KeyError(f"product {name!r} is a file, not JSON; use Session.file({name!r})")
        return _store.parse_json_bytes(self._read_product(name, rec), self.path / rec["path"])

    def file(self, name: str, verify: bool = True) -> Path:
        """Path of a file product (e.g. a PLY mesh), checked against its recorded checksum."""
        rec = self._products.get(name)
        if rec is None:
            raise KeyError(self._missing(name))
        if verify:
            self._read_product(name, rec)
        return self.path / rec["path"]

    def _read_product(self, name: str, rec: dict) -> bytes:
        p = self.path / rec["path"]
        try:
            data = p.read_bytes()
        except FileNotFoundError:
            raise DataError(p, f"product '{name}' (session.json field 'products.{name}.path') does not exist") from None
        if len(data) != rec["bytes"] or _store.sha256(data) != rec["sha256"]:
            raise DataError(p, f"product '{name}': content does not match session.json field "
                               f"'products.{name}.sha256' ({len(data)} bytes, recorded {rec['bytes']}): "
                               f"the file is damaged or was replaced")
        return data

    # ------------------------------------------------------------------ writing arrays

    def _layout_for(self, name: str, layout: str | None) -> str:
        if name in IMAGE_ARRAYS:
            if layout not in (None, "image"):
                raise ValueError(f"array {name!r} always has the 'image' layout")
            return "image"
        layout = layout or "frame"
        if layout not in LAYOUTS:
            raise ValueError(f"layout {layout!r} must be one of {LAYOUTS}")
        return layout

    def _reserve(self, name: str) -> int:
        rec = self._arrays.get(name) or self._products.get(name) or {}
        v = max(self._versions.get(name, 0), int(rec.get("version", 0))) + 1
        self._versions[name] = v
        return v

    @contextmanager
    def writer(self, name: str, shape, dtype, *, chunks=None, layout: str | None = None,
               attrs: dict | None = None, fill_missing: bool = False) -> Iterator[ArrayWriter]:
        """Stream a new version of an array to disk; commit it when the block ends.

        Only the slices you assign are in memory, so a 150-frame, 12-camera 1920x1080
        matte stack is written a frame at a time. The new version lives in its own folder;
        ``session.json`` points at it only after the block ends without an exception and
        every chunk has been written (and fsynced). An exception (or a killed process)
        inside the block leaves the session exactly as it was.

        Parameters
        ----------
        name : str
            Letters, digits, ``_`` and ``-``.
        shape : tuple of int
            Frame index first for the ``"image"`` and ``"frame"`` layouts.
        dtype : numpy dtype
            bool, integer or float.
        chunks : tuple of int, optional
            Default: ``(1, 1, H, W[, K])`` for images, about 1 MiB along axis 0 otherwise.
        layout : {"frame", "image", "free"}, optional
            Default "frame" ("image" for mattes, mattes_true and frames). See
            :mod:`workbench.session.store`.
        attrs : dict, optional
            Free JSON metadata kept with the array (units, voxel grid origin and size, ...).
        fill_missing : bool
            Fill chunks never assigned with 0 / False instead of refusing to commit.

        Yields
        ------
        ArrayWriter
            ``w[t] = frame_stack`` writes frame t.

        Raises
        ------
        DataError
            If the shape disagrees with the session (frame count, camera count, image
            size), or if chunks were left unwritten (nothing is committed then).

        Examples
        --------
        >>> with session.writer("mattes", (T, C, H, W), np.uint8) as w:   # doctest: +SKIP
        ...     for t in range(T):
        ...         w[t] = render_mattes(t)                                # (C, H, W)
        """
        _store.check_name(name)
        if name in self._products:
            raise ValueError(f"{name!r} is already a JSON/file product of this session")
        layout = self._layout_for(name, layout)
        shape = tuple(int(s) for s in shape)
        dt = np.dtype(dtype)
        if dt.name not in DTYPES:
            raise TypeError(f"array {name!r}: dtype {dt} not supported; use one of {', '.join(DTYPES)}")
        _store.check_layout(name, layout, shape, self.n_frames, self.cameras,
                            f"{self.path}: array '{name}' (not written)", where=f"arrays.{name}")
        chunks = tuple(int(c) for c in chunks) if chunks is not None else _store.default_chunks(shape, dt, layout)
        if len(chunks) != len(shape) or any(c < 1 for c in chunks):
            raise ValueError(f"array {name!r}: chunks {chunks} do not fit shape {shape}")
        attrs = _normalise(attrs or {})
        self.validate()                 # a state that cannot be saved is refused before writing
        with self._lock:
            if name in self._writing:
                raise RuntimeError(f"a writer for array {name!r} is already open")
            (self.path / ARRAYS_DIR).mkdir(exist_ok=True)
            while True:                   # never reuse a folder: it may be another process's
                version = self._reserve(name)
                adir = self.path / _store.array_path(name, version)
                try:
                    adir.mkdir()
                    break
                except FileExistsError:
                    continue
            self._writing[name] = adir.name
        try:
            (adir / _WRITER_MARK).write_text(str(os.getpid()))
            w = ArrayWriter(name, adir, _store.create_zarr_array(adir, shape, dt, chunks), layout)
            yield w
            if fill_missing:
                w.fill_missing()
            missing = w.missing_chunks()
            if missing:
                raise DataError(adir, f"array '{name}': the writer ended with {len(missing)} chunk(s) unwritten, "
                                      f"first {_store.describe_chunk(name, layout, missing[0], chunks)}; nothing "
                                      f"was committed (assign every frame, or pass fill_missing=True)")
            _store.fsync_tree(adir)
            _store.fsync_dir(adir.parent)
        except BaseException:
            with self._lock:
                self._writing.pop(name, None)
            shutil.rmtree(adir, ignore_errors=True)
            raise
        record = {"path": _store.array_path(name, version), "shape": list(shape), "dtype": dt.name,
                  "chunks": list(chunks), "version": version, "layout": layout, "attrs": attrs,
                  "time": _store.now_iso()}
        # the writer mark stays until session.json points at the folder, so that another
        # process's garbage collection never takes a finished but uncommitted version
        self._commit(name, record, self._arrays, cleanup=adir,
                     after=lambda: (adir / _WRITER_MARK).unlink(missing_ok=True))

    def _commit(self, name: str, record: dict, manifest: dict, cleanup: Path, write=None, after=None) -> None:
        """Point the manifest at a new version and save; on failure restore and remove it.

        ``write`` (if given) writes the new version's file once the new state has been
        validated and the session lock taken, so an invalid state or a conflict writes
        nothing; ``after`` runs once ``session.json`` points at the new version.
        """
        with self._lock:
            old = manifest.get(name)
            manifest[name] = record
            self._writing.pop(name, None)
            self._cache.pop(name, None)
            committed = []
            try:
                self._write_session_json(self._encode(), before=write, after=after, committed=committed)
            except BaseException:
                if committed:             # session.json already points at the new version: keep it
                    raise
                if old is None:
                    manifest.pop(name, None)
                else:
                    manifest[name] = old
                if cleanup.is_dir():
                    shutil.rmtree(cleanup, ignore_errors=True)
                else:
                    cleanup.unlink(missing_ok=True)
                raise

    def put_array(self, name: str, data, *, chunks=None, layout: str | None = None,
                  attrs: dict | None = None) -> StoredArray:
        """Store an array (a new version, committed atomically) and return it, lazily.

        Parameters
        ----------
        name : str
        data : array-like
            An ndarray, or anything with ``shape``, ``dtype`` and slicing along axis 0 (a
            :class:`StoredArray`, a zarr or h5py array), copied one chunk of frames at a time.
        chunks, layout, attrs
            As for :meth:`writer`.

        Returns
        -------
        StoredArray
        """
        if not (hasattr(data, "shape") and hasattr(data, "dtype") and hasattr(data, "__getitem__")):
            data = np.asarray(data)
        shape = tuple(int(s) for s in data.shape)
        with self.writer(name, shape, data.dtype, chunks=chunks, layout=layout, attrs=attrs) as w:
            if not shape:
                w[...] = np.asarray(data[...])
            elif shape[0] == 0 or 0 in shape:
                w.fill_missing()
            else:
                step = w.chunks[0]
                for i in range(0, shape[0], step):
                    w[i:i + step] = np.asarray(data[i:i + step])
        return self.array(name)

    # ------------------------------------------------------------------ writing products

    def _put_product(self, name: str, data: bytes, suffix: str, kind: str, edit: str | None = None) -> None:
        _store.check_name(name, "product")
        if name in self._arrays or name in self._writing:
            raise ValueError(f"{name!r} is already an array of this session")
        with self._lock:
            while True:
                version = self._reserve(name)
                rel = _store.product_path(name, version, suffix)
                target = self.path / rel
                if not target.exists():
                    break
            record = {"path": rel, "version": version, "kind": kind, "sha256": _store.sha256(data),
                      "bytes": len(data), "time": _store.now_iso()}

            def write():
                target.parent.mkdir(exist_ok=True)
                _store.atomic_write_bytes(target, data)

            before = None if edit is None else self._adopt_edit(name, version, edit, record["time"])
            try:
                self._commit(name, record, self._products, cleanup=target, write=write)
            except BaseException:
                if before is not None and self._products.get(name) is not record:
                    self.stages = before          # nothing was committed: the records as they were
                raise

    def _adopt_edit(self, name: str, version: int, edit: str, time: str) -> dict:
        """Point every stage record that wrote ``name`` at its new ``version`` (an analyst's
        edit, kept in the record's ``edits``, the last :data:`EDITS_KEPT`); return the
        records as they were."""
        import copy

        before = copy.deepcopy(self.stages)
        for rec in self.stages.values():
            if name in rec.get("outputs", {}):
                rec["outputs"][name] = version
                entry = {"product": name, "version": version, "edit": edit, "time": time}
                rec["edits"] = (list(rec.get("edits", [])) + [entry])[-EDITS_KEPT:]
        return before

    def put_json(self, name: str, obj: Any, edit: str | None = None) -> None:
        """Store a small structured product (tracks, matches, hits) as JSON, atomically.

        numpy scalars and arrays are converted; ``NaN`` is written as JSON ``NaN`` (read
        back by Python, not by strict parsers).

        Parameters
        ----------
        name : str
        obj : JSON-like
        edit : str, optional
            Set when this version is an analyst's edit of a stage's output (a track
            correction, a class override, an undo), in a few words. The stage that wrote
            ``name`` then stays current: its record points at the new version and lists the
            edit under ``edits``, in the same atomic save, so a ``run`` does not redo the
            stage and throw the edit away; the stages that read ``name`` become due. Without
            it a new version makes its producer's record stale (that stage is due again).
        """
        self._put_product(name, _store.dumps(obj, indent=None), ".json", "json", edit=edit)

    def put_file(self, name: str, source: bytes | str | Path, suffix: str | None = None) -> Path:
        """Store an opaque file product (e.g. a PLY mesh), atomically; return its path.

        Parameters
        ----------
        name : str
        source : bytes or path
            The content, or a file to copy.
        suffix : str, optional
            File extension with the dot (``".ply"``); default: the source file's.
        """
        if isinstance(source, (bytes, bytearray, memoryview)):
            data = bytes(source)
            suffix = suffix or ".bin"
        else:
            data = Path(source).read_bytes()
            suffix = suffix or Path(source).suffix or ".bin"
        if not _store.VERSIONED_RE.match(f"x.v1{suffix}"):
            raise ValueError(f"suffix {suffix!r} must be a dot and letters or digits")
        self._put_product(name, data, suffix, "file")
        return self.path / self._products[name]["path"]

    def delete(self, name: str) -> None:
        """Remove an array or product from the session (its files go at the save)."""
        with self._lock:
            if name in self._arrays:
                old, manifest = self._arrays.pop(name), self._arrays
            elif name in self._products:
                old, manifest = self._products.pop(name), self._products
            else:
                raise KeyError(self._missing(name))
            self._cache.pop(name, None)
            try:
                self.save()
            except BaseException:
                manifest[name] = old
                raise

    # ------------------------------------------------------------------ stage records

    def record_stage(self, name: str, params: dict, inputs=(), outputs=()) -> dict:
        """Record that a stage ran: its parameters and the versions of what it read and wrote.

        Parameters
        ----------
        name : str
            The stage, e.g. ``"cvh"``.
        params : dict
            JSON-serialisable parameters.
        inputs, outputs : iterable of str
            Array or product names; their current versions are recorded.

        Returns
        -------
        dict
            ``{"params", "inputs": {name: version}, "outputs": {name: version}, "version", "time"}``;
            saved at once.
        """
        with self._lock:
            prev = self.stages.get(name, {})
            rec = {"params": _normalise(params), "inputs": {n: self.version(n) for n in inputs},
                   "outputs": {n: self.version(n) for n in outputs},
                   "version": int(prev.get("version", 0)) + 1, "time": _store.now_iso()}
            self.stages[name] = rec
            try:
                self.save()
            except BaseException:
                if prev:
                    self.stages[name] = prev
                else:
                    self.stages.pop(name, None)
                raise
            return rec

    def stage_current(self, name: str, params: dict, inputs=None) -> bool:
        """Whether a stage's record matches ``params`` and its inputs and outputs are unchanged.

        A pipeline skips the stage when this is True.
        """
        rec = self.stages.get(name)
        if rec is None or rec.get("params") != _normalise(params):
            return False
        if inputs is not None and set(inputs) != set(rec.get("inputs", {})):
            return False
        for n, v in list(rec.get("inputs", {}).items()) + list(rec.get("outputs", {}).items()):
            if not self.has(n) or self.version(n) != v:
                return False
        return True

    # ------------------------------------------------------------------ saving

    def _document(self) -> dict:
        return {
            "schema": SCHEMA, "name": self.name, "rate_hz": self.rate_hz, "n_frames": self.n_frames,
            "created": self.created, "saved": _store.now_iso(),
            "cameras": [_store.camera_to_json(c) for c in self.cameras],
            "cameras_true": None if self.cameras_true is None else [_store.camera_to_json(c) for c in self.cameras_true],
            "arrays": self._arrays, "products": self._products, "stages": self.stages,
            "versions": self._versions, "meta": self.meta,
        }

    def _encode(self) -> bytes:
        text = _format_json(self._document()) + "\n"
        _store.validate_document(json.loads(text), f"{self.session_file} (not saved)")
        return text.encode("utf-8")

    def validate(self) -> None:
        """Check the in-memory state as :func:`open_session` would check the file.

        Raises
        ------
        DataError
            Naming the field at fault (a NaN in a camera, frame counts, image sizes, ...).
        """
        self._encode()

    def save(self) -> None:
        """Write ``session.json`` atomically, then delete superseded and orphaned versions.

        The new state is validated first; a state that would not open is never written.

        Raises
        ------
        DataError
            If the state is invalid (nothing is written).
        SessionConflict
            If another process committed to the session since this one opened or last
            saved it (nothing is written: reopen the session and redo the change).
        """
        with self._lock:
            self._write_session_json(self._encode())

    def _write_session_json(self, data: bytes, before=None, after=None, committed: list | None = None) -> None:
        with _store.session_lock(self.path):
            try:
                current = self.session_file.read_bytes()
            except FileNotFoundError:
                current = None
            if (current is None) != (self._disk_sha is None) or (
                    current is not None and _store.sha256(current) != self._disk_sha):
                raise _store.SessionConflict(
                    f"{self.session_file}: changed by another writer since this session was opened or saved; "
                    f"reopen it with open_session and redo the change (nothing was written)")
            if before is not None:
                before()
            _store.atomic_write_bytes(self.session_file, data)
            self._disk_sha = _store.sha256(data)
            if committed is not None:
                committed.append(True)
            if after is not None:
                try:
                    after()
                except OSError:
                    pass
            self._collect_garbage()

    def _collect_garbage(self) -> None:
        """Delete unreferenced ``<name>.v<k>`` entries and stale temporary files."""
        keep = {Path(r["path"]).name for r in self._arrays.values()} | set(self._writing.values())
        self._sweep(self.path / ARRAYS_DIR, keep, dirs=True)
        self._sweep(self.path / PRODUCTS_DIR, {Path(r["path"]).name for r in self._products.values()}, dirs=False)
        try:
            with os.scandir(self.path) as it:
                for e in it:
                    if e.name.startswith("." + SESSION_FILE + ".") and TMP_RE.match(e.name) and self._stale(e.name):
                        Path(e.path).unlink(missing_ok=True)
        except OSError:
            pass

    @staticmethod
    def _stale(tmp_name: str) -> bool:
        parts = tmp_name.split(".")
        try:
            pid = int(parts[-3])
        except (IndexError, ValueError):
            return True
        return pid == os.getpid() or not _pid_alive(pid)

    def _sweep(self, folder: Path, keep: set, dirs: bool) -> None:
        try:
            entries = list(os.scandir(folder))
        except OSError:
            return
        for e in entries:
            try:
                if e.name in keep:
                    continue
                if VERSIONED_RE.match(e.name):
                    if e.is_dir(follow_symlinks=False):
                        if dirs and not _live_writer(Path(e.path)):
                            shutil.rmtree(e.path, ignore_errors=True)
                    elif not dirs:
                        Path(e.path).unlink(missing_ok=True)
                elif TMP_RE.match(e.name) and e.is_file(follow_symlinks=False) and self._stale(e.name):
                    Path(e.path).unlink(missing_ok=True)
            except OSError:
                pass


def create_session(path: str | Path, cameras: list[CameraSequence], *, name: str | None = None,
                   rate_hz: float = 25.0, n_frames: int | None = None,
                   cameras_true: list[CameraSequence] | None = None, meta: dict | None = None,
                   overwrite: bool = False) -> Session:
    """Create a new session folder and return its :class:`Session`: see :meth:`Session.create`."""
    return Session.create(path, cameras, name=name, rate_hz=rate_hz, n_frames=n_frames,
                          cameras_true=cameras_true, meta=meta, overwrite=overwrite)


def open_session(path: str | Path) -> Session:
    """Open and validate a session folder without reading array data: see :meth:`Session.open`."""
    return Session.open(path)
